//! What the node does with each message, free of DDS so that it can be tested directly.

use std::collections::{HashSet, VecDeque};
use std::sync::{Arc, Mutex};

use tracing::{info, warn};

use crate::convert::camera_info::{pinhole_from_camera_info, UndistortCache};
use crate::convert::image::{decode_compressed, decode_depth, decode_image, ImageError};
use crate::convert::outputs::{
    odom_transform_msg, odometry_is_finite, odometry_msg, pose_stamped_msg, transform_msg, OutputFrames,
};
use crate::convert::tf::add_tf_message;
use crate::core::camera::PinholeCamera;
use crate::core::clock::{ClockEvent, ClockPolicy};
use crate::core::estimator::MotionEstimator;
use crate::core::frame::{DepthImage, Frame, GrayImage};
use crate::core::geometry::{CameraMount, Pose3};
use crate::core::pipeline::{Pipeline, Tracking};
use crate::core::scale_prior::{IntrinsicsSource, ScalePrior};
use crate::core::transform_tree::{MountFromTree, TransformTree};
use crate::msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use crate::msgs::geometry_msgs::{PoseStamped, TransformStamped};
use crate::msgs::nav_msgs::{Odometry, Path};
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::tf2_msgs::TFMessage;
use crate::msgs::{Header, Time};
use crate::params::NodeParams;
use crate::priors::intrinsics::{length_ratio_at, FocalCalibration, FocalEstimate};

pub use crate::core::estimator::BoxedEstimator;

/// Messages to publish after one image.
#[derive(Debug, Clone)]
pub struct Outgoing {
    /// The odometry at the image's stamp.
    pub odom: Odometry,
    /// The path including this pose.
    pub path: Path,
    /// `odom → base` (or inverted), when `publish_tf` is on.
    pub tf: Option<TFMessage>,
    /// `base → camera` for `/tf_static` again, when the node publishes it and the mount in use
    /// has turned (the camera's yaw measured from the direction of travel): the camera stays
    /// where it was in the odometry frame while its base turns.
    pub camera_tf: Option<TFMessage>,
}

/// The mount in use turned this far from the one last on `/tf_static`, degrees, is published
/// again.
const CAMERA_TF_REPUBLISH_DEG: f64 = 0.05;

/// Counters of the node (all since start).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct NodeCounters {
    /// Image and compressed-image messages received.
    pub images_in: u64,
    /// Images that did not decode (bad size, encoding, data).
    pub images_undecodable: u64,
    /// Messages whose bytes did not deserialize.
    pub malformed: u64,
    /// Images received while no estimator is available.
    pub images_without_estimator: u64,
    /// Live images skipped because a newer one was waiting too when the estimator was free (a
    /// camera faster than the estimator).
    pub images_skipped_behind: u64,
    /// Outputs not published because they were not finite (never expected).
    pub non_finite_refused: u64,
    /// Camera infos refused.
    pub camera_info_rejected: u64,
    /// Depth images refused.
    pub depth_rejected: u64,
    /// Transforms refused (not finite, a loop, ...), with `camera.mount_source` 'tf'.
    pub transforms_refused: u64,
    /// Odometry messages published.
    pub odometry_out: u64,
}

/// Latency statistics over the last frames.
#[derive(Debug, Clone, Default)]
struct LatencyWindow {
    seconds: VecDeque<f64>,
}

impl LatencyWindow {
    const CAPACITY: usize = 1000;

    fn push(&mut self, s: f64) {
        if self.seconds.len() == Self::CAPACITY {
            self.seconds.pop_front();
        }
        self.seconds.push_back(s);
    }

    fn percentile_ms(&self, q: f64) -> Option<f64> {
        if self.seconds.is_empty() {
            return None;
        }
        let mut v: Vec<f64> = self.seconds.iter().copied().collect();
        v.sort_by(f64::total_cmp);
        let i = ((v.len() - 1) as f64 * q).round() as usize;
        v.get(i).map(|s| s * 1e3)
    }
}

