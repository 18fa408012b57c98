//! The training loss: `‖t − t̂‖²` + matrix Fisher NLL, plus a Gaussian NLL that calibrates the
//! translation variance head (on detached residuals, so it leaves the mean untouched).

use burn::prelude::*;
use nalgebra::Matrix3;

use super::fisher::log_normaliser_of;
use super::net::NetOutput;

/// Weights of the loss terms.
#[derive(Config, Debug, PartialEq)]
pub struct LossWeights {
    /// Weight of the rotation NLL.
    #[config(default = 1.0)]
    pub rotation: f64,
    /// Weight of the translation variance NLL.
    #[config(default = 0.1)]
    pub variance: f64,
}

/// The loss and its parts (the parts as plain numbers for the log).
#[derive(Debug, Clone)]
pub struct Loss {
    /// Total, to call `backward` on.
    pub total: Tensor<1>,
    /// Mean squared translation error, m².
    pub translation: f64,
    /// Mean matrix Fisher NLL.
    pub rotation_nll: f64,
    /// Mean translation variance NLL.
    pub variance_nll: f64,
}

/// Matrices of a `[B, 3, 3]` tensor, row-major.
pub fn matrices(t: &Tensor<3>) -> Vec<Matrix3<f64>> {
    let v = t.clone().inner().try_to_vec_as::<f32>().expect("f32 data");
    v.chunks(9).map(|m| Matrix3::from_row_iterator(m.iter().map(|x| *x as f64))).collect()
}

/// Matrix Fisher NLL per sample, `[B]`: `−tr(Aᵀ R) + log c(A)`. `log c` and its gradient
/// `∂ log c/∂A` are computed in f64 on the CPU and enter as `⟨A, G⟩ + (log c − ⟨A₀, G⟩)`, so
/// the value is exact and the gradient with respect to `A` is `−R + ∂ log c/∂A`.
pub fn fisher_nll(fisher: &Tensor<3>, rotation: &Tensor<3>) -> Tensor<1> {
    let device = fisher.device();
    let [b, _, _] = fisher.dims();
    let (mut grads, mut offsets) = (Vec::with_capacity(9 * b), Vec::with_capacity(b));
    for a in matrices(fisher) {
        let (log_c, g) = log_normaliser_of(&a);
        offsets.push((log_c - a.component_mul(&g).sum()) as f32);
        grads.extend(g.transpose().iter().map(|x| *x as f32)); // row-major
    }
    let g = Tensor::<1>::from_floats(grads.as_slice(), &device).reshape([b, 3, 3]);
    let offset = Tensor::<1>::from_floats(offsets.as_slice(), &device);
    let trace = (fisher.clone() * rotation.clone()).sum_dim(2).sum_dim(1).reshape([b]);
    let log_c = (fisher.clone() * g).sum_dim(2).sum_dim(1).reshape([b]) + offset;
    log_c - trace
}

/// The loss of `output` against true rotations `[B, 3, 3]` and translations `[B, 3]`.
pub fn openvo_loss(output: &NetOutput, rotation: Tensor<3>, translation: Tensor<2>, weights: &LossWeights) -> Loss {
    let squared = (output.translation.clone() - translation).powi_scalar(2);
    let t_loss = squared.clone().sum_dim(1).mean();
    let nll = fisher_nll(&output.fisher, &rotation).mean();
    let lv = output.log_variance.clone();
    let var_nll = ((squared.detach() * (-lv.clone()).exp() + lv) * 0.5).sum_dim(1).mean();
    let scalar = |t: &Tensor<1>| t.clone().inner().into_scalar::<f32>() as f64;
    let (translation, rotation_nll, variance_nll) = (scalar(&t_loss), scalar(&nll), scalar(&var_nll));
    let total = t_loss + nll * weights.rotation + var_nll * weights.variance;
    Loss { total, translation, rotation_nll, variance_nll }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::fisher::negative_log_likelihood;

    #[test]
    fn nll_value_and_gradient_match_the_f64_reference() {
        let dev = Device::flex().autodiff();
        let a0 = Matrix3::new(30.0, 2.0, -1.0, 0.5, 25.0, 3.0, -2.0, 1.0, 40.0);
        let r = *nalgebra::Rotation3::from_euler_angles(0.05, -0.02, 0.1).matrix();
        let flat = |m: &Matrix3<f64>| m.transpose().iter().map(|x| *x as f32).collect::<Vec<_>>();
        let a = Tensor::<1>::from_floats(flat(&a0).as_slice(), &dev).reshape([1, 3, 3]).require_grad();
        let rt = Tensor::<1>::from_floats(flat(&r).as_slice(), &dev).reshape([1, 3, 3]);
        let nll = fisher_nll(&a, &rt);
        let value = nll.clone().inner().into_scalar::<f32>() as f64;
        assert!((value - negative_log_likelihood(&a0, &r)).abs() < 1e-3 * value.abs().max(1.0));
        let grads = nll.sum().backward();
        let g = matrices(&a.grad(&grads).unwrap().autodiff());
        let h = 1e-4;
        for i in 0..3 {
            for j in 0..3 {
                let (mut p, mut m) = (a0, a0);
                p[(i, j)] += h;
                m[(i, j)] -= h;
                let fd = (negative_log_likelihood(&p, &r) - negative_log_likelihood(&m, &r)) / (2.0 * h);
                assert!((fd - g[0][(i, j)]).abs() < 2e-3, "({i},{j}) fd {fd} vs {}", g[0][(i, j)]);
            }
        }
    }
}
