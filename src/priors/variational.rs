//! Variational refinement of a dense flow (the last stage of DIS, after Brox et al. 2004 and
//! OpenCV's `VariationalRefinement`): minimises, for an increment `(du, dv)` on top of the
//! current flow, a normalised brightness-constancy term (weight δ), a normalised
//! gradient-constancy term (γ) and a total-variation smoothness term (α), all with the robust
//! penaliser √(s² + ε²), by lagged fixed-point iterations of red–black SOR.
//!
//! The increment is kept in a checkerboard layout (the pixels with even and odd `x + y` in two
//! arrays), so that each half-sweep updates one colour from the other in parallel over rows.

use super::flow::FlowField;
use super::pyramid::{for_rows, for_rows2, ImageF32};

/// Weights and iteration counts of the refinement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VariationalParams {
    /// Outer (fixed-point) iterations; 0 turns the refinement off.
    pub fixed_point_iterations: usize,
    /// SOR sweeps per fixed-point iteration.
    pub sor_iterations: usize,
    /// SOR relaxation factor.
    pub omega: f32,
    /// Smoothness weight.
    pub alpha: f32,
    /// Gradient-constancy weight.
    pub gamma: f32,
    /// Brightness-constancy weight.
    pub delta: f32,
}

impl VariationalParams {
    /// OpenCV DIS's defaults.
    pub const DEFAULT: VariationalParams = VariationalParams {
        fixed_point_iterations: 5,
        sor_iterations: 5,
        omega: 1.6,
        alpha: 20.0,
        gamma: 10.0,
        delta: 5.0,
    };
    /// No refinement.
    pub const OFF: VariationalParams = VariationalParams { fixed_point_iterations: 0, ..Self::DEFAULT };
}

const EPS2: f32 = 1e-6;
const ZETA2: f32 = 1e-2;

fn derivative_x(img: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; w * h];
    for_rows(&mut out, w, |y, row| {
        let src = &img[y * w..(y + 1) * w];
        for x in 0..w {
            row[x] = 0.5 * (src[(x + 1).min(w - 1)] - src[x.saturating_sub(1)]);
        }
    });
    out
}

fn derivative_y(img: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; w * h];
    for_rows(&mut out, w, |y, row| {
        let (up, down) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            row[x] = 0.5 * (img[down * w + x] - img[up * w + x]);
        }
    });
    out
}

/// The linearised data term at one pixel: image derivatives averaged between I0 and warped I1,
/// and the temporal differences (all zero where the flow leaves the image).
#[derive(Clone, Copy, Default)]
struct DataTerm {
    ix: f32,
    iy: f32,
    iz: f32,
    ixx: f32,
    ixy: f32,
    iyy: f32,
    ixz: f32,
    iyz: f32,
}

fn data_terms(i0: &ImageF32, i1: &ImageF32, flow: &FlowField) -> Vec<DataTerm> {
    let (w, h) = (i0.width, i0.height);
    let (i0x, i0y) = (derivative_x(&i0.data, w, h), derivative_y(&i0.data, w, h));
    let (i0xx, i0xy, i0yy) = (derivative_x(&i0x, w, h), derivative_y(&i0x, w, h), derivative_y(&i0y, w, h));
    let (i1x, i1y) = (derivative_x(&i1.data, w, h), derivative_y(&i1.data, w, h));
    let (i1xx, i1xy, i1yy) = (derivative_x(&i1x, w, h), derivative_y(&i1x, w, h), derivative_y(&i1y, w, h));
    let i1_fields = [&i1.data, &i1x, &i1y, &i1xx, &i1xy, &i1yy];
    let mut terms = vec![DataTerm::default(); w * h];
    for_rows(&mut terms, w, |y, row| {
        for (x, term) in row.iter_mut().enumerate() {
            let i = y * w + x;
            let (tx, ty) = (x as f32 + flow.u[i], y as f32 + flow.v[i]);
            if !(tx >= 0.0 && ty >= 0.0 && tx <= (w - 1) as f32 && ty <= (h - 1) as f32) {
                continue;
            }
            // One set of bilinear weights for I1 and all its derivatives.
            let (x0, y0) = (tx as usize, ty as usize);
            let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
            let (fx, fy) = (tx - x0 as f32, ty - y0 as f32);
            let (a, b, c, d) = (y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1);
            let (wa, wb, wc, wd) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
            let [wi, wx, wy, wxx, wxy, wyy] = i1_fields.map(|f| wa * f[a] + wb * f[b] + wc * f[c] + wd * f[d]);
            *term = DataTerm {
                ix: 0.5 * (i0x[i] + wx),
                iy: 0.5 * (i0y[i] + wy),
                iz: wi - i0.data[i],
                ixx: 0.5 * (i0xx[i] + wxx),
                ixy: 0.5 * (i0xy[i] + wxy),
                iyy: 0.5 * (i0yy[i] + wyy),
                ixz: wx - i0x[i],
                iyz: wy - i0y[i],
            };
        }
    });
    terms
}

