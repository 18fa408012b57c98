//! The OpenVO network's own measurement of one pair: flow on the model window of each frame, the
//! road-plane metric depth prior from the ground as the window solved it (or a user's depth
//! model's), the network shown the pair from a camera turned level with that ground, and its
//! uncertainty — the matrix Fisher concentration for rotation, the variance head for
//! translation — as the step's covariance. The window ([`super::windowed`]) takes it as a
//! relative-pose factor, `--estimator network-only` ([`super::network_only`]) as the step;
//! nothing else is done to it here.

use std::path::Path;

use burn::module::Module;
use burn::prelude::*;
use burn::store::{BurnpackStore, ModuleSnapshot};
use nalgebra::{Matrix3, Matrix6, Rotation3, Vector3};

use crate::core::camera::PinholeCamera;
use crate::core::estimator::EstimateError;
use crate::core::frame::Frame;
use crate::model::fisher;
use crate::model::input::{
    batch, context_input, flow_input_pyramid, flow_to_grid, road_plane_depth, Crop, PairInput, GRID_HEIGHT, GRID_WIDTH,
    NETWORK_FLOW,
};
use crate::model::level_view::{levelling_rotation, rotate_grid_flow};
use crate::model::loss::matrices;
use crate::model::{ContextTokens, OpenVoConfig, OpenVoNet};
use crate::priors::depth_model::OnnxDepthModel;
use crate::priors::flow::dense_flow_between;
use crate::priors::pyramid::ImageF32;
use crate::window::problem::{Ground, PoseState};

/// A camera yawed further than this from the vehicle's axis (forward or backward), degrees,
/// looks to the side: the network was trained on cameras along the axis, and the window goes
/// without its steps (past 45° a camera sees more to the side than along the axis;
/// `benches/camera_yaw.sh` measures the estimators across the yaws).
pub const MAX_NETWORK_YAW_DEG: f64 = 50.0;

/// The shipped weights, aligned for zero-copy loading.
#[repr(C, align(256))]
struct Aligned<T: ?Sized>(T);
static SHIPPED_WEIGHTS: &Aligned<[u8]> = &Aligned(*include_bytes!("../../models/openvo-cpu.bpk"));
static SHIPPED_CONFIG: &str = include_str!("../../models/openvo-cpu.json");

/// Why weights could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum WeightsError {
    /// The configuration file.
    #[error("network configuration {path}: {why}")]
    Config {
        /// The file.
        path: String,
        /// The cause.
        why: String,
    },
    /// The weights file.
    #[error("network weights {path}: {why}")]
    Weights {
        /// The file.
        path: String,
        /// The cause.
        why: String,
    },
}

/// The network with the weights shipped in the binary (`models/openvo-cpu.*`), or those of a
/// burnpack file `weights` with the configuration beside it (`model.json` in the same folder, or
/// the file with the same stem and `.json`), ready for inference.
pub fn load_network(weights: Option<&Path>) -> Result<(OpenVoNet, Device), WeightsError> {
    let device = Device::flex();
    let Some(weights) = weights else {
        let config: OpenVoConfig = serde_json::from_str(SHIPPED_CONFIG)
            .map_err(|e| WeightsError::Config { path: "models/openvo-cpu.json".into(), why: e.to_string() })?;
        let mut net = config.init(&device);
        let mut store = BurnpackStore::from_static(&SHIPPED_WEIGHTS.0);
        net.load_from(&mut store)
            .map_err(|e| WeightsError::Weights { path: "models/openvo-cpu.bpk".into(), why: e.to_string() })?;
        return Ok((net.valid(), device));
    };
    let config_path = [weights.with_extension("json"), weights.with_file_name("model.json")]
        .into_iter()
        .find(|p| p.exists())
        .ok_or_else(|| WeightsError::Config {
            path: weights.with_extension("json").display().to_string(),
            why: "no configuration beside the weights".into(),
        })?;
    let text = std::fs::read_to_string(&config_path)
        .map_err(|e| WeightsError::Config { path: config_path.display().to_string(), why: e.to_string() })?;
    let config: OpenVoConfig = serde_json::from_str(&text)
        .map_err(|e| WeightsError::Config { path: config_path.display().to_string(), why: e.to_string() })?;
    let mut net = config.init(&device);
    let mut store = BurnpackStore::from_file(weights).auto_extension(false);
    net.load_from(&mut store)
        .map_err(|e| WeightsError::Weights { path: weights.display().to_string(), why: e.to_string() })?;
    Ok((net.valid(), device))
}

/// The network's output for one pair: `previous_from_current` as the Fisher parameter of its
/// rotation and its translation with the variance head's covariance.
#[derive(Debug, Clone)]
struct NetworkStep {
    fisher: Matrix3<f64>,
    translation: Vector3<f64>,
    translation_covariance: Matrix3<f64>,
}

