//! The offline runner: the core pipeline over every frame of an image folder or a rosbag2 MCAP
//! bag, as the node would run it live (same pipeline, same estimator, same conversions).

use std::path::Path;
use std::time::Instant;

use nalgebra::{Matrix3, Matrix3x6};

use crate::bag::{BagError, BagReader};
use crate::convert::camera_info::{pinhole_from_camera_info, UndistortCache};
use crate::convert::image::{decode_compressed, decode_image};
use crate::convert::tf::add_tf_message;
use crate::core::camera::PinholeCamera;
use crate::core::clock::ClockPolicy;
use crate::core::distortion::Undistorter;
use crate::core::estimator::BoxedEstimator;
use crate::core::frame::{DepthImage, Frame, GrayImage};
use crate::core::geometry::{CameraMount, Pose3};
use crate::core::pipeline::{Pipeline, PoseOutput, Tracking};
use crate::core::platform::Platform;
use crate::core::scale_prior::{IntrinsicsSource, ScalePrior};
use crate::core::transform_tree::{MountFromTree, TransformTree};
use crate::estimators::EstimatorChoice;
use crate::io::calib::{read_distortion, read_projection};
use crate::io::image_folder::{FolderError, ImageFolder};
use crate::io::video::{Video, VideoError, VideoFrame};
use crate::msgs::cdr::from_payload;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::tf2_msgs::TFMessage;
use crate::priors::intrinsics::{length_ratio_at, FocalCalibration, FocalEstimate};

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
    /// Fixed frame rate instead of the stamps (folders: instead of `times.txt`).
    pub fps: Option<f64>,
    /// Bags: the image topic (default: the first Image or CompressedImage topic).
    pub image_topic: Option<String>,
    /// Show a progress bar.
    pub progress: bool,
    /// The motion estimator.
    pub estimator: EstimatorChoice,
    /// With no intrinsics known (no calibration, focal length, FoV or CameraInfo): estimate the
    /// focal length from up to this many first frames before running ([`FocalCalibration`]),
    /// and where they leave it unreliable, from the later frames that turn
    /// ([`FocalCalibration::refine`]); 0 keeps the default field of view.
    pub self_calibration_frames: usize,
    /// Time between keyframes, seconds (`None`: the estimator's own; 0: every frame).
    pub keyframe_interval_s: Option<f64>,
    /// What carries the camera (a step faster than it goes is limited and reported).
    pub platform: Platform,
    /// Standard deviation of the camera height, metres: the scale's uncertainty that no step
    /// measures (with the focal length's), carried by the pose covariance.
    pub camera_height_sigma_m: f64,
    /// Bags: look the camera mount up in the bag's `/tf_static` and `/tf`, from this frame (its
    /// origin on the ground) to the images' frame_id; when found it replaces `mount`. `None`:
    /// `mount` as given.
    pub tf_base_frame: Option<String>,
    /// Folders: read each image's metric depth from `depth/` (16-bit PNG, millimetres, 0 = none,
    /// named as the image, registered to it) and hand it to the estimator.
    pub use_depth: bool,
}

impl Default for RunOptions {
    /// The command line's defaults: a forward camera 1.65 m up, no intrinsics (self-calibrated
    /// over [`DEFAULT_CALIBRATION_FRAMES`](crate::priors::intrinsics::DEFAULT_CALIBRATION_FRAMES)), every frame at its stamp, the OpenVO network (shipped weights),
    /// the estimator's own keyframe interval, no progress bar.
    fn default() -> Self {
        RunOptions {
            mount: CameraMount::forward_at_height(1.65),
            camera: CameraPriors::default(),
            stride: 1,
            fps: None,
            image_topic: None,
            progress: false,
            estimator: EstimatorChoice::default(),
            self_calibration_frames: crate::priors::intrinsics::DEFAULT_CALIBRATION_FRAMES,
            keyframe_interval_s: None,
            tf_base_frame: Some("base_link".into()),
            camera_height_sigma_m: DEFAULT_CAMERA_HEIGHT_SIGMA_M,
            platform: Platform::default(),
            use_depth: false,
        }
    }
}

/// The camera height's standard deviation when none is given, metres: a mount measured with a
/// tape, the car's load on its springs and the road's camber (5 cm is 3 % of 1.65 m).
pub const DEFAULT_CAMERA_HEIGHT_SIGMA_M: f64 = 0.05;

