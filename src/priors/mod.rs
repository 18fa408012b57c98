//! Priors the motion estimators need, computed with no downloaded weights: dense optical flow
//! ([`flow`]).

mod dis;
pub mod flow;
pub mod pyramid;
mod variational;
