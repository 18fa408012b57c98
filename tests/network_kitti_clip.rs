//! The network estimator on the real KITTI 06 clip (`../shared/data/kitti/06_f0000-0050`, read
//! from there only) with no intrinsics given (the 80° default FoV; the clip does not turn, so
//! the focal length cannot be self-calibrated): each step's length and direction measured on the
//! road must give metric odometry at 10 and 3.3 Hz (the targets: ATE ≤ 3 m, s_err ≤ 0.10
//! at every stride), and better than the network's own steps on these frames.

mod common;

use std::path::PathBuf;

use openvo::estimators::EstimatorChoice;
use openvo::eval::{evaluate, read_trajectory, EvalOptions, EvalReport, Trajectory};
use openvo::runner::{run_folder, RunOptions};

fn run(clip: &std::path::Path, road_scale: bool, stride: usize) -> EvalReport {
    let estimator = EstimatorChoice::from_names("network", "").unwrap().with_road_scale(road_scale);
    let result = run_folder(clip, &RunOptions { estimator, stride, ..RunOptions::default() }).unwrap();
    assert!(result.degraded.is_empty(), "{:?}", result.degraded);
    let gt = read_trajectory(clip.join("poses.txt").to_str().unwrap(), None).unwrap();
    evaluate(&gt, &Trajectory { poses: result.camera_poses, stamps: None }, EvalOptions { stride }).unwrap()
}

#[test]
fn road_measured_steps_make_the_network_metric_on_real_frames() {
    let clip = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti/06_f0000-0050");
    if !clip.is_dir() {
        return common::skip(&format!("{} is absent (real KITTI clip, shared data only)", clip.display()));
    }
    // BENCHMARKS.md: 1.1 / 0.6 m, s_err 0.040 / 0.051 with the road at strides 1 / 3; the
    // network's own steps 10.0 / 8.2 m.
    for stride in [1, 3] {
        let (road, own) = (run(&clip, true, stride), run(&clip, false, stride));
        eprintln!(
            "KITTI 06 clip, stride {stride}, {:.1} m, no intrinsics: road-measured steps ATE {:.2} m, s_err {:.3}; the network's own ATE {:.2} m, s_err {:.3}",
            road.path_length_m, road.ate_m, road.s_err, own.ate_m, own.s_err
        );
        assert!(road.path_length_m > 50.0, "the clip is about 60 m");
        assert!(road.ate_m < 2.0, "stride {stride}: ATE {:.2} m", road.ate_m);
        assert!(road.s_err < 0.08, "stride {stride}: s_err {:.3}", road.s_err);
        assert!(
            road.ate_m < 0.3 * own.ate_m,
            "stride {stride}: road {:.2} m against the network's own {:.2} m",
            road.ate_m,
            own.ate_m
        );
    }
}
