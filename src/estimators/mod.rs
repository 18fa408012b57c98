//! Motion estimators that plug into the core pipeline, and the choice between them.

pub mod geometric;
pub mod network;

use std::path::PathBuf;

use crate::core::estimator::BoxedEstimator;
use crate::core::geometry::Pose3;
use geometric::{GeometricConfig, GeometricEstimator};
use network::{NetworkEstimator, NetworkPriors, WeightsError};

/// Which estimator measures the motion.
#[derive(Debug, Clone, PartialEq)]
pub enum EstimatorChoice {
    /// The OpenVO network: shipped weights (`None`) or a burnpack file.
    Network(Option<PathBuf>),
    /// The weight-free geometric estimator (essential matrix + road-plane scale).
    Geometric,
}

impl EstimatorChoice {
    /// From the `estimator` parameter (`network` | `geometric`) and the `weights` parameter
    /// (empty: the shipped weights).
    pub fn from_names(estimator: &str, weights: &str) -> Result<Self, String> {
        match estimator {
            "network" => Ok(EstimatorChoice::Network((!weights.is_empty()).then(|| PathBuf::from(weights)))),
            "geometric" => Ok(EstimatorChoice::Geometric),
            other => Err(format!("unknown estimator {other:?} (network, geometric)")),
        }
    }

    /// Builds the estimator for a camera mounted at `base_from_camera`.
    pub fn build(&self, base_from_camera: &Pose3) -> Result<BoxedEstimator, WeightsError> {
        Ok(match self {
            EstimatorChoice::Network(weights) => {
                let priors = NetworkPriors::for_mount(base_from_camera);
                Box::new(match weights {
                    Some(path) => NetworkEstimator::from_file(path, priors)?,
                    None => NetworkEstimator::shipped(priors)?,
                })
            }
            EstimatorChoice::Geometric => {
                Box::new(GeometricEstimator::new(GeometricConfig::for_mount(base_from_camera)))
            }
        })
    }
}