/// The node's focal-length self-calibration.
enum SelfCalibration {
    /// Not started (or disabled).
    Idle,
    /// Collecting frames of this size.
    Running(Box<FocalCalibration>, (u32, u32)),
    /// The first frames did not turn enough: going on with the later frames of this size that
    /// turn ([`FocalCalibration::refine`]), the default FoV meanwhile.
    Refining(Box<FocalCalibration>, (u32, u32)),
    /// Finished: the focal length for frames of this size when the estimate was reliable.
    Finished(Option<FocalEstimate>, (u32, u32), bool),
}

/// Where the camera mount comes from (`camera.mount_source`) and how far its TF lookup got.
struct MountState {
    /// The mount is looked up in TF.
    from_tf: bool,
    /// The frame_id of the last image that carried one: the camera frame of the lookup.
    image_frame: Option<String>,
    /// What `/tf_static` and `/tf` said so far (only with `from_tf`).
    transforms: TransformTree,
    /// The lookup succeeded at least once.
    found: bool,
    /// Whether the node already warned that images arrive before the transform.
    warned_waiting: bool,
    /// For the diagnostics.
    status: String,
}

/// The node's state machine.
pub struct NodeCore {
    pipeline: Option<Pipeline<BoxedEstimator>>,
    estimator_name: String,
    frames: OutputFrames,
    camera_frame: String,
    base_from_camera: Pose3,
    params: Arc<Mutex<NodeParams>>,
    camera_info: Option<CameraInfo>,
    depth: Option<(i64, DepthImage)>,
    path: VecDeque<PoseStamped>,
    counters: NodeCounters,
    warned_encodings: HashSet<String>,
    latencies: LatencyWindow,
    last_tracking: Option<Tracking>,
    last_scale_confidence: f64,
    /// The base's pose in the last odometry published (the self-calibration's turns are read
    /// from it).
    last_odom_from_base: Option<Pose3>,
    last_intrinsics: IntrinsicsSource,
    self_calibration: SelfCalibration,
    undistort: UndistortCache,
    /// What happens to the lens distortion CameraInfo declares, for diagnostics.
    distortion_status: String,
    last_image_stamp: Option<Time>,
    last_event: Option<String>,
    mount: MountState,
    /// The mount's yaw correction last published on `/tf_static` (degrees from `base_from_camera`).
    published_camera_yaw_deg: f64,
}

/// The camera mount described by the `camera.*` parameters.
pub fn mount_from_params(p: &NodeParams) -> CameraMount {
    CameraMount {
        translation: nalgebra::Vector3::new(p.double("camera.x"), p.double("camera.y"), p.double("camera.height")),
        roll: p.double("camera.roll_deg").to_radians(),
        pitch: p.double("camera.pitch_deg").to_radians(),
        yaw: p.double("camera.yaw_deg").to_radians(),
    }
}

/// Logs the first few occurrences of a recurring problem, then every hundredth.
fn should_log(count: u64) -> bool {
    count <= 5 || count.is_multiple_of(100)
}

impl NodeCore {
    /// A node core. `estimator: None` means no estimator is available: images are counted and
    /// diagnostics say so, but no motion is ever published.
    pub fn new(params: Arc<Mutex<NodeParams>>, estimator: Option<BoxedEstimator>) -> Self {
        let p = params.lock().map(|p| p.clone()).unwrap_or_default();
        let configured_mount = mount_from_params(&p);
        let base_from_camera = configured_mount.base_from_camera();
        let from_tf = p.string("camera.mount_source") == "tf";
        let mount = MountState {
            from_tf,
            image_frame: None,
            transforms: TransformTree::new(),
            found: false,
            warned_waiting: false,
            status: if from_tf {
                format!(
                    "waiting for tf {} -> the images' frame: camera.* parameters meanwhile ({})",
                    p.string("base_frame"),
                    configured_mount
                )
            } else {
                format!("camera.* parameters: {}", configured_mount)
            },
        };
        let policy = ClockPolicy { max_gap_s: p.double("max_gap_s"), backward_reset_s: p.double("backward_reset_s") };
        let estimator_name = estimator.as_ref().map(|e| e.name().to_string()).unwrap_or_else(|| "none".into());
        NodeCore {
            pipeline: estimator.map(|e| Pipeline::new(e, base_from_camera, policy)),
            estimator_name,
            frames: OutputFrames { odom: p.string("odom_frame"), base: p.string("base_frame") },
            camera_frame: p.string("camera_frame"),
            base_from_camera,
            params,
            camera_info: None,
            depth: None,
            path: VecDeque::new(),
            counters: NodeCounters::default(),
            warned_encodings: HashSet::new(),
            latencies: LatencyWindow::default(),
            last_tracking: None,
            last_scale_confidence: 0.0,
            last_odom_from_base: None,
            last_intrinsics: IntrinsicsSource::DefaultFov,
            self_calibration: SelfCalibration::Idle,
            undistort: UndistortCache::default(),
            distortion_status: "none".into(),
            last_image_stamp: None,
            last_event: None,
            mount,
            published_camera_yaw_deg: 0.0,
        }
    }

