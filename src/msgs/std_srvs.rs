//! `std_srvs/Trigger`.

use serde::{Deserialize, Serialize};

/// `std_srvs/srv/Trigger` request. ROS 2 gives empty structures one placeholder byte.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    /// Placeholder, always 0.
    pub structure_needs_at_least_one_member: u8,
}
impl ros2_client::Message for TriggerRequest {}

/// `std_srvs/srv/Trigger` response.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerResponse {
    /// Whether the trigger succeeded.
    pub success: bool,
    /// What happened.
    pub message: String,
}
impl ros2_client::Message for TriggerResponse {}
