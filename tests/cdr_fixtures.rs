//! CDR against real ROS 2: `tests/fixtures/cdr/*.cdr` were written by rclpy's
//! `serialize_message` (ROS 2 Jazzy wheels, `tests/peers/make_cdr_fixtures.py`). Each must decode
//! to the values the script used, and our encoding of those values must match the fixture byte
//! for byte except where the ROS 2 serializer left alignment padding uninitialised: the offsets
//! in `tests/fixtures/cdr/padding.json`, which ROS 2's own decoder showed it ignores (the
//! script's `--padding` mode changes each byte in turn and decodes), and where we write zeros.
//! With `OPENVO_ROS_PYTHON` set, rclpy also decodes our bytes.

mod common;

use openvo::msgs::cdr::{from_payload, to_payload};
use openvo::msgs::diagnostic_msgs::{DiagnosticArray, DiagnosticStatus, KeyValue};
use openvo::msgs::geometry_msgs::*;
use openvo::msgs::nav_msgs::{Odometry, Path};
use openvo::msgs::rosgraph_msgs::Clock;
use openvo::msgs::sensor_msgs::{CameraInfo, CompressedImage, Image, RegionOfInterest};
use openvo::msgs::std_srvs::{TriggerRequest, TriggerResponse};
use openvo::msgs::tf2_msgs::TFMessage;
use openvo::msgs::{Header, Time};
use serde::de::DeserializeOwned;
use serde::Serialize;

fn header() -> Header {
    Header { stamp: Time { sec: 1_700_000_000, nanosec: 123_456_789 }, frame_id: "camera_optical_frame".into() }
}

fn pose() -> Pose {
    Pose { position: Point { x: 1.5, y: -2.25, z: 0.125 }, orientation: Quaternion { x: 0.1, y: 0.2, z: 0.3, w: 0.9 } }
}

fn cov(offset: f64) -> [f64; 36] {
    std::array::from_fn(|i| offset + i as f64 * 0.5)
}

fn twist() -> Twist {
    Twist { linear: Vector3 { x: 3.0, y: 0.5, z: -0.25 }, angular: Vector3 { x: 0.01, y: -0.02, z: 0.3 } }
}

fn transform_stamped() -> TransformStamped {
    TransformStamped {
        header: Header { stamp: Time { sec: 5, nanosec: 6 }, frame_id: "odom".into() },
        child_frame_id: "base_link".into(),
        transform: Transform {
            translation: Vector3 { x: 1.0, y: 2.0, z: 3.0 },
            rotation: Quaternion { x: 0.0, y: 0.0, z: 0.6, w: 0.8 },
        },
    }
}

