//! Chains relative steps into `odom_from_base` and keeps its covariance honest.

use nalgebra::{Matrix3, Matrix6, Vector3};

use super::geometry::{is_finite, Pose3};

/// Covariance added to the pose when a step is missing (gap or tracking failure), per second of
/// the missing interval: (metres/s)² for translation, (rad/s)² for rotation. Chosen for a car: up
/// to 30 m/s and 0.5 rad/s of unobserved motion.
const MISSING_TRANSLATION_RATE: f64 = 30.0;
const MISSING_ROTATION_RATE: f64 = 0.5;
/// Variance floor so that no published covariance is ever zero.
const VARIANCE_FLOOR: f64 = 1e-9;
/// Variances above this are clamped (the pose is then effectively unknown).
const VARIANCE_CEILING: f64 = 1e6;

/// A body-frame velocity with covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyTwist {
    /// Linear velocity in the base frame, m/s.
    pub linear: Vector3<f64>,
    /// Angular velocity in the base frame, rad/s.
    pub angular: Vector3<f64>,
    /// Covariance of (linear, angular).
    pub covariance: Matrix6<f64>,
}

impl BodyTwist {
    /// A velocity that is not known at all.
    pub fn unknown() -> Self {
        BodyTwist {
            linear: Vector3::zeros(),
            angular: Vector3::zeros(),
            covariance: Matrix6::identity() * VARIANCE_CEILING,
        }
    }
}

/// A pose after one step, as [`PoseIntegrator::preview`] gives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegratedStep {
    /// `odom_from_base` after the step.
    pub odom_from_base: Pose3,
    /// Its covariance (x, y, z, roll, pitch, yaw) in the odometry frame.
    pub covariance: Matrix6<f64>,
    /// The body twist over the step.
    pub twist: BodyTwist,
}

/// The running pose of the base in the odometry frame.
#[derive(Debug, Clone)]
pub struct PoseIntegrator {
    odom_from_base: Pose3,
    covariance: Matrix6<f64>,
}

impl Default for PoseIntegrator {
    fn default() -> Self {
        Self::new()
    }
}

impl PoseIntegrator {
    /// Starts at the odometry origin with a tiny covariance.
    pub fn new() -> Self {
        PoseIntegrator { odom_from_base: Pose3::identity(), covariance: Matrix6::identity() * VARIANCE_FLOOR }
    }

    /// The current `odom_from_base`.
    pub fn odom_from_base(&self) -> Pose3 {
        self.odom_from_base
    }

    /// Covariance of (x, y, z, roll, pitch, yaw) of the pose, in the odometry frame.
    pub fn covariance(&self) -> Matrix6<f64> {
        self.covariance
    }

    /// Back to the origin.
    pub fn reset(&mut self) {
        *self = Self::new();
    }

    /// Applies a step `base_previous_from_base_current` with its covariance (in the previous base
    /// frame) and returns the body twist over `dt_s`. A non-finite step is refused (`None`) and
    /// the pose is left as it was.
    pub fn apply(&mut self, step: &Pose3, step_covariance: &Matrix6<f64>, dt_s: f64) -> Option<BodyTwist> {
        let preview = self.preview(step, step_covariance, dt_s)?;
        self.accept(&preview);
        Some(preview.twist)
    }

    /// Moves the pose to a step [`preview`](Self::preview) gave (from the current pose).
    pub fn accept(&mut self, step: &IntegratedStep) {
        self.odom_from_base = step.odom_from_base;
        self.covariance = step.covariance;
    }

    /// What [`apply`](Self::apply) would give, without moving the pose: the pose and covariance
    /// after `step`, and the body twist over `dt_s`. `None` for a non-finite step.
    pub fn preview(&self, step: &Pose3, step_covariance: &Matrix6<f64>, dt_s: f64) -> Option<IntegratedStep> {
        if !is_finite(step) || step_covariance.iter().any(|v| !v.is_finite()) || dt_s.is_nan() || dt_s <= 0.0 {
            return None;
        }
        let rotation = self.odom_from_base.rotation.to_rotation_matrix().into_inner();
        let mut next = self.odom_from_base * step;
        if !is_finite(&next) {
            return None;
        }
        next.rotation.renormalize();
        let linear = step.translation.vector / dt_s;
        let angular = step.rotation.scaled_axis() / dt_s;
        Some(IntegratedStep {
            odom_from_base: next,
            covariance: sanitize(self.covariance + rotate_blocks(step_covariance, &rotation)),
            twist: BodyTwist { linear, angular, covariance: sanitize(step_covariance / (dt_s * dt_s)) },
        })
    }

