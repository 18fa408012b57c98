//! The published pose covariance against the truth on a held-out synthetic drive (seed 141, used
//! by no other test, no tuning and no benchmark): the position's NEES over the run must be
//! neither over-confident (at least 90 % of frames inside the 3σ ellipsoid) nor under-confident
//! (median NEES at least 0.1, a covariance under five times too wide; calibrated: 2.37), for the
//! window (the default) and the geometric estimator (the window without the network). The
//! camera height is exact there (its standard deviation 0) and the intrinsics calibrated, so what is measured is the estimators' own covariance and
//! shared biases. Then the same drive without intrinsics: the default field of view's wide
//! focal prior must widen the covariance along the path, not leave it as confident as before.

use openvo::estimators::EstimatorChoice;
use openvo::eval::consistency::{position_consistency, Consistency};
use openvo::eval::read_trajectory;
use openvo::runner::{run_folder, CameraPriors, RunOptions, RunResult};
use openvo::synth::{Sequence, SynthConfig};

fn drive(dir: &std::path::Path) -> Sequence {
    let mut config = SynthConfig::default_with_seed(141);
    config.frames = 150;
    config.fps = 10.0;
    config.hfov_deg = 70.0;
    let seq = Sequence::new(config).unwrap();
    seq.write_kitti(dir, false, false).unwrap();
    seq
}

fn run(dir: &std::path::Path, estimator: EstimatorChoice, calibrated: bool) -> (RunResult, Consistency) {
    let calib = calibrated.then(|| dir.join("calib.txt").display().to_string());
    let options = RunOptions {
        camera: CameraPriors { calib, ..CameraPriors::default() },
        estimator,
        self_calibration_frames: 0,
        camera_height_sigma_m: 0.0,
        ..RunOptions::default()
    };
    let result = run_folder(dir, &options).unwrap();
    let truth = read_trajectory(&dir.join("poses.txt").display().to_string(), None).unwrap().poses;
    let consistency = position_consistency(&truth, &result.camera_poses, &result.camera_position_covariances).unwrap();
    (result, consistency)
}

#[test]
fn the_published_covariance_covers_the_error_without_being_vacuous() {
    let dir = tempfile::tempdir().unwrap();
    drive(dir.path());
    for name in ["window", "geometric"] {
        let (_, c) = run(dir.path(), EstimatorChoice::from_names(name, "").unwrap(), true);
        eprintln!("{name}: {:.0} % inside 3 sigma, median NEES {:.2}", 100.0 * c.within_3_sigma, c.median_nees);
        assert!(c.within_3_sigma >= 0.9, "{name} over-confident: {:.2} inside 3 sigma", c.within_3_sigma);
        assert!(c.median_nees >= 0.1, "{name} under-confident: median NEES {:.3}", c.median_nees);
    }
}

#[test]
fn an_assumed_field_of_view_widens_the_covariance_along_the_path() {
    let dir = tempfile::tempdir().unwrap();
    drive(dir.path());
    let along = |result: &RunResult| {
        let last = result.camera_poses.last().unwrap().translation.vector;
        let u = last.normalize();
        (u.transpose() * result.camera_position_covariances.last().unwrap() * u)[(0, 0)].sqrt() / last.norm()
    };
    let (calibrated, _) = run(dir.path(), EstimatorChoice::default(), true);
    let (assumed, c) = run(dir.path(), EstimatorChoice::default(), false);
    assert_eq!(assumed.intrinsics_source.name(), "default field of view");
    let (a, b) = (along(&calibrated), along(&assumed));
    assert!(b > 0.3 && b > 10.0 * a, "relative sigma along the path: calibrated {a:.4}, assumed FoV {b:.4}");
    assert!(c.within_3_sigma >= 0.9, "{:.2}", c.within_3_sigma);
}
