//! Relative pose from point correspondences in normalised image coordinates
//! (`x = K⁻¹ [u, v, 1]ᵀ`): normalised 8-point essential matrix in RANSAC, decomposition with the
//! cheirality check, and linear triangulation. Convention: `X₂ = R X₁ + t` (`R, t` =
//! `camera2_from_camera1`) and `x₂ᵀ E x₁ = 0` with `E = [t]ₓ R`.

use nalgebra::{DMatrix, Matrix3, Vector2, Vector3};
use rayon::prelude::*;

use super::rng::SplitMix64;

/// A relative pose with its support.
#[derive(Debug, Clone, PartialEq)]
pub struct RelativePose {
    /// Rotation `camera2_from_camera1`.
    pub rotation: Matrix3<f64>,
    /// Unit translation `camera2_from_camera1`.
    pub translation: Vector3<f64>,
    /// Which correspondences agree with it.
    pub inliers: Vec<bool>,
    /// Depths `(in camera 1, in camera 2)` of the inliers for a unit baseline (`None` for outliers
    /// or points that triangulate behind a camera).
    pub depths: Depths,
}

/// Settings of the robust estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RansacParams {
    /// Sampson error threshold, in normalised units (pixels / focal length).
    pub threshold: f64,
    /// RANSAC iterations.
    pub iterations: usize,
    /// Seed of the sampler.
    pub seed: u64,
}

/// Similarity that moves the points' centroid to the origin and their mean distance to √2.
fn normalisation(points: &[Vector2<f64>]) -> Matrix3<f64> {
    let n = points.len().max(1) as f64;
    let c = points.iter().sum::<Vector2<f64>>() / n;
    let d = points.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    let s = if d > 1e-12 { std::f64::consts::SQRT_2 / d } else { 1.0 };
    Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0)
}

/// Projects a 3×3 matrix to the closest essential matrix (singular values (1, 1, 0)).
fn to_essential(m: &Matrix3<f64>) -> Option<Matrix3<f64>> {
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    Some(u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, 0.0)) * v_t)
}

