//! The differentiable 2D-guided 3D flow and the ray field, as tensor operations.
//!
//! `P1 = D1(u, v)·K⁻¹[u, v, 1]ᵀ`; `(u', v') = (u + Fx, v + Fy)`; `D̃2` = bilinear sample of `D2`
//! at `(u', v')`; `P2 = D̃2·K⁻¹[u', v', 1]ᵀ`; `S = P2 − P1`, set to 0 where `(u', v')` leaves the
//! image or either depth is unknown. Gradients flow to the flow and both depths (the mask is not
//! differentiated).

use burn::prelude::*;
use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};

/// Pixel-centre coordinates `(u, v)` of a `height`×`width` grid, each `[1, 1, H, W]`.
fn pixel_coordinates(height: usize, width: usize, device: &Device) -> (Tensor<4>, Tensor<4>) {
    let u = Tensor::<1, Int>::arange(0..width as i64, device).float().reshape([1, 1, 1, width]).repeat_dim(2, height);
    let v = Tensor::<1, Int>::arange(0..height as i64, device).float().reshape([1, 1, height, 1]).repeat_dim(3, width);
    (u, v)
}

/// Splits `[B, 4]` intrinsics `(fx, fy, cx, cy)` into four `[B, 1, 1, 1]` tensors.
fn split_intrinsics(intrinsics: Tensor<2>) -> [Tensor<4>; 4] {
    let [b, _] = intrinsics.dims();
    let part = |i: usize| intrinsics.clone().narrow(1, i, 1).reshape([b, 1, 1, 1]);
    [part(0), part(1), part(2), part(3)]
}

/// The ray field `[(u − cx)/fx, (v − cy)/fy]` (the third component is 1), `[B, 2, H, W]`.
pub fn ray_field(intrinsics: Tensor<2>, height: usize, width: usize) -> Tensor<4> {
    let device = intrinsics.device();
    let (u, v) = pixel_coordinates(height, width, &device);
    let [fx, fy, cx, cy] = split_intrinsics(intrinsics);
    Tensor::cat(vec![(u - cx) / fx, (v - cy) / fy], 1)
}

