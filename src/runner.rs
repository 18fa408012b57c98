//! The offline runner: the core pipeline over every frame of an image folder, as the node would
//! run it live (same pipeline, same estimator).

use std::path::Path;
use std::time::Instant;

use crate::core::camera::PinholeCamera;
use crate::core::clock::ClockPolicy;
use crate::core::frame::Frame;
use crate::core::geometry::{CameraMount, Pose3};
use crate::core::pipeline::{Pipeline, PoseOutput, Tracking};
use crate::estimators::geometric::{GeometricConfig, GeometricEstimator};
use crate::io::calib::read_projection;
use crate::io::image_folder::{FolderError, ImageFolder};

/// Camera and mount priors, named as the node's parameters.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CameraPriors {
    /// Horizontal field of view, degrees.
    pub hfov_deg: Option<f64>,
    /// Focal length, pixels.
    pub fx: Option<f64>,
    /// KITTI calibration file (first projection matrix).
    pub calib: Option<String>,
}

/// Options of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Where the camera sits on the vehicle.
    pub mount: CameraMount,
    /// Intrinsics priors (none required).
    pub camera: CameraPriors,
    /// Use every `stride`-th frame (a lower frame rate).
    pub stride: usize,
    /// Fixed frame rate instead of `times.txt`.
    pub fps: Option<f64>,
    /// Show a progress bar.
    pub progress: bool,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// One output per processed frame.
    pub outputs: Vec<PoseOutput>,
    /// `camera_first_from_camera_k` per output (optical frames, the KITTI convention).
    pub camera_poses: Vec<Pose3>,
    /// Frames that could not be read, with the reason.
    pub unreadable: Vec<String>,
    /// Frames whose step could not be measured (pose held), with the reason.
    pub degraded: Vec<String>,
    /// Frames dropped by the clock.
    pub dropped: usize,
    /// Wall time of the run, seconds.
    pub seconds: f64,
}

/// Why a run could not happen.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The input folder is unusable.
    #[error(transparent)]
    Folder(#[from] FolderError),
    /// The calibration is unusable.
    #[error(transparent)]
    Calib(#[from] crate::io::calib::CalibError),
    /// A bad option.
    #[error("{0}")]
    Option(String),
    /// Nothing could be read.
    #[error("no frame of {0} could be read")]
    NothingUsable(String),
}

fn camera_for(priors: &CameraPriors, width: u32, height: u32) -> Result<Option<PinholeCamera>, RunError> {
    if let Some(path) = &priors.calib {
        return Ok(Some(read_projection(path, width, height)?));
    }
    if let Some(fx) = priors.fx {
        let cam = PinholeCamera::new(fx, fx, (width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0, width, height)
            .map_err(|e| RunError::Option(format!("--fx: {e}")))?;
        return Ok(Some(cam));
    }
    if let Some(hfov) = priors.hfov_deg {
        return Ok(Some(
            PinholeCamera::from_hfov(hfov, width, height).map_err(|e| RunError::Option(format!("--hfov: {e}")))?,
        ));
    }
    Ok(None)
}

/// Runs the pipeline over a KITTI-layout folder.
pub fn run_folder(dir: &Path, options: &RunOptions) -> Result<RunResult, RunError> {
    let folder = ImageFolder::open(dir, options.fps)?;
    let stride = options.stride.max(1);
    let base_from_camera = options.mount.base_from_camera();
    let estimator = GeometricEstimator::new(GeometricConfig::for_mount(&base_from_camera));
    // Offline, every frame of the (possibly strided) sequence is a real step: no gap limit
    // below the stride's own spacing.
    let policy = ClockPolicy { max_gap_s: 10.0 * stride as f64, backward_reset_s: 1.0 };
    let mut pipeline = Pipeline::new(estimator, base_from_camera, policy);
    let indices: Vec<usize> = (0..folder.files.len()).step_by(stride).collect();
    let bar = if options.progress {
        indicatif::ProgressBar::new(indices.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames {per_sec} eta {eta} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    let start = Instant::now();
    let mut result = RunResult {
        outputs: Vec::new(),
        camera_poses: Vec::new(),
        unreadable: Vec::new(),
        degraded: Vec::new(),
        dropped: 0,
        seconds: 0.0,
    };
    let camera_from_base = base_from_camera.inverse();
    let mut camera_cache: Option<((u32, u32), Option<PinholeCamera>)> = None;
    for &i in &indices {
        bar.inc(1);
        let image = match folder.load(i) {
            Ok(image) => image,
            Err(e) => {
                bar.println(format!("skipped: {e}"));
                result.unreadable.push(e.to_string());
                continue;
            }
        };
        let size = (image.width, image.height);
        let camera = match &camera_cache {
            Some((s, c)) if *s == size => *c,
            _ => {
                let c = camera_for(&options.camera, size.0, size.1)?;
                camera_cache = Some((size, c));
                c
            }
        };
        let frame = Frame { stamp_ns: (folder.stamps[i] * 1e9).round() as i64, image, camera, depth: None };
        match pipeline.process(frame) {
            Ok(out) => {
                if let Tracking::Degraded(why) = &out.tracking {
                    result.degraded.push(format!("frame {i}: {why}"));
                }
                result.camera_poses.push(camera_from_base * out.odom_from_base * base_from_camera);
                result.outputs.push(out);
            }
            Err(reason) => {
                bar.println(format!("frame {i} dropped: {reason}"));
                result.dropped += 1;
            }
        }
    }
    bar.finish_and_clear();
    result.seconds = start.elapsed().as_secs_f64();
    if result.outputs.is_empty() {
        return Err(RunError::NothingUsable(dir.display().to_string()));
    }
    Ok(result)
}