impl NetworkStep {
    /// The step of a pair shown from a camera turned by `level` (virtual = q · real) back in the
    /// real camera: conjugated by q (real = qᵀ · virtual), the Fisher parameter with it
    /// (A_real = qᵀ A q), the variances turned.
    fn unlevelled(&self, level: &Rotation3<f64>) -> Self {
        let qm = level.matrix();
        NetworkStep {
            fisher: qm.transpose() * self.fisher * qm,
            translation: level.inverse() * self.translation,
            translation_covariance: qm.transpose() * self.translation_covariance * qm,
        }
    }
}

/// `net` on one pair: its step in the frame of the flow it was given (`context`: its context
/// tokens, when computed beforehand from the pair's first depth prior).
fn run_network(
    net: &OpenVoNet,
    device: &Device,
    input: &PairInput,
    context: Option<ContextTokens>,
) -> Result<NetworkStep, EstimateError> {
    let net_input = batch(std::slice::from_ref(input), device);
    let out = match context {
        Some(context) => net.infer_with_context(net_input, context),
        None => net.infer(net_input),
    };
    let failed = |e: String| EstimateError::TrackingFailed(e);
    let t = out.translation.try_to_vec_as::<f32>().map_err(|e| failed(e.to_string()))?;
    let lv = out.log_variance.try_to_vec_as::<f32>().map_err(|e| failed(e.to_string()))?;
    let step = NetworkStep {
        fisher: matrices(&out.fisher)[0],
        translation: Vector3::new(t[0] as f64, t[1] as f64, t[2] as f64),
        translation_covariance: Matrix3::from_diagonal(&Vector3::from_iterator(
            lv.iter().map(|v| (*v as f64).exp().max(1e-6)),
        )),
    };
    if !(step.fisher.iter().all(|x| x.is_finite()) && step.translation.iter().all(|x| x.is_finite())) {
        return Err(failed("non-finite network output".into()));
    }
    Ok(step)
}

/// The network's step of one pair, `previous_from_current` in the camera's optical frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NetworkMeasurement {
    /// The step: the Fisher distribution's mode and the translation head's metric translation.
    pub step: PoseState,
    /// Its covariance, (translation, rotation): the variance head's and the Fisher
    /// concentration's (radians, right perturbation of the step's rotation).
    pub covariance: Matrix6<f64>,
}

/// Runs the network on pairs of frames, keeping each frame's flow pyramid for the next pair.
pub struct NetworkStepper {
    net: OpenVoNet,
    device: Device,
    /// (stamp, size, flow pyramid of the model window) of the last frames seen.
    cache: Vec<(i64, (u32, u32), Vec<ImageF32>)>,
    /// A user's depth model as the depth prior instead of the road plane.
    depth_model: Option<ModelDepth>,
}

/// A depth model, the depths it gave the last pair's frames (the next pair starts from one of
/// them) and why it last failed (the road plane stood in).
struct ModelDepth {
    model: OnnxDepthModel,
    recent: Vec<(i64, Vec<f32>)>,
    last_error: Option<String>,
}

impl NetworkStepper {
    /// The network with weights `weights` (`None`: the shipped ones).
    pub fn new(weights: Option<&Path>) -> Result<Self, WeightsError> {
        let (net, device) = load_network(weights)?;
        Ok(NetworkStepper { net, device, cache: Vec::new(), depth_model: None })
    }

    /// Takes the depth prior from `model` instead of the road plane (where the model fails on a
    /// frame, the road plane stands in and the diagnostics say why).
    pub fn with_depth_model(mut self, model: OnnxDepthModel) -> Self {
        self.depth_model = Some(ModelDepth { model, recent: Vec::new(), last_error: None });
        self
    }

    /// Forgets the cached pyramids and depths.
    pub fn reset(&mut self) {
        self.cache.clear();
        if let Some(m) = &mut self.depth_model {
            m.recent.clear();
        }
    }

    /// The depth model's diagnostics (its file, the share of the grid it gave a depth, its last
    /// error); none without one.
    pub fn depth_diagnostics(&self) -> Vec<(String, String)> {
        let Some(ModelDepth { model, recent, last_error }) = &self.depth_model else { return Vec::new() };
        let coverage = recent.last().map(|(_, d)| d.iter().filter(|v| **v > 0.0).count() as f64 / d.len() as f64);
        vec![
            ("depth_prior".into(), format!("depth model {}", model.describe())),
            ("depth_prior_coverage".into(), coverage.map_or_else(|| "n/a".into(), |c| format!("{c:.3}"))),
            ("depth_prior_last_error".into(), last_error.clone().unwrap_or_else(|| "none".into())),
        ]
    }