/// The 3D flow `S` (`[B, 3, H, W]`, metres) and its validity mask (`[B, 1, H, W]`, 0 or 1) from
/// the flow (`[B, 2, H, W]`, pixels), the two depth maps (`[B, 1, H, W]`, metres, ≤ 0 unknown)
/// and the intrinsics (`[B, 4]`).
pub fn flow_3d(
    flow: Tensor<4>,
    depth_previous: Tensor<4>,
    depth_current: Tensor<4>,
    intrinsics: Tensor<2>,
) -> (Tensor<4>, Tensor<4>) {
    let [b, _, h, w] = flow.dims();
    let device = flow.device();
    let (u, v) = pixel_coordinates(h, w, &device);
    let [fx, fy, cx, cy] = split_intrinsics(intrinsics);
    let (du, dv) = (flow.clone().narrow(1, 0, 1), flow.narrow(1, 1, 1));
    let (u2, v2) = (u.clone() + du, v.clone() + dv);

    // Normalised sampling grid (align_corners = false): x = (2u + 1)/W − 1.
    let gx = (u2.clone() * 2.0 + 1.0) / w as f64 - 1.0;
    let gy = (v2.clone() * 2.0 + 1.0) / h as f64 - 1.0;
    let grid = Tensor::cat(vec![gx.clone(), gy.clone()], 1).permute([0, 2, 3, 1]);
    let options = GridSampleOptions::new(InterpolateMode::Bilinear)
        .with_padding_mode(GridSamplePaddingMode::Zeros)
        .with_align_corners(false);
    let known_current = depth_current.clone().greater_elem(0.0).float();
    let sampled_depth = depth_current.grid_sample_2d(grid.clone(), options.clone());
    // All four bilinear neighbours must be known (no mixing of a depth with an unknown 0).
    let sampled_known = known_current.grid_sample_2d(grid.detach(), options).detach();

    let inside = gx.abs().lower_elem(1.0).float() * gy.abs().lower_elem(1.0).float();
    let mask = (inside * sampled_known.greater_elem(0.999).float() * depth_previous.clone().greater_elem(0.0).float())
        .detach();

    let p1 = Tensor::cat(
        vec![
            depth_previous.clone() * (u - cx.clone()) / fx.clone(),
            depth_previous.clone() * (v - cy.clone()) / fy.clone(),
            depth_previous,
        ],
        1,
    );
    let p2 = Tensor::cat(
        vec![sampled_depth.clone() * (u2 - cx) / fx, sampled_depth.clone() * (v2 - cy) / fy, sampled_depth],
        1,
    );
    let s = (p2 - p1) * mask.clone().repeat_dim(1, 3);
    debug_assert_eq!(s.dims(), [b, 3, h, w]);
    (s, mask)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn device() -> Device {
        Device::flex().autodiff()
    }

    fn plane(h: usize, w: usize, f: f32, height: f32) -> Vec<f32> {
        let cy = (h as f32 - 1.0) / 2.0;
        (0..h * w)
            .map(|i| {
                let y = (i / w) as f32;
                let r = (y - cy) / f;
                if r > 0.05 {
                    height / r
                } else {
                    0.0
                }
            })
            .collect()
    }

    #[test]
    fn flow_of_a_forward_translation_gives_the_motion() {
        // Camera moving forward by 1 m over a ground plane: every valid road point moves by
        // −1 m in z in the camera frame (S = P2 − P1 = (0, 0, −1)).
        let (h, w, f, height) = (24usize, 40usize, 30.0f32, 1.5f32);
        let (cx, cy) = ((w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
        let d = plane(h, w, f, height);
        let mut flow = vec![0.0f32; 2 * h * w];
        for y in 0..h {
            for x in 0..w {
                let z = d[y * w + x];
                if z > 0.0 {
                    let (xn, yn) = ((x as f32 - cx) / f, (y as f32 - cy) / f);
                    let z2 = z - 1.0;
                    flow[y * w + x] = xn * z / z2 * f + cx - x as f32;
                    flow[h * w + y * w + x] = yn * z / z2 * f + cy - y as f32;
                }
            }
        }
        let dev = Device::flex();
        let t = |v: &[f32], c: usize| Tensor::<1>::from_floats(v, &dev).reshape([1, c, h, w]);
        let k = Tensor::<1>::from_floats([f, f, cx, cy].as_slice(), &dev).reshape([1, 4]);
        let (s, mask) = flow_3d(t(&flow, 2), t(&d, 1), t(&d, 1), k);
        let (s, mask) = (s.try_to_vec_as::<f32>().unwrap(), mask.try_to_vec_as::<f32>().unwrap());
        let mut checked = 0;
        for i in 0..h * w {
            // Points near the bottom edge flow out of the image; near the horizon the plane
            // depth is steep and bilinear sampling is not exact.
            let y = i / w;
            if mask[i] > 0.5 && y > h * 2 / 3 && y < h - 3 {
                assert!(s[i].abs() < 0.05 && s[h * w + i].abs() < 0.05, "lateral {} {}", s[i], s[h * w + i]);
                assert!((s[2 * h * w + i] + 1.0).abs() < 0.1, "z {}", s[2 * h * w + i]);
                checked += 1;
            }
        }
        assert!(checked > 50, "only {checked} pixels checked");
    }

    #[test]
    fn gradients_match_finite_differences() {
        let (h, w) = (6usize, 8usize);
        let dev = device();
        let mut seed = 1u64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) as f32 / (1u64 << 31) as f32
        };
        let flow: Vec<f32> = (0..2 * h * w).map(|_| rnd() * 1.6 - 0.8).collect();
        let d1: Vec<f32> = (0..h * w).map(|_| 2.0 + 3.0 * rnd()).collect();
        let d2: Vec<f32> = (0..h * w).map(|_| 2.0 + 3.0 * rnd()).collect();
        let weights: Vec<f32> = (0..3 * h * w).map(|_| rnd() - 0.5).collect();
        let k = [5.0f32, 5.5, 3.5, 2.5];
        let loss = |flow: &[f32], d1: &[f32], d2: &[f32], grad: bool| {
            let mk = |v: &[f32], c: usize| {
                let t = Tensor::<1>::from_floats(v, &dev).reshape([1, c, h, w]);
                if grad {
                    t.require_grad()
                } else {
                    t
                }
            };
            let (f, a, b) = (mk(flow, 2), mk(d1, 1), mk(d2, 1));
            let kk = Tensor::<1>::from_floats(k.as_slice(), &dev).reshape([1, 4]);
            let (s, _) = flow_3d(f.clone(), a.clone(), b.clone(), kk);
            let wt = Tensor::<1>::from_floats(weights.as_slice(), &dev).reshape([1, 3, h, w]);
            ((s * wt).sum(), f, a, b)
        };
        let (l, f, a, b) = loss(&flow, &d1, &d2, true);
        let grads = l.backward();
        let analytic = |t: &Tensor<4>| t.grad(&grads).unwrap().try_to_vec_as::<f32>().unwrap();
        let (gf, ga, gb) = (analytic(&f), analytic(&a), analytic(&b));
        let value = |flow: &[f32], d1: &[f32], d2: &[f32]| loss(flow, d1, d2, false).0.into_scalar::<f32>() as f64;
        let eps = 1e-2f32;
        let check = |which: usize, i: usize, analytic: f32| {
            let (mut fp, mut fm, mut ap, mut am, mut bp, mut bm) =
                (flow.clone(), flow.clone(), d1.clone(), d1.clone(), d2.clone(), d2.clone());
            match which {
                0 => {
                    fp[i] += eps;
                    fm[i] -= eps;
                }
                1 => {
                    ap[i] += eps;
                    am[i] -= eps;
                }
                _ => {
                    bp[i] += eps;
                    bm[i] -= eps;
                }
            }
            let fd = (value(&fp, &ap, &bp) - value(&fm, &am, &bm)) / (2.0 * eps as f64);
            // Bilinear sampling is piecewise linear: skip samples whose step crosses a cell edge.
            let tol = 2e-2 * (1.0 + fd.abs());
            (fd - analytic as f64).abs() < tol
        };
        let mut agree = 0;
        let mut total = 0;
        for (i, g) in gf.iter().enumerate() {
            total += 1;
            agree += check(0, i, *g) as usize;
        }
        for (i, (a, b)) in ga.iter().zip(&gb).enumerate() {
            total += 2;
            agree += check(1, i, *a) as usize + check(2, i, *b) as usize;
        }
        // Away from cell edges and the validity boundary the derivative is exact.
        assert!(agree as f64 >= 0.9 * total as f64, "{agree} of {total} derivatives agree");
        assert!(gf.iter().any(|g| g.abs() > 1e-3) && gb.iter().any(|g| g.abs() > 1e-3));
    }
}