/// A field in checkerboard layout: `colour[c][y * half + k]` is pixel `x = 2k + ((y + c) % 2)`.
struct Checker<T> {
    w: usize,
    half: usize,
    colour: [Vec<T>; 2],
}

impl<T: Copy + Default + Send + Sync> Checker<T> {
    fn filled(w: usize, h: usize, value: T) -> Self {
        let half = w.div_ceil(2);
        Checker { w, half, colour: [vec![value; half * h], vec![value; half * h]] }
    }

    #[inline]
    fn get(&self, x: usize, y: usize) -> T {
        self.colour[(x + y) % 2][y * self.half + x / 2]
    }

    fn to_dense(&self, h: usize) -> Vec<T> {
        let mut out = vec![T::default(); self.w * h];
        for_rows(&mut out, self.w, |y, row| {
            for (x, v) in row.iter_mut().enumerate() {
                *v = self.colour[(x + y) % 2][y * self.half + x / 2];
            }
        });
        out
    }
}

/// The linear equations of one pixel in one fixed-point iteration, for SOR: the edge weights to
/// its four neighbours (zero where there is none), the reciprocal diagonals, the coupling and the
/// constant parts of the right-hand sides.
#[derive(Clone, Copy, Default)]
struct PixelSystem {
    left: f32,
    right: f32,
    up: f32,
    down: f32,
    inv_u: f32,
    inv_v: f32,
    a12: f32,
    rhs_u: f32,
    rhs_v: f32,
}

/// Refines `flow` (from `i0` to `i1`) in place.
pub(super) fn refine(i0: &ImageF32, i1: &ImageF32, flow: &mut FlowField, p: &VariationalParams) {
    let (w, h) = (i0.width, i0.height);
    if p.fixed_point_iterations == 0 || w < 3 || h < 3 {
        return;
    }
    let terms = data_terms(i0, i1, flow);
    let mut du = Checker::filled(w, h, 0.0f32);
    let mut dv = Checker::filled(w, h, 0.0f32);
    let mut systems = Checker::filled(w, h, PixelSystem::default());
    let mut smooth = vec![0.0f32; w * h];
    for _ in 0..p.fixed_point_iterations {
        // Smoothness weight of the edges to the right of and below each pixel, from the forward
        // differences of the whole flow.
        let half_alpha = 0.5 * p.alpha;
        for_rows(&mut smooth, w, |y, row| {
            let yd = (y + 1).min(h - 1);
            for (x, weight) in row.iter_mut().enumerate() {
                let (i, xr) = (y * w + x, (x + 1).min(w - 1));
                let (ir, id) = (y * w + xr, yd * w + x);
                let (u0, v0) = (flow.u[i] + du.get(x, y), flow.v[i] + dv.get(x, y));
                let ux = flow.u[ir] + du.get(xr, y) - u0;
                let uy = flow.u[id] + du.get(x, yd) - u0;
                let vx = flow.v[ir] + dv.get(xr, y) - v0;
                let vy = flow.v[id] + dv.get(x, yd) - v0;
                *weight = half_alpha / (ux * ux + uy * uy + vx * vx + vy * vy + EPS2).sqrt();
            }
        });
        let half = systems.half;
        for (colour, field) in systems.colour.iter_mut().enumerate() {
            for_rows(field, half, |y, row| {
                let offset = (y + colour) % 2;
                for (k, sys) in row.iter_mut().enumerate() {
                    let x = 2 * k + offset;
                    if x < w {
                        *sys =
                            pixel_system(x, y, w, h, &terms[y * w + x], du.get(x, y), dv.get(x, y), &smooth, flow, p);
                    }
                }
            });
        }
        for _ in 0..p.sor_iterations {
            for colour in 0..2 {
                sor_half_sweep(colour, &mut du, &mut dv, &systems, h, p.omega);
            }
        }
    }
    let (du, dv) = (du.to_dense(h), dv.to_dense(h));
    for i in 0..w * h {
        flow.u[i] += du[i];
        flow.v[i] += dv[i];
    }
}

