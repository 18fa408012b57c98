//! ROS 2 message types spoken by openvo, as serde structs whose fields follow the exact order of
//! the `.msg` definitions in the repository's `msg/` folder (CDR is positional).
//!
//! `uint8[]` fields use `serde_bytes` (much faster than a `Vec<u8>` sequence) and `float64[36]`
//! uses `serde_big_array`. [`cdr`] turns them into and out of the bytes that travel on DDS and
//! sit in rosbag2 MCAP files.

pub mod cdr;
pub mod diagnostic_msgs;
pub mod geometry_msgs;
pub mod nav_msgs;
pub mod rosgraph_msgs;
pub mod sensor_msgs;
pub mod std_msgs;
pub mod std_srvs;
pub mod tf2_msgs;

pub use std_msgs::{Header, Time};

/// A message type with the ROS package and name it is known by on the wire.
pub trait RosMessage: serde::Serialize + serde::de::DeserializeOwned {
    /// ROS package, e.g. `sensor_msgs`.
    const PACKAGE: &'static str;
    /// Type name inside the package, e.g. `Image`.
    const NAME: &'static str;

    /// `package/msg/Name`, as ROS 2 tools print it.
    fn type_name() -> String {
        format!("{}/msg/{}", Self::PACKAGE, Self::NAME)
    }
}

macro_rules! ros_message {
    ($ty:ty, $pkg:literal, $name:literal) => {
        impl $crate::msgs::RosMessage for $ty {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $name;
        }
        impl ros2_client::Message for $ty {}
    };
}
pub(crate) use ros_message;
