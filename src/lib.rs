//! openvo: open-world monocular metric visual odometry (OpenVO, CVPR 2026) with a ROS 2 node.
//!
//! The crate is a ROS-free [`core`] (clock, estimator seam, integrator, pipeline) with thin
//! adapters: the ROS 2 node ([`node`]), message conversions ([`convert`]), configuration
//! ([`params`]) and the evaluator ([`eval`]).

pub mod bag;
pub mod convert;
pub mod core;
pub mod estimators;
pub mod eval;
pub mod frontend;
pub mod fuzzing;
pub mod geometry;
pub mod heap;
pub mod io;
pub mod model;
pub mod msgs;
pub mod node;
pub mod params;
pub mod priors;
pub mod runner;
pub mod synth;
pub mod train;
pub mod window;
