//! The shipped network weights give real metric odometry on held-out synthetic drives (seeds,
//! cameras and routes the trainer never used: training seeds start at 10 000), and the network
//! estimator reports its uncertainty.

use openvo::core::clock::ClockPolicy;
use openvo::core::estimator::MotionEstimator;
use openvo::core::frame::Frame;
use openvo::core::pipeline::{Pipeline, PoseOutput};
use openvo::estimators::network::{NetworkEstimator, NetworkPriors};
use openvo::estimators::windowed::{WindowedConfig, WindowedEstimator};
use openvo::eval::metrics::{evaluate, EvalOptions};
use openvo::eval::trajectory::Trajectory;
use openvo::synth::trajectory::VehicleModel;
use openvo::synth::{RouteSource, Sequence, SynthConfig};

mod common;

use common::synth_frames as frames;

#[test]
fn shipped_weights_track_a_held_out_drive() {
    let mut config = SynthConfig::default_with_seed(103);
    config.frames = 60;
    config.hfov_deg = 70.0;
    let seq = Sequence::new(config).unwrap();
    let base_from_camera = seq.config.mount.base_from_camera();
    let estimator = NetworkEstimator::shipped(NetworkPriors::for_mount(&base_from_camera)).unwrap();
    let mut pipeline = Pipeline::new(estimator, base_from_camera, ClockPolicy::default());
    let mut poses = Vec::new();
    for frame in frames(&seq) {
        let out = pipeline.process(frame).unwrap();
        assert!(out.odom_from_base.translation.vector.iter().all(|v| v.is_finite()));
        poses.push(base_from_camera.inverse() * out.odom_from_base * base_from_camera);
    }
    let gt = Trajectory { poses: seq.relative_poses(), stamps: None };
    let est = Trajectory { poses, stamps: None };
    let report = evaluate(&gt, &est, EvalOptions::default()).unwrap();
    eprintln!(
        "held-out seed 103: path {:.1} m, ATE {:.2} m, s_err {:.3}",
        report.path_length_m, report.ate_m, report.s_err
    );
    assert!(report.path_length_m > 20.0, "the drive must move");
    // Measured: ATE 0.04 m on 42.7 m (0.1 %), s_err 0.004; the bounds leave room for last-bit
    // differences between builds, not for a broken estimator (untrained weights drift by about
    // the path length, a wrong scale moves s_err by tenths).
    assert!(report.s_err < 0.02, "scale error {:.3}", report.s_err);
    assert!(report.ate_m < 0.01 * report.path_length_m, "ATE {:.2} m on {:.1} m", report.ate_m, report.path_length_m);
}

/// A drive run through the pipeline.
struct Drive {
    report: openvo::eval::metrics::EvalReport,
    outputs: Vec<PoseOutput>,
    pipeline: Pipeline<NetworkEstimator>,
}

/// Runs the network over a drive, the camera mounted as `priors` say
/// (`priors.base_from_camera`); `keyframe_interval_s` `None` keeps the network's own.
fn run_drive(seq: &Sequence, priors: NetworkPriors, keyframe_interval_s: Option<f64>) -> Drive {
    let base_from_camera = priors.base_from_camera;
    let estimator = NetworkEstimator::shipped(priors).unwrap();
    let mut pipeline = Pipeline::new(estimator, base_from_camera, ClockPolicy::default());
    if let Some(seconds) = keyframe_interval_s {
        pipeline.set_keyframe_interval(seconds);
    }
    let (mut poses, mut outputs) = (Vec::new(), Vec::new());
    for frame in frames(seq) {
        let out = pipeline.process(frame).unwrap();
        // The camera through the mount in use (turned where its yaw is measured).
        poses.push(base_from_camera.inverse() * out.odom_from_base * pipeline.base_from_camera());
        outputs.push(out);
    }
    let gt = Trajectory { poses: seq.relative_poses(), stamps: None };
    let report = evaluate(&gt, &Trajectory { poses, stamps: None }, EvalOptions::default()).unwrap();
    Drive { report, outputs, pipeline }
}

