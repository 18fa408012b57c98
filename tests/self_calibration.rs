//! Focal-length self-calibration end to end: a synthetic 55° camera (unknown to openvo) driving
//! the first 12 s of the real KITTI 07 route, which turns. The offline runner and the node core,
//! given no intrinsics, must both find the focal length, and the odometry's scale must be better
//! for it than with the default 80° field of view. Then 13 s of the real KITTI 06 route that
//! drive straight for 6 s before turning, the first 5 s given to the calibration: the turn after
//! them must still give the focal length, to both.

mod common;

use std::path::PathBuf;
use std::sync::{Arc, Mutex};

use openvo::convert::image::mono8_image;
use openvo::core::geometry::CameraMount;
use openvo::estimators::EstimatorChoice;
use openvo::eval::consistency::position_consistency;
use openvo::eval::{evaluate, read_trajectory, EvalOptions, Trajectory, TrajectoryFormat};
use openvo::msgs::{Header, Time};
use openvo::node::NodeCore;
use openvo::params::{NodeParams, ParamValue};
use openvo::runner::{run_folder, RunOptions};
use openvo::synth::{RouteSource, Sequence, SynthConfig};

const HFOV_DEG: f64 = 55.0;
const FRAMES: usize = 120;

fn route() -> Option<RouteSource> {
    recorded_route("07", 0)
}

/// KITTI route `name` (10 Hz) from its frame `first` on, that frame at the origin.
fn recorded_route(name: &str, first: usize) -> Option<RouteSource> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../shared/data/kitti/gt_poses/{name}.txt"));
    let poses = read_trajectory(path.to_str()?, Some(TrajectoryFormat::Kitti)).ok()?.poses;
    let origin = poses.get(first)?.inverse();
    let poses: Vec<_> = poses[first..].iter().map(|p| origin * p).collect();
    let stamps = (0..poses.len()).map(|i| i as f64 * 0.1).collect();
    Some(RouteSource::Recorded { poses, stamps })
}

fn sequence(route: RouteSource) -> Sequence {
    sequence_of(route, FRAMES)
}

fn sequence_of(route: RouteSource, frames: usize) -> Sequence {
    let mut config = SynthConfig::default_with_seed(77);
    config.frames = frames;
    config.hfov_deg = HFOV_DEG;
    config.route = route;
    Sequence::new(config).unwrap()
}

fn options(self_calibration_frames: usize) -> RunOptions {
    RunOptions { self_calibration_frames, ..RunOptions::default() }
}

#[test]
fn a_turning_drive_gives_the_focal_length_and_better_odometry_than_the_default_fov() {
    let Some(route) = route() else {
        return common::skip("../shared/data/kitti/gt_poses/07.txt is absent (shared data only)");
    };
    let seq = sequence(route);
    let true_fx = seq.camera.fx;
    let dir = tempfile::tempdir().unwrap();
    seq.write_kitti(dir.path(), false, false).unwrap();
    let gt = read_trajectory(dir.path().join("poses.txt").to_str().unwrap(), None).unwrap();

    let calibrated = run_folder(dir.path(), &options(150)).unwrap();
    let report = calibrated.self_calibration.expect("no intrinsics were given: the runner must self-calibrate");
    let estimate = report.estimate.expect("an estimate");
    eprintln!("estimate {estimate:?} (true fx {true_fx:.1}) after {} frames", report.frames);
    assert!(report.used, "the estimate must be reliable on a turning drive: {estimate:?}");
    assert!((estimate.fx / true_fx - 1.0).abs() < 0.08, "fx {} vs true {true_fx}", estimate.fx);
    assert_eq!(calibrated.outputs.len(), FRAMES, "every frame held back during the calibration is run");

    let default_fov = run_folder(dir.path(), &options(0)).unwrap();
    assert!(default_fov.self_calibration.is_none());
    let eval = |poses: Vec<_>| evaluate(&gt, &Trajectory { poses, stamps: None }, EvalOptions::default()).unwrap();
    let (with, without) = (eval(calibrated.camera_poses), eval(default_fov.camera_poses));
    eprintln!(
        "self-calibrated: ATE {:.2} m, s_err {:.3}; default 80 deg: ATE {:.2} m, s_err {:.3}",
        with.ate_m, with.s_err, without.ate_m, without.s_err
    );
    // The focal length sets the scale (the road's geometry is read through it) and the rotation
    // read from the flow (measured: ATE 0.77 m, s_err 0.041 self-calibrated against 25.7 m,
    // 0.456 with the 80° default).
    assert!(with.s_err < 0.5 * without.s_err, "self-calibrated s_err {} vs default {}", with.s_err, without.s_err);
    assert!(with.ate_m < 2.0 && with.ate_m < 0.25 * without.ate_m, "ATE {} vs default {}", with.ate_m, without.ate_m);
    assert!(with.s_err < 0.15, "self-calibrated s_err {}", with.s_err);
}

/// A node core with `params` and the geometric estimator, its camera at a car's height.
fn node_core(params: NodeParams) -> NodeCore {
    let estimator = EstimatorChoice::Geometric.build(&CameraMount::forward_at_height(1.65).base_from_camera()).unwrap();
    NodeCore::new(Arc::new(Mutex::new(params)), Some(estimator))
}

/// The value of `key` in `core`'s diagnostics.
fn diagnostic(core: &NodeCore, key: &str) -> String {
    let d = core.diagnostics(Time::from_nanos(0), "test");
    d.status[0].values.iter().find(|kv| kv.key == key).map(|kv| kv.value.clone()).unwrap()
}

