//! Variational refinement of a dense flow (the last stage of DIS, after Brox et al. 2004 and
//! OpenCV's `VariationalRefinement`): minimises, for an increment `(du, dv)` on top of the
//! current flow, a normalised brightness-constancy term (weight δ), a normalised
//! gradient-constancy term (γ) and a total-variation smoothness term (α), all with the robust
//! penaliser √(s² + ε²), by lagged fixed-point iterations of red–black SOR.
//!
//! Everything a sweep reads is kept in a checkerboard layout (the pixels with even and odd
//! `x + y` in two arrays), one array per quantity, so that each half-sweep and each fixed-point
//! iteration's linearisation is an element-wise loop over contiguous rows, which the compiler
//! turns into vector instructions: the same arithmetic, in the same order, as pixel by pixel.

use super::flow::FlowField;
use super::pyramid::{for_rows, for_rows2, for_rows_of, ImageF32};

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

/// Central differences along rows (one-sided at the ends), halved.
fn derivative_x(img: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; w * h];
    for_rows(&mut out, w, |y, row| {
        let src = &img[y * w..(y + 1) * w];
        row[0] = 0.5 * (src[1.min(w - 1)] - src[0]);
        if w > 2 {
            for (d, (next, previous)) in row[1..w - 1].iter_mut().zip(src[2..].iter().zip(&src[..w - 2])) {
                *d = 0.5 * (next - previous);
            }
        }
        if w > 1 {
            row[w - 1] = 0.5 * (src[w - 1] - src[w - 2]);
        }
    });
    out
}

