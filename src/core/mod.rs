//! The ROS-free core: frames in, poses out. No I/O and no wall clock inside; the adapters (ROS
//! node, offline runner) feed it frames and read its outputs, so the same input gives the same
//! numbers everywhere.

pub mod camera;
pub mod clock;
pub mod distortion;
pub mod estimator;
pub mod frame;
pub mod geometry;
pub mod integrator;
pub mod pipeline;
pub mod platform;
pub mod scale_prior;
pub mod transform_tree;