/// [`run_drive`]'s report and estimator.
fn drive(
    seq: &Sequence,
    priors: NetworkPriors,
    keyframe_interval_s: Option<f64>,
) -> (openvo::eval::metrics::EvalReport, NetworkEstimator) {
    let run = run_drive(seq, priors, keyframe_interval_s);
    (run.report, run.pipeline.into_estimator())
}

#[test]
fn keyframes_keep_a_20_hz_drive_metric() {
    let mut config = SynthConfig::default_with_seed(103);
    config.fps = 20.0;
    config.frames = 100;
    let seq = Sequence::new(config).unwrap();
    let priors = NetworkPriors::for_mount(&seq.config.mount.base_from_camera());
    // The network's own steps: keyframes 0.2 s apart (the pairs it measures best) against
    // consecutive frames 0.05 s apart.
    let own = NetworkPriors { measure_road_scale: false, ..priors.clone() };
    let (every_frame, _) = drive(&seq, own.clone(), Some(0.0));
    let (keyframes, _) = drive(&seq, own, None);
    // The default: each step measured on the road as well.
    let (default, _) = drive(&seq, priors, None);
    eprintln!(
        "20 Hz, {:.1} m, the network's own steps: consecutive frames ATE {:.2} m s_err {:.3}; 0.2 s keyframes ATE {:.2} m s_err {:.3}; with the road (default) ATE {:.2} m s_err {:.3}",
        keyframes.path_length_m, every_frame.ate_m, every_frame.s_err, keyframes.ate_m, keyframes.s_err, default.ate_m, default.s_err
    );
    assert!(keyframes.path_length_m > 20.0, "the drive must move");
    assert!(keyframes.ate_m < 0.6 * every_frame.ate_m, "keyframes must help the network's own steps at 20 Hz");
    assert!(keyframes.ate_m < 0.1 * keyframes.path_length_m, "ATE {:.2} m", keyframes.ate_m);
    // Measured with the road: ATE 0.02 m on 35.9 m, s_err 0.009.
    assert!(default.ate_m < 0.01 * default.path_length_m, "with the road: ATE {:.2} m", default.ate_m);
    assert!(default.s_err < 0.02, "with the road: s_err {:.3}", default.s_err);
}

#[test]
fn a_camera_pitched_more_than_configured_is_measured_from_the_road() {
    let mut config = SynthConfig::default_with_seed(104);
    config.frames = 60;
    let configured = config.mount.base_from_camera();
    config.mount.pitch += 2f64.to_radians();
    let seq = Sequence::new(config).unwrap();
    // The network is told the mount without the extra pitch.
    let priors = NetworkPriors::for_mount(&configured);
    let (report, estimator) = drive(&seq, priors, None);
    let road = estimator.road_estimate();
    eprintln!("{road}; ATE {:.2} m on {:.1} m, s_err {:.3}", report.ate_m, report.path_length_m, report.s_err);
    assert!(road.is_measured(), "{road}");
    assert!((road.pitch_offset_deg - 2.0).abs() < 0.6, "{road}");
    assert!(road.roll_offset_deg.abs() < 0.5, "{road}");
    assert!(road.confidence() > 0.3, "{road}");
    let diagnostics = estimator.prior_diagnostics();
    assert!(diagnostics.iter().any(|(k, v)| k == "depth_prior" && v.contains("measured")), "{diagnostics:?}");
    // The flow prior's confidence: most pixels explained on a clean synthetic drive.
    let flow: f64 = diagnostics.iter().find(|(k, _)| k == "flow_confidence").unwrap().1.parse().unwrap();
    assert!(flow > 0.7 && flow <= 1.0, "{diagnostics:?}");
}

