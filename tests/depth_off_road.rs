//! Off the road: a hand-held camera walked around a real kitchen (`../shared/data/7scenes/`,
//! read from there only), which has no ground at a known height. With the folder's depth images
//! (`--use-depth`) the window measures its scale on them and gives metric odometry; without them
//! it runs on an assumed walking speed, says the scale is not observed, and its covariance covers
//! the guess.

mod common;

use std::path::{Path, PathBuf};

use openvo::core::platform::Platform;
use openvo::estimators::EstimatorChoice;
use openvo::eval::consistency::position_consistency;
use openvo::eval::{evaluate, read_trajectory, EvalOptions, Trajectory};
use openvo::runner::{run_folder, CameraPriors, RunOptions, RunResult};

fn kitchen() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/7scenes/redkitchen_f0000-0598_15hz");
    dir.is_dir().then_some(dir)
}

fn run(dir: &Path, use_depth: bool) -> RunResult {
    run_with(dir, "geometric", use_depth)
}

fn run_with(dir: &Path, estimator: &str, use_depth: bool) -> RunResult {
    let options = RunOptions {
        estimator: EstimatorChoice::from_names(estimator, "").unwrap(),
        camera: CameraPriors { calib: Some(dir.join("calib.txt").display().to_string()), ..CameraPriors::default() },
        platform: Platform::Handheld,
        use_depth,
        ..RunOptions::default()
    };
    run_folder(dir, &options).unwrap()
}

#[test]
fn depth_images_give_a_hand_held_camera_its_metric_scale() {
    let Some(dir) = kitchen() else {
        return common::skip("../shared/data/7scenes is absent (real indoor sequence, shared data only)");
    };
    let result = run(&dir, true);
    assert!(result.degraded.is_empty(), "{:?}", &result.degraded[..result.degraded.len().min(5)]);
    let gt = read_trajectory(dir.join("poses.txt").to_str().unwrap(), None).unwrap();
    let poses = Trajectory { poses: result.camera_poses.clone(), stamps: None };
    let report = evaluate(&gt, &poses, EvalOptions::default()).unwrap();
    eprintln!("7-Scenes kitchen with depth: ATE {:.3} m over {:.2} m", report.ate_m, report.path_length_m);
    // BENCHMARKS.md: 0.08 m over 4.7 m (first-frame alignment, metric).
    assert!(report.path_length_m > 4.0);
    assert!(report.ate_m < 0.15, "ATE {:.3} m", report.ate_m);
}

#[test]
fn without_depth_a_hand_held_cameras_scale_is_reported_unobserved() {
    let Some(dir) = kitchen() else {
        return common::skip("../shared/data/7scenes is absent (real indoor sequence, shared data only)");
    };
    // Nothing in a kitchen measures the scale: the window runs on an assumed walking speed, says
    // the scale is not observed, and its covariance carries a scale error as large as the scale.
    let result = run(&dir, false);
    let frames = result.camera_poses.len();
    assert!(
        result.degraded.len() * 20 <= frames,
        "{} of {frames} frames held: {:?}",
        result.degraded.len(),
        &result.degraded[..result.degraded.len().min(3)]
    );
    let source = result.priors.iter().find(|(name, _)| name == "scale_source").map(|(_, v)| v.as_str());
    assert!(source.is_some_and(|s| s.contains("not observed")), "scale source {source:?}");
    assert!(result.outputs.iter().skip(1).all(|o| o.scale_confidence == 0.0), "a scale confidence above zero");
    let gt = read_trajectory(dir.join("poses.txt").to_str().unwrap(), None).unwrap();
    let poses = Trajectory { poses: result.camera_poses.clone(), stamps: None };
    let report = evaluate(&gt, &poses, EvalOptions::default()).unwrap();
    let aligned = report.aligned.unwrap();
    eprintln!("7-Scenes kitchen without depth: Sim(3) ATE {:.3} m (scale {:.3})", aligned.sim3_m, aligned.sim3_scale);
    // BENCHMARKS.md: Sim(3) 0.12 m over 4.7 m; its shape is right, its length a guess.
    assert!(aligned.sim3_m < 0.2, "Sim(3) ATE {:.3} m", aligned.sim3_m);
    let consistency =
        position_consistency(&gt.poses, &result.camera_poses, &result.camera_position_covariances).unwrap();
    eprintln!("{:.1} % inside 3 sigma, median NEES {:.2}", 100.0 * consistency.within_3_sigma, consistency.median_nees);
    // BENCHMARKS.md: 97 % inside 3σ.
    assert!(consistency.within_3_sigma >= 0.9, "{:.1} % inside 3 sigma", 100.0 * consistency.within_3_sigma);
}

#[test]
fn a_window_whose_scale_is_unobserved_does_not_run_the_network() {
    let Some(dir) = kitchen() else {
        return common::skip("../shared/data/7scenes is absent (real indoor sequence, shared data only)");
    };
    // Its lengths assumed, the window takes no metric step: the network (shipped weights) is not
    // run past the first pair, and the diagnostics say why.
    let result = run_with(&dir, "window", false);
    let factors = result.priors.iter().find(|(name, _)| name == "network_factors").map(|(_, v)| v.as_str());
    assert!(factors.is_some_and(|f| f.contains("not used") && f.contains("unobserved")), "network_factors {factors:?}");
}

#[test]
fn use_depth_on_a_folder_without_depth_says_so() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("image_0")).unwrap();
    for k in 0..2 {
        image::GrayImage::from_fn(64, 48, |x, y| image::Luma([((x * 7 + y * 3 + k) % 255) as u8]))
            .save(dir.path().join(format!("image_0/{k:06}.png")))
            .unwrap();
    }
    std::fs::write(dir.path().join("times.txt"), "0.0\n0.1\n").unwrap();
    let options = RunOptions {
        estimator: EstimatorChoice::from_names("geometric", "").unwrap(),
        use_depth: true,
        ..RunOptions::default()
    };
    let error = run_folder(dir.path(), &options).unwrap_err().to_string();
    assert!(error.contains("no depth/ folder"), "{error}");
}