    fn params(&self) -> NodeParams {
        self.params.lock().map(|p| p.clone()).unwrap_or_default()
    }

    /// The counters so far.
    pub fn counters(&self) -> NodeCounters {
        self.counters
    }

    /// The static `base → camera` transform: the mount in use (the configured one, turned by
    /// the yaw the estimator measures where it measures one).
    pub fn camera_transform(&self, stamp: Time) -> TFMessage {
        let mount = self.pipeline.as_ref().map_or(&self.base_from_camera, |p| p.base_from_camera());
        TFMessage {
            transforms: vec![TransformStamped {
                header: Header { stamp, frame_id: self.frames.base.clone() },
                child_frame_id: self.camera_frame.clone(),
                transform: transform_msg(mount),
            }],
        }
    }

    /// [`Self::camera_transform`] when the node publishes it and the mount in use has turned
    /// [`CAMERA_TF_REPUBLISH_DEG`] or more from the one last published.
    fn turned_camera_transform(&mut self, stamp: Time, params: &NodeParams) -> Option<TFMessage> {
        let yaw = self.pipeline.as_ref()?.mount_yaw_correction_deg();
        if self.mount.from_tf
            || !params.bool("publish_camera_tf")
            || (yaw - self.published_camera_yaw_deg).abs() < CAMERA_TF_REPUBLISH_DEG
        {
            return None;
        }
        self.published_camera_yaw_deg = yaw;
        info!("camera yaw measured {yaw:+.2} deg from the mount given: base -> camera published again");
        Some(self.camera_transform(stamp))
    }

    /// Handles a `/tf_static` or `/tf` message: with `camera.mount_source` 'tf', the camera mount
    /// is looked up again (and applied when it changed).
    pub fn on_tf(&mut self, msg: &TFMessage) {
        if !self.mount.from_tf {
            return;
        }
        for e in add_tf_message(&mut self.mount.transforms, msg) {
            self.counters.transforms_refused += 1;
            if should_log(self.counters.transforms_refused) {
                warn!("{e}");
            }
        }
        self.update_mount();
    }

    /// Looks the camera mount up in the transforms received (base_frame → the images' frame)
    /// and applies it when it differs from the one in use.
    fn update_mount(&mut self) {
        // Both frame parameters are fixed at start (not dynamic): no parameter lookup per message.
        let base = self.frames.base.clone();
        let camera = self.mount.image_frame.clone().unwrap_or_else(|| self.camera_frame.clone());
        match MountFromTree::lookup(&self.mount.transforms, &base, &camera) {
            Ok(found) => {
                let current = &self.base_from_camera;
                let moved = (found.base_from_camera.translation.vector - current.translation.vector).norm() > 1e-3
                    || found.base_from_camera.rotation.angle_to(&current.rotation) > 1e-4;
                if self.mount.found && !moved {
                    return;
                }
                self.mount.found = true;
                self.base_from_camera = found.base_from_camera;
                if let Some(pipeline) = self.pipeline.as_mut() {
                    pipeline.set_mount(found.base_from_camera);
                }
                self.mount.status = format!("tf {base} -> {camera}: {}", found.describe());
                info!("camera mount from {}", self.mount.status);
                self.last_event = Some(format!("camera mount from {}", self.mount.status));
            }
            Err(e) if !self.mount.found => {
                self.mount.status = format!(
                    "waiting for tf {base} -> {camera} ({e}): camera.* parameters meanwhile ({})",
                    CameraMount::from_base_from_camera(&self.base_from_camera)
                );
            }
            Err(_) => {}
        }
    }

