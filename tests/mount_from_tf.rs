//! The camera mount from TF instead of parameters: a camera 1.25 m up and pitched 2° down, where
//! the defaults say 1.65 m and level. The height is the metric-scale prior, so taking it from
//! the transforms must fix the scale, in the offline runner (a bag's `/tf_static`) and in the
//! node core (`camera.mount_source` 'tf', the transform arriving before or after the images).

use std::sync::{Arc, Mutex};

use nalgebra::{Translation3, UnitQuaternion, Vector3};
use openvo::convert::image::mono8_image;
use openvo::convert::outputs::transform_msg;
use openvo::core::geometry::{CameraMount, Pose3};
use openvo::estimators::EstimatorChoice;
use openvo::eval::{evaluate, EvalOptions, Trajectory};
use openvo::msgs::geometry_msgs::TransformStamped;
use openvo::msgs::tf2_msgs::TFMessage;
use openvo::msgs::{Header, Time};
use openvo::node::NodeCore;
use openvo::params::{NodeParams, ParamValue};
use openvo::runner::{run_bag, RunOptions};
use openvo::synth::{Sequence, SynthConfig};

const HEIGHT_M: f64 = 1.25;
const PITCH_DEG: f64 = 2.0;

fn sequence() -> Sequence {
    let mut config = SynthConfig::default_with_seed(31);
    config.frames = 50;
    config.hfov_deg = 70.0;
    config.mount = CameraMount {
        translation: Vector3::new(0.8, 0.0, HEIGHT_M),
        roll: 0.0,
        pitch: PITCH_DEG.to_radians(),
        yaw: 0.0,
    };
    Sequence::new(config).unwrap()
}

fn ground_truth(seq: &Sequence) -> Trajectory {
    let first = seq.world_from_camera[0].inverse();
    Trajectory { poses: seq.world_from_camera.iter().map(|p| first * p).collect(), stamps: None }
}

/// Length of a camera trajectory, metres.
fn length(poses: &[Pose3]) -> f64 {
    poses.windows(2).map(|w| (w[1].translation.vector - w[0].translation.vector).norm()).sum()
}

#[test]
fn a_bags_tf_static_gives_the_mount_and_the_scale() {
    let seq = sequence();
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("drive.mcap");
    seq.write_mcap(&bag, false).unwrap();
    let gt = ground_truth(&seq);

    let with_tf = run_bag(&bag, &RunOptions::default()).unwrap();
    let note = with_tf.mount.clone().expect("the bag has /tf_static");
    eprintln!("{note}");
    assert!(
        note.starts_with(
            "tf base_link -> camera_optical_frame from the bag: height 1.250 m, pitch 2.00 deg, roll 0.00 deg"
        ),
        "{note}"
    );
    let without_tf = run_bag(&bag, &RunOptions { tf_base_frame: None, ..RunOptions::default() }).unwrap();
    assert!(without_tf.mount.is_none());

    let eval = |poses: &[Pose3]| {
        evaluate(&gt, &Trajectory { poses: poses.to_vec(), stamps: None }, EvalOptions::default()).unwrap()
    };
    let (a, b) = (eval(&with_tf.camera_poses), eval(&without_tf.camera_poses));
    let true_length = length(&gt.poses);
    let (la, lb) = (length(&with_tf.camera_poses), length(&without_tf.camera_poses));
    eprintln!(
        "true path {true_length:.2} m; mount from TF: {la:.2} m, ATE {:.2} m; defaults (1.65 m, level): {lb:.2} m, ATE {:.2} m",
        a.ate_m, b.ate_m
    );
    assert!((la / true_length - 1.0).abs() < 0.08, "TF mount: {la} m vs {true_length} m");
    assert!(lb / true_length > 1.15, "the default height should overestimate the scale: {lb} m vs {true_length} m");
    assert!(a.ate_m < 0.5 * b.ate_m, "ATE {} with TF vs {} without", a.ate_m, b.ate_m);

    // A wrong base frame keeps the given mount and says why.
    let other = RunOptions { tf_base_frame: Some("base_footprint".into()), ..RunOptions::default() };
    let note = run_bag(&bag, &other).unwrap().mount.unwrap();
    assert!(note.contains("no base_footprint -> camera_optical_frame") && note.contains("height 1.650 m"), "{note}");
}

