//! The keyframe window with the network's step of every pair as a factor: metric odometry on a
//! held-out synthetic drive (a seed the trainer never used: training seeds start at 10 000), the
//! network's factors passing their χ² gate where the network knows the scene, and a network
//! that does not know it (a camera looking backwards, shown pairs of a car that seems to
//! reverse) held off by the gate instead of dragging the window.

use openvo::core::clock::ClockPolicy;
use openvo::core::estimator::MotionEstimator;
use openvo::core::geometry::Pose3;
use openvo::core::pipeline::Pipeline;
use openvo::estimators::EstimatorChoice;
use openvo::eval::metrics::{evaluate, EvalOptions, EvalReport};
use openvo::eval::trajectory::Trajectory;
use openvo::synth::{Sequence, SynthConfig};

mod common;

use common::synth_frames as frames;

/// `choice` over the drive: its report against the truth and the estimator's last diagnostics.
fn run(seq: &Sequence, choice: &EstimatorChoice) -> (EvalReport, Vec<(String, String)>) {
    let base_from_camera: Pose3 = seq.config.mount.base_from_camera();
    let estimator = choice.build(&base_from_camera).unwrap();
    let mut pipeline = Pipeline::new(estimator, base_from_camera, ClockPolicy::default());
    let mut poses = Vec::new();
    for frame in frames(seq) {
        let out = pipeline.process(frame).unwrap();
        assert!(out.odom_from_base.translation.vector.iter().all(|v| v.is_finite()));
        poses.push(base_from_camera.inverse() * out.odom_from_base * base_from_camera);
    }
    let gt = Trajectory { poses: seq.relative_poses(), stamps: None };
    let report = evaluate(&gt, &Trajectory { poses, stamps: None }, EvalOptions::default()).unwrap();
    (report, pipeline.estimator().prior_diagnostics())
}

/// The counts `(within the gate, in the window)` of the diagnostics' `network_factors` line.
fn factor_counts(diagnostics: &[(String, String)]) -> (usize, usize) {
    let line = &diagnostics.iter().find(|(k, _)| k == "network_factors").expect("network_factors").1;
    let words: Vec<&str> = line.split_whitespace().collect();
    assert_eq!(words.get(1), Some(&"of"), "{line}");
    (words[0].parse().unwrap(), words[2].parse().unwrap())
}

#[test]
fn the_window_with_network_factors_tracks_a_held_out_drive() {
    // At 5 Hz every frame is a keyframe (the car moves more than half its camera height a
    // frame), so the network's step of every pair is a factor; at higher rates the frames
    // between keyframes are tracked, and their pairs' network steps are not factors.
    let mut config = SynthConfig::default_with_seed(103);
    config.fps = 5.0;
    config.frames = 30;
    config.hfov_deg = 70.0;
    let seq = Sequence::new(config).unwrap();
    let (report, diagnostics) = run(&seq, &EstimatorChoice::from_names("window", "").unwrap());
    eprintln!(
        "window, held-out seed 103: path {:.1} m, ATE {:.2} m, s_err {:.3}; {diagnostics:?}",
        report.path_length_m, report.ate_m, report.s_err
    );
    assert!(report.path_length_m > 20.0, "the drive must move");
    assert!(report.s_err < 0.03, "scale error {:.3}", report.s_err);
    assert!(report.ate_m < 0.02 * report.path_length_m, "ATE {:.2} m on {:.1} m", report.ate_m, report.path_length_m);
    // Measured: ATE 0.09 m on 42.0 m, s_err 0.006, all 8 network steps within the gate. The
    // network knows this world: most of its steps agree with the window's geometry.
    let (within, total) = factor_counts(&diagnostics);
    assert!(total >= 6 && within * 2 > total, "{within} of {total}");
    // A road in view: it holds the scale, and the diagnostics say so.
    let source = &diagnostics.iter().find(|(k, _)| k == "scale_source").expect("scale_source").1;
    assert_eq!(source, openvo::core::estimator::ScaleSource::Road.describe());
    // A synthetic road is a plane: its points' spread about it leaves the tilt known to well
    // under 0.2 deg (measured: about 0.05 deg; a real road's camber gives about 0.3).
    let tilt = &diagnostics.iter().find(|(k, _)| k == "road_tilt").expect("road_tilt").1;
    let degrees: f64 = tilt.split_whitespace().next().and_then(|w| w.parse().ok()).expect(tilt);
    assert!(degrees > 0.0 && degrees < 0.2, "{tilt}");
}

#[test]
fn a_network_that_does_not_know_the_view_is_held_off_by_the_gate() {
    // A camera looking backwards shown its pairs forwards in time: to the network, trained on
    // front cameras, the car seems to reverse. Its steps fail the gate, and the window keeps
    // the geometric estimator's accuracy.
    let mut config = SynthConfig::default_with_seed(104);
    config.fps = 5.0;
    config.frames = 20;
    config.mount.yaw = std::f64::consts::PI;
    let seq = Sequence::new(config).unwrap();
    let (window, diagnostics) = run(&seq, &EstimatorChoice::from_names("window", "").unwrap());
    let (geometric, _) = run(&seq, &EstimatorChoice::Geometric);
    eprintln!(
        "rear camera, seed 104: window ATE {:.2} m s_err {:.3}, geometric ATE {:.2} m s_err {:.3}; {diagnostics:?}",
        window.ate_m, window.s_err, geometric.ate_m, geometric.s_err
    );
    assert!(window.path_length_m > 10.0, "the drive must move");
    // Measured: none of the 6 in the window within the gate.
    let (within, total) = factor_counts(&diagnostics);
    assert!(total >= 6 && within * 2 < total, "{within} of {total}");
    assert!(window.ate_m < 1.5 * geometric.ate_m + 0.01 * window.path_length_m, "{window:?} vs {geometric:?}");
    assert!(window.s_err < geometric.s_err + 0.02, "{window:?} vs {geometric:?}");
}