    /// Notes an image's frame_id: the camera frame of the mount's TF lookup.
    fn note_image_frame(&mut self, frame_id: &str) {
        if !self.mount.from_tf {
            return;
        }
        let frame = frame_id.trim_start_matches('/');
        if !frame.is_empty() && self.mount.image_frame.as_deref() != Some(frame) {
            self.mount.image_frame = Some(frame.to_string());
            self.update_mount();
        }
        if !self.mount.found && !self.mount.warned_waiting {
            self.mount.warned_waiting = true;
            warn!("camera.mount_source is 'tf' but images arrive first: {}", self.mount.status);
        }
    }

    /// The camera mount in use (`base_from_camera`, optical frame).
    pub fn base_from_camera(&self) -> &Pose3 {
        &self.base_from_camera
    }

    /// Handles an uncompressed image.
    pub fn on_image(&mut self, msg: &Image) -> Option<Outgoing> {
        self.on_newest_image(std::slice::from_ref(msg)).pop()
    }

    /// Handles a compressed image.
    pub fn on_compressed(&mut self, msg: &CompressedImage) -> Option<Outgoing> {
        self.on_newest_compressed(std::slice::from_ref(msg)).pop()
    }

    /// Handles the uncompressed images waiting when the estimator is free, in arrival order, and
    /// gives what to publish, oldest first. When they are consecutive ordinary steps (a camera
    /// faster than the estimator), the newest that decodes is processed, newer ones that do not
    /// are counted undecodable and the older ones are skipped: odometry stays current, and the
    /// time layer gets the Δt of the frames used. Otherwise (a stamp that repeats or jumps back,
    /// a gap, the first frame) each is handled in turn and keeps its own outcome.
    pub fn on_newest_image(&mut self, waiting: &[Image]) -> Vec<Outgoing> {
        self.on_newest(waiting, |m| (m.header.stamp, m.header.frame_id.as_str()), decode_image)
    }

    /// [`Self::on_newest_image`] for compressed images.
    pub fn on_newest_compressed(&mut self, waiting: &[CompressedImage]) -> Vec<Outgoing> {
        self.on_newest(waiting, |m| (m.header.stamp, m.header.frame_id.as_str()), decode_compressed)
    }

    /// See [`Self::on_newest_image`]; `header` gives a message's stamp and frame.
    fn on_newest<M>(
        &mut self,
        waiting: &[M],
        header: impl Fn(&M) -> (Time, &str),
        decode: impl Fn(&M) -> Result<GrayImage, ImageError>,
    ) -> Vec<Outgoing> {
        let stamps = waiting.iter().map(|m| header(m).0.as_nanos());
        let skippable =
            waiting.len() > 1 && self.pipeline.as_ref().is_some_and(|pipeline| pipeline.steps_in_order(stamps));
        let mut outgoing = Vec::new();
        // The newest first where older frames may be skipped, else every frame in turn.
        let order: Vec<usize> =
            if skippable { (0..waiting.len()).rev().collect() } else { (0..waiting.len()).collect() };
        for k in order {
            let (stamp, frame_id) = header(&waiting[k]);
            self.counters.images_in += 1;
            self.note_image_frame(frame_id);
            let decoded = decode(&waiting[k]);
            let used = decoded.is_ok();
            outgoing.extend(self.on_decoded(stamp, decoded));
            if skippable && (used || k == 0) {
                let skipped = k as u64;
                self.counters.images_in += skipped;
                self.counters.images_skipped_behind += skipped;
                break;
            }
        }
        outgoing
    }

    /// Handles a camera calibration.
    pub fn on_camera_info(&mut self, msg: CameraInfo) {
        // Check it now so that a bad calibration is reported once, when it arrives.
        match pinhole_from_camera_info(&msg, msg.width.max(1), msg.height.max(1)) {
            Ok(_) => {
                if self.camera_info.is_none() {
                    info!(fx = msg.k[0], fy = msg.k[4], "camera_info received: using its intrinsics");
                }
                self.camera_info = Some(msg);
            }
            Err(e) => {
                self.counters.camera_info_rejected += 1;
                if should_log(self.counters.camera_info_rejected) {
                    warn!("camera_info rejected ({e}); keeping the previous intrinsics source");
                }
            }
        }
    }

