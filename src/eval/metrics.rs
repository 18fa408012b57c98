//! The metrics, exactly as the KITTI odometry devkit and the XVO/OpenVO evaluator compute them.
//!
//! * Both trajectories are aligned at their first frame only (`T_k ← T_0⁻¹ T_k`); no SE(3) or
//!   Sim(3) fit — the estimate must be metric.
//! * Segments of 100, 200, …, 800 m of ground-truth path start every 10 frames; the end of a
//!   segment from frame `f` is the first frame `l` with `dist(l) > dist(f) + L`. With
//!   `E = (est_f⁻¹ est_l)⁻¹ (gt_f⁻¹ gt_l)`, `t_err = ‖trans(E)‖ / L` and `r_err = angle(E) / L`,
//!   averaged over all segments (reported in % and °/100 m).
//! * ATE: RMSE of the aligned positions (equal to evo's APE with `--align_origin`).
//! * s_err: mean over consecutive pairs of `1 − min((tg+ε)/(tp+ε), (tp+ε)/(tg+ε))`, ε = 1e-4,
//!   pairs whose ground-truth step is ≤ 0.01 m skipped.

use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::Serialize;

use super::trajectory::Trajectory;
use crate::core::geometry::Pose3;

/// Segment lengths of the KITTI devkit, metres.
pub const SEGMENT_LENGTHS: [f64; 8] = [100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0];
/// Frames between segment starts.
pub const SEGMENT_STEP: usize = 10;
/// ε of the scale error.
pub const SCALE_EPS: f64 = 1e-4;
/// Ground-truth steps at most this long are skipped by the scale error, metres.
pub const SCALE_MIN_STEP: f64 = 0.01;

/// Options of an evaluation.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EvalOptions {
    /// Keep every `stride`-th ground-truth frame (the estimate was made at the reduced rate).
    /// 0 or 1: every frame.
    pub stride: usize,
}

/// Mean errors of one segment length.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SegmentLengthError {
    /// Length, metres.
    pub length_m: f64,
    /// Segments of that length.
    pub segments: usize,
    /// Mean translational error, %.
    pub t_err_percent: f64,
    /// Mean rotational error, °/100 m.
    pub r_err_deg_per_100m: f64,
}

/// Aligned-ATE variants, clearly not the paper's protocol.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct AlignedAte {
    /// ATE after the best rigid (SE(3)) fit, metres.
    pub se3_m: f64,
    /// ATE after the best similarity (Sim(3)) fit, metres.
    pub sim3_m: f64,
    /// Scale of the Sim(3) fit (estimate → ground truth).
    pub sim3_scale: f64,
}

/// Everything `openvo eval` reports.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EvalReport {
    /// Frames evaluated (after the stride).
    pub frames: usize,
    /// Length of the ground-truth path, metres.
    pub path_length_m: f64,
    /// Number of segments; 0 when the path is shorter than 100 m.
    pub segments: usize,
    /// Mean translational error, %; `None` (undefined) without segments.
    pub t_err_percent: Option<f64>,
    /// Mean rotational error, °/100 m; `None` (undefined) without segments.
    pub r_err_deg_per_100m: Option<f64>,
    /// Per segment length.
    pub per_length: Vec<SegmentLengthError>,
    /// ATE with first-frame alignment, metres.
    pub ate_m: f64,
    /// Scale error.
    pub s_err: f64,
    /// Pairs used by the scale error.
    pub s_err_pairs: usize,
    /// RMSE of the translation of the per-frame relative pose error, metres.
    pub rpe_trans_rmse_m: f64,
    /// Mean rotation of the per-frame relative pose error, degrees.
    pub rpe_rot_mean_deg: f64,
    /// Per-frame position error after first-frame alignment, metres (for plots).
    pub position_errors_m: Vec<f64>,
    /// ATE after SE(3)/Sim(3) fits (not the paper's protocol).
    pub aligned: Option<AlignedAte>,
}

/// Why two trajectories cannot be compared.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// Different numbers of poses.
    #[error("the estimate has {est} poses but the ground truth has {gt} (after stride {stride}); they must match frame for frame")]
    LengthMismatch {
        /// Estimate poses.
        est: usize,
        /// Ground-truth poses after the stride.
        gt: usize,
        /// Stride used.
        stride: usize,
    },
    /// Fewer than two poses.
    #[error("need at least two poses, got {0}")]
    TooShort(usize),
}

/// 4×4 matrices, as the devkit works with (no re-orthonormalisation beyond what parsing did).
fn matrices(poses: &[Pose3]) -> Vec<Matrix4<f64>> {
    poses.iter().map(|p| p.to_homogeneous()).collect()
}