fn fixture(name: &str) -> Vec<u8> {
    let path = format!("{}/tests/fixtures/cdr/{name}.cdr", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

/// The byte offsets of fixture `name` that ROS 2's decoder ignores (alignment padding).
fn padding(name: &str) -> Vec<usize> {
    let all: serde_json::Value = serde_json::from_str(include_str!("fixtures/cdr/padding.json")).unwrap();
    let offsets = all[name].as_array().unwrap_or_else(|| panic!("no padding recorded for {name}"));
    offsets.iter().map(|v| v.as_u64().unwrap() as usize).collect()
}

/// Checks one message both ways and returns our encoding.
fn check<T: Serialize + DeserializeOwned + PartialEq + std::fmt::Debug>(name: &str, expected: T) -> Vec<u8> {
    let ros = fixture(name);
    let decoded: T = from_payload(&ros).unwrap_or_else(|e| panic!("{name}: {e}"));
    assert_eq!(decoded, expected, "{name}: decoding the ROS 2 bytes");
    let ours = to_payload(&expected).unwrap();
    // Fast CDR pads the end of the buffer to 4 bytes.
    assert_eq!(ours.len().div_ceil(4) * 4, ros.len().div_ceil(4) * 4, "{name}: length");
    let padding = padding(name);
    for (i, (a, b)) in ours.iter().zip(&ros).enumerate() {
        if padding.contains(&i) {
            assert_eq!(*a, 0, "{name}: padding byte {i} is {a:#04x}, not zero");
        } else {
            assert_eq!(a, b, "{name}: byte {i} is {a:#04x}, ROS 2 wrote {b:#04x} (not padding)");
        }
    }
    ours
}

#[test]
#[allow(clippy::vec_init_then_push)] // one push per message reads as a list of cases
fn every_message_matches_ros2_bytes() {
    let mut ours: Vec<(&str, Vec<u8>)> = Vec::new();
    ours.push(("Time", check("Time", Time { sec: -3, nanosec: 999_999_999 })));
    ours.push(("Header", check("Header", header())));
    ours.push((
        "Image",
        check(
            "Image",
            Image {
                header: header(),
                height: 2,
                width: 3,
                encoding: "rgb8".into(),
                is_bigendian: 0,
                step: 9,
                data: (0..18).collect(),
            },
        ),
    ));
    ours.push((
        "CompressedImage",
        check(
            "CompressedImage",
            CompressedImage { header: header(), format: "jpeg".into(), data: vec![0xff, 0xd8, 0xff, 0xe0, 7] },
        ),
    ));
    ours.push((
        "CameraInfo",
        check(
            "CameraInfo",
            CameraInfo {
                header: header(),
                height: 480,
                width: 640,
                distortion_model: "plumb_bob".into(),
                d: vec![-0.1, 0.01, 0.001, -0.002, 0.0],
                k: [500.0, 0.0, 319.5, 0.0, 501.0, 239.5, 0.0, 0.0, 1.0],
                r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                p: [500.0, 0.0, 319.5, 0.0, 0.0, 501.0, 239.5, 0.0, 0.0, 0.0, 1.0, 0.0],
                binning_x: 1,
                binning_y: 2,
                roi: RegionOfInterest { x_offset: 1, y_offset: 2, height: 3, width: 4, do_rectify: true },
            },
        ),
    ));
    ours.push((
        "PoseWithCovariance",
        check("PoseWithCovariance", PoseWithCovariance { pose: pose(), covariance: cov(0.0) }),
    ));
    ours.push((
        "TwistWithCovariance",
        check("TwistWithCovariance", TwistWithCovariance { twist: twist(), covariance: cov(100.0) }),
    ));
    ours.push(("TransformStamped", check("TransformStamped", transform_stamped())));
    ours.push(("PoseStamped", check("PoseStamped", PoseStamped { header: header(), pose: pose() })));
    let odom_header = Header { stamp: Time { sec: 10, nanosec: 20 }, frame_id: "odom".into() };
    ours.push((
        "Odometry",
        check(
            "Odometry",
            Odometry {
                header: odom_header.clone(),
                child_frame_id: "base_link".into(),
                pose: PoseWithCovariance { pose: pose(), covariance: cov(0.0) },
                twist: TwistWithCovariance { twist: twist(), covariance: cov(100.0) },
            },
        ),
    ));
    ours.push((
        "Path",
        check(
            "Path",
            Path {
                header: odom_header,
                poses: vec![
                    PoseStamped { header: header(), pose: pose() },
                    PoseStamped {
                        header: Header { stamp: Time::default(), frame_id: "x".into() },
                        pose: Pose::default(),
                    },
                ],
            },
        ),
    ));
    ours.push(("Clock", check("Clock", Clock { clock: Time { sec: 42, nanosec: 7 } })));
    ours.push((
        "DiagnosticArray",
        check(
            "DiagnosticArray",
            DiagnosticArray {
                header: header(),
                status: vec![DiagnosticStatus {
                    level: DiagnosticStatus::LEVEL_WARN,
                    name: "openvo".into(),
                    message: "degraded".into(),
                    hardware_id: "/openvo".into(),
                    values: vec![
                        KeyValue { key: "frames_in".into(), value: "12".into() },
                        KeyValue { key: "gaps".into(), value: "1".into() },
                    ],
                }],
            },
        ),
    ));
    ours.push(("TriggerRequest", check("TriggerRequest", TriggerRequest::default())));
    ours.push((
        "TriggerResponse",
        check("TriggerResponse", TriggerResponse { success: true, message: "reset".into() }),
    ));

    // TFMessage (no tf2_msgs wheel exists): a sequence of TransformStamped, whose field order is
    // checked above; here the sequence length prefix and the round trip.
    let tf_msg = TFMessage { transforms: vec![transform_stamped(), transform_stamped()] };
    let tf = to_payload(&tf_msg).unwrap();
    assert_eq!(&tf[4..8], &2u32.to_le_bytes());
    assert_eq!(from_payload::<TFMessage>(&tf).unwrap(), tf_msg);

    // And rclpy decodes what we wrote.
    let Ok(python) = std::env::var("OPENVO_ROS_PYTHON") else {
        common::skip("rclpy decode of our bytes: OPENVO_ROS_PYTHON is not set");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for (name, bytes) in &ours {
        std::fs::write(dir.path().join(format!("{name}.cdr")), bytes).unwrap();
    }
    let out = std::process::Command::new(python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/make_cdr_fixtures.py"))
        .arg("--check")
        .arg(dir.path())
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "rclpy could not decode our bytes: {stdout}{}", String::from_utf8_lossy(&out.stderr));
    let expected = format!("checked {} messages, 0 differ", ours.len());
    assert!(stdout.lines().any(|l| l.trim() == expected), "expected '{expected}' in: {stdout}");
}

#[test]
fn malformed_payloads_are_errors_not_panics() {
    let image = fixture("Image");
    for cut in [0, 3, 4, 10, image.len() - 1] {
        assert!(from_payload::<Image>(&image[..cut]).is_err(), "cut at {cut}");
    }
    let mut huge = image.clone();
    // Claim a 4 GiB data array.
    let n = huge.len();
    huge[n - 22..n - 18].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(from_payload::<Image>(&huge).is_err());
    assert!(from_payload::<Image>(&[0x00, 0x07, 0, 0, 1, 2, 3, 4]).is_err());
}