fn stamped(parent: &str, child: &str, pose: &Pose3) -> TransformStamped {
    TransformStamped {
        header: Header { stamp: Time::from_nanos(0), frame_id: parent.into() },
        child_frame_id: child.into(),
        transform: transform_msg(pose),
    }
}

/// The mount as a URDF gives it: a camera link (x forward) on base_link, the optical frame under it.
fn urdf_tf() -> TFMessage {
    let base_from_link = Pose3::from_parts(
        Translation3::new(0.8, 0.0, HEIGHT_M),
        UnitQuaternion::from_euler_angles(0.0, PITCH_DEG.to_radians(), 0.0),
    );
    let link_from_optical = CameraMount::forward_at_height(0.0).base_from_camera();
    TFMessage {
        transforms: vec![
            stamped("base_link", "camera_link", &base_from_link),
            stamped("camera_link", "camera_optical_frame", &link_from_optical),
        ],
    }
}

fn diagnostic(core: &NodeCore, key: &str) -> String {
    let d = core.diagnostics(Time::from_nanos(0), "test");
    d.status[0].values.iter().find(|kv| kv.key == key).map(|kv| kv.value.clone()).unwrap()
}

/// Runs the node core over the sequence, sending `tf` before image `tf_at`; returns the camera
/// path length (from the odometry of base_link and the mount in use at the end).
fn run_core(seq: &Sequence, mount_source: &str, tf_at: usize) -> (NodeCore, f64) {
    let mut params = NodeParams::default();
    params.set("camera.mount_source", ParamValue::String(mount_source.into()), "test").unwrap();
    params.set("camera.hfov_deg", ParamValue::Double(seq.config.hfov_deg), "test").unwrap();
    let defaults = CameraMount::forward_at_height(1.65).base_from_camera();
    let estimator = EstimatorChoice::Geometric.build(&defaults).unwrap();
    let mut core = NodeCore::new(Arc::new(Mutex::new(params)), Some(estimator));
    let mut positions = Vec::new();
    for k in 0..seq.len() {
        if k == tf_at {
            core.on_tf(&urdf_tf());
        }
        let view = seq.render(k);
        let header =
            Header { stamp: Time::from_secs_f64(5.0 + seq.stamps[k]), frame_id: "camera_optical_frame".into() };
        let msg = mono8_image(header, view.image);
        if let Some(out) = core.on_image(&msg) {
            let p = out.odom.pose.pose.position;
            positions.push(Vector3::new(p.x, p.y, p.z));
        }
    }
    let travelled = positions.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    (core, travelled)
}

#[test]
fn the_node_core_takes_the_mount_from_tf_and_says_so() {
    let seq = sequence();
    let true_length = length(&ground_truth(&seq).poses);

    let (core, travelled) = run_core(&seq, "tf", 0);
    let mount = diagnostic(&core, "mount");
    eprintln!("mount: {mount}; travelled {travelled:.2} m of {true_length:.2} m");
    assert!(
        mount.starts_with("tf base_link -> camera_optical_frame: height 1.250 m, pitch 2.00 deg, roll 0.00 deg, yaw 0.00 deg, x 0.800 m"),
        "{mount}"
    );
    // The flow prior's confidence reaches the diagnostics too.
    let flow: f64 = diagnostic(&core, "flow_confidence").parse().unwrap();
    assert!(flow > 0.3 && flow <= 1.0, "flow_confidence {flow}");
    let expected = sequence().config.mount.base_from_camera();
    assert!(core.base_from_camera().rotation.angle_to(&expected.rotation) < 1e-9);
    assert!((travelled / true_length - 1.0).abs() < 0.08, "{travelled} m vs {true_length} m");

    // The parameters' mount (1.65 m) overestimates the distance.
    let (core, travelled_params) = run_core(&seq, "parameters", 0);
    assert!(diagnostic(&core, "mount").starts_with("camera.* parameters: height 1.650 m"));
    assert!(travelled_params / true_length > 1.15, "{travelled_params} m vs {true_length} m");

    // A transform arriving late: the parameters until then, the transform after, and the event says so.
    let (core, travelled_late) = run_core(&seq, "tf", 10);
    assert!(diagnostic(&core, "mount").starts_with("tf base_link -> camera_optical_frame: height 1.250 m"));
    assert!(diagnostic(&core, "last_event").starts_with("camera mount from tf"), "{}", diagnostic(&core, "last_event"));
    assert!(travelled_late > travelled && travelled_late < travelled_params, "{travelled_late}");

    // Never a transform: the parameters, and the diagnostics say what is awaited.
    let (core, _) = run_core(&seq, "tf", usize::MAX);
    let mount = diagnostic(&core, "mount");
    assert!(mount.starts_with("waiting for tf base_link -> camera_optical_frame (no transform received yet): camera.* parameters meanwhile (height 1.650 m, pitch 0.00 deg"), "{mount}");
}

