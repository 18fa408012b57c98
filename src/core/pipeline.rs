//! The core pipeline: clock → estimator → integrator, one frame at a time.
//!
//! Each frame is measured from the last keyframe, not from the frame before it: an estimator
//! that is most accurate over a longer interval than the camera's frame time (the network, at
//! 0.2 s) then gets that interval at any frame rate, and only keyframe steps accumulate drift.
//! Frames between keyframes are published at the keyframe's pose composed with their step.

use std::ops::AddAssign;

use nalgebra::{Matrix6, UnitQuaternion, Vector3};

use super::clock::{ClockEvent, ClockPolicy, FrameClock};
use super::estimator::{MotionEstimator, MotionStep};
use super::frame::Frame;
use super::geometry::Pose3;
use super::integrator::{rotate_blocks, BodyTwist, PoseIntegrator, SharedBias};
use super::platform::Platform;
use super::scale_prior::ScalePrior;

/// How well the pipeline is tracking, as reported with every output.
#[derive(Debug, Clone, PartialEq)]
pub enum Tracking {
    /// The first frame of a trajectory: the pose is the origin.
    Initializing,
    /// The step was measured.
    Ok,
    /// No step could be measured for this frame; the pose is held and its covariance inflated.
    Degraded(String),
    /// The step measured was faster than the platform goes: it was limited to the platform's
    /// speed and the length measured added to its standard deviation along it.
    Implausible(String),
}

/// One output of the pipeline: the pose at the stamp of the frame that produced it.
#[derive(Debug, Clone, PartialEq)]
pub struct PoseOutput {
    /// Stamp of the input frame, nanoseconds.
    pub stamp_ns: i64,
    /// Pose of the base in the odometry frame.
    pub odom_from_base: Pose3,
    /// Covariance of the pose (x, y, z, roll, pitch, yaw) in the odometry frame.
    pub pose_covariance: Matrix6<f64>,
    /// Velocity of the base in the base frame.
    pub twist: BodyTwist,
    /// Tracking state.
    pub tracking: Tracking,
    /// What the clock made of the stamp.
    pub clock_event: ClockEvent,
    /// Estimator's confidence in the metric scale of the last step, `[0, 1]`.
    pub scale_confidence: f64,
    /// True when this output starts a new trajectory (first frame or after a reset).
    pub trajectory_started: bool,
}

/// Why a frame produced no output.
#[derive(Debug, Clone, PartialEq)]
pub enum DropReason {
    /// Its stamp was not after the previous one.
    NonMonotonicStamp {
        /// Seconds since the previous accepted frame (≤ 0).
        dt_s: f64,
    },
}

impl std::fmt::Display for DropReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            DropReason::NonMonotonicStamp { dt_s } => {
                write!(f, "stamp is {:.6} s after the previous frame (not increasing)", dt_s)
            }
        }
    }
}

/// Counters of what went through the pipeline. `frames_in = outputs + dropped` always.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PipelineCounters {
    /// Frames given to [`Pipeline::process`].
    pub frames_in: u64,
    /// Frames that produced a pose.
    pub outputs: u64,
    /// Frames dropped with a reason.
    pub dropped: u64,
    /// Gaps in the stamps longer than the limit.
    pub gaps: u64,
    /// Trajectory restarts (backward jumps and explicit resets).
    pub resets: u64,
    /// Frames whose step could not be measured.
    pub estimate_failures: u64,
    /// Steps faster than the platform goes, limited to its speed.
    pub implausible_steps: u64,
}

/// Frames in, poses out.
pub struct Pipeline<E: MotionEstimator> {
    clock: FrameClock,
    estimator: E,
    /// The mount as given.
    mount_given: Pose3,
    /// The mount the steps are turned into base motion with: the given one turned by the yaw
    /// the estimator measures ([`MotionEstimator::mount_yaw_correction_deg`]).
    base_from_camera: Pose3,
    /// That yaw, degrees.
    mount_yaw_correction_deg: f64,
    integrator: PoseIntegrator,
    /// The frame every new frame is measured from; the integrator holds its pose.
    keyframe: Option<Frame>,
    /// The interval asked for ([`Self::set_keyframe_interval`]), before the gap limit.
    requested_keyframe_interval_s: f64,
    /// [`Self::set_scale_prior`].
    scale_prior: ScalePrior,
    /// The shared errors last taken from it (what the scale rested on then).
    prior_bias: Option<SharedBias>,
    /// [`Self::set_platform`].
    platform: Platform,
    counters: PipelineCounters,
}

