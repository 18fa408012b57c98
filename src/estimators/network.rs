//! The OpenVO network as a motion estimator: flow on the model window of each frame, the
//! road-plane metric depth prior from the camera mount, the network, and its uncertainty (the
//! matrix Fisher concentration for rotation, the variance head for translation) as the step's
//! covariance.

use std::path::Path;

use burn::prelude::*;
use nalgebra::{Matrix3, Matrix6, Rotation3, Translation3, UnitQuaternion, Vector2, Vector3, Vector6};

use crate::core::estimator::{EstimateError, MotionEstimator, MotionStep, ScaleSource};
use crate::core::frame::Frame;
use crate::core::geometry::Pose3;
use crate::core::integrator::SharedBias;
use crate::model::fisher;
use crate::model::input::{
    context_input, flow_input_pyramid, flow_to_grid, road_plane_depth, Crop, GridCamera, PairInput, FLOW_HEIGHT,
    FLOW_WIDTH, GRID_HEIGHT, GRID_WIDTH, NETWORK_FLOW,
};
use crate::model::level_view::{levelling_rotation, rotate_grid_flow, yaw_turn};
use crate::model::OpenVoNet;
use crate::priors::depth_model::OnnxDepthModel;
use crate::priors::flow::{dense_flow_between, photometric_consistency, FlowField};
use crate::priors::pyramid::ImageF32;
use crate::priors::road::RoadNormalEstimate;
use crate::priors::road_worker::RoadTrackerWorker;

use super::epipolar::{refine_rotation, RotationFit};
use super::mount_yaw::{one_decimal, MountYawTracker};
pub use super::network_step::WeightsError;
use super::network_step::{load_network, run_network, NetworkStep};
use super::road_scale::{direction_sigma, measure_step_from, LengthFusion, LengthSource, RoadScale, RoadView};
use super::travel::check_travel;
use super::windowed::{intrinsics, WindowedConfig, WindowedEstimator};

/// The mount prior the network's depth prior is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct NetworkPriors {
    /// Camera height above the ground, metres.
    pub camera_height: f64,
    /// Up direction of the ground in the optical frame, as mounted.
    pub ground_up_in_camera: Vector3<f64>,
    /// Measure the road's orientation from the flow and tilt the depth prior to it
    /// ([`RoadNormalTracker`]) instead of trusting `ground_up_in_camera`.
    pub track_road_normal: bool,
    /// Measure each step's length on the road ([`measure_step`]) and weigh it against the
    /// network's own.
    pub measure_road_scale: bool,
    /// Refine the network's rotation on the flow of the whole view ([`refine_rotation`]) where
    /// the network is unsure of it (large turns between distant frames).
    pub refine_rotation: bool,
    /// Show the network the pair from a camera turned level with the road (the tilt the road
    /// tracker measures, or the mount's), its motion turned back ([`crate::model::level_view`]):
    /// a camera pitched or rolled beyond the training mounts' ±4° / ±2° is seen as level. Only
    /// with the road-plane depth prior.
    pub level_view: bool,
    /// The camera looks backwards (its optical axis against the vehicle's forward direction):
    /// each pair is shown to the network backwards in time, so that the vehicle driving forward
    /// looks to it like a front camera's drive, the only kind it was trained on.
    pub looks_backwards: bool,
    /// The optical axis's yaw from the vehicle's axis (forward, or backward for a camera looking
    /// backwards), degrees, left positive, within ±90°. The levelled view also turns by it
    /// about the road's up, so that a camera yawed on its mount is seen looking straight along
    /// the axis, as in training (a yawed view the network was never shown costs it accuracy
    /// with every degree: `benches/camera_yaw.sh`). Beyond [`MAX_NETWORK_YAW_DEG`] the camera
    /// looks more to the side than along the axis.
    pub mount_yaw_deg: f64,
    /// Measure the camera's yaw from the direction of travel on straight road
    /// ([`MountYawTracker`]) and turn the view by it where it differs from `mount_yaw_deg`
    /// (a dashcam a few degrees off the car's axis is rarely declared).
    pub measure_mount_yaw: bool,
    /// The mount these priors are of (`base_from_camera`).
    pub base_from_camera: Pose3,
}

/// A mount yawed less than this (degrees) is taken as along the vehicle's axis: its view is not
/// turned (a front camera's steps stay as they were to the bit).
pub const MIN_TURNED_YAW_DEG: f64 = 0.01;

/// A camera yawed further than this from the vehicle's axis (forward or backward), degrees,
/// looks to the side: the network, trained on cameras along the axis and shown a view turned to
/// face it (which a camera looking sideways hardly sees), is replaced by the geometric
/// estimator (past 45° a camera sees more to the side than along the axis;
/// `benches/camera_yaw.sh` measures both estimators across the yaws).
pub const MAX_NETWORK_YAW_DEG: f64 = 50.0;

impl NetworkPriors {
    /// The priors of a camera mounted at `base_from_camera` (height = its z).
    pub fn for_mount(base_from_camera: &Pose3) -> Self {
        // The optical axis in the base frame (x forward, z up), and the vehicle's axis it faces.
        let axis = base_from_camera.rotation * Vector3::z();
        let facing = Vector3::x() * if axis.x < 0.0 { -1.0 } else { 1.0 };
        NetworkPriors {
            camera_height: base_from_camera.translation.vector.z,
            ground_up_in_camera: base_from_camera.rotation.inverse() * Vector3::z(),
            track_road_normal: true,
            measure_road_scale: true,
            refine_rotation: true,
            level_view: true,
            looks_backwards: axis.x < 0.0,
            mount_yaw_deg: (facing.x * axis.y - facing.y * axis.x).atan2(facing.dot(&axis)).to_degrees(),
            measure_mount_yaw: true,
            base_from_camera: *base_from_camera,
        }
    }

