//! Node configuration: the ROS parameter table, parameter files, and `--ros-args`.
//!
//! ros2-client parses none of `--ros-args`; this module does, the way `rcl` does: remapping
//! rules (`-r from:=to`, `__ns`, `__node`), parameters (`-p name:=value`, `--params-file`).

pub mod names;
pub mod ros_args;
pub mod table;
pub mod yaml;

pub use table::{NodeParams, ParamValue};

/// What can be wrong with a configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParamError {
    /// A parameter the node does not have.
    #[error("unknown parameter '{name}' (from {source_of}); known parameters: {known}")]
    Unknown {
        /// Its name.
        name: String,
        /// Where it was set.
        source_of: String,
        /// The names the node has.
        known: String,
    },
    /// A value of the wrong type.
    #[error("parameter '{name}' (from {source_of}) must be {expected}, got {got}")]
    WrongType {
        /// Its name.
        name: String,
        /// Where it was set.
        source_of: String,
        /// The type it needs.
        expected: &'static str,
        /// What was given.
        got: String,
    },
    /// A value of the right type outside its range.
    #[error("parameter '{name}' = {value}: {why}")]
    OutOfRange {
        /// Its name.
        name: String,
        /// The value.
        value: String,
        /// The rule it breaks.
        why: String,
    },
    /// A malformed `--ros-args` argument.
    #[error("bad --ros-args: {0}")]
    BadArgument(String),
    /// A parameter file that cannot be read or parsed.
    #[error("parameter file {path}: {why}")]
    BadFile {
        /// The file.
        path: String,
        /// What is wrong.
        why: String,
    },
    /// A node or topic name that is not a valid ROS name.
    #[error("invalid ROS name '{name}': {why}")]
    BadName {
        /// The name.
        name: String,
        /// What is wrong.
        why: String,
    },
}
