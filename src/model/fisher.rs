//! The matrix Fisher distribution on SO(3): its normalising constant, the gradient of its log,
//! the mode and the concentration as a covariance.
//!
//! For a parameter `A = U S Vᵀ` (SVD) the density with respect to the uniform measure on SO(3)
//! is `exp(tr(Aᵀ R)) / c(A)`. `c` depends only on the *proper* singular values
//! `s' = (s1, s2, det(U Vᵀ)·s3)` (Mohlin et al., 2020):
//!
//! `c(s') = ∫₋₁¹ ½ I₀(½(s1 − s2)(1 − u)) · I₀(½(s1 + s2)(1 + u)) · exp(s3 u) du`.
//!
//! It is integrated numerically with exponentially scaled Bessel functions, after a change of
//! variable that flattens the `exp((s2 + s3)(u − 1))` peak at `u = 1`, so that concentrations of
//! 10⁵ and more (sub-degree rotations) stay exact. The gradient of `log c` with respect to `A` is
//! `U_p diag(∂ log c / ∂s') V_pᵀ` (a symmetric function of the singular values), with `U_p`,
//! `V_p` the proper (rotation) factors: the loss never needs to differentiate through the SVD
//! itself.

use nalgebra::{Matrix3, Rotation3, Vector3};

/// Simpson nodes per interval of the `log c` quadrature (even).
const NODES: usize = 16;

/// `e^{-x} I₀(x)` for `x ≥ 0` (Numerical Recipes polynomial approximations, |rel. err| < 2e-7).
pub fn bessel_i0e(x: f64) -> f64 {
    let ax = x.abs();
    if ax < 3.75 {
        let y = (x / 3.75).powi(2);
        let i0 = 1.0
            + y * (3.5156229
                + y * (3.0899424 + y * (1.2067492 + y * (0.2659732 + y * (0.360768e-1 + y * 0.45813e-2)))));
        i0 * (-ax).exp()
    } else {
        let y = 3.75 / ax;
        (1.0 / ax.sqrt())
            * (0.39894228
                + y * (0.1328592e-1
                    + y * (0.225319e-2
                        + y * (-0.157565e-2
                            + y * (0.916281e-2
                                + y * (-0.2057706e-1 + y * (0.2635537e-1 + y * (-0.1647633e-1 + y * 0.392377e-2))))))))
    }
}

/// `e^{-x} I₁(x)` for `x ≥ 0` (Numerical Recipes polynomial approximations).
pub fn bessel_i1e(x: f64) -> f64 {
    let ax = x.abs();
    let v = if ax < 3.75 {
        let y = (x / 3.75).powi(2);
        ax * (0.5
            + y * (0.87890594
                + y * (0.51498869 + y * (0.15084934 + y * (0.2658733e-1 + y * (0.301532e-2 + y * 0.32411e-3))))))
            * (-ax).exp()
    } else {
        let y = 3.75 / ax;
        let p = 0.2282967e-1 + y * (-0.2895312e-1 + y * (0.1787654e-1 - y * 0.420059e-2));
        let p = 0.39894228 + y * (-0.3988024e-1 + y * (-0.362018e-2 + y * (0.163801e-2 + y * (-0.1031555e-1 + y * p))));
        p / ax.sqrt()
    };
    if x < 0.0 {
        -v
    } else {
        v
    }
}