    /// The camera looks to the side ([`MAX_NETWORK_YAW_DEG`]).
    pub fn looks_sideways(&self) -> bool {
        self.mount_yaw_deg.abs() > MAX_NETWORK_YAW_DEG
    }
}

/// A depth model with the last frames' depth on the grid and its last error.
struct ModelDepth {
    model: OnnxDepthModel,
    /// (stamp, depth on the grid) of the last pair's two frames.
    recent: Vec<(i64, Vec<f32>)>,
    last_error: Option<String>,
}

/// Grey levels within which a flowed pixel counts as explained (the flow confidence): sensor
/// noise and exposure changes stay well inside it.
const FLOW_TOLERANCE: f32 = 12.0;

/// Network steps shorter than this keep their own length, metres (their direction, along which
/// the road measures the length, is not defined).
const MIN_ROAD_STEP_M: f64 = 0.01;

/// The network's relative length error is taken as at most this when weighing the road's
/// length against it (a variance head at its bounds must not make the weights non-finite).
const MAX_NETWORK_SIGMA: f64 = 10.0;

/// A pair the road does not measure from the network's length is tried again from it corrected
/// by the recent road factors when their median is further than this (`ln`) from 1: the
/// network's length bias drifts slowly along a drive, so the recent factors predict it.
const RETRY_LOG_FACTOR: f64 = 0.05;

/// A road measurement explaining less than this share of its road samples is compared with the
/// retries (from the recent road factor, then [`RETRY_FACTORS`]) and the best explained kept.
const WEAK_EXPLAINED: f64 = 0.5;

/// And if that fails too, from the network's length times these, the best explained fit kept:
/// a road warped from a length far off the truth is too far off for the flow to correct, and
/// the network's length can be off by a factor of 4 on long pairs, a car pulling away or one
/// creeping.
const RETRY_FACTORS: [f64; 6] = [1.25, 0.8, 2.0, 0.5, 4.0, 0.25];

/// A step's travel is predicted from the last step measured on the road no more than this
/// long before it ends, seconds.
const TRAVEL_PREDICTION_MAX_AGE_S: f64 = 0.5;

/// A predicted travel further than this from the network's length (bias-corrected by the recent
/// road factors; `ln`) keeps the network's length: a car pulling away or braking hard is not
/// moving as fast as it did a frame ago.
const PREDICTED_LENGTH_MAX_LOG: f64 = 0.1;

/// The motion of the last step measured on the road: the vehicle's velocity in the camera's
/// frame. The direction of travel along a turn is the chord's, the heading turned by half the
/// turn; without the half turn it is the camera's heading, which stays the same from pair to
/// pair while the camera is fixed to the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Travel {
    /// Velocity along the camera's heading at the step's start, m/s (first camera's frame).
    velocity: Vector3<f64>,
    /// Stamp of the step's last frame, ns.
    stamp_ns: i64,
}

impl Travel {
    /// The travel of `step` (`previous_from_current`), `dt_s` seconds long, ending at `stamp_ns`.
    fn of_step(step: &Pose3, dt_s: f64, stamp_ns: i64) -> Self {
        Travel { velocity: half_turn(&step.rotation).inverse() * step.translation.vector / dt_s, stamp_ns }
    }

    /// The translation of a step `dt_s` seconds long ending at `stamp_ns` that turns by
    /// `rotation`, at this velocity; `None` when this travel is too old for it.
    fn predict(&self, stamp_ns: i64, rotation: &UnitQuaternion<f64>, dt_s: f64) -> Option<Vector3<f64>> {
        let age_s = (stamp_ns - self.stamp_ns) as f64 * 1e-9;
        let fresh = age_s > 0.0 && age_s <= TRAVEL_PREDICTION_MAX_AGE_S;
        fresh.then(|| half_turn(rotation) * self.velocity * dt_s).filter(|t| t.iter().all(|v| v.is_finite()))
    }
}

/// Half of `rotation` (the same axis, half the angle): how far a turn's chord leaves its start.
fn half_turn(rotation: &UnitQuaternion<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(rotation.scaled_axis() * 0.5)
}

/// The step's length and direction measured on the road ([`measure_step_from`]) from `guess`
/// (the network's step; `turn_sigma` its direction's spread), the road first warped along
/// `predicted` where there is a prediction (the last road-measured travel: the network's
/// direction is typically 1–1.5° off the road's, its length 6 %, so from it nearly every pair
/// was warped twice; from the prediction most are warped once). Where that explains little of
/// the road (a step far too long or short is warped too far off for the flow), it is compared
/// with tries from the guess itself, then from it corrected by `recent_factor` (the recent road
/// factors), then from it longer and shorter ([`RETRY_FACTORS`]), and the best explained kept
/// (a fit that explains little of the road is usually a wrong length accepted).
fn measure_on_road(
    previous: &ImageF32,
    current: &ImageF32,
    view: &RoadView,
    guess: &Pose3,
    turn_sigma: Vector2<f64>,
    recent_factor: Option<f64>,
    predicted: Option<Vector3<f64>>,
) -> Option<RoadScale> {
    let measure_from = |factor: f64, first_warp: Option<Vector3<f64>>| {
        let mut scaled = *guess;
        scaled.translation.vector *= factor;
        measure_step_from(previous, current, view, &scaled, turn_sigma, first_warp)
            .ok()
            .flatten()
            .map(|r| RoadScale { factor: r.factor * factor, ..r })
    };
    let weak = |r: &Option<RoadScale>| r.as_ref().is_none_or(|r| r.explained_share() < WEAK_EXPLAINED);
    let best = |a: Option<RoadScale>, b: Option<RoadScale>| match (a, b) {
        (Some(a), Some(b)) => Some(if b.explained_share() > a.explained_share() { b } else { a }),
        (a, b) => a.or(b),
    };
    let mut road = measure_from(1.0, predicted);
    if weak(&road) && predicted.is_some() {
        road = best(road, measure_from(1.0, None));
    }
    if weak(&road) {
        if let Some(bias) = recent_factor.filter(|f| f.ln().abs() > RETRY_LOG_FACTOR) {
            road = best(road, measure_from(bias, None));
        }
    }
    if weak(&road) {
        road = RETRY_FACTORS.into_iter().map(|f| measure_from(f, None)).fold(road, best);
    }
    road
}