/// How the focal length of a run without intrinsics was found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelfCalibration {
    /// The search's estimate, reliable or not (`None`: no pair had enough road).
    pub estimate: Option<FocalEstimate>,
    /// Whether the run used it (else the default field of view).
    pub used: bool,
    /// Frames it looked at.
    pub frames: usize,
    /// Where the first frames had not turned enough and a later turn gave the estimate: what
    /// ran with the default field of view before it was used.
    pub late: Option<LateCalibration>,
}

/// The frames a run measured with the default field of view before a later turn gave the focal
/// length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LateCalibration {
    /// Frames run with the default field of view.
    pub default_frames: usize,
    /// Their steps' length against the true one, where the estimate is right
    /// ([`crate::priors::intrinsics::length_ratio_at`]).
    pub length_ratio: f64,
}

/// What a run produced.
#[derive(Debug, Clone)]
pub struct RunResult {
    /// One output per processed frame.
    pub outputs: Vec<PoseOutput>,
    /// `camera_first_from_camera_k` per output (optical frames, the KITTI convention).
    pub camera_poses: Vec<Pose3>,
    /// The covariance of each camera pose's position, in the first camera's frame (from the
    /// published pose covariance, the rotation's uncertainty carried through the mount's lever
    /// arm).
    pub camera_position_covariances: Vec<Matrix3<f64>>,
    /// Frames that could not be read, with the reason.
    pub unreadable: Vec<String>,
    /// Frames whose step could not be measured (pose held), with the reason.
    pub degraded: Vec<String>,
    /// Frames whose step was faster than the platform goes (limited to its speed), with why.
    pub implausible: Vec<String>,
    /// Frames dropped by the clock.
    pub dropped: usize,
    /// Where and why the input ended early (a damaged bag), if it did.
    pub damage: Option<String>,
    /// Wall time of the run, seconds.
    pub seconds: f64,
    /// The focal length estimated for a camera without intrinsics, when it was.
    pub self_calibration: Option<SelfCalibration>,
    /// What was done with the lens distortion a bag's CameraInfo declares, when it declares one:
    /// `undistorted (MODEL)` or why it was ignored.
    pub distortion: Option<String>,
    /// The estimator's priors at the end of the run ([`MotionEstimator::prior_diagnostics`]).
    pub priors: Vec<(String, String)>,
    /// Where the camera mount came from, when a bag's transforms were looked at: the mount
    /// found, or why the given one was kept.
    pub mount: Option<String>,
    /// The intrinsics the last frame was processed with (given, from a CameraInfo or
    /// self-calibrated); `None` where the estimator assumed its default field of view.
    pub intrinsics: Option<PinholeCamera>,
    /// Where those intrinsics came from.
    pub intrinsics_source: IntrinsicsSource,
}

