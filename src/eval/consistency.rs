//! Does the published covariance tell the truth? The normalised estimation error squared
//! (NEES) of each frame's position: the error after first-frame alignment, `e`, against the
//! position covariance published with it, `Σ`: `eᵀ Σ⁻¹ e`. For a calibrated Gaussian estimate it
//! is χ²(3)-distributed: its median is 2.37 and 97.1 % of frames lie inside the 3σ ellipsoid
//! (`NEES ≤ 9`); an over-confident covariance gives larger values, an under-confident one
//! smaller.

use nalgebra::{Matrix3, Vector3};

use crate::core::geometry::Pose3;

/// Share of a χ²(3) variable at or below 9 (inside the 3σ ellipsoid).
pub const CHI2_3_WITHIN_3_SIGMA: f64 = 0.9707;
/// Median of a χ²(3) variable.
pub const CHI2_3_MEDIAN: f64 = 2.366;

/// The NEES of a run's positions.
#[derive(Debug, Clone, PartialEq)]
pub struct Consistency {
    /// Frames compared (all but the first, whose error and covariance are both zero).
    pub frames: usize,
    /// Share of them inside the published 3σ ellipsoid (`NEES ≤ 9`; calibrated: 0.971).
    pub within_3_sigma: f64,
    /// Median NEES (calibrated: 2.37).
    pub median_nees: f64,
    /// NEES of each frame compared.
    pub nees: Vec<f64>,
}

/// Why a consistency cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConsistencyError {
    /// The estimate, its covariances and the truth are not frame for frame.
    #[error("{estimate} estimated poses, {covariances} covariances, {truth} true poses")]
    LengthMismatch {
        /// Estimated poses.
        estimate: usize,
        /// Covariances.
        covariances: usize,
        /// True poses.
        truth: usize,
    },
    /// Fewer than two frames.
    #[error("need at least two frames")]
    TooShort,
}

/// The NEES of `estimate`'s positions against `truth` (both aligned on their first pose), each
/// with the covariance of its position in the first pose's frame (`covariances`, frame for
/// frame). A covariance that cannot be inverted counts as infinitely confident.
pub fn position_consistency(
    truth: &[Pose3],
    estimate: &[Pose3],
    covariances: &[Matrix3<f64>],
) -> Result<Consistency, ConsistencyError> {
    if truth.len() != estimate.len() || covariances.len() != estimate.len() {
        return Err(ConsistencyError::LengthMismatch {
            estimate: estimate.len(),
            covariances: covariances.len(),
            truth: truth.len(),
        });
    }
    if estimate.len() < 2 {
        return Err(ConsistencyError::TooShort);
    }
    let (truth0, estimate0) = (truth[0].inverse(), estimate[0].inverse());
    let nees: Vec<f64> = truth
        .iter()
        .zip(estimate)
        .zip(covariances)
        .skip(1)
        .map(|((t, e), covariance)| {
            let error: Vector3<f64> = (estimate0 * e).translation.vector - (truth0 * t).translation.vector;
            match covariance.try_inverse() {
                Some(information) => (error.transpose() * information * error)[(0, 0)].max(0.0),
                None => f64::INFINITY,
            }
        })
        .collect();
    let within = nees.iter().filter(|d| **d <= 9.0).count() as f64 / nees.len() as f64;
    let mut sorted = nees.clone();
    sorted.sort_by(f64::total_cmp);
    let median = sorted[sorted.len() / 2];
    Ok(Consistency { frames: nees.len(), within_3_sigma: within, median_nees: median, nees })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rng::SplitMix64;
    use nalgebra::{Translation3, UnitQuaternion};

    fn at(x: f64, y: f64, z: f64) -> Pose3 {
        Pose3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
    }

    #[test]
    fn gaussian_errors_drawn_from_the_covariance_are_calibrated() {
        let mut rng = SplitMix64::new(7);
        let mut normal = || {
            let (u, v): (f64, f64) = (rng.unit().max(1e-12), rng.unit());
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
        };
        let sigma = Vector3::new(0.5, 0.1, 2.0);
        let covariance = Matrix3::from_diagonal(&sigma.component_mul(&sigma));
        let n = 4000;
        let truth: Vec<Pose3> = (0..n).map(|k| at(k as f64, 0.0, 0.0)).collect();
        let estimate: Vec<Pose3> = truth
            .iter()
            .enumerate()
            .map(|(k, t)| {
                if k == 0 {
                    return *t;
                }
                let e = Vector3::new(normal(), normal(), normal()).component_mul(&sigma);
                at(t.translation.x + e.x, e.y, e.z)
            })
            .collect();
        let c = position_consistency(&truth, &estimate, &vec![covariance; n]).unwrap();
        assert_eq!(c.frames, n - 1);
        assert!((c.within_3_sigma - CHI2_3_WITHIN_3_SIGMA).abs() < 0.01, "{}", c.within_3_sigma);
        assert!((c.median_nees - CHI2_3_MEDIAN).abs() < 0.2, "{}", c.median_nees);
        // The same errors against a covariance ten times too small in variance.
        let over = position_consistency(&truth, &estimate, &vec![covariance * 0.1; n]).unwrap();
        assert!(over.within_3_sigma < 0.6 && over.median_nees > 20.0, "{over:?}");
    }

    #[test]
    fn errors_are_taken_after_first_frame_alignment() {
        // The estimate is the truth moved by a constant offset: no error once aligned.
        let truth = [at(1.0, 2.0, 3.0), at(2.0, 2.0, 3.0)];
        let estimate = [at(0.0, 0.0, 0.0), at(1.0, 0.0, 0.0)];
        let c = position_consistency(&truth, &estimate, &[Matrix3::identity(); 2]).unwrap();
        assert_eq!(c.nees, vec![0.0]);
        let mismatch = position_consistency(&truth, &estimate[..1], &[Matrix3::identity(); 2]);
        assert!(matches!(mismatch, Err(ConsistencyError::LengthMismatch { .. })));
    }
}
