//! The estimator: the keyframe window ([`crate::window`]) over flow tracks, with the OpenVO
//! network's step of each keyframe pair as a factor — or without it, the weight-free geometric
//! estimator.
//!
//! Every frame: dense flow both ways ([`crate::priors::flow`]) carries the window's point tracks
//! from the newest keyframe into it (forward–backward checked, each refined on its own patch,
//! [`crate::frontend::tracks`]) and starts new ones where the view has none; the network
//! measures the pair ([`super::network_step`]). Until the points have moved far enough for a
//! new keyframe ([`KEYFRAME_FLOW_PX`]) the frame is located against the window alone; a new
//! keyframe is added and the window solves its keyframes' poses, the ground plane and
//! the points' depths together — reprojection factors, road points on the ground at the camera
//! height (the metric scale), the motion's smoothness, a wheeled platform's steps in the ground
//! plane, the network's step (its covariance its weight, gated by its consistency with the rest)
//! — each weighted by its noise under a robust kernel.

use std::time::Instant;

use nalgebra::{Matrix6, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3};

use crate::core::camera::PinholeCamera;
use crate::core::estimator::{EstimateError, MotionEstimator, MotionStep, ScaleSource};
use crate::core::frame::{DepthImage, Frame};
use crate::core::geometry::Pose3;
use crate::core::integrator::{SharedBias, UNOBSERVED_SCALE_SIGMA};
use crate::core::platform::Platform;
use crate::frontend::prediction::predicted_flow;
use crate::frontend::tracks::{follow, new_track_pixels, warp_by, TrackerConfig};
use crate::priors::flow::{flow_both_ways, flow_pyramid, resize_to_width, FlowError, FlowParams};
use crate::priors::pyramid::ImageF32;
use crate::window::problem::{Ground, Intrinsics, PoseState};
use crate::window::{
    tracked_pairs, MeasuredStep, SlidingWindow, WindowConfig, WindowError, WindowStep, STANDING_SIGMA_M,
};
use rayon::prelude::*;

use super::latency::StageLatency;
use super::network_step::{NetworkMeasurement, NetworkStepper, MAX_NETWORK_YAW_DEG};

/// Horizontal field of view assumed when neither CameraInfo nor a configured focal length or
/// FoV is known, degrees. (A dashcam-like default; a wrong FoV goes almost straight into the
/// scale, so configure it when known.)
pub const DEFAULT_HFOV_DEG: f64 = 80.0;

/// A first pair whose tracks move less than this (median, pixels of the tracked image) is the
/// camera standing: about a third of the flow's error, well under a car's slowest creep.
const STANDING_FLOW_PX: f64 = 0.3;
/// Standard deviation of a standing step's rotation, radians per axis (its translation's:
/// [`STANDING_SIGMA_M`]).
const STANDING_SIGMA_RAD: f64 = 1e-3;

/// The median displacement of the tracks from `tips` to `moved` and of `started` is under
/// [`STANDING_FLOW_PX`].
fn is_standing(
    tips: &[Option<Vector2<f64>>],
    moved: &[Option<Vector2<f64>>],
    started: &[(Vector2<f64>, Vector2<f64>)],
) -> bool {
    median_displacement(tracked_pairs(tips, moved).chain(started.iter().copied())).is_some_and(|m| m < STANDING_FLOW_PX)
}