/// At 2.5 Hz the road near the car moves metres and grows between two frames; the road tracker's
/// flow starts from the motion the network measured last, and still finds the pitch.
#[test]
fn the_road_pitch_is_measured_at_2_5_hz() {
    let mut config = SynthConfig::default_with_seed(101);
    config.fps = 2.5;
    config.frames = 60;
    config.hfov_deg = 60.0;
    let configured = config.mount.base_from_camera();
    config.mount.pitch += 2f64.to_radians();
    let seq = Sequence::new(config).unwrap();
    let (report, estimator) = drive(&seq, NetworkPriors::for_mount(&configured), None);
    let road = estimator.road_estimate();
    eprintln!("2.5 Hz: {road}; ATE {:.2} m on {:.1} m", report.ate_m, report.path_length_m);
    assert!(road.is_measured(), "{road}");
    assert!((road.pitch_offset_deg - 2.0).abs() < 0.4, "{road}");
    assert!(road.roll_offset_deg.abs() < 0.5, "{road}");
}

/// Held-out drive 104, `frames` long, its frames and the shipped estimator for its mount.
fn held_out_104(frames_long: usize) -> (Sequence, NetworkEstimator, Vec<Frame>) {
    let mut config = SynthConfig::default_with_seed(104);
    config.frames = frames_long;
    let seq = Sequence::new(config).unwrap();
    let estimator = NetworkEstimator::shipped(NetworkPriors::for_mount(&seq.config.mount.base_from_camera())).unwrap();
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
    // Metric steps of the right length at both time scales (Δt from the stamps): the road
    // measures each within a few millimetres here (measured: 1.29 m of 1.29, 3.77 m of 3.77).
    let truth = |j: usize| (seq.world_from_camera[0].inverse() * seq.world_from_camera[j]).translation.vector.norm();
    let (tn, tf) =
        (near.previous_from_current.translation.vector.norm(), far.previous_from_current.translation.vector.norm());
    eprintln!("steps {tn:.3} m (true {:.3}) and {tf:.3} m (true {:.3})", truth(1), truth(3));
    assert!((tn - truth(1)).abs() < 0.03 * truth(1), "near step {tn:.3} m, true {:.3} m", truth(1));
    assert!((tf - truth(3)).abs() < 0.03 * truth(3), "far step {tf:.3} m, true {:.3} m", truth(3));
    let trace = |c: &nalgebra::Matrix6<f64>| c[(0, 0)] + c[(1, 1)] + c[(2, 2)];
    assert!(trace(&far.covariance) > trace(&near.covariance));
}

/// The squared Mahalanobis distances of a step's translation and rotation errors against the
/// truth, under the covariance the step reports (translation first, then the rotation as
/// `R_true = R·exp(ω)`).
fn normalised_errors(step: &openvo::core::estimator::MotionStep, truth: &openvo::core::geometry::Pose3) -> (f64, f64) {
    let dt = step.previous_from_current.translation.vector - truth.translation.vector;
    let omega = (step.previous_from_current.rotation.inverse() * truth.rotation).scaled_axis();
    let block = |k: usize| -> nalgebra::Matrix3<f64> { step.covariance.fixed_view::<3, 3>(k, k).into_owned() };
    let d2 =
        |e: nalgebra::Vector3<f64>, c: nalgebra::Matrix3<f64>| (e.transpose() * c.try_inverse().unwrap() * e)[(0, 0)];
    (d2(dt, block(0)), d2(omega, block(3)))
}

#[test]
fn the_reported_step_covariance_covers_the_true_error_without_swallowing_it() {
    // Pairs 0.2 s apart (the keyframe interval) along a held-out drive, the estimator run as the
    // pipeline runs it: each pair's true error against the covariance it reports. A calibrated
    // 3-dof Gaussian has 97.1 % of squared distances below 9 (3σ per axis) and a median of 2.37;
    // the check is that the reported uncertainty covers the error (no pair beyond the 99.9 %
    // quantile, 16.3) yet is not so wide that the errors vanish in it (median above the 1 %
    // quantile, 0.115).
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
        assert!(d2.iter().all(|v| *v < 16.27), "{what}: an error beyond its reported covariance: {d2:?}");
        assert!(median(d2) > 0.115, "{what}: errors far inside the reported covariance: {d2:?}");
    }
}

