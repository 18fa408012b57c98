//! Is the network estimator's step covariance honest? On pairs 0.2 s apart (its keyframe
//! interval) of held-out drives, the step's translation error against the truth, normalised by
//! the covariance it reports: along the direction of travel (what the road-measured length
//! changes) and across it, with the share within 2σ (95 % for a calibrated Gaussian) and the
//! RMS of the normalised error (1 when calibrated), with the road-measured length and without
//! (`--no-road-scale`), side by side. Drives: the real KITTI 06 clip with its calibration (when
//! `../shared/data/kitti` is there) and held-out synthetic drives (FoV given).
//!
//! Run: `cargo bench --bench step_covariance`.

use std::path::Path;

use nalgebra::{Matrix3, Vector3};
use openvo::core::camera::PinholeCamera;
use openvo::core::estimator::MotionEstimator;
use openvo::core::frame::Frame;
use openvo::core::geometry::{CameraMount, Pose3};
use openvo::estimators::network::{NetworkEstimator, NetworkPriors};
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

fn synthetic_drive(seed: u64, hfov: f64) -> Drive {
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
    let name = format!("synthetic seed {seed}, {hfov} deg");
    Drive { name, frames, poses: seq.world_from_camera.clone(), stride: 2 }
}

/// (share within 2σ, RMS normalised error) along and across the direction of travel.
fn calibration(drive: &Drive, road_scale: bool) -> [(f64, f64); 2] {
    let mount = CameraMount::forward_at_height(1.65).base_from_camera();
    let priors = NetworkPriors { measure_road_scale: road_scale, ..NetworkPriors::for_mount(&mount) };
    let mut estimator = NetworkEstimator::shipped(priors).expect("shipped weights");
    let (mut along, mut across) = (Vec::new(), Vec::new());
    for k in (0..drive.frames.len() - drive.stride).step_by(drive.stride) {
        let (a, b) = (&drive.frames[k], &drive.frames[k + drive.stride]);
        let Ok(step) = estimator.estimate(a, b, (b.stamp_ns - a.stamp_ns) as f64 * 1e-9) else { continue };
        let truth = (drive.poses[k].inverse() * drive.poses[k + drive.stride]).translation.vector;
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
    [summarise(&along), summarise(&across)]
}

fn main() {
    let mut drives: Vec<Drive> = kitti_drive().into_iter().collect();
    drives.push(synthetic_drive(101, 60.0));
    drives.push(synthetic_drive(102, 90.0));
    drives.push(synthetic_drive(105, 90.0));
    println!("step translation error / reported σ, pairs 0.2 s apart: share within 2σ (calibrated: 95 %) / RMS (calibrated: 1)");
    println!("| drive | lengths | along travel | across travel |");
    println!("|---|---|---|---|");
    for drive in &drives {
        for (label, road) in [("road-measured (default)", true), ("network's own (--no-road-scale)", false)] {
            let [(wa, ra), (wc, rc)] = calibration(drive, road);
            println!("| {} | {label} | {:.0} % / {ra:.2} | {:.0} % / {rc:.2} |", drive.name, 100.0 * wa, 100.0 * wc);
        }
    }
}
