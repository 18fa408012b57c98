//! The seam between the pipeline and whatever measures motion between two frames.

use nalgebra::Matrix6;

use super::frame::Frame;
use super::geometry::Pose3;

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

    /// How far the camera is measured to be turned on its mount about the base's up axis from
    /// the mount it was given ([`Self::set_mount`]), degrees (positive: to the left): the
    /// pipeline turns the steps into base motion with the mount turned so. 0 where the
    /// estimator measures no mount, or measures the one given.
    fn mount_yaw_correction_deg(&self) -> f64 {
        0.0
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
    fn mount_yaw_correction_deg(&self) -> f64 {
        self.as_ref().mount_yaw_correction_deg()
    }
    fn prior_diagnostics(&self) -> Vec<(String, String)> {
        self.as_ref().prior_diagnostics()
    }
}