#[test]
fn weights_from_a_missing_file_are_a_clear_error() {
    let err = NetworkEstimator::from_file(
        std::path::Path::new("/nonexistent/model.bpk"),
        NetworkPriors::for_mount(&openvo::core::geometry::CameraMount::forward_at_height(1.65).base_from_camera()),
    )
    .err()
    .expect("an error");
    assert!(err.to_string().contains("/nonexistent/model"), "{err}");
}

#[test]
fn a_standing_camera_gives_a_zero_step_with_the_road_measurement_on() {
    let mut config = SynthConfig::default_with_seed(106);
    config.frames = 2;
    let seq = Sequence::new(config).unwrap();
    let priors = NetworkPriors::for_mount(&seq.config.mount.base_from_camera());
    assert!(priors.measure_road_scale, "on by default");
    let mut estimator = NetworkEstimator::shipped(priors).unwrap();
    let frame = frames(&seq).remove(0);
    let later = Frame { stamp_ns: frame.stamp_ns + 200_000_000, ..frame.clone() };
    let step = estimator.estimate(&frame, &later, 0.2).unwrap();
    assert_eq!(step.previous_from_current.translation.vector.norm(), 0.0, "standing still");
    assert!(step.covariance.iter().all(|v| v.is_finite()), "{:?}", step.covariance);
    let diagnostics = estimator.prior_diagnostics();
    let length = diagnostics.iter().find(|(k, _)| k == "step_length").expect("step_length");
    assert!(length.1.contains("standing still"), "{diagnostics:?}");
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
    let priors = NetworkPriors::for_mount(&seq.config.mount.base_from_camera());
    let (report, _) = drive(&seq, priors, None);
    eprintln!("standing 2 s: ATE {:.4} m", report.ate_m);
    // Without the standing test the network's steps there add up to decimetres.
    assert!(report.ate_m < 0.005, "drifted {:.4} m while standing", report.ate_m);
}

#[test]
fn a_car_creeping_at_half_a_metre_a_second_is_not_taken_as_standing() {
    let seq = slow_drive(0.5, false, 40);
    let truth = seq.relative_poses().last().unwrap().translation.vector.norm();
    let priors = NetworkPriors::for_mount(&seq.config.mount.base_from_camera());
    let (report, _) = drive(&seq, priors, None);
    eprintln!("creeping: path {:.2} m (truth {truth:.2} m), ATE {:.3} m", report.path_length_m, report.ate_m);
    assert!(truth > 0.8, "the drive must move: {truth:.2} m");
    assert!(report.ate_m < 0.3 * truth, "ATE {:.3} m on {truth:.2} m", report.ate_m);
}

#[test]
fn large_turns_between_distant_frames_are_refined_on_the_flow() {
    // Held-out seed 101 at 2.5 Hz, 60° FoV: the car turns 4–5° between frames, where the network
    // is unsure of its rotation (and 0.3–1.2° off on these pairs).
    let mut config = SynthConfig::default_with_seed(101);
    config.frames = 66;
    config.fps = 2.5;
    config.hfov_deg = 60.0;
    let seq = Sequence::new(config).unwrap();
    let images = frames(&seq);
    let priors = NetworkPriors::for_mount(&seq.config.mount.base_from_camera());
    assert!(priors.refine_rotation, "on by default");
    let mut refined = NetworkEstimator::shipped(priors.clone()).unwrap();
    let mut own = NetworkEstimator::shipped(NetworkPriors { refine_rotation: false, ..priors }).unwrap();
    let (mut refined_error, mut own_error) = (0.0, 0.0);
    let pairs = [52, 58, 60, 63];
    for k in pairs {
        let truth = (seq.world_from_camera[k].inverse() * seq.world_from_camera[k + 1]).rotation;
        assert!(truth.angle().to_degrees() > 3.0, "pair {k} turns");
        let error = |estimator: &mut NetworkEstimator| {
            let step = estimator.estimate(&images[k], &images[k + 1], 0.4).unwrap();
            (step.previous_from_current.rotation.inverse() * truth).angle().to_degrees()
        };
        let (r, o) = (error(&mut refined), error(&mut own));
        let diagnostics = refined.prior_diagnostics();
        let rotation = &diagnostics.iter().find(|(k, _)| k == "step_rotation").expect("rotation diagnostics").1;
        eprintln!("pair {k}: refined {r:.3} deg off, the network's own {o:.3} deg; {rotation}");
        assert!(rotation.starts_with("refined on the flow"), "pair {k}: {rotation}");
        refined_error += r / pairs.len() as f64;
        own_error += o / pairs.len() as f64;
    }
    assert!(refined_error < 0.6 * own_error, "mean rotation error {refined_error:.3} deg refined, {own_error:.3} own");
}