/// The median distance between the pixels of each pair, `None` for no pairs.
fn median_displacement(pairs: impl Iterator<Item = (Vector2<f64>, Vector2<f64>)>) -> Option<f64> {
    let mut motion: Vec<f64> = pairs.map(|(a, b)| (b - a).norm()).collect();
    if motion.is_empty() {
        return None;
    }
    let mid = motion.len() / 2;
    Some(*motion.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// Settings of the window estimators (window and geometric).
#[derive(Debug, Clone, PartialEq)]
pub struct WindowedConfig {
    /// Camera height above the ground, metres (the metric-scale prior).
    pub camera_height: f64,
    /// Up direction of the ground plane in the camera's optical frame.
    pub ground_up_in_camera: Vector3<f64>,
    /// The platform's forward direction in the camera's optical frame.
    pub forward_in_camera: Vector3<f64>,
    /// Images wider than this are downscaled before flow, pixels.
    pub max_width: u32,
    /// Flow settings.
    pub flow: FlowParams,
    /// Point tracking.
    pub tracker: TrackerConfig,
    /// The window.
    pub window: WindowConfig,
    /// The fastest the platform goes, m/s ([`Platform::max_speed_m_s`]): a window's first pair
    /// is not warped by a straight-ahead step faster than it.
    pub max_speed_m_s: f64,
}

impl WindowedConfig {
    /// Defaults for a camera mounted at `base_from_camera` (height = its z).
    pub fn for_mount(base_from_camera: &Pose3) -> Self {
        let up_in_camera = base_from_camera.rotation.inverse() * Vector3::z();
        WindowedConfig {
            camera_height: base_from_camera.translation.vector.z,
            ground_up_in_camera: up_in_camera,
            forward_in_camera: base_from_camera.rotation.inverse() * Vector3::x(),
            max_width: 640,
            flow: FlowParams::MEDIUM,
            tracker: TrackerConfig::default(),
            window: WindowConfig::new(),
            max_speed_m_s: Platform::Car.max_speed_m_s(),
        }
    }

    /// Whether the camera looks more to the side than along the platform's axis (forward or
    /// backward): its optical axis, in the ground plane, further than
    /// [`MAX_NETWORK_YAW_DEG`] from it. The network was trained on cameras along the axis.
    pub fn looks_sideways(&self) -> bool {
        let up = self.ground_up_in_camera.normalize();
        let Some(axis) = (Vector3::z() - up * up.z).try_normalize(1e-6) else { return false };
        axis.dot(&self.forward_in_camera).abs() < MAX_NETWORK_YAW_DEG.to_radians().cos()
    }

    /// The ground plane as the mount declares it.
    pub fn ground(&self) -> Ground {
        Ground::new(self.ground_up_in_camera, self.camera_height, self.forward_in_camera)
    }
}

/// The estimator.
pub struct WindowedEstimator {
    config: WindowedConfig,
    window: Option<SlidingWindow>,
    /// The flow pyramid of the last current frame, by stamp: it is the next step's previous
    /// frame, so each image is resized and pyramided once.
    cache: Option<(i64, Vec<ImageF32>)>,
    /// The last pair's flow confidence: the share of tracks that pass the forward–backward check.
    flow_confidence: Option<f64>,
    /// The last step out of the window.
    last_step: Option<WindowStep>,
    /// The network whose step of every pair is a factor (none: the geometric estimator).
    network: Option<NetworkStepper>,
    /// Why the network's last pair gave no factor, if it did not.
    network_error: Option<String>,
    /// Some step since the last reset had lengths that nothing observed (the window started on
    /// an assumed speed): the trajectory's scale is then a guess.
    scale_assumed: bool,
    /// The squares of the keyframes' road-tilt standard deviations since the last reset
    /// ([`WindowStep::road_tilt_sigma_rad`]), summed, and how many.
    road_tilt_squares: (f64, usize),
    /// The newest keyframe's images, for the frames tracked from it after it.
    keyframe: Option<KeyframeImages>,
    /// The camera's yaw on its mount from the one declared, degrees, left positive, as the last
    /// window past its first keyframe solved its wheeled platform's forward direction (0 before).
    mount_yaw_deg: f64,
    /// How long the steps' stages took.
    latency: StageLatency,
}

/// A keyframe's flow pyramid and depth image: the frames after it are tracked from it.
struct KeyframeImages {
    stamp_ns: i64,
    pyramid: Vec<ImageF32>,
    /// Its depth image and the tracked image's width over its width.
    depth: Option<(DepthImage, f64)>,
}

impl WindowedEstimator {
    /// The geometric estimator: the window without network factors.
    pub fn new(config: WindowedConfig) -> Self {
        WindowedEstimator {
            config,
            window: None,
            cache: None,
            flow_confidence: None,
            last_step: None,
            network: None,
            network_error: None,
            scale_assumed: false,
            road_tilt_squares: (0.0, 0),
            keyframe: None,
            mount_yaw_deg: 0.0,
            latency: StageLatency::default(),
        }
    }

    /// The RMS of the keyframes' road-tilt standard deviations since the last reset, radians
    /// (`None` before any keyframe measured one).
    fn road_tilt_rms(&self) -> Option<f64> {
        let (sum, count) = self.road_tilt_squares;
        (count > 0).then(|| (sum / count as f64).sqrt())
    }

    /// The same window with `network`'s step of every pair as a factor.
    pub fn with_network(mut self, network: NetworkStepper) -> Self {
        self.network = Some(network);
        self
    }

    /// The ground as the mount declares it.
    fn ground_prior(&self) -> Ground {
        self.config.ground()
    }

    /// The step between the frames of pyramids `p0` (at `stamp0`) and `p1` (at `stamp1`),
    /// `camera` scaled to the pyramids' base level, with the pair's other `cues`.
    fn measure(
        &mut self,
        p0: &[ImageF32],
        p1: &[ImageF32],
        intrinsics: Intrinsics,
        (stamp0, stamp1): (i64, i64),
        dt_s: f64,
        cues: PairCues,
    ) -> Result<MotionStep, EstimateError> {
        let PairCues { network, depth, current_depth } = cues;
        // A window that does not end at the previous frame (a restart, a failed frame) or whose
        // camera changed starts again from it.
        let continues = self.window.as_ref().is_some_and(|w| w.last_stamp() == stamp0 && *w.intrinsics() == intrinsics);
        let keyframe = self.keyframe.take();
        if !continues {
            let pixels = new_track_pixels(&p0[0], &[], &self.config.tracker);
            let depths = depths_at(depth, &pixels);
            let window =
                SlidingWindow::start(self.config.window, intrinsics, self.ground_prior(), stamp0, &pixels, &depths);
            self.window = Some(window);
        }
        let Some(window) = self.window.as_mut() else {
            return Err(EstimateError::TrackingFailed("no window".into()));
        };
        // The tips are in the newest keyframe: the previous frame, or one before it whose
        // images were kept.
        let (p0, depth) = match &keyframe {
            _ if window.newest_stamp() == stamp0 => (p0, depth),
            Some(k) if k.stamp_ns == window.newest_stamp() => (&k.pyramid[..], k.depth.as_ref().map(|(d, s)| (d, *s))),
            _ => {
                self.window = None;
                return Err(EstimateError::TrackingFailed("the newest keyframe's images are gone".into()));
            }
        };
        // The network's step is a factor only from the newest keyframe: after a frame located
        // between keyframes it is not taken (its core tracks instead).
        if window.newest_stamp() != stamp0 {
            network.skip();
        }
        // A window whose lengths are assumed takes no metric step ([`SlidingWindow::add_keyframe`]):
        // past its first pair, the network is not run.
        if continues && window.len() >= 2 && !window.scale_observed() {
            network.not_used(
                "not used: the window's metric scale is unobserved, so its steps' lengths have nothing to agree with",
            );
        }
        let since_keyframe_s = dt_s + (stamp0 - window.newest_stamp()) as f64 * 1e-9;
        let prediction = window.predicted_frame(dt_s);
        // The tracking's own time (the network's may run beside it).
        let (tracked, took) = match prediction {
            Some(prediction) => {
                let config = &self.config;
                network.beside(|| timed(|| track(window, p0, p1, Some(&prediction), config)))
            }
            None => {
                // The network measures the pair from the previous frame beside the straight
                // warps, and is a warp to try where that frame is the keyframe.
                let keyframe_pair = window.newest_stamp() == stamp0;
                timed(|| track_first_pair(window, p0, p1, since_keyframe_s, network, keyframe_pair, &self.config))
            }
        };
        self.latency.record("tracking", took);
        let mut tracked = tracked?;
        if window.len() == 1 {
            if is_standing(window.tips(), &tracked.moved, &tracked.started) {
                // Nothing moves yet: no baseline to start the window from. It starts again from
                // the next frame.
                self.window = None;
                let (st, sr) = (STANDING_SIGMA_M.powi(2), STANDING_SIGMA_RAD.powi(2));
                let covariance = Matrix6::from_diagonal(&nalgebra::Vector6::new(st, st, st, sr, sr, sr));
                return Ok(MotionStep { previous_from_current: Pose3::identity(), covariance, scale_confidence: 0.5 });
            }
            // The first pair has no prediction: it is measured on the plain flow, then tracked
            // again after the flow of the step measured (the plain flow's underestimate of the
            // road's large motion would otherwise start the window short).
            for _ in 0..FIRST_PAIR_RETRACKS {
                let depths = depths_at(depth, tracked.started.iter().map(|(from, _)| from));
                let Ok(first) = window.clone().add_keyframe(
                    stamp1,
                    since_keyframe_s,
                    &tracked.moved,
                    &tracked.started,
                    &depths,
                    &[],
                ) else {
                    break;
                };
                tracked = track(window, p0, p1, Some(&first.previous_from_current), &self.config)?;
            }
        }
        self.flow_confidence = Some(tracked.kept_share);
        // Too little parallax since the newest keyframe for a new one: the frame is tracked
        // against the window (where that fails, it is tried as a keyframe). The flow is looked
        // at first: where it makes a keyframe, the frame is not located.
        let small_flow = || median_flow(window.tips(), &tracked.moved) < KEYFRAME_FLOW_PX;
        let candidate = window.len() >= 2 && !lost_half(window.tips(), &tracked.moved) && small_flow();
        if let Some(prediction) = prediction.filter(|_| candidate) {
            let solving = Instant::now();
            let seen = window.locate_frame(since_keyframe_s, &tracked.moved, &prediction);
            self.latency.record("frame location", solving.elapsed());
            if let Ok(seen) = seen {
                if seen.translation.norm() / window.ground().height < KEYFRAME_BASELINE_HEIGHTS {
                    let frame = window.publish_frame(stamp1, since_keyframe_s, &seen);
                    let scale_observed = window.scale_observed();
                    self.keyframe = keyframe;
                    return Ok(motion_step(&frame.previous_from_current, frame.covariance, scale_observed));
                }
            }
        }
        let (moved, started) = (tracked.moved, tracked.started);
        // The network measured the pair from the previous frame: a factor where that is the
        // newest keyframe. (Chained through the frames between keyframes, its steps made the
        // development drives at 20 Hz worse: the window's mean t_err 0.61 -> 1.12 %.)
        let measured: Vec<MeasuredStep> = network
            .get()
            .filter(|_| window.newest_stamp() == stamp0)
            .map(|n| MeasuredStep { keyframes_back: 1, step: n.step, covariance: with_length_error(n) })
            .into_iter()
            .collect();
        let depths = depths_at(depth, started.iter().map(|(from, _)| from));
        let first_pair = window.len() == 1;
        let solving = Instant::now();
        let result = if first_pair {
            // Tried on a copy: where the pair has too little parallax, the window keeps its
            // first keyframe for the next frame.
            let mut trial = window.clone();
            let result = trial.add_keyframe(stamp1, since_keyframe_s, &moved, &started, &depths, &measured);
            if result.is_ok() {
                *window = trial;
            }
            result
        } else {
            window.add_keyframe(stamp1, since_keyframe_s, &moved, &started, &depths, &measured)
        };
        self.latency.record("keyframe solve", solving.elapsed());
        let step = match result {
            Ok(step) => step,
            Err(e @ WindowError::NoInitialPose(_)) if first_pair => {
                // A camera pulling away too slowly for the pair's parallax: the frame is turned
                // from the first keyframe, which the next frame is paired with again.
                if let Some(frame) = window.publish_turn(stamp1, &moved, &started) {
                    let scale_observed = window.scale_observed();
                    let images = (window.newest_stamp() == stamp0).then(|| KeyframeImages {
                        stamp_ns: stamp0,
                        pyramid: p0.to_vec(),
                        depth: depth.map(|(d, s)| (d.clone(), s)),
                    });
                    self.keyframe = images.or(keyframe);
                    return Ok(motion_step(&frame.previous_from_current, frame.covariance, scale_observed));
                }
                self.window = None;
                return Err(EstimateError::TrackingFailed(e.to_string()));
            }
            Err(e) => {
                self.window = None;
                return Err(EstimateError::TrackingFailed(e.to_string()));
            }
        };
        self.keyframe = Some(KeyframeImages {
            stamp_ns: stamp1,
            pyramid: p1.to_vec(),
            depth: current_depth.map(|(d, s)| (d.clone(), s)),
        });
        // The platform's forward direction, which its steps follow, as this window solved it: a
        // camera turned on its mount sees it turned the other way.
        if self.config.window.noise.travel_sigma_rad.is_some() && !window.initialising() {
            let yaw = -window.ground().yaw_from(&self.config.forward_in_camera).to_degrees();
            if yaw.is_finite() {
                self.mount_yaw_deg = yaw;
            }
        }
        if let Some(tilt) = step.road_tilt_sigma_rad.filter(|t| t.is_finite()) {
            self.road_tilt_squares.0 += tilt * tilt;
            self.road_tilt_squares.1 += 1;
        }
        let scale_observed = window.scale_observed();
        self.scale_assumed |= !scale_observed;
        let out = motion_step(&step.previous_from_current, step.covariance, scale_observed);
        self.last_step = Some(step);
        Ok(out)
    }

    /// The flow pyramid of a frame (taken from the cache when it is the last current frame).
    fn pyramid_of(&mut self, frame: &Frame) -> Vec<ImageF32> {
        match self.cache.take() {
            Some((stamp, pyramid)) if stamp == frame.stamp_ns => pyramid,
            _ => flow_pyramid(resize_to_width(&frame.image, self.config.max_width), &self.config.flow),
        }
    }
}

/// `work`'s result and how long it took.
fn timed<T>(work: impl FnOnce() -> T) -> (T, std::time::Duration) {
    let started = Instant::now();
    let result = work();
    (result, started.elapsed())
}

/// What a pair is measured with besides its images' flow.
struct PairCues<'a, 'n> {
    /// The network's step.
    network: &'a mut NetworkCue<'n>,
    /// The previous frame's depth image, and the tracked image's width over its width.
    depth: Option<(&'a DepthImage, f64)>,
    /// The current frame's, kept with it should it become a keyframe.
    current_depth: Option<(&'a DepthImage, f64)>,
}

/// The network's measurement of a pair: taken beside the pair's tracking, on the other core
/// (the network runs on one, and needs nothing the tracking finds), or when first asked for.
struct NetworkCue<'n> {
    /// The measurement not taken yet.
    pending: Option<PendingMeasurement<'n>>,
    /// Its outcome once taken (none: no network).
    outcome: Option<Result<NetworkMeasurement, String>>,
    /// How long taking it took.
    took: Option<std::time::Duration>,
}

/// A network measurement to take.
type PendingMeasurement<'n> = Box<dyn FnOnce() -> Result<NetworkMeasurement, String> + Send + 'n>;

impl<'n> NetworkCue<'n> {
    /// No network, or one that was not asked (`outcome`).
    fn taken(outcome: Option<Result<NetworkMeasurement, String>>) -> Self {
        NetworkCue { pending: None, outcome, took: None }
    }

    /// A measurement to take when asked.
    fn pending(measure: PendingMeasurement<'n>) -> Self {
        NetworkCue { pending: Some(measure), outcome: None, took: None }
    }

    /// The measurement is not needed: it is not taken.
    fn skip(&mut self) {
        self.pending = None;
    }

    /// The measurement is not taken, for the reason `why` (its outcome).
    fn not_used(&mut self, why: &str) {
        if self.pending.take().is_some() {
            self.outcome = Some(Err(why.to_string()));
        }
    }

    /// `work`'s result, the measurement taken at the same time where it is still pending.
    fn beside<T: Send>(&mut self, work: impl FnOnce() -> T + Send) -> T {
        match self.pending.take() {
            Some(measure) => {
                let ((outcome, took), result) = rayon::join(|| timed(measure), work);
                (self.outcome, self.took) = (Some(outcome), Some(took));
                result
            }
            None => work(),
        }
    }

    /// The measurement, taken now if it is still pending; `None` without one.
    fn get(&mut self) -> Option<&NetworkMeasurement> {
        if let Some(measure) = self.pending.take() {
            let (outcome, took) = timed(measure);
            (self.outcome, self.took) = (Some(outcome), Some(took));
        }
        self.outcome.as_ref()?.as_ref().ok()
    }

    /// The outcome and how long the measurement took, taken where it is still pending and
    /// was not skipped.
    fn into_outcome(mut self) -> (Option<Result<NetworkMeasurement, String>>, Option<std::time::Duration>) {
        self.get();
        (self.outcome, self.took)
    }
}

/// A frame becomes a keyframe once the window's points have moved this far since the newest
/// keyframe (median, pixels of the tracked image), or the camera has moved
/// [`KEYFRAME_BASELINE_HEIGHTS`] camera heights, or half the points are lost; the frames before
/// it are tracked against the window. With every frame a keyframe, a window of 8 spans 0.4 s
/// at 20 Hz, too short a baseline for its points' depths. Chosen on the development drives
/// (seeds 201–203, 60°, 2.5–20 Hz): their mean t_err is 0.70 % with every frame a keyframe,
/// 0.50 % with these.
const KEYFRAME_FLOW_PX: f64 = 10.0;

/// See [`KEYFRAME_FLOW_PX`]: a car's baseline that makes a keyframe whatever the flow (the
/// road's scale needs it; 0.8 m for a car at 1.65 m).
const KEYFRAME_BASELINE_HEIGHTS: f64 = 0.5;

/// The median distance the tracked `tips` moved to `moved`, pixels (infinite: none tracked).
fn median_flow(tips: &[Option<Vector2<f64>>], moved: &[Option<Vector2<f64>>]) -> f64 {
    median_displacement(tracked_pairs(tips, moved)).unwrap_or(f64::INFINITY)
}

/// Whether half the tips or more were lost.
fn lost_half(tips: &[Option<Vector2<f64>>], moved: &[Option<Vector2<f64>>]) -> bool {
    let alive = tips.iter().filter(|t| t.is_some()).count();
    let kept = tips.iter().zip(moved).filter(|(tip, to)| tip.is_some() && to.is_some()).count();
    kept * 2 < alive
}

/// The network's length error per step, relative: on the development drives (synthetic seeds
/// 201–203 at 2.5, 5 and 20 Hz, 60° FoV; the network's own steps between consecutive frames)
/// the standard deviation of each step's log length ratio against the truth within a drive,
/// 0.08–0.41, their mean. Its variance head does not carry it: added to it along the step, the
/// window's mean t_err on those drives went from 0.50 to 0.47 %; adding the drives' own length
/// biases too (their RMS 0.19, shared by the window's 8 steps), 0.49 %.
const NETWORK_LENGTH_SIGMA: f64 = 0.186;

/// The network's step covariance widened along its translation by [`NETWORK_LENGTH_SIGMA`].
fn with_length_error(n: &NetworkMeasurement) -> Matrix6<f64> {
    let t = n.step.translation;
    let mut covariance = n.covariance;
    let mut block = covariance.fixed_view_mut::<3, 3>(0, 0);
    block += t * t.transpose() * NETWORK_LENGTH_SIGMA.powi(2);
    covariance
}

/// The estimator's step out of the window's `relative` step and its `covariance`.
pub(super) fn motion_step(relative: &PoseState, covariance: Matrix6<f64>, scale_observed: bool) -> MotionStep {
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(relative.rotation));
    let previous_from_current = Pose3::from_parts(Translation3::from(relative.translation), rotation);
    let t = relative.translation.norm();
    let sigma_t = (covariance[(0, 0)] + covariance[(1, 1)] + covariance[(2, 2)]).max(0.0).sqrt();
    let scale_confidence = if scale_observed { (1.0 / (1.0 + sigma_t / t.max(0.1))).clamp(0.0, 1.0) } else { 0.0 };
    MotionStep { previous_from_current, covariance, scale_confidence }
}

/// The depths `depth` (an image, and the tracked image's width over its width) measured at
/// `pixels` of the tracked image ([`depth_at`]); empty without one.
fn depths_at<'p>(
    depth: Option<(&DepthImage, f64)>,
    pixels: impl IntoIterator<Item = &'p Vector2<f64>>,
) -> Vec<Option<f64>> {
    match depth {
        Some((image, scale)) => pixels.into_iter().map(|p| depth_at(image, p, scale)).collect(),
        None => Vec::new(),
    }
}

/// The depth `image` measured at `pixel` of the tracked image (`scale` times the depth image's
/// width), metres: its nearest pixel's, where it and its 8 neighbours all have a reading within
/// [`DEPTH_EDGE_SPREAD`] of each other. Tracks start on the most textured pixels, which are
/// often an object's edge, and there a reading (a few pixels off the colour image's, for a
/// depth camera beside it) may be the background's.
fn depth_at(image: &DepthImage, pixel: &Vector2<f64>, scale: f64) -> Option<f64> {
    let (x, y) = ((pixel.x + 0.5) / scale - 0.5, (pixel.y + 0.5) / scale - 0.5);
    let (x, y) = (x.round() as i64, y.round() as i64);
    let (w, h) = (image.width as i64, image.height as i64);
    if x < 1 || y < 1 || x >= w - 1 || y >= h - 1 {
        return None;
    }
    let (mut low, mut high) = (f64::INFINITY, 0.0f64);
    for dy in -1..=1 {
        for dx in -1..=1 {
            let d = image.metres[((y + dy) * w + x + dx) as usize] as f64;
            if !(d.is_finite() && d > 0.0) {
                return None;
            }
            low = low.min(d);
            high = high.max(d);
        }
    }
    let d = image.metres[(y * w + x) as usize] as f64;
    (high - low <= DEPTH_EDGE_SPREAD * d).then_some(d)
}

/// A depth reading whose 3 × 3 neighbourhood spans more than this share of it is at a depth edge
/// and not used: a surface seen at 80° from its normal spans about 2 % over three pixels of a
/// 60° camera at 640 px.
const DEPTH_EDGE_SPREAD: f64 = 0.05;

/// Intrinsics of the frame, or the default field of view.
pub(crate) fn intrinsics(frame: &Frame) -> Result<PinholeCamera, EstimateError> {
    match frame.camera {
        Some(c) => Ok(c),
        None => PinholeCamera::from_hfov(DEFAULT_HFOV_DEG, frame.image.width, frame.image.height)
            .map_err(|e| EstimateError::MissingInput(e.to_string())),
    }
}

/// The window's tracks carried into the next frame.
struct Tracked {
    /// Where each tip went (`None`: lost).
    moved: Vec<Option<Vector2<f64>>>,
    /// New tracks: (pixel in the previous frame, in the next).
    started: Vec<(Vector2<f64>, Vector2<f64>)>,
    /// The share of the live tracks kept.
    kept_share: f64,
}

/// Tracks `window`'s points from the image of pyramid `p0` (its newest keyframe) into that of
/// `p1`, and new points where the view has none, on the flow after `step`'s predicted flow
/// where there is one.
fn track(
    window: &SlidingWindow,
    p0: &[ImageF32],
    p1: &[ImageF32],
    step: Option<&PoseState>,
    config: &WindowedConfig,
) -> Result<Tracked, EstimateError> {
    let tracker = &config.tracker;
    let predicted = step.map(|step| {
        let max_depth = config.window.road_depth_heights * window.ground().height;
        predicted_flow(p0[0].width, p0[0].height, window.intrinsics(), step, &window.ground(), max_depth)
    });
    let warped = predicted.as_ref().map(|f| flow_pyramid(warp_by(&p1[0], f), &config.flow));
    let failed = |e: FlowError| EstimateError::TrackingFailed(e.to_string());
    let (forward, backward) = flow_both_ways(p0, warped.as_deref().unwrap_or(p1), &config.flow);
    let (forward, backward) = (forward.map_err(failed)?, backward.map_err(failed)?);
    let predicted = predicted.as_ref();
    let images = Some((&p0[0], warped.as_ref().map_or(&p1[0], |w| &w[0])));
    let moved: Vec<Option<Vector2<f64>>> = window
        .tips()
        .par_iter()
        .map(|tip| tip.and_then(|p| follow(&p, &forward, &backward, predicted, images, tracker)))
        .collect();
    let alive = window.tips().iter().filter(|t| t.is_some()).count();
    let kept = moved.iter().filter(|m| m.is_some()).count();
    let occupied: Vec<Vector2<f64>> = window.tips().iter().zip(&moved).filter_map(|(tip, to)| to.and(*tip)).collect();
    let started = new_track_pixels(&p0[0], &occupied, tracker)
        .into_par_iter()
        .filter_map(|p| follow(&p, &forward, &backward, predicted, images, tracker).map(|q| (p, q)))
        .collect();
    Ok(Tracked { moved, started, kept_share: kept as f64 / alive.max(1) as f64 })
}

/// Speeds a first pair is tried at, m/s (0: the plain flow), those the platform reaches
/// ([`WindowedConfig::max_speed_m_s`]): a window's first pair has no prediction, and dense flow
/// finds little of a road moving a hundred pixels or more (a car at 20 m/s, 2.5 Hz: 8 m a pair).
const FIRST_PAIR_SPEEDS: [f64; 6] = [0.0, 2.0, 5.0, 10.0, 20.0, 35.0];

/// The [`FIRST_PAIR_SPEEDS`] a platform whose fastest is `max_speed_m_s` reaches.
fn first_pair_speeds(max_speed_m_s: f64) -> impl Iterator<Item = f64> {
    FIRST_PAIR_SPEEDS.into_iter().filter(move |speed| *speed <= max_speed_m_s)
}

/// The first pair is tracked again this many times after the flow of the step measured from it:
/// each time the flow left to find is smaller, and dense flow finds a small flow more fully.
const FIRST_PAIR_RETRACKS: usize = 2;

/// The first pair's tracks: from the plain flow, after the flow of driving straight ahead at
/// each of [`FIRST_PAIR_SPEEDS`] the platform reaches and, where `keyframe_pair` (the pair is
/// the network's), after that of the `network`'s step, the one that keeps the most tracks
/// consistent both ways. The network measures the pair beside the straight warps' tracking.
fn track_first_pair(
    window: &SlidingWindow,
    p0: &[ImageF32],
    p1: &[ImageF32],
    dt_s: f64,
    network: &mut NetworkCue,
    keyframe_pair: bool,
    config: &WindowedConfig,
) -> Result<Tracked, EstimateError> {
    let up = window.ground().up;
    let ahead = (Vector3::z() - up * up.z).try_normalize(1e-6).unwrap_or_else(Vector3::z);
    let straight = first_pair_speeds(config.max_speed_m_s).map(|speed| {
        (speed > 0.0).then(|| PoseState { rotation: nalgebra::Matrix3::identity(), translation: ahead * speed * dt_s })
    });
    let tried = network
        .beside(|| straight.map(|step| track(window, p0, p1, step.as_ref(), config)).collect::<Result<Vec<_>, _>>())?;
    let measured = network.get().filter(|_| keyframe_pair).map(|n| n.step);
    let from_network = measured.map(|step| track(window, p0, p1, Some(&step), config)).transpose()?;
    let mut best: Option<(usize, Tracked)> = None;
    for tracked in tried.into_iter().chain(from_network) {
        let consistent = tracked.moved.iter().filter(|m| m.is_some()).count() + tracked.started.len();
        if best.as_ref().is_none_or(|(most, _)| consistent > *most) {
            best = Some((consistent, tracked));
        }
    }
    best.map(|(_, tracked)| tracked).ok_or_else(|| EstimateError::TrackingFailed("no flow".into()))
}

/// `camera`'s intrinsics on the image resized from `original_width` to `width` (pixel centres
/// kept).
fn scaled(camera: &PinholeCamera, width: usize, original_width: u32) -> Intrinsics {
    let s = width as f64 / original_width as f64;
    Intrinsics {
        fx: camera.fx * s,
        fy: camera.fy * s,
        cx: (camera.cx + 0.5) * s - 0.5,
        cy: (camera.cy + 0.5) * s - 0.5,
    }
}

/// The errors the window's steps share ([`MotionEstimator::shared_bias`]): the RMS over six
/// development drives (synthetic seeds 201–203, 2.5–10 Hz, 60–110° FoV, given; with the network)
/// of the scale and direction biases that best explain each drive's position errors (least
/// squares of the error on the biases' effect). The pitch is one-sided there (0.05–0.25°), the
/// scale up to 1.1 % short.
const WINDOW_SHARED_BIAS: SharedBias = SharedBias { scale: 0.0085, pitch: 0.0027, yaw: 0.0080, turn: 0.0 };

impl MotionEstimator for WindowedEstimator {
    fn name(&self) -> &str {
        match self.network {
            Some(_) => "openvo-window",
            None => "geometric",
        }
    }

    /// [`WINDOW_SHARED_BIAS`], its pitch with the road planes' tilt uncertainty (the RMS of
    /// the keyframes' [`WindowStep::road_tilt_sigma_rad`]: every step is held in its plane, so a
    /// tilt the road's shape puts on the plane lifts the path); once a step's lengths were
    /// assumed, the scale's error as large as the scale ([`UNOBSERVED_SCALE_SIGMA`]) until the
    /// trajectory restarts.
    fn shared_bias(&self) -> SharedBias {
        let tilt = self.road_tilt_rms().unwrap_or(0.0);
        let bias = SharedBias { pitch: WINDOW_SHARED_BIAS.pitch.hypot(tilt), ..WINDOW_SHARED_BIAS };
        match self.scale_assumed {
            true => SharedBias { scale: UNOBSERVED_SCALE_SIGMA, ..bias },
            false => bias,
        }
    }

    /// Measured depths where enough of the newest keyframe's points have one (they hold the
    /// scale where the road is seen as well: a depth camera's error, a few millimetres at a
    /// metre, is far below a road point's height prior's); else the road where the newest
    /// keyframe saw enough of it; else the network's steps where the window has them, else what
    /// the window's older keyframes measured, which its points carry (their road, or their
    /// depths for a camera that sees no road); nothing where the window's lengths are assumed.
    fn scale_source(&self) -> Option<ScaleSource> {
        let step = self.last_step.as_ref()?;
        if self.window.as_ref().is_some_and(|w| !w.scale_observed()) {
            return Some(ScaleSource::Unobserved);
        }
        let sees_road = self.window.as_ref().is_none_or(|w| w.sees_road());
        Some(if step.depth_inliers >= crate::window::MIN_ROAD_POINTS {
            ScaleSource::Depth
        } else if step.road_inliers >= crate::window::MIN_ROAD_POINTS {
            ScaleSource::Road
        } else if step.measured_steps.0 > 0 {
            ScaleSource::NetworkPrior
        } else if sees_road {
            ScaleSource::RecentRoad
        } else {
            ScaleSource::Depth
        })
    }

    fn prior_diagnostics(&self) -> Vec<(String, String)> {
        let mut out = super::flow_diagnostics(
            "DIS medium at 640 px: share of tracks passing the forward-backward check",
            self.flow_confidence,
        );
        let window = match (&self.window, &self.last_step) {
            (Some(window), Some(step)) => format!(
                "{} keyframes, {} points tracked, {} road points and {} measured depths hold the scale (ground {:.2} m below){}",
                window.len(),
                step.tracked,
                step.road_inliers,
                step.depth_inliers,
                step.ground.height,
                if window.initialising() {
                    "; initialising: its first keyframe is still in it, and each published step carries the solve's corrections of the earlier ones"
                } else {
                    ""
                }
            ),
            _ => "n/a".into(),
        };
        out.push(("window".into(), window));
        let tilt = match (self.last_step.as_ref().and_then(|s| s.road_tilt_sigma_rad), self.road_tilt_rms()) {
            (Some(now), Some(run)) => format!(
                "{:.3} deg RMS over the run ({:.3} deg this keyframe): how well the road plane's tilt is known \
                 from its points' spread about it, carried in the pose covariance's pitch",
                run.to_degrees(),
                now.to_degrees()
            ),
            (None, Some(run)) => {
                format!("{:.3} deg RMS over the run (too few road points this keyframe)", run.to_degrees())
            }
            _ => "n/a: no road measured".into(),
        };
        out.push(("road_tilt".into(), tilt));
        if let Some(latency) = self.latency.describe() {
            out.push(("stage_latency".into(), latency));
        }
        out.push(("scale_source".into(), self.scale_source().map_or("n/a", |s| s.describe()).into()));
        if self.config.window.noise.travel_sigma_rad.is_some() {
            out.push((
                "camera_yaw".into(),
                format!(
                    "{:+.2} deg from the mount given, left positive: the platform's forward direction as the window solved it",
                    self.mount_yaw_deg
                ),
            ));
        }
        if let Some(network) = &self.network {
            out.extend(network.depth_diagnostics());
        }
        if self.network.is_some() {
            let factors = match (&self.network_error, &self.last_step) {
                (Some(e), _) => format!("none this pair: {e}"),
                (None, Some(step)) => format!(
                    "{} of {} network steps in the window within the chi-square gate ({} sigma^2)",
                    step.measured_steps.1,
                    step.measured_steps.0,
                    crate::window::RELATIVE_GATE_CHI2
                ),
                (None, None) => "n/a".into(),
            };
            out.push(("network_factors".into(), factors));
        }
        out
    }

    /// The new camera height and road normal, the window started again on them; the other
    /// settings stay.
    fn set_mount(&mut self, base_from_camera: &Pose3) {
        let mount = WindowedConfig::for_mount(base_from_camera);
        self.config.camera_height = mount.camera_height;
        self.config.ground_up_in_camera = mount.ground_up_in_camera;
        self.config.forward_in_camera = mount.forward_in_camera;
        self.window = None;
        self.mount_yaw_deg = 0.0;
    }

    /// The yaw the window's solved forward direction says the camera is turned by on its mount
    /// (a wheeled platform's steps follow its forward direction; the declared one is its prior,
    /// σ [`crate::window::problem::Noise::forward_sigma_rad`], narrowed by each keyframe that
    /// leaves the window): the pipeline turns the steps into base motion with the mount turned
    /// so, and the node publishes the camera's transform again.
    fn mount_yaw_correction_deg(&self) -> f64 {
        self.mount_yaw_deg
    }

    fn set_platform(&mut self, platform: Platform) {
        let (travel, sideways) = (platform.travel_sigma_rad(), platform.sideways());
        self.config.window.noise.travel_sigma_rad = travel;
        self.config.window.noise.sideways = sideways;
        self.config.window.road = platform.has_ground();
        self.config.window.assumed_speed_m_s = platform.assumed_speed_m_s();
        self.config.max_speed_m_s = platform.max_speed_m_s();
        if let Some(window) = &mut self.window {
            window.set_wheeled_motion(travel, sideways);
            if window.sees_road() != platform.has_ground() {
                // A window with a ground plane cannot drop it, nor one without gain it.
                self.window = None;
            }
        }
    }

    fn reset(&mut self) {
        self.window = None;
        self.cache = None;
        self.last_step = None;
        self.scale_assumed = false;
        self.road_tilt_squares = (0.0, 0);
        self.keyframe = None;
        if let Some(network) = &mut self.network {
            network.reset();
        }
    }

    fn estimate(&mut self, previous: &Frame, current: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
        let step_started = Instant::now();
        let (pw, ph) = (previous.image.width, previous.image.height);
        if (pw, ph) != (current.image.width, current.image.height) {
            return Err(EstimateError::SizeChanged {
                previous: (pw, ph),
                current: (current.image.width, current.image.height),
            });
        }
        let camera = intrinsics(current)?;
        let ground = match &self.window {
            Some(window) if window.last_stamp() == previous.stamp_ns => window.ground(),
            _ => self.ground_prior(),
        };
        // A camera looking sideways shows the network motion it was never trained on (on a
        // synthetic drive looking 90° to the left, seed 131, its gated factors took the window
        // from 1.35 to 1.57 % t_err): the window goes without it.
        let mut stepper = self.network.take();
        let mut network = match stepper.as_mut() {
            Some(_) if self.config.looks_sideways() => NetworkCue::taken(Some(Err(
                "not used: the camera looks to the side, which the network was not trained on".to_string(),
            ))),
            Some(n) => NetworkCue::pending(Box::new(move || {
                n.measure(previous, current, &camera, &ground, dt_s).map_err(|e| e.to_string())
            })),
            None => NetworkCue::taken(None),
        };
        let p0 = self.pyramid_of(previous);
        let p1 = flow_pyramid(resize_to_width(&current.image, self.config.max_width), &self.config.flow);
        let stamps = (previous.stamp_ns, current.stamp_ns);
        let depth = previous.depth.as_ref().map(|d| (d, p0[0].width as f64 / pw as f64));
        let intrinsics = scaled(&camera, p0[0].width, pw);
        let current_depth = current.depth.as_ref().map(|d| (d, p0[0].width as f64 / pw as f64));
        let cues = PairCues { network: &mut network, depth, current_depth };
        let measured = self.measure(&p0, &p1, intrinsics, stamps, dt_s, cues);
        let (outcome, network_took) = network.into_outcome();
        self.network_error = outcome.and_then(Result::err);
        self.network = stepper;
        if let Some(took) = network_took {
            self.latency.record("network", took);
        }
        self.latency.record("whole step", step_started.elapsed());
        // The current frame's pyramid serves as the next step's previous one.
        self.cache = Some((current.stamp_ns, p1));
        measured
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::geometry::CameraMount;

    #[test]
    fn a_first_pair_is_tried_at_the_speeds_its_platform_reaches() {
        let speeds = |platform: Platform| {
            let mut estimator = WindowedEstimator::new(WindowedConfig::for_mount(&Pose3::identity()));
            estimator.set_platform(platform);
            first_pair_speeds(estimator.config.max_speed_m_s).collect::<Vec<_>>()
        };
        assert_eq!(speeds(Platform::Car), FIRST_PAIR_SPEEDS.to_vec());
        assert_eq!(speeds(Platform::Handheld), vec![0.0, 2.0, 5.0]);
        assert_eq!(speeds(Platform::Robot), vec![0.0, 2.0]);
    }

    #[test]
    fn a_camera_looking_to_the_side_is_told_from_one_along_the_axis() {
        let looks_sideways = |yaw_deg: f64, pitch_deg: f64| {
            let mount = CameraMount {
                yaw: yaw_deg.to_radians(),
                pitch: pitch_deg.to_radians(),
                ..CameraMount::forward_at_height(1.5)
            };
            WindowedConfig::for_mount(&mount.base_from_camera()).looks_sideways()
        };
        for (yaw, sideways) in [
            (0.0, false),
            (45.0, false),
            (-45.0, false),
            (60.0, true),
            (90.0, true),
            (-120.0, true),
            (140.0, false),
            (180.0, false),
        ] {
            assert_eq!(looks_sideways(yaw, 0.0), sideways, "yaw {yaw}");
        }
        assert!(!looks_sideways(0.0, 20.0), "pitched down, along the axis");
    }
}