/// Why a run could not happen.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The input folder is unusable.
    #[error(transparent)]
    Folder(#[from] FolderError),
    /// The bag is unusable.
    #[error(transparent)]
    Bag(#[from] BagError),
    /// The video is unusable.
    #[error(transparent)]
    Video(#[from] VideoError),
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

impl std::fmt::Display for SelfCalibration {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match (self.used, self.estimate) {
            (true, Some(e)) => {
                write!(
                    f,
                    "intrinsics: estimated horizontal FoV {:.1} deg (fx {:.1} px, ±{:.1} %) from {} turning frame pairs",
                    e.hfov_deg,
                    e.fx,
                    100.0 * e.relative_sigma,
                    e.pairs
                )?;
                match self.late {
                    Some(late) => write!(
                        f,
                        ", used after {} frames with the default {:.0} deg FoV (the first {} frames had not turned \
                         enough), whose steps came out about {:.2} times their length",
                        late.default_frames,
                        crate::estimators::windowed::DEFAULT_HFOV_DEG,
                        self.frames,
                        late.length_ratio
                    ),
                    None => Ok(()),
                }
            }
            (_, e) => write!(
                f,
                "intrinsics: the first {} frames did not turn enough to estimate the focal length ({} turning \
                 pairs); assumed the default {:.0} deg FoV — give --hfov, --fx or --calib if known",
                self.frames,
                e.map_or(0, |e| e.pairs),
                crate::estimators::windowed::DEFAULT_HFOV_DEG
            ),
        }
    }
}

/// A self-calibration in progress.
struct Calibrating {
    calibration: FocalCalibration,
    size: (u32, u32),
    /// `(label, stamp, image, depth)` of the frames held back.
    held: Vec<(String, i64, GrayImage, Option<DepthImage>)>,
}

/// The pipeline and the bookkeeping of one run, fed one frame at a time.
struct Session {
    pipeline: Pipeline<BoxedEstimator>,
    base_from_camera: Pose3,
    priors: CameraPriors,
    self_calibration_frames: usize,
    camera_cache: Option<((u32, u32), Option<PinholeCamera>)>,
    /// The undistortion a `--calib` YAML declares, for one image size (`None` inside: none).
    calib_undistorter: Option<((u32, u32), Option<Undistorter>)>,
    /// Self-calibration in progress: the search and the frames held back until it ends.
    calibrating: Option<Calibrating>,
    /// A self-calibration the first frames left unreliable, going on with the later frames
    /// that turn ([`FocalCalibration::refine`]), for frames of this size.
    refining: Option<(FocalCalibration, (u32, u32))>,
    /// [`RunOptions::camera_height_sigma_m`].
    camera_height_sigma_m: f64,
    /// The depth image of the next frame [`Session::frame`] is given, if the input has one.
    next_depth: Option<DepthImage>,
    result: RunResult,
    bar: indicatif::ProgressBar,
    start: Instant,
}

impl Session {
    fn new(options: &RunOptions, frames: usize) -> Result<Self, RunError> {
        let base_from_camera = options.mount.base_from_camera();
        let estimator = options.estimator.build(&base_from_camera).map_err(|e| RunError::Option(e.to_string()))?;
        // Offline every kept frame is a real step: no gap limit below ten strides.
        let stride = options.stride.max(1) as f64;
        let policy = ClockPolicy { max_gap_s: 10.0 * stride, backward_reset_s: 1.0 };
        let bar = if options.progress {
            indicatif::ProgressBar::new(frames as u64)
        } else {
            indicatif::ProgressBar::hidden()
        };
        bar.set_style(
            indicatif::ProgressStyle::with_template("{bar:40} {pos}/{len} frames {per_sec} eta {eta}")
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        Ok(Session {
            pipeline: {
                let mut pipeline = Pipeline::new(estimator, base_from_camera, policy);
                if let Some(seconds) = options.keyframe_interval_s {
                    pipeline.set_keyframe_interval(seconds);
                }
                pipeline.set_platform(options.platform);
                pipeline
            },
            base_from_camera,
            priors: options.camera.clone(),
            self_calibration_frames: options.self_calibration_frames,
            camera_cache: None,
            calib_undistorter: None,
            calibrating: None,
            refining: None,
            camera_height_sigma_m: options.camera_height_sigma_m,
            next_depth: None,
            result: RunResult {
                outputs: Vec::new(),
                camera_poses: Vec::new(),
                camera_position_covariances: Vec::new(),
                unreadable: Vec::new(),
                degraded: Vec::new(),
                implausible: Vec::new(),
                dropped: 0,
                damage: None,
                seconds: 0.0,
                self_calibration: None,
                distortion: None,
                priors: Vec::new(),
                mount: None,
                intrinsics: None,
                intrinsics_source: IntrinsicsSource::DefaultFov,
            },
            bar,
            start: Instant::now(),
        })
    }

    fn unreadable(&mut self, why: String) {
        self.bar.inc(1);
        self.bar.println(format!("skipped: {why}"));
        self.result.unreadable.push(why);
    }

    /// Processes one decoded image (with the depth image set for it, [`Session::next_depth`]);
    /// `camera` overrides the priors (a bag's CameraInfo).
    fn frame(
        &mut self,
        label: &str,
        stamp_ns: i64,
        image: GrayImage,
        camera: Option<PinholeCamera>,
    ) -> Result<(), RunError> {
        self.bar.inc(1);
        let depth = self.next_depth.take().filter(|d| {
            let registered = (d.width, d.height) == (image.width, image.height);
            if !registered {
                self.bar.println(format!(
                    "{label} goes without depth: its depth image is {}x{}, the image {}x{}",
                    d.width, d.height, image.width, image.height
                ));
            }
            registered
        });
        let size = (image.width, image.height);
        if camera.is_some() || self.calibrating.as_ref().is_some_and(|c| c.size != size) {
            // Intrinsics arrived (a late CameraInfo) or the image size changed: the held frames
            // go first, in order.
            self.end_calibration();
        }
        // A --calib YAML with lens distortion: undistort to the pinhole camera of its K (not
        // when the input brings its own CameraInfo).
        let image = match camera {
            None => self.undistort_with_calib(image)?,
            Some(_) => image,
        };
        let from_info = camera.is_some();
        let camera = match camera {
            Some(c) => Some(c),
            None => match &self.camera_cache {
                Some((s, c)) if *s == size => *c,
                _ => {
                    let c = camera_for(&self.priors, size.0, size.1)?;
                    self.camera_cache = Some((size, c));
                    if c.is_none() && self.self_calibration_frames > 0 && self.result.self_calibration.is_none() {
                        let down = self.base_from_camera.rotation.inverse() * -nalgebra::Vector3::z();
                        let calibration = FocalCalibration::new(size.0, size.1, down, self.self_calibration_frames);
                        self.calibrating = Some(Calibrating { calibration, size, held: Vec::new() });
                    }
                    c
                }
            },
        };
        if camera.is_none() {
            if let Some(c) = self.calibrating.as_mut().filter(|c| c.size == size) {
                let done = c.calibration.push(&image);
                c.held.push((label.to_string(), stamp_ns, image, depth));
                if done {
                    self.end_calibration();
                }
                return Ok(());
            }
        }
        let source = match (&camera, &self.result.self_calibration) {
            (None, _) => IntrinsicsSource::DefaultFov,
            _ if from_info || self.priors.calib.is_some() => IntrinsicsSource::Calibrated,
            _ if self.priors.fx.is_some() => IntrinsicsSource::ConfiguredFocal,
            _ if self.priors.hfov_deg.is_some() => IntrinsicsSource::ConfiguredFov,
            (Some(_), Some(c)) => estimated(c),
            (Some(_), None) => IntrinsicsSource::DefaultFov,
        };
        self.process(label, stamp_ns, image, depth, camera, source);
        Ok(())
    }

    /// The pinhole image of `image` when the `--calib` file declares lens distortion (the map is
    /// built once per image size); else `image` unchanged.
    fn undistort_with_calib(&mut self, image: GrayImage) -> Result<GrayImage, RunError> {
        let Some(path) = self.priors.calib.clone() else { return Ok(image) };
        let size = (image.width, image.height);
        if self.calib_undistorter.as_ref().is_none_or(|(s, _)| *s != size) {
            let undistorter = match read_distortion(&path)? {
                Some((model, distortion)) => {
                    let camera = read_projection(&path, size.0, size.1)?;
                    self.result.distortion = Some(format!("undistorted ({model}, from {path})"));
                    Some(Undistorter::new(&camera, &distortion))
                }
                None => None,
            };
            self.calib_undistorter = Some((size, undistorter));
        }
        Ok(match self.calib_undistorter.as_ref().and_then(|(_, u)| u.as_ref()) {
            Some(u) => u.apply(&image).unwrap_or(image),
            None => image,
        })
    }

    /// Ends the self-calibration: picks the camera and runs the frames held back.
    fn end_calibration(&mut self) {
        let Some(Calibrating { calibration, size, held }) = self.calibrating.take() else { return };
        let estimate = calibration.estimate();
        let camera = estimate.filter(|e| e.is_reliable()).and_then(|e| estimated_camera(&e, size));
        self.result.self_calibration =
            Some(SelfCalibration { estimate, used: camera.is_some(), frames: calibration.frames(), late: None });
        self.camera_cache = Some((size, camera));
        let source = match (&camera, &self.result.self_calibration) {
            (Some(_), Some(c)) => estimated(c),
            _ => IntrinsicsSource::DefaultFov,
        };
        for (label, stamp_ns, image, depth) in held {
            self.process(&label, stamp_ns, image, depth, camera, source);
        }
        if camera.is_none() {
            self.refining = Some((calibration, size));
        }
    }

    /// Offers the frame just processed (`image`; `previous` and `current` the base's poses
    /// before and after it) to a self-calibration still refining; once it is reliable, the later
    /// frames of its size use its focal length.
    fn refine_calibration(&mut self, image: GrayImage, previous: &Pose3, current: &Pose3) {
        let Some((calibration, size)) = self.refining.as_mut() else { return };
        if (image.width, image.height) != *size {
            return;
        }
        let yaw = (previous.inverse() * current).rotation.scaled_axis().z;
        let Some(estimate) = calibration.refine(image, yaw) else { return };
        let (frames, size) = (calibration.frames(), *size);
        self.refining = None;
        let Some(camera) = estimated_camera(&estimate, size) else { return };
        let late = LateCalibration {
            default_frames: self.result.outputs.len() + 1,
            length_ratio: length_ratio_at(crate::estimators::windowed::DEFAULT_HFOV_DEG, size.0, &estimate),
        };
        let calibration = SelfCalibration { estimate: Some(estimate), used: true, frames, late: Some(late) };
        self.bar.println(calibration.to_string());
        self.result.self_calibration = Some(calibration);
        self.camera_cache = Some((size, Some(camera)));
    }

    /// Runs the pipeline on one frame and records the result.
    fn process(
        &mut self,
        label: &str,
        stamp_ns: i64,
        image: GrayImage,
        depth: Option<DepthImage>,
        camera: Option<PinholeCamera>,
        source: IntrinsicsSource,
    ) {
        if source != self.result.intrinsics_source && !self.result.outputs.is_empty() {
            self.pipeline.fold_shared_bias();
        }
        self.result.intrinsics = camera;
        self.result.intrinsics_source = source;
        let height = self.pipeline.base_from_camera().translation.vector.z;
        self.pipeline.set_scale_prior(ScalePrior::new(height, self.camera_height_sigma_m, source));
        let to_refine = self.refining.as_ref().map(|_| image.clone());
        match self.pipeline.process(Frame { stamp_ns, image, camera, depth }) {
            Ok(out) => {
                if let (Some(image), Some(previous)) = (to_refine, self.result.outputs.last()) {
                    let previous = previous.odom_from_base;
                    self.refine_calibration(image, &previous, &out.odom_from_base);
                }
                match &out.tracking {
                    Tracking::Degraded(why) => self.result.degraded.push(format!("{label}: {why}")),
                    Tracking::Implausible(why) => self.result.implausible.push(format!("{label}: {why}")),
                    _ => {}
                }
                // The camera's pose in the first camera's frame, through the mount in use now
                // (turned where the yaw was measured; the base's pose was re-expressed with it).
                let camera_pose =
                    self.base_from_camera.inverse() * out.odom_from_base * self.pipeline.base_from_camera();
                self.result.camera_poses.push(camera_pose);
                self.result.camera_position_covariances.push(camera_position_covariance(
                    &out,
                    &self.base_from_camera,
                    self.pipeline.base_from_camera(),
                ));
                self.result.outputs.push(out);
            }
            Err(reason) => {
                self.bar.println(format!("{label} dropped: {reason}"));
                self.result.dropped += 1;
            }
        }
    }

    fn finish(mut self, input: &Path) -> Result<RunResult, RunError> {
        // An input shorter than the calibration window: decide with what it had.
        self.end_calibration();
        self.bar.finish_and_clear();
        self.result.seconds = self.start.elapsed().as_secs_f64();
        self.result.priors = self.pipeline.estimator().prior_diagnostics();
        if self.result.outputs.is_empty() {
            return Err(RunError::NothingUsable(input.display().to_string()));
        }
        Ok(self.result)
    }
}

/// The pinhole camera of a focal length estimate for frames of `size`, its principal point at
/// the image centre.
fn estimated_camera(estimate: &FocalEstimate, (w, h): (u32, u32)) -> Option<PinholeCamera> {
    PinholeCamera::new(estimate.fx, estimate.fx, (w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0, w, h).ok()
}

/// The intrinsics source of a self-calibration's estimate.
fn estimated(calibration: &SelfCalibration) -> IntrinsicsSource {
    match calibration.estimate {
        Some(e) if calibration.used => IntrinsicsSource::Estimated { relative_sigma: e.relative_sigma },
        _ => IntrinsicsSource::DefaultFov,
    }
}

/// The covariance of the position of the camera at `base_from_camera` on the base of `out`, in
/// the frame of the first camera (at `first_base_from_camera` on the odometry origin): the
/// camera sits at `p + R·t_c` in the odometry frame, so a rotation error `δθ` (odometry frame)
/// moves it by `−[R·t_c]× δθ` besides the base's own position error.
fn camera_position_covariance(
    out: &PoseOutput,
    first_base_from_camera: &Pose3,
    base_from_camera: &Pose3,
) -> Matrix3<f64> {
    let lever = out.odom_from_base.rotation * base_from_camera.translation.vector;
    let mut jacobian = Matrix3x6::zeros();
    jacobian.fixed_view_mut::<3, 3>(0, 0).copy_from(&Matrix3::identity());
    jacobian.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-lever.cross_matrix()));
    let to_first = first_base_from_camera.rotation.inverse().to_rotation_matrix().into_inner();
    let in_odom = jacobian * out.pose_covariance * jacobian.transpose();
    to_first * in_odom * to_first.transpose()
}

/// Runs the pipeline over a KITTI-layout folder.
pub fn run_folder(dir: &Path, options: &RunOptions) -> Result<RunResult, RunError> {
    let folder = ImageFolder::open(dir, options.fps)?;
    let indices: Vec<usize> = (0..folder.files.len()).step_by(options.stride.max(1)).collect();
    if options.use_depth && matches!(options.estimator, EstimatorChoice::NetworkOnly { .. }) {
        return Err(RunError::Option(
            "--use-depth: the network's own steps do not read depth images (--estimator window or geometric)".into(),
        ));
    }
    if options.use_depth && !folder.has_depth() {
        return Err(RunError::Option(format!("--use-depth: {} has no depth/ folder", dir.display())));
    }
    let mut session = Session::new(options, indices.len())?;
    decoded_ahead(
        |send| {
            for &i in &indices {
                let depth = options.use_depth.then(|| folder.load_depth(i));
                if !send((i, depth, folder.load(i))) {
                    break;
                }
            }
        },
        |(i, depth, image)| {
            match depth {
                Some(Ok(depth)) => session.next_depth = Some(depth),
                Some(Err(e)) => session.bar.println(format!("frame {i} goes without depth: {e}")),
                None => {}
            }
            match image {
                Ok(image) => session.frame(&format!("frame {i}"), (folder.stamps[i] * 1e9).round() as i64, image, None),
                Err(e) => {
                    session.unreadable(e.to_string());
                    Ok(())
                }
            }
        },
    )?;
    session.finish(dir)
}

/// Frames decoded ahead of the estimator ([`decoded_ahead`]).
const DECODED_AHEAD: usize = 2;

/// Runs `produce` (a decoder) on a thread of its own while `consume` (the estimator) takes what
/// it sends here, at most [`DECODED_AHEAD`] items waiting, so decoding costs no time of its own.
/// `send` says false once `consume` has stopped on an error, which is returned; else what
/// `produce` returned.
fn decoded_ahead<T: Send, R: Send>(
    produce: impl FnOnce(&mut dyn FnMut(T) -> bool) -> R + Send,
    mut consume: impl FnMut(T) -> Result<(), RunError>,
) -> Result<R, RunError> {
    std::thread::scope(|scope| {
        let (decoded, items) = std::sync::mpsc::sync_channel(DECODED_AHEAD);
        let producer = scope.spawn(move || produce(&mut |item| decoded.send(item).is_ok()));
        for item in items {
            consume(item)?;
        }
        producer.join().map_err(|_| RunError::Option("the decoder panicked".into()))
    })
}

const IMAGE_TYPE: &str = "sensor_msgs/msg/Image";
const COMPRESSED_TYPE: &str = "sensor_msgs/msg/CompressedImage";
const CAMERA_INFO_TYPE: &str = "sensor_msgs/msg/CameraInfo";
const TF_TYPE: &str = "tf2_msgs/msg/TFMessage";

/// The camera mount a bag's transforms give, from `base` to the frame of the first image on
/// `image_topic`: the mount, or why there is none (`None`: the bag has no transforms).
fn mount_from_bag_tf(
    bag: &BagReader,
    topics: &[(String, String)],
    image_topic: &str,
    base: &str,
) -> Option<Result<(CameraMount, String), String>> {
    let tf_topics: Vec<&String> = topics.iter().filter(|(_, ty)| ty == TF_TYPE).map(|(t, _)| t).collect();
    if tf_topics.is_empty() {
        return None;
    }
    let mut tree = TransformTree::new();
    let mut refused = 0usize;
    for m in bag.messages.iter().filter(|m| tf_topics.contains(&&m.topic)) {
        match from_payload::<TFMessage>(&m.data) {
            Ok(msg) => refused += add_tf_message(&mut tree, &msg).len(),
            Err(_) => refused += 1,
        }
    }
    let first_image = bag.messages.iter().find(|m| m.topic == image_topic)?;
    let frame = from_payload::<Image>(&first_image.data)
        .map(|i| i.header.frame_id)
        .or_else(|_| from_payload::<CompressedImage>(&first_image.data).map(|i| i.header.frame_id))
        .unwrap_or_default();
    if frame.is_empty() {
        return Some(Err("the images carry no frame_id".into()));
    }
    let refused = if refused > 0 { format!("; {refused} transforms refused") } else { String::new() };
    Some(match MountFromTree::lookup(&tree, base, &frame) {
        Ok(found) => Ok((found.mount(), format!("tf {base} -> {frame} from the bag: {}{refused}", found.describe()))),
        Err(e) => Err(format!("the bag's tf has no {base} -> {frame} ({e}){refused}")),
    })
}

/// Runs the pipeline over the images of a rosbag2 MCAP bag (header stamps give Δt; a CameraInfo
/// topic next to the image topic gives the intrinsics unless the priors do).
pub fn run_bag(path: &Path, options: &RunOptions) -> Result<RunResult, RunError> {
    if options.use_depth {
        return Err(RunError::Option("--use-depth reads an image folder's depth/, not a bag's topics".into()));
    }
    let bag = BagReader::open(path)?;
    let topics = bag.topics();
    let (image_topic, image_type) = match &options.image_topic {
        Some(t) => topics
            .iter()
            .find(|(name, _)| name == t)
            .cloned()
            .ok_or_else(|| RunError::Option(format!("topic {t} is not in the bag; it has {topics:?}")))?,
        None => topics.iter().find(|(_, ty)| ty == IMAGE_TYPE || ty == COMPRESSED_TYPE).cloned().ok_or_else(|| {
            RunError::Option(format!("no Image or CompressedImage topic in the bag; it has {topics:?}"))
        })?,
    };
    if image_type != IMAGE_TYPE && image_type != COMPRESSED_TYPE {
        return Err(RunError::Option(format!("{image_topic} carries {image_type}, not images")));
    }
    let image_ns =
        image_topic.trim_end_matches("/compressed").rsplit_once('/').map(|(ns, _)| ns.to_string()).unwrap_or_default();
    let info_topic =
        topics.iter().find(|(t, ty)| ty == CAMERA_INFO_TYPE && t.starts_with(&image_ns)).map(|(t, _)| t.clone());
    let use_info = options.camera == CameraPriors::default();
    let count = bag.messages.iter().filter(|m| m.topic == image_topic).count();
    let mut options = options.clone();
    let mount_note = options.tf_base_frame.as_deref().and_then(|base| {
        mount_from_bag_tf(&bag, &topics, &image_topic, base).map(|found| match found {
            Ok((mount, note)) => {
                options.mount = mount;
                note
            }
            Err(why) => format!("{why}: the given mount is used ({})", options.mount),
        })
    });
    let options = &options;
    let mut session = Session::new(options, count.div_ceil(options.stride.max(1)))?;
    session.result.mount = mount_note;
    let mut info: Option<CameraInfo> = None;
    // CameraInfo with lens distortion: images are undistorted to the pinhole camera of its K.
    let mut undistort = UndistortCache::default();
    let mut index = 0usize;
    for (record, m) in bag.messages.iter().enumerate() {
        if use_info && Some(&m.topic) == info_topic.as_ref() {
            match from_payload::<CameraInfo>(&m.data) {
                Ok(ci) => info = Some(ci),
                Err(e) => session.bar.println(format!("record {record} ({}): bad CameraInfo: {e}", m.topic)),
            }
            continue;
        }
        if m.topic != image_topic {
            continue;
        }
        let i = index;
        index += 1;
        if !i.is_multiple_of(options.stride.max(1)) {
            continue;
        }
        let label = format!("image {i} (record {record})");
        let decoded = if image_type == IMAGE_TYPE {
            from_payload::<Image>(&m.data)
                .map_err(|e| e.to_string())
                .and_then(|msg| decode_image(&msg).map(|img| (msg.header.stamp, img)).map_err(|e| e.to_string()))
        } else {
            from_payload::<CompressedImage>(&m.data)
                .map_err(|e| e.to_string())
                .and_then(|msg| decode_compressed(&msg).map(|img| (msg.header.stamp, img)).map_err(|e| e.to_string()))
        };
        match decoded {
            Ok((stamp, image)) => {
                let stamp_ns = match options.fps {
                    Some(fps) => (i as f64 / fps * 1e9).round() as i64,
                    None => stamp.as_nanos(),
                };
                let camera = info.as_ref().and_then(|ci| pinhole_from_camera_info(ci, image.width, image.height).ok());
                let image = match (&info, &camera) {
                    (Some(ci), Some(cam)) => match undistort.apply(ci, cam, &image) {
                        Ok(Some(pinhole)) => {
                            session.result.distortion = Some(format!("undistorted ({})", ci.distortion_model));
                            pinhole
                        }
                        Ok(None) => image,
                        Err(e) => {
                            if !session.result.distortion.as_ref().is_some_and(|d| d.starts_with("ignored")) {
                                session.result.distortion =
                                    Some(format!("ignored from {label} on ({e}): used as pinhole images"));
                            }
                            image
                        }
                    },
                    _ => image,
                };
                session.frame(&label, stamp_ns, image, camera)?;
            }
            Err(why) => session.unreadable(format!("{label}: {why}")),
        }
    }
    session.result.damage = bag.damage.clone();
    if let Some(d) = &bag.damage {
        session.bar.println(format!("bag damaged: {d}"));
    }
    session.finish(path)
}

/// Runs a folder or a bag, by what `input` is.
pub fn run_input(input: &Path, options: &RunOptions) -> Result<RunResult, RunError> {
    let is_bag = input.extension().is_some_and(|e| e == "mcap") || input.join("metadata.yaml").is_file();
    if is_bag {
        run_bag(input, options)
    } else if crate::io::video::is_video(input) {
        run_video(input, options)
    } else {
        run_folder(input, options)
    }
}

/// Where a video's frames come from.
enum VideoSource {
    /// H.264 in MP4/MOV, decoded in pure Rust.
    Mp4(Box<Video>),
    /// Anything else, through the system's FFmpeg.
    #[cfg(feature = "ffmpeg")]
    Ffmpeg,
}

impl VideoSource {
    fn open(path: &Path) -> Result<Self, VideoError> {
        match Video::open(path) {
            Ok(v) => Ok(VideoSource::Mp4(Box::new(v))),
            #[cfg(feature = "ffmpeg")]
            Err(VideoError::NoH264 { .. } | VideoError::Container { .. }) => Ok(VideoSource::Ffmpeg),
            Err(e) => Err(e),
        }
    }

    /// Frames expected (for the progress bar; 0 when unknown).
    fn frames_hint(&self) -> usize {
        match self {
            VideoSource::Mp4(v) => v.len(),
            #[cfg(feature = "ffmpeg")]
            VideoSource::Ffmpeg => 0,
        }
    }

    fn decode(&mut self, _path: &Path, sink: &mut dyn FnMut(VideoFrame)) -> Result<(), VideoError> {
        match self {
            VideoSource::Mp4(v) => v.decode_all(sink),
            #[cfg(feature = "ffmpeg")]
            VideoSource::Ffmpeg => {
                crate::io::ffmpeg_video::decode_with_ffmpeg(_path, sink)?;
            }
        }
        Ok(())
    }
}

/// Runs the pipeline over every frame of an H.264 MP4/MOV video. Stamps are the container's
/// presentation times unless `fps` is given; frames that do not decode are reported by index.
/// Built with the `ffmpeg` feature, any other codec or container FFmpeg reads works too.
pub fn run_video(path: &Path, options: &RunOptions) -> Result<RunResult, RunError> {
    if options.use_depth {
        return Err(RunError::Option("--use-depth reads an image folder's depth/; a video has none".into()));
    }
    let mut source = VideoSource::open(path)?;
    let stride = options.stride.max(1);
    let mut session = Session::new(options, source.frames_hint().div_ceil(stride))?;
    let mut index = 0usize;
    decoded_ahead(
        // Once the estimator has stopped on an error, the rest is decoded and dropped.
        |send| {
            source.decode(path, &mut |frame| {
                send(frame);
            })
        },
        |frame| match frame {
            VideoFrame::Picture { stamp_s, image } => {
                let k = index;
                index += 1;
                if !k.is_multiple_of(stride) {
                    return Ok(());
                }
                let stamp_s = options.fps.map(|f| k as f64 / f).unwrap_or(stamp_s);
                session.frame(&format!("frame {k}"), (stamp_s * 1e9).round() as i64, image, None)
            }
            VideoFrame::Unreadable(why) => {
                session.unreadable(why);
                Ok(())
            }
        },
    )??;
    session.finish(path)
}
