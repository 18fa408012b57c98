//! `diagnostic_msgs/{DiagnosticArray, DiagnosticStatus, KeyValue}`.

use serde::{Deserialize, Serialize};

use super::{ros_message, Header};

/// `diagnostic_msgs/msg/KeyValue`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct KeyValue {
    /// Key.
    pub key: String,
    /// Value.
    pub value: String,
}
ros_message!(KeyValue, "diagnostic_msgs", "KeyValue");

/// `diagnostic_msgs/msg/DiagnosticStatus`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticStatus {
    /// One of the `LEVEL_*` constants.
    pub level: u8,
    /// Name of the component.
    pub name: String,
    /// Human-readable state.
    pub message: String,
    /// Hardware identifier.
    pub hardware_id: String,
    /// Details.
    pub values: Vec<KeyValue>,
}
ros_message!(DiagnosticStatus, "diagnostic_msgs", "DiagnosticStatus");

impl DiagnosticStatus {
    /// Everything is fine.
    pub const LEVEL_OK: u8 = 0;
    /// Degraded.
    pub const LEVEL_WARN: u8 = 1;
    /// Not working.
    pub const LEVEL_ERROR: u8 = 2;
    /// No recent data.
    pub const LEVEL_STALE: u8 = 3;
}

/// `diagnostic_msgs/msg/DiagnosticArray`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DiagnosticArray {
    /// Stamp.
    pub header: Header,
    /// Statuses.
    pub status: Vec<DiagnosticStatus>,
}
ros_message!(DiagnosticArray, "diagnostic_msgs", "DiagnosticArray");