    /// Handles a depth image.
    pub fn on_depth(&mut self, msg: &Image) {
        match decode_depth(msg) {
            Ok(depth) => self.depth = Some((msg.header.stamp.as_nanos(), depth)),
            Err(e) => {
                self.counters.depth_rejected += 1;
                if should_log(self.counters.depth_rejected) {
                    warn!("depth image at {:.3} s rejected: {e}", msg.header.stamp.as_secs_f64());
                }
            }
        }
    }

    /// Counts a message that could not be deserialized.
    pub fn on_malformed(&mut self, topic: &str, error: &str) {
        self.counters.malformed += 1;
        if should_log(self.counters.malformed) {
            warn!("malformed message on {topic} dropped: {error}");
        }
    }

    /// Restarts the trajectory (the `~/reset` service).
    pub fn reset(&mut self) {
        if let Some(p) = self.pipeline.as_mut() {
            p.reset();
        }
        self.path.clear();
        self.last_event = Some("reset by service".into());
        info!("trajectory reset: the next frame starts again at the origin");
    }

    /// Records the time from receipt to publication of one image.
    pub fn record_latency(&mut self, seconds: f64) {
        self.latencies.push(seconds);
    }

    fn intrinsics(&mut self, width: u32, height: u32, params: &NodeParams) -> Option<PinholeCamera> {
        if let Some(info) = &self.camera_info {
            if let Ok(cam) = pinhole_from_camera_info(info, width, height) {
                self.last_intrinsics = IntrinsicsSource::Calibrated;
                return Some(cam);
            }
        }
        let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
        let fx = params.double("camera.fx");
        if fx > 0.0 {
            if let Ok(cam) = PinholeCamera::new(fx, fx, cx, cy, width, height) {
                self.last_intrinsics = IntrinsicsSource::ConfiguredFocal;
                return Some(cam);
            }
        }
        let hfov = params.double("camera.hfov_deg");
        if hfov > 0.0 {
            if let Ok(cam) = PinholeCamera::from_hfov(hfov, width, height) {
                self.last_intrinsics = IntrinsicsSource::ConfiguredFov;
                return Some(cam);
            }
        }
        if let SelfCalibration::Finished(Some(e), size, true) = &self.self_calibration {
            if *size == (width, height) {
                if let Ok(cam) = PinholeCamera::new(e.fx, e.fx, cx, cy, width, height) {
                    self.last_intrinsics = IntrinsicsSource::Estimated { relative_sigma: e.relative_sigma };
                    return Some(cam);
                }
            }
        }
        self.last_intrinsics = IntrinsicsSource::DefaultFov;
        None
    }

    /// Feeds a frame without intrinsics to the self-calibration (started on the first such
    /// frame); when it finishes, later frames of that size use its focal length if reliable.
    fn calibrate(&mut self, image: &GrayImage, params: &NodeParams) {
        let size = (image.width, image.height);
        if matches!(self.self_calibration, SelfCalibration::Idle) {
            let frames = params.integer("camera.self_calibration_frames").max(0) as usize;
            if frames == 0 {
                return;
            }
            let down = self.base_from_camera.rotation.inverse() * -nalgebra::Vector3::z();
            info!(
                "no intrinsics known: estimating the focal length over up to {frames} frames (default FoV meanwhile)"
            );
            self.self_calibration =
                SelfCalibration::Running(Box::new(FocalCalibration::new(size.0, size.1, down, frames)), size);
        }
        let SelfCalibration::Running(calibration, running_size) = &mut self.self_calibration else { return };
        if *running_size != size || !calibration.push(image) {
            return;
        }
        let estimate = calibration.estimate();
        let reliable = estimate.is_some_and(|e| e.is_reliable());
        match estimate.filter(|_| reliable) {
            Some(e) => {
                let event = format!(
                    "focal length estimated: fx {:.1} px (horizontal FoV {:.1} deg, ±{:.1} %) from {} turning frame pairs",
                    e.fx,
                    e.hfov_deg,
                    100.0 * e.relative_sigma,
                    e.pairs
                );
                info!("{event}");
                self.last_event = Some(event);
            }
            None => {
                let event = format!(
                    "focal length not estimated yet: {} frames did not turn enough; the default FoV until a turn gives it (set camera.hfov_deg or camera.fx)",
                    calibration.frames()
                );
                warn!("{event}");
                self.last_event = Some(event);
            }
        }
        self.self_calibration = match reliable {
            true => SelfCalibration::Finished(estimate, size, true),
            false => match std::mem::replace(&mut self.self_calibration, SelfCalibration::Idle) {
                SelfCalibration::Running(calibration, size) => SelfCalibration::Refining(calibration, size),
                other => other,
            },
        };
    }

