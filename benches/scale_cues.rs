//! Where the network takes its metric scale from. Only the road below the horizon has a depth
//! prior (the road plane); the distance of everything else is unknown, so the flow there carries
//! the motion's direction and rotation but not its length. This bench rescales the translational
//! part of the flow (the flow minus the flow of the true rotation) in two regions and reports the
//! predicted path length over the true one:
//! - *above the horizon* (no prior depth): an ideal network's scale does not change (×1 / ×1 / ×1);
//! - *everywhere*: the same as a motion ×0.5 / ×1 / ×2 relative to the road the prior describes,
//!   so an ideal network follows it (×0.5 / ×1 / ×2).
//!
//! and, the flow unchanged, the time between the frames it is given ×0.5 / ×1 / ×2 (what the
//! time layers read): the flow and the road fix the step, the stamps only say how long it took,
//! so an ideal estimate stays flat — the network's own, and the default estimator's (the window,
//! the network's steps among its factors), whose steps a wrong clock or a dropped frame's stamp
//! would reach.
//!
//! Pairs 0.2 s apart (the network's keyframe interval), the mount's road plane, true intrinsics;
//! drives: the real KITTI 06 clip (when `../shared/data/kitti` is there) and held-out synthetic
//! drives. Weights: the shipped ones, and those in `OPENVO_WEIGHTS` (a burnpack with its `.json`)
//! side by side.
//!
//! Run: `cargo bench --bench scale_cues` (env OPENVO_WEIGHTS).

use std::path::Path;

use burn::module::Module;
use burn::prelude::*;
use burn::store::{BurnpackStore, ModuleSnapshot};
use nalgebra::Vector3;
use openvo::core::camera::PinholeCamera;
use openvo::core::estimator::MotionEstimator;
use openvo::core::frame::{Frame, GrayImage};
use openvo::core::geometry::{CameraMount, Pose3};
use openvo::estimators::EstimatorChoice;
use openvo::eval::read_trajectory;
use openvo::io::calib::read_projection;
use openvo::io::image_folder::ImageFolder;
use openvo::model::input::{
    batch, flow_input_pyramid, grid_flow, road_plane_depth, Crop, PairInput, GRID_HEIGHT, GRID_WIDTH,
};
use openvo::model::{OpenVoConfig, OpenVoNet};
use openvo::synth::{Sequence, SynthConfig};

/// A drive: frames, their `world_from_camera` poses and the intrinsics (camera 1.65 m up, level).
struct Drive {
    name: String,
    frames: Vec<GrayImage>,
    poses: Vec<Pose3>,
    camera: PinholeCamera,
    /// Frames per 0.2 s.
    stride: usize,
}

const SCALES: [f32; 3] = [0.5, 1.0, 2.0];

fn load_net(weights: &Path) -> OpenVoNet {
    let config_text =
        std::fs::read_to_string(weights.with_extension("json")).expect("configuration beside the weights");
    let config: OpenVoConfig = serde_json::from_str(&config_text).expect("network configuration");
    let mut net = config.init(&Device::flex());
    net.load_from(&mut BurnpackStore::from_file(weights).auto_extension(false)).expect("weights");
    net.valid()
}

fn kitti_drive() -> Option<Drive> {
    let dir = Path::new("../shared/data/kitti/06_f0000-0050");
    let folder = ImageFolder::open(dir, None).ok()?;
    let frames: Vec<GrayImage> = (0..folder.files.len()).map(|k| folder.load(k).expect("KITTI frame")).collect();
    let poses = read_trajectory(&dir.join("poses.txt").display().to_string(), None).expect("KITTI poses").poses;
    let calib = dir.join("calib_P0P1_rows.txt").display().to_string();
    let camera = read_projection(&calib, frames[0].width, frames[0].height).expect("KITTI calibration");
    Some(Drive { name: "KITTI 06 clip (real), 10 Hz".into(), frames, poses, camera, stride: 2 })
}

fn synthetic_drive(seed: u64, hfov: f64) -> Drive {
    let mut config = SynthConfig::default_with_seed(seed);
    config.frames = 60;
    config.fps = 10.0;
    config.hfov_deg = hfov;
    let seq = Sequence::new(config).expect("synthetic drive");
    let frames = (0..seq.len()).map(|k| seq.render(k).image).collect();
    let name = format!("synthetic seed {seed}, {hfov} deg, 10 Hz");
    Drive { name, frames, poses: seq.world_from_camera.clone(), camera: seq.camera, stride: 2 }
}

