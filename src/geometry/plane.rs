//! Robust plane fit: RANSAC on three-point samples, then least squares on the inliers.

use nalgebra::{Matrix3, Vector3};

use super::rng::SplitMix64;

/// A plane `n · X = d` with unit normal `n` and `d ≥ 0` (the distance from the origin).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal, oriented so that `d ≥ 0`.
    pub normal: Vector3<f64>,
    /// Distance of the origin from the plane.
    pub distance: f64,
    /// Points within the threshold.
    pub inliers: usize,
}

fn from_points(points: &[Vector3<f64>]) -> Option<(Vector3<f64>, f64)> {
    let n = points.len();
    if n < 3 {
        return None;
    }
    let c = points.iter().sum::<Vector3<f64>>() / n as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
    }
    let eigen = cov.symmetric_eigen();
    let (imin, _) = eigen.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1))?;
    let mut normal: Vector3<f64> = eigen.eigenvectors.column(imin).into();
    let mut d = normal.dot(&c);
    if d < 0.0 {
        normal = -normal;
        d = -d;
    }
    Some((normal, d))
}

/// Fits a plane whose normal is within `max_angle` radians of `expected_normal` (either sign),
/// with inliers closer than `threshold`.
pub fn fit_plane(
    points: &[Vector3<f64>],
    expected_normal: &Vector3<f64>,
    max_angle: f64,
    threshold: f64,
    iterations: usize,
    seed: u64,
) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let cos_max = max_angle.cos();
    let mut rng = SplitMix64::new(seed);
    let mut sample = Vec::with_capacity(3);
    let mut best: Option<(usize, Vector3<f64>, f64)> = None;
    for _ in 0..iterations {
        rng.sample_distinct(points.len(), 3, &mut sample);
        let (a, b, c) = (points[sample[0]], points[sample[1]], points[sample[2]]);
        let n = (b - a).cross(&(c - a));
        if n.norm() < 1e-12 {
            continue;
        }
        let n = n.normalize();
        if n.dot(expected_normal).abs() < cos_max {
            continue;
        }
        let d = n.dot(&a);
        let count = points.iter().filter(|p| (n.dot(p) - d).abs() < threshold).count();
        if best.as_ref().is_none_or(|b| count > b.0) {
            best = Some((count, n, d));
        }
    }
    let (_, n, d) = best?;
    let inliers: Vec<Vector3<f64>> = points.iter().copied().filter(|p| (n.dot(p) - d).abs() < threshold).collect();
    let (normal, distance) = from_points(&inliers)?;
    if normal.dot(expected_normal).abs() < cos_max {
        return None;
    }
    let count = points.iter().filter(|p| (normal.dot(p) - distance).abs() < threshold).count();
    Some(Plane { normal, distance, inliers: count })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_ground_under_clutter() {
        let mut rng = SplitMix64::new(3);
        let mut pts = Vec::new();
        for _ in 0..200 {
            // Ground 1.6 below the camera (optical y down).
            pts.push(Vector3::new(rng.unit() * 10.0 - 5.0, 1.6 + (rng.unit() - 0.5) * 0.02, 3.0 + rng.unit() * 30.0));
        }
        for _ in 0..100 {
            pts.push(Vector3::new(rng.unit() * 10.0 - 5.0, rng.unit() * 3.0 - 2.0, 3.0 + rng.unit() * 30.0));
        }
        let plane = fit_plane(&pts, &Vector3::y(), 0.3, 0.05, 200, 9).unwrap();
        assert!((plane.distance - 1.6).abs() < 0.01, "{plane:?}");
        assert!(plane.normal.y.abs() > 0.999);
        assert!(plane.inliers >= 200);
    }
}