#[test]
fn a_rolled_camera_is_seen_level() {
    // Held-out seed 121 (the conditions bench's route) seen by a level camera and by one rolled
    // 3° (beyond the training mounts' ±2°) at the same place; the mounts given, so that the
    // estimators know the same road. Levelled, the rolled camera's steps are the level camera's.
    let sequence = |roll_deg: f64| {
        let mut config = SynthConfig::default_with_seed(121);
        config.frames = 40;
        config.hfov_deg = 80.0;
        config.mount.roll = roll_deg.to_radians();
        Sequence::new(config).unwrap()
    };
    let (level_seq, rolled_seq) = (sequence(0.0), sequence(3.0));
    let (level_images, rolled_images) = (frames(&level_seq), frames(&rolled_seq));
    let priors = |seq: &Sequence| NetworkPriors {
        track_road_normal: false,
        measure_road_scale: false,
        refine_rotation: false,
        ..NetworkPriors::for_mount(&seq.config.mount.base_from_camera())
    };
    assert!(priors(&rolled_seq).level_view, "on by default");
    let mut level_camera = NetworkEstimator::shipped(priors(&level_seq)).unwrap();
    let mut levelled = NetworkEstimator::shipped(priors(&rolled_seq)).unwrap();
    let mut rolled = NetworkEstimator::shipped(NetworkPriors { level_view: false, ..priors(&rolled_seq) }).unwrap();
    // The rolled camera's frame in the level one's: the same at every frame.
    let level_from_rolled = level_seq.world_from_camera[0].inverse() * rolled_seq.world_from_camera[0];
    assert!(level_from_rolled.translation.vector.norm() < 1e-9, "the same camera centre");
    // Mean over the pairs: (rotation error against the truth, rotation and travel direction
    // against the level camera's step), degrees.
    let (mut levelled_error, mut rolled_error) = ([0.0; 3], [0.0; 3]);
    let pairs: Vec<usize> = (0..level_seq.len() - 2).step_by(2).collect();
    for &k in &pairs {
        let truth = level_seq.world_from_camera[k].inverse() * level_seq.world_from_camera[k + 2];
        let reference =
            level_camera.estimate(&level_images[k], &level_images[k + 2], 0.2).unwrap().previous_from_current;
        let errors = |estimator: &mut NetworkEstimator| {
            let step = estimator.estimate(&rolled_images[k], &rolled_images[k + 2], 0.2).unwrap();
            let step = level_from_rolled * step.previous_from_current * level_from_rolled.inverse();
            let n = pairs.len() as f64;
            [
                (step.rotation.inverse() * truth.rotation).angle().to_degrees() / n,
                (step.rotation.inverse() * reference.rotation).angle().to_degrees() / n,
                step.translation.vector.angle(&reference.translation.vector).to_degrees() / n,
            ]
        };
        for (total, e) in [(&mut levelled_error, errors(&mut levelled)), (&mut rolled_error, errors(&mut rolled))] {
            total.iter_mut().zip(e).for_each(|(t, e)| *t += e);
        }
    }
    let diagnostics = levelled.prior_diagnostics();
    let view = &diagnostics.iter().find(|(k, _)| k == "network_view").expect("view diagnostics").1;
    eprintln!(
        "camera rolled 3 deg, {} pairs 0.2 s apart, deg: rotation off the truth levelled {:.3}, as rolled {:.3}; \
         against the level camera's steps: rotation {:.3} / {:.3}, direction of travel {:.3} / {:.3}; {view}",
        pairs.len(),
        levelled_error[0],
        rolled_error[0],
        levelled_error[1],
        rolled_error[1],
        levelled_error[2],
        rolled_error[2]
    );
    assert!(view.starts_with("turned level with the road by 3.00 deg"), "{view}");
    assert!(
        levelled_error[0] < 0.8 * rolled_error[0],
        "rotation error levelled {levelled_error:?}, rolled {rolled_error:?}"
    );
    assert!(levelled_error[1] < 0.5 * rolled_error[1], "rotation levelled {levelled_error:?}, rolled {rolled_error:?}");
    // The network's direction of travel differs by 0.5–1° between pairs whose flow differs by its
    // noise alone (the two cameras' images are rendered apart); the road measures it again.
    assert!(
        levelled_error[2] < 0.8 * rolled_error[2],
        "direction levelled {levelled_error:?}, rolled {rolled_error:?}"
    );
}

