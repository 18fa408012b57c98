//! Chains relative steps into `odom_from_base` and keeps its covariance honest.

use nalgebra::{Matrix3, Matrix3x4, Matrix4, Matrix6, Matrix6x4, Vector3, Vector4};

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
    /// `covariance` without the shared biases' part (what the steps chain).
    chained: Matrix6<f64>,
    /// The position's derivative by the shared biases after the step.
    bias_jacobian: Matrix3x4<f64>,
    /// [`PoseIntegrator::turned`] after the step.
    turned: Vector3<f64>,
}

/// The running pose of the base in the odometry frame.
#[derive(Debug, Clone)]
pub struct PoseIntegrator {
    odom_from_base: Pose3,
    /// The chained steps' covariance: each step's own error, independent of the others'.
    covariance: Matrix6<f64>,
    /// The errors every step shares ([`SharedBias`]).
    bias: SharedBias,
    /// The position's derivative by the shared biases (scale, pitch, yaw, turn): the sum of the
    /// steps' `[R·t, −R·[t]× y, −R·[t]× z, θ × R·t]`, `θ` [`Self::turned`] before the step.
    bias_jacobian: Matrix3x4<f64>,
    /// The rotation turned since the start across the optical axis, radians, in the odometry
    /// frame: the sum of the steps' `R·(ω − a·(a·ω))`, `ω` a step's rotation vector, `a` the
    /// optical axis. It is the orientation's derivative by the turn's relative error (a focal
    /// length scales the pan and tilt read from the flow, not the roll about the optical axis).
    turned: Vector3<f64>,
    /// The camera's optical axis in the base frame ([`Self::set_optical_axis`]).
    optical_axis: Vector3<f64>,
}

/// The shared scale error's standard deviation where nothing observes the metric scale (the
/// lengths an assumed speed's, [`super::platform::Platform::assumed_speed_m_s`]): as large as the
/// scale itself, so that the position's covariance along the path grows with the distance and
/// covers anything from standing still to four times the speed assumed inside 3σ.
pub const UNOBSERVED_SCALE_SIGMA: f64 = 1.0;

/// Standard deviations of the errors every step of a trajectory shares, which no step's own
/// covariance holds because they do not average out over steps: the position they move grows
/// with the distance driven, not with its square root.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SharedBias {
    /// Relative error of the metric scale (a camera height or a focal length assumed, not
    /// measured).
    pub scale: f64,
    /// Error of the direction of travel about the base's lateral axis, radians: a camera pitch
    /// the steps do not see, or the estimator's own bias; it lifts the path out of the road.
    pub pitch: f64,
    /// Error of the direction of travel about the base's up axis, radians.
    pub yaw: f64,
    /// Relative error of every step's turn across the optical axis (a wrong focal length scales
    /// the pan and tilt read from the flow as it scales the translation): the orientation
    /// drifts by this share of the rotation turned since the start about axes across the
    /// optical axis.
    pub turn: f64,
}

impl SharedBias {
    /// Both this and `other`, independent: each standard deviation added in quadrature.
    pub fn and(self, other: SharedBias) -> Self {
        SharedBias {
            scale: self.scale.hypot(other.scale),
            pitch: self.pitch.hypot(other.pitch),
            yaw: self.yaw.hypot(other.yaw),
            turn: self.turn.hypot(other.turn),
        }
    }

    /// Each standard deviation finite and non-negative (else 0).
    fn sanitized(self) -> Self {
        let clean = |v: f64| if v.is_finite() { v.max(0.0) } else { 0.0 };
        SharedBias { scale: clean(self.scale), pitch: clean(self.pitch), yaw: clean(self.yaw), turn: clean(self.turn) }
    }
}

impl Default for PoseIntegrator {
    fn default() -> Self {
        Self::new()
    }
}