fn inverse(m: &Matrix4<f64>) -> Matrix4<f64> {
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
    let t: Vector3<f64> = m.fixed_view::<3, 1>(0, 3).into();
    let mut out = Matrix4::identity();
    out.fixed_view_mut::<3, 3>(0, 0).copy_from(&r.transpose());
    out.fixed_view_mut::<3, 1>(0, 3).copy_from(&(-r.transpose() * t));
    out
}

fn translation(m: &Matrix4<f64>) -> Vector3<f64> {
    m.fixed_view::<3, 1>(0, 3).into()
}

/// Rotation angle of a pose error, as the devkit: `acos(clamp((tr(R) − 1) / 2, −1, 1))`.
fn rotation_error(m: &Matrix4<f64>) -> f64 {
    let d = 0.5 * (m[(0, 0)] + m[(1, 1)] + m[(2, 2)] - 1.0);
    d.clamp(-1.0, 1.0).acos()
}

/// Cumulative ground-truth path length per frame.
fn trajectory_distances(poses: &[Matrix4<f64>]) -> Vec<f64> {
    let mut dist = Vec::with_capacity(poses.len());
    dist.push(0.0);
    for i in 1..poses.len() {
        let step = (translation(&poses[i]) - translation(&poses[i - 1])).norm();
        dist.push(dist[i - 1] + step);
    }
    dist
}

fn last_frame_from_segment_length(dist: &[f64], first: usize, length: f64) -> Option<usize> {
    (first..dist.len()).find(|&i| dist[i] > dist[first] + length)
}

/// Compares an estimate with ground truth.
pub fn evaluate(gt: &Trajectory, est: &Trajectory, options: EvalOptions) -> Result<EvalReport, EvalError> {
    let stride = options.stride.max(1);
    let gt_poses: Vec<Pose3> = gt.poses.iter().step_by(stride).copied().collect();
    if est.poses.len() != gt_poses.len() {
        return Err(EvalError::LengthMismatch { est: est.poses.len(), gt: gt_poses.len(), stride });
    }
    if gt_poses.len() < 2 {
        return Err(EvalError::TooShort(gt_poses.len()));
    }
    let gt_raw = matrices(&gt_poses);
    let est_raw = matrices(&est.poses);
    let (gt0, est0) = (inverse(&gt_raw[0]), inverse(&est_raw[0]));
    let gt_m: Vec<Matrix4<f64>> = gt_raw.iter().map(|m| gt0 * m).collect();
    let est_m: Vec<Matrix4<f64>> = est_raw.iter().map(|m| est0 * m).collect();
    let n = gt_m.len();

    // Segments.
    let dist = trajectory_distances(&gt_m);
    let mut per_length = Vec::new();
    let (mut t_sum, mut r_sum, mut count) = (0.0, 0.0, 0usize);
    for &length in &SEGMENT_LENGTHS {
        let (mut lt, mut lr, mut lc) = (0.0, 0.0, 0usize);
        for first in (0..n).step_by(SEGMENT_STEP) {
            let Some(last) = last_frame_from_segment_length(&dist, first, length) else { continue };
            let delta_gt = inverse(&gt_m[first]) * gt_m[last];
            let delta_est = inverse(&est_m[first]) * est_m[last];
            let error = inverse(&delta_est) * delta_gt;
            lt += translation(&error).norm() / length;
            lr += rotation_error(&error) / length;
            lc += 1;
        }
        if lc > 0 {
            per_length.push(SegmentLengthError {
                length_m: length,
                segments: lc,
                t_err_percent: lt / lc as f64 * 100.0,
                r_err_deg_per_100m: (lr / lc as f64).to_degrees() * 100.0,
            });
        }
        t_sum += lt;
        r_sum += lr;
        count += lc;
    }
    let (t_err_percent, r_err_deg_per_100m) = if count > 0 {
        (Some(t_sum / count as f64 * 100.0), Some((r_sum / count as f64).to_degrees() * 100.0))
    } else {
        (None, None)
    };

    // ATE with first-frame alignment.
    let position_errors_m: Vec<f64> =
        gt_m.iter().zip(&est_m).map(|(g, e)| (translation(g) - translation(e)).norm()).collect();
    let ate_m = (position_errors_m.iter().map(|e| e * e).sum::<f64>() / n as f64).sqrt();

    // Scale error and per-frame RPE.
    let (mut s_sum, mut s_pairs) = (0.0, 0usize);
    let (mut rpe_t2, mut rpe_r) = (0.0, 0.0);
    for k in 1..n {
        let delta_gt = inverse(&gt_m[k - 1]) * gt_m[k];
        let delta_est = inverse(&est_m[k - 1]) * est_m[k];
        let tg = translation(&delta_gt).norm();
        let tp = translation(&delta_est).norm();
        if tg > SCALE_MIN_STEP {
            let a = (tg + SCALE_EPS) / (tp + SCALE_EPS);
            s_sum += 1.0 - a.min(1.0 / a);
            s_pairs += 1;
        }
        let error = inverse(&delta_est) * delta_gt;
        rpe_t2 += translation(&error).norm_squared();
        rpe_r += rotation_error(&error).to_degrees();
    }
    let s_err = if s_pairs > 0 { s_sum / s_pairs as f64 } else { 0.0 };

    let gt_positions: Vec<Vector3<f64>> = gt_m.iter().map(translation).collect();
    let est_positions: Vec<Vector3<f64>> = est_m.iter().map(translation).collect();
    let aligned = aligned_ate(&gt_positions, &est_positions);

    Ok(EvalReport {
        frames: n,
        path_length_m: dist.last().copied().unwrap_or(0.0),
        segments: count,
        t_err_percent,
        r_err_deg_per_100m,
        per_length,
        ate_m,
        s_err,
        s_err_pairs: s_pairs,
        rpe_trans_rmse_m: (rpe_t2 / (n - 1) as f64).sqrt(),
        rpe_rot_mean_deg: rpe_r / (n - 1) as f64,
        position_errors_m,
        aligned,
    })
}