#[test]
fn a_car_reversing_is_measured_backwards() {
    // A recorded route: a car backing up at 2 m/s through a gentle curve (held-out world 131).
    // The network was trained on cars driving forward and takes it for one driving forward.
    let (mut poses, mut stamps) = (Vec::new(), Vec::new());
    let (mut x, mut z, mut heading) = (0.0f64, 0.0f64, 0.0f64);
    for k in 0..40 {
        let speed = -2.0f64.min(0.5 * (k + 1) as f64);
        heading += speed * -0.04 * 0.1;
        x += speed * 0.1 * heading.sin();
        z += speed * 0.1 * heading.cos();
        let rotation = nalgebra::UnitQuaternion::from_axis_angle(&nalgebra::Vector3::y_axis(), heading);
        poses.push(openvo::core::geometry::Pose3::from_parts(nalgebra::Translation3::new(x, 0.0, z), rotation));
        stamps.push(0.1 * k as f64);
    }
    let mut config = SynthConfig::default_with_seed(131);
    config.frames = poses.len();
    config.hfov_deg = 70.0;
    config.route = RouteSource::Recorded { poses, stamps };
    let seq = Sequence::new(config).unwrap();
    let priors = NetworkPriors::for_mount(&seq.config.mount.base_from_camera());
    let (report, estimator) = drive(&seq, priors, None);
    let truth = seq.relative_poses().last().unwrap().translation.vector;
    let pair = diagnostic(&estimator, "network_pair");
    eprintln!(
        "reversing: path {:.2} m (the camera {:.2} m back), ATE {:.3} m, s_err {:.3}; {pair}",
        report.path_length_m, -truth.z, report.ate_m, report.s_err
    );
    assert!(truth.z < -6.0, "the car must back up: {truth:?}");
    assert!(pair.starts_with("backwards in time"), "{pair}");
    // Without the check the network drove 5-8 times the distance forward (ATE of tens of metres).
    assert!(report.ate_m < 0.1 * report.path_length_m, "ATE {:.3} m on {:.2} m", report.ate_m, report.path_length_m);
}

/// Held-out world 133 at 5 Hz, 80° FoV: `frames` frames seen by a camera yawed `yaw` (radians,
/// left positive) on its mount.
fn held_out_drive_yawed(frames: usize, yaw: f64) -> Sequence {
    let mut config = SynthConfig::default_with_seed(133);
    config.frames = frames;
    config.fps = 5.0;
    config.hfov_deg = 80.0;
    config.mount.yaw = yaw;
    Sequence::new(config).unwrap()
}

/// The estimator's diagnostics value under `key`.
fn diagnostic(estimator: &NetworkEstimator, key: &str) -> String {
    estimator.prior_diagnostics().into_iter().find(|(k, _)| k == key).expect(key).1
}

