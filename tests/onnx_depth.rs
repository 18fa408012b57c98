//! A user's ONNX depth model as the network's depth prior (cargo feature `onnx`), in the window
//! and the network's own steps: tiny models
//! written by `tests/peers/make_depth_model.py` (the `onnx` package from PyPI) and run by the
//! ONNX Runtime library of the `onnxruntime` wheel (`ORT_DYLIB_PATH`), as `tests/run_all.sh`
//! sets them up.
#![cfg(feature = "onnx")]

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use openvo::core::estimator::MotionEstimator;
use openvo::core::frame::{Frame, GrayImage};
use openvo::estimators::EstimatorChoice;
use openvo::model::input::{Crop, GRID_HEIGHT, GRID_WIDTH};
use openvo::priors::depth_model::OnnxDepthModel;
use openvo::synth::{Sequence, SynthConfig};

/// Writes model `kind` into `dir`; `None` (test skipped) without the peers.
fn make_model(dir: &Path, kind: &str) -> Option<PathBuf> {
    let python = match std::env::var("OPENVO_TOOLS_PYTHON") {
        Ok(p) if !p.is_empty() && std::env::var_os("ORT_DYLIB_PATH").is_some() => p,
        _ => {
            common::skip("OPENVO_TOOLS_PYTHON (with onnx) and ORT_DYLIB_PATH (onnxruntime) are not set");
            return None;
        }
    };
    let out = dir.join(format!("{kind}.onnx"));
    let status = Command::new(python)
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/peers/make_depth_model.py"))
        .arg(kind)
        .arg(&out)
        .status()
        .expect("python runs");
    assert!(status.success(), "make_depth_model.py {kind} failed");
    Some(out)
}

fn gray(width: u32, height: u32) -> GrayImage {
    GrayImage::new(width, height, (0..width * height).map(|i| (i * 7 % 251) as u8).collect()).unwrap()
}

#[test]
fn a_model_runs_on_the_frame_window_and_its_depth_lands_on_the_grid() {
    let dir = tempfile::tempdir().unwrap();
    let Some(ramp) = make_model(dir.path(), "ramp") else { return };
    let mut model = OnnxDepthModel::load(&ramp).unwrap();
    assert!(model.describe().contains("1x96x160"), "{}", model.describe());
    let image = gray(640, 384);
    let depth = model.depth_on_grid(&image, &Crop::centred(640, 384)).unwrap();
    assert_eq!(depth.len(), GRID_WIDTH * GRID_HEIGHT);
    for y in [0, 40, 95] {
        let expected = 2.0 + 0.1 * y as f32;
        assert!(
            (depth[y * GRID_WIDTH + 80] - expected).abs() < 1e-4,
            "row {y}: {} vs {expected}",
            depth[y * GRID_WIDTH + 80]
        );
    }

    // Three channels of a dynamic size: fed at 192×320, resampled to the grid.
    let rgb = make_model(dir.path(), "rgb").unwrap();
    let mut model = OnnxDepthModel::load(&rgb).unwrap();
    assert!(model.describe().contains("3x192x320"), "{}", model.describe());
    let depth = model.depth_on_grid(&gray(1280, 720), &Crop::centred(1280, 720)).unwrap();
    assert!(depth.iter().all(|d| (*d - 10.0).abs() < 1e-5));

    // Depth beyond the prior's range is unknown (0), not a wall at 500 m.
    let far = make_model(dir.path(), "far").unwrap();
    let depth = OnnxDepthModel::load(&far).unwrap().depth_on_grid(&image, &Crop::centred(640, 384)).unwrap();
    assert!(depth.iter().all(|d| *d == 0.0));
}

#[test]
fn models_outside_the_contract_and_missing_files_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let Some(bad) = make_model(dir.path(), "bad-input") else { return };
    let err = OnnxDepthModel::load(&bad).err().expect("four channels are refused").to_string();
    assert!(err.contains("needs [1, 1 or 3, H, W]") && err.contains("bad-input.onnx"), "{err}");
    let err = OnnxDepthModel::load(&dir.path().join("missing.onnx")).err().unwrap().to_string();
    assert!(err.contains("no such file"), "{err}");
    std::fs::write(dir.path().join("garbage.onnx"), b"not a model").unwrap();
    let err = OnnxDepthModel::load(&dir.path().join("garbage.onnx")).err().unwrap().to_string();
    assert!(err.contains("garbage.onnx"), "{err}");
    let geometric = EstimatorChoice::Geometric.with_depth_model(Some(bad)).err().unwrap();
    assert!(geometric.contains("runs no network"), "{geometric}");
}

