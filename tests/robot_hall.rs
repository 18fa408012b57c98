//! A ground robot in a hall, as `openvo synth --platform robot` renders it: a turn on the spot
//! gives the window no baseline, so nothing but its prior observes where the floor is; the
//! floor must come out of the spin where the mount puts it, or the drive that follows is
//! published at a fraction of its speed. With a depth camera the depths hold the scale, and the
//! published covariance carries the depth camera's scale error instead of the camera height's.

use openvo::core::estimator::ScaleSource;
use openvo::core::geometry::CameraMount;
use openvo::core::platform::Platform;
use openvo::estimators::EstimatorChoice;
use openvo::eval::consistency::position_consistency;
use openvo::eval::{evaluate, read_trajectory, EvalOptions, Trajectory};
use openvo::runner::{run_folder, CameraPriors, RunOptions};
use openvo::synth::{trajectory::RobotModel, RouteSource, Sequence, SynthConfig};

/// A robot hall of `frames` frames (10 Hz) rendered into a temporary folder, with its
/// configuration and the robot's camera mount.
fn hall(seed: u64, frames: usize) -> (tempfile::TempDir, SynthConfig, CameraMount) {
    let mount = CameraMount::forward_at_height(Platform::Robot.default_camera_height_m());
    let mut config = SynthConfig::default_with_seed(seed);
    config.frames = frames;
    config.mount = mount;
    config.route = RouteSource::Robot(RobotModel::default());
    let dir = tempfile::tempdir().unwrap();
    Sequence::new(config.clone()).unwrap().write_kitti(dir.path(), false, false).unwrap();
    (dir, config, mount)
}

#[test]
fn a_robot_that_turns_on_the_spot_before_it_drives_off_keeps_its_scale() {
    // Seed 308: the robot turns on the spot for its first 4 s, then drives off, 2.9 m in all.
    let (dir, config, mount) = hall(308, 120);
    let options = RunOptions {
        estimator: EstimatorChoice::from_names("geometric", "").unwrap(),
        camera: CameraPriors { hfov_deg: Some(config.hfov_deg), ..CameraPriors::default() },
        mount,
        platform: Platform::Robot,
        ..RunOptions::default()
    };
    let result = run_folder(dir.path(), &options).unwrap();
    let gt = read_trajectory(dir.path().join("poses.txt").to_str().unwrap(), None).unwrap();
    let report =
        evaluate(&gt, &Trajectory { poses: result.camera_poses.clone(), stamps: None }, EvalOptions::default())
            .unwrap();
    eprintln!(
        "robot hall 308: ATE {:.3} m over {:.2} m, s_err {:.3}",
        report.ate_m, report.path_length_m, report.s_err
    );
    // Measured: ATE 0.12 m, s_err 0.10. With the ground solved through the spin, where the
    // points' free depths fitting the tracks' noise turned it (50° from the mount on another
    // hall), ATE 1.21 m and s_err 0.95: the drive was published at a tenth of its speed.
    assert!(report.path_length_m > 2.5, "the robot must drive");
    assert!(report.s_err < 0.3, "scale error {:.3}", report.s_err);
    assert!(report.ate_m < 0.1 * report.path_length_m, "ATE {:.3} m over {:.2} m", report.ate_m, report.path_length_m);
}

#[test]
fn a_robots_depth_camera_takes_the_camera_heights_place_in_its_scale_uncertainty() {
    // Seed 309, 10 s: the camera's height (0.3 m, to the default 5 cm) leaves the floor's scale
    // 17 % uncertain; its depth images, exact here, measure the scale to a depth camera's 1 %.
    let (dir, _, mount) = hall(309, 100);
    let gt = read_trajectory(dir.path().join("poses.txt").to_str().unwrap(), None).unwrap();
    let run = |use_depth: bool| {
        let options = RunOptions {
            estimator: EstimatorChoice::from_names("geometric", "").unwrap(),
            camera: CameraPriors {
                calib: Some(dir.path().join("calib.txt").display().to_string()),
                ..CameraPriors::default()
            },
            mount,
            platform: Platform::Robot,
            use_depth,
            ..RunOptions::default()
        };
        let result = run_folder(dir.path(), &options).unwrap();
        let last = result.camera_poses.last().unwrap().translation.vector;
        let along = last.normalize();
        let sigma = (along.transpose() * result.camera_position_covariances.last().unwrap() * along)[(0, 0)].sqrt();
        let consistency =
            position_consistency(&gt.poses, &result.camera_poses, &result.camera_position_covariances).unwrap();
        let source = result.priors.iter().find(|(name, _)| name == "scale_source").map(|(_, v)| v.clone());
        (sigma / last.norm(), consistency, source)
    };
    let (on_floor, _, floor_source) = run(false);
    let (on_depth, consistency, depth_source) = run(true);
    eprintln!(
        "relative sigma along the path: floor {on_floor:.3} ({floor_source:?}), depth {on_depth:.3} ({depth_source:?}); \
         with depth {:.0} % inside 3 sigma, median NEES {:.2}",
        100.0 * consistency.within_3_sigma,
        consistency.median_nees
    );
    assert_eq!(depth_source.as_deref(), Some(ScaleSource::Depth.describe()));
    assert!(on_floor > 0.1, "the floor's scale, to the height's 17 %: {on_floor:.3}");
    // Measured: floor 0.19, depth 0.05 (0.17 while the height's error was carried with depths).
    assert!(on_depth < 0.08 && on_depth < 0.4 * on_floor, "the depths' scale: {on_depth:.3} (floor {on_floor:.3})");
    assert!(consistency.within_3_sigma >= 0.9, "{:.2} inside 3 sigma", consistency.within_3_sigma);
}