impl<E: MotionEstimator> Pipeline<E> {
    /// A pipeline for a camera mounted at `base_from_camera` (optical frame).
    /// Keyframes are the estimator's preferred interval apart
    /// ([`MotionEstimator::preferred_keyframe_interval_s`]).
    pub fn new(estimator: E, base_from_camera: Pose3, clock_policy: ClockPolicy) -> Self {
        let keyframe_interval_s = estimator.preferred_keyframe_interval_s();
        let mut pipeline = Pipeline {
            clock: FrameClock::new(clock_policy),
            estimator,
            mount_given: base_from_camera,
            base_from_camera,
            mount_yaw_correction_deg: 0.0,
            integrator: PoseIntegrator::new(),
            keyframe: None,
            requested_keyframe_interval_s: 0.0,
            scale_prior: ScalePrior::default(),
            prior_bias: None,
            platform: Platform::default(),
            counters: PipelineCounters::default(),
        };
        pipeline.set_keyframe_interval(keyframe_interval_s);
        pipeline
    }

    /// Sets the time between keyframes, seconds (0: every frame). Limited to half the clock's
    /// gap limit, so that a frame is never measured across a gap; non-finite or negative: 0.
    pub fn set_keyframe_interval(&mut self, seconds: f64) {
        self.requested_keyframe_interval_s = if seconds.is_finite() && seconds > 0.0 { seconds } else { 0.0 };
    }

    /// The camera is mounted at `base_from_camera` from now on (a mount learnt after start, from
    /// TF): later steps are turned into base motion with it, and the estimator's mount priors
    /// follow ([`MotionEstimator::set_mount`]). Poses so far stay as they are.
    pub fn set_mount(&mut self, base_from_camera: Pose3) {
        self.mount_given = base_from_camera;
        self.base_from_camera = base_from_camera;
        self.mount_yaw_correction_deg = 0.0;
        self.estimator.set_mount(&base_from_camera);
    }

    /// What the scale rests on outside the estimator — the camera height (or the depth
    /// camera, where its depths hold the scale) and the focal length
    /// ([`ScalePrior::shared_bias`]) — whose errors all steps share, and which the pose
    /// covariance carries with the estimator's own ([`MotionEstimator::shared_bias`], added in
    /// quadrature; [`PoseIntegrator::set_shared_bias`]).
    pub fn set_scale_prior(&mut self, prior: ScalePrior) {
        self.scale_prior = prior;
    }

    /// What the scale rests on changed (the intrinsics' source: a focal length estimated where
    /// one was assumed, a CameraInfo arriving): the path so far keeps the shared errors it was
    /// measured with, and the biases set from now on act on the later steps only
    /// ([`PoseIntegrator::fold_shared_bias`]).
    pub fn fold_shared_bias(&mut self) {
        self.integrator.fold_shared_bias();
    }

    /// What carries the camera: a step faster than it goes is limited to its speed, its
    /// covariance widened along it by the length measured, and the output says so
    /// ([`Tracking::Implausible`]).
    pub fn set_platform(&mut self, platform: Platform) {
        self.platform = platform;
        self.estimator.set_platform(platform);
    }

    /// The camera mount in use (`base_from_camera`, optical frame): the one given, turned about
    /// the base's up axis by the yaw the estimator measures where it measures one
    /// ([`Self::mount_yaw_correction_deg`]).
    pub fn base_from_camera(&self) -> &Pose3 {
        &self.base_from_camera
    }

    /// How far the mount in use is turned from the one given, degrees about the base's up axis
    /// (positive: to the left).
    pub fn mount_yaw_correction_deg(&self) -> f64 {
        self.mount_yaw_correction_deg
    }

