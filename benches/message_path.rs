//! Benchmark of the node's message path: a raw 640×480 rgb8 image in over DDS (sent by an rclpy
//! peer on loopback), through decode and the core pipeline with a trivial estimator, to
//! nav_msgs/Odometry out. Reports the node's own receipt→publish latency (p50/p99) and the
//! peer's publish→receive round trip, which adds rclpy's (de)serialisation and two DDS hops.
//!
//! Run: `OPENVO_ROS_PYTHON=.venv/ros/bin/python cargo bench --bench message_path`
//! (the peer loads `launch_scripts/fastdds_large_buffers.xml`, as raw images of this size need).

use std::process::Command;

use nalgebra::Matrix6;
use openvo::core::estimator::{EstimateError, MotionEstimator, MotionStep};
use openvo::core::frame::Frame;
use openvo::core::geometry::Pose3;
use openvo::params::ros_args::parse_node_args;

/// Trivial estimator: no motion, fixed covariance.
struct Stationary;

impl MotionEstimator for Stationary {
    fn name(&self) -> &str {
        "bench-stationary"
    }
    fn estimate(&mut self, _: &Frame, _: &Frame, _: f64) -> Result<MotionStep, EstimateError> {
        Ok(MotionStep {
            previous_from_current: Pose3::identity(),
            covariance: Matrix6::identity() * 1e-4,
            scale_confidence: 1.0,
        })
    }
}

fn main() {
    let Ok(python) = std::env::var("OPENVO_ROS_PYTHON") else {
        eprintln!(
            "SKIPPED: set OPENVO_ROS_PYTHON to a Python with the ros-jazzy-* wheels (tests/run_all.sh makes .venv/ros)"
        );
        return;
    };
    let frames = std::env::var("OPENVO_BENCH_FRAMES").unwrap_or_else(|_| "300".into());
    let domain = 57u16;
    let mut config =
        parse_node_args(&["--ros-args", "-p", "diagnostics_period_s:=0.5"], &|_| Err("no files".into())).unwrap();
    config.domain_id = domain;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let node = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
        rt.block_on(openvo::node::run(config, Some(Box::new(Stationary)), async {
            let _ = stop_rx.await;
        }))
    });
    let root = env!("CARGO_MANIFEST_DIR");
    let out = Command::new(python)
        .arg(format!("{root}/tests/peers/latency_peer.py"))
        .args(["--frames", &frames])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("FASTRTPS_DEFAULT_PROFILES_FILE", format!("{root}/launch_scripts/fastdds_large_buffers.xml"))
        .output()
        .expect("run the rclpy peer");
    let _ = stop_tx.send(());
    let summary = node.join().unwrap().expect("node ran");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("message path, 640x480 rgb8, loopback, trivial estimator: {}", stdout.trim());
    println!("node counters: {:?}", summary.counters);
}