    /// Both frames' depth on the grid from the depth model, where there is one and it ran.
    fn model_depth(&mut self, previous: &Frame, current: &Frame, crop: &Crop) -> Option<(Vec<f32>, Vec<f32>)> {
        let ModelDepth { model, recent, last_error } = self.depth_model.as_mut()?;
        let mut depth_of = |frame: &Frame| -> Option<Vec<f32>> {
            if let Some((_, d)) = recent.iter().find(|(stamp, _)| *stamp == frame.stamp_ns) {
                return Some(d.clone());
            }
            model.depth_on_grid(&frame.image, crop).map_err(|e| *last_error = Some(e.to_string())).ok()
        };
        let depths = depth_of(previous).zip(depth_of(current))?;
        *recent = vec![(previous.stamp_ns, depths.0.clone()), (current.stamp_ns, depths.1.clone())];
        Some(depths)
    }

    fn pyramid(&mut self, frame: &Frame, crop: &Crop) -> Vec<ImageF32> {
        let size = (frame.image.width, frame.image.height);
        match self.cache.iter().position(|(stamp, s, _)| *stamp == frame.stamp_ns && *s == size) {
            Some(i) => self.cache.swap_remove(i).2,
            None => flow_input_pyramid(&frame.image, crop),
        }
    }

    /// The network's step from `previous` to `current` (`dt_s` apart, same size), with intrinsics
    /// `camera` and the road plane `ground` (camera frame) as the depth prior, or the depth
    /// model's depths where it has them (then shown the camera's own view: the model's maps are
    /// of it).
    pub fn measure(
        &mut self,
        previous: &Frame,
        current: &Frame,
        camera: &PinholeCamera,
        ground: &Ground,
        dt_s: f64,
    ) -> Result<NetworkMeasurement, EstimateError> {
        let failed = |e: String| EstimateError::TrackingFailed(format!("network: {e}"));
        let (w, h) = (current.image.width, current.image.height);
        let crop = Crop::centred(w, h);
        let grid_camera = crop.camera_on(camera, GRID_WIDTH, GRID_HEIGHT);
        let (level, depth_previous, depth_current) = match self.model_depth(previous, current, &crop) {
            Some((d0, d1)) => (None, d0, d1),
            None => {
                // Shown from a camera level with the road (virtual = q · real), as in training.
                let level = levelling_rotation(&ground.up);
                let up_seen = level.map_or(ground.up, |q| q * ground.up);
                let plane = road_plane_depth(&grid_camera, &up_seen.cast::<f32>(), ground.height as f32);
                (level, plane.clone(), plane)
            }
        };
        let p0 = self.pyramid(previous, &crop);
        let (net, device) = (&self.net, &self.device);
        // The context tokens need only the depth prior: computed beside the flow.
        let ((p1, flow), context) = rayon::join(
            || {
                let p1 = flow_input_pyramid(&current.image, &crop);
                let flow = dense_flow_between(&p0, &p1, &NETWORK_FLOW);
                (p1, flow)
            },
            || {
                let (depth, intrinsics) = context_input(&depth_previous, &grid_camera, device);
                net.context_tokens(depth, intrinsics)
            },
        );
        self.cache = vec![(previous.stamp_ns, (w, h), p0), (current.stamp_ns, (w, h), p1)];
        let flow = flow_to_grid(&flow.map_err(|e| failed(e.to_string()))?);
        let flow = match &level {
            Some(q) => rotate_grid_flow(&flow, &grid_camera, q),
            None => flow,
        };
        let input = PairInput { flow, depth_previous, depth_current, camera: grid_camera, dt_s: dt_s as f32 };
        let seen = run_network(&self.net, &self.device, &input, Some(context)).map_err(|e| match e {
            EstimateError::TrackingFailed(why) => failed(why),
            other => other,
        })?;
        let real = seen.unlevelled(&level.unwrap_or_else(Rotation3::identity));
        let mut covariance = Matrix6::zeros();
        covariance.fixed_view_mut::<3, 3>(0, 0).copy_from(&real.translation_covariance);
        covariance.fixed_view_mut::<3, 3>(3, 3).copy_from(&fisher::rotation_covariance(&real.fisher, 1e-8));
        let step = PoseState { rotation: *fisher::mode(&real.fisher).matrix(), translation: real.translation };
        let finite =
            step.rotation.iter().chain(step.translation.iter()).chain(covariance.iter()).all(|v| v.is_finite());
        if !finite {
            return Err(failed("non-finite output".into()));
        }
        Ok(NetworkMeasurement { step, covariance })
    }
}
