//! A recorded synthetic bag played into the shipped node over DDS, the node's odometry recorded
//! back to MCAP, all with the `openvo` binary (`bag play`, `node`, `bag record`) as a user runs
//! them; the recorded odometry is checked against the bag's ground truth and against
//! `openvo run` of the same bag (same core: the same numbers).

mod common;

use std::io::BufRead;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use openvo::bag::BagReader;
use openvo::core::geometry::{CameraMount, Pose3};
use openvo::eval::{evaluate, EvalOptions, Trajectory};
use openvo::msgs::cdr::from_payload;
use openvo::msgs::nav_msgs::Odometry;
use openvo::runner::{run_bag, RunOptions};
use openvo::synth::{Sequence, SynthConfig};

/// Starts `openvo ARGS` on `domain`; its log goes on to the test's stderr, and the returned
/// receiver gets each of its log lines.
fn openvo(args: &[&str], domain: u16) -> (Child, mpsc::Receiver<String>) {
    let mut child = Command::new(env!("CARGO_BIN_EXE_openvo"))
        .args(args)
        .env("ROS_DOMAIN_ID", domain.to_string())
        .env("RUST_LOG", "openvo=info,ros2_client=warn,rustdds=error,warn")
        .stderr(Stdio::piped())
        .spawn()
        .expect("start openvo");
    let (tx, rx) = mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
            eprintln!("{line}");
            let _ = tx.send(line);
        }
    });
    (child, rx)
}

/// Waits up to `limit` for a log line containing `text`.
fn wait_for_line(log: &mpsc::Receiver<String>, text: &str, limit: Duration) {
    let deadline = Instant::now() + limit;
    while let Some(left) = deadline.checked_duration_since(Instant::now()) {
        match log.recv_timeout(left) {
            Ok(line) if line.contains(text) => return,
            Ok(_) => {}
            Err(_) => break,
        }
    }
    panic!("no log line with '{text}' within {limit:?}");
}

/// Waits up to `limit` for `child` to exit by itself.
fn wait_for_exit(child: &mut Child, limit: Duration) -> Option<std::process::ExitStatus> {
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if let Some(s) = child.try_wait().unwrap() {
            return Some(s);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    None
}

fn terminate(child: &mut Child) -> std::process::ExitStatus {
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    wait_for_exit(child, Duration::from_secs(20)).unwrap_or_else(|| {
        let _ = child.kill();
        panic!("process did not stop on SIGTERM");
    })
}

fn pose_from_odometry(o: &Odometry) -> Pose3 {
    let p = &o.pose.pose;
    Pose3::from_parts(
        nalgebra::Translation3::new(p.position.x, p.position.y, p.position.z),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            p.orientation.w,
            p.orientation.x,
            p.orientation.y,
            p.orientation.z,
        )),
    )
}

#[test]
fn play_a_synthetic_bag_into_the_node_and_record_its_odometry() {
    if std::env::var_os("OPENVO_ROS_PYTHON").is_none() && std::env::var_os("OPENVO_REQUIRE_PEERS").is_none() {
        // Not a peer test, but a DDS test: run it with the others.
        return common::skip("DDS tests run with tests/run_all.sh (private loopback namespace)");
    }
    let dir = tempfile::tempdir().unwrap();
    let mut config = SynthConfig::default_with_seed(62);
    config.frames = 50;
    let seq = Sequence::new(config).unwrap();
    let bag = dir.path().join("synth.mcap");
    seq.write_mcap(&bag, false).unwrap();
    let recorded = dir.path().join("odom.mcap");

    let domain = common::dds_domain::BAG_PLAY_NODE;
    let (mut node, node_log) = openvo(&["node", "--ros-args", "-p", "input_qos:=reliable"], domain);
    let frames = seq.len().to_string();
    let (mut recorder, recorder_log) = openvo(
        &[
            "bag",
            "record",
            "-o",
            recorded.to_str().unwrap(),
            "/openvo/odom:nav_msgs/msg/Odometry",
            "--max-messages",
            &frames,
        ],
        domain,
    );
    // Both subscribed before anything is played; the player then waits (up to --settle) until
    // the node's image and CameraInfo readers are discovered.
    wait_for_line(&node_log, "openvo node running", Duration::from_secs(30));
    wait_for_line(&recorder_log, "recording /openvo/odom", Duration::from_secs(30));
    let play = Command::new(env!("CARGO_BIN_EXE_openvo"))
        .args([
            "bag",
            "play",
            bag.to_str().unwrap(),
            "--topics",
            "/camera/image_raw",
            "/camera/camera_info",
            "--settle",
            "30",
            "--rate",
            "0.5",
        ])
        .env("ROS_DOMAIN_ID", domain.to_string())
        .status()
        .unwrap();
    assert!(play.success());
    // The node processes every frame of a reliable input; the recorder stops by itself once it
    // has one odometry per played image.
    let recorded_status = wait_for_exit(&mut recorder, Duration::from_secs(60));
    if recorded_status.is_none() {
        terminate(&mut recorder);
        terminate(&mut node);
        let rec = BagReader::open(&recorded).map(|r| r.messages.len()).unwrap_or(0);
        panic!("the recorder got {rec} of {frames} odometry messages within 60 s of the end of play");
    }
    assert!(recorded_status.unwrap().success());
    assert!(terminate(&mut node).success());

    let rec = BagReader::open(&recorded).unwrap();
    let odom: Vec<Odometry> =
        rec.messages.iter().filter(|m| m.topic == "/openvo/odom").map(|m| from_payload(&m.data).unwrap()).collect();
    let stamps: Vec<i64> = odom.iter().map(|o| o.header.stamp.as_nanos()).collect();
    assert_eq!(odom.len(), seq.len(), "one odometry per played image; recorded stamps {stamps:?}");
    let base_from_camera = CameraMount::forward_at_height(1.65).base_from_camera();
    let live: Vec<Pose3> =
        odom.iter().map(|o| base_from_camera.inverse() * pose_from_odometry(o) * base_from_camera).collect();
    let gt = Trajectory { poses: seq.relative_poses(), stamps: None };
    let report = evaluate(&gt, &Trajectory { poses: live.clone(), stamps: None }, EvalOptions::default()).unwrap();
    eprintln!(
        "synthetic bag through the node: ATE {:.3} m, s_err {:.4} over {:.1} m",
        report.ate_m, report.s_err, report.path_length_m
    );
    // Measured: ATE 0.19 m over 65 m, s_err 0.007.
    assert!(report.s_err < 0.02, "s_err {}", report.s_err);
    assert!(report.ate_m < 0.01 * report.path_length_m, "ATE {}", report.ate_m);

    // Same core offline: `openvo run` of the same bag gives the same poses.
    let options = RunOptions { self_calibration_frames: 0, ..RunOptions::default() };
    let offline = run_bag(&bag, &options).unwrap();
    for (a, b) in live.iter().zip(&offline.camera_poses) {
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-6, "live {a:?} offline {b:?}");
    }
}