    /// Offers the frame just used (`image`; the base moved from `previous` to `current` over it)
    /// to a self-calibration still refining; once it is reliable, the later frames of its size
    /// use its focal length.
    fn refine_calibration(&mut self, image: GrayImage, previous: &Pose3, current: &Pose3) {
        let SelfCalibration::Refining(calibration, size) = &mut self.self_calibration else { return };
        if (image.width, image.height) != *size {
            return;
        }
        let yaw = (previous.inverse() * current).rotation.scaled_axis().z;
        let Some(e) = calibration.refine(image, yaw) else { return };
        let event = format!(
            "focal length estimated: fx {:.1} px (horizontal FoV {:.1} deg, ±{:.1} %) from {} turning frame pairs, used from now on; the steps measured with the default FoV until now came out about {:.2} times their length",
            e.fx,
            e.hfov_deg,
            100.0 * e.relative_sigma,
            e.pairs,
            length_ratio_at(crate::estimators::windowed::DEFAULT_HFOV_DEG, size.0, &e)
        );
        info!("{event}");
        self.last_event = Some(event);
        self.self_calibration = SelfCalibration::Finished(Some(e), *size, true);
    }

    fn on_decoded(&mut self, stamp: Time, decoded: Result<GrayImage, ImageError>) -> Option<Outgoing> {
        let image = match decoded {
            Ok(image) => image,
            Err(e) => {
                self.counters.images_undecodable += 1;
                match &e {
                    ImageError::UnsupportedEncoding(enc) => {
                        if self.warned_encodings.insert(enc.clone()) {
                            warn!("image at {:.3} s dropped: {e}; further '{enc}' images are dropped silently (counted in diagnostics)", stamp.as_secs_f64());
                        }
                    }
                    _ => {
                        if should_log(self.counters.images_undecodable) {
                            warn!("image at {:.3} s dropped: {e}", stamp.as_secs_f64());
                        }
                    }
                }
                return None;
            }
        };
        self.last_image_stamp = Some(stamp);
        let params = self.params();
        let source_before = self.last_intrinsics;
        let camera = self.intrinsics(image.width, image.height, &params);
        if self.last_intrinsics != source_before {
            if let Some(pipeline) = self.pipeline.as_mut() {
                pipeline.fold_shared_bias();
            }
        }
        if camera.is_none() {
            self.calibrate(&image, &params);
        }
        let to_refine =
            (camera.is_none() && matches!(self.self_calibration, SelfCalibration::Refining(..))).then(|| image.clone());
        let image = match (&self.camera_info, &camera) {
            (Some(info), Some(cam)) if self.last_intrinsics == IntrinsicsSource::Calibrated => {
                match self.undistort.apply(info, cam, &image) {
                    Ok(Some(pinhole)) => {
                        self.distortion_status = format!("undistorted ({})", info.distortion_model);
                        pinhole
                    }
                    Ok(None) => {
                        self.distortion_status = "none".into();
                        image
                    }
                    Err(e) => {
                        let status = format!("ignored: {e}");
                        if self.distortion_status != status {
                            warn!("camera_info distortion {status}; images are used as pinhole images");
                            self.distortion_status = status;
                        }
                        image
                    }
                }
            }
            _ => image,
        };
        let stamp_ns = stamp.as_nanos();
        let depth = match self.depth.take() {
            Some((depth_stamp, depth))
                if depth_stamp == stamp_ns && depth.width == image.width && depth.height == image.height =>
            {
                Some(depth)
            }
            other => {
                self.depth = other;
                None
            }
        };
        let frame = Frame { stamp_ns, image, camera, depth };

        let Some(pipeline) = self.pipeline.as_mut() else {
            self.counters.images_without_estimator += 1;
            if self.counters.images_without_estimator == 1 {
                warn!("images are arriving but no motion estimator is available: no odometry will be published");
            }
            return None;
        };
        pipeline.set_platform(params.string("platform").parse().unwrap_or_default());
        let height = pipeline.base_from_camera().translation.vector.z;
        pipeline.set_scale_prior(ScalePrior::new(height, params.double("camera.height_sigma"), self.last_intrinsics));
        pipeline.set_clock_policy(ClockPolicy {
            max_gap_s: params.double("max_gap_s"),
            backward_reset_s: params.double("backward_reset_s"),
        });
        let keyframe_interval_s = params.double("keyframe_interval_s");
        pipeline.set_keyframe_interval(if keyframe_interval_s < 0.0 {
            pipeline.estimator().preferred_keyframe_interval_s()
        } else {
            keyframe_interval_s
        });
        let processed = pipeline.process(frame);
        let implausible_steps = pipeline.counters().implausible_steps;
        let output = match processed {
            Ok(output) => output,
            Err(reason) => {
                let dropped = pipeline.counters().dropped;
                if should_log(dropped) {
                    warn!("image at {:.3} s dropped: {reason}", stamp.as_secs_f64());
                }
                return None;
            }
        };
        match output.clock_event {
            ClockEvent::BackwardReset { dt_s } => {
                self.path.clear();
                let msg = format!("stamps jumped back {:.3} s: trajectory restarted at the origin", -dt_s);
                warn!("{msg}");
                self.last_event = Some(msg);
            }
            ClockEvent::Gap { dt_s } => {
                let msg = format!(
                    "{dt_s:.3} s gap in the stamps (max_gap_s {}): pose held, covariance inflated",
                    params.double("max_gap_s")
                );
                warn!("{msg}");
                self.last_event = Some(msg);
            }
            _ => {}
        }
        if let Tracking::Degraded(why) = &output.tracking {
            if !matches!(output.clock_event, ClockEvent::Gap { .. }) {
                warn!("tracking degraded at {:.3} s: {why}", stamp.as_secs_f64());
            }
        }
        if let Tracking::Implausible(why) = &output.tracking {
            if should_log(implausible_steps) {
                warn!("implausible step at {:.3} s: {why}", stamp.as_secs_f64());
            }
        }
        self.last_tracking = Some(output.tracking.clone());
        self.last_scale_confidence = output.scale_confidence;
        let previous = self.last_odom_from_base.replace(output.odom_from_base);
        if let (Some(image), Some(previous)) = (to_refine, previous) {
            self.refine_calibration(image, &previous, &output.odom_from_base);
        }

        let odom = odometry_msg(&output, &self.frames);
        if !odometry_is_finite(&odom) {
            self.counters.non_finite_refused += 1;
            warn!("non-finite odometry at {:.3} s not published", stamp.as_secs_f64());
            return None;
        }
        let max_len = params.integer("path_max_length").max(1) as usize;
        self.path.push_back(pose_stamped_msg(&output, &self.frames));
        while self.path.len() > max_len {
            self.path.pop_front();
        }
        let path = Path {
            header: Header { stamp, frame_id: self.frames.odom.clone() },
            poses: self.path.iter().cloned().collect(),
        };
        let tf = params.bool("publish_tf").then(|| TFMessage {
            transforms: vec![odom_transform_msg(&output, &self.frames, params.bool("invert_tf"))],
        });
        let camera_tf = self.turned_camera_transform(stamp, &params);
        self.counters.odometry_out += 1;
        Some(Outgoing { odom, path, tf, camera_tf })
    }

