//! rosbag2 MCAP with real Python peers: bags openvo writes decode with `mcap-ros2-support` and
//! `rosbags`; a bag `rosbags` writes decodes and runs through `openvo run`; the offline runner
//! gives the same trajectory from a bag as from the same sequence as a folder; a truncated bag
//! keeps what precedes the damage.
//!
//! The peers need `OPENVO_TOOLS_PYTHON` (a Python with mcap, mcap-ros2-support, rosbags, numpy;
//! `tests/run_all.sh` makes one).

mod common;

use std::path::Path;
use std::process::Command;

use openvo::bag::BagReader;
use openvo::runner::{run_bag, run_folder, RunOptions};
use openvo::synth::{Sequence, SynthConfig};
use serde_json::Value;

fn tools_python() -> Option<String> {
    match std::env::var("OPENVO_TOOLS_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            common::skip("OPENVO_TOOLS_PYTHON is not set (a Python with mcap, mcap-ros2-support, rosbags)");
            None
        }
    }
}

fn peer(python: &str, cmd: &str, arg: &Path) -> Value {
    let out = Command::new(python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/bag_peer.py"))
        .arg(cmd)
        .arg(arg)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{cmd} failed: {stdout}{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_str(stdout.lines().last().unwrap_or("")).unwrap()
}

fn small_sequence(frames: usize) -> Sequence {
    let mut c = SynthConfig::default_with_seed(61);
    c.frames = frames;
    c.width = 320;
    c.height = 192;
    Sequence::new(c).unwrap()
}

fn options() -> RunOptions {
    RunOptions { self_calibration_frames: 0, ..RunOptions::default() }
}

#[test]
fn python_readers_decode_our_bags() {
    let Some(python) = tools_python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("synth.mcap");
    let seq = small_sequence(5);
    seq.write_mcap(&bag, false).unwrap();
    for cmd in ["read-mcap", "read-rosbags"] {
        let r = peer(&python, cmd, &bag);
        let topics = &r["topics"];
        for (topic, ty) in [
            ("/camera/image_raw", "sensor_msgs/msg/Image"),
            ("/camera/camera_info", "sensor_msgs/msg/CameraInfo"),
            ("/camera/depth/image_raw", "sensor_msgs/msg/Image"),
            ("/ground_truth/odom", "nav_msgs/msg/Odometry"),
        ] {
            assert_eq!(topics[topic]["type"], ty, "{cmd}: {r}");
            assert_eq!(topics[topic]["count"], 5, "{cmd}: {r}");
        }
        let img = &topics["/camera/image_raw"]["first_image"];
        assert_eq!(
            (img["width"].as_u64(), img["height"].as_u64(), img["len"].as_u64()),
            (Some(320), Some(192), Some(320 * 192)),
            "{cmd}"
        );
        assert_eq!(topics["/camera/depth/image_raw"]["first_image"]["encoding"], "16UC1");
        assert_eq!(topics["/ground_truth/odom"]["child_frame_id"], "base_link");
        if cmd == "read-mcap" {
            assert_eq!(r["profile"], "ros2");
        }
    }
}

#[test]
fn a_rosbags_bag_runs_through_openvo() {
    let Some(python) = tools_python() else { return };
    let dir = tempfile::tempdir().unwrap();
    let bag_dir = dir.path().join("from_rosbags");
    peer(&python, "write-rosbags", &bag_dir);
    let bag = BagReader::open(&bag_dir).unwrap();
    assert!(bag.damage.is_none());
    let topics = bag.topics();
    assert!(topics.contains(&("/cam/image_raw".to_string(), "sensor_msgs/msg/Image".to_string())), "{topics:?}");
    assert_eq!(bag.messages.len(), 20);
    // The runner reads its images, stamps and CameraInfo (textureless test pattern: the pose may
    // not move, but every frame must be read and stamped from its header).
    let result = run_bag(&bag_dir, &options()).unwrap();
    assert_eq!(result.outputs.len(), 10);
    assert!(result.unreadable.is_empty());
    assert_eq!(result.outputs[3].stamp_ns, 50_000_000_000 + 300_000_000);
    // The frames were processed with the CameraInfo's K as rosbags wrote it (fx = fy = 40,
    // principal point 31.5, 23.5 on 64x48), not with the 80 deg default (fx 38.1 there).
    let camera = result.intrinsics.expect("intrinsics from the CameraInfo");
    assert_eq!(
        (camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height),
        (40.0, 40.0, 31.5, 23.5, 64, 48),
        "{camera:?}"
    );
}

#[test]
fn the_same_sequence_gives_the_same_trajectory_from_a_bag_and_a_folder() {
    let dir = tempfile::tempdir().unwrap();
    let seq = small_sequence(12);
    let (bag, folder) = (dir.path().join("s.mcap"), dir.path().join("s"));
    seq.write_mcap(&bag, false).unwrap();
    seq.write_kitti(&folder, false, false).unwrap();
    // The bag carries CameraInfo; give the folder run the same intrinsics.
    let mut folder_options = options();
    folder_options.camera.calib = Some(folder.join("calib.txt").to_string_lossy().into_owned());
    let from_bag = run_bag(&bag, &options()).unwrap();
    let from_folder = run_folder(&folder, &folder_options).unwrap();
    assert_eq!(from_bag.outputs.len(), 12);
    assert_eq!(from_bag.camera_poses.len(), from_folder.camera_poses.len());
    for (a, b) in from_bag.camera_poses.iter().zip(&from_folder.camera_poses) {
        // calib.txt holds K to the last bit, times.txt the stamps to the nanosecond.
        assert!((a.translation.vector - b.translation.vector).norm() < 1e-9, "{a:?} vs {b:?}");
    }
}

#[test]
fn a_truncated_bag_keeps_what_precedes_the_damage() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("s.mcap");
    small_sequence(30).write_mcap(&bag, false).unwrap();
    let bytes = std::fs::read(&bag).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let full = run_bag(&bag, &options()).unwrap();
    match run_bag(&cut, &options()) {
        Ok(partial) => {
            assert!(partial.damage.as_deref().is_some_and(|d| d.contains("cut.mcap")), "{:?}", partial.damage);
            assert!(partial.outputs.len() < full.outputs.len());
            // What was read is the same as in the full bag.
            for (a, b) in partial.camera_poses.iter().zip(&full.camera_poses) {
                assert!((a.translation.vector - b.translation.vector).norm() < 1e-9);
            }
        }
        Err(e) => panic!("a truncated bag with readable chunks must still run: {e}"),
    }
    // Garbage is an error that names the file.
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file at all").unwrap();
    let e = run_bag(&junk, &options()).unwrap_err();
    assert!(e.to_string().contains("junk.mcap"), "{e}");
}
