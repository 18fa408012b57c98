//! Bags onto and off DDS: `openvo bag play` publishes a bag's messages with their original timing
//! (and `rosgraph_msgs/Clock` on `/clock`), `openvo bag record` writes topics from DDS to MCAP.
//! Both work on the message types openvo knows (its `msg/` definitions); other topics are named
//! and skipped.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use futures::StreamExt;
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions};
use tracing::{info, warn};

use super::{BagError, BagMessage, BagReader, BagWriter};
use crate::msgs::cdr::{from_payload, CdrError};
use crate::msgs::diagnostic_msgs::DiagnosticArray;
use crate::msgs::nav_msgs::{Odometry, Path};
use crate::msgs::rosgraph_msgs::Clock;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::tf2_msgs::TFMessage;
use crate::msgs::{RosMessage, Time};
use crate::node::qos;
use crate::params::names::split_topic;

/// Why playing or recording failed.
#[derive(Debug, thiserror::Error)]
pub enum DdsBagError {
    /// Bag file trouble.
    #[error(transparent)]
    Bag(#[from] BagError),
    /// DDS entities could not be made.
    #[error("DDS: {0}")]
    Dds(String),
}

fn dds<E: std::fmt::Debug>(what: String) -> impl FnOnce(E) -> DdsBagError {
    move |e| DdsBagError::Dds(format!("{what}: {e:?}"))
}

/// A publisher that takes CDR payloads of one known type.
trait PayloadPublisher {
    fn publish_payload(&self, data: &[u8]) -> Result<(), String>;
}

struct Typed<M: RosMessage>(ros2_client::Publisher<M>);

impl<M: RosMessage + 'static> PayloadPublisher for Typed<M> {
    fn publish_payload(&self, data: &[u8]) -> Result<(), String> {
        let msg: M = from_payload(data).map_err(|e: CdrError| e.to_string())?;
        self.0.publish(msg).map_err(|e| e.to_string())
    }
}

fn ros_topic(
    node: &mut Node,
    topic: &str,
    package: &str,
    name: &str,
    qos: &ros2_client::QosProfile,
) -> Result<rustdds::Topic, DdsBagError> {
    let (ns, base) = split_topic(topic);
    let n = Name::new(&ns, &base).map_err(dds(topic.to_string()))?;
    node.create_topic(&n, MessageTypeName::new(package, name), qos).map_err(dds(topic.to_string()))
}

/// The QoS a topic is played and recorded with: `/tf_static` is latched (transient local) by
/// tf2's convention, so that late joiners get the static transforms; everything else reliable.
fn topic_qos(topic: &str) -> ros2_client::QosProfile {
    if topic == "/tf_static" {
        qos::latched(100)
    } else {
        qos::reliable(100)
    }
}

fn typed_publisher<M: RosMessage + 'static>(
    node: &mut Node,
    topic: &str,
) -> Result<Box<dyn PayloadPublisher>, DdsBagError> {
    let q = topic_qos(topic);
    let t = ros_topic(node, topic, M::PACKAGE, M::NAME, &q)?;
    let p = node.create_publisher::<M>(&t, Some(q)).map_err(dds(topic.to_string()))?;
    Ok(Box::new(Typed(p)))
}

fn publisher_for(
    node: &mut Node,
    topic: &str,
    type_name: &str,
) -> Result<Option<Box<dyn PayloadPublisher>>, DdsBagError> {
    Ok(Some(match type_name {
        "sensor_msgs/msg/Image" => typed_publisher::<Image>(node, topic)?,
        "sensor_msgs/msg/CompressedImage" => typed_publisher::<CompressedImage>(node, topic)?,
        "sensor_msgs/msg/CameraInfo" => typed_publisher::<CameraInfo>(node, topic)?,
        "nav_msgs/msg/Odometry" => typed_publisher::<Odometry>(node, topic)?,
        "nav_msgs/msg/Path" => typed_publisher::<Path>(node, topic)?,
        "tf2_msgs/msg/TFMessage" => typed_publisher::<TFMessage>(node, topic)?,
        "diagnostic_msgs/msg/DiagnosticArray" => typed_publisher::<DiagnosticArray>(node, topic)?,
        _ => return Ok(None),
    }))
}

/// Options of `bag play`.
#[derive(Debug, Clone, PartialEq)]
pub struct PlayOptions {
    /// Playback speed factor.
    pub rate: f64,
    /// Start again at the end, until stopped.
    pub looped: bool,
    /// Publish `/clock` with the bag time.
    pub clock: bool,
    /// Only these topics (all known ones when empty).
    pub topics: Vec<String>,
    /// Wait up to this long, before the first message, for every played topic to have a
    /// subscriber on DDS (playing starts as soon as all have one).
    pub settle: Duration,
    /// DDS domain.
    pub domain_id: u16,
}

