//! The network estimator on the real KITTI 06 clip (`../shared/data/kitti/06_f0000-0050`, read
//! from there only) with no intrinsics given (the 80° default FoV; the clip does not turn, so
//! the focal length cannot be self-calibrated): each step's length measured on the road must
//! give metric odometry, and better than the network's own lengths on these frames.

mod common;

use std::path::PathBuf;

use openvo::estimators::EstimatorChoice;
use openvo::eval::{evaluate, read_trajectory, EvalOptions, EvalReport, Trajectory};
use openvo::runner::{run_folder, RunOptions};

fn run(clip: &std::path::Path, road_scale: bool) -> EvalReport {
    let estimator = EstimatorChoice::from_names("network", "").unwrap().with_road_scale(road_scale);
    let result = run_folder(clip, &RunOptions { estimator, ..RunOptions::default() }).unwrap();
    assert!(result.degraded.is_empty(), "{:?}", result.degraded);
    let gt = read_trajectory(clip.join("poses.txt").to_str().unwrap(), None).unwrap();
    evaluate(&gt, &Trajectory { poses: result.camera_poses, stamps: None }, EvalOptions::default()).unwrap()
}

#[test]
fn road_measured_step_lengths_make_the_network_metric_on_real_frames() {
    let clip = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti/06_f0000-0050");
    if !clip.is_dir() {
        return common::skip(&format!("{} is absent (real KITTI clip, shared data only)", clip.display()));
    }
    let (road, own) = (run(&clip, true), run(&clip, false));
    eprintln!(
        "KITTI 06 clip, {:.1} m, no intrinsics: road-measured lengths ATE {:.2} m, s_err {:.3}; the network's own ATE {:.2} m, s_err {:.3}",
        road.path_length_m, road.ate_m, road.s_err, own.ate_m, own.s_err
    );
    assert!(road.path_length_m > 50.0, "the clip is about 60 m");
    // BENCHMARKS.md: 1.8 m / 0.098 with the road, 10.0 m / 0.228 without.
    assert!(road.ate_m < 3.0, "ATE {:.2} m", road.ate_m);
    assert!(road.s_err < 0.12, "s_err {:.3}", road.s_err);
    assert!(road.ate_m < 0.5 * own.ate_m, "road {:.2} m against the network's own {:.2} m", road.ate_m, own.ate_m);
}