/// `log c(s')` and its gradient with respect to the proper singular values `s'`
/// (`s1 ≥ s2 ≥ |s3|`).
///
/// With `u = 1 − w` the integrand is `e^{s1+s2+s3} · ½ I₀ₑ(a w) I₀ₑ(b (2 − w)) e^{−(s2+s3) w}`
/// (`a = (s1 − s2)/2`, `b = (s1 + s2)/2`, `I₀ₑ` the scaled Bessel function): smooth, but varying
/// on the scales `1/(s2 + s3)` and `1/a` next to `w = 0`. It is integrated with Simpson's rule
/// on intervals that double in length from there, so that any concentration is resolved.
pub fn log_normaliser(s: [f64; 3]) -> (f64, [f64; 3]) {
    let [s1, s2, s3] = s;
    let (a, b) = (0.5 * (s1 - s2).max(0.0), 0.5 * (s1 + s2).max(0.0));
    let lambda = (s2 + s3).max(0.0);
    let first = (2.0 / (1.0 + lambda + a)).min(2.0) / 8.0;
    let (mut c, mut g1, mut g2, mut g3) = (0.0, 0.0, 0.0, 0.0);
    let mut accumulate = |w: f64, weight: f64| {
        let (za, zb) = (a * w, b * (2.0 - w));
        let (i0a, i0b) = (bessel_i0e(za), bessel_i0e(zb));
        let (i1a, i1b) = (bessel_i1e(za), bessel_i1e(zb));
        let e = 0.5 * (-lambda * w).exp() * weight;
        let f = i0a * i0b * e;
        // ∂/∂s of I₀(z) is I₁(z) ∂z/∂s; the scaled forms share the exponential factor.
        let (da, db) = (i1a * i0b * e * w * 0.5, i0a * i1b * e * (2.0 - w) * 0.5);
        c += f;
        g1 += da + db;
        g2 += -da + db;
        g3 += (1.0 - w) * f;
    };
    let (mut lo, mut hi) = (0.0, first);
    while lo < 2.0 {
        let h = (hi - lo) / NODES as f64;
        for i in 0..=NODES {
            let weight = if i == 0 || i == NODES {
                1.0
            } else if i % 2 == 1 {
                4.0
            } else {
                2.0
            };
            accumulate(lo + h * i as f64, weight * h / 3.0);
        }
        lo = hi;
        hi = (2.0 * hi).min(2.0);
    }
    let log_c = c.ln() + s1 + s2 + s3;
    (log_c, [g1 / c, g2 / c, g3 / c])
}

/// Proper SVD `A = U diag(s') Vᵀ` with `U`, `V` rotations and `s' = (s1, s2, ±s3)` sorted by
/// magnitude.
#[derive(Debug, Clone, Copy)]
pub struct ProperSvd {
    /// Left factor, a rotation.
    pub u: Matrix3<f64>,
    /// Proper singular values.
    pub s: Vector3<f64>,
    /// Right factor, a rotation.
    pub v: Matrix3<f64>,
}

/// The proper SVD of `a`.
pub fn proper_svd(a: &Matrix3<f64>) -> ProperSvd {
    let svd = a.svd(true, true);
    let (mut u, mut v) =
        (svd.u.unwrap_or_else(Matrix3::identity), svd.v_t.unwrap_or_else(Matrix3::identity).transpose());
    let mut s = svd.singular_values;
    // Sort descending (nalgebra does not promise an order).
    let mut order = [0usize, 1, 2];
    order.sort_by(|&i, &j| s[j].total_cmp(&s[i]));
    let (u0, v0, s0) = (u, v, s);
    for (k, &i) in order.iter().enumerate() {
        u.set_column(k, &u0.column(i));
        v.set_column(k, &v0.column(i));
        s[k] = s0[i];
    }
    if u.determinant() < 0.0 {
        u.set_column(2, &(-u.column(2)));
        s[2] = -s[2];
    }
    if v.determinant() < 0.0 {
        v.set_column(2, &(-v.column(2)));
        s[2] = -s[2];
    }
    ProperSvd { u, s, v }
}

/// `log c(A)` and `∂ log c / ∂A`.
pub fn log_normaliser_of(a: &Matrix3<f64>) -> (f64, Matrix3<f64>) {
    let p = proper_svd(a);
    let (log_c, g) = log_normaliser([p.s[0], p.s[1], p.s[2]]);
    (log_c, p.u * Matrix3::from_diagonal(&Vector3::from(g)) * p.v.transpose())
}

/// Negative log-likelihood of rotation `r` under the matrix Fisher distribution with parameter
/// `a`: `−tr(Aᵀ R) + log c(A)`.
pub fn negative_log_likelihood(a: &Matrix3<f64>, r: &Matrix3<f64>) -> f64 {
    -(a.transpose() * r).trace() + log_normaliser_of(a).0
}

/// The mode of the distribution: `U diag(1, 1, det(U Vᵀ)) Vᵀ`, the rotation nearest to `A`.
pub fn mode(a: &Matrix3<f64>) -> Rotation3<f64> {
    let p = proper_svd(a);
    Rotation3::from_matrix_unchecked(p.u * p.v.transpose())
}

