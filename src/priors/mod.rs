//! Priors the motion estimators need, computed with no downloaded weights: dense optical flow
//! ([`flow`]), the focal length of an uncalibrated camera ([`intrinsics`]) and the road's
//! orientation for the metric depth prior ([`road`], measured on a worker thread by
//! [`road_worker`]); and a user's ONNX depth model behind the
//! `onnx` feature ([`depth_model`]).

pub mod depth_model;
mod dis;
pub mod flow;
pub mod intrinsics;
pub mod pyramid;
pub mod road;
pub mod road_worker;
mod variational;