#[test]
fn a_camera_looking_backwards_is_shown_its_pairs_backwards_in_time() {
    // A held-out drive at 5 Hz seen by a camera looking backwards: to the network, trained on
    // front cameras, each pair looks like a car reversing.
    let seq = held_out_drive_yawed(50, std::f64::consts::PI);
    let priors = NetworkPriors::for_mount(&seq.config.mount.base_from_camera());
    assert!(priors.looks_backwards, "a mount turned 180° looks backwards");
    let front = openvo::core::geometry::CameraMount::forward_at_height(1.65).base_from_camera();
    assert!(!NetworkPriors::for_mount(&front).looks_backwards);
    let (report, estimator) = drive(&seq, priors.clone(), None);
    let (in_time_order, _) = drive(&seq, NetworkPriors { looks_backwards: false, ..priors }, None);
    let pair = diagnostic(&estimator, "network_pair");
    eprintln!(
        "camera looking backwards: path {:.1} m, shown backwards in time: ATE {:.2} m, s_err {:.3}; \
         in time order: ATE {:.2} m ({pair})",
        report.path_length_m, report.ate_m, report.s_err, in_time_order.ate_m
    );
    assert!(pair.starts_with("backwards in time: the camera looks backwards"), "{pair}");
    assert!(report.ate_m < 0.03 * report.path_length_m, "ATE {:.2} m on {:.1} m", report.ate_m, report.path_length_m);
    assert!(report.ate_m < 0.5 * in_time_order.ate_m, "{:.2} m against {:.2} m", report.ate_m, in_time_order.ate_m);
}

#[test]
fn a_camera_yawed_on_its_mount_is_shown_a_view_facing_the_vehicles_axis() {
    // A held-out drive at 5 Hz seen by a camera yawed 15° to the left: the network, trained on
    // cameras looking along the vehicle's axis, is shown the view turned by the yaw.
    let seq = held_out_drive_yawed(50, 15f64.to_radians());
    let priors = NetworkPriors::for_mount(&seq.config.mount.base_from_camera());
    assert!((priors.mount_yaw_deg - 15.0).abs() < 1e-6, "{}", priors.mount_yaw_deg);
    assert!(!priors.looks_sideways() && !priors.looks_backwards);
    let (turned, estimator) = drive(&seq, priors.clone(), None);
    let (unturned, _) = drive(&seq, NetworkPriors { mount_yaw_deg: 0.0, measure_mount_yaw: false, ..priors }, None);
    let view = diagnostic(&estimator, "network_view");
    assert!(view.starts_with("turned level with the road and -15.0 deg to face the vehicle's axis"), "{view}");
    eprintln!(
        "camera yawed 15°: path {:.1} m, view turned: ATE {:.2} m, s_err {:.3}; as mounted: ATE {:.2} m",
        turned.path_length_m, turned.ate_m, turned.s_err, unturned.ate_m
    );
    assert!(turned.ate_m < 0.03 * turned.path_length_m, "ATE {:.2} m on {:.1} m", turned.ate_m, turned.path_length_m);
    assert!(turned.ate_m < 0.5 * unturned.ate_m, "{:.2} m against {:.2} m", turned.ate_m, unturned.ate_m);
}