/// Central differences along columns (one-sided at the ends), halved.
fn derivative_y(img: &[f32], w: usize, h: usize) -> Vec<f32> {
    let mut out = vec![0.0f32; w * h];
    for_rows(&mut out, w, |y, row| {
        let (up, down) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let (above, below) = (&img[up * w..(up + 1) * w], &img[down * w..(down + 1) * w]);
        for (d, (b, a)) in row.iter_mut().zip(below.iter().zip(above)) {
            *d = 0.5 * (b - a);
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

/// The derivatives the data terms need: of I0, and of I1 (sampled where the flow takes each
/// pixel).
struct Derivatives<'a> {
    i0: &'a ImageF32,
    i0x: Vec<f32>,
    i0y: Vec<f32>,
    i0xx: Vec<f32>,
    i0xy: Vec<f32>,
    i0yy: Vec<f32>,
    /// I1 and its derivatives x, y, xx, xy, yy.
    i1: [Vec<f32>; 6],
}

impl<'a> Derivatives<'a> {
    fn new(i0: &'a ImageF32, i1: &ImageF32) -> Self {
        let (w, h) = (i0.width, i0.height);
        let (i0x, i0y) = (derivative_x(&i0.data, w, h), derivative_y(&i0.data, w, h));
        let (i0xx, i0xy, i0yy) = (derivative_x(&i0x, w, h), derivative_y(&i0x, w, h), derivative_y(&i0y, w, h));
        let (i1x, i1y) = (derivative_x(&i1.data, w, h), derivative_y(&i1.data, w, h));
        let (i1xx, i1xy, i1yy) = (derivative_x(&i1x, w, h), derivative_y(&i1x, w, h), derivative_y(&i1y, w, h));
        Derivatives { i0, i0x, i0y, i0xx, i0xy, i0yy, i1: [i1.data.clone(), i1x, i1y, i1xx, i1xy, i1yy] }
    }

    /// The data term of pixel `(x, y)` under `flow`.
    #[inline]
    fn term(&self, x: usize, y: usize, flow: &FlowField) -> DataTerm {
        let (w, h) = (self.i0.width, self.i0.height);
        let i = y * w + x;
        let (tx, ty) = (x as f32 + flow.u[i], y as f32 + flow.v[i]);
        if !(tx >= 0.0 && ty >= 0.0 && tx <= (w - 1) as f32 && ty <= (h - 1) as f32) {
            return DataTerm::default();
        }
        // One set of bilinear weights for I1 and all its derivatives.
        let (x0, y0) = (tx as usize, ty as usize);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (fx, fy) = (tx - x0 as f32, ty - y0 as f32);
        let (a, b, c, d) = (y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1);
        let (wa, wb, wc, wd) = ((1.0 - fx) * (1.0 - fy), fx * (1.0 - fy), (1.0 - fx) * fy, fx * fy);
        // Written out: through `array::from_fn` each sample was a call (6 % of a flow's
        // instructions).
        let sample = |f: &[f32]| wa * f[a] + wb * f[b] + wc * f[c] + wd * f[d];
        let [i1, i1x, i1y, i1xx, i1xy, i1yy] = &self.i1;
        let (wi, wx, wy, wxx, wxy, wyy) =
            (sample(i1), sample(i1x), sample(i1y), sample(i1xx), sample(i1xy), sample(i1yy));
        DataTerm {
            ix: 0.5 * (self.i0x[i] + wx),
            iy: 0.5 * (self.i0y[i] + wy),
            iz: wi - self.i0.data[i],
            ixx: 0.5 * (self.i0xx[i] + wxx),
            ixy: 0.5 * (self.i0xy[i] + wxy),
            iyy: 0.5 * (self.i0yy[i] + wyy),
            ixz: wx - self.i0x[i],
            iyz: wy - self.i0y[i],
        }
    }
}

/// The checkerboard layout of a `w × h` field: colour `c` holds the pixels with `(x + y) % 2 ==
/// c`, row by row in `half` slots (the last one unused in the rows with fewer pixels of it).
#[derive(Clone, Copy)]
struct Layout {
    w: usize,
    h: usize,
    half: usize,
}

impl Layout {
    fn new(w: usize, h: usize) -> Self {
        Layout { w, h, half: w.div_ceil(2) }
    }

    /// The column of the first pixel of `colour` in row `y`.
    #[inline]
    fn offset(&self, colour: usize, y: usize) -> usize {
        (y + colour) % 2
    }

    /// The pixels of `colour` in row `y`.
    #[inline]
    fn count(&self, colour: usize, y: usize) -> usize {
        if self.offset(colour, y) == 0 {
            self.w.div_ceil(2)
        } else {
            self.w / 2
        }
    }

    /// Both colours, zero.
    fn zeros(&self) -> [Vec<f32>; 2] {
        [vec![0.0; self.half * self.h], vec![0.0; self.half * self.h]]
    }

    /// The dense `w × h` field of both colours.
    fn to_dense(self, field: &[Vec<f32>; 2]) -> Vec<f32> {
        let mut out = vec![0.0f32; self.w * self.h];
        for (y, row) in out.chunks_mut(self.w).enumerate() {
            // Row y's even columns are colour y % 2's, its odd ones the other's.
            let even = &field[y % 2][y * self.half..(y + 1) * self.half];
            let odd = &field[(y + 1) % 2][y * self.half..(y + 1) * self.half];
            for (k, pair) in row.chunks_mut(2).enumerate() {
                pair[0] = even[k];
                if let Some(v) = pair.get_mut(1) {
                    *v = odd[k];
                }
            }
        }
        out
    }
}

/// Quantities of one colour, `count` planes of `half` slots per row: row `y`'s plane `p` is
/// `data[(y · count + p) · half ..][..half]`, so that a row's planes are one chunk (for rows in
/// parallel) and each plane a contiguous slice (for vector instructions).
struct Planes {
    count: usize,
    half: usize,
    data: Vec<f32>,
}

impl Planes {
    fn zeros(count: usize, layout: &Layout) -> Self {
        Planes { count, half: layout.half, data: vec![0.0; count * layout.half * layout.h] }
    }

    /// Row `y`'s planes.
    fn row(&self, y: usize) -> &[f32] {
        let len = self.count * self.half;
        &self.data[y * len..(y + 1) * len]
    }
}

/// Planes of [`fixed_terms`], fixed over a refinement: the data terms (`ix, iy, iz, ixx, ixy,
/// iyy, ixz, iyz`), each constancy term's normaliser `n` and `ε²·n²` (brightness, x-gradient,
/// y-gradient), and the differences of the flow being refined to its left, right, upper and
/// lower neighbours (`f[j] − f[i]`, of `u` then of `v`; the pixel's own value where a neighbour
/// is missing, whose edge weight is zero).
mod fixed {
    /// The eight data terms.
    pub const DATA: usize = 0;
    /// `n`, `ε²n²` of each constancy term.
    pub const NORM: usize = 8;
    /// `u`'s four differences, then `v`'s.
    pub const PULL: usize = 14;
    /// All of them.
    pub const COUNT: usize = 22;
}

/// Planes of one fixed-point iteration's equations, for SOR: the edge weights to the left,
/// right, upper and lower neighbours (zero where there is none), the reciprocal diagonals of
/// `u` and `v`, their coupling `a12`, and the right-hand sides of `u` and `v`.
const SYSTEM_PLANES: usize = 9;

/// The fixed planes ([`fixed`]) of `colour`.
fn fixed_terms(layout: &Layout, colour: usize, derivatives: &Derivatives<'_>, flow: &FlowField) -> Planes {
    let (w, n) = (layout.w, layout.w * layout.h);
    let mut out = Planes::zeros(fixed::COUNT, layout);
    let half = layout.half;
    // In parallel as the data terms were over the pixels (a row's planes are many fields' worth).
    for_rows_of(&mut out.data, fixed::COUNT * half, n, |y, row| {
        let (offset, count) = (layout.offset(colour, y), layout.count(colour, y));
        let mut planes = row.chunks_mut(half).map(|plane| &mut plane[..count]);
        let planes: [&mut [f32]; fixed::COUNT] = std::array::from_fn(|_| planes.next().expect("all planes"));
        let [ix, iy, iz, ixx, ixy, iyy, ixz, iyz, nd, end, ngx, engx, ngy, engy, pul, pur, puu, pud, pvl, pvr, pvu, pvd] =
            planes;
        for k in 0..count {
            let (x, i) = (2 * k + offset, y * w + 2 * k + offset);
            let t = derivatives.term(x, y, flow);
            (ix[k], iy[k], iz[k], ixx[k], ixy[k], iyy[k], ixz[k], iyz[k]) =
                (t.ix, t.iy, t.iz, t.ixx, t.ixy, t.iyy, t.ixz, t.iyz);
            // Each constancy term's normaliser and ε²·n².
            let normalise = |s: f32| {
                let norm = s + ZETA2;
                (norm, EPS2 * norm * norm)
            };
            (nd[k], end[k]) = normalise(t.ix * t.ix + t.iy * t.iy);
            (ngx[k], engx[k]) = normalise(t.ixx * t.ixx + t.ixy * t.ixy);
            (ngy[k], engy[k]) = normalise(t.ixy * t.ixy + t.iyy * t.iyy);
            let (l, r, u, d) = (i.saturating_sub(1), (i + 1).min(n - 1), i.saturating_sub(w), (i + w).min(n - 1));
            let (fu, fv) = (&flow.u, &flow.v);
            (pul[k], pur[k], puu[k], pud[k]) = (fu[l] - fu[i], fu[r] - fu[i], fu[u] - fu[i], fu[d] - fu[i]);
            (pvl[k], pvr[k], pvu[k], pvd[k]) = (fv[l] - fv[i], fv[r] - fv[i], fv[u] - fv[i], fv[d] - fv[i]);
        }
    });
    out
}

/// Refines `flow` (from `i0` to `i1`) in place.
pub(super) fn refine(i0: &ImageF32, i1: &ImageF32, flow: &mut FlowField, p: &VariationalParams) {
    let (w, h) = (i0.width, i0.height);
    if p.fixed_point_iterations == 0 || w < 3 || h < 3 {
        return;
    }
    let layout = Layout::new(w, h);
    let derivatives = Derivatives::new(i0, i1);
    let fixed = [0, 1].map(|colour| fixed_terms(&layout, colour, &derivatives, flow));
    drop(derivatives);
    let mut du = layout.zeros();
    let mut dv = layout.zeros();
    let mut systems = [0, 1].map(|_| Planes::zeros(SYSTEM_PLANES, &layout));
    let mut smooth = vec![0.0f32; w * h];
    for _ in 0..p.fixed_point_iterations {
        // Smoothness weight of the edges to the right of and below each pixel, from the forward
        // differences of the whole flow.
        let mut u = layout.to_dense(&du);
        let mut v = layout.to_dense(&dv);
        for (a, b) in u.iter_mut().zip(&flow.u) {
            *a += b;
        }
        for (a, b) in v.iter_mut().zip(&flow.v) {
            *a += b;
        }
        let half_alpha = 0.5 * p.alpha;
        for_rows(&mut smooth, w, |y, row| {
            let yd = (y + 1).min(h - 1);
            let (u0, v0) = (&u[y * w..(y + 1) * w], &v[y * w..(y + 1) * w]);
            let (ud, vd) = (&u[yd * w..(yd + 1) * w], &v[yd * w..(yd + 1) * w]);
            #[cfg(target_arch = "x86_64")]
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU has AVX2.
                return unsafe { smoothness_row_avx2([u0, ud, v0, vd], row, half_alpha) };
            }
            smoothness_row([u0, ud, v0, vd], row, half_alpha)
        });
        for (colour, (fixed, system)) in fixed.iter().zip(systems.iter_mut()).enumerate() {
            linearise(&layout, colour, fixed, &du[colour], &dv[colour], &smooth, system, p);
        }
        for _ in 0..p.sor_iterations {
            for (colour, system) in systems.iter().enumerate() {
                sor_half_sweep(&layout, colour, &mut du, &mut dv, system, p.omega);
            }
        }
    }
    let (du, dv) = (layout.to_dense(&du), layout.to_dense(&dv));
    for i in 0..w * h {
        flow.u[i] += du[i];
        flow.v[i] += dv[i];
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn smoothness_row_avx2(flow: [&[f32]; 4], row: &mut [f32], half_alpha: f32) {
    smoothness_row(flow, row, half_alpha)
}

/// The smoothness weights of one row's edges to the right and below (`flow`: the row's `u`, the
/// next row's `u`, then the same of `v`).
#[inline(always)]
fn smoothness_row(flow: [&[f32]; 4], row: &mut [f32], half_alpha: f32) {
    let [u0, ud, v0, vd] = flow;
    let w = row.len();
    let weight =
        |ux: f32, uy: f32, vx: f32, vy: f32| half_alpha / (ux * ux + uy * uy + vx * vx + vy * vy + EPS2).sqrt();
    for x in 0..w - 1 {
        row[x] = weight(u0[x + 1] - u0[x], ud[x] - u0[x], v0[x + 1] - v0[x], vd[x] - v0[x]);
    }
    let x = w - 1;
    // The last column has no right neighbour: its differences along x are zero.
    row[x] = weight(0.0, ud[x] - u0[x], 0.0, vd[x] - v0[x]);
}

/// The equations ([`SYSTEM_PLANES`]) of the pixels of `colour` at the increment `(du, dv)` of the
/// current fixed-point iteration, `smooth` the dense edge weights.
#[allow(clippy::too_many_arguments)]
fn linearise(
    layout: &Layout,
    colour: usize,
    fixed: &Planes,
    du: &[f32],
    dv: &[f32],
    smooth: &[f32],
    systems: &mut Planes,
    p: &VariationalParams,
) {
    let inputs = Linearisation { layout, colour, fixed, du, dv, smooth, p };
    let (half, h) = (layout.half, layout.h);
    for_rows_of(&mut systems.data, SYSTEM_PLANES * half, half * h, |y, out| {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { inputs.row_avx2(y, out) };
        }
        inputs.row(y, out)
    });
}

/// What [`linearise`] reads.
struct Linearisation<'a> {
    layout: &'a Layout,
    colour: usize,
    fixed: &'a Planes,
    du: &'a [f32],
    dv: &'a [f32],
    smooth: &'a [f32],
    p: &'a VariationalParams,
}

impl Linearisation<'_> {
    /// [`Self::row`] in AVX2 registers (the same arithmetic in the same order, eight lanes at a
    /// time instead of four).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn row_avx2(&self, y: usize, out: &mut [f32]) {
        self.row(y, out)
    }

    /// Row `y`'s equations, into `out` (its [`SYSTEM_PLANES`] planes).
    #[inline(always)]
    fn row(&self, y: usize, out: &mut [f32]) {
        let Linearisation { layout, colour, fixed, du, dv, smooth, p } = *self;
        let (w, h, half) = (layout.w, layout.h, layout.half);
        // ψ'(r²/n)/n for each normalised constancy term, as one reciprocal square root:
        // (w/2) / (√(r²/n + ε²) · n) = (w/2) / √(r²·n + ε²·n²).
        let robust = |weight: f32, r: f32, n: f32, en: f32| 0.5 * weight / (r * r * n + en).sqrt();
        let (offset, count) = (layout.offset(colour, y), layout.count(colour, y));
        let mut planes = out.chunks_mut(half).map(|plane| &mut plane[..count]);
        let [left, right, up, down, inv_u, inv_v, a12_out, rhs_u, rhs_v] =
            std::array::from_fn(|_| planes.next().expect("nine planes"));
        // The edge weights (those to the right and below are the pixel's own).
        for k in 0..count {
            let (x, i) = (2 * k + offset, y * w + 2 * k + offset);
            left[k] = if x > 0 { smooth[i - 1] } else { 0.0 };
            right[k] = if x + 1 < w { smooth[i] } else { 0.0 };
            up[k] = if y > 0 { smooth[i - w] } else { 0.0 };
            down[k] = if y + 1 < h { smooth[i] } else { 0.0 };
        }
        let row = fixed.row(y);
        let plane = |p: usize| &row[p * half..p * half + count];
        let [ix, iy, iz, ixx, ixy, iyy, ixz, iyz] = std::array::from_fn(|p| plane(fixed::DATA + p));
        let [nd, end, ngx, engx, ngy, engy] = std::array::from_fn(|p| plane(fixed::NORM + p));
        let [pul, pur, puu, pud, pvl, pvr, pvu, pvd] = std::array::from_fn(|p| plane(fixed::PULL + p));
        let (a, b) = (&du[y * half..y * half + count], &dv[y * half..y * half + count]);
        for k in 0..count {
            let rd = iz[k] + ix[k] * a[k] + iy[k] * b[k];
            let wd = robust(p.delta, rd, nd[k], end[k]);
            let rgx = ixz[k] + ixx[k] * a[k] + ixy[k] * b[k];
            let wgx = robust(p.gamma, rgx, ngx[k], engx[k]);
            let rgy = iyz[k] + ixy[k] * a[k] + iyy[k] * b[k];
            let wgy = robust(p.gamma, rgy, ngy[k], engy[k]);
            let a11 = wd * ix[k] * ix[k] + wgx * ixx[k] * ixx[k] + wgy * ixy[k] * ixy[k];
            let a12 = wd * ix[k] * iy[k] + wgx * ixx[k] * ixy[k] + wgy * ixy[k] * iyy[k];
            let a22 = wd * iy[k] * iy[k] + wgx * ixy[k] * ixy[k] + wgy * iyy[k] * iyy[k];
            // The system is written for the increment, so the data constants are the residuals at
            // zero increment.
            let b1 = -(wd * iz[k] * ix[k] + wgx * ixz[k] * ixx[k] + wgy * iyz[k] * ixy[k]);
            let b2 = -(wd * iz[k] * iy[k] + wgx * ixz[k] * ixy[k] + wgy * iyz[k] * iyy[k]);
            let (l, r, u, d) = (left[k], right[k], up[k], down[k]);
            let sum = l + r + u + d;
            inv_u[k] = 1.0 / (a11 + sum);
            inv_v[k] = 1.0 / (a22 + sum);
            a12_out[k] = a12;
            // Σ weight · (neighbour − pixel) of the flow being refined (the increment's is SOR's).
            rhs_u[k] = b1 + (l * pul[k] + r * pur[k] + u * puu[k] + d * pud[k]);
            rhs_v[k] = b2 + (l * pvl[k] + r * pvr[k] + u * pvu[k] + d * pvd[k]);
        }
    }
}