/// Covariance of the rotation error (radians², axis-angle about the mode, in the frame the
/// rotation maps from) for a concentrated distribution: `V diag(1/(s2+s3), 1/(s1+s3),
/// 1/(s1+s2)) Vᵀ`, each term floored at `floor` and capped at π².
pub fn rotation_covariance(a: &Matrix3<f64>, floor: f64) -> Matrix3<f64> {
    let p = proper_svd(a);
    let s = p.s;
    let inv = |x: f64| {
        if x > 1e-9 {
            (1.0 / x).clamp(floor, std::f64::consts::PI.powi(2))
        } else {
            std::f64::consts::PI.powi(2)
        }
    };
    let d = Vector3::new(inv(s[1] + s[2]), inv(s[0] + s[2]), inv(s[0] + s[1]));
    p.v * Matrix3::from_diagonal(&d) * p.v.transpose()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rng::SplitMix64;

    fn random_rotation(rng: &mut SplitMix64) -> Matrix3<f64> {
        // Uniform on SO(3) from a uniform unit quaternion (Shoemake).
        let (u1, u2, u3) = (rng.unit(), rng.unit(), rng.unit());
        let tau = std::f64::consts::TAU;
        let q = nalgebra::Quaternion::new(
            (1.0 - u1).sqrt() * (tau * u2).sin(),
            (1.0 - u1).sqrt() * (tau * u2).cos(),
            u1.sqrt() * (tau * u3).sin(),
            u1.sqrt() * (tau * u3).cos(),
        );
        *nalgebra::UnitQuaternion::from_quaternion(q).to_rotation_matrix().matrix()
    }

    #[test]
    fn normaliser_is_one_at_zero_and_matches_monte_carlo() {
        assert!(log_normaliser([0.0, 0.0, 0.0]).0.abs() < 1e-9);
        // c(A) = E_uniform[exp(tr(AᵀR))]: Monte Carlo over uniform rotations.
        let a = Matrix3::new(2.0, 0.3, 0.0, -0.2, 1.0, 0.1, 0.0, 0.4, -0.5);
        let mut rng = SplitMix64::new(7);
        let n = 400_000;
        let mean: f64 =
            (0..n).map(|_| (a.transpose() * random_rotation(&mut rng)).trace().exp()).sum::<f64>() / n as f64;
        let (log_c, _) = log_normaliser_of(&a);
        assert!((log_c - mean.ln()).abs() < 0.01, "quadrature {log_c} vs Monte Carlo {}", mean.ln());
    }

    #[test]
    fn large_concentration_matches_the_gaussian_limit() {
        // ∂ log c / ∂s_i = E[(Uᵀ R V)_ii] ≈ 1 − ½ (1/(s_i + s_j) + 1/(s_i + s_k)) for a concentrated
        // distribution (axis variances 1/(s_j + s_k)); with all s = k: 1 − 1/(2k).
        let k = 1.0e5;
        let (_, g) = log_normaliser([k, k, k]);
        for gi in g {
            assert!((gi - (1.0 - 1.0 / (2.0 * k))).abs() < 1e-6, "gradient {gi}");
        }
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = SplitMix64::new(3);
        for scale in [0.5, 5.0, 60.0, 2000.0] {
            let a = Matrix3::from_fn(|i, j| if i == j { scale } else { 0.0 } + scale * 0.3 * (rng.unit() - 0.5));
            let (_, g) = log_normaliser_of(&a);
            let h = 1e-4 * scale.max(1.0);
            for i in 0..3 {
                for j in 0..3 {
                    let (mut ap, mut am) = (a, a);
                    ap[(i, j)] += h;
                    am[(i, j)] -= h;
                    let fd = (log_normaliser_of(&ap).0 - log_normaliser_of(&am).0) / (2.0 * h);
                    assert!(
                        (fd - g[(i, j)]).abs() < 1e-4 * (1.0 + g[(i, j)].abs()),
                        "scale {scale} ({i},{j}): fd {fd} vs {}",
                        g[(i, j)]
                    );
                }
            }
        }
    }

    #[test]
    fn mode_and_covariance_of_a_concentrated_distribution() {
        let r = Rotation3::from_euler_angles(0.1, -0.2, 0.05);
        let a = r.matrix() * Matrix3::from_diagonal(&Vector3::new(400.0, 300.0, 200.0));
        assert!((mode(&a).matrix() - r.matrix()).norm() < 1e-9);
        let cov = rotation_covariance(&a, 1e-12);
        let expected = [1.0 / 500.0, 1.0 / 600.0, 1.0 / 700.0];
        for (i, e) in expected.iter().enumerate() {
            assert!((cov[(i, i)] - e).abs() < 1e-12);
        }
        // A reflection-like parameter still gives a rotation.
        let m = mode(&(-Matrix3::identity()));
        assert!((m.matrix().determinant() - 1.0).abs() < 1e-9);
    }
}
