//! Motion estimators that plug into the core pipeline.

pub mod geometric;