/// Normalised 8-point (least squares over all given correspondences, at least 8).
pub fn essential_from_points(x1: &[Vector2<f64>], x2: &[Vector2<f64>]) -> Option<Matrix3<f64>> {
    if x1.len() < 8 || x1.len() != x2.len() {
        return None;
    }
    let (t1, t2) = (normalisation(x1), normalisation(x2));
    // SVD of A itself (not AᵀA, which squares the condition number); padded to 9 rows so that
    // the null vector is among the right singular vectors.
    let rows = x1.len().max(9);
    let mut a = DMatrix::<f64>::zeros(rows, 9);
    for (i, (p, q)) in x1.iter().zip(x2).enumerate() {
        let p = t1 * Vector3::new(p.x, p.y, 1.0);
        let q = t2 * Vector3::new(q.x, q.y, 1.0);
        let row = [q.x * p.x, q.x * p.y, q.x, q.y * p.x, q.y * p.y, q.y, p.x, p.y, 1.0];
        for (j, v) in row.iter().enumerate() {
            a[(i, j)] = *v;
        }
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let (imin, _) = svd.singular_values.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let e = v_t.row(imin);
    let f = Matrix3::new(e[0], e[1], e[2], e[3], e[4], e[5], e[6], e[7], e[8]);
    // The normalised-space matrix is not essential (the normalisations are not rotations): only
    // the denormalised one is projected.
    to_essential(&(t2.transpose() * f * t1))
}

/// Sampson distance of one correspondence to `E` (normalised units).
pub fn sampson(e: &Matrix3<f64>, a: &Vector2<f64>, b: &Vector2<f64>) -> f64 {
    let p = Vector3::new(a.x, a.y, 1.0);
    let q = Vector3::new(b.x, b.y, 1.0);
    let ep = e * p;
    let etq = e.transpose() * q;
    let num = q.dot(&ep);
    let den = ep.x * ep.x + ep.y * ep.y + etq.x * etq.x + etq.y * etq.y;
    if den <= 1e-18 {
        return f64::INFINITY;
    }
    (num * num / den).sqrt()
}

/// Depths `(λ₁, λ₂)` with `λ₂ x₂ = R λ₁ x₁ + t`, least squares.
pub fn triangulate(
    rotation: &Matrix3<f64>,
    translation: &Vector3<f64>,
    a: &Vector2<f64>,
    b: &Vector2<f64>,
) -> Option<(f64, f64)> {
    let p = rotation * Vector3::new(a.x, a.y, 1.0);
    let q = Vector3::new(b.x, b.y, 1.0);
    // [p, -q] [λ₁, λ₂]ᵀ = −t
    let (pp, pq, qq) = (p.dot(&p), p.dot(&q), q.dot(&q));
    let det = pp * qq - pq * pq;
    if det.abs() < 1e-12 {
        return None;
    }
    let (bt1, bt2) = (-p.dot(translation), q.dot(translation));
    let l1 = (qq * bt1 + pq * bt2) / det;
    let l2 = (pq * bt1 + pp * bt2) / det;
    Some((l1, l2))
}

/// Unit-baseline depths `(in camera 1, in camera 2)` per correspondence; `None` where rejected.
pub type Depths = Vec<Option<(f64, f64)>>;

/// The four decompositions of `E`; the one with most points in front of both cameras wins.
fn decompose(
    e: &Matrix3<f64>,
    x1: &[Vector2<f64>],
    x2: &[Vector2<f64>],
    inliers: &[bool],
) -> Option<(Matrix3<f64>, Vector3<f64>, Depths)> {
    let svd = e.svd(true, true);
    let (mut u, mut v_t) = (svd.u?, svd.v_t?);
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v_t.determinant() < 0.0 {
        v_t = -v_t;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let t: Vector3<f64> = u.column(2).into();
    let mut best: Option<(usize, Matrix3<f64>, Vector3<f64>, Depths)> = None;
    for r in [u * w * v_t, u * w.transpose() * v_t] {
        for t in [t, -t] {
            let depths: Depths = x1
                .iter()
                .zip(x2)
                .zip(inliers)
                .map(
                    |((a, b), &ok)| {
                        if ok {
                            triangulate(&r, &t, a, b).filter(|(l1, l2)| *l1 > 0.0 && *l2 > 0.0)
                        } else {
                            None
                        }
                    },
                )
                .collect();
            let count = depths.iter().filter(|d| d.is_some()).count();
            if best.as_ref().is_none_or(|b| count > b.0) {
                best = Some((count, r, t, depths));
            }
        }
    }
    best.map(|(_, r, t, d)| (r, t, d))
}

/// Robust relative pose from correspondences `x1[i] ↔ x2[i]` (normalised coordinates).
pub fn relative_pose(x1: &[Vector2<f64>], x2: &[Vector2<f64>], params: &RansacParams) -> Option<RelativePose> {
    let n = x1.len();
    if n < 8 || n != x2.len() {
        return None;
    }
    // The samples are drawn in order and their hypotheses scored side by side on the thread
    // pool (scoring each against every match is the work), the first of the most supported kept:
    // the same result on any number of threads.
    let mut rng = SplitMix64::new(params.seed);
    let samples: Vec<Vec<usize>> = (0..params.iterations)
        .map(|_| {
            let mut sample = Vec::with_capacity(8);
            rng.sample_distinct(n, 8, &mut sample);
            sample
        })
        .collect();
    let scored: Vec<Option<(usize, Matrix3<f64>)>> = samples
        .par_iter()
        .map(|sample| {
            let s1: Vec<Vector2<f64>> = sample.iter().map(|&i| x1[i]).collect();
            let s2: Vec<Vector2<f64>> = sample.iter().map(|&i| x2[i]).collect();
            let e = essential_from_points(&s1, &s2)?;
            Some((x1.iter().zip(x2).filter(|(a, b)| sampson(&e, a, b) < params.threshold).count(), e))
        })
        .collect();
    let mut best: Option<(usize, Matrix3<f64>)> = None;
    for (count, e) in scored.into_iter().flatten() {
        if best.as_ref().is_none_or(|b| count > b.0) {
            best = Some((count, e));
        }
    }
    let (_, mut e) = best?;
    // Two rounds of least squares on the inliers.
    for _ in 0..2 {
        let inliers: Vec<bool> = x1.iter().zip(x2).map(|(a, b)| sampson(&e, a, b) < params.threshold).collect();
        let (i1, i2): (Vec<Vector2<f64>>, Vec<Vector2<f64>>) =
            x1.iter().zip(x2).zip(&inliers).filter(|(_, ok)| **ok).map(|((a, b), _)| (*a, *b)).unzip();
        match essential_from_points(&i1, &i2) {
            Some(refined) => e = refined,
            None => break,
        }
    }
    let inliers: Vec<bool> = x1.iter().zip(x2).map(|(a, b)| sampson(&e, a, b) < params.threshold).collect();
    let (rotation, translation, depths) = decompose(&e, x1, x2, &inliers)?;
    let inliers = depths.iter().map(|d| d.is_some()).collect();
    Some(RelativePose { rotation, translation, inliers, depths })
}

/// A rotation between two views, `camera2_from_camera1`, with its support.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotationFit {
    /// `X₂ = R X₁` for the far points.
    pub rotation: Matrix3<f64>,
    /// The median angle between each view-2 ray and its rotated view-1 ray, radians: noise and
    /// the parallax a translation left.
    pub median_residual_rad: f64,
}

/// The rotation that best turns the unit rays `b1` onto `b2` (Wahba's problem, solved by SVD),
/// re-weighted twice under a Cauchy kernel at `scale_rad` so that the points a translation
/// moved most weigh least. `None` with fewer than three pairs or a degenerate set.
pub fn rotation_between(b1: &[Vector3<f64>], b2: &[Vector3<f64>], scale_rad: f64) -> Option<RotationFit> {
    if b1.len() < 3 || b1.len() != b2.len() {
        return None;
    }
    let mut weights = vec![1.0; b1.len()];
    let mut rotation = Matrix3::identity();
    for _ in 0..3 {
        let b: Matrix3<f64> = b1.iter().zip(b2).zip(&weights).map(|((a, c), w)| c * a.transpose() * *w).sum();
        let svd = b.svd(true, true);
        let (u, v_t) = (svd.u?, svd.v_t?);
        let d = (u * v_t).determinant().signum();
        rotation = u * Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, d)) * v_t;
        for ((a, c), w) in b1.iter().zip(b2).zip(weights.iter_mut()) {
            let r = (rotation * a).angle(c) / scale_rad;
            *w = 1.0 / (1.0 + r * r);
        }
    }
    let mut residuals: Vec<f64> = b1.iter().zip(b2).map(|(a, c)| (rotation * a).angle(c)).collect();
    residuals.sort_by(f64::total_cmp);
    let median_residual_rad = residuals[residuals.len() / 2];
    rotation.iter().all(|v| v.is_finite()).then_some(RotationFit { rotation, median_residual_rad })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;

    #[test]
    fn a_rotation_is_found_from_rays_with_some_moved_by_a_translation() {
        let truth = Rotation3::from_euler_angles(0.01, -0.03, 0.005).into_inner();
        let mut rng = SplitMix64::new(7);
        let mut uniform = |a: f64, b: f64| a + (b - a) * rng.unit();
        let (mut b1, mut b2) = (Vec::new(), Vec::new());
        for i in 0..200 {
            let x = Vector3::new(uniform(-1.0, 1.0), uniform(-0.6, 0.6), 1.0) * uniform(5.0, 80.0);
            // A fifth of the points are near and moved by a translation the rest hardly see.
            let t = if i % 5 == 0 { Vector3::new(0.0, 0.0, -1.0) } else { Vector3::zeros() };
            b1.push(x.normalize());
            b2.push((truth * x + t).normalize());
        }
        let fit = rotation_between(&b1, &b2, 2e-3).unwrap();
        let error = (fit.rotation.transpose() * truth).trace();
        assert!(((error - 1.0) / 2.0).clamp(-1.0, 1.0).acos() < 1e-4, "{:?}", fit.rotation);
        assert!(fit.median_residual_rad < 1e-4, "{}", fit.median_residual_rad);
        assert!(rotation_between(&b1[..2], &b2[..2], 2e-3).is_none());
    }

    fn scene(r: &Matrix3<f64>, t: &Vector3<f64>, n: usize, outliers: usize) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
        let mut rng = SplitMix64::new(7);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for i in 0..n {
            let p = Vector3::new(rng.unit() * 20.0 - 10.0, rng.unit() * 6.0 - 3.0, 4.0 + rng.unit() * 40.0);
            let q = r * p + t;
            a.push(Vector2::new(p.x / p.z, p.y / p.z));
            if i < outliers {
                b.push(Vector2::new(rng.unit() - 0.5, rng.unit() - 0.5));
            } else {
                b.push(Vector2::new(q.x / q.z, q.y / q.z));
            }
        }
        (a, b)
    }

    #[test]
    fn recovers_motion_with_outliers() {
        let r = Rotation3::from_euler_angles(0.01, -0.05, 0.002).into_inner();
        let t = Vector3::new(0.1, -0.02, -1.0).normalize();
        let (a, b) = scene(&r, &t, 300, 60);
        let pose = relative_pose(&a, &b, &RansacParams { threshold: 1e-4, iterations: 300, seed: 1 }).unwrap();
        assert!((pose.rotation - r).norm() < 1e-6, "{}", pose.rotation);
        assert!((pose.translation - t).norm() < 1e-6, "{}", pose.translation);
        let inliers = pose.inliers.iter().filter(|i| **i).count();
        assert!(inliers >= 235, "{inliers}");
        // |t| = 1, so unit-baseline depths are the true depths (4..44 m in this scene).
        let (l1, _) = pose.depths[100].unwrap();
        assert!(l1 > 4.0 && l1 < 44.0, "{l1}");
    }

    #[test]
    fn essential_satisfies_epipolar_constraint() {
        let r = Rotation3::from_euler_angles(0.0, 0.1, 0.0).into_inner();
        let t = Vector3::new(0.0, 0.0, 1.0);
        let (a, b) = scene(&r, &t, 20, 0);
        let e = essential_from_points(&a, &b).unwrap();
        for (p, q) in a.iter().zip(&b) {
            assert!(sampson(&e, p, q) < 1e-9);
        }
    }
}
