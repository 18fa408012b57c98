//! The OpenVO network (burn), its inputs, loss and the matrix Fisher rotation distribution.

pub mod fisher;
pub mod flow3d;
pub mod input;
pub mod level_view;
pub mod loss;
pub mod net;
mod stem_kernel;

pub use net::{ContextTokens, NetInput, NetOutput, OpenVoConfig, OpenVoNet};
