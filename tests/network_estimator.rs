//! The shipped network weights give real metric odometry on held-out synthetic drives (seeds,
//! cameras and routes the trainer never used: training seeds start at 10 000) by the network's
//! own steps (`--estimator network-only`), at the time scales it was trained on, with the
//! uncertainty it reports; and the default window stands still where the car does and moves
//! where it creeps.

use openvo::core::clock::ClockPolicy;
use openvo::core::estimator::MotionEstimator;
use openvo::core::frame::Frame;
use openvo::core::geometry::Pose3;
use openvo::core::pipeline::Pipeline;
use openvo::estimators::EstimatorChoice;
use openvo::eval::metrics::{evaluate, EvalOptions, EvalReport};
use openvo::eval::trajectory::Trajectory;
use openvo::synth::trajectory::VehicleModel;
use openvo::synth::{RouteSource, Sequence, SynthConfig};

mod common;

use common::synth_frames as frames;

fn network_only() -> EstimatorChoice {
    EstimatorChoice::from_names("network-only", "").unwrap()
}

/// `choice` over the drive through the pipeline (`keyframe_interval_s` `None`: the estimator's
/// own): its report against the truth.
fn drive(seq: &Sequence, choice: &EstimatorChoice, keyframe_interval_s: Option<f64>) -> EvalReport {
    let base_from_camera: Pose3 = seq.config.mount.base_from_camera();
    let mut pipeline =
        Pipeline::new(choice.build(&base_from_camera).unwrap(), base_from_camera, ClockPolicy::default());
    if let Some(seconds) = keyframe_interval_s {
        pipeline.set_keyframe_interval(seconds);
    }
    let mut poses = Vec::new();
    for frame in frames(seq) {
        let out = pipeline.process(frame).unwrap();
        assert!(out.odom_from_base.translation.vector.iter().all(|v| v.is_finite()));
        assert!(out.pose_covariance.iter().all(|v| v.is_finite()));
        poses.push(base_from_camera.inverse() * out.odom_from_base * pipeline.base_from_camera());
    }
    let gt = Trajectory { poses: seq.relative_poses(), stamps: None };
    evaluate(&gt, &Trajectory { poses, stamps: None }, EvalOptions::default()).unwrap()
}

#[test]
fn shipped_weights_track_a_held_out_drive() {
    let mut config = SynthConfig::default_with_seed(103);
    config.frames = 60;
    config.hfov_deg = 70.0;
    let seq = Sequence::new(config).unwrap();
    let report = drive(&seq, &network_only(), None);
    eprintln!(
        "network's own steps, held-out seed 103: path {:.1} m, ATE {:.2} m, s_err {:.3}",
        report.path_length_m, report.ate_m, report.s_err
    );
    assert!(report.path_length_m > 20.0, "the drive must move");
    // Measured: ATE 3.56 m on 42.7 m, s_err 0.121: the network alone is metric but its steps
    // run 10-30 % short here (the window holds them to the road: 0.09 m). Untrained weights
    // drift by about the path length.
    assert!(report.s_err < 0.25, "scale error {:.3}", report.s_err);
    assert!(report.ate_m < 0.15 * report.path_length_m, "ATE {:.2} m on {:.1} m", report.ate_m, report.path_length_m);
}

#[test]
fn keyframes_keep_the_networks_steps_metric_at_20_hz() {
    let mut config = SynthConfig::default_with_seed(103);
    config.fps = 20.0;
    config.frames = 100;
    let seq = Sequence::new(config).unwrap();
    // Keyframes 0.2 s apart (the estimator's own) against consecutive frames 0.05 s apart.
    let keyframes = drive(&seq, &network_only(), None);
    let every_frame = drive(&seq, &network_only(), Some(0.0));
    eprintln!(
        "20 Hz, {:.1} m: consecutive frames ATE {:.2} m s_err {:.3}; 0.2 s keyframes ATE {:.2} m s_err {:.3}",
        keyframes.path_length_m, every_frame.ate_m, every_frame.s_err, keyframes.ate_m, keyframes.s_err
    );
    assert!(keyframes.path_length_m > 20.0, "the drive must move");
    assert!(keyframes.ate_m < 0.6 * every_frame.ate_m, "keyframes must help the network's steps at 20 Hz");
    assert!(keyframes.ate_m < 0.1 * keyframes.path_length_m, "ATE {:.2} m", keyframes.ate_m);
}

