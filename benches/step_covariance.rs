//! Is a step's covariance honest? On pairs 0.2 s apart (the network's keyframe interval; 0.4 s
//! on one drive) of held-out drives, the step's error against the truth, normalised by the
//! covariance reported with it: the translation along the direction of travel and across it,
//! with the share within 2σ (95 % for a calibrated Gaussian) and the RMS of the normalised error
//! (1 when calibrated); the rotation as its Mahalanobis distance (share within the 95 %
//! ellipsoid, RMS per axis) and its RMS error in degrees. The network's own steps (its variance
//! head and Fisher concentration: what the window's χ² gate weighs against the geometry) beside
//! the window's (the default). Drives: the real KITTI 06 clip with its calibration (when
//! `../shared/data/kitti` is there) and held-out synthetic drives (FoV given).
//!
//! Run: `cargo bench --bench step_covariance`.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};

/// χ² with 3 degrees of freedom at 95 %.
const CHI2_3_95: f64 = 7.815;
use openvo::core::camera::PinholeCamera;
use openvo::core::estimator::MotionEstimator;
use openvo::core::frame::Frame;
use openvo::core::geometry::{CameraMount, Pose3};
use openvo::estimators::EstimatorChoice;
use openvo::eval::read_trajectory;
use openvo::io::calib::read_projection;
use openvo::io::image_folder::ImageFolder;
use openvo::synth::{Sequence, SynthConfig};

/// A drive: frames with their stamps and intrinsics, `world_from_camera` poses, frames per 0.2 s.
struct Drive {
    name: String,
    frames: Vec<Frame>,
    poses: Vec<Pose3>,
    stride: usize,
}

fn kitti_drive() -> Option<Drive> {
    let dir = Path::new("../shared/data/kitti/06_f0000-0050");
    let folder = ImageFolder::open(dir, None).ok()?;
    let images: Vec<_> = (0..folder.files.len()).map(|k| folder.load(k).expect("KITTI frame")).collect();
    let calib = dir.join("calib_P0P1_rows.txt").display().to_string();
    let camera: PinholeCamera = read_projection(&calib, images[0].width, images[0].height).expect("calibration");
    let poses = read_trajectory(&dir.join("poses.txt").display().to_string(), None).expect("poses").poses;
    let frames = images
        .into_iter()
        .enumerate()
        .map(|(k, image)| Frame { stamp_ns: k as i64 * 100_000_000, image, camera: Some(camera), depth: None })
        .collect();
    Some(Drive { name: "KITTI 06 clip (real), calibration".into(), frames, poses, stride: 2 })
}

fn synthetic_drive(seed: u64, hfov: f64, stride: usize) -> Drive {
    let mut config = SynthConfig::default_with_seed(seed);
    config.frames = 150;
    config.fps = 10.0;
    config.hfov_deg = hfov;
    let seq = Sequence::new(config).expect("synthetic drive");
    let frames = (0..seq.len())
        .map(|k| Frame {
            stamp_ns: (seq.stamps[k] * 1e9).round() as i64,
            image: seq.render(k).image,
            camera: Some(seq.camera),
            depth: None,
        })
        .collect();
    let name = format!("synthetic seed {seed}, {hfov} deg, {:.1} s", stride as f64 / 10.0);
    Drive { name, frames, poses: seq.world_from_camera.clone(), stride }
}

/// The calibration of one estimator on one drive.
struct Calibration {
    /// (share within 2σ, RMS normalised error) along and across the direction of travel.
    along: (f64, f64),
    across: (f64, f64),
    /// (share within the 95 % ellipsoid, RMS of the whitened error per axis) of the rotation.
    rotation: (f64, f64),
    /// RMS rotation error, degrees.
    rotation_rms_deg: f64,
}

