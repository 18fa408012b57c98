//! Two-view geometry for the window's new keyframes: the essential matrix with RANSAC, its
//! decomposition and triangulation.

pub mod rng;
pub mod two_view;