/// Plays a bag onto DDS; returns the number of messages published. Stops early when `stop`
/// returns true.
pub fn play(path: &std::path::Path, options: &PlayOptions, stop: &dyn Fn() -> bool) -> Result<usize, DdsBagError> {
    let bag = BagReader::open(path)?;
    if let Some(d) = &bag.damage {
        warn!("bag damaged, playing what precedes it: {d}");
    }
    let context = Context::with_options(ros2_client::dds::ContextOptions::new().domain_id(options.domain_id))
        .map_err(dds("context".into()))?;
    let mut node = context
        .new_node(
            NodeName::new("/", &format!("openvo_bag_player_{}", std::process::id()))
                .map_err(dds("node name".into()))?,
            NodeOptions::new(),
        )
        .map_err(dds("node".into()))?;
    let mut publishers: BTreeMap<String, Box<dyn PayloadPublisher>> = BTreeMap::new();
    for (topic, type_name) in bag.topics() {
        if !options.topics.is_empty() && !options.topics.contains(&topic) {
            continue;
        }
        match publisher_for(&mut node, &topic, &type_name)? {
            Some(p) => {
                publishers.insert(topic, p);
            }
            None => warn!("{topic}: type {type_name} is not known to openvo: not played"),
        }
    }
    let clock_pub = if options.clock {
        let q = qos::reliable(10);
        let t = ros_topic(&mut node, "/clock", Clock::PACKAGE, Clock::NAME, &q)?;
        Some(node.create_publisher::<Clock>(&t, Some(q)).map_err(dds("/clock".into()))?)
    } else {
        None
    };
    let topics: Vec<String> = publishers.keys().cloned().collect();
    let unheard = wait_for_readers(&context, &topics, options.settle);
    if !unheard.is_empty() {
        warn!("no subscriber on {} after {:?}: playing anyway", unheard.join(", "), options.settle);
    }
    let mut messages: Vec<&BagMessage> = bag.messages.iter().filter(|m| publishers.contains_key(&m.topic)).collect();
    messages.sort_by_key(|m| m.log_time_ns);
    let Some(first) = messages.first().map(|m| m.log_time_ns) else { return Ok(0) };
    let rate = if options.rate > 0.0 { options.rate } else { 1.0 };
    let mut published = 0usize;
    loop {
        let start = Instant::now();
        for m in &messages {
            if stop() {
                return Ok(published);
            }
            let due = Duration::from_secs_f64((m.log_time_ns - first) as f64 * 1e-9 / rate);
            // Wait in short slices, so that a stop during a long pause in the bag is prompt.
            while let Some(wait) = due.checked_sub(start.elapsed()).filter(|w| !w.is_zero()) {
                if stop() {
                    return Ok(published);
                }
                std::thread::sleep(wait.min(Duration::from_millis(50)));
            }
            if let Some(c) = &clock_pub {
                let _ = c.publish(Clock { clock: Time::from_nanos(m.log_time_ns as i64) });
            }
            if let Some(p) = publishers.get(&m.topic) {
                match p.publish_payload(&m.data) {
                    Ok(()) => published += 1,
                    Err(e) => warn!("{}: message at {} ns not played: {e}", m.topic, m.log_time_ns),
                }
            }
        }
        if !options.looped {
            break;
        }
    }
    // Give reliable readers time to receive (and repair) the tail before the writers go away.
    std::thread::sleep(Duration::from_secs(2));
    info!("played {published} messages from {}", path.display());
    Ok(published)
}