#[test]
fn the_node_core_switches_to_the_estimated_focal_length_and_says_so() {
    let Some(route) = route() else {
        return common::skip("../shared/data/kitti/gt_poses/07.txt is absent (shared data only)");
    };
    let seq = sequence(route);
    let mut core = node_core(NodeParams::default());
    let mut sources = Vec::new();
    for k in 0..seq.len() {
        let view = seq.render(k);
        let stamp = Time::from_secs_f64(10.0 + seq.stamps[k]);
        let msg = mono8_image(Header { stamp, frame_id: "camera".into() }, view.image);
        let out = core.on_image(&msg);
        if k > 0 {
            let out = out.expect("odometry for every frame");
            assert!(out.odom.pose.pose.position.x.is_finite());
        }
        sources.push(diagnostic(&core, "intrinsics_source"));
    }
    assert_eq!(sources[0], "default field of view", "the default FoV until the estimate is reliable");
    assert_eq!(sources.last().unwrap(), "self-calibrated", "{:?}", diagnostic(&core, "intrinsics_estimate"));
    let summary = diagnostic(&core, "intrinsics_estimate");
    assert!(summary.contains("used"), "{summary}");
    let fx: f64 = summary.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!((fx / seq.camera.fx - 1.0).abs() < 0.08, "{summary} vs true fx {}", seq.camera.fx);
}

/// KITTI 06 from its frame 210: 6 s straight, then the turn at its frame 270.
const LATE_TURN_FIRST_FRAME: usize = 210;
const LATE_TURN_FRAMES: usize = 130;
/// Frames the first calibration is given: all of them straight.
const STRAIGHT_FRAMES: usize = 50;

#[test]
fn a_turn_after_the_calibration_frames_still_gives_the_focal_length() {
    let Some(route) = recorded_route("06", LATE_TURN_FIRST_FRAME) else {
        return common::skip("../shared/data/kitti/gt_poses/06.txt is absent (shared data only)");
    };
    let seq = sequence_of(route, LATE_TURN_FRAMES);
    let true_fx = seq.camera.fx;
    let dir = tempfile::tempdir().unwrap();
    seq.write_kitti(dir.path(), false, false).unwrap();
    let truth = read_trajectory(dir.path().join("poses.txt").to_str().unwrap(), None).unwrap().poses;

    let run = run_folder(dir.path(), &options(STRAIGHT_FRAMES)).unwrap();
    let report = run.self_calibration.expect("no intrinsics were given: the runner must self-calibrate");
    let estimate = report.estimate.expect("an estimate");
    eprintln!("{report} (true fx {true_fx:.1})");
    assert!(report.used, "the turn must make the estimate reliable: {estimate:?}");
    let late = report.late.expect("estimated after the first frames, on the turn");
    assert!(late.default_frames > STRAIGHT_FRAMES && late.default_frames < LATE_TURN_FRAMES, "{late:?}");
    // The straight frames ran with the 80° default on a 55° camera: their steps came out short
    // by the focal lengths' ratio, which the report says.
    let default_fx = seq.camera.width as f64 / 2.0 / 40f64.to_radians().tan();
    let before: Vec<_> = (0..late.default_frames).collect();
    let length = |poses: &[openvo::core::geometry::Pose3]| -> f64 {
        before.windows(2).map(|w| (poses[w[1]].translation.vector - poses[w[0]].translation.vector).norm()).sum()
    };
    let measured_ratio = length(&run.camera_poses) / length(&truth);
    assert!((late.length_ratio / (default_fx / true_fx) - 1.0).abs() < 0.08, "{late:?}");
    assert!((measured_ratio / late.length_ratio - 1.0).abs() < 0.1, "measured {measured_ratio:.3}, reported {late:?}");
    assert!((estimate.fx / true_fx - 1.0).abs() < 0.08, "fx {} vs true {true_fx}", estimate.fx);
    assert_eq!(run.intrinsics.map(|c| c.fx), Some(estimate.fx), "the later frames use it");
    // The path driven with the default FoV keeps that FoV's wide scale uncertainty once the
    // estimate replaces it (measured here: 100 % of frames inside 3 sigma; on 45 s of route 06
    // from its start, 100 %, and 63 % when the new focal length's narrow uncertainty was applied
    // to the whole path).
    let c = position_consistency(&truth, &run.camera_poses, &run.camera_position_covariances).unwrap();
    assert!(c.within_3_sigma >= 0.9, "{:.2} of frames inside 3 sigma", c.within_3_sigma);

    let mut params = NodeParams::default();
    params.set("camera.self_calibration_frames", ParamValue::Integer(STRAIGHT_FRAMES as i64), "test").unwrap();
    let mut core = node_core(params);
    let mut sources = Vec::new();
    for k in 0..seq.len() {
        let view = seq.render(k);
        let stamp = Time::from_secs_f64(10.0 + seq.stamps[k]);
        core.on_image(&mono8_image(Header { stamp, frame_id: "camera".into() }, view.image));
        sources.push(diagnostic(&core, "intrinsics_source"));
        if k == STRAIGHT_FRAMES + 1 {
            let summary = diagnostic(&core, "intrinsics_estimate");
            assert!(summary.contains("refining on turns"), "{summary}");
        }
    }
    let switched = sources.iter().position(|s| s == "self-calibrated").expect("the node must switch on the turn");
    assert!(switched > STRAIGHT_FRAMES, "switched at frame {switched}");
    assert_eq!(sources.last().unwrap(), "self-calibrated");
    let summary = diagnostic(&core, "intrinsics_estimate");
    let fx: f64 = summary.split_whitespace().nth(1).unwrap().parse().unwrap();
    assert!((fx / true_fx - 1.0).abs() < 0.08, "{summary} vs true fx {true_fx}");
}
