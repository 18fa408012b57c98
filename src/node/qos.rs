//! QoS profiles that match what ROS 2 tools expect (ros2-client's defaults differ from ROS 2's).

use ros2_client::qos::{Durability, History, WhenFull};
use ros2_client::QosProfile;

/// `sensor_data`: best effort, keep last 5, volatile.
pub fn sensor_data() -> QosProfile {
    QosProfile::subscription_default().history(History::KeepLast { depth: 5 })
}

/// Reliable keep-last `depth`, volatile.
pub fn reliable(depth: usize) -> QosProfile {
    QosProfile::publisher_default().reliability_reliable(WhenFull::DEFAULT).history(History::KeepLast { depth })
}

/// Reliable, transient local, keep last `depth`: late joiners get the last samples ("latched").
pub fn latched(depth: usize) -> QosProfile {
    reliable(depth).durability(Durability::TransientLocal)
}

/// The image subscriptions' QoS for the `input_qos` parameter.
pub fn input(choice: &str) -> QosProfile {
    if choice == "reliable" {
        reliable(100)
    } else {
        sensor_data()
    }
}