/// The road-plane depth prior of a pair as the network sees it.
struct PlanePrior {
    /// The rotation turning the camera level with the road, where the view is levelled.
    level: Option<Rotation3<f64>>,
    /// The road's up direction in the (levelled) view.
    up_seen: Vector3<f64>,
    /// The plane's depth on the grid, metres (0 where the ray misses it).
    depth: Vec<f32>,
}

/// The flow pyramids of a pair's two frames: (stamp, size, pyramid), the previous frame first.
type PairPyramids = Vec<(i64, (u32, u32), Vec<ImageF32>)>;

/// The flow of the pair in `pyramids` (the previous frame first) forwards in time
/// (`backwards` false) or from its current frame back to its previous one, if it could be
/// computed.
fn pair_flow(pyramids: &PairPyramids, backwards: bool) -> Option<FlowField> {
    let (from, to) = if backwards { (1, 0) } else { (0, 1) };
    dense_flow_between(&pyramids[from].2, &pyramids[to].2, &NETWORK_FLOW).ok()
}

/// A pair whose flow on the grid has a median magnitude under this (grid pixels), and whose
/// network step is slower than [`STANDING_MAX_NETWORK_SPEED`], is the camera standing still.
/// Measured on synthetic drives (sensor noise 1.5 grey levels): standing, medians 0.009–0.045;
/// creeping at 0.08 m/s, 0.058; at 0.2 m/s, 0.17. Slower creeping may be taken as standing. A
/// vehicle passing in front of a standing camera, under half of the view, does not move the
/// median.
const STANDING_FLOW_PX: f32 = 0.05;
/// See [`STANDING_FLOW_PX`], m/s: where the flow is near zero because the view has no texture
/// (fog, night), the network's step still speaks.
const STANDING_MAX_NETWORK_SPEED: f64 = 2.0;
/// Standard deviations reported for a standing step: translation, metres per axis (the motion
/// under the flow thresholds), and rotation, radians per axis.
const STANDING_SIGMA_M: f64 = 0.01;
const STANDING_SIGMA_RAD: f64 = 5e-4;

/// The median magnitude of the grid flow `[u…, v…]`, grid pixels.
fn median_flow(flow: &[f32]) -> f32 {
    let n = flow.len() / 2;
    if n == 0 {
        return f32::INFINITY;
    }
    let mut magnitude: Vec<f32> = (0..n).map(|i| flow[i].hypot(flow[n + i])).collect();
    *magnitude.select_nth_unstable_by(n / 2, f32::total_cmp).1
}

/// The network's rotation is refined on the flow ([`refine_rotation`]) when its reported
/// standard deviation (radians, the mean over the axes) is above this: large turns between
/// distant frames (held-out drive at 2.5 Hz: 0.0015–0.0025 in 4–5° turns, 0.0004–0.0005 on
/// the straight), where the refinement's backward flow is worth its time.
const REFINE_MIN_ROTATION_SIGMA: f64 = 0.001;

/// Added to the network's rotation variance (radians, each axis) before it is reported: the
/// Fisher concentration alone was five times overconfident on the real KITTI 06 clip (rotation
/// error 0.15° RMS a 0.2 s pair, reported 0.03°: 8 % of the pairs within the 95 % ellipsoid),
/// while honest or underconfident on the synthetic drives (`cargo bench --bench
/// step_covariance`). Set from that clip, as the road's floors are, so it is no held-out check
/// of itself; the refinement's gate reads the network's own spread.
pub const ROTATION_SIGMA_FLOOR_RAD: f64 = 0.0015;

/// The time between the network's keyframes, seconds.
pub const NETWORK_KEYFRAME_INTERVAL_S: f64 = 0.2;

/// The network estimator.
pub struct NetworkEstimator {
    net: OpenVoNet,
    device: Device,
    priors: NetworkPriors,
    road: RoadTrackerWorker,
    /// A user's depth model replacing the road plane.
    depth_model: Option<ModelDepth>,
    /// The flow pyramids of the last pair's two frames (the next pair starts from one of them:
    /// the keyframe or the last frame): (stamp, size, pyramid).
    cache: PairPyramids,
    /// The last pair's flow confidence ([`photometric_consistency`]).
    flow_confidence: Option<f32>,
    /// The road's measurements of the steps' length, weighed against the network's.
    length: LengthFusion,
    /// Where the last step's length came from.
    last_length: Option<LengthSource>,
    /// The last step's rotation refinement on the flow, if it was refined.
    last_rotation_fit: Option<RotationFit>,
    /// The last step measured on the road, which predicts where the road is first warped along
    /// in the next.
    last_travel: Option<Travel>,
    /// The rotation the last pair's view was levelled by, if it was.
    last_levelling: Option<Rotation3<f64>>,
    /// Whether the last pair was measured backwards in time (the camera reversing).
    last_reversed: bool,
    /// What measures the motion of a camera looking to the side instead of the network.
    sideways: Option<WindowedEstimator>,
    /// The camera's yaw measured from the direction of travel.
    mount_yaw: MountYawTracker,
}