/// Waits up to `limit` until every topic of `topics` has a reader that `context`'s participant
/// has discovered; returns the topics still without one.
fn wait_for_readers(context: &Context, topics: &[String], limit: Duration) -> Vec<String> {
    let deadline = Instant::now() + limit;
    loop {
        let readers = context.domain_participant().discovered_readers();
        let unheard: Vec<String> = topics
            .iter()
            .filter(|t| !readers.iter().any(|r| r.subscription_topic_data.topic_name() == &format!("rt{t}")))
            .cloned()
            .collect();
        if unheard.is_empty() || Instant::now() >= deadline {
            return unheard;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Records `topics` (types looked up among the types openvo knows, by the topic's DDS type) into
/// an MCAP file until `stop` completes or `max_messages` have been written; returns the number
/// of messages written.
pub async fn record(
    out: &std::path::Path,
    topics: &[(String, String)],
    domain_id: u16,
    max_messages: Option<usize>,
    stop: impl std::future::Future<Output = ()>,
) -> Result<usize, DdsBagError> {
    let context = Context::with_options(ros2_client::dds::ContextOptions::new().domain_id(domain_id))
        .map_err(dds("context".into()))?;
    let mut node = context
        .new_node(
            NodeName::new("/", &format!("openvo_bag_recorder_{}", std::process::id()))
                .map_err(dds("node name".into()))?,
            NodeOptions::new(),
        )
        .map_err(dds("node".into()))?;
    let writer = std::sync::Arc::new(std::sync::Mutex::new(BagWriter::create(&out.to_string_lossy())?));
    let count = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let mut tasks = Vec::new();
    macro_rules! recorder {
        ($ty:ty, $topic:expr) => {{
            let q = topic_qos($topic);
            let t = ros_topic(&mut node, $topic, <$ty>::PACKAGE, <$ty>::NAME, &q)?;
            let sub = node.create_subscription::<$ty>(&t, Some(q)).map_err(dds($topic.to_string()))?;
            let (writer, count, topic) = (writer.clone(), count.clone(), $topic.to_string());
            tasks.push(tokio::spawn(async move {
                let mut stream = Box::pin(sub.async_stream());
                while let Some(item) = stream.next().await {
                    match item {
                        Ok((msg, _)) => {
                            let now = std::time::SystemTime::now()
                                .duration_since(std::time::UNIX_EPOCH)
                                .unwrap_or_default()
                                .as_nanos() as u64;
                            if let Ok(mut w) = writer.lock() {
                                match w.write(&topic, now, &msg) {
                                    Ok(()) => {
                                        count.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                                    }
                                    Err(e) => warn!("{topic}: not recorded: {e}"),
                                }
                            }
                        }
                        Err(e) => warn!("{topic}: malformed message not recorded: {e:?}"),
                    }
                }
            }));
        }};
    }
    for (topic, type_name) in topics {
        match type_name.as_str() {
            "nav_msgs/msg/Odometry" => recorder!(Odometry, topic),
            "nav_msgs/msg/Path" => recorder!(Path, topic),
            "sensor_msgs/msg/Image" => recorder!(Image, topic),
            "sensor_msgs/msg/CompressedImage" => recorder!(CompressedImage, topic),
            "sensor_msgs/msg/CameraInfo" => recorder!(CameraInfo, topic),
            "tf2_msgs/msg/TFMessage" => recorder!(TFMessage, topic),
            "diagnostic_msgs/msg/DiagnosticArray" => recorder!(DiagnosticArray, topic),
            "rosgraph_msgs/msg/Clock" => recorder!(Clock, topic),
            other => warn!("{topic}: type {other} is not known to openvo: not recorded"),
        }
    }
    info!("recording {} to {}", topics.iter().map(|(t, _)| t.as_str()).collect::<Vec<_>>().join(", "), out.display());
    let enough = async {
        loop {
            if max_messages.is_some_and(|m| count.load(std::sync::atomic::Ordering::Relaxed) >= m) {
                return;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    };
    tokio::select! {
        _ = stop => {}
        _ = enough => {}
    }
    for t in &tasks {
        t.abort();
    }
    // Wait for the aborted tasks to drop their handles on the writer.
    for t in tasks {
        let _ = t.await;
    }
    drop(node);
    let n = count.load(std::sync::atomic::Ordering::Relaxed);
    let writer = std::sync::Arc::try_unwrap(writer).map_err(|_| DdsBagError::Dds("recorder still in use".into()))?;
    let writer = writer.into_inner().map_err(|_| DdsBagError::Dds("recorder lock poisoned".into()))?;
    writer.finish()?;
    Ok(n)
}

/// The ROS type of a DDS type name (`nav_msgs::msg::dds_::Odometry_` → `nav_msgs/msg/Odometry`).
pub fn ros_type_from_dds(dds: &str) -> Option<String> {
    let parts: Vec<&str> = dds.split("::").collect();
    match parts.as_slice() {
        [pkg, "msg", "dds_", name] => Some(format!("{pkg}/msg/{}", name.trim_end_matches('_'))),
        _ => None,
    }
}

/// `TOPIC` or `TOPIC:pkg/msg/Type` → (topic, type), discovering missing types on DDS (up to 10 s).
pub async fn resolve_types(specs: &[String], domain_id: u16) -> Result<Vec<(String, String)>, DdsBagError> {
    let mut out = Vec::new();
    let mut missing = Vec::new();
    for spec in specs {
        match spec.split_once(':') {
            Some((t, ty)) => out.push((t.to_string(), ty.to_string())),
            None => missing.push(spec.clone()),
        }
    }
    if missing.is_empty() {
        return Ok(out);
    }
    let context = Context::with_options(ros2_client::dds::ContextOptions::new().domain_id(domain_id))
        .map_err(dds("context".into()))?;
    let deadline = Instant::now() + Duration::from_secs(10);
    while !missing.is_empty() && Instant::now() < deadline {
        for t in context.discovered_topics() {
            let ros_name = t.name.strip_prefix("rt").filter(|r| r.starts_with('/')).unwrap_or(&t.name).to_string();
            if let Some(i) = missing.iter().position(|m| *m == ros_name) {
                if let Some(ty) = ros_type_from_dds(&t.type_name) {
                    out.push((missing.remove(i), ty));
                }
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    for m in &missing {
        warn!("{m}: not seen on DDS within 10 s; give its type as {m}:pkg/msg/Type");
    }
    Ok(out)
}
