//! Priors the motion estimators need, computed with no downloaded weights: dense optical flow
//! ([`flow`]) and the focal length of an uncalibrated camera ([`intrinsics`]); and a user's ONNX
//! depth model behind the `onnx` feature ([`depth_model`]).

pub mod depth_model;
mod dis;
pub mod flow;
pub mod intrinsics;
pub mod pyramid;
mod variational;
