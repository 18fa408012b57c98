//! The ROS 2 node (`openvo node`): a thin DDS adapter over [`core_state::NodeCore`], which drives
//! the same core pipeline as the offline runner.
//!
//! Topics (relative names, remappable with `-r`): subscribes `image` (default
//! `/camera/image_raw`), `image/compressed` (next to the image topic), `camera_info` (next to the
//! image topic), `depth` (with `use_depth`), `/clock`, `/tf_static` and `/tf` (with
//! `camera.mount_source` 'tf'); publishes `~/odom`, `~/path` (latched),
//! `/tf`, `/tf_static`, `/diagnostics`; serves `~/reset` (std_srvs/Trigger) and the parameter
//! services.

pub mod core_state;
pub mod qos;

use std::future::Future;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use futures::{FutureExt, Stream, StreamExt};
use ros2_client::{Context, MessageTypeName, Name, NodeName, NodeOptions, ParameterValue, ServiceTypeName};
use tracing::{info, warn};

use crate::estimators::EstimatorChoice;
use crate::msgs::rosgraph_msgs::Clock;
use crate::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image};
use crate::msgs::std_srvs::{TriggerRequest, TriggerResponse};
use crate::msgs::{RosMessage, Time};
use crate::params::names::split_topic;
use crate::params::ros_args::{parse_node_args, NodeConfig};
use crate::params::table::{self, PARAMS};
use crate::params::{NodeParams, ParamError, ParamValue};
pub use core_state::{BoxedEstimator, NodeCore, NodeCounters, Outgoing};

/// Why the node could not start or had to stop.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// Bad arguments or parameters.
    #[error(transparent)]
    Config(#[from] ParamError),
    /// DDS entities could not be created.
    #[error("DDS: {0}")]
    Dds(String),
    /// The async runtime could not start.
    #[error("runtime: {0}")]
    Runtime(String),
    /// The motion estimator could not be built (unknown name, unreadable weights).
    #[error("estimator: {0}")]
    Estimator(String),
}

fn dds<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> NodeError + '_ {
    move |e| NodeError::Dds(format!("{what}: {e:?}"))
}

/// What the node did, returned when it stops.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct NodeSummary {
    /// Final counters.
    pub counters: NodeCounters,
}

/// `openvo node [--ros-args ...]` as the binary runs it, until SIGINT or SIGTERM.
pub fn run_from_args(args: &[String]) -> Result<(), NodeError> {
    let mut config = parse_node_args(args, &|path| std::fs::read_to_string(path).map_err(|e| e.to_string()))?;
    config.domain_id = domain_id_from_env()?;
    init_logging(config.log_level.as_deref());
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| NodeError::Runtime(e.to_string()))?;
    runtime.block_on(async {
        let estimator = configured_estimator(&config)?;
        let summary = run(config, estimator, shutdown_signal()).await?;
        info!("stopped: {:?}", summary.counters);
        Ok(())
    })
}

/// The estimator the `estimator` and `weights` parameters name (by default the keyframe window
/// with the steps of the network whose weights are shipped in the binary).
fn configured_estimator(config: &NodeConfig) -> Result<Option<BoxedEstimator>, NodeError> {
    let mount = core_state::mount_from_params(&config.params);
    let choice = EstimatorChoice::from_names(&config.params.string("estimator"), &config.params.string("weights"))
        .map_err(NodeError::Estimator)?
        .with_depth_model(Some(std::path::PathBuf::from(config.params.string("depth_model"))))
        .map_err(NodeError::Estimator)?;
    let estimator = choice.build(&mount.base_from_camera()).map_err(|e| NodeError::Estimator(e.to_string()))?;
    info!("estimator: {}", estimator.name());
    Ok(Some(estimator))
}

/// Logs to stderr with `tracing`: `openvo` at `level` (default `RUST_LOG` or info), DDS layers
/// at warn/error.
pub fn init_logging(level: Option<&str>) {
    let filter = level
        .map(|l| tracing_subscriber::EnvFilter::new(format!("openvo={l},ros2_client=warn,rustdds=error,warn")))
        .unwrap_or_else(|| {
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| "openvo=info,ros2_client=warn,rustdds=error,warn".into())
        });
    let _ = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).try_init();
}

