//! `tf2_msgs/TFMessage`.

use serde::{Deserialize, Serialize};

use super::geometry_msgs::TransformStamped;
use super::ros_message;

/// `tf2_msgs/msg/TFMessage`: the message of `/tf` and `/tf_static`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    /// Transforms.
    pub transforms: Vec<TransformStamped>,
}
ros_message!(TFMessage, "tf2_msgs", "TFMessage");
