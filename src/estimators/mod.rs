//! Motion estimators that plug into the core pipeline, and the choice between them.

pub mod epipolar;
pub mod mount_yaw;
pub mod network;
pub mod network_step;
pub mod road_scale;
pub mod travel;
pub mod windowed;

use std::path::PathBuf;

use crate::core::estimator::BoxedEstimator;
use crate::core::geometry::Pose3;
use crate::priors::depth_model::{DepthModelError, OnnxDepthModel};
use network::{NetworkEstimator, NetworkPriors, WeightsError};
use network_step::NetworkStepper;
use windowed::{WindowedConfig, WindowedEstimator};

/// Why an estimator could not be built.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    /// The network's weights.
    #[error(transparent)]
    Weights(#[from] WeightsError),
    /// The depth model.
    #[error(transparent)]
    DepthModel(#[from] DepthModelError),
}

/// Which estimator measures the motion.
#[derive(Debug, Clone, PartialEq)]
pub enum EstimatorChoice {
    /// The OpenVO network.
    Network {
        /// Shipped weights (`None`) or a burnpack file.
        weights: Option<PathBuf>,
        /// Tilt the depth prior to the road measured from the flow (else: the mount as
        /// configured); see [`NetworkPriors::track_road_normal`].
        track_road_normal: bool,
        /// Measure each step's length on the road and weigh it against the network's own; see
        /// [`NetworkPriors::measure_road_scale`].
        measure_road_scale: bool,
        /// Refine the network's rotation on the flow where it is unsure of it; see
        /// [`NetworkPriors::refine_rotation`].
        refine_rotation: bool,
        /// Show the network the pair from a camera turned level with the road; see
        /// [`NetworkPriors::level_view`].
        level_view: bool,
        /// Measure the camera's yaw from the direction of travel; see
        /// [`NetworkPriors::measure_mount_yaw`].
        measure_mount_yaw: bool,
        /// A user's ONNX depth model for the depth prior instead of the road plane.
        depth_model: Option<PathBuf>,
    },
    /// The keyframe window over flow tracks with the network's step of every pair as a factor.
    Window {
        /// Shipped weights (`None`) or a burnpack file.
        weights: Option<PathBuf>,
    },
    /// The weight-free geometric estimator: the keyframe window without network factors.
    Geometric,
}

impl Default for EstimatorChoice {
    /// The keyframe window with the shipped network's steps as factors.
    fn default() -> Self {
        EstimatorChoice::from_names("window", "").expect("a known estimator")
    }
}

impl EstimatorChoice {
    /// From the `estimator` parameter (`window` | `geometric` | `network`) and the `weights` parameter
    /// (empty: the shipped weights).
    pub fn from_names(estimator: &str, weights: &str) -> Result<Self, String> {
        match estimator {
            "network" => Ok(EstimatorChoice::Network {
                weights: (!weights.is_empty()).then(|| PathBuf::from(weights)),
                track_road_normal: true,
                measure_road_scale: true,
                refine_rotation: true,
                level_view: true,
                measure_mount_yaw: true,
                depth_model: None,
            }),
            "window" => Ok(EstimatorChoice::Window { weights: (!weights.is_empty()).then(|| PathBuf::from(weights)) }),
            "geometric" => Ok(EstimatorChoice::Geometric),
            other => Err(format!("unknown estimator {other:?} (network, window, geometric)")),
        }
    }

    /// The same choice, with the network's road tracking on or off (no effect on the geometric
    /// estimator, which fits the road in every frame).
    pub fn with_road_tracking(mut self, on: bool) -> Self {
        if let EstimatorChoice::Network { track_road_normal, .. } = &mut self {
            *track_road_normal = on;
        }
        self
    }

    /// The same choice, with the network's step lengths measured on the road or not (no effect
    /// on the geometric estimator, whose lengths are the road's alone).
    pub fn with_road_scale(mut self, on: bool) -> Self {
        if let EstimatorChoice::Network { measure_road_scale, .. } = &mut self {
            *measure_road_scale = on;
        }
        self
    }

    /// The same choice, with the network's rotation refined on the flow where it is unsure of it
    /// or not (no effect on the geometric estimator, whose rotation is the flow's alone).
    pub fn with_rotation_refinement(mut self, on: bool) -> Self {
        if let EstimatorChoice::Network { refine_rotation, .. } = &mut self {
            *refine_rotation = on;
        }
        self
    }

    /// The same choice, with the network shown a view levelled with the road or the camera's
    /// own (no effect on the geometric estimator, which takes the camera's tilt from the road).
    pub fn with_level_view(mut self, on: bool) -> Self {
        if let EstimatorChoice::Network { level_view, .. } = &mut self {
            *level_view = on;
        }
        self
    }

    /// The same choice, with the camera's yaw measured from the direction of travel or taken as
    /// declared (no effect on the geometric estimator, which needs no yaw).
    pub fn with_yaw_measurement(mut self, on: bool) -> Self {
        if let EstimatorChoice::Network { measure_mount_yaw, .. } = &mut self {
            *measure_mount_yaw = on;
        }
        self
    }

    /// The same choice, with the network's depth prior from an ONNX model (`None` or an empty
    /// path: the road plane). An error for the geometric estimator, which takes no depth model.
    pub fn with_depth_model(mut self, model: Option<PathBuf>) -> Result<Self, String> {
        let model = model.filter(|p| !p.as_os_str().is_empty());
        match (&mut self, model) {
            (EstimatorChoice::Network { depth_model, .. }, model) => *depth_model = model,
            (EstimatorChoice::Geometric | EstimatorChoice::Window { .. }, None) => {}
            (EstimatorChoice::Geometric | EstimatorChoice::Window { .. }, Some(path)) => {
                return Err(format!(
                    "a depth model ({}) needs the network estimator (--estimator network)",
                    path.display()
                ))
            }
        }
        Ok(self)
    }

    /// Builds the estimator for a camera mounted at `base_from_camera`.
    pub fn build(&self, base_from_camera: &Pose3) -> Result<BoxedEstimator, BuildError> {
        Ok(match self {
            EstimatorChoice::Network {
                weights,
                track_road_normal,
                measure_road_scale,
                refine_rotation,
                level_view,
                measure_mount_yaw,
                depth_model,
            } => {
                let priors = NetworkPriors {
                    track_road_normal: *track_road_normal,
                    measure_road_scale: *measure_road_scale,
                    refine_rotation: *refine_rotation,
                    level_view: *level_view,
                    measure_mount_yaw: *measure_mount_yaw,
                    ..NetworkPriors::for_mount(base_from_camera)
                };
                let mut estimator = match weights {
                    Some(path) => NetworkEstimator::from_file(path, priors)?,
                    None => NetworkEstimator::shipped(priors)?,
                };
                if let Some(path) = depth_model {
                    estimator = estimator.with_depth_model(OnnxDepthModel::load(path)?);
                }
                Box::new(estimator)
            }
            EstimatorChoice::Window { weights } => {
                let network = NetworkStepper::new(weights.as_deref())?;
                Box::new(WindowedEstimator::new(WindowedConfig::for_mount(base_from_camera)).with_network(network))
            }
            EstimatorChoice::Geometric => Box::new(WindowedEstimator::new(WindowedConfig::for_mount(base_from_camera))),
        })
    }
}

/// The flow prior's diagnostics: what `confidence` measures, and its last value in `[0, 1]`
/// (`n/a` before the first pair).
pub(crate) fn flow_diagnostics(measure: &str, confidence: Option<f64>) -> Vec<(String, String)> {
    vec![
        ("flow_prior".into(), measure.into()),
        ("flow_confidence".into(), confidence.map(|c| format!("{c:.3}")).unwrap_or_else(|| "n/a".into())),
    ]
}
