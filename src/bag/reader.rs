//! Reading rosbag2 MCAP files (a single `.mcap` or a rosbag2 directory with `metadata.yaml`).
//! A truncated or corrupt file yields what precedes the damage and says where it stopped.

use std::path::{Path, PathBuf};

use super::BagError;

/// One message of a bag.
#[derive(Debug, Clone, PartialEq)]
pub struct BagMessage {
    /// Topic.
    pub topic: String,
    /// ROS type, `pkg/msg/Type`.
    pub type_name: String,
    /// Log time, nanoseconds.
    pub log_time_ns: u64,
    /// CDR payload (with its 4-byte header).
    pub data: Vec<u8>,
}

/// All messages of a bag, in file order, and what stopped the reading early, if anything.
#[derive(Debug, Clone, Default)]
pub struct BagReader {
    /// Messages read.
    pub messages: Vec<BagMessage>,
    /// Why reading stopped before the end (corruption, truncation), naming the file and the
    /// number of messages read before it.
    pub damage: Option<String>,
}

fn mcap_files(path: &Path) -> Result<Vec<PathBuf>, BagError> {
    if path.is_dir() {
        let entries =
            std::fs::read_dir(path).map_err(|source| BagError::Io { path: path.display().to_string(), source })?;
        let mut files: Vec<PathBuf> = entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "mcap"))
            .collect();
        files.sort();
        if files.is_empty() {
            return Err(BagError::Io {
                path: path.display().to_string(),
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no .mcap file in the bag directory"),
            });
        }
        Ok(files)
    } else {
        Ok(vec![path.to_path_buf()])
    }
}

impl BagReader {
    /// Reads every message of a bag file or rosbag2 directory.
    pub fn open(path: &Path) -> Result<Self, BagError> {
        let mut out = BagReader::default();
        for file in mcap_files(path)? {
            let name = file.display().to_string();
            let bytes = std::fs::read(&file).map_err(|source| BagError::Io { path: name.clone(), source })?;
            if !out.read_mcap(&name, &bytes)? {
                return Ok(out);
            }
        }
        Ok(out)
    }

    /// Reads one MCAP file's bytes (`name` for messages); a bag of one file.
    pub fn from_bytes(name: &str, bytes: &[u8]) -> Result<Self, BagError> {
        let mut out = BagReader::default();
        out.read_mcap(name, bytes)?;
        Ok(out)
    }

    /// Appends the messages of one MCAP file; `Ok(false)` when it was damaged (reading stops
    /// there and `damage` says where), an error when not one message could be read.
    fn read_mcap(&mut self, name: &str, bytes: &[u8]) -> Result<bool, BagError> {
        // Only well-formed records reach the `mcap` reader (which trusts the lengths it reads:
        // see `prewalk`).
        let intact = super::prewalk::intact_prefix(bytes);
        let stream = mcap::MessageStream::new_with_options(
            &bytes[..intact.len],
            enumset::EnumSet::only(mcap::read::Options::IgnoreEndMagic),
        )
        .map_err(|e| BagError::Mcap { path: name.into(), why: e.to_string() })?;
        let before = self.messages.len();
        let mut stream_error = None;
        for item in stream {
            match item {
                Ok(m) => self.messages.push(BagMessage {
                    topic: m.channel.topic.clone(),
                    type_name: m.channel.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
                    log_time_ns: m.log_time,
                    data: m.data.into_owned(),
                }),
                Err(e) => {
                    stream_error = Some(e.to_string());
                    break;
                }
            }
        }
        let read = self.messages.len() - before;
        // The pre-walk's account of the damage is the more precise one once messages were read.
        let why = match (stream_error, intact.damage) {
            (None, None) => return Ok(true),
            (Some(e), _) if read == 0 => e,
            (Some(e), damage) => damage.unwrap_or(e),
            (None, Some(damage)) => damage,
        };
        if read == 0 {
            return Err(BagError::Mcap { path: name.into(), why: format!("no message could be read: {why}") });
        }
        self.damage = Some(format!("{name}: reading stopped after {read} messages: {why}"));
        Ok(false)
    }

    /// Topics with their type, in first-appearance order.
    pub fn topics(&self) -> Vec<(String, String)> {
        let mut out: Vec<(String, String)> = Vec::new();
        for m in &self.messages {
            if !out.iter().any(|(t, _)| *t == m.topic) {
                out.push((m.topic.clone(), m.type_name.clone()));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bag::BagWriter;
    use crate::msgs::rosgraph_msgs::Clock;
    use crate::msgs::Time;

    #[test]
    fn round_trip_and_truncation() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("b.mcap");
        let mut w = BagWriter::create(path.to_str().unwrap()).unwrap();
        for i in 0..100 {
            w.write("/clock", i * 1000, &Clock { clock: Time::from_nanos(i as i64 * 1000) }).unwrap();
        }
        w.finish().unwrap();
        let r = BagReader::open(&path).unwrap();
        assert_eq!(r.messages.len(), 100);
        assert!(r.damage.is_none());
        assert_eq!(r.topics(), vec![("/clock".to_string(), "rosgraph_msgs/msg/Clock".to_string())]);
        let c: Clock = crate::msgs::cdr::from_payload(&r.messages[42].data).unwrap();
        assert_eq!(c.clock.as_nanos(), 42_000);
        // A truncated copy: whatever precedes the cut is kept, and the damage is reported.
        let bytes = std::fs::read(&path).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        match BagReader::open(&cut) {
            Ok(r) => assert!(r.damage.is_some() || r.messages.len() < 100),
            Err(e) => assert!(e.to_string().contains("cut.mcap"), "{e}"),
        }
    }
}