/// Updates the pixels of `colour` from their neighbours (all of the other colour).
fn sor_half_sweep(
    layout: &Layout,
    colour: usize,
    du: &mut [Vec<f32>; 2],
    dv: &mut [Vec<f32>; 2],
    systems: &Planes,
    omega: f32,
) {
    let (h, half) = (layout.h, layout.half);
    let [du_a, du_b] = du;
    let [dv_a, dv_b] = dv;
    let (du_mine, du_other, dv_mine, dv_other) =
        if colour == 0 { (du_a, &*du_b, dv_a, &*dv_b) } else { (du_b, &*du_a, dv_b, &*dv_a) };
    for_rows2(du_mine, dv_mine, half, half, |y, ru, rv| {
        let (offset, count) = (layout.offset(colour, y), layout.count(colour, y));
        // Missing neighbours have weight zero, so any row stands in for them.
        let (up, down) = (y.saturating_sub(1), (y + 1).min(h - 1));
        let (ou, ouu, oud) = (row_of(du_other, half, y), row_of(du_other, half, up), row_of(du_other, half, down));
        let (ov, ovu, ovd) = (row_of(dv_other, half, y), row_of(dv_other, half, up), row_of(dv_other, half, down));
        let row = systems.row(y);
        // The other colour's columns left and right of slot k are k − 1 and k where this row
        // starts at column 0, k and k + 1 where it starts at 1 (clamped: the weight is zero there).
        let spans: [(std::ops::Range<usize>, usize, usize); 2] = if offset == 0 {
            [(0..1, 0, 0), (1..count, 0, 1)]
        } else {
            let m = count.min(half - 1);
            [(0..m, 0, 1), (m..count, m, m)]
        };
        for (slots, left_start, right_start) in spans {
            let n = slots.len();
            let plane = |p: usize| &row[p * half + slots.start..p * half + slots.end];
            let sys: [&[f32]; SYSTEM_PLANES] = std::array::from_fn(plane);
            let (uu, ud) = (&ouu[slots.clone()], &oud[slots.clone()]);
            let (vu, vd) = (&ovu[slots.clone()], &ovd[slots.clone()]);
            sor_span(
                &sys,
                [&ou[left_start..left_start + n], &ou[right_start..right_start + n], uu, ud],
                [&ov[left_start..left_start + n], &ov[right_start..right_start + n], vu, vd],
                &mut ru[slots.clone()],
                &mut rv[slots],
                omega,
            );
        }
    });
}

