//! The OpenVO network's own steps and nothing else (`--estimator network-only`): each pair from
//! the last keyframe measured by [`NetworkStepper`] on the road plane as mounted (or a depth
//! model's depth), its covariance the network's own (the Fisher concentration, the variance
//! head). An ablation: it shows what the network measures alone, which the window
//! ([`super::windowed`]) fuses with the flow tracks' geometry and the road.

use crate::core::estimator::{EstimateError, MotionEstimator, MotionStep, ScaleSource};
use crate::core::frame::Frame;
use crate::core::geometry::Pose3;
use crate::window::problem::Ground;

use super::network_step::NetworkStepper;
use super::windowed::{intrinsics, motion_step, WindowedConfig};

/// The time between keyframes, seconds: the network is measured on pairs this far apart, within
/// the 0.05–0.4 s it was trained on (see [`NetworkOnlyEstimator::preferred_keyframe_interval_s`]).
pub const NETWORK_KEYFRAME_INTERVAL_S: f64 = 0.2;

/// The network's steps as the estimator's.
pub struct NetworkOnlyEstimator {
    stepper: NetworkStepper,
    ground: Ground,
    /// Why the last pair gave no step, if it did not.
    last_error: Option<String>,
}

/// The ground plane of a camera mounted at `base_from_camera` (the base's origin on the ground).
fn mount_ground(base_from_camera: &Pose3) -> Ground {
    WindowedConfig::for_mount(base_from_camera).ground()
}

impl NetworkOnlyEstimator {
    /// `stepper`'s steps for a camera mounted at `base_from_camera`.
    pub fn new(stepper: NetworkStepper, base_from_camera: &Pose3) -> Self {
        NetworkOnlyEstimator { stepper, ground: mount_ground(base_from_camera), last_error: None }
    }
}

impl MotionEstimator for NetworkOnlyEstimator {
    fn name(&self) -> &str {
        "openvo-network-only"
    }

    fn estimate(&mut self, previous: &Frame, current: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
        let (previous_size, current_size) =
            ((previous.image.width, previous.image.height), (current.image.width, current.image.height));
        if previous_size != current_size {
            return Err(EstimateError::SizeChanged { previous: previous_size, current: current_size });
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(EstimateError::MissingInput(format!("time step {dt_s} s")));
        }
        let camera = intrinsics(current)?;
        let measured = self.stepper.measure(previous, current, &camera, &self.ground, dt_s);
        self.last_error = measured.as_ref().err().map(|e| e.to_string());
        let measured = measured?;
        // The network's learnt translation observes the scale.
        Ok(motion_step(&measured.step, measured.covariance, true))
    }

    fn reset(&mut self) {
        self.stepper.reset();
    }

    /// The network is measured on pairs [`NETWORK_KEYFRAME_INTERVAL_S`] apart: its steps' errors
    /// hardly shrink with their length, so fewer, longer steps drift less, and 0.2 s is inside
    /// the strides it was trained on at any frame rate.
    fn preferred_keyframe_interval_s(&self) -> f64 {
        NETWORK_KEYFRAME_INTERVAL_S
    }

    fn set_mount(&mut self, base_from_camera: &Pose3) {
        self.ground = mount_ground(base_from_camera);
    }

    /// The network's learnt metric translation (or the depth model's depth through it).
    fn scale_source(&self) -> Option<ScaleSource> {
        Some(ScaleSource::NetworkPrior)
    }

    fn prior_diagnostics(&self) -> Vec<(String, String)> {
        let mut out = self.stepper.depth_diagnostics();
        if out.is_empty() {
            out.push(("depth_prior".into(), "road plane of the mount as configured".into()));
        }
        out.push(("network_step".into(), self.last_error.clone().unwrap_or_else(|| "measured".into())));
        out
    }
}
