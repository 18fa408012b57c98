//! Trajectory evaluation the way the literature does it: the KITTI odometry devkit and the
//! XVO/OpenVO evaluator (first-frame alignment only), plus ATE, scale error and per-frame RPE.

pub mod consistency;
pub mod metrics;
pub mod plot;
pub mod trajectory;

pub use metrics::{evaluate, EvalOptions, EvalReport};
pub use trajectory::{read_trajectory, Trajectory, TrajectoryFormat};