/// Held-out drive 104, `frames` long, its frames and the network's own steps for its mount.
fn held_out_104(frames_long: usize) -> (Sequence, openvo::core::estimator::BoxedEstimator, Vec<Frame>) {
    let mut config = SynthConfig::default_with_seed(104);
    config.frames = frames_long;
    let seq = Sequence::new(config).unwrap();
    let estimator = network_only().build(&seq.config.mount.base_from_camera()).unwrap();
    let f = frames(&seq);
    (seq, estimator, f)
}

#[test]
fn steps_are_metric_at_two_time_scales_with_growing_covariance() {
    let (seq, mut estimator, f) = held_out_104(8);
    let near = estimator.estimate(&f[0], &f[1], seq.stamps[1] - seq.stamps[0]).unwrap();
    estimator.reset();
    let far = estimator.estimate(&f[0], &f[3], seq.stamps[3] - seq.stamps[0]).unwrap();
    for step in [&near, &far] {
        assert!(step.covariance.iter().all(|v| v.is_finite()));
        assert!((0.0..=1.0).contains(&step.scale_confidence));
    }
    // Metric steps at both time scales (Δt from the stamps), from the network alone: measured
    // 0.915 m of 1.286 and 2.676 m of 3.768, both 29 % short, so that the far step is 2.92
    // times the near one where the truth says 2.93 (the time scales agree with each other).
    let truth = |j: usize| (seq.world_from_camera[0].inverse() * seq.world_from_camera[j]).translation.vector.norm();
    let (tn, tf) =
        (near.previous_from_current.translation.vector.norm(), far.previous_from_current.translation.vector.norm());
    eprintln!("steps {tn:.3} m (true {:.3}) and {tf:.3} m (true {:.3})", truth(1), truth(3));
    assert!((tn - truth(1)).abs() < 0.4 * truth(1), "near step {tn:.3} m, true {:.3} m", truth(1));
    assert!((tf - truth(3)).abs() < 0.4 * truth(3), "far step {tf:.3} m, true {:.3} m", truth(3));
    let (ratio, true_ratio) = (tf / tn, truth(3) / truth(1));
    assert!((ratio / true_ratio - 1.0).abs() < 0.1, "far over near {ratio:.2}, true {true_ratio:.2}");
    let trace = |c: &nalgebra::Matrix6<f64>| c[(0, 0)] + c[(1, 1)] + c[(2, 2)];
    assert!(trace(&far.covariance) > trace(&near.covariance));
}

/// The squared Mahalanobis distances of a step's translation and rotation errors against the
/// truth, under the covariance the step reports (translation first, then the rotation as
/// `R_true = R·exp(ω)`).
fn normalised_errors(step: &openvo::core::estimator::MotionStep, truth: &Pose3) -> (f64, f64) {
    let dt = step.previous_from_current.translation.vector - truth.translation.vector;
    let omega = (step.previous_from_current.rotation.inverse() * truth.rotation).scaled_axis();
    let block = |k: usize| -> nalgebra::Matrix3<f64> { step.covariance.fixed_view::<3, 3>(k, k).into_owned() };
    let d2 =
        |e: nalgebra::Vector3<f64>, c: nalgebra::Matrix3<f64>| (e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)];
    (d2(dt, block(0)), d2(omega, block(3)))
}

