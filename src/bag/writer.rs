//! Writing rosbag2 MCAP files.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;

use super::schema::ros2msg_schema;
use super::BagError;
use crate::msgs::cdr::to_payload;
use crate::msgs::RosMessage;

/// rosbag2's offered-QoS metadata for a reliable, volatile, keep-last topic.
pub const QOS_RELIABLE: &str = "- history: 1\n  depth: 10\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false";

/// rosbag2's offered-QoS metadata for a latched (reliable, transient local) topic: `/tf_static`.
pub const QOS_LATCHED: &str = "- history: 1\n  depth: 10\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 9223372036\n    nsec: 854775807\n  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n  avoid_ros_namespace_conventions: false";

/// An open bag being written.
pub struct BagWriter {
    path: String,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    sequence: u32,
}

impl BagWriter {
    /// Creates (truncates) a bag file.
    pub fn create(path: &str) -> Result<Self, BagError> {
        let file = File::create(path).map_err(|source| BagError::Io { path: path.into(), source })?;
        let writer = mcap::WriteOptions::new()
            .profile("ros2")
            .library("openvo")
            .compression(Some(mcap::Compression::Zstd))
            .create(BufWriter::new(file))
            .map_err(|e| BagError::Mcap { path: path.into(), why: e.to_string() })?;
        Ok(BagWriter { path: path.into(), writer, channels: HashMap::new(), sequence: 0 })
    }

    fn channel<M: RosMessage>(&mut self, topic: &str) -> Result<u16, BagError> {
        if let Some(id) = self.channels.get(topic) {
            return Ok(*id);
        }
        let type_name = M::type_name();
        let schema = ros2msg_schema(&type_name).ok_or_else(|| BagError::UnknownType(type_name.clone()))?;
        let mcap_err = |e: mcap::McapError| BagError::Mcap { path: self.path.clone(), why: e.to_string() };
        let schema_id = self.writer.add_schema(&type_name, "ros2msg", schema.as_bytes()).map_err(mcap_err)?;
        let mut metadata = BTreeMap::new();
        let qos = if topic == "/tf_static" { QOS_LATCHED } else { QOS_RELIABLE };
        metadata.insert("offered_qos_profiles".to_string(), qos.to_string());
        let mcap_err = |e: mcap::McapError| BagError::Mcap { path: self.path.clone(), why: e.to_string() };
        let id = self.writer.add_channel(schema_id, topic, "cdr", &metadata).map_err(mcap_err)?;
        self.channels.insert(topic.to_string(), id);
        Ok(id)
    }

    /// Appends a message on `topic`, logged at `log_time_ns`.
    pub fn write<M: RosMessage>(&mut self, topic: &str, log_time_ns: u64, message: &M) -> Result<(), BagError> {
        let channel_id = self.channel::<M>(topic)?;
        let data = to_payload(message).map_err(|e| BagError::Encode {
            type_name: M::type_name(),
            topic: topic.into(),
            why: e.to_string(),
        })?;
        self.sequence = self.sequence.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: self.sequence,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.writer
            .write_to_known_channel(&header, &data)
            .map_err(|e| BagError::Mcap { path: self.path.clone(), why: e.to_string() })
    }

    /// Writes the summary and closes the file.
    pub fn finish(mut self) -> Result<(), BagError> {
        self.writer.finish().map_err(|e| BagError::Mcap { path: self.path.clone(), why: e.to_string() })?;
        Ok(())
    }
}