/// Predicted over true path length for each cue (the flow above the horizon scaled, the flow
/// everywhere scaled, the time step scaled) and scale.
fn measure(net: &OpenVoNet, drive: &Drive) -> [[f64; 3]; 3] {
    let device = Device::flex();
    let (w, h) = (drive.frames[0].width, drive.frames[0].height);
    let crop = Crop::centred(w, h);
    let grid = crop.camera_on(&drive.camera, GRID_WIDTH, GRID_HEIGHT);
    let plane = road_plane_depth(&grid, &Vector3::new(0.0, -1.0, 0.0), 1.65);
    let n = GRID_WIDTH * GRID_HEIGHT;
    let mut predicted = [[0.0f64; 3]; 3];
    let mut truth = 0.0;
    let pyramids: Vec<_> = drive.frames.iter().map(|f| flow_input_pyramid(f, &crop)).collect();
    let dt = drive.stride as f32 / 10.0;
    for i in (0..drive.frames.len() - drive.stride).step_by(drive.stride) {
        let j = i + drive.stride;
        let flow = grid_flow(&pyramids[i], &pyramids[j]).expect("flow");
        let step = drive.poses[i].inverse() * drive.poses[j];
        let rotation = step.rotation.to_rotation_matrix().matrix().cast::<f32>();
        truth += step.translation.vector.norm();
        for (cue, sums) in predicted.iter_mut().enumerate() {
            for (k, scale) in SCALES.iter().enumerate() {
                let mut f = flow.clone();
                let time_scaled = cue == 2;
                for y in (0..GRID_HEIGHT).filter(|_| !time_scaled) {
                    for x in 0..GRID_WIDTH {
                        let idx = y * GRID_WIDTH + x;
                        if cue == 0 && plane[idx] > 0.0 {
                            continue;
                        }
                        // Where the pixel would go under the rotation alone.
                        let q = rotation.transpose() * grid.ray(x as f32, y as f32);
                        let (ru, rv) =
                            (grid.fx * q.x / q.z + grid.cx - x as f32, grid.fy * q.y / q.z + grid.cy - y as f32);
                        f[idx] = ru + (f[idx] - ru) * scale;
                        f[n + idx] = rv + (f[n + idx] - rv) * scale;
                    }
                }
                let input = PairInput {
                    flow: f,
                    depth_previous: plane.clone(),
                    depth_current: plane.clone(),
                    camera: grid,
                    dt_s: if time_scaled { dt * scale } else { dt },
                };
                let t = net.forward(batch(&[input], &device)).translation.try_to_vec_as::<f32>().expect("output");
                sums[k] += (t.iter().map(|v| (*v as f64).powi(2)).sum::<f64>()).sqrt();
            }
        }
    }
    predicted.map(|row| row.map(|p| p / truth))
}

/// The default estimator's (the window with the shipped weights' steps as factors) predicted
/// over true path length with the time between the frames given ×0.5 / ×1 / ×2.
fn measure_estimator(drive: &Drive) -> [f64; 3] {
    let mount = CameraMount::forward_at_height(1.65).base_from_camera();
    let frame = |k: usize| Frame {
        stamp_ns: k as i64 * 100_000_000,
        image: drive.frames[k].clone(),
        camera: Some(drive.camera),
        depth: None,
    };
    SCALES.map(|scale| {
        let mut estimator = EstimatorChoice::default().build(&mount).expect("shipped weights");
        let (mut predicted, mut truth) = (0.0, 0.0);
        for i in (0..drive.frames.len() - drive.stride).step_by(drive.stride) {
            let j = i + drive.stride;
            let dt = drive.stride as f64 / 10.0 * scale as f64;
            let Ok(step) = estimator.estimate(&frame(i), &frame(j), dt) else { continue };
            predicted += step.previous_from_current.translation.vector.norm();
            truth += (drive.poses[i].inverse() * drive.poses[j]).translation.vector.norm();
        }
        predicted / truth
    })
}

fn main() {
    let mut weights = vec![("shipped".to_string(), Path::new("models/openvo-cpu.bpk").to_path_buf())];
    if let Ok(other) = std::env::var("OPENVO_WEIGHTS") {
        weights.push((other.clone(), other.into()));
    }
    let mut drives: Vec<Drive> = kitti_drive().into_iter().collect();
    drives.push(synthetic_drive(101, 60.0));
    drives.push(synthetic_drive(102, 90.0));
    println!("| weights | drive | above the horizon ×0.5 / ×1 / ×2 (ideal: flat) | everywhere ×0.5 / ×1 / ×2 (ideal: ×0.5 / ×1 / ×2) | Δt ×0.5 / ×1 / ×2 (ideal: flat) |");
    println!("|---|---|---|---|---|");
    let cell = |r: [f64; 3]| format!("{:.2} / {:.2} / {:.2}", r[0], r[1], r[2]);
    for (label, path) in &weights {
        let net = load_net(path);
        for drive in &drives {
            let [above, all, time] = measure(&net, drive);
            println!("| {label} | {} | {} | {} | {} |", drive.name, cell(above), cell(all), cell(time));
        }
    }
    println!();
    println!("The default estimator (the window, the shipped weights' steps among its factors):");
    println!("| drive | Δt ×0.5 / ×1 / ×2 (ideal: flat) |");
    println!("|---|---|");
    for drive in &drives {
        println!("| {} | {} |", drive.name, cell(measure_estimator(drive)));
    }
}