#[test]
fn the_networks_step_covariance_on_a_held_out_drive_is_neither_hopeless_nor_vacuous() {
    // Pairs 0.2 s apart along a held-out drive: each pair's true error against the covariance
    // the network reports (the variance head, the Fisher concentration). A calibrated 3-dof
    // Gaussian has a median squared distance of 2.37 (measured: 1.20 translation, 1.76
    // rotation). The network's own uncertainty, trained on synthetic drives, is about right on
    // one it never saw; the window gates it against the geometry because on real images it is
    // not (BENCHMARKS.md, step covariance).
    let (seq, mut estimator, f) = held_out_104(26);
    let (mut translation, mut rotation) = (Vec::new(), Vec::new());
    for k in (0..seq.len() - 2).step_by(2) {
        let step = estimator.estimate(&f[k], &f[k + 2], seq.stamps[k + 2] - seq.stamps[k]).unwrap();
        let truth = seq.world_from_camera[k].inverse() * seq.world_from_camera[k + 2];
        let (t, r) = normalised_errors(&step, &truth);
        translation.push(t);
        rotation.push(r);
    }
    let median = |v: &[f64]| {
        let mut s = v.to_vec();
        s.sort_by(f64::total_cmp);
        s[s.len() / 2]
    };
    eprintln!(
        "{} pairs: translation d² {:?} (median {:.3}), rotation d² {:?} (median {:.3})",
        translation.len(),
        translation.iter().map(|v| (v * 100.0).round() / 100.0).collect::<Vec<_>>(),
        median(&translation),
        rotation.iter().map(|v| (v * 100.0).round() / 100.0).collect::<Vec<_>>(),
        median(&rotation)
    );
    for (what, d2) in [("translation", &translation), ("rotation", &rotation)] {
        assert!(median(d2) < 30.0, "{what}: errors far beyond the reported covariance: {d2:?}");
        assert!(median(d2) > 0.115, "{what}: errors far inside the reported covariance: {d2:?}");
    }
}

#[test]
fn weights_from_a_missing_file_are_a_clear_error() {
    let mount = openvo::core::geometry::CameraMount::forward_at_height(1.65).base_from_camera();
    for estimator in ["window", "network-only"] {
        let choice = EstimatorChoice::from_names(estimator, "/nonexistent/model.bpk").unwrap();
        let err = choice.build(&mount).err().expect("an error");
        assert!(err.to_string().contains("/nonexistent/model"), "{estimator}: {err}");
    }
    let err = EstimatorChoice::from_names("network", "").expect_err("the per-pair estimator is gone");
    assert!(err.contains("window, geometric, network-only"), "{err}");
}

/// A drive on the vehicle model that starts at `speed` m/s, its top speed `speed` too; stops
/// always (`stop_probability` 1) or never.
fn slow_drive(speed: f64, stops: bool, frames: usize) -> Sequence {
    let mut config = SynthConfig::default_with_seed(108);
    config.frames = frames;
    config.route = RouteSource::Model(VehicleModel {
        max_speed: speed.max(1e-3),
        stop_probability: if stops { 1.0 } else { 0.0 },
        initial_speed: Some(speed),
        ..VehicleModel::default()
    });
    Sequence::new(config).unwrap()
}

#[test]
fn a_car_waiting_at_a_light_does_not_drift() {
    // Each frame with its own sensor noise (1.5 grey levels), the car not moving.
    let seq = slow_drive(0.0, true, 20);
    assert!(seq.relative_poses().last().unwrap().translation.vector.norm() < 1e-9);
    let report = drive(&seq, &EstimatorChoice::default(), None);
    eprintln!("standing 2 s: ATE {:.4} m", report.ate_m);
    assert!(report.ate_m < 0.005, "drifted {:.4} m while standing", report.ate_m);
}

#[test]
fn a_car_creeping_at_half_a_metre_a_second_is_not_taken_as_standing() {
    let seq = slow_drive(0.5, false, 40);
    let truth = seq.relative_poses().last().unwrap().translation.vector.norm();
    let report = drive(&seq, &EstimatorChoice::default(), None);
    eprintln!("creeping: path {:.2} m (truth {truth:.2} m), ATE {:.3} m", report.path_length_m, report.ate_m);
    assert!(truth > 0.8, "the drive must move: {truth:.2} m");
    assert!(report.ate_m < 0.3 * truth, "ATE {:.3} m on {truth:.2} m", report.ate_m);
}
