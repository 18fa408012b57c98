//! Priors the motion estimators need, computed with no downloaded weights: dense optical flow
//! ([`flow`]).

pub mod flow;
pub mod pyramid;
