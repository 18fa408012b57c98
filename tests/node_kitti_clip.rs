//! The shipped binary, started as the README starts it, on real data over real DDS: an rclpy
//! peer replays the KITTI 06 clip (`../shared/data/kitti/06_f0000-0050`, read from there only)
//! as raw mono8 images with their real stamps; the node's `/openvo/odom` is compared with the
//! ground truth. No intrinsics are given (camera height is the only prior), as a user would run
//! it on an unknown dashcam.

mod common;

use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::Duration;

use nalgebra::{Quaternion, Translation3, UnitQuaternion};
use openvo::core::geometry::{CameraMount, Pose3};
use openvo::eval::{evaluate, read_trajectory, EvalOptions, Trajectory};
use openvo::runner::{run_folder, RunOptions};
use serde_json::Value;

#[test]
fn binary_node_on_the_kitti_clip_over_dds() {
    let clip = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti/06_f0000-0050");
    if !clip.is_dir() {
        return common::skip(&format!("{} is absent (real KITTI clip, shared data only)", clip.display()));
    }
    let Ok(python) = std::env::var("OPENVO_ROS_PYTHON") else {
        return common::skip("OPENVO_ROS_PYTHON is not set");
    };
    // Raw frames for the peer (it has no PNG decoder).
    let dir = tempfile::tempdir().unwrap();
    let times: Vec<f64> =
        std::fs::read_to_string(clip.join("times.txt")).unwrap().lines().map(|l| l.trim().parse().unwrap()).collect();
    let mut files = Vec::new();
    let mut stamps = Vec::new();
    let (mut width, mut height) = (0, 0);
    for (i, t) in times.iter().enumerate() {
        let img = image::open(clip.join(format!("image_0/{i:06}.png"))).unwrap().to_luma8();
        (width, height) = img.dimensions();
        let name = format!("frame_{i:06}.raw");
        std::fs::write(dir.path().join(&name), img.as_raw()).unwrap();
        files.push(name);
        stamps.push(1_000_000_000i64 * 1_700_000_000 + (t * 1e9).round() as i64);
    }
    let manifest = serde_json::json!({"width": width, "height": height, "stamps_ns": stamps, "files": files});
    std::fs::write(dir.path().join("manifest.json"), manifest.to_string()).unwrap();

    let domain = common::dds_domain::NODE_KITTI_CLIP.to_string();
    let mut node = Command::new(env!("CARGO_BIN_EXE_openvo"))
        .args(["node", "--ros-args", "-p", "input_qos:=reliable", "-p", "camera.height:=1.65"])
        .env("ROS_DOMAIN_ID", &domain)
        .stderr(Stdio::inherit())
        .spawn()
        .expect("start openvo node");
    let peer = Command::new(&python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/replay_frames.py"))
        .args(["--dir", dir.path().to_str().unwrap(), "--rate", "10"])
        .env("ROS_DOMAIN_ID", &domain)
        .stdout(Stdio::piped())
        .spawn();
    let mut peer = peer.expect("start rclpy peer");
    let Some((_, out)) = common::wait_with_stdout(&mut peer, Duration::from_secs(240)) else {
        let _ = node.kill();
        panic!("replay did not finish");
    };
    // SIGTERM: the node must stop cleanly.
    let _ = Command::new("kill").args(["-TERM", &node.id().to_string()]).status();
    let status = node.wait().unwrap();
    assert!(status.success(), "node exit status {status}");

    let report: Value = serde_json::from_str(out.lines().last().unwrap()).unwrap();
    let odom = report["odom"].as_array().unwrap();
    assert_eq!(odom.len(), files.len(), "every frame gives odometry (reliable input)");
    let base_from_camera = CameraMount::forward_at_height(1.65).base_from_camera();
    let poses: Vec<Pose3> = odom
        .iter()
        .map(|o| {
            let p: Vec<f64> = o["p"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let q: Vec<f64> = o["q"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let odom_from_base = Pose3::from_parts(
                Translation3::new(p[0], p[1], p[2]),
                UnitQuaternion::from_quaternion(Quaternion::new(q[3], q[0], q[1], q[2])),
            );
            base_from_camera.inverse() * odom_from_base * base_from_camera
        })
        .collect();
    let gt = read_trajectory(clip.join("poses.txt").to_str().unwrap(), None).unwrap();
    let r = evaluate(&gt, &Trajectory { poses: poses.clone(), stamps: None }, EvalOptions::default()).unwrap();
    eprintln!("KITTI 06 clip through the node over DDS: ATE {:.3} m, s_err {:.4}", r.ate_m, r.s_err);
    // The node runs the same core as `openvo run`: the same poses as the offline run of the
    // clip (the default estimator with the 80 deg FoV default, no self-calibration: the node
    // has none either), frame for frame.
    let options = RunOptions { self_calibration_frames: 0, ..RunOptions::default() };
    let offline = run_folder(&clip, &options).unwrap();
    assert_eq!(offline.camera_poses.len(), poses.len());
    for (k, (live, off)) in poses.iter().zip(&offline.camera_poses).enumerate() {
        assert!(
            (live.translation.vector - off.translation.vector).norm() < 1e-6,
            "frame {k}: node {:?}, offline {:?}",
            live.translation.vector,
            off.translation.vector
        );
    }
    // And its accuracy on the clip (measured ATE 1.22 m, s_err 0.031 over 59.9 m; most of it
    // the 80 deg default FoV's scale: 0.52 m calibrated, BENCHMARKS.md).
    assert!(r.ate_m < 1.35, "ATE {} m", r.ate_m);
    assert!(r.s_err < 0.04, "s_err {}", r.s_err);
}