/// Row `y` of a colour of `half` slots a row.
fn row_of(field: &[f32], half: usize, y: usize) -> &[f32] {
    &field[y * half..(y + 1) * half]
}

/// One SOR update of the slots in `ru`, `rv` (their equations `sys`, the other colour's
/// increments left, right, up and down of each in `nu`, `nv`), in AVX2 registers where the CPU
/// has them (the same arithmetic in the same order, eight lanes at a time instead of four).
fn sor_span(
    sys: &[&[f32]; SYSTEM_PLANES],
    nu: [&[f32]; 4],
    nv: [&[f32]; 4],
    ru: &mut [f32],
    rv: &mut [f32],
    omega: f32,
) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2.
        return unsafe { sor_span_avx2(sys, nu, nv, ru, rv, omega) };
    }
    sor_span_body(sys, nu, nv, ru, rv, omega)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn sor_span_avx2(
    sys: &[&[f32]; SYSTEM_PLANES],
    nu: [&[f32]; 4],
    nv: [&[f32]; 4],
    ru: &mut [f32],
    rv: &mut [f32],
    omega: f32,
) {
    sor_span_body(sys, nu, nv, ru, rv, omega)
}

/// [`sor_span`]'s work.
#[inline(always)]
fn sor_span_body(
    sys: &[&[f32]; SYSTEM_PLANES],
    nu: [&[f32]; 4],
    nv: [&[f32]; 4],
    ru: &mut [f32],
    rv: &mut [f32],
    omega: f32,
) {
    let n = ru.len();
    let rv = &mut rv[..n];
    let [left, right, up, down, inv_u, inv_v, a12, rhs_u, rhs_v] = sys.map(|s| &s[..n]);
    let [ul, ur, uu, ud] = nu.map(|s| &s[..n]);
    let [vl, vr, vu, vd] = nv.map(|s| &s[..n]);
    for k in 0..n {
        let su = rhs_u[k] + left[k] * ul[k] + right[k] * ur[k] + up[k] * uu[k] + down[k] * ud[k];
        let new_u = (su - a12[k] * rv[k]) * inv_u[k];
        ru[k] = (1.0 - omega) * ru[k] + omega * new_u;
        let sv = rhs_v[k] + left[k] * vl[k] + right[k] * vr[k] + up[k] * vu[k] + down[k] * vd[k];
        let new_v = (sv - a12[k] * ru[k]) * inv_v[k];
        rv[k] = (1.0 - omega) * rv[k] + omega * new_v;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` values of a fixed pseudo-random sequence in `[lo, hi)`, different for each `seed`.
    fn values(n: usize, seed: u32, lo: f32, hi: f32) -> Vec<f32> {
        let mut state = seed.wrapping_mul(2_654_435_761).wrapping_add(12345);
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 17;
                state ^= state << 5;
                lo + (hi - lo) * (state as f32 / u32::MAX as f32)
            })
            .collect()
    }

    #[test]
    fn the_dense_field_holds_each_pixel_of_its_colour() {
        for (w, h) in [(5, 3), (6, 4), (1, 2)] {
            let layout = Layout::new(w, h);
            let field = [0, 1].map(|c| (0..layout.half * h).map(|i| (1000 * c + i) as f32).collect::<Vec<_>>());
            let dense = layout.to_dense(&field);
            for y in 0..h {
                for x in 0..w {
                    let expected = field[(x + y) % 2][y * layout.half + x / 2];
                    assert_eq!(dense[y * w + x], expected, "{w}x{h} at ({x}, {y})");
                }
            }
        }
    }

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_avx2_kernels_are_the_portable_ones_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("this CPU has no AVX2: only the portable kernels run");
            return;
        }
        // An odd length, so that the vector loops' remainders run as well.
        let n = 37;
        let planes: Vec<Vec<f32>> = (0..30).map(|s| values(n, s, -2.0, 2.0)).collect();
        let p = VariationalParams::DEFAULT;

        let flow = [&planes[0][..], &planes[1], &planes[2], &planes[3]];
        let (mut portable, mut avx2) = (vec![0.0; n], vec![0.0; n]);
        smoothness_row(flow, &mut portable, 0.5 * p.alpha);
        // SAFETY: the CPU has AVX2 (checked above).
        unsafe { smoothness_row_avx2(flow, &mut avx2, 0.5 * p.alpha) };
        assert!(portable.iter().all(|v| v.is_finite() && *v > 0.0));
        assert_eq!(portable, avx2);

        let layout = Layout::new(n, 5);
        let fixed = Planes {
            count: fixed::COUNT,
            half: layout.half,
            data: values(fixed::COUNT * layout.half * layout.h, 7, 0.01, 2.0),
        };
        let (du, dv) = (values(layout.half * layout.h, 8, -1.0, 1.0), values(layout.half * layout.h, 9, -1.0, 1.0));
        let smooth = values(n * layout.h, 10, 0.0, 5.0);
        let inputs =
            Linearisation { layout: &layout, colour: 1, fixed: &fixed, du: &du, dv: &dv, smooth: &smooth, p: &p };
        let mut systems = [0, 1].map(|_| vec![0.0f32; SYSTEM_PLANES * layout.half]);
        for y in 0..layout.h {
            let [portable, avx2] = &mut systems;
            inputs.row(y, portable);
            // SAFETY: the CPU has AVX2 (checked above).
            unsafe { inputs.row_avx2(y, avx2) };
            assert!(portable.iter().all(|v| v.is_finite()) && portable.iter().any(|&v| v != 0.0), "row {y}");
            assert_eq!(portable, avx2, "row {y}");
        }
        let system = &systems[0];
        let half = layout.half;
        let sys: [&[f32]; SYSTEM_PLANES] = std::array::from_fn(|k| &system[k * half..(k + 1) * half]);
        let nu = [&planes[18][..], &planes[19], &planes[20], &planes[21]];
        let nv = [&planes[22][..], &planes[23], &planes[24], &planes[25]];
        let m = layout.count(1, 4);
        let (mut pu, mut pv) = (planes[26][..m].to_vec(), planes[27][..m].to_vec());
        let (mut au, mut av) = (pu.clone(), pv.clone());
        sor_span_body(&sys, nu, nv, &mut pu, &mut pv, p.omega);
        // SAFETY: the CPU has AVX2 (checked above).
        unsafe { sor_span_avx2(&sys, nu, nv, &mut au, &mut av, p.omega) };
        assert_ne!(pu, planes[26][..m], "SOR changed nothing");
        assert_eq!((pu, pv), (au, av));
    }
}