/// Completes on SIGINT or SIGTERM.
pub async fn shutdown_signal() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        match signal(SignalKind::terminate()) {
            Ok(mut term) => {
                tokio::select! {
                    _ = tokio::signal::ctrl_c() => {}
                    _ = term.recv() => {}
                }
            }
            Err(_) => {
                let _ = tokio::signal::ctrl_c().await;
            }
        }
    }
    #[cfg(not(unix))]
    {
        let _ = tokio::signal::ctrl_c().await;
    }
}

/// `ROS_DOMAIN_ID`, as rcl reads it (ros2-client does not).
pub fn domain_id_from_env() -> Result<u16, NodeError> {
    match std::env::var("ROS_DOMAIN_ID") {
        Ok(s) if !s.trim().is_empty() => s.trim().parse::<u16>().ok().filter(|d| *d <= 232).ok_or_else(|| {
            NodeError::Config(ParamError::BadArgument(format!("ROS_DOMAIN_ID '{s}' is not an integer in 0..=232")))
        }),
        _ => Ok(0),
    }
}

fn to_ros_value(v: &ParamValue) -> ParameterValue {
    match v {
        ParamValue::Bool(b) => ParameterValue::Boolean(*b),
        ParamValue::Integer(i) => ParameterValue::Integer(*i),
        ParamValue::Double(d) => ParameterValue::Double(*d),
        ParamValue::String(s) => ParameterValue::String(s.clone()),
    }
}

fn from_ros_value(v: &ParameterValue) -> Option<ParamValue> {
    Some(match v {
        ParameterValue::Boolean(b) => ParamValue::Bool(*b),
        ParameterValue::Integer(i) => ParamValue::Integer(*i),
        ParameterValue::Double(d) => ParamValue::Double(*d),
        ParameterValue::String(s) => ParamValue::String(s.clone()),
        _ => return None,
    })
}

fn ros_name(resolved: &str) -> Result<Name, NodeError> {
    let (ns, base) = split_topic(resolved);
    Name::new(&ns, &base).map_err(dds(resolved))
}

fn now(sim_time: Option<Time>) -> Time {
    sim_time.unwrap_or_else(|| {
        let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        Time::from_nanos(d.as_nanos() as i64)
    })
}

