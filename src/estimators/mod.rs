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
    /// The OpenVO network.
    Network {
        /// Shipped weights (`None`) or a burnpack file.
        weights: Option<PathBuf>,
        /// Tilt the depth prior to the road measured from the flow (else: the mount as
        /// configured); see [`NetworkPriors::track_road_normal`].
        track_road_normal: bool,
    },
    /// The weight-free geometric estimator (essential matrix + road-plane scale).
    Geometric,
}

impl EstimatorChoice {
    /// From the `estimator` parameter (`network` | `geometric`) and the `weights` parameter
    /// (empty: the shipped weights).
    pub fn from_names(estimator: &str, weights: &str) -> Result<Self, String> {
        match estimator {
            "network" => Ok(EstimatorChoice::Network {
                weights: (!weights.is_empty()).then(|| PathBuf::from(weights)),
                track_road_normal: true,
            }),
            "geometric" => Ok(EstimatorChoice::Geometric),
            other => Err(format!("unknown estimator {other:?} (network, geometric)")),
        }
    }

    /// The same choice, with the network's road tracking on or off (no effect on the geometric
    /// estimator, which fits the road in every frame).
    pub fn with_road_tracking(self, on: bool) -> Self {
        match self {
            EstimatorChoice::Network { weights, .. } => EstimatorChoice::Network { weights, track_road_normal: on },
            other => other,
        }
    }

    /// Builds the estimator for a camera mounted at `base_from_camera`.
    pub fn build(&self, base_from_camera: &Pose3) -> Result<BoxedEstimator, WeightsError> {
        Ok(match self {
            EstimatorChoice::Network { weights, track_road_normal } => {
                let priors = NetworkPriors {
                    track_road_normal: *track_road_normal,
                    ..NetworkPriors::for_mount(base_from_camera)
                };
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