#[test]
fn a_camera_yawed_without_saying_so_has_its_yaw_measured_from_the_direction_of_travel() {
    // A held-out drive at 5 Hz seen by a camera yawed 6° to the left, declared along the axis:
    // the straight steps' direction of travel says the yaw, and the view is turned by it.
    let seq = held_out_drive_yawed(60, 6f64.to_radians());
    let declared_mount = openvo::core::geometry::CameraMount { yaw: 0.0, ..seq.config.mount }.base_from_camera();
    let undeclared = NetworkPriors::for_mount(&declared_mount);
    assert!(undeclared.measure_mount_yaw, "on by default");
    let measured = run_drive(&seq, undeclared.clone(), None);
    let fixed = run_drive(&seq, NetworkPriors { measure_mount_yaw: false, ..undeclared }, None);
    let yaw = diagnostic(measured.pipeline.estimator(), "camera_yaw");
    // The vehicle's sideways speed over its forward speed in the published base motion, over
    // the last second.
    let sideways = |run: &Drive| {
        let last = &run.outputs[run.outputs.len() - 5..];
        last.iter().map(|o| o.twist.linear.y).sum::<f64>() / last.iter().map(|o| o.twist.linear.x).sum::<f64>()
    };
    eprintln!(
        "camera yawed 6°, declared 0°: path {:.1} m, yaw measured: ATE {:.2} m, base sideways/forward {:.3}; \
         as declared: ATE {:.2} m, {:.3} ({yaw})",
        measured.report.path_length_m,
        measured.report.ate_m,
        sideways(&measured),
        fixed.report.ate_m,
        sideways(&fixed)
    );
    let value: f64 = yaw.split(' ').next().unwrap().parse().unwrap();
    assert!(yaw.contains("measured from the direction of travel") && (value - 6.0).abs() < 0.5, "{yaw}");
    let view = diagnostic(measured.pipeline.estimator(), "network_view");
    assert!(view.starts_with(&format!("turned level with the road and {:.1} deg", -value)), "{view}");
    assert_eq!(diagnostic(fixed.pipeline.estimator(), "camera_yaw"), "0.0 deg as declared (not measured)");
    assert!(
        measured.report.ate_m < 0.7 * fixed.report.ate_m,
        "{:.2} m against {:.2} m",
        measured.report.ate_m,
        fixed.report.ate_m
    );
    // The published base moves along its own axis: the steps are turned into base motion with
    // the mount turned by the measured yaw (as declared, the camera's 6° show as sideways speed).
    assert!((measured.pipeline.mount_yaw_correction_deg() - value).abs() < 0.006);
    assert_eq!(fixed.pipeline.mount_yaw_correction_deg(), 0.0);
    assert!(sideways(&measured).abs() < 0.03, "{:.3}", sideways(&measured));
    assert!(sideways(&fixed).abs() > 0.07, "{:.3}", sideways(&fixed));
}

#[test]
fn a_camera_looking_sideways_is_measured_by_the_geometric_estimator() {
    let mut config = SynthConfig::default_with_seed(133);
    config.frames = 4;
    config.mount.yaw = -std::f64::consts::FRAC_PI_2;
    let seq = Sequence::new(config).unwrap();
    let base_from_camera = seq.config.mount.base_from_camera();
    let priors = NetworkPriors::for_mount(&base_from_camera);
    assert!((priors.mount_yaw_deg + 90.0).abs() < 1e-6, "{}", priors.mount_yaw_deg);
    assert!(priors.looks_sideways());
    let mut network = NetworkEstimator::shipped(priors).unwrap();
    let mut geometric = WindowedEstimator::new(WindowedConfig::for_mount(&base_from_camera));
    let frames = frames(&seq);
    for pair in frames.windows(2) {
        let dt = (pair[1].stamp_ns - pair[0].stamp_ns) as f64 * 1e-9;
        let (a, b) =
            (network.estimate(&pair[0], &pair[1], dt).unwrap(), geometric.estimate(&pair[0], &pair[1], dt).unwrap());
        assert_eq!(a.previous_from_current, b.previous_from_current);
        assert_eq!(a.covariance, b.covariance);
    }
    assert!(network.name().contains("geometric"), "{}", network.name());
    let diagnostics = network.prior_diagnostics();
    let note = &diagnostics.iter().find(|(k, _)| k == "network").expect("the network's note").1;
    assert!(note.starts_with("not used: the camera looks 90 deg to the side"), "{note}");
    // Mounted along the axis again (a TF lookup after start), the network measures again.
    network.set_mount(&openvo::core::geometry::CameraMount::forward_at_height(1.65).base_from_camera());
    assert_eq!(network.name(), "openvo-network");
}