/// Runs the node with `config` until `shutdown` completes. `estimator: None` runs the plumbing
/// without ever publishing motion.
pub async fn run(
    config: NodeConfig,
    estimator: Option<BoxedEstimator>,
    shutdown: impl Future<Output = ()>,
) -> Result<NodeSummary, NodeError> {
    let initial = config.params.clone();
    let shared = Arc::new(Mutex::new(config.params.clone()));
    let names = &config.names;

    // Parameters, served by ros2-client's parameter services.
    let mut options = NodeOptions::new().enable_rosout(true).start_parameter_services(true);
    for (name, value) in initial.iter().filter(|(n, _)| *n != "use_sim_time") {
        options = options.declare_parameter(name, to_ros_value(value));
    }
    let validator_initial = initial.clone();
    options =
        options.parameter_validator(Box::new(move |name, value| validate_change(&validator_initial, name, value)));
    let action_params = shared.clone();
    options = options.parameter_set_action(Box::new(move |name, value| {
        let Some(v) = from_ros_value(value) else { return Ok(()) };
        if table::spec(name).is_none() {
            return Ok(());
        }
        let mut params = action_params.lock().map_err(|_| "parameter lock poisoned".to_string())?;
        params.set(name, v, "parameter service").map_err(|e| e.to_string())?;
        info!("parameter {name} set to {value:?}");
        Ok(())
    }));

    let context = Context::with_options(ros2_client::dds::ContextOptions::new().domain_id(config.domain_id))
        .map_err(dds("context"))?;
    let node_name = NodeName::new(&names.namespace, &names.node_name).map_err(dds("node name"))?;
    let mut node = context.new_node(node_name, options).map_err(dds("node"))?;
    if initial.bool("use_sim_time") {
        node.set_parameter("use_sim_time", ParameterValue::Boolean(true)).map_err(|e| NodeError::Dds(e.to_string()))?;
    }
    let spinner = node.spinner().map_err(dds("spinner"))?;
    let spin_task = tokio::spawn(spinner.spin());

    // Topic names.
    let image_topic = names.resolve_topic("image")?;
    let compressed_topic = if names.is_remapped("image/compressed")? {
        names.resolve_topic("image/compressed")?
    } else {
        format!("{image_topic}/compressed")
    };
    let info_topic = if names.is_remapped("camera_info")? {
        names.resolve_topic("camera_info")?
    } else {
        format!("{}/camera_info", split_topic(&image_topic).0.trim_end_matches('/'))
    };
    let depth_topic = names.resolve_topic("depth")?;
    let odom_topic = names.resolve_topic("~/odom")?;
    let path_topic = names.resolve_topic("~/path")?;
    let reset_service = names.resolve_topic("~/reset")?;

    let input_qos = qos::input(&initial.string("input_qos"));
    // Live (best-effort) input takes the newest frame waiting when the estimator falls behind;
    // reliable input (a bag) is processed frame by frame.
    let keep_newest = initial.string("input_qos") != "reliable";
    macro_rules! topic {
        ($name:expr, $ty:ty, $qos:expr) => {
            node.create_topic(&ros_name(&$name)?, MessageTypeName::new(<$ty>::PACKAGE, <$ty>::NAME), &$qos)
                .map_err(dds(&$name))?
        };
    }
    let image_sub = node
        .create_subscription::<Image>(&topic!(image_topic, Image, input_qos), Some(input_qos.clone()))
        .map_err(dds("image"))?;
    let compressed_sub = node
        .create_subscription::<CompressedImage>(
            &topic!(compressed_topic, CompressedImage, input_qos),
            Some(input_qos.clone()),
        )
        .map_err(dds("compressed"))?;
    let info_qos = qos::reliable(10);
    let info_sub = node
        .create_subscription::<CameraInfo>(&topic!(info_topic, CameraInfo, info_qos), Some(qos::sensor_data()))
        .map_err(dds("camera_info"))?;
    let depth_sub = if initial.bool("use_depth") {
        Some(
            node.create_subscription::<Image>(&topic!(depth_topic, Image, input_qos), Some(input_qos.clone()))
                .map_err(dds("depth"))?,
        )
    } else {
        None
    };
    // The camera mount from TF (camera.mount_source 'tf'): /tf_static is latched, /tf is not.
    let mount_from_tf = initial.string("camera.mount_source") == "tf";
    let tf_subs = if mount_from_tf {
        use crate::msgs::tf2_msgs::TFMessage;
        let static_sub = node
            .create_subscription::<TFMessage>(
                &topic!("/tf_static", TFMessage, qos::latched(100)),
                Some(qos::latched(100)),
            )
            .map_err(dds("tf_static subscription"))?;
        let dynamic_sub = node
            .create_subscription::<TFMessage>(&topic!("/tf", TFMessage, qos::reliable(100)), Some(qos::reliable(100)))
            .map_err(dds("tf subscription"))?;
        Some((static_sub, dynamic_sub))
    } else {
        None
    };
    let clock_qos = qos::sensor_data();
    let clock_sub = node
        .create_subscription::<Clock>(&topic!("/clock", Clock, clock_qos), Some(clock_qos))
        .map_err(dds("clock"))?;

    use crate::msgs::diagnostic_msgs::DiagnosticArray;
    use crate::msgs::nav_msgs::{Odometry, Path};
    use crate::msgs::tf2_msgs::TFMessage;
    let odom_pub = node
        .create_publisher::<Odometry>(&topic!(odom_topic, Odometry, qos::reliable(10)), Some(qos::reliable(10)))
        .map_err(dds("odom"))?;
    let path_pub = node
        .create_publisher::<Path>(&topic!(path_topic, Path, qos::latched(1)), Some(qos::latched(1)))
        .map_err(dds("path"))?;
    let tf_pub = node
        .create_publisher::<TFMessage>(&topic!("/tf", TFMessage, qos::reliable(100)), Some(qos::reliable(100)))
        .map_err(dds("tf"))?;
    let tf_static_pub = node
        .create_publisher::<TFMessage>(&topic!("/tf_static", TFMessage, qos::latched(1)), Some(qos::latched(1)))
        .map_err(dds("tf_static"))?;
    let diag_pub = node
        .create_publisher::<DiagnosticArray>(
            &topic!("/diagnostics", DiagnosticArray, qos::reliable(10)),
            Some(qos::reliable(10)),
        )
        .map_err(dds("diagnostics"))?;
    let reset_server = node
        .create_server::<TriggerRequest, TriggerResponse>(
            ros2_client::ServiceMapping::Enhanced,
            &ros_name(&reset_service)?,
            &ServiceTypeName::new("std_srvs", "Trigger"),
            qos::reliable(10),
            qos::reliable(10),
        )
        .map_err(dds("reset service"))?;

    let mut core = NodeCore::new(shared.clone(), estimator);
    let hardware_id = names.fully_qualified_node_name();
    let use_sim_time = initial.bool("use_sim_time");
    let mut sim_time: Option<Time> = None;
    if mount_from_tf {
        info!(
            "camera mount from TF ({} -> the images' frame): not publishing it on /tf_static",
            initial.string("base_frame")
        );
    } else if initial.bool("publish_camera_tf") {
        if let Err(e) = tf_static_pub.publish(core.camera_transform(now(None))) {
            warn!("could not publish /tf_static: {e:?}");
        }
    }
    info!(
        node = %hardware_id, image = %image_topic, compressed = %compressed_topic, camera_info = %info_topic,
        odom = %odom_topic, path = %path_topic, "openvo node running"
    );

    let mut images = std::pin::pin!(image_sub.async_stream());
    let mut compressed = std::pin::pin!(compressed_sub.async_stream());
    let mut infos = std::pin::pin!(info_sub.async_stream());
    let mut clocks = std::pin::pin!(clock_sub.async_stream());
    let mut depths = depth_sub.as_ref().map(|s| Box::pin(s.async_stream()));
    let mut resets = std::pin::pin!(reset_server.receive_request_stream());
    let mut tf_static_in = tf_subs.as_ref().map(|(s, _)| Box::pin(s.async_stream()));
    let mut tf_in = tf_subs.as_ref().map(|(_, d)| Box::pin(d.async_stream()));
    let mut diag_timer = tokio::time::interval(Duration::from_secs_f64(initial.double("diagnostics_period_s")));
    let mut shutdown = std::pin::pin!(shutdown);

    let publish = |core: &mut NodeCore, out: Outgoing, received: Instant| {
        if let Err(e) = odom_pub.publish(out.odom) {
            warn!("publishing odometry failed: {e:?}");
        }
        core.record_latency(received.elapsed().as_secs_f64());
        if let Some(tf) = out.tf {
            if let Err(e) = tf_pub.publish(tf) {
                warn!("publishing /tf failed: {e:?}");
            }
        }
        if let Err(e) = path_pub.publish(out.path) {
            warn!("publishing path failed: {e:?}");
        }
        if let Some(camera_tf) = out.camera_tf {
            if let Err(e) = tf_static_pub.publish(camera_tf) {
                warn!("publishing /tf_static failed: {e:?}");
            }
        }
    };

    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            Some(msg) = images.next() => {
                let received = Instant::now();
                let (waiting, malformed) = waiting_messages(msg, &mut images, keep_newest);
                for e in malformed { core.on_malformed(&image_topic, &e); }
                for out in core.on_newest_image(&waiting) { publish(&mut core, out, received); }
            }
            Some(msg) = compressed.next() => {
                let received = Instant::now();
                let (waiting, malformed) = waiting_messages(msg, &mut compressed, keep_newest);
                for e in malformed { core.on_malformed(&compressed_topic, &e); }
                for out in core.on_newest_compressed(&waiting) { publish(&mut core, out, received); }
            }
            Some(msg) = infos.next() => match msg {
                Ok((info, _)) => core.on_camera_info(info),
                Err(e) => core.on_malformed(&info_topic, &format!("{e:?}")),
            },
            Some(msg) = async { match depths.as_mut() { Some(s) => s.next().await, None => std::future::pending().await } } => match msg {
                Ok((depth, _)) => core.on_depth(&depth),
                Err(e) => core.on_malformed(&depth_topic, &format!("{e:?}")),
            },
            Some(msg) = async { match tf_static_in.as_mut() { Some(s) => s.next().await, None => std::future::pending().await } } => match msg {
                Ok((tf, _)) => core.on_tf(&tf),
                Err(e) => core.on_malformed("/tf_static", &format!("{e:?}")),
            },
            Some(msg) = async { match tf_in.as_mut() { Some(s) => s.next().await, None => std::future::pending().await } } => match msg {
                Ok((tf, _)) => core.on_tf(&tf),
                Err(e) => core.on_malformed("/tf", &format!("{e:?}")),
            },
            Some(msg) = clocks.next() => match msg {
                Ok((clock, _)) => if use_sim_time { sim_time = Some(clock.clock) },
                Err(e) => core.on_malformed("/clock", &format!("{e:?}")),
            },
            Some(request) = resets.next() => match request {
                Ok((id, _)) => {
                    core.reset();
                    let response = TriggerResponse { success: true, message: "trajectory reset: the next frame starts at the origin".into() };
                    if let Err(e) = reset_server.async_send_response(id, response).await {
                        warn!("reset response failed: {e:?}");
                    }
                }
                Err(e) => core.on_malformed(&reset_service, &format!("{e:?}")),
            },
            _ = diag_timer.tick() => {
                let stamp = if use_sim_time { sim_time.unwrap_or_default() } else { now(None) };
                if let Err(e) = diag_pub.publish(core.diagnostics(stamp, &hardware_id)) {
                    warn!("publishing diagnostics failed: {e:?}");
                }
            }
        }
    }
    let counters = core.counters();
    drop(node);
    spin_task.abort();
    Ok(NodeSummary { counters })
}