/// The equations of pixel `(x, y)` at the increment `(a, b)` of the current fixed-point iteration.
#[allow(clippy::too_many_arguments)]
#[inline]
fn pixel_system(
    x: usize,
    y: usize,
    w: usize,
    h: usize,
    t: &DataTerm,
    a: f32,
    b: f32,
    smooth: &[f32],
    flow: &FlowField,
    p: &VariationalParams,
) -> PixelSystem {
    // ψ'(r²/n)/n for each normalised constancy term, as one reciprocal square root:
    // (w/2) / (√(r²/n + ε²) · n) = (w/2) / √(r²·n + ε²·n²).
    let robust = |weight: f32, r: f32, n: f32| 0.5 * weight / (r * r * n + EPS2 * n * n).sqrt();
    let rd = t.iz + t.ix * a + t.iy * b;
    let wd = robust(p.delta, rd, t.ix * t.ix + t.iy * t.iy + ZETA2);
    let rgx = t.ixz + t.ixx * a + t.ixy * b;
    let wgx = robust(p.gamma, rgx, t.ixx * t.ixx + t.ixy * t.ixy + ZETA2);
    let rgy = t.iyz + t.ixy * a + t.iyy * b;
    let wgy = robust(p.gamma, rgy, t.ixy * t.ixy + t.iyy * t.iyy + ZETA2);
    let a11 = wd * t.ix * t.ix + wgx * t.ixx * t.ixx + wgy * t.ixy * t.ixy;
    let a12 = wd * t.ix * t.iy + wgx * t.ixx * t.ixy + wgy * t.ixy * t.iyy;
    let a22 = wd * t.iy * t.iy + wgx * t.ixy * t.ixy + wgy * t.iyy * t.iyy;
    // The system is written for the increment, so the data constants are the residuals at zero
    // increment.
    let b1 = -(wd * t.iz * t.ix + wgx * t.ixz * t.ixx + wgy * t.iyz * t.ixy);
    let b2 = -(wd * t.iz * t.iy + wgx * t.ixz * t.ixy + wgy * t.iyz * t.iyy);
    let i = y * w + x;
    let left = if x > 0 { smooth[i - 1] } else { 0.0 };
    let right = if x + 1 < w { smooth[i] } else { 0.0 };
    let up = if y > 0 { smooth[i - w] } else { 0.0 };
    let down = if y + 1 < h { smooth[i] } else { 0.0 };
    // Σ weight · (neighbour − pixel) of the current flow (the increment's part is SOR's).
    let pull = |f: &[f32]| {
        let c = f[i];
        let at = |j: usize| f[j] - c;
        left * at(i.saturating_sub(1))
            + right * at((i + 1).min(w * h - 1))
            + up * at(i.saturating_sub(w))
            + down * at((i + w).min(w * h - 1))
    };
    let sum = left + right + up + down;
    PixelSystem {
        left,
        right,
        up,
        down,
        inv_u: 1.0 / (a11 + sum),
        inv_v: 1.0 / (a22 + sum),
        a12,
        rhs_u: b1 + pull(&flow.u),
        rhs_v: b2 + pull(&flow.v),
    }
}

/// Row `y` of a checkerboard colour.
fn checker_row(field: &[f32], half: usize, y: usize) -> &[f32] {
    &field[y * half..(y + 1) * half]
}

/// Updates the pixels of one colour from their neighbours (all of the other colour).
fn sor_half_sweep(
    colour: usize,
    du: &mut Checker<f32>,
    dv: &mut Checker<f32>,
    systems: &Checker<PixelSystem>,
    h: usize,
    omega: f32,
) {
    let (w, half) = (du.w, du.half);
    let [du_a, du_b] = &mut du.colour;
    let [dv_a, dv_b] = &mut dv.colour;
    let (du_mine, du_other, dv_mine, dv_other) =
        if colour == 0 { (du_a, &*du_b, dv_a, &*dv_b) } else { (du_b, &*du_a, dv_b, &*dv_a) };
    let systems = &systems.colour[colour];
    for_rows2(du_mine, dv_mine, half, half, |y, ru, rv| {
        let offset = (y + colour) % 2;
        // Missing neighbours have weight zero, so any row stands in for them.
        let (up, down) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let (ou, ouu, oud) =
            (checker_row(du_other, half, y), checker_row(du_other, half, up), checker_row(du_other, half, down));
        let (ov, ovu, ovd) =
            (checker_row(dv_other, half, y), checker_row(dv_other, half, up), checker_row(dv_other, half, down));
        let sys_row = &systems[y * half..(y + 1) * half];
        let count = if offset == 0 { w.div_ceil(2) } else { w / 2 };
        for k in 0..count {
            // Columns of the left and right neighbours in the other colour's row.
            let (kl, kr) = if offset == 0 { (k.saturating_sub(1), k) } else { (k, (k + 1).min(half - 1)) };
            let s = &sys_row[k];
            let su = s.rhs_u + s.left * ou[kl] + s.right * ou[kr] + s.up * ouu[k] + s.down * oud[k];
            let new_u = (su - s.a12 * rv[k]) * s.inv_u;
            ru[k] = (1.0 - omega) * ru[k] + omega * new_u;
            let sv = s.rhs_v + s.left * ov[kl] + s.right * ov[kr] + s.up * ovu[k] + s.down * ovd[k];
            let new_v = (sv - s.a12 * ru[k]) * s.inv_v;
            rv[k] = (1.0 - omega) * rv[k] + omega * new_v;
        }
    });
}