/// The geometric estimator for a camera whose `priors` say it looks to the side.
fn sideways_estimator(priors: &NetworkPriors) -> Option<WindowedEstimator> {
    priors.looks_sideways().then(|| WindowedEstimator::new(WindowedConfig::for_mount(&priors.base_from_camera)))
}

impl NetworkEstimator {
    /// The step out: its scale confidence from the translation's reported spread, and the road
    /// tracker told the motion.
    fn step(&mut self, previous_from_current: Pose3, covariance: Matrix6<f64>, dt_s: f64) -> MotionStep {
        let t = previous_from_current.translation.vector;
        let sigma_t = (covariance[(0, 0)] + covariance[(1, 1)] + covariance[(2, 2)]).sqrt();
        let scale_confidence = (1.0 / (1.0 + sigma_t / t.norm().max(0.1))).clamp(0.0, 1.0);
        self.road.set_motion(&previous_from_current, dt_s, self.priors.camera_height);
        MotionStep { previous_from_current, covariance, scale_confidence }
    }

    /// The estimator with the weights shipped in the binary (`models/openvo-cpu.*`).
    pub fn shipped(priors: NetworkPriors) -> Result<Self, WeightsError> {
        let (net, device) = load_network(None)?;
        Ok(Self::with_net(net, device, priors))
    }

    /// The estimator with weights from `weights` (burnpack; see [`load_network`]).
    pub fn from_file(weights: &Path, priors: NetworkPriors) -> Result<Self, WeightsError> {
        let (net, device) = load_network(Some(weights))?;
        Ok(Self::with_net(net, device, priors))
    }

    fn with_net(net: OpenVoNet, device: Device, priors: NetworkPriors) -> Self {
        let road = RoadTrackerWorker::new(priors.ground_up_in_camera);
        NetworkEstimator {
            net,
            device,
            road,
            depth_model: None,
            cache: Vec::new(),
            flow_confidence: None,
            length: LengthFusion::new(),
            last_length: None,
            last_rotation_fit: None,
            last_travel: None,
            last_levelling: None,
            last_reversed: false,
            sideways: sideways_estimator(&priors),
            mount_yaw: MountYawTracker::new(priors.mount_yaw_deg),
            priors,
        }
    }

    /// Takes the depth prior from `model` instead of the road plane.
    pub fn with_depth_model(mut self, model: OnnxDepthModel) -> Self {
        self.depth_model = Some(ModelDepth { model, recent: Vec::new(), last_error: None });
        self
    }

    /// The road orientation the last step's depth prior used (measured up to the frame before
    /// it, or the mount as configured).
    pub fn road_estimate(&self) -> RoadNormalEstimate {
        self.road.estimate()
    }

    /// Both frames' depth from the depth model, when there is one and it ran (else the road
    /// plane is used, and the error is kept for the diagnostics). The pair's depths are kept:
    /// the next pair starts from one of its frames (the keyframe or the last frame).
    fn model_depth(&mut self, previous: &Frame, current: &Frame, crop: &Crop) -> Option<(Vec<f32>, Vec<f32>)> {
        let ModelDepth { model, recent, last_error } = self.depth_model.as_mut()?;
        let mut depth_of = |frame: &Frame| -> Option<Vec<f32>> {
            if let Some((_, d)) = recent.iter().find(|(stamp, _)| *stamp == frame.stamp_ns) {
                return Some(d.clone());
            }
            model.depth_on_grid(&frame.image, crop).map_err(|e| *last_error = Some(e.to_string())).ok()
        };
        let d0 = depth_of(previous)?;
        let d1 = depth_of(current)?;
        *recent = vec![(previous.stamp_ns, d0.clone()), (current.stamp_ns, d1.clone())];
        Some((d0, d1))
    }

    /// The depth prior's diagnostics: the depth model's, or the road plane's tilt.
    fn depth_diagnostics(&self) -> Vec<(String, String)> {
        if let Some(ModelDepth { model, recent, last_error }) = &self.depth_model {
            let coverage = recent.last().map(|(_, d)| d.iter().filter(|v| **v > 0.0).count() as f64 / d.len() as f64);
            return vec![
                ("depth_prior".into(), format!("depth model {}", model.describe())),
                ("depth_prior_coverage".into(), coverage.map(|c| format!("{c:.3}")).unwrap_or_else(|| "n/a".into())),
                ("depth_prior_last_error".into(), last_error.clone().unwrap_or_else(|| "none".into())),
            ];
        }
        let (text, confidence) = if self.priors.track_road_normal {
            let e = self.road.estimate();
            (e.to_string(), e.confidence())
        } else {
            ("road plane from the mount as configured (tracking off)".to_string(), 0.0)
        };
        vec![("depth_prior".into(), text), ("depth_prior_tilt_confidence".into(), format!("{confidence:.3}"))]
    }

    /// The road-plane depth prior of a pair from the road's up direction `up` (the camera's
    /// frame), seen from a camera turned level with the road where `level_view`.
    fn plane_prior(&self, up: &Vector3<f64>, grid_camera: &GridCamera, level_view: bool) -> PlanePrior {
        let yaw = self.yaw_in_use_deg();
        let turn = (yaw.abs() >= MIN_TURNED_YAW_DEG).then(|| yaw_turn(yaw.to_radians()));
        let level = levelling_rotation(up).filter(|_| level_view).map(|q| turn.map_or(q, |turn| turn * q));
        let up_seen = level.map_or(*up, |q| q * up);
        let depth = road_plane_depth(grid_camera, &up_seen.cast::<f32>(), self.priors.camera_height as f32);
        PlanePrior { level, up_seen, depth }
    }