impl PoseIntegrator {
    /// Starts at the odometry origin with a tiny covariance.
    pub fn new() -> Self {
        PoseIntegrator {
            odom_from_base: Pose3::identity(),
            covariance: Matrix6::identity() * VARIANCE_FLOOR,
            bias: SharedBias::default(),
            bias_jacobian: Matrix3x4::zeros(),
            turned: Vector3::zeros(),
            optical_axis: Vector3::x(),
        }
    }

    /// Every later step shares errors of these standard deviations: each step's translation
    /// `t` (base frame) is in truth `(1 + s)·t + [ε]× t`, `ε = (0, pitch, yaw)`, and its turn
    /// across the optical axis `(1 + τ)` times the one measured, with the same `s`, `ε` and `τ`
    /// throughout. The position's covariance then holds `J·diag(σ²)·Jᵀ`, `J` the sum of the steps'
    /// `[R·t, −R·[t]× y, −R·[t]× z, θ × R·t]` (for the scale alone `σ²·p·pᵀ`), and the
    /// orientation's `σ_τ²·θ·θᵀ`, `θ` the rotation turned across the optical axis before the
    /// step ([`Self::set_optical_axis`]).
    pub fn set_shared_bias(&mut self, bias: SharedBias) {
        self.bias = bias.sanitized();
    }

    /// Makes the shared biases' part so far a part of the chained covariance, and has the
    /// biases set from now on ([`Self::set_shared_bias`]) act on the later steps only: what the
    /// scale rested on changed (a focal length estimated where one had been assumed), so the
    /// distance driven before keeps the error it was driven with, independent of the new one.
    pub fn fold_shared_bias(&mut self) {
        self.covariance = self.covariance();
        self.bias_jacobian = Matrix3x4::zeros();
        self.turned = Vector3::zeros();
    }

    /// The camera looks along `axis` (base frame; default: ahead, x) from now on: a turn about
    /// it is read from the flow free of the focal length, a turn across it is scaled by the
    /// focal length's error ([`SharedBias::turn`]). A zero or non-finite axis is ignored.
    pub fn set_optical_axis(&mut self, axis: Vector3<f64>) {
        if let Some(unit) = axis.try_normalize(1e-9).filter(|a| a.iter().all(|v| v.is_finite())) {
            self.optical_axis = unit;
        }
    }

    /// `chained` with the shared biases' part, `jacobian` the position's derivative by them and
    /// `turned` the rotation turned across the optical axis since the start.
    fn published(&self, chained: &Matrix6<f64>, jacobian: &Matrix3x4<f64>, turned: &Vector3<f64>) -> Matrix6<f64> {
        let b = self.bias;
        let variances = Vector4::new(b.scale, b.pitch, b.yaw, b.turn).map(|sigma| sigma * sigma);
        // Position and orientation's derivatives by the biases; the orientation's by the turn's
        // error is the rotation turned across the optical axis.
        let mut full = Matrix6x4::zeros();
        full.fixed_view_mut::<3, 4>(0, 0).copy_from(jacobian);
        full.fixed_view_mut::<3, 1>(3, 3).copy_from(turned);
        sanitize(chained + full * Matrix4::from_diagonal(&variances) * full.transpose())
    }

    /// The current `odom_from_base`.
    pub fn odom_from_base(&self) -> Pose3 {
        self.odom_from_base
    }

    /// Covariance of (x, y, z, roll, pitch, yaw) of the pose, in the odometry frame.
    pub fn covariance(&self) -> Matrix6<f64> {
        self.published(&self.covariance, &self.bias_jacobian, &self.turned)
    }

