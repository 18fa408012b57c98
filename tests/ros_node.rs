//! The node against a real ROS 2 peer: rclpy from the ROS 2 Jazzy wheels publishes images and
//! CameraInfo at 10 Hz and checks what comes back (odometry, path, services, parameters).
//!
//! The peer needs a Python with the `ros-jazzy-*` wheels: set `OPENVO_ROS_PYTHON` to it
//! (`.ci/run` does). Without it these tests say so and skip.
//!
//! The node runs in-process with a test double estimator (constant forward motion), because
//! what is tested here is the ROS plumbing, not the motion estimate.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

use nalgebra::{Matrix6, Translation3, UnitQuaternion};
use openvo::core::estimator::{EstimateError, MotionEstimator, MotionStep};
use openvo::core::frame::Frame;
use openvo::core::geometry::Pose3;
use openvo::params::ros_args::parse_node_args;
use serde_json::Value;

/// Test double: the camera moves 1 m/s along its optical axis.
struct ForwardOneMetrePerSecond;

impl MotionEstimator for ForwardOneMetrePerSecond {
    fn name(&self) -> &str {
        "test-double-forward"
    }
    fn estimate(&mut self, _: &Frame, _: &Frame, dt_s: f64) -> Result<MotionStep, EstimateError> {
        Ok(MotionStep {
            previous_from_current: Pose3::from_parts(Translation3::new(0.0, 0.0, dt_s), UnitQuaternion::identity()),
            covariance: Matrix6::identity() * 1e-4,
            scale_confidence: 1.0,
        })
    }
}

fn ros_python() -> Option<String> {
    match std::env::var("OPENVO_ROS_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            common::skip("OPENVO_ROS_PYTHON is not set (a Python with the ros-jazzy-* wheels; .ci/run installs one)");
            None
        }
    }
}