    /// The pair measured the other way round in time (for a front camera reversing, the current
    /// frame first, which looks like driving forward) and the step inverted, where the road's
    /// flow says the camera went against the network's step `seen` ([`check_travel`];
    /// `already_reversing`: the last pair was measured so) and the inverted step agrees. `input`
    /// is the pair as the network saw it (levelled by `level`, the road's up `up_seen` there);
    /// the pyramids of the pair are in the cache; the flow the other way round is kept in
    /// `other_way` for the rotation refinement.
    fn measured_backwards(
        &self,
        input: &PairInput,
        seen: &NetworkStep,
        level: Option<&Rotation3<f64>>,
        up_seen: &Vector3<f64>,
        already_reversing: bool,
        other_way: &mut Option<FlowField>,
    ) -> Result<Option<NetworkStep>, EstimateError> {
        if seen.translation.norm() <= MIN_ROAD_STEP_M {
            return Ok(None);
        }
        let check = |step: &NetworkStep| {
            let rotation = fisher::mode(&step.fisher);
            check_travel(&input.flow, &input.depth_previous, &input.camera, &rotation, &step.translation, up_seen)
        };
        if !check(seen).is_some_and(|c| c.says_reversed(already_reversing)) {
            return Ok(None);
        }
        if other_way.is_none() {
            // The other way round from the order shown (a camera looking backwards is shown its
            // pairs backwards in time).
            *other_way = pair_flow(&self.cache, !self.priors.looks_backwards);
        }
        let Some(other_way) = other_way.as_ref().map(flow_to_grid) else {
            return Ok(None);
        };
        let reversed_input = PairInput {
            flow: match level {
                Some(q) => rotate_grid_flow(&other_way, &input.camera, q),
                None => other_way,
            },
            depth_previous: input.depth_current.clone(),
            depth_current: input.depth_previous.clone(),
            ..*input
        };
        let reversed = run_network(&self.net, &self.device, &reversed_input, None)?.inverse();
        // Kept only where the inverted step is the road's way round.
        Ok(check(&reversed).is_some_and(|c| c.as_given_px < c.reversed_px).then_some(reversed))
    }

    /// The yaw the view is turned by, degrees: the measured one where it is used
    /// ([`NetworkPriors::measure_mount_yaw`]; at most [`MAX_NETWORK_YAW_DEG`]), else the
    /// declared one.
    fn yaw_in_use_deg(&self) -> f64 {
        match self.priors.measure_mount_yaw {
            true => self.mount_yaw.yaw_in_use_deg().clamp(-MAX_NETWORK_YAW_DEG, MAX_NETWORK_YAW_DEG),
            false => self.priors.mount_yaw_deg,
        }
    }

    fn pyramid(&mut self, frame: &Frame, crop: &Crop) -> Vec<ImageF32> {
        let size = (frame.image.width, frame.image.height);
        match self.cache.iter().position(|(stamp, s, _)| *stamp == frame.stamp_ns && *s == size) {
            Some(i) => self.cache.swap_remove(i).2,
            None => flow_input_pyramid(&frame.image, crop),
        }
    }
}

/// The errors this estimator's steps share ([`MotionEstimator::shared_bias`]): the RMS over six
/// development drives (synthetic seeds 201–203, 2.5–10 Hz, 60–110° FoV, given) of the scale and
/// direction biases that best explain each drive's position errors (least squares of the error
/// on the biases' effect); the heading drift, which the steps' rotation covariances
/// underestimate, shows up as the yaw (0.3–2.5° there).
const NETWORK_SHARED_BIAS: SharedBias = SharedBias { scale: 0.002, pitch: 0.0007, yaw: 0.023, turn: 0.0 };

impl MotionEstimator for NetworkEstimator {
    fn name(&self) -> &str {
        match &self.sideways {
            Some(_) => "openvo-network (the geometric estimator: camera looking sideways)",
            None => "openvo-network",
        }
    }

