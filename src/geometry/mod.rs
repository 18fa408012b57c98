//! Multiple-view geometry for the geometric estimator: the essential matrix with RANSAC, its
//! decomposition, triangulation, and a robust plane fit.

pub mod plane;
pub mod rng;
pub mod two_view;
