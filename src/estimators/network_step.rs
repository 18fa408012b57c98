//! The OpenVO network's own measurement of one pair: flow on the model window of each frame, the
//! road-plane metric depth prior from the ground as the window solved it, the network shown the
//! pair from a camera turned level with that ground, and its uncertainty — the matrix Fisher
//! concentration for rotation, the variance head for translation — as the step's covariance.
//! The window ([`super::windowed`]) takes it as a relative-pose factor; nothing else is done to
//! it here.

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
use crate::priors::flow::dense_flow_between;
use crate::priors::pyramid::ImageF32;
use crate::window::problem::{Ground, PoseState};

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
pub(super) struct NetworkStep {
    pub(super) fisher: Matrix3<f64>,
    pub(super) translation: Vector3<f64>,
    pub(super) translation_covariance: Matrix3<f64>,
}

impl NetworkStep {
    /// The step the other way (`current_from_previous`): the rotation transposed (the Fisher
    /// parameter with it), the translation `−Rᵀ t`, its covariance turned by `Rᵀ`.
    pub(super) fn inverse(&self) -> Self {
        let r = fisher::mode(&self.fisher);
        let rt = r.matrix().transpose();
        NetworkStep {
            fisher: self.fisher.transpose(),
            translation: -(rt * self.translation),
            translation_covariance: rt * self.translation_covariance * r.matrix(),
        }
    }

    /// The step of a pair shown from a camera turned by `level` (virtual = q · real) back in the
    /// real camera: conjugated by q (real = qᵀ · virtual), the Fisher parameter with it
    /// (A_real = qᵀ A q), the variances turned.
    pub(super) fn unlevelled(&self, level: &Rotation3<f64>) -> Self {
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
pub(super) fn run_network(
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
}

impl NetworkStepper {
    /// The network with weights `weights` (`None`: the shipped ones).
    pub fn new(weights: Option<&Path>) -> Result<Self, WeightsError> {
        let (net, device) = load_network(weights)?;
        Ok(NetworkStepper { net, device, cache: Vec::new() })
    }

    /// Forgets the cached pyramids.
    pub fn reset(&mut self) {
        self.cache.clear();
    }

    fn pyramid(&mut self, frame: &Frame, crop: &Crop) -> Vec<ImageF32> {
        let size = (frame.image.width, frame.image.height);
        match self.cache.iter().position(|(stamp, s, _)| *stamp == frame.stamp_ns && *s == size) {
            Some(i) => self.cache.swap_remove(i).2,
            None => flow_input_pyramid(&frame.image, crop),
        }
    }

    /// The network's step from `previous` to `current` (`dt_s` apart, same size), with intrinsics
    /// `camera` and the road plane `ground` (camera frame) as the depth prior.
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
        // Shown from a camera level with the road (virtual = q · real), as in training.
        let level = levelling_rotation(&ground.up);
        let up_seen = level.map_or(ground.up, |q| q * ground.up);
        let depth = road_plane_depth(&grid_camera, &up_seen.cast::<f32>(), ground.height as f32);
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
                let (depth, intrinsics) = context_input(&depth, &grid_camera, device);
                net.context_tokens(depth, intrinsics)
            },
        );
        self.cache = vec![(previous.stamp_ns, (w, h), p0), (current.stamp_ns, (w, h), p1)];
        let flow = flow_to_grid(&flow.map_err(|e| failed(e.to_string()))?);
        let flow = match &level {
            Some(q) => rotate_grid_flow(&flow, &grid_camera, q),
            None => flow,
        };
        let input = PairInput {
            flow,
            depth_previous: depth.clone(),
            depth_current: depth,
            camera: grid_camera,
            dt_s: dt_s as f32,
        };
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