    /// Takes up the yaw the estimator measures the camera turned by on its mount: the pose
    /// so far is re-expressed in the base frame of the turned mount, the camera kept where it
    /// is (its base then turns by the change, and moves where the camera is not above the
    /// base's origin), so that later steps are base motion of the vehicle the camera is on.
    fn follow_measured_mount(&mut self) {
        let yaw = self.estimator.mount_yaw_correction_deg();
        if !yaw.is_finite() || yaw == self.mount_yaw_correction_deg {
            return;
        }
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw.to_radians());
        let turned = Pose3::from_parts(self.mount_given.translation, turn * self.mount_given.rotation);
        self.integrator.rebase(&(self.base_from_camera * turned.inverse()));
        self.base_from_camera = turned;
        self.mount_yaw_correction_deg = yaw;
    }

    /// The time between keyframes in force, seconds.
    pub fn keyframe_interval_s(&self) -> f64 {
        self.requested_keyframe_interval_s.min(0.5 * self.clock.policy().max_gap_s)
    }

    /// The counters so far.
    pub fn counters(&self) -> PipelineCounters {
        self.counters
    }

    /// The estimator (for its diagnostics).
    pub fn estimator(&self) -> &E {
        &self.estimator
    }

    /// Whether every one of `stamps`, taken in this order after the frames so far, would be an
    /// ordinary step of the clock: none dropped, no gap, no reset, no start. The live-rate policy
    /// skips frames only then, so that every other frame keeps its own outcome.
    pub fn steps_in_order(&self, stamps: impl IntoIterator<Item = i64>) -> bool {
        let mut clock = self.clock.clone();
        stamps.into_iter().all(|stamp| matches!(clock.observe(stamp), ClockEvent::Step { .. }))
    }

    /// Changes the clock policy at run time.
    pub fn set_clock_policy(&mut self, policy: ClockPolicy) {
        self.clock.set_policy(policy);
    }

    /// Restarts the trajectory at the origin with the next frame.
    pub fn reset(&mut self) {
        self.clock.reset();
        self.integrator.reset();
        self.estimator.reset();
        self.keyframe = None;
        self.counters.resets += 1;
    }

    /// Processes one frame.
    pub fn process(&mut self, frame: Frame) -> Result<PoseOutput, DropReason> {
        self.counters.frames_in += 1;
        let event = self.clock.observe(frame.stamp_ns);
        let stamp_ns = frame.stamp_ns;
        let output = match event {
            ClockEvent::NonMonotonic { dt_s } => {
                self.counters.dropped += 1;
                return Err(DropReason::NonMonotonicStamp { dt_s });
            }
            ClockEvent::Start => self.start(frame, event),
            ClockEvent::BackwardReset { .. } => {
                self.integrator.reset();
                self.estimator.reset();
                self.counters.resets += 1;
                self.start(frame, event)
            }
            ClockEvent::Gap { dt_s } => {
                self.counters.gaps += 1;
                self.integrator.hold(self.seconds_since_keyframe(stamp_ns).unwrap_or(dt_s));
                self.keyframe = Some(frame);
                let reason = format!("{dt_s:.3} s gap in the stamps: motion across it is unknown");
                self.held(stamp_ns, event, reason)
            }
            ClockEvent::Step { dt_s } => self.step(frame, event, dt_s),
        };
        self.counters.outputs += 1;
        Ok(output)
    }

    fn start(&mut self, frame: Frame, event: ClockEvent) -> PoseOutput {
        let stamp_ns = frame.stamp_ns;
        self.keyframe = Some(frame);
        PoseOutput {
            stamp_ns,
            odom_from_base: self.integrator.odom_from_base(),
            pose_covariance: self.integrator.covariance(),
            twist: BodyTwist::unknown(),
            tracking: Tracking::Initializing,
            clock_event: event,
            scale_confidence: 0.0,
            trajectory_started: true,
        }
    }

    fn held(&self, stamp_ns: i64, event: ClockEvent, reason: String) -> PoseOutput {
        PoseOutput {
            stamp_ns,
            odom_from_base: self.integrator.odom_from_base(),
            pose_covariance: self.integrator.covariance(),
            twist: BodyTwist::unknown(),
            tracking: Tracking::Degraded(reason),
            clock_event: event,
            scale_confidence: 0.0,
            trajectory_started: false,
        }
    }

    fn seconds_since_keyframe(&self, stamp_ns: i64) -> Option<f64> {
        self.keyframe.as_ref().map(|k| (stamp_ns - k.stamp_ns) as f64 * 1e-9)
    }

    /// Measures `frame` from the keyframe (`dt_s`: seconds since the previous frame).
    fn step(&mut self, frame: Frame, event: ClockEvent, dt_s: f64) -> PoseOutput {
        let stamp_ns = frame.stamp_ns;
        let since_keyframe_s = self.seconds_since_keyframe(stamp_ns).unwrap_or(dt_s);
        let measured = match self.keyframe.as_ref() {
            Some(keyframe) => self.estimator.estimate(keyframe, &frame, since_keyframe_s).map_err(|e| e.to_string()),
            None => Err("no previous frame".to_string()),
        };
        self.follow_measured_mount();
        // Half a frame of slack, so that stamp jitter does not skip a keyframe.
        let becomes_keyframe = since_keyframe_s + 0.5 * dt_s >= self.keyframe_interval_s();
        // Where the scale's cue changed (measured depths for the camera height, or back), the
        // path so far keeps the shared errors it was measured with.
        let prior_bias = self.scale_prior.shared_bias(self.estimator.scale_source());
        if self.prior_bias.is_some_and(|before| before != prior_bias) {
            self.integrator.fold_shared_bias();
        }
        self.prior_bias = Some(prior_bias);
        self.integrator.set_shared_bias(self.estimator.shared_bias().and(prior_bias));
        self.integrator.set_optical_axis(self.base_from_camera.rotation * Vector3::z());
        let mut implausible = None;
        let applied = measured.and_then(|step| {
            let (mut base_step, mut base_covariance) = self.to_base(&step);
            implausible = limit_speed(&mut base_step, &mut base_covariance, since_keyframe_s, self.platform);
            self.integrator
                .preview(&base_step, &base_covariance, since_keyframe_s)
                .map(|integrated| (integrated, step.scale_confidence))
                .ok_or_else(|| "estimator returned a non-finite step".to_string())
        });
        match applied {
            Ok((integrated, scale_confidence)) => {
                let tracking = match implausible {
                    Some(why) => {
                        self.counters.implausible_steps += 1;
                        Tracking::Implausible(why)
                    }
                    None => Tracking::Ok,
                };
                if becomes_keyframe {
                    self.integrator.accept(&integrated);
                    self.keyframe = Some(frame);
                }
                PoseOutput {
                    stamp_ns,
                    odom_from_base: integrated.odom_from_base,
                    pose_covariance: integrated.covariance,
                    twist: integrated.twist,
                    tracking,
                    clock_event: event,
                    scale_confidence: scale_confidence.clamp(0.0, 1.0),
                    trajectory_started: false,
                }
            }
            Err(reason) => {
                // The motion since the keyframe is unknown: hold, and measure from this frame.
                self.counters.estimate_failures += 1;
                self.integrator.hold(since_keyframe_s);
                self.keyframe = Some(frame);
                self.held(stamp_ns, event, reason)
            }
        }
    }

    /// Re-expresses a camera step in the base frame.
    fn to_base(&self, step: &MotionStep) -> (Pose3, Matrix6<f64>) {
        let base_step = self.base_from_camera * step.previous_from_current * self.base_from_camera.inverse();
        let rotation = self.base_from_camera.rotation.to_rotation_matrix().into_inner();
        (base_step, rotate_blocks(&step.covariance, &rotation))
    }
}

