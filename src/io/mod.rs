//! Offline sources of frames (image folders) and calibration files.

pub mod calib;
pub mod image_folder;
