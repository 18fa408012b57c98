//! rosbag2 MCAP files: schema texts (`ros2msg`), writing and reading, without a ROS install.
//!
//! Files follow rosbag2's MCAP layout: profile `ros2`, schema encoding `ros2msg` with the full
//! dependency text, message encoding `cdr`, and the offered QoS in each channel's metadata.

pub mod dds;
mod prewalk;
pub mod reader;
pub mod schema;
pub mod writer;

pub use reader::{BagMessage, BagReader};
pub use writer::BagWriter;

/// Errors of bag reading and writing.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// File system trouble.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The MCAP layer refused.
    #[error("{path}: MCAP: {why}")]
    Mcap {
        /// The file.
        path: String,
        /// What the MCAP library said.
        why: String,
    },
    /// A message type with no known `.msg` definition.
    #[error("no .msg definition for {0}")]
    UnknownType(String),
    /// A message that does not encode.
    #[error("encoding a {type_name} for {topic}: {why}")]
    Encode {
        /// Its type.
        type_name: String,
        /// Its topic.
        topic: String,
        /// The cause.
        why: String,
    },
}