    /// Back to the origin (the shared biases' standard deviations and the optical axis kept).
    pub fn reset(&mut self) {
        *self = PoseIntegrator { bias: self.bias, optical_axis: self.optical_axis, ..Self::new() };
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
        self.covariance = step.chained;
        self.bias_jacobian = step.bias_jacobian;
        self.turned = step.turned;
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
        let t = step.translation.vector;
        let chained = sanitize(compose_covariance(&self.covariance, step_covariance, &rotation, &t));
        let moved = rotation * t;
        let by_bias = Matrix3x4::from_columns(&[
            moved,
            rotation * -t.cross(&Vector3::y()),
            rotation * -t.cross(&Vector3::z()),
            self.turned.cross(&moved),
        ]);
        let bias_jacobian = self.bias_jacobian + by_bias;
        let turn = step.rotation.scaled_axis();
        let turned = self.turned + rotation * (turn - self.optical_axis * self.optical_axis.dot(&turn));
        Some(IntegratedStep {
            odom_from_base: next,
            covariance: self.published(&chained, &bias_jacobian, &turned),
            twist: BodyTwist { linear, angular, covariance: sanitize(step_covariance / (dt_s * dt_s)) },
            chained,
            bias_jacobian,
            turned,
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

/// The covariance of `pose · step` (first order, errors as odometry-frame perturbations of
/// position and rotation), `pose` of covariance `pose_covariance` with rotation `rotation`, the
/// step (translation `step_translation`) of covariance `step_covariance` in `pose`'s frame: the
/// pose's rotation error turns the step, so it moves the new position by `−[R·t]× δθ`; that is
/// how a heading error grows into a position error the farther the vehicle drives.
pub fn compose_covariance(
    pose_covariance: &Matrix6<f64>,
    step_covariance: &Matrix6<f64>,
    rotation: &Matrix3<f64>,
    step_translation: &Vector3<f64>,
) -> Matrix6<f64> {
    let mut carried = Matrix6::identity();
    carried.fixed_view_mut::<3, 3>(0, 3).copy_from(&(-(rotation * step_translation).cross_matrix()));
    carried * pose_covariance * carried.transpose() + rotate_blocks(step_covariance, rotation)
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
        // Covariance grew by the four steps, and by their headings' errors turning the later ones.
        assert!(integrator.covariance()[(0, 0)] > 4e-4);
    }

    #[test]
    fn a_heading_error_grows_into_a_position_error() {
        // Heading known to 0.01 rad, then 10 m straight ahead with a perfect step: 0.1 m sideways.
        let mut integrator = PoseIntegrator::new();
        let mut yaw_only = Matrix6::zeros();
        yaw_only[(5, 5)] = 1e-4;
        integrator.apply(&step(0.0, 0.0), &yaw_only, 0.1).unwrap();
        integrator.apply(&step(10.0, 0.0), &Matrix6::zeros(), 1.0).unwrap();
        let c = integrator.covariance();
        assert!((c[(1, 1)] - 1e-2).abs() < 1e-6, "{c}");
        assert!(c[(0, 0)] < 1e-6, "{c}");
        assert!((c[(1, 5)] - 1e-3).abs() < 1e-7, "{c}");
    }

    #[test]
    fn a_shared_scale_error_grows_with_the_distance() {
        let mut integrator = PoseIntegrator::new();
        integrator.set_shared_bias(SharedBias { scale: 0.05, ..SharedBias::default() });
        let mut translation_only = Matrix6::zeros();
        translation_only.fixed_view_mut::<3, 3>(0, 0).copy_from(&(Matrix3::identity() * 1e-6));
        for _ in 0..100 {
            integrator.apply(&step(1.0, 0.0), &translation_only, 0.1).unwrap();
        }
        // 100 m at 5 %: 5 m along, the steps' own 1e-6 each adding 1e-4 m² beside it.
        let c = integrator.covariance();
        assert!((c[(0, 0)].sqrt() - 5.0).abs() < 1e-3, "{c}");
        assert!(c[(1, 1)] < 1e-3, "{c}");
        integrator.reset();
        assert!(integrator.covariance()[(0, 0)] < 1e-6);
    }

    #[test]
    fn a_folded_scale_error_stays_with_the_path_driven_under_it() {
        // 100 m with the scale assumed (50 %), then it is measured (1 %) and 100 m more: the
        // first 100 m keep their 50 m, the next add their own 1 m (independent), where without
        // the fold the new 1 % would have stood for all 200 m (2 m).
        let mut integrator = PoseIntegrator::new();
        let zero = Matrix6::zeros();
        integrator.set_shared_bias(SharedBias { scale: 0.5, ..SharedBias::default() });
        for _ in 0..100 {
            integrator.apply(&step(1.0, 0.0), &zero, 0.1).unwrap();
        }
        integrator.fold_shared_bias();
        integrator.set_shared_bias(SharedBias { scale: 0.01, ..SharedBias::default() });
        for _ in 0..100 {
            integrator.apply(&step(1.0, 0.0), &zero, 0.1).unwrap();
        }
        let c = integrator.covariance();
        assert!((c[(0, 0)] - (50f64.powi(2) + 1.0)).abs() < 1e-3, "{c}");
    }

    #[test]
    fn a_shared_pitch_error_lifts_the_path_by_the_distance_driven() {
        // Out 50 m, a U-turn, back 50 m: 0.01 rad of pitch bias lifts the end by 1 m (it rides
        // with the base, so it does not cancel), while the position's own error is ~0.
        let mut integrator = PoseIntegrator::new();
        integrator.set_shared_bias(SharedBias { pitch: 0.01, ..SharedBias::default() });
        let zero = Matrix6::zeros();
        integrator.apply(&step(50.0, std::f64::consts::PI), &zero, 1.0).unwrap();
        integrator.apply(&step(50.0, 0.0), &zero, 1.0).unwrap();
        let c = integrator.covariance();
        assert!((c[(2, 2)].sqrt() - 1.0).abs() < 1e-6, "{c}");
        assert!(c[(0, 0)] < 1e-6 && c[(1, 1)] < 1e-6, "{c}");
    }

    #[test]
    fn a_shared_turn_error_grows_with_the_rotation_across_the_optical_axis() {
        // A quarter turn left, then 10 m ahead, the turns read 10 % wrong: the heading is off by
        // 0.157 rad, which puts the end 1.57 m sideways.
        let mut integrator = PoseIntegrator::new();
        integrator.set_shared_bias(SharedBias { turn: 0.1, ..SharedBias::default() });
        let zero = Matrix6::zeros();
        let quarter = std::f64::consts::FRAC_PI_2;
        integrator.apply(&step(0.0, quarter), &zero, 1.0).unwrap();
        integrator.apply(&step(10.0, 0.0), &zero, 1.0).unwrap();
        let c = integrator.covariance();
        assert!((c[(5, 5)].sqrt() - 0.1 * quarter).abs() < 1e-6, "{c}");
        assert!((c[(0, 0)].sqrt() - quarter).abs() < 1e-6, "{c}");
        assert!(c[(3, 3)] < 2e-9 && c[(4, 4)] < 2e-9, "{c}");
        // A tilt is read through the focal length as a pan is (a hand-held camera looking up).
        let mut tilted = PoseIntegrator::new();
        tilted.set_shared_bias(SharedBias { turn: 0.1, ..SharedBias::default() });
        let up = Pose3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(0.0, -0.5, 0.0));
        tilted.apply(&up, &zero, 1.0).unwrap();
        assert!((tilted.covariance()[(4, 4)].sqrt() - 0.05).abs() < 1e-6);
        // A roll about the optical axis is not: the focal length does not scale it.
        let mut rolled = PoseIntegrator::new();
        rolled.set_shared_bias(SharedBias { turn: 0.1, ..SharedBias::default() });
        let roll = Pose3::from_parts(Translation3::identity(), UnitQuaternion::from_euler_angles(0.5, 0.0, 0.0));
        rolled.apply(&roll, &zero, 1.0).unwrap();
        assert!(rolled.covariance().fixed_view::<3, 3>(3, 3).norm() < 1e-8);
        // A camera looking up (optical axis the base's z): a turn about z is its roll.
        rolled.reset();
        rolled.set_optical_axis(Vector3::z());
        rolled.apply(&step(0.0, 0.5), &zero, 1.0).unwrap();
        assert!(rolled.covariance().fixed_view::<3, 3>(3, 3).norm() < 1e-8);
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