    /// The self-calibration's state for diagnostics: its progress, or the estimate and its
    /// confidence (0..1).
    fn calibration_summary(&self) -> String {
        match &self.self_calibration {
            SelfCalibration::Idle => "none".into(),
            SelfCalibration::Running(c, _) => format!("running: {} frames", c.frames()),
            SelfCalibration::Refining(c, _) => {
                format!("the first {} frames did not turn enough: default FoV used, refining on turns", c.frames())
            }
            SelfCalibration::Finished(e, _, used) => match e {
                Some(e) => format!(
                    "fx {:.1} px, hfov {:.1} deg, confidence {:.2}, {}",
                    e.fx,
                    e.hfov_deg,
                    e.confidence(),
                    if *used { "used" } else { "unreliable: default FoV used" }
                ),
                None => "no road pairs: default FoV used".into(),
            },
        }
    }

    /// The node's diagnostics at time `now`.
    pub fn diagnostics(&self, now: Time, hardware_id: &str) -> DiagnosticArray {
        let pipeline = self.pipeline.as_ref().map(|p| p.counters()).unwrap_or_default();
        let c = self.counters;
        let (level, message) = if self.pipeline.is_none() {
            (DiagnosticStatus::LEVEL_ERROR, "no motion estimator available: no odometry is published".to_string())
        } else {
            match &self.last_tracking {
                None => (DiagnosticStatus::LEVEL_WARN, "waiting for images".to_string()),
                Some(Tracking::Initializing) => (DiagnosticStatus::LEVEL_OK, "initializing".to_string()),
                Some(Tracking::Ok) => (DiagnosticStatus::LEVEL_OK, "tracking".to_string()),
                Some(Tracking::Degraded(why)) => (DiagnosticStatus::LEVEL_WARN, format!("degraded: {why}")),
                Some(Tracking::Implausible(why)) => (DiagnosticStatus::LEVEL_WARN, format!("implausible: {why}")),
            }
        };
        let fmt_ms = |v: Option<f64>| v.map(|ms| format!("{ms:.3}")).unwrap_or_else(|| "n/a".into());
        let kv = |key: &str, value: String| KeyValue { key: key.into(), value };
        let mut values = vec![
            kv("estimator", self.estimator_name.clone()),
            kv(
                "keyframe_interval_s",
                self.pipeline.as_ref().map(|p| format!("{:.3}", p.keyframe_interval_s())).unwrap_or_default(),
            ),
            kv("frames_in", c.images_in.to_string()),
            kv("frames_processed", pipeline.outputs.to_string()),
            kv("frames_dropped_non_monotonic", pipeline.dropped.to_string()),
            kv("frames_undecodable", c.images_undecodable.to_string()),
            kv("frames_without_estimator", c.images_without_estimator.to_string()),
            kv("frames_skipped_behind", c.images_skipped_behind.to_string()),
            kv("messages_malformed", c.malformed.to_string()),
            kv("gaps", pipeline.gaps.to_string()),
            kv("resets", pipeline.resets.to_string()),
            kv("estimate_failures", pipeline.estimate_failures.to_string()),
            kv("implausible_steps", pipeline.implausible_steps.to_string()),
            kv("camera_info_rejected", c.camera_info_rejected.to_string()),
            kv("depth_rejected", c.depth_rejected.to_string()),
            kv("transforms_refused", c.transforms_refused.to_string()),
            kv("mount", self.mount.status.clone()),
            kv("odometry_out", c.odometry_out.to_string()),
            kv("latency_p50_ms", fmt_ms(self.latencies.percentile_ms(0.5))),
            kv("latency_p99_ms", fmt_ms(self.latencies.percentile_ms(0.99))),
            kv("scale_confidence", format!("{:.3}", self.last_scale_confidence)),
            kv("intrinsics_source", self.last_intrinsics.name().to_string()),
            kv("intrinsics_estimate", self.calibration_summary()),
            kv("distortion", self.distortion_status.clone()),
            kv(
                "last_image_stamp",
                self.last_image_stamp.map(|t| format!("{:.9}", t.as_secs_f64())).unwrap_or_else(|| "none".into()),
            ),
            kv("last_event", self.last_event.clone().unwrap_or_else(|| "none".into())),
        ];
        if let Some(pipeline) = &self.pipeline {
            values.extend(pipeline.estimator().prior_diagnostics().into_iter().map(|(key, value)| kv(&key, value)));
        }
        DiagnosticArray {
            header: Header { stamp: now, frame_id: String::new() },
            status: vec![DiagnosticStatus {
                level,
                name: "openvo: visual odometry".into(),
                message,
                hardware_id: hardware_id.into(),
                values,
            }],
        }
    }
}