fn calibration(drive: &Drive, choice: &EstimatorChoice, mount: &Pose3) -> Calibration {
    let mut estimator = choice.build(mount).expect("shipped weights");
    let (mut along, mut across, mut rotation, mut angles) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for k in (0..drive.frames.len() - drive.stride).step_by(drive.stride) {
        let (a, b) = (&drive.frames[k], &drive.frames[k + drive.stride]);
        let Ok(step) = estimator.estimate(a, b, (b.stamp_ns - a.stamp_ns) as f64 * 1e-9) else { continue };
        let truth_step = drive.poses[k].inverse() * drive.poses[k + drive.stride];
        // The rotation's error about the estimate, in the frame it maps from (R_true = R·exp(ω)).
        let omega = (step.previous_from_current.rotation.inverse() * truth_step.rotation).scaled_axis();
        let rotation_covariance: Matrix3<f64> = step.covariance.fixed_view::<3, 3>(3, 3).into_owned();
        if let Some(information) = rotation_covariance.try_inverse() {
            rotation.push((omega.transpose() * information * omega)[(0, 0)]);
        }
        angles.push(omega.norm().to_degrees());
        let truth = truth_step.translation.vector;
        let Some(direction) = truth.try_normalize(1e-6) else { continue };
        let error: Vector3<f64> = step.previous_from_current.translation.vector - truth;
        let covariance: Matrix3<f64> = step.covariance.fixed_view::<3, 3>(0, 0).into_owned();
        let sigma = |d: &Vector3<f64>| (d.transpose() * covariance * d)[(0, 0)].max(1e-12).sqrt();
        along.push(error.dot(&direction) / sigma(&direction));
        // The largest error across the direction of travel, against its own σ.
        let side = direction.cross(&Vector3::y()).try_normalize(1e-6).unwrap_or_else(Vector3::x);
        let up = direction.cross(&side);
        for d in [side, up] {
            across.push(error.dot(&d) / sigma(&d));
        }
    }
    let summarise = |v: &[f64]| {
        let within = v.iter().filter(|x| x.abs() <= 2.0).count() as f64 / v.len().max(1) as f64;
        let rms = (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
        (within, rms)
    };
    let within = rotation.iter().filter(|d2| **d2 <= CHI2_3_95).count() as f64 / rotation.len().max(1) as f64;
    let rms = |v: &[f64], per: usize| (v.iter().sum::<f64>() / (per * v.len().max(1)) as f64).sqrt();
    let squared: Vec<f64> = angles.iter().map(|a| a * a).collect();
    Calibration {
        along: summarise(&along),
        across: summarise(&across),
        rotation: (within, rms(&rotation, 3)),
        rotation_rms_deg: rms(&squared, 1),
    }
}

fn main() {
    let mut drives: Vec<Drive> = kitti_drive().into_iter().collect();
    drives.push(synthetic_drive(101, 60.0, 2));
    drives.push(synthetic_drive(101, 60.0, 4));
    drives.push(synthetic_drive(102, 90.0, 2));
    drives.push(synthetic_drive(105, 90.0, 2));
    let mount = CameraMount::forward_at_height(1.65).base_from_camera();
    let estimators =
        ["network-only", "window"].map(|name| (name, EstimatorChoice::from_names(name, "").expect("known")));
    println!("step error / reported σ: translation share within 2σ (calibrated: 95 %) / RMS (calibrated: 1); rotation share within the 95 % ellipsoid / RMS per axis; rotation RMS error");
    println!("| drive | estimator | along travel | across travel | rotation | rotation error, RMS ° |");
    println!("|---|---|---|---|---|---|");
    let share = |(within, rms): (f64, f64)| format!("{:.0} % / {rms:.2}", 100.0 * within);
    for drive in &drives {
        for (label, choice) in &estimators {
            let c = calibration(drive, choice, &mount);
            println!(
                "| {} | {label} | {} | {} | {} | {:.3} |",
                drive.name,
                share(c.along),
                share(c.across),
                share(c.rotation),
                c.rotation_rms_deg
            );
        }
    }
}