    fn estimate(&mut self, previous: &Frame, current: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
        if let Some(sideways) = &mut self.sideways {
            return sideways.estimate(previous, current, dt_s);
        }
        // A step that is not refined (standing, refused, or a failed pair) reports no refinement.
        self.last_rotation_fit = None;
        let (w, h) = (current.image.width, current.image.height);
        if (previous.image.width, previous.image.height) != (w, h) {
            self.cache.clear();
            return Err(EstimateError::SizeChanged {
                previous: (previous.image.width, previous.image.height),
                current: (w, h),
            });
        }
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(EstimateError::MissingInput(format!("time step {dt_s} s")));
        }
        let camera = intrinsics(current)?;
        let crop = Crop::centred(w, h);
        let grid_camera = crop.camera_on(&camera, GRID_WIDTH, GRID_HEIGHT);
        // The intrinsics of the flow's 320×192 window (the road measurement, the refinement).
        let flow_camera = crop.camera_on(&camera, FLOW_WIDTH, FLOW_HEIGHT);
        // The road as measured up to the frame before; this frame is measured on the road
        // tracker's worker while the step goes on (its pair, every quarter second, is two
        // 640-wide flows: it was a quarter of the step's time on average).
        let road_up = (self.priors.track_road_normal && self.depth_model.is_none()).then(|| {
            let estimate = self.road.settle();
            self.road.observe(current.stamp_ns, &current.image, &camera);
            estimate
        });
        let up = road_up.map_or(self.priors.ground_up_in_camera, |estimate| estimate.up_in_camera);
        // Without a depth model the depth prior is the road plane, known before the flow: the
        // network's context tokens are computed beside the flow (whose last stages are too small
        // to spread over two cores themselves).
        let early_prior =
            self.depth_model.is_none().then(|| self.plane_prior(&up, &grid_camera, self.priors.level_view));
        let p0 = self.pyramid(previous, &crop);
        let (net, device) = (&self.net, &self.device);
        // A camera looking backwards sees a car driving forward as a front camera sees one
        // reversing: its pairs are shown to the network backwards in time, which it knows.
        let time_reversed = self.priors.looks_backwards;
        let ((p1, shown), context) = rayon::join(
            || {
                let p1 = flow_input_pyramid(&current.image, &crop);
                let (from, to) = if time_reversed { (&p1, &p0) } else { (&p0, &p1) };
                let shown = dense_flow_between(from, to, &NETWORK_FLOW);
                (p1, shown)
            },
            || {
                early_prior.as_ref().map(|prior| {
                    let (depth, intrinsics) = context_input(&prior.depth, &grid_camera, device);
                    net.context_tokens(depth, intrinsics)
                })
            },
        );
        let shown = shown.map_err(|e| EstimateError::TrackingFailed(e.to_string()));
        let (first, second) = if time_reversed { (&p1[0], &p0[0]) } else { (&p0[0], &p1[0]) };
        self.flow_confidence = shown.as_ref().ok().map(|d| photometric_consistency(first, second, d, FLOW_TOLERANCE));
        // The road measurement needs both windows after the pyramids go to the cache.
        let road_images =
            (self.priors.measure_road_scale && self.depth_model.is_none()).then(|| (p0[0].clone(), p1[0].clone()));
        self.cache = vec![(previous.stamp_ns, (w, h), p0), (current.stamp_ns, (w, h), p1)];
        let shown = shown?;
        let flow = flow_to_grid(&shown);
        // The pair's flow forwards and backwards in time, as far as they are computed.
        let (mut forward, mut backward) = if time_reversed { (None, Some(shown)) } else { (Some(shown), None) };
        let still = median_flow(&flow) < STANDING_FLOW_PX;
        let model_depth = self.model_depth(previous, current, &crop);
        // The network sees the pair from a camera turned level with the road (the road-plane
        // prior only: a depth model's maps are the real camera's).
        let prior = match early_prior {
            Some(prior) => prior,
            None => self.plane_prior(&up, &grid_camera, self.priors.level_view && model_depth.is_none()),
        };
        let PlanePrior { level, up_seen, depth: plane } = prior;
        self.last_levelling = level;
        let flow_seen = match &level {
            Some(q) => rotate_grid_flow(&flow, &grid_camera, q),
            None => flow,
        };
        let (depth_previous, depth_current) = model_depth.unwrap_or_else(|| (plane.clone(), plane));
        let input =
            PairInput { flow: flow_seen, depth_previous, depth_current, camera: grid_camera, dt_s: dt_s as f32 };
        let mut seen = run_network(&self.net, &self.device, &input, context)?;
        // The network knows only forward driving: where the road's flow says the camera went the
        // other way, the pair is measured the other way round in time.
        let already_reversing = std::mem::take(&mut self.last_reversed);
        let other_way = if time_reversed { &mut forward } else { &mut backward };
        if let Some(reversed) =
            self.measured_backwards(&input, &seen, level.as_ref(), &up_seen, already_reversing, other_way)?
        {
            seen = reversed;
            self.last_reversed = true;
        }
        if time_reversed {
            seen = seen.inverse();
        }
        // Back from the level camera.
        let real = seen.unlevelled(&level.unwrap_or_else(Rotation3::identity));
        let (a, t, translation_covariance) = (real.fisher, real.translation, real.translation_covariance);
        if still && t.norm() < STANDING_MAX_NETWORK_SPEED * dt_s {
            // Nothing moves in the view: the camera stands (a car at a light). The network's few
            // centimetres a frame there would add up while it waits.
            let previous_from_current = Pose3::identity();
            let (st, sr) = (STANDING_SIGMA_M.powi(2), STANDING_SIGMA_RAD.powi(2));
            let covariance = Matrix6::from_diagonal(&Vector6::new(st, st, st, sr, sr, sr));
            self.last_length = Some(LengthSource::Standing);
            self.last_travel = None;
            return Ok(self.step(previous_from_current, covariance, dt_s));
        }
        let rotation = UnitQuaternion::from_rotation_matrix(&fisher::mode(&a));
        let mut covariance = Matrix6::zeros();
        covariance.fixed_view_mut::<3, 3>(0, 0).copy_from(&translation_covariance);
        let fisher_covariance = fisher::rotation_covariance(&a, 1e-8);
        // The network's own spread: where it is above the refinement's gate, the turn is hard.
        let rotation_sigma = (fisher_covariance.trace() / 3.0).max(0.0).sqrt();
        let floor = Matrix3::identity() * ROTATION_SIGMA_FLOOR_RAD.powi(2);
        covariance.fixed_view_mut::<3, 3>(3, 3).copy_from(&(fisher_covariance + floor));
        let mut previous_from_current = Pose3::from_parts(Translation3::from(t), rotation);
        // The rotation is refined (after the road measurement) where the network is unsure of it.
        let refine =
            self.priors.refine_rotation && rotation_sigma > REFINE_MIN_ROTATION_SIGMA && t.norm() > MIN_ROAD_STEP_M;
        let recent_factor = self.length.recent_factor();
        // Where the road is first warped along: the last road-measured travel, at the network's
        // turn (its length the network's, bias-corrected, where they disagree).
        let network_length = t.norm() * recent_factor.unwrap_or(1.0);
        let predicted = self.last_travel.as_ref().and_then(|last| last.predict(current.stamp_ns, &rotation, dt_s)).map(
            |p| match (p.norm() / network_length).ln().abs() <= PREDICTED_LENGTH_MAX_LOG {
                true => p,
                false => p.normalize() * network_length,
            },
        );
        // A step too short to have a direction (standing still) keeps the network's length.
        if let Some((previous_window, current_window)) = road_images.filter(|_| t.norm() > MIN_ROAD_STEP_M) {
            let view = RoadView::new(&flow_camera, self.priors.ground_up_in_camera, self.priors.camera_height);
            let length = t.norm();
            let along = t / length;
            let network_covariance = covariance.fixed_view::<3, 3>(0, 0).into_owned();
            let along_variance = along.dot(&(network_covariance * along));
            // An unbounded variance head (not seen, but not excluded) leaves the road's length.
            let network_sigma = (along_variance.sqrt() / length).min(MAX_NETWORK_SIGMA);
            let turn_sigma = direction_sigma(&network_covariance, &along, length);
            // The flow the refinement still needs (backward, or forward for a camera looking
            // backwards), beside the road measurement.
            let pyramids = &self.cache;
            let missing = match (&forward, &backward) {
                (None, _) => Some(false),
                (_, None) => Some(true),
                _ => None,
            };
            let (road, missing_flow) = rayon::join(
                || {
                    let (previous, current) = (&previous_window, &current_window);
                    let guess = &previous_from_current;
                    measure_on_road(previous, current, &view, guess, turn_sigma, recent_factor, predicted)
                },
                || missing.filter(|_| refine).and_then(|backwards| pair_flow(pyramids, backwards)),
            );
            match missing {
                Some(false) => forward = missing_flow,
                Some(true) => backward = missing_flow,
                None => {}
            }
            let correction = self.length.correct(road, network_sigma);
            let corrected_length = length * correction.factor;
            let mut translation_covariance = correction.corrected_covariance(&network_covariance, &along, length);
            let mut direction = along;
            if let LengthSource::Road(r) = &correction.source {
                // The direction measured with the length (the network's as its prior).
                direction = r.direction;
                if self.priors.measure_mount_yaw && !self.last_reversed {
                    self.mount_yaw.observe(
                        &r.direction,
                        corrected_length,
                        &r.up,
                        &previous_from_current.rotation.to_rotation_matrix(),
                    );
                }
                // The road's tilt fitted with it, for the depth prior while the tracker has no
                // straight pairs of its own (a drive starting in a curve).
                if self.priors.track_road_normal {
                    self.road.add_step_road(&r.up);
                }
                translation_covariance = r.narrowed_across(&translation_covariance, corrected_length);
            }
            previous_from_current.translation.vector = direction * corrected_length;
            covariance.fixed_view_mut::<3, 3>(0, 0).copy_from(&translation_covariance);
            self.last_travel = matches!(correction.source, LengthSource::Road(_))
                .then(|| Travel::of_step(&previous_from_current, dt_s, current.stamp_ns));
            self.last_length = Some(correction.source);
        }
        // The rotation refined on the flow where the network is unsure of it, the direction of
        // travel (the road's, where it was measured) held: refined before the road measurement,
        // with the network's direction, the rotation would take up that direction's error.
        if refine {
            forward = forward.or_else(|| pair_flow(&self.cache, false));
            backward = backward.or_else(|| pair_flow(&self.cache, true));
            if let (Some(forward), Some(backward)) = (&forward, &backward) {
                self.last_rotation_fit =
                    refine_rotation(forward, backward, &flow_camera, &previous_from_current, rotation_sigma);
                if let Some(fit) = &self.last_rotation_fit {
                    previous_from_current.rotation = fit.rotation;
                }
            }
        }
        Ok(self.step(previous_from_current, covariance, dt_s))
    }

    fn reset(&mut self) {
        if let Some(sideways) = &mut self.sideways {
            sideways.reset();
        }
        self.cache.clear();
        self.road.forget_motion();
        self.last_reversed = false;
        self.last_travel = None;
    }

    /// The network is most accurate on pairs about 0.2 s apart (BENCHMARKS.md: 5 Hz against
    /// 10 and 20 Hz), and it was trained on 0.05–0.4 s.
    fn preferred_keyframe_interval_s(&self) -> f64 {
        match &self.sideways {
            Some(sideways) => sideways.preferred_keyframe_interval_s(),
            None => NETWORK_KEYFRAME_INTERVAL_S,
        }
    }

    /// The new height and road plane; the road tracker starts again from the new mount.
    fn set_mount(&mut self, base_from_camera: &Pose3) {
        self.priors = NetworkPriors {
            track_road_normal: self.priors.track_road_normal,
            measure_road_scale: self.priors.measure_road_scale,
            refine_rotation: self.priors.refine_rotation,
            level_view: self.priors.level_view,
            measure_mount_yaw: self.priors.measure_mount_yaw,
            ..NetworkPriors::for_mount(base_from_camera)
        };
        self.mount_yaw = MountYawTracker::new(self.priors.mount_yaw_deg);
        self.road.settle();
        self.road = RoadTrackerWorker::new(self.priors.ground_up_in_camera);
        self.length.clear();
        self.last_travel = None;
        self.sideways = sideways_estimator(&self.priors);
    }

    /// The yaw measured from the direction of travel, where it is used, less the declared one.
    fn mount_yaw_correction_deg(&self) -> f64 {
        match self.sideways.is_none() && self.priors.measure_mount_yaw {
            true => self.mount_yaw.yaw_in_use_deg() - self.priors.mount_yaw_deg,
            false => 0.0,
        }
    }

    fn shared_bias(&self) -> SharedBias {
        NETWORK_SHARED_BIAS
    }

    fn scale_source(&self) -> Option<ScaleSource> {
        if let Some(sideways) = &self.sideways {
            return sideways.scale_source();
        }
        if self.depth_model.is_some() {
            return Some(ScaleSource::Depth);
        }
        Some(match self.last_length.as_ref()? {
            LengthSource::Road(_) => ScaleSource::Road,
            LengthSource::RecentRoad { .. } => ScaleSource::RecentRoad,
            LengthSource::Network => ScaleSource::NetworkPrior,
            LengthSource::Standing => ScaleSource::Standing,
        })
    }

    fn prior_diagnostics(&self) -> Vec<(String, String)> {
        if let Some(sideways) = &self.sideways {
            let mut out = sideways.prior_diagnostics();
            out.push((
                "network".into(),
                format!(
                    "not used: the camera looks {:.0} deg to the side of the vehicle's axis (beyond {MAX_NETWORK_YAW_DEG:.0}), \
                     the geometric estimator measures the motion",
                    self.priors.mount_yaw_deg.abs()
                ),
            ));
            return out;
        }
        let measure = format!("DIS at 320x192: share of pixels the flow explains within {FLOW_TOLERANCE} grey levels");
        let mut out = super::flow_diagnostics(&measure, self.flow_confidence.map(f64::from));
        out.extend(self.depth_diagnostics());
        let length = match (&self.last_length, self.priors.measure_road_scale && self.depth_model.is_none()) {
            (_, false) => "the network's own (road measurement off)".to_string(),
            (None, true) => "n/a".to_string(),
            (Some(source), true) => source.to_string(),
        };
        out.push(("step_length".into(), length));
        out.push(("scale_source".into(), self.scale_source().map_or("n/a", |s| s.describe()).into()));
        let rotation = match (&self.last_rotation_fit, self.priors.refine_rotation) {
            (_, false) => "the network's (refinement off)".to_string(),
            (None, true) => "the network's".to_string(),
            (Some(fit), true) => format!(
                "refined on the flow by {:.3} deg ({} of {} samples explained)",
                fit.change.to_degrees(),
                fit.inliers,
                fit.samples
            ),
        };
        out.push(("step_rotation".into(), rotation));
        let yaw = self.yaw_in_use_deg();
        let view = match (&self.last_levelling, self.priors.level_view && self.depth_model.is_none()) {
            (_, false) => "as mounted (levelling off)".to_string(),
            (None, true) => "n/a".to_string(),
            (Some(q), true) if yaw.abs() >= MIN_TURNED_YAW_DEG => format!(
                "turned level with the road and {:.1} deg to face the vehicle's axis, {:.2} deg in all",
                -yaw,
                q.angle().to_degrees()
            ),
            (Some(q), true) => format!("turned level with the road by {:.2} deg", q.angle().to_degrees()),
        };
        out.push(("network_view".into(), view));
        let camera_yaw = match self.priors.measure_mount_yaw {
            true => self.mount_yaw.describe(),
            false => format!("{} deg as declared (not measured)", one_decimal(self.priors.mount_yaw_deg)),
        };
        out.push(("camera_yaw".into(), camera_yaw));
        let order = match (self.priors.looks_backwards, self.last_reversed) {
            (false, false) => "in time order",
            (false, true) => {
                "backwards in time: the road's flow has the camera going against the network's direction (reversing)"
            }
            (true, false) => "backwards in time: the camera looks backwards",
            (true, true) => {
                "in time order: the camera looks backwards, and the road's flow has it going against the network's direction (reversing)"
            }
        };
        out.push(("network_pair".into(), order.into()));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The step of a camera on a vehicle driving `length` metres along an arc that turns it by
    /// `turn` radians (about the camera's y axis, the road's up being −y), the camera looking
    /// `yaw` radians off the vehicle's axis.
    fn arc_step(length: f64, turn: f64, yaw: f64) -> Pose3 {
        let chord = if turn.abs() < 1e-12 { length } else { 2.0 * length / turn * (turn / 2.0).sin() };
        let heading = Rotation3::from_axis_angle(&Vector3::y_axis(), turn / 2.0 - yaw);
        let rotation = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), turn);
        Pose3::from_parts(Translation3::from(heading * Vector3::z() * chord), rotation)
    }

    #[test]
    fn the_last_travel_predicts_the_next_step_along_its_turn() {
        // 10 m/s, the camera 5° off the axis: 0.1 s along a turn of 2°, then 0.2 s of 4°.
        let yaw = 5f64.to_radians();
        let last = arc_step(1.0, 2f64.to_radians(), yaw);
        let travel = Travel::of_step(&last, 0.1, 1_000_000_000);
        let next = arc_step(2.0, 4f64.to_radians(), yaw);
        let predicted = travel.predict(1_200_000_000, &next.rotation, 0.2).expect("fresh");
        // The arc's chord is a little shorter than its length (0.2 mm here).
        assert!((predicted - next.translation.vector).norm() < 1e-3, "{predicted:?} against {next:?}");
        // Straight on, the same velocity.
        let straight = travel.predict(1_100_000_000, &UnitQuaternion::identity(), 0.1).unwrap();
        assert!((straight.norm() - 1.0).abs() < 1e-4, "{straight:?}");
        assert!((straight.normalize().x + yaw.sin()).abs() < 1e-12, "{straight:?}");
        // Too old, or not after it: no prediction.
        assert!(travel.predict(1_600_000_000, &next.rotation, 0.1).is_none());
        assert!(travel.predict(1_000_000_000, &next.rotation, 0.1).is_none());
    }
}