#[test]
fn the_network_takes_the_models_depth_and_reports_it() {
    let dir = tempfile::tempdir().unwrap();
    // A model that returns the exact depth of the drive's first view on the grid.
    let mut config = SynthConfig::default_with_seed(104);
    config.frames = 6;
    let seq = Sequence::new(config).unwrap();
    let view = seq.render(0);
    let crop = Crop::centred(seq.camera.width, seq.camera.height);
    let mut exact = Vec::with_capacity(GRID_WIDTH * GRID_HEIGHT);
    for gy in 0..GRID_HEIGHT {
        for gx in 0..GRID_WIDTH {
            let x = (crop.x0 + (gx as f64 + 0.5) * crop.width / GRID_WIDTH as f64) as u32;
            let y = (crop.y0 + (gy as f64 + 0.5) * crop.height / GRID_HEIGHT as f64) as u32;
            let (x, y) = (x.min(view.depth.width - 1), y.min(view.depth.height - 1));
            exact.push(view.depth.metres[(y * view.depth.width + x) as usize]);
        }
    }
    let npy = dir.path().join("scene.onnx.npy");
    write_npy(&npy, &exact);
    let Some(scene) = make_model(dir.path(), "scene") else { return };

    let base_from_camera = seq.config.mount.base_from_camera();
    let network_only = || EstimatorChoice::from_names("network-only", "").unwrap();
    let choice = network_only().with_depth_model(Some(scene.clone())).unwrap();
    let mut estimator = choice.build(&base_from_camera).unwrap();
    let frames: Vec<Frame> = (0..3)
        .map(|k| Frame {
            stamp_ns: (seq.stamps[k] * 1e9).round() as i64,
            image: seq.render(k).image,
            camera: Some(seq.camera),
            depth: None,
        })
        .collect();
    let step = estimator.estimate(&frames[0], &frames[2], seq.stamps[2] - seq.stamps[0]).unwrap();
    let t = step.previous_from_current.translation.vector;
    assert!(t.iter().all(|v| v.is_finite()) && step.covariance.iter().all(|v| v.is_finite()));
    let truth = (seq.world_from_camera[0].inverse() * seq.world_from_camera[2]).translation.vector.norm();
    let diagnostics = estimator.prior_diagnostics();
    let value = |key: &str| diagnostics.iter().find(|(k, _)| k == key).map(|(_, v)| v.clone()).unwrap_or_default();
    assert!(value("depth_prior").contains("scene.onnx"), "{diagnostics:?}");
    assert_eq!(value("depth_prior_last_error"), "none");
    let coverage: f64 = value("depth_prior_coverage").parse().unwrap();
    assert!(coverage > 0.5, "{diagnostics:?}");

    // The window takes the model's depth for its network steps too.
    let mut window =
        EstimatorChoice::default().with_depth_model(Some(scene.clone())).unwrap().build(&base_from_camera).unwrap();
    window.estimate(&frames[0], &frames[1], seq.stamps[1] - seq.stamps[0]).unwrap();
    let diagnostics = window.prior_diagnostics();
    assert!(diagnostics.iter().any(|(k, v)| k == "depth_prior" && v.contains("scene.onnx")), "{diagnostics:?}");

    // The same pair through the road plane (no model).
    let mut plain = network_only().build(&base_from_camera).unwrap();
    assert!(plain.prior_diagnostics().iter().any(|(k, v)| k == "depth_prior" && v.contains("road plane")));
    let own = plain.estimate(&frames[0], &frames[2], seq.stamps[2] - seq.stamps[0]).unwrap();
    let own = own.previous_from_current.translation.vector.norm();
    // A model that says the world is twice as far.
    let far_dir = tempfile::tempdir().unwrap();
    write_npy(&far_dir.path().join("scene.onnx.npy"), &exact.iter().map(|d| 2.0 * d).collect::<Vec<_>>());
    let far = make_model(far_dir.path(), "scene").unwrap();
    let choice = network_only().with_depth_model(Some(far)).unwrap();
    let doubled = choice
        .build(&base_from_camera)
        .unwrap()
        .estimate(&frames[0], &frames[2], seq.stamps[2] - seq.stamps[0])
        .unwrap();
    let doubled = doubled.previous_from_current.translation.vector.norm();
    eprintln!(
        "step with the model's depth {:.3} m, twice it {doubled:.3} m, with the road plane {own:.3} m (true {truth:.3} m)",
        t.norm()
    );
    // The network's own length with the exact depth: measured 2.852 m of 2.542 (12 % long;
    // 2.817 m through the road plane: the exact depth does not make this pair's length better).
    assert!((t.norm() - truth).abs() < 0.15 * truth, "step {:.3} m, true {truth:.3} m", t.norm());
    // The depth reaches the network: twice the depth gives a longer step (measured x1.17; the
    // network's scale follows the depth only weakly, see BENCHMARKS.md, where it takes its scale
    // from). A model ignored would give the same step.
    assert!(doubled > 1.05 * t.norm(), "twice the depth: {doubled:.3} m against {:.3} m", t.norm());
}

/// A float32 vector as a version-1 .npy file.
fn write_npy(path: &Path, data: &[f32]) {
    let header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({},), }}", data.len());
    let mut header = header.into_bytes();
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(b' ');
    }
    header.push(b'\n');
    let mut bytes = b"\x93NUMPY\x01\x00".to_vec();
    bytes.extend_from_slice(&(header.len() as u16).to_le_bytes());
    bytes.extend_from_slice(&header);
    for v in data {
        bytes.extend_from_slice(&v.to_le_bytes());
    }
    std::fs::write(path, bytes).unwrap();
}
