//! Conversions between ROS messages and the core's types, shared by the node, the bag tools and
//! the offline runner. Pure functions: no I/O.

pub mod camera_info;
pub mod image;
pub mod outputs;
pub mod tf;
