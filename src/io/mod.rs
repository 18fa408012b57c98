//! Offline sources of frames (image folders, H.264 videos) and calibration files.

pub mod calib;
#[cfg(feature = "ffmpeg")]
pub mod ffmpeg_video;
pub mod image_folder;
mod mp4_check;
pub mod video;