/// Runs the node with `node_args` and the peer with `peer_args` on `domain`, returns the peer's
/// report.
fn run_with_peer(python: &str, domain: u16, node_args: &[&str], peer_args: &[&str]) -> Value {
    let mut config = parse_node_args(node_args, &|p| std::fs::read_to_string(p).map_err(|e| e.to_string())).unwrap();
    config.domain_id = domain;
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let node = std::thread::spawn(move || {
        let rt = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().unwrap();
        rt.block_on(openvo::node::run(config, Some(Box::new(ForwardOneMetrePerSecond)), async {
            let _ = stop_rx.await;
        }))
    });
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/ros_peer.py");
    let mut child = Command::new(python)
        .arg(script)
        .args(peer_args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start the rclpy peer");
    let Some((status, out)) = common::wait_with_stdout(&mut child, Duration::from_secs(120)) else {
        panic!("rclpy peer did not finish in 120 s");
    };
    let _ = stop_tx.send(());
    let summary = node.join().unwrap().expect("node ran");
    assert!(status.success(), "peer failed: {out}");
    eprintln!("node summary: {summary:?}");
    serde_json::from_str(out.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("peer report is not JSON ({e}): {out}"))
}

fn f64s(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn check_odometry(report: &Value, frames: usize, odom_frame: &str, base_frame: &str) {
    assert!(report["errors"].as_array().unwrap().is_empty(), "{}", report["errors"]);
    let sent: Vec<i64> = report["sent_stamps"].as_array().unwrap().iter().map(|s| s.as_i64().unwrap()).collect();
    let odom = report["odom"].as_array().unwrap();
    assert!(odom.len() * 10 >= frames * 9, "only {} odometry messages for {frames} images", odom.len());
    let mut last_x = -1.0;
    for o in odom {
        let stamp = o["stamp_ns"].as_i64().unwrap();
        assert!(sent.contains(&stamp), "odometry stamp {stamp} is not an input stamp");
        assert_eq!(o["frame_id"], odom_frame);
        assert_eq!(o["child_frame_id"], base_frame);
        let numbers: Vec<f64> = [&o["position"], &o["orientation"], &o["pose_cov"], &o["twist_cov"], &o["linear"]]
            .iter()
            .flat_map(|v| f64s(v))
            .collect();
        assert!(numbers.iter().all(|v| v.is_finite()), "non-finite odometry {o}");
        let cov = f64s(&o["pose_cov"]);
        assert!((0..6).all(|i| cov[i * 6 + i] > 0.0), "zero pose variance {cov:?}");
        let x = f64s(&o["position"])[0];
        assert!(x >= last_x, "x went back from {last_x} to {x}");
        last_x = x;
    }
    // 1 m/s forward along the optical axis = 1 m/s along base x.
    let first = odom.first().unwrap();
    let last = odom.last().unwrap();
    let dt = (last["stamp_ns"].as_i64().unwrap() - first["stamp_ns"].as_i64().unwrap()) as f64 * 1e-9;
    let dx = f64s(&last["position"])[0] - f64s(&first["position"])[0];
    assert!((dx - dt).abs() < 1e-6, "moved {dx} m in {dt} s");
    assert!((f64s(&last["linear"])[0] - 1.0).abs() < 1e-6);
    // The path ends at the latest pose and is in the odometry frame.
    assert_eq!(report["path_frame"], odom_frame);
    let path_last = report["path_last_stamp"].as_array().unwrap();
    assert!(!path_last.is_empty());
    assert_eq!(path_last.last().unwrap().as_i64().unwrap(), last["stamp_ns"].as_i64().unwrap());
}

#[test]
fn odometry_path_services_and_parameters_with_a_real_ros2_peer() {
    let Some(python) = ros_python() else { return };
    let report = run_with_peer(&python, common::dds_domain::ROS_NODE[0], &[], &["--frames", "30", "--services"]);
    check_odometry(&report, 30, "odom", "base_link");

    let services = &report["services"];
    assert_eq!(services["reset"]["success"], true, "{services}");
    let got = services["get"].as_array().unwrap();
    assert_eq!(got[0][0], 3); // PARAMETER_DOUBLE
    assert_eq!(got[0][1], 1.65);
    assert_eq!(got[1][2], "odom");
    let set = services["set"].as_array().unwrap();
    assert_eq!(set[0]["successful"], true, "{set:?}");
    assert_eq!(set[1]["successful"], false, "static parameter changed at run time: {set:?}");
    assert!(set[1]["reason"].as_str().unwrap().contains("restart"), "{set:?}");
    assert_eq!(set[2]["successful"], false, "out-of-range value accepted: {set:?}");
    assert_eq!(f64s(&services["after_set"]), vec![2.5]);

    let diag = report["diagnostics"].as_array().unwrap();
    let last = diag.last().expect("diagnostics published");
    assert_eq!(last["values"]["estimator"], "test-double-forward");
    assert!(last["values"]["frames_in"].as_str().unwrap().parse::<u64>().unwrap() > 0);
}

#[test]
fn namespace_node_name_and_remaps_with_a_real_ros2_peer() {
    let Some(python) = ros_python() else { return };
    let node_args = [
        "--ros-args",
        "-r",
        "__ns:=/car",
        "-r",
        "__node:=vo",
        "-r",
        "image:=/front/image_raw",
        "-p",
        "odom_frame:=world",
        "-p",
        "base_frame:=car",
    ];
    let peer_args = [
        "--frames",
        "20",
        "--image-topic",
        "/front/image_raw",
        "--info-topic",
        "/front/camera_info",
        "--node",
        "/car/vo",
    ];
    let report = run_with_peer(&python, common::dds_domain::ROS_NODE[1], &node_args, &peer_args);
    check_odometry(&report, 20, "world", "car");
}

#[test]
fn compressed_images_and_sim_time_with_a_real_ros2_peer() {
    let Some(python) = ros_python() else { return };
    let node_args = ["--ros-args", "-p", "use_sim_time:=true", "-p", "diagnostics_period_s:=0.2"];
    let report = run_with_peer(
        &python,
        common::dds_domain::ROS_NODE[2],
        &node_args,
        &["--frames", "20", "--compressed", "--clock", "--start-sec", "1000"],
    );
    check_odometry(&report, 20, "odom", "base_link");
    // Diagnostics are stamped with the simulated clock (the peer's /clock, 1000 s + ...), not
    // with wall time; before the first /clock they carry 0.
    let stamps: Vec<i64> = report["diag_stamps_ns"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap()).collect();
    let sim: Vec<&i64> = stamps.iter().filter(|s| **s >= 1_000_000_000_000).collect();
    assert!(!sim.is_empty(), "no diagnostics on sim time: {stamps:?}");
    assert!(stamps.iter().all(|s| *s < 2_000_000_000_000), "a diagnostics stamp on wall time: {stamps:?}");
}

#[test]
fn malformed_images_are_dropped_with_a_reason_and_odometry_continues() {
    let Some(python) = ros_python() else { return };
    let report = run_with_peer(
        &python,
        common::dds_domain::ROS_NODE[3],
        &["--ros-args", "-p", "diagnostics_period_s:=0.2"],
        &["--frames", "24", "--malformed"],
    );
    check_odometry(&report, 24, "odom", "base_link");
    let sent = report["malformed_sent"].as_u64().unwrap();
    assert!(sent >= 8);
    let last = report["diagnostics"].as_array().unwrap().last().cloned().expect("diagnostics");
    let undecodable: u64 = last["values"]["frames_undecodable"].as_str().unwrap().parse().unwrap();
    assert!(undecodable * 10 >= sent * 9, "{undecodable} of {sent} malformed images counted");
}

/// The last diagnostics' value `key` as a number.
fn diag_count(report: &Value, key: &str) -> u64 {
    let last = report["diagnostics"].as_array().unwrap().last().cloned().expect("diagnostics");
    last["values"][key].as_str().unwrap_or_else(|| panic!("no {key} in {last}")).parse().unwrap()
}

/// Every image that reached the node is accounted for: processed, or dropped with a reason.
fn check_accounting(report: &Value) {
    let frames_in = diag_count(report, "frames_in");
    let accounted = diag_count(report, "frames_processed")
        + diag_count(report, "frames_dropped_non_monotonic")
        + diag_count(report, "frames_undecodable")
        + diag_count(report, "frames_without_estimator")
        + diag_count(report, "frames_skipped_behind");
    assert_eq!(frames_in, accounted, "frames in {frames_in} != processed + dropped {accounted}");
}

#[test]
fn bad_calibration_depth_and_stamps_are_refused_with_a_reason_and_odometry_continues() {
    let Some(python) = ros_python() else { return };
    let frames = 30;
    let report = run_with_peer(
        &python,
        common::dds_domain::ROS_NODE[4],
        &["--ros-args", "-p", "diagnostics_period_s:=0.2", "-p", "use_depth:=true", "-r", "depth:=/camera/depth"],
        &["--frames", &frames.to_string(), "--faults"],
    );
    assert!(report["errors"].as_array().unwrap().is_empty(), "{}", report["errors"]);
    let faults = &report["faults_sent"];
    for kind in
        ["camera_info_bad", "duplicate_stamp", "stale_stamp", "absurd_size", "corrupt_jpeg", "depth_short", "hour_jump"]
    {
        assert!(faults[kind].as_u64().unwrap_or(0) >= 1, "the peer sent no {kind}: {faults}");
    }
    // Odometry on (almost) every valid frame, before and after the hour jump, all finite, x never
    // going back.
    let odom = report["odom"].as_array().unwrap();
    assert!(odom.len() * 10 >= frames * 9, "only {} odometry messages for {frames} valid images", odom.len());
    let sent: Vec<i64> = report["sent_stamps"].as_array().unwrap().iter().map(|s| s.as_i64().unwrap()).collect();
    let jump = sent[frames / 2];
    assert!(odom.iter().any(|o| o["stamp_ns"].as_i64().unwrap() > jump), "no odometry after the hour jump");
    let mut last_x = f64::NEG_INFINITY;
    for o in odom {
        let stamp = o["stamp_ns"].as_i64().unwrap();
        assert!(sent.contains(&stamp), "odometry for a refused frame (stamp {stamp})");
        let numbers: Vec<f64> = [&o["position"], &o["orientation"], &o["pose_cov"], &o["twist_cov"], &o["linear"]]
            .iter()
            .flat_map(|v| f64s(v))
            .collect();
        assert!(numbers.iter().all(|v| v.is_finite()), "non-finite odometry {o}");
        let x = f64s(&o["position"])[0];
        assert!(x >= last_x, "x went back from {last_x} to {x}");
        last_x = x;
    }
    // Each fault shows in the diagnostics.
    assert!(diag_count(&report, "camera_info_rejected") >= 2, "fx = 0 and fx = NaN not both refused");
    assert!(diag_count(&report, "frames_dropped_non_monotonic") >= 2, "duplicate and stale stamps not dropped");
    assert!(diag_count(&report, "frames_undecodable") >= 2, "the 100000x100000 claim and the corrupt JPEG");
    assert!(diag_count(&report, "depth_rejected") >= 1, "the short depth image was not refused");
    assert!(diag_count(&report, "gaps") >= 1, "the hour jump was not reported as a gap");
    check_accounting(&report);
}

#[test]
fn a_burst_of_a_thousand_frames_leaves_the_node_up_and_every_frame_accounted_for() {
    let Some(python) = ros_python() else { return };
    let report = run_with_peer(
        &python,
        common::dds_domain::ROS_NODE[5],
        &["--ros-args", "-p", "diagnostics_period_s:=0.2"],
        &["--frames", "10", "--burst", "1000"],
    );
    assert!(report["errors"].as_array().unwrap().is_empty(), "{}", report["errors"]);
    // Live input keeps the latest frames (best effort, keep last 5): some of the burst may be
    // overwritten before the node reads it, but what arrives is processed or dropped with a
    // reason, and the regular frames after the burst all get odometry.
    let odom = report["odom"].as_array().unwrap();
    let sent: Vec<i64> = report["sent_stamps"].as_array().unwrap().iter().map(|s| s.as_i64().unwrap()).collect();
    let regular = &sent[sent.len() - 10..];
    let stamps: Vec<i64> = odom.iter().map(|o| o["stamp_ns"].as_i64().unwrap()).collect();
    let got = regular.iter().filter(|s| stamps.contains(s)).count();
    assert!(got >= 9, "only {got} of the 10 frames after the burst got odometry");
    // The node's reader keeps up with rclpy's fastest publishing: measured 1010 of 1010 frames
    // in, 1005 with both cores kept busy by other work; a node that stalls on the burst loses
    // most of it to the keep-last-5 history.
    let frames_in = diag_count(&report, "frames_in");
    assert!(frames_in * 10 >= sent.len() as u64 * 9, "only {frames_in} of {} frames reached the node", sent.len());
    eprintln!("burst: {} sent, {frames_in} reached the node, {} odometry", sent.len(), odom.len());
    check_accounting(&report);
}

/// `/tf_static` as tf2 publishes it (latched), before the node starts: the node, with
/// `camera.mount_source` 'tf', must still get it and take the camera mount from it (a camera
/// link 1.25 m up, pitched 2°, under base_link, the optical frame under the link). The
/// transform is played by `openvo bag play` from a bag (the Jazzy wheels have no tf2_msgs for
/// rclpy); the images, and the diagnostics read back, are rclpy's.
#[test]
fn the_camera_mount_comes_from_a_latched_tf_static_published_before_the_node() {
    use openvo::bag::dds::{play, PlayOptions};
    use openvo::convert::outputs::transform_msg;
    use openvo::core::geometry::CameraMount;
    use openvo::msgs::geometry_msgs::TransformStamped;
    use openvo::msgs::tf2_msgs::TFMessage;
    use openvo::msgs::{Header, Time};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::Arc;

    let Some(python) = ros_python() else { return };
    let domain = common::dds_domain::ROS_NODE[6];
    let dir = tempfile::tempdir().unwrap();
    let bag_path = dir.path().join("tf.mcap");
    let stamped = |parent: &str, child: &str, pose: Pose3, t: i64| TransformStamped {
        header: Header { stamp: Time::from_nanos(t), frame_id: parent.into() },
        child_frame_id: child.into(),
        transform: transform_msg(&pose),
    };
    let base_from_link = Pose3::from_parts(
        Translation3::new(0.5, 0.0, 1.25),
        UnitQuaternion::from_euler_angles(0.0, 2f64.to_radians(), 0.0),
    );
    let link_from_optical = CameraMount::forward_at_height(0.0).base_from_camera();
    {
        let mut bag = openvo::bag::BagWriter::create(bag_path.to_str().unwrap()).unwrap();
        let t0 = 1_000_000_000_000i64;
        let tf = TFMessage {
            transforms: vec![
                stamped("base_link", "camera_link", base_from_link, t0),
                stamped("camera_link", "camera_optical_frame", link_from_optical, t0),
            ],
        };
        bag.write("/tf_static", t0 as u64, &tf).unwrap();
        // A later unrelated transform keeps the player (and its latched writer) alive meanwhile.
        let later = TFMessage { transforms: vec![stamped("map", "elsewhere", Pose3::identity(), t0)] };
        bag.write("/tf_static", (t0 + 120_000_000_000) as u64, &later).unwrap();
        bag.finish().unwrap();
    }
    let stop = Arc::new(AtomicBool::new(false));
    let player = {
        let (stop, path) = (stop.clone(), bag_path.clone());
        std::thread::spawn(move || {
            let options = PlayOptions {
                rate: 1.0,
                looped: false,
                clock: false,
                topics: Vec::new(),
                settle: Duration::from_millis(100),
                domain_id: domain,
            };
            play(&path, &options, &|| stop.load(Ordering::Relaxed))
        })
    };
    // The transform is published before the node exists.
    std::thread::sleep(Duration::from_secs(2));
    let report = run_with_peer(
        &python,
        domain,
        &["--ros-args", "-p", "camera.mount_source:=tf", "-p", "diagnostics_period_s:=0.2"],
        &["--frames", "20"],
    );
    stop.store(true, Ordering::Relaxed);
    let played = player.join().unwrap().expect("the player ran");
    assert_eq!(played, 1, "only the first transform is due while the test runs");
    // The test double moves 1 m/s along the optical axis, which is pitched 2 deg down: base x
    // advances cos(2 deg) m/s once the mount is the transform's (1 m/s with the parameters').
    let odom = report["odom"].as_array().unwrap();
    assert!(odom.len() >= 18, "only {} odometry messages for 20 images", odom.len());
    let (first, last) = (&odom[0], odom.last().unwrap());
    let dt = (last["stamp_ns"].as_i64().unwrap() - first["stamp_ns"].as_i64().unwrap()) as f64 * 1e-9;
    let (p0, p1) = (f64s(&first["position"]), f64s(&last["position"]));
    let pitch = 2f64.to_radians();
    assert!(((p1[0] - p0[0]) - dt * pitch.cos()).abs() < 1e-6, "x moved {} m in {dt} s", p1[0] - p0[0]);
    assert!(((p1[2] - p0[2]) + dt * pitch.sin()).abs() < 1e-6, "z moved {} m in {dt} s", p1[2] - p0[2]);
    let last = report["diagnostics"].as_array().unwrap().last().cloned().expect("diagnostics");
    let mount = last["values"]["mount"].as_str().unwrap_or_default().to_string();
    assert!(
        mount.starts_with("tf base_link -> camera_optical_frame: height 1.250 m, pitch 2.00 deg, roll 0.00 deg, yaw 0.00 deg, x 0.500 m"),
        "{mount}"
    );
    assert_eq!(last["values"]["transforms_refused"], "0");
}