/// The well-formed messages of `first` and, where `keep_newest`, of those already waiting on
/// `stream`, oldest first (the node then takes the newest: [`NodeCore::on_newest_image`]), and
/// the errors of the malformed ones.
fn waiting_messages<M, I, E: std::fmt::Debug, S: Stream<Item = Result<(M, I), E>> + Unpin>(
    first: Result<(M, I), E>,
    stream: &mut S,
    keep_newest: bool,
) -> (Vec<M>, Vec<String>) {
    let (mut waiting, mut malformed) = (Vec::new(), Vec::new());
    let mut take = |msg: Result<(M, I), E>| match msg {
        Ok((m, _)) => waiting.push(m),
        Err(e) => malformed.push(format!("{e:?}")),
    };
    take(first);
    if keep_newest {
        while let Some(Some(msg)) = stream.next().now_or_never() {
            take(msg);
        }
    }
    (waiting, malformed)
}

/// The parameter services' validator: name, type and range as at start, and no change to a
/// parameter that needs a restart.
fn validate_change(initial: &NodeParams, name: &str, value: &ParameterValue) -> Result<(), String> {
    if name == "use_sim_time" {
        return Ok(());
    }
    let v = from_ros_value(value).ok_or_else(|| format!("parameter '{name}': array values are not supported"))?;
    let v = table::validate(name, v, "parameter service").map_err(|e| e.to_string())?;
    let spec = PARAMS.iter().find(|p| p.name == name).ok_or_else(|| format!("unknown parameter '{name}'"))?;
    if !spec.dynamic && initial.get(name) != Some(&v) {
        return Err(format!(
            "parameter '{name}' cannot change while the node runs; restart the node with the new value"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::waiting_messages;

    #[test]
    fn live_input_gathers_every_message_waiting_and_reliable_input_takes_one() {
        let waiting = || futures::stream::iter(vec![Ok((2, ())), Err("bad bytes"), Ok((3, ()))]);
        let (messages, malformed) = waiting_messages(Ok::<_, &str>((1, ())), &mut waiting(), true);
        assert_eq!((messages, malformed), (vec![1, 2, 3], vec!["\"bad bytes\"".to_string()]));
        // Reliable input: one at a time, the rest left for the next turn.
        let mut stream = waiting();
        assert_eq!(waiting_messages(Ok((1, ())), &mut stream, false), (vec![1], Vec::new()));
        let (messages, malformed) =
            waiting_messages(Err::<(i32, ()), _>("bad"), &mut futures::stream::iter(vec![]), true);
        assert_eq!((messages.len(), malformed.len()), (0, 1));
    }
}