/// A held-out drive at 5 Hz seen by a camera yawed 6° to the left, the mount declared along
/// the vehicle's axis (`camera.yaw_deg` 0).
fn yawed_sequence() -> Sequence {
    let mut config = SynthConfig::default_with_seed(133);
    config.frames = 60;
    config.fps = 5.0;
    config.hfov_deg = 80.0;
    config.mount.yaw = 6f64.to_radians();
    Sequence::new(config).unwrap()
}

/// The yaw of the camera's optical axis about the base's up axis in a `base → camera`
/// transform, degrees.
fn camera_yaw_deg(transform: &TransformStamped) -> f64 {
    let r = transform.transform.rotation;
    let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(r.w, r.x, r.y, r.z));
    let axis = q * Vector3::z();
    axis.y.atan2(axis.x).to_degrees()
}

#[test]
fn a_camera_yaw_measured_from_the_direction_of_travel_turns_base_link_and_its_camera_transform() {
    let seq = yawed_sequence();
    let run = |mount_source: &str| {
        let mut params = NodeParams::default();
        params.set("camera.mount_source", ParamValue::String(mount_source.into()), "test").unwrap();
        params.set("camera.hfov_deg", ParamValue::Double(seq.config.hfov_deg), "test").unwrap();
        let declared = CameraMount { yaw: 0.0, ..seq.config.mount }.base_from_camera();
        let estimator = EstimatorChoice::default().build(&declared).unwrap();
        let mut core = NodeCore::new(Arc::new(Mutex::new(params)), Some(estimator));
        if mount_source == "tf" {
            let tf = stamped("base_link", "camera_optical_frame", &declared);
            core.on_tf(&TFMessage { transforms: vec![tf] });
        }
        let (mut outputs, mut camera_tfs) = (Vec::new(), Vec::new());
        for k in 0..seq.len() {
            let header =
                Header { stamp: Time::from_secs_f64(5.0 + seq.stamps[k]), frame_id: "camera_optical_frame".into() };
            if let Some(out) = core.on_image(&mono8_image(header, seq.render(k).image)) {
                camera_tfs.extend(out.camera_tf.iter().flat_map(|m| m.transforms.clone()));
                outputs.push(out.odom);
            }
        }
        (core, outputs, camera_tfs)
    };
    // The vehicle's sideways speed over its forward speed in the published odometry, over the
    // last second.
    let sideways = |odom: &[openvo::msgs::nav_msgs::Odometry]| {
        let last = &odom[odom.len() - 5..];
        last.iter().map(|o| o.twist.twist.linear.y).sum::<f64>()
            / last.iter().map(|o| o.twist.twist.linear.x).sum::<f64>()
    };

    let (core, odom, camera_tfs) = run("parameters");
    let measured: f64 = diagnostic(&core, "camera_yaw").split(' ').next().unwrap().parse().unwrap();
    let yaws: Vec<f64> = camera_tfs.iter().map(camera_yaw_deg).collect();
    eprintln!(
        "camera yaw measured {measured:.2} deg; /tf_static again at {yaws:.2?}; sideways/forward {:.3}",
        sideways(&odom)
    );
    assert!((measured - 6.0).abs() < 0.5, "{measured}");
    // base -> camera published again with the yaw, a few times as the measurement settles.
    assert!(!yaws.is_empty() && yaws.len() <= 20, "{yaws:?}");
    assert!((yaws.last().unwrap() - measured).abs() < 0.06, "{yaws:?} against {measured}");
    assert!(camera_tfs.iter().all(|t| t.header.frame_id == "base_link" && t.child_frame_id == "camera_optical_frame"));
    assert!(sideways(&odom).abs() < 0.03, "{:.3}", sideways(&odom));

    // The mount from TF is the robot's to publish: base_link still turns, the transform is not
    // published.
    let (_, odom, camera_tfs) = run("tf");
    assert!(camera_tfs.is_empty());
    assert!(sideways(&odom).abs() < 0.03, "{:.3}", sideways(&odom));
}
