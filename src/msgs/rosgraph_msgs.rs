//! `rosgraph_msgs/Clock`.

use serde::{Deserialize, Serialize};

use super::{ros_message, Time};

/// `rosgraph_msgs/msg/Clock`: simulated time on `/clock`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Clock {
    /// Current simulated time.
    pub clock: Time,
}
ros_message!(Clock, "rosgraph_msgs", "Clock");
