//! `openvo eval` against an independent implementation of the KITTI devkit protocol
//! (`tests/reference/kitti_devkit_reference.py`, numpy) on perturbed KITTI ground truth, and
//! against evo's APE with `--align_origin`.
//!
//! The ground truth is read from `../shared/data/kitti/gt_poses` (not in the repository: its
//! licence forbids copying); the tests say so and skip when it is absent. The perturbation is a
//! deterministic formula applied identically here and in the reference script.

mod common;

use std::path::PathBuf;
use std::process::Command;

use nalgebra::{Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use openvo::core::geometry::Pose3;
use openvo::eval::trajectory::{to_kitti, to_tum};
use openvo::eval::{evaluate, read_trajectory, EvalOptions, Trajectory};
use serde_json::Value;

fn gt_dir() -> Option<PathBuf> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../shared/data/kitti/gt_poses");
    if dir.is_dir() {
        Some(dir)
    } else {
        common::skip(&format!("{} is absent (KITTI ground truth, read from shared data only)", dir.display()));
        None
    }
}

/// The perturbation of the reference script, in matrices so the arithmetic matches.
fn perturb(gt: &[Pose3], a: f64, b: f64, c: f64) -> Vec<Pose3> {
    let m: Vec<Matrix4<f64>> = gt.iter().map(|p| p.to_homogeneous()).collect();
    let mut est = vec![m[0]];
    for k in 1..m.len() {
        let d = m[k - 1].try_inverse().unwrap() * m[k];
        let th = b * (0.013 * k as f64).cos();
        let ry = Matrix3::new(th.cos(), 0.0, th.sin(), 0.0, 1.0, 0.0, -th.sin(), 0.0, th.cos());
        let mut step = Matrix4::identity();
        let r: Matrix3<f64> = d.fixed_view::<3, 3>(0, 0).into();
        step.fixed_view_mut::<3, 3>(0, 0).copy_from(&(r * ry));
        let t: Vector3<f64> = d.fixed_view::<3, 1>(0, 3).into();
        let t2 = t * (1.0 + a * (0.01 * k as f64).sin()) + Vector3::new(c * (0.07 * k as f64).sin(), 0.0, 0.0);
        step.fixed_view_mut::<3, 1>(0, 3).copy_from(&t2);
        let next = est[k - 1] * step;
        est.push(next);
    }
    est.iter()
        .map(|m| {
            let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
            Pose3::from_parts(
                Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
                UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r)),
            )
        })
        .collect()
}

fn close(ours: f64, reference: f64, what: &str) {
    let rel = (ours - reference).abs() / reference.abs().max(1e-12);
    assert!(rel < 1e-6, "{what}: ours {ours}, reference {reference}, relative difference {rel:e}");
}

#[test]
fn matches_the_independent_devkit_implementation() {
    let Some(dir) = gt_dir() else { return };
    let fixture: Value = serde_json::from_str(include_str!("fixtures/eval_reference.json")).unwrap();
    for case in fixture["cases"].as_array().unwrap() {
        let seq = case["seq"].as_str().unwrap();
        let stride = case["stride"].as_u64().unwrap() as usize;
        let gt = read_trajectory(dir.join(format!("{seq}.txt")).to_str().unwrap(), None).unwrap();
        let sub: Vec<Pose3> = gt.poses.iter().step_by(stride).copied().collect();
        let est = Trajectory {
            poses: perturb(&sub, case["a"].as_f64().unwrap(), case["b"].as_f64().unwrap(), case["c"].as_f64().unwrap()),
            stamps: None,
        };
        let report = evaluate(&gt, &est, EvalOptions { stride }).unwrap();
        let what = |m: &str| format!("seq {seq} stride {stride} {m}");
        assert_eq!(report.segments as u64, case["segments"].as_u64().unwrap(), "{}", what("segments"));
        close(report.t_err_percent.unwrap(), case["t_err_percent"].as_f64().unwrap(), &what("t_err"));
        close(report.r_err_deg_per_100m.unwrap(), case["r_err_deg_per_100m"].as_f64().unwrap(), &what("r_err"));
        close(report.ate_m, case["ate_m"].as_f64().unwrap(), &what("ATE"));
        close(report.s_err, case["s_err"].as_f64().unwrap(), &what("s_err"));
    }
}

/// `rmse` from evo_ape's printed statistics.
fn evo_rmse(stdout: &str) -> f64 {
    stdout
        .lines()
        .find_map(|l| l.trim().strip_prefix("rmse").map(|v| v.trim().parse::<f64>().unwrap()))
        .unwrap_or_else(|| panic!("no rmse in evo_ape output: {stdout}"))
}

