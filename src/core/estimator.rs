//! The seam between the pipeline and whatever measures motion between two frames.

use nalgebra::Matrix6;

use super::frame::Frame;
use super::geometry::Pose3;
use super::integrator::SharedBias;
use super::platform::Platform;

/// Motion of the camera between two frames, in the camera's optical frame.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionStep {
    /// `camera_previous_from_camera_current`: the current camera pose seen from the previous one.
    pub previous_from_current: Pose3,
    /// Covariance of the step, (tx, ty, tz, rx, ry, rz) in the previous optical frame, metres²
    /// and rad². Must be symmetric positive definite.
    pub covariance: Matrix6<f64>,
    /// How much the estimator trusts the metric scale of this step, in `[0, 1]`.
    pub scale_confidence: f64,
}

/// What holds the metric scale of an estimator's steps.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ScaleSource {
    /// The road plane at the camera height, seen in this step.
    Road,
    /// The road seen in recent steps, carried over (this step saw too little of it).
    RecentRoad,
    /// Metric depth (an input depth image or a depth model).
    Depth,
    /// The network's learnt metric translation alone.
    NetworkPrior,
    /// The camera stands still: there is no length to scale.
    Standing,
    /// Nothing observes the metric scale: the lengths are relative (an assumed speed's).
    Unobserved,
}

impl ScaleSource {
    /// For diagnostics and the run summary.
    pub fn describe(&self) -> &'static str {
        match self {
            ScaleSource::Road => "road plane at the camera height",
            ScaleSource::RecentRoad => "road plane of recent steps (none seen in the last)",
            ScaleSource::Depth => "metric depth",
            ScaleSource::NetworkPrior => "the network's metric prior alone (no road or depth)",
            ScaleSource::Standing => "none needed (standing still)",
            ScaleSource::Unobserved => {
                "none: the metric scale is not observed (lengths assume the platform's usual speed)"
            }
        }
    }
}

/// Why an estimator could not give a step.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EstimateError {
    /// The two frames differ in size (the camera changed).
    #[error("frame size changed from {previous:?} to {current:?}")]
    SizeChanged {
        /// Width and height of the previous frame.
        previous: (u32, u32),
        /// Width and height of the current frame.
        current: (u32, u32),
    },
    /// The estimator needs something the frames do not carry.
    #[error("estimator input missing: {0}")]
    MissingInput(String),
    /// Tracking failed on these frames (no texture, occlusion, ...).
    #[error("tracking failed: {0}")]
    TrackingFailed(String),
}

/// Something that measures camera motion between consecutive frames.
pub trait MotionEstimator {
    /// Short name for logs and diagnostics.
    fn name(&self) -> &str;

    /// The camera motion from `previous` to `current`, `dt_s` seconds apart (from the stamps).
    fn estimate(&mut self, previous: &Frame, current: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError>;

    /// Forgets any state carried between frames (called when the trajectory restarts).
    fn reset(&mut self) {}

    /// The time between keyframes this estimator measures best, seconds: the pipeline measures
    /// every frame from the last keyframe and makes a frame the next keyframe once it is this far
    /// from the last one. 0: every frame is a keyframe (consecutive frames).
    fn preferred_keyframe_interval_s(&self) -> f64 {
        0.0
    }

    /// The camera is now known to be mounted at `base_from_camera` (optical frame; the base's
    /// origin on the ground), for example from a TF lookup after start: estimators with a mount
    /// prior (camera height, road plane) take it from here. Estimators without one ignore it.
    fn set_mount(&mut self, _base_from_camera: &Pose3) {}

    /// The camera is carried by `platform`: estimators that model how it moves (a wheeled one
    /// rolls on its ground) take it from here; others ignore it.
    fn set_platform(&mut self, _platform: Platform) {}

    /// How far the camera is measured to be turned on its mount about the base's up axis from
    /// the mount it was given ([`Self::set_mount`]), degrees (positive: to the left): the
    /// pipeline turns the steps into base motion with the mount turned so. 0 where the
    /// estimator measures no mount, or measures the one given.
    fn mount_yaw_correction_deg(&self) -> f64 {
        0.0
    }

    /// Standard deviations of the errors all its steps share — of their scale and of their
    /// direction of travel — which its step covariances do not hold because they do not
    /// average out over steps (the estimator's model error, measured on development drives);
    /// the pose covariance carries them. None where the steps' errors are independent.
    fn shared_bias(&self) -> SharedBias {
        SharedBias::default()
    }

    /// What holds the metric scale of the last step; `None` where the estimator does not say.
    fn scale_source(&self) -> Option<ScaleSource> {
        None
    }

    /// The state of the estimator's priors as diagnostics key/value pairs (for example where its
    /// metric depth prior comes from and how confident it is).
    fn prior_diagnostics(&self) -> Vec<(String, String)> {
        Vec::new()
    }
}

/// A boxed estimator, as the node and the runner hold it.
pub type BoxedEstimator = Box<dyn MotionEstimator + Send>;

impl MotionEstimator for BoxedEstimator {
    fn name(&self) -> &str {
        self.as_ref().name()
    }
    fn estimate(&mut self, previous: &Frame, current: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
        self.as_mut().estimate(previous, current, dt_s)
    }
    fn reset(&mut self) {
        self.as_mut().reset()
    }
    fn preferred_keyframe_interval_s(&self) -> f64 {
        self.as_ref().preferred_keyframe_interval_s()
    }
    fn set_mount(&mut self, base_from_camera: &Pose3) {
        self.as_mut().set_mount(base_from_camera)
    }
    fn set_platform(&mut self, platform: Platform) {
        self.as_mut().set_platform(platform)
    }
    fn mount_yaw_correction_deg(&self) -> f64 {
        self.as_ref().mount_yaw_correction_deg()
    }
    fn shared_bias(&self) -> SharedBias {
        self.as_ref().shared_bias()
    }
    fn scale_source(&self) -> Option<ScaleSource> {
        self.as_ref().scale_source()
    }
    fn prior_diagnostics(&self) -> Vec<(String, String)> {
        self.as_ref().prior_diagnostics()
    }
}
