//! Motion estimators that plug into the core pipeline, and the choice between them.

pub mod latency;
pub mod network_only;
pub mod network_step;
pub mod windowed;

use std::path::PathBuf;

use crate::core::estimator::BoxedEstimator;
use crate::core::geometry::Pose3;
use crate::priors::depth_model::{DepthModelError, OnnxDepthModel};
use network_only::NetworkOnlyEstimator;
use network_step::{NetworkStepper, WeightsError};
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
    /// The keyframe window over flow tracks with the network's step of every pair as a factor.
    Window {
        /// Shipped weights (`None`) or a burnpack file.
        weights: Option<PathBuf>,
        /// A user's ONNX depth model as the network's depth prior instead of the road plane.
        depth_model: Option<PathBuf>,
    },
    /// The weight-free geometric estimator: the keyframe window without network factors.
    Geometric,
    /// The network's own steps alone (an ablation; [`network_only`]).
    NetworkOnly {
        /// Shipped weights (`None`) or a burnpack file.
        weights: Option<PathBuf>,
        /// A user's ONNX depth model as the network's depth prior instead of the road plane.
        depth_model: Option<PathBuf>,
    },
}

impl Default for EstimatorChoice {
    /// The keyframe window with the shipped network's steps as factors.
    fn default() -> Self {
        EstimatorChoice::from_names("window", "").expect("a known estimator")
    }
}

impl EstimatorChoice {
    /// From the `estimator` parameter (`window` | `geometric` | `network-only`) and the `weights`
    /// parameter (empty: the shipped weights).
    pub fn from_names(estimator: &str, weights: &str) -> Result<Self, String> {
        let weights = (!weights.is_empty()).then(|| PathBuf::from(weights));
        match estimator {
            "window" => Ok(EstimatorChoice::Window { weights, depth_model: None }),
            "geometric" => Ok(EstimatorChoice::Geometric),
            "network-only" => Ok(EstimatorChoice::NetworkOnly { weights, depth_model: None }),
            other => Err(format!("unknown estimator {other:?} (window, geometric, network-only)")),
        }
    }

    /// The same choice, with the network's depth prior from an ONNX model (`None` or an empty
    /// path: the road plane). An error for the geometric estimator, which runs no network.
    pub fn with_depth_model(mut self, model: Option<PathBuf>) -> Result<Self, String> {
        let model = model.filter(|p| !p.as_os_str().is_empty());
        match (&mut self, model) {
            (EstimatorChoice::Window { depth_model, .. } | EstimatorChoice::NetworkOnly { depth_model, .. }, model) => {
                *depth_model = model
            }
            (EstimatorChoice::Geometric, None) => {}
            (EstimatorChoice::Geometric, Some(path)) => {
                return Err(format!(
                    "a depth model ({}) is the network's depth prior: the geometric estimator runs no network",
                    path.display()
                ))
            }
        }
        Ok(self)
    }

    /// Builds the estimator for a camera mounted at `base_from_camera`.
    pub fn build(&self, base_from_camera: &Pose3) -> Result<BoxedEstimator, BuildError> {
        let stepper =
            |weights: &Option<PathBuf>, depth_model: &Option<PathBuf>| -> Result<NetworkStepper, BuildError> {
                let stepper = NetworkStepper::new(weights.as_deref())?;
                Ok(match depth_model {
                    Some(path) => stepper.with_depth_model(OnnxDepthModel::load(path)?),
                    None => stepper,
                })
            };
        Ok(match self {
            EstimatorChoice::Window { weights, depth_model } => Box::new(
                WindowedEstimator::new(WindowedConfig::for_mount(base_from_camera))
                    .with_network(stepper(weights, depth_model)?),
            ),
            EstimatorChoice::Geometric => Box::new(WindowedEstimator::new(WindowedConfig::for_mount(base_from_camera))),
            EstimatorChoice::NetworkOnly { weights, depth_model } => {
                Box::new(NetworkOnlyEstimator::new(stepper(weights, depth_model)?, base_from_camera))
            }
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