/// Umeyama fits of the estimate onto the ground truth, rigid and similarity.
fn aligned_ate(gt: &[Vector3<f64>], est: &[Vector3<f64>]) -> Option<AlignedAte> {
    let n = gt.len() as f64;
    let mean_g = gt.iter().sum::<Vector3<f64>>() / n;
    let mean_e = est.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    let mut var_e = 0.0;
    for (g, e) in gt.iter().zip(est) {
        cov += (g - mean_g) * (e - mean_e).transpose();
        var_e += (e - mean_e).norm_squared();
    }
    cov /= n;
    var_e /= n;
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut s = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let rotation = u * s * v_t;
    let trace_ds = (Matrix3::from_diagonal(&svd.singular_values) * s).trace();
    let scale = if var_e > 1e-12 { trace_ds / var_e } else { 1.0 };
    let rmse = |c: f64| {
        let t = mean_g - c * rotation * mean_e;
        let sum: f64 = gt.iter().zip(est).map(|(g, e)| (g - (c * rotation * e + t)).norm_squared()).sum();
        (sum / n).sqrt()
    };
    Some(AlignedAte { se3_m: rmse(1.0), sim3_m: rmse(scale), sim3_scale: scale })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn straight(n: usize, step: f64) -> Trajectory {
        Trajectory { poses: (0..n).map(|i| Pose3::translation(0.0, 0.0, i as f64 * step)).collect(), stamps: None }
    }

    #[test]
    fn perfect_estimate_has_zero_error() {
        let gt = straight(300, 1.0);
        let r = evaluate(&gt, &gt, EvalOptions::default()).unwrap();
        assert_eq!(r.t_err_percent, Some(0.0));
        assert_eq!(r.ate_m, 0.0);
        assert_eq!(r.s_err, 0.0);
        assert!(r.segments > 0);
    }

    #[test]
    fn ten_percent_scale_error() {
        let gt = straight(301, 1.0);
        let est = straight(301, 1.1);
        let r = evaluate(&gt, &est, EvalOptions::default()).unwrap();
        // Every segment end is the first frame strictly beyond L m: L + 1 m of truth, 1.1 (L + 1) of estimate.
        let t = r.t_err_percent.unwrap();
        assert!((t - 10.0).abs() < 0.2, "{t}");
        assert!((r.s_err - (1.0 - 1.0001 / 1.1001)).abs() < 1e-12);
        assert!((r.aligned.unwrap().sim3_scale - 1.0 / 1.1).abs() < 1e-9);
        assert!(r.aligned.unwrap().sim3_m < 1e-9);
    }

    #[test]
    fn short_sequences_have_undefined_segment_errors() {
        let r = evaluate(&straight(50, 1.0), &straight(50, 1.0), EvalOptions::default()).unwrap();
        assert_eq!(r.segments, 0);
        assert_eq!(r.t_err_percent, None);
    }

    #[test]
    fn first_frame_alignment_ignores_a_global_offset() {
        let gt = straight(120, 1.0);
        let offset =
            Pose3::from_parts(Translation3::new(5.0, -3.0, 2.0), UnitQuaternion::from_euler_angles(0.3, 0.2, 0.1));
        let est = Trajectory { poses: gt.poses.iter().map(|p| offset * p).collect(), stamps: None };
        let r = evaluate(&gt, &est, EvalOptions::default()).unwrap();
        assert!(r.ate_m < 1e-9);
    }

    #[test]
    fn stride_and_length_checks() {
        let gt = straight(100, 1.0);
        let est = straight(34, 3.0);
        let r = evaluate(&gt, &est, EvalOptions { stride: 3 }).unwrap();
        assert_eq!(r.frames, 34);
        assert!(r.ate_m < 1e-9);
        assert!(matches!(evaluate(&gt, &est, EvalOptions { stride: 2 }), Err(EvalError::LengthMismatch { .. })));
    }
}