#[test]
fn ate_equals_evo_ape_with_align_origin() {
    let evo = match std::env::var("OPENVO_EVO_APE") {
        Ok(p) if !p.is_empty() => p,
        _ => {
            common::skip("OPENVO_EVO_APE is not set (path to evo_ape; .ci/run installs evo)");
            return;
        }
    };
    // A curvy synthetic drive (no external data needed) and a perturbed estimate, with an
    // arbitrary start pose so that the alignment matters.
    let start =
        Pose3::from_parts(Translation3::new(10.0, -4.0, 2.0), UnitQuaternion::from_euler_angles(0.1, -0.05, 0.7));
    let mut gt = vec![start];
    for k in 1..400 {
        let yaw = 0.02 * (0.03 * k as f64).sin();
        let step = Pose3::from_parts(
            Translation3::new(1.0, 0.0, 0.01 * (0.1 * k as f64).cos()),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        );
        gt.push(gt[k - 1] * step);
    }
    let est = perturb(&gt, 0.05, 0.003, 0.02);
    let stamps: Vec<f64> = (0..gt.len()).map(|i| i as f64 * 0.1).collect();
    let ours = evaluate(
        &Trajectory { poses: gt.clone(), stamps: None },
        &Trajectory { poses: est.clone(), stamps: None },
        EvalOptions::default(),
    )
    .unwrap()
    .ate_m;

    let dir = tempfile::tempdir().unwrap();
    for (format, gt_text, est_text) in
        [("tum", to_tum(&gt, &stamps), to_tum(&est, &stamps)), ("kitti", to_kitti(&gt), to_kitti(&est))]
    {
        let (g, e) = (dir.path().join(format!("gt.{format}")), dir.path().join(format!("est.{format}")));
        std::fs::write(&g, gt_text).unwrap();
        std::fs::write(&e, est_text).unwrap();
        let out = Command::new(&evo)
            .args([format, g.to_str().unwrap(), e.to_str().unwrap(), "--align_origin"])
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "evo_ape failed: {stdout}{}", String::from_utf8_lossy(&out.stderr));
        let theirs = evo_rmse(&stdout);
        // Our files round to 9 digits; evo reads those files, we evaluated the exact poses.
        let rel = (ours - theirs).abs() / theirs;
        assert!(rel < 1e-6, "{format}: our ATE {ours}, evo APE {theirs}");
        // And the files we wrote give the same number through openvo's reader.
        let (gt_file, est_file) =
            (read_trajectory(g.to_str().unwrap(), None).unwrap(), read_trajectory(e.to_str().unwrap(), None).unwrap());
        let from_files = evaluate(&gt_file, &est_file, EvalOptions::default()).unwrap().ate_m;
        assert!((from_files - theirs).abs() / theirs < 1e-6, "{format}: from files {from_files}, evo {theirs}");
    }
}

/// The trajectories `openvo run` writes (`--tum`, `--kitti`) read in evo (`evo_traj`) with every
/// pose and the path length our evaluator measures.
#[test]
fn evo_traj_reads_the_runner_outputs() {
    let evo_ape = match std::env::var("OPENVO_EVO_APE") {
        Ok(p) if !p.is_empty() => PathBuf::from(p),
        _ => return common::skip("OPENVO_EVO_APE is not set (path to evo_ape; .ci/run installs evo)"),
    };
    let evo_traj = evo_ape.with_file_name("evo_traj");
    let dir = tempfile::tempdir().unwrap();
    let bin = env!("CARGO_BIN_EXE_openvo");
    let synth = Command::new(bin).args(["synth", "--frames", "30", "--seed", "108", "--out"]).arg(dir.path()).status();
    assert!(synth.unwrap().success());
    let (tum, kitti) = (dir.path().join("est.tum"), dir.path().join("est.kitti"));
    let out = Command::new(bin)
        .args(["run", "--estimator", "geometric", "--tum"])
        .arg(&tum)
        .arg("--kitti")
        .arg(&kitti)
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let est =
        read_trajectory(kitti.to_str().unwrap(), Some(openvo::eval::trajectory::TrajectoryFormat::Kitti)).unwrap();
    let length: f64 = est.poses.windows(2).map(|p| (p[1].translation.vector - p[0].translation.vector).norm()).sum();
    for (format, file) in [("tum", &tum), ("kitti", &kitti)] {
        let o = Command::new(&evo_traj).arg(format).arg(file).env("MPLBACKEND", "Agg").output().unwrap();
        let text = String::from_utf8_lossy(&o.stdout);
        assert!(o.status.success(), "evo_traj {format}: {text}{}", String::from_utf8_lossy(&o.stderr));
        let infos = text.lines().find(|l| l.starts_with("infos:")).unwrap_or_else(|| panic!("no infos line: {text}"));
        assert!(infos.contains("30 poses"), "{format}: {infos}");
        let metres: f64 = infos.split(',').nth(1).unwrap().trim().trim_end_matches("m path length").parse().unwrap();
        assert!((metres - length).abs() < 1e-2 * length.max(1.0), "{format}: evo {metres} m vs ours {length} m");
    }
}