    /// The base frame is now `old_base_from_new_base` from the one the pose was of (the camera's
    /// mount re-measured): the pose becomes the new base's. Its covariance, in the odometry
    /// frame, stays (the rebase is exact).
    pub fn rebase(&mut self, old_base_from_new_base: &Pose3) {
        let mut rebased = self.odom_from_base * old_base_from_new_base;
        if is_finite(&rebased) {
            rebased.rotation.renormalize();
            self.odom_from_base = rebased;
        }
    }

    /// Holds the pose over an interval with no measurement and grows the covariance by what the
    /// vehicle could have moved in `dt_s` seconds.
    pub fn hold(&mut self, dt_s: f64) {
        let dt = if dt_s.is_finite() { dt_s.abs() } else { VARIANCE_CEILING };
        let mut added = Matrix6::zeros();
        for i in 0..3 {
            added[(i, i)] = (MISSING_TRANSLATION_RATE * dt).powi(2);
            added[(i + 3, i + 3)] = (MISSING_ROTATION_RATE * dt).powi(2);
        }
        self.covariance = sanitize(self.covariance + added);
    }
}

/// `diag(R, R) · C · diag(R, R)ᵀ`: re-expresses a (translation, rotation) covariance in a rotated
/// frame.
pub fn rotate_blocks(covariance: &Matrix6<f64>, rotation: &Matrix3<f64>) -> Matrix6<f64> {
    let mut big = Matrix6::zeros();
    big.fixed_view_mut::<3, 3>(0, 0).copy_from(rotation);
    big.fixed_view_mut::<3, 3>(3, 3).copy_from(rotation);
    big * covariance * big.transpose()
}

/// Symmetric, finite, diagonal within `[floor, ceiling]`.
fn sanitize(covariance: Matrix6<f64>) -> Matrix6<f64> {
    let mut c = (covariance + covariance.transpose()) * 0.5;
    for v in c.iter_mut() {
        if !v.is_finite() {
            *v = 0.0;
        }
    }
    for i in 0..6 {
        c[(i, i)] = c[(i, i)].clamp(VARIANCE_FLOOR, VARIANCE_CEILING);
    }
    c
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn step(forward: f64, yaw: f64) -> Pose3 {
        Pose3::from_parts(Translation3::new(forward, 0.0, 0.0), UnitQuaternion::from_euler_angles(0.0, 0.0, yaw))
    }

    #[test]
    fn chains_steps_and_reports_twist() {
        let mut integrator = PoseIntegrator::new();
        let cov = Matrix6::identity() * 1e-4;
        let quarter = std::f64::consts::FRAC_PI_2;
        for _ in 0..4 {
            let twist = integrator.apply(&step(1.0, quarter), &cov, 0.5).unwrap();
            assert!((twist.linear.x - 2.0).abs() < 1e-12);
            assert!((twist.angular.z - quarter / 0.5).abs() < 1e-12);
        }
        // Four 1 m steps each followed by a left quarter turn close a square.
        let pose = integrator.odom_from_base();
        assert!(pose.translation.vector.norm() < 1e-9, "{pose:?}");
        assert!(pose.rotation.angle() < 1e-9);
        // Covariance grew by the four steps.
        assert!((integrator.covariance()[(0, 0)] - 4e-4).abs() < 1e-9);
    }

    #[test]
    fn refuses_non_finite_steps() {
        let mut integrator = PoseIntegrator::new();
        let bad = Pose3::from_parts(Translation3::new(f64::NAN, 0.0, 0.0), UnitQuaternion::identity());
        assert!(integrator.apply(&bad, &Matrix6::identity(), 0.1).is_none());
        assert!(integrator.apply(&step(1.0, 0.0), &(Matrix6::identity() * f64::INFINITY), 0.1).is_none());
        assert!(integrator.apply(&step(1.0, 0.0), &Matrix6::identity(), 0.0).is_none());
        assert_eq!(integrator.odom_from_base(), Pose3::identity());
    }

    #[test]
    fn hold_inflates_and_never_zero() {
        let mut integrator = PoseIntegrator::new();
        assert!(integrator.covariance().diagonal().iter().all(|v| *v > 0.0));
        integrator.hold(2.0);
        assert!((integrator.covariance()[(0, 0)] - 3600.0).abs() < 1e-3);
        integrator.hold(f64::INFINITY);
        assert!(integrator.covariance().iter().all(|v| v.is_finite()));
    }
}
