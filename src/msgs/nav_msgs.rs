//! `nav_msgs/{Odometry, Path}`.

use serde::{Deserialize, Serialize};

use super::geometry_msgs::{PoseStamped, PoseWithCovariance, TwistWithCovariance};
use super::{ros_message, Header};

/// `nav_msgs/msg/Odometry`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    /// Stamp and the odometry frame (`odom`).
    pub header: Header,
    /// Body frame (`base_link`).
    pub child_frame_id: String,
    /// `odom_from_base` with covariance.
    pub pose: PoseWithCovariance,
    /// Body velocity in `child_frame_id`.
    pub twist: TwistWithCovariance,
}
ros_message!(Odometry, "nav_msgs", "Odometry");

/// `nav_msgs/msg/Path`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    /// Stamp and frame of the poses.
    pub header: Header,
    /// Poses, oldest first.
    pub poses: Vec<PoseStamped>,
}
ros_message!(Path, "nav_msgs", "Path");