/// Limits a base step faster than `platform` goes over `dt_s` to its speed; the estimator is then
/// out of its domain and its length is no evidence of itself, so the length it measured is added
/// to the step's standard deviation along it (the covariance covers anything from standing
/// still to what was claimed). Why, when it was limited.
fn limit_speed(step: &mut Pose3, covariance: &mut Matrix6<f64>, dt_s: f64, platform: Platform) -> Option<String> {
    let t = step.translation.vector;
    let (length, bound) = (t.norm(), platform.max_speed_m_s() * dt_s);
    if length.is_nan() || length <= bound || dt_s <= 0.0 {
        return None;
    }
    let along = t / length;
    step.translation.vector = along * bound;
    covariance.fixed_view_mut::<3, 3>(0, 0).add_assign(&(along * along.transpose() * length * length));
    Some(format!(
        "step of {:.1} m/s is faster than a {} goes ({:.0} m/s): limited to it, {length:.2} m added to its sigma along it",
        length / dt_s,
        platform.name(),
        platform.max_speed_m_s()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::estimator::EstimateError;
    use crate::core::frame::GrayImage;
    use crate::core::geometry::CameraMount;
    use nalgebra::{Translation3, UnitQuaternion};

    /// Test double: the camera moves 1 m along its optical axis per second.
    struct ForwardOneMetrePerSecond;

    impl MotionEstimator for ForwardOneMetrePerSecond {
        fn name(&self) -> &str {
            "test-forward"
        }
        fn estimate(&mut self, _: &Frame, current: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
            if current.image.pixels[0] == 0 {
                return Err(EstimateError::TrackingFailed("black frame".into()));
            }
            Ok(MotionStep {
                previous_from_current: Pose3::from_parts(Translation3::new(0.0, 0.0, dt_s), UnitQuaternion::identity()),
                covariance: Matrix6::identity() * 1e-4,
                scale_confidence: 0.9,
            })
        }
    }

    fn frame(stamp_ms: i64, value: u8) -> Frame {
        Frame {
            stamp_ns: stamp_ms * 1_000_000,
            image: GrayImage::new(2, 2, vec![value; 4]).unwrap(),
            camera: None,
            depth: None,
        }
    }

    fn pipeline() -> Pipeline<ForwardOneMetrePerSecond> {
        let mount = CameraMount::forward_at_height(1.5);
        Pipeline::new(
            ForwardOneMetrePerSecond,
            mount.base_from_camera(),
            ClockPolicy { max_gap_s: 0.5, backward_reset_s: 1.0 },
        )
    }

    #[test]
    fn camera_forward_is_base_forward() {
        let mut p = pipeline();
        assert_eq!(p.process(frame(0, 9)).unwrap().tracking, Tracking::Initializing);
        let mut last = None;
        for i in 1..=10 {
            last = Some(p.process(frame(i * 100, 9)).unwrap());
        }
        let out = last.unwrap();
        assert_eq!(out.tracking, Tracking::Ok);
        assert!((out.odom_from_base.translation.vector - nalgebra::Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-9);
        assert!((out.twist.linear.x - 1.0).abs() < 1e-9);
        assert_eq!(out.stamp_ns, 1_000_000_000);
    }

    /// Test double: the camera moves along its optical axis at this speed, m/s.
    struct Forward(f64);

    impl MotionEstimator for Forward {
        fn name(&self) -> &str {
            "test-forward-at"
        }
        fn estimate(&mut self, _: &Frame, _: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
            Ok(MotionStep {
                previous_from_current: Pose3::from_parts(
                    Translation3::new(0.0, 0.0, self.0 * dt_s),
                    UnitQuaternion::identity(),
                ),
                covariance: Matrix6::identity() * 1e-4,
                scale_confidence: 0.9,
            })
        }
    }

    #[test]
    fn a_step_faster_than_the_platform_goes_is_limited_widened_and_reported() {
        let mount = CameraMount::forward_at_height(1.5).base_from_camera();
        let mut p = Pipeline::new(Forward(14.0), mount, ClockPolicy::default());
        p.set_platform(Platform::Handheld);
        p.process(frame(0, 9)).unwrap();
        let out = p.process(frame(100, 9)).unwrap();
        // 1.4 m in 0.1 s: a hand-held camera goes 0.5 m at most; the 1.4 m claimed become sigma.
        assert!(matches!(&out.tracking, Tracking::Implausible(why) if why.contains("handheld")), "{:?}", out.tracking);
        assert!((out.odom_from_base.translation.x - 0.5).abs() < 1e-9);
        assert!(out.pose_covariance[(0, 0)] >= 1.4 * 1.4, "{}", out.pose_covariance);
        assert!(out.pose_covariance[(1, 1)] < 1e-3);
        assert_eq!(p.counters().implausible_steps, 1);
        // A car may go that fast.
        let mut car = Pipeline::new(Forward(14.0), mount, ClockPolicy::default());
        car.process(frame(0, 9)).unwrap();
        let out = car.process(frame(100, 9)).unwrap();
        assert_eq!(out.tracking, Tracking::Ok);
        assert!((out.odom_from_base.translation.x - 1.4).abs() < 1e-9);
    }

    /// Test double: the camera sits at z = t² metres at t seconds, and it prefers 0.2 s
    /// keyframes. It records the pairs of stamps it was asked about.
    struct Accelerating {
        pairs: Vec<(i64, i64)>,
    }

    impl MotionEstimator for Accelerating {
        fn name(&self) -> &str {
            "test-accelerating"
        }
        fn estimate(&mut self, previous: &Frame, current: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
            self.pairs.push((previous.stamp_ns, current.stamp_ns));
            let (a, b) = (previous.stamp_ns as f64 * 1e-9, current.stamp_ns as f64 * 1e-9);
            assert!((b - a - dt_s).abs() < 1e-12, "dt_s is the time since the keyframe");
            if current.image.pixels[0] == 0 {
                return Err(EstimateError::TrackingFailed("black frame".into()));
            }
            Ok(MotionStep {
                previous_from_current: Pose3::from_parts(
                    Translation3::new(0.0, 0.0, b * b - a * a),
                    UnitQuaternion::identity(),
                ),
                covariance: Matrix6::identity() * 1e-4,
                scale_confidence: 0.9,
            })
        }
        fn preferred_keyframe_interval_s(&self) -> f64 {
            0.2
        }
    }

    /// Test double: a camera yawed 10° to the left on a vehicle driving straight at 1 m/s, its
    /// mount declared along the vehicle's axis; from the fifth step on it says it has measured
    /// the yaw.
    struct YawedCamera {
        steps: usize,
    }

    const TRUE_YAW_DEG: f64 = 10.0;

    fn yawed_mount() -> Pose3 {
        CameraMount { yaw: TRUE_YAW_DEG.to_radians(), ..CameraMount::forward_at_height(1.5) }.base_from_camera()
    }

    impl MotionEstimator for YawedCamera {
        fn name(&self) -> &str {
            "test-yawed"
        }
        fn estimate(&mut self, _: &Frame, _: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
            self.steps += 1;
            let base_step = Pose3::from_parts(Translation3::new(dt_s, 0.0, 0.0), UnitQuaternion::identity());
            Ok(MotionStep {
                previous_from_current: yawed_mount().inverse() * base_step * yawed_mount(),
                covariance: Matrix6::identity() * 1e-4,
                scale_confidence: 0.9,
            })
        }
        fn mount_yaw_correction_deg(&self) -> f64 {
            if self.steps >= 5 {
                TRUE_YAW_DEG
            } else {
                0.0
            }
        }
    }

    #[test]
    fn a_measured_mount_yaw_turns_the_base_and_keeps_the_camera_where_it_is() {
        let declared = CameraMount::forward_at_height(1.5).base_from_camera();
        let mut p = Pipeline::new(YawedCamera { steps: 0 }, declared, ClockPolicy::default());
        p.set_keyframe_interval(0.0);
        for i in 0..=10 {
            let out = p.process(frame(i * 100, 9)).unwrap();
            let t = i as f64 * 0.1;
            // The camera, through the mount in use, is where it truly is at every frame.
            let camera = declared.inverse() * out.odom_from_base * p.base_from_camera();
            let truth = yawed_mount().inverse()
                * Pose3::from_parts(Translation3::new(t, 0.0, 0.0), UnitQuaternion::identity())
                * yawed_mount();
            assert!((camera.translation.vector - truth.translation.vector).norm() < 1e-9, "{i}: {camera:?}");
            assert!(camera.rotation.angle_to(&truth.rotation) < 1e-9, "{i}");
            let heading = out.odom_from_base.rotation.euler_angles().2.to_degrees();
            if i == 0 {
                continue;
            }
            if i < 5 {
                // As declared: the base faces the camera's way and moves 10° to its right.
                assert!(heading.abs() < 1e-9, "{i}: {heading}");
                let drift = (-out.twist.linear.y).atan2(out.twist.linear.x).to_degrees();
                assert!((drift - TRUE_YAW_DEG).abs() < 1e-6, "{i}: {:?}", out.twist.linear);
            } else {
                // The yaw measured: the base turned to the vehicle's axis, 10° right of where
                // the odometry frame started facing, and it moves along it.
                assert!((heading + TRUE_YAW_DEG).abs() < 1e-9, "{i}: {heading}");
                assert!((out.twist.linear - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-9, "{i}: {:?}", out.twist.linear);
            }
        }
        assert_eq!(p.mount_yaw_correction_deg(), TRUE_YAW_DEG);
        assert!(p.base_from_camera().rotation.angle_to(&yawed_mount().rotation) < 1e-9);
        // A mount given again starts from it.
        p.set_mount(declared);
        assert_eq!(p.mount_yaw_correction_deg(), 0.0);
    }

    #[test]
    fn frames_are_measured_from_keyframes_the_preferred_interval_apart() {
        let mount = CameraMount::forward_at_height(1.5);
        let mut p = Pipeline::new(Accelerating { pairs: vec![] }, mount.base_from_camera(), ClockPolicy::default());
        assert_eq!(p.keyframe_interval_s(), 0.2);
        // 20 Hz, with a stamp 1 ms early where a keyframe is due.
        let stamps_ms: Vec<i64> = (0..=12).map(|i| if i == 4 { 199 } else { i * 50 }).collect();
        for &ms in &stamps_ms {
            let out = p.process(frame(ms, 9)).unwrap();
            let t = ms as f64 * 1e-3;
            assert!((out.odom_from_base.translation.vector.x - t * t).abs() < 1e-9, "{ms} ms: {out:?}");
        }
        let firsts: Vec<i64> = p.estimator().pairs.iter().map(|(a, _)| a / 1_000_000).collect();
        assert_eq!(firsts, vec![0, 0, 0, 0, 199, 199, 199, 199, 400, 400, 400, 400]);
        // Only keyframe steps accumulate covariance: 3 of them, not 12.
        let out = p.process(frame(650, 9)).unwrap();
        assert!((out.pose_covariance[(0, 0)] - 4e-4).abs() < 1e-8, "{}", out.pose_covariance[(0, 0)]);

        // A failure makes the failed frame the keyframe; the interval never exceeds half the gap.
        assert!(matches!(p.process(frame(700, 0)).unwrap().tracking, Tracking::Degraded(_)));
        p.process(frame(750, 9)).unwrap();
        assert_eq!(*p.estimator().pairs.last().unwrap(), (700_000_000, 750_000_000));
        p.set_keyframe_interval(5.0);
        assert_eq!(p.keyframe_interval_s(), 0.5);
        p.set_keyframe_interval(f64::NAN);
        assert_eq!(p.keyframe_interval_s(), 0.0);
    }

    #[test]
    fn drops_gaps_resets_and_failures_are_accounted() {
        let mut p = pipeline();
        p.process(frame(0, 9)).unwrap();
        p.process(frame(100, 9)).unwrap();
        assert!(matches!(p.process(frame(100, 9)), Err(DropReason::NonMonotonicStamp { .. })));
        let gap = p.process(frame(5000, 9)).unwrap();
        assert!(matches!(gap.tracking, Tracking::Degraded(_)));
        assert!(gap.pose_covariance[(0, 0)] > 1.0);
        let failed = p.process(frame(5100, 0)).unwrap();
        assert!(matches!(failed.tracking, Tracking::Degraded(ref why) if why.contains("black frame")));
        let reset = p.process(frame(200, 9)).unwrap();
        assert!(reset.trajectory_started);
        assert_eq!(reset.odom_from_base, Pose3::identity());
        let c = p.counters();
        assert_eq!(c.frames_in, 6);
        assert_eq!(c.frames_in, c.outputs + c.dropped);
        assert_eq!((c.dropped, c.gaps, c.resets, c.estimate_failures), (1, 1, 1, 1));
    }
}
