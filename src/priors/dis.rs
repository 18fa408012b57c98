//! One pyramid level of Dense Inverse Search (Kroeger et al., ECCV 2016), in the manner of
//! OpenCV's implementation: a grid of overlapping patches, each aligned by inverse-compositional
//! Gauss–Newton on the mean-normalised SSD, with spatial propagation (each patch also tries the
//! flow of its already-aligned neighbours: left and up in a forward sweep, right and down in a
//! backward sweep), then densification (each pixel averages the patches covering it, weighted by
//! their photometric error there).
//!
//! Inside a patch the sub-pixel offset is the same for every pixel, so the bilinear weights are
//! computed once per patch and the inner loops run over contiguous rows.

use rayon::prelude::*;

use super::flow::{FlowField, FlowParams};
use super::pyramid::{for_rows, for_rows2, ImageF32};

/// An image with a replicated border of `pad` pixels on every side, so that patch rows can be
/// read as slices wherever the flow puts them.
pub(super) struct Padded {
    /// Padded row length.
    stride: usize,
    pad: usize,
    /// Image size without the border.
    width: usize,
    height: usize,
    data: Vec<f32>,
}

impl Padded {
    pub(super) fn new(img: &ImageF32, pad: usize) -> Self {
        let stride = img.width + 2 * pad;
        let rows = img.height + 2 * pad;
        let mut data = vec![0.0f32; stride * rows];
        for_rows(&mut data, stride, |py, row| {
            let y = (py as isize - pad as isize).clamp(0, img.height as isize - 1) as usize;
            let src = &img.data[y * img.width..(y + 1) * img.width];
            row[..pad].fill(src[0]);
            row[pad..pad + img.width].copy_from_slice(src);
            row[pad + img.width..].fill(src[img.width - 1]);
        });
        Padded { stride, pad, width: img.width, height: img.height, data }
    }

    /// Where a patch of side `n` whose top-left corner is at `(x, y)` (image coordinates) is
    /// read from: the integer corner in padded coordinates and the bilinear weights, with the
    /// corner clamped so that the patch (and its extra column and row) stays inside the padding.
    #[inline(always)]
    pub(super) fn locate(&self, x: f32, y: f32, n: usize) -> Bilinear {
        let lo = -(self.pad as f32);
        let x = x.clamp(lo, (self.width + self.pad - n - 1) as f32);
        let y = y.clamp(lo, (self.height + self.pad - n - 1) as f32);
        let (fx, fy) = (floor_small(x), floor_small(y));
        let (ax, ay) = (x - fx, y - fy);
        let corner =
            (fy as isize + self.pad as isize) as usize * self.stride + (fx as isize + self.pad as isize) as usize;
        Bilinear { corner, w00: (1.0 - ax) * (1.0 - ay), w01: ax * (1.0 - ay), w10: (1.0 - ax) * ay, w11: ax * ay }
    }

    /// The `n` bilinear samples of row `j` of the patch at `at`, written to `out`.
    #[inline(always)]
    pub(super) fn row(&self, at: &Bilinear, j: usize, out: &mut [f32]) {
        let n = out.len();
        let start = at.corner + j * self.stride;
        let r0 = &self.data[start..start + n + 1];
        let r1 = &self.data[start + self.stride..start + self.stride + n + 1];
        for i in 0..n {
            out[i] = at.w00 * r0[i] + at.w01 * r0[i + 1] + at.w10 * r1[i] + at.w11 * r1[i + 1];
        }
    }
}

/// `x.floor()` for the small finite values a patch corner takes (in `i32`'s range), inline: on
/// x86-64's baseline instruction set `f32::floor` is a library call, 2 % of a flow's time.
#[inline(always)]
fn floor_small(x: f32) -> f32 {
    let truncated = x as i32 as f32;
    if truncated > x {
        truncated - 1.0
    } else {
        truncated
    }
}

/// The integer corner and bilinear weights of one patch placement.
pub(super) struct Bilinear {
    corner: usize,
    w00: f32,
    w01: f32,
    w10: f32,
    w11: f32,
}

/// Gradients by the 3×3 Sobel operator, scaled to intensity per pixel.
pub(super) fn sobel(img: &ImageF32) -> (ImageF32, ImageF32) {
    let (w, h) = (img.width, img.height);
    let mut gx = vec![0.0f32; w * h];
    let mut gy = vec![0.0f32; w * h];
    for_rows2(&mut gx, &mut gy, w, w, |y, rx, ry| {
        let yi = y as isize;
        for x in 0..w {
            let xi = x as isize;
            let a = |dx: isize, dy: isize| img.at(xi + dx, yi + dy);
            rx[x] = ((a(1, -1) + 2.0 * a(1, 0) + a(1, 1)) - (a(-1, -1) + 2.0 * a(-1, 0) + a(-1, 1))) / 8.0;
            ry[x] = ((a(-1, 1) + 2.0 * a(0, 1) + a(1, 1)) - (a(-1, -1) + 2.0 * a(0, -1) + a(1, -1))) / 8.0;
        }
    });
    (ImageF32 { width: w, height: h, data: gx }, ImageF32 { width: w, height: h, data: gy })
}

/// Patch origins along one axis: every `stride`, with the last patch flush with the border.
fn origins(len: usize, patch: usize, stride: usize) -> Vec<usize> {
    if len <= patch {
        return vec![0];
    }
    let mut v: Vec<usize> = (0..=len - patch).step_by(stride).collect();
    if *v.last().unwrap_or(&0) != len - patch {
        v.push(len - patch);
    }
    v
}

/// Patch rows per stripe of the parallel sweeps.
const STRIPE_ROWS: usize = 12;

/// The largest patch side.
pub(super) const MAX_PATCH: usize = 32;

/// Below this many patches a level runs on the calling thread.
const PARALLEL_PATCHES: usize = 256;

/// What inverse search needs of one patch of image 0 beyond its pixels, computed once: the
/// means its intensities and gradients are taken less of, the fixed part of the Gauss–Newton
/// right-hand side and the inverse Hessian. (The pixels and gradients themselves are read from
/// the level's images: a copy per patch was seven times the images' memory with patches three
/// pixels apart, and reading it back cost more than the arithmetic.)
struct Template {
    /// Means of the patch's intensities and gradients.
    mean: f32,
    gx_mean: f32,
    gy_mean: f32,
    /// Σ gx·t and Σ gy·t (the part of the Gauss–Newton right-hand side that does not move), of
    /// the values less their means.
    gxt: f32,
    gyt: f32,
    /// Inverse of the (regularised) Gauss–Newton Hessian.
    inv: [f32; 3],
}

impl Template {
    fn new(i0: &ImageF32, gx: &ImageF32, gy: &ImageF32, x0: usize, y0: usize, n: usize) -> Self {
        let count = (n * n) as f32;
        // Pixel by pixel in row order, over the patch's rows as slices (an iterator over its
        // pixels cost 2 % of a flow's instructions).
        let rows = |img| patch_rows(img, x0, y0, n);
        let mean = |img| {
            let mut sum = 0.0f32;
            for row in patch_rows(img, x0, y0, n) {
                for &value in row {
                    sum += value;
                }
            }
            sum / count
        };
        let (mean, gx_mean, gy_mean) = (mean(i0), mean(gx), mean(gy));
        let (mut h11, mut h12, mut h22, mut gxt, mut gyt) = (0.0f32, 0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for ((t, a), b) in rows(i0).zip(rows(gx)).zip(rows(gy)) {
            for ((&t, &a), &b) in t.iter().zip(a).zip(b) {
                let (t, a, b) = (t - mean, a - gx_mean, b - gy_mean);
                h11 += a * a;
                h12 += a * b;
                h22 += b * b;
                gxt += a * t;
                gyt += b * t;
            }
        }
        // A small ridge keeps textureless patches where they start instead of sending them far.
        let reg = 1e-2 * count;
        let (h11, h22) = (h11 + reg, h22 + reg);
        let det = (h11 * h22 - h12 * h12).max(1e-6);
        Template { mean, gx_mean, gy_mean, gxt, gyt, inv: [h22 / det, -h12 / det, h11 / det] }
    }
}

/// The rows of the `n × n` patch of `img` at `(x0, y0)`.
fn patch_rows(img: &ImageF32, x0: usize, y0: usize, n: usize) -> impl Iterator<Item = &[f32]> + '_ {
    (y0..y0 + n).map(move |y| &img.data[y * img.width + x0..][..n])
}

/// Patch search on one level.
struct Search<'a> {
    i0: &'a ImageF32,
    gx: &'a ImageF32,
    gy: &'a ImageF32,
    i1: &'a Padded,
    n: usize,
    xs: Vec<usize>,
    ys: Vec<usize>,
    templates: Vec<Template>,
}

impl Search<'_> {
    /// Mean-normalised SSD of patch `k` displaced by `(u, v)`, and when `grad` the Gauss–Newton
    /// step `H⁻¹ Σ ∇I0 · e`. In AVX2 registers where the CPU has them (the same arithmetic in the
    /// same order, eight lanes at a time instead of four).
    #[inline]
    fn evaluate(&self, k: usize, u: f32, v: f32, grad: bool) -> (f32, f32, f32) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { self.evaluate_avx2(k, u, v, grad) };
        }
        self.evaluate_any(k, u, v, grad)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn evaluate_avx2(&self, k: usize, u: f32, v: f32, grad: bool) -> (f32, f32, f32) {
        self.evaluate_any(k, u, v, grad)
    }

    /// [`Self::evaluate`]'s work.
    #[inline(always)]
    fn evaluate_any(&self, k: usize, u: f32, v: f32, grad: bool) -> (f32, f32, f32) {
        // The common patch sides get loops of constant length (unrolled and vectorised).
        match self.n {
            8 => self.evaluate_sized::<8>(k, u, v, grad),
            12 => self.evaluate_sized::<12>(k, u, v, grad),
            16 => self.evaluate_sized::<16>(k, u, v, grad),
            _ => self.evaluate_sized::<0>(k, u, v, grad),
        }
    }

    /// [`Self::evaluate`] for patches of side `N` (0: any side, `self.n`).
    #[inline(always)]
    fn evaluate_sized<const N: usize>(&self, k: usize, u: f32, v: f32, grad: bool) -> (f32, f32, f32) {
        let n = if N > 0 { N } else { self.n };
        let (x0, y0) = (self.xs[k % self.xs.len()], self.ys[k / self.xs.len()]);
        let tpl = &self.templates[k];
        let at = self.i1.locate(x0 as f32 + u, y0 as f32 + v, n);
        let w = self.i0.width;
        let mut row = [0.0f32; MAX_PATCH];
        let row = &mut row[..n];
        // Sums kept per column and added up at the end, so that the loops are element-wise (and
        // vectorise) rather than one long chain of dependent additions.
        let mut sums = [[0.0f32; MAX_PATCH]; 4];
        let [sw, sq, sgx, sgy] = &mut sums;
        let (sw, sq, sgx, sgy) = (&mut sw[..n], &mut sq[..n], &mut sgx[..n], &mut sgy[..n]);
        for j in 0..n {
            self.i1.row(&at, j, row);
            let start = (y0 + j) * w + x0;
            let t = &self.i0.data[start..start + n];
            for i in 0..n {
                sw[i] += row[i];
                let d = row[i] - (t[i] - tpl.mean);
                sq[i] += d * d;
            }
            if grad {
                let (gx, gy) = (&self.gx.data[start..start + n], &self.gy.data[start..start + n]);
                for i in 0..n {
                    sgx[i] += (gx[i] - tpl.gx_mean) * row[i];
                    sgy[i] += (gy[i] - tpl.gy_mean) * row[i];
                }
            }
        }
        let total = |v: &[f32]| v.iter().sum::<f32>();
        let (sw, sq, sgx, sgy) = (total(sw), total(sq), total(sgx), total(sgy));
        let count = (n * n) as f32;
        let mean = sw / count;
        let ssd = sq - count * mean * mean;
        if !grad {
            return (ssd, 0.0, 0.0);
        }
        let (b1, b2) = (sgx - tpl.gxt, sgy - tpl.gyt);
        (ssd, tpl.inv[0] * b1 + tpl.inv[1] * b2, tpl.inv[1] * b1 + tpl.inv[2] * b2)
    }

    /// Gauss–Newton from `start`, stopping when the SSD stops falling; a result further than one
    /// patch side from `start` is not trusted.
    /// `at_start` is [`Self::evaluate`] (with the step) at `start` when the caller has it.
    fn descend(
        &self,
        k: usize,
        start: (f32, f32),
        iterations: usize,
        mut at_start: Option<(f32, f32, f32)>,
    ) -> (f32, f32) {
        let (mut u, mut v) = start;
        let mut prev = f32::INFINITY;
        let mut best = start;
        for _ in 0..iterations {
            let (ssd, du, dv) = at_start.take().unwrap_or_else(|| self.evaluate(k, u, v, true));
            // Also stops on a NaN cost.
            if ssd.partial_cmp(&prev) != Some(std::cmp::Ordering::Less) {
                break;
            }
            prev = ssd;
            best = (u, v);
            u -= du;
            v -= dv;
            if du * du + dv * dv < 1e-4 {
                best = (u, v);
                break;
            }
        }
        let (du, dv) = (best.0 - start.0, best.1 - start.1);
        if du * du + dv * dv <= (self.n * self.n) as f32 && best.0.is_finite() && best.1.is_finite() {
            best
        } else {
            start
        }
    }

    /// Best integer displacement of patch `k` within `radius` (small motions preferred on ties),
    /// with its SSD.
    fn exhaustive(&self, k: usize, radius: usize) -> ((f32, f32), f32) {
        let r = radius as isize;
        let mut best = (f32::INFINITY, f32::INFINITY, 0.0, 0.0);
        for dy in -r..=r {
            for dx in -r..=r {
                let (ssd, _, _) = self.evaluate(k, dx as f32, dy as f32, false);
                let ranked = ssd * (1.0 + 1e-3 * ((dx * dx + dy * dy) as f32).sqrt());
                if ranked < best.0 {
                    best = (ranked, ssd, dx as f32, dy as f32);
                }
            }
        }
        ((best.2, best.3), best.1)
    }

    /// One sweep over the patch rows `rows` (a stripe) of `flow` (that stripe's patches, row-major):
    /// forward (propagating from left and up) or backward (from right and down), each patch then
    /// refined by `iterations` Gauss–Newton steps.
    fn sweep(&self, rows: std::ops::Range<usize>, flow: &mut [(f32, f32)], forward: bool, iterations: usize) {
        let nx = self.xs.len();
        let count = rows.len() * nx;
        for step in 0..count {
            let local = if forward { step } else { count - 1 - step };
            let (r, c) = (local / nx, local % nx);
            let k = (rows.start + r) * nx + c;
            let mut best = flow[local];
            // With the step: Gauss–Newton starts from here unless a neighbour wins.
            let current = self.evaluate(k, best.0, best.1, true);
            let mut best_ssd = current.0;
            let neighbours = if forward {
                [(c > 0).then(|| local - 1), (r > 0).then(|| local - nx)]
            } else {
                [(c + 1 < nx).then(|| local + 1), (r + 1 < rows.len()).then(|| local + nx)]
            };
            for candidate in neighbours.into_iter().flatten().map(|i| flow[i]) {
                if candidate == best {
                    continue;
                }
                let ssd = self.evaluate(k, candidate.0, candidate.1, false).0;
                if ssd < best_ssd {
                    best = candidate;
                    best_ssd = ssd;
                }
            }
            let at_start = (best == flow[local]).then_some(current);
            flow[local] = self.descend(k, best, iterations, at_start);
        }
    }
}

/// One level: patch search from `init` (and, at the coarsest level, an exhaustive integer search
/// of `params.coarse_search` pixels), then densification.
pub(super) fn search_level(
    i0: &ImageF32,
    i1: &ImageF32,
    init: &FlowField,
    params: &FlowParams,
    coarsest: bool,
) -> FlowField {
    let (w, h) = (i0.width, i0.height);
    let n = params.patch.min(w).min(h).min(MAX_PATCH);
    let padded = Padded::new(i1, n + 2);
    let (gx, gy) = sobel(i0);
    let xs = origins(w, n, params.stride);
    let ys = origins(h, n, params.stride);
    let parallel = xs.len() * ys.len() >= PARALLEL_PATCHES;
    let template = |k: usize| Template::new(i0, &gx, &gy, xs[k % xs.len()], ys[k / xs.len()], n);
    let templates: Vec<Template> = if parallel {
        (0..xs.len() * ys.len()).into_par_iter().map(template).collect()
    } else {
        (0..xs.len() * ys.len()).map(template).collect()
    };
    let search = Search { i0, gx: &gx, gy: &gy, i1: &padded, n, xs, ys, templates };
    let nx = search.xs.len();
    let initial = |k: usize| {
        let (x0, y0) = (search.xs[k % nx], search.ys[k / nx]);
        let from_init = init.at(x0 + n / 2, y0 + n / 2);
        if coarsest && params.coarse_search > 0 {
            let (found, ssd_found) = search.exhaustive(k, params.coarse_search);
            let ssd_init = search.evaluate(k, from_init.0, from_init.1, false).0;
            if ssd_found < ssd_init {
                return found;
            }
        }
        from_init
    };
    let mut patches: Vec<(f32, f32)> = if parallel {
        (0..search.templates.len()).into_par_iter().map(initial).collect()
    } else {
        (0..search.templates.len()).map(initial).collect()
    };
    // Stripes of patch rows run in parallel; propagation stays inside a stripe. Their size does
    // not depend on the number of threads, so the flow is the same on every machine.
    let rows_per_stripe = if parallel { STRIPE_ROWS } else { search.ys.len() };
    let first = params.iterations.div_ceil(2);
    for (forward, iterations) in [(true, first), (false, params.iterations - first)] {
        patches.par_chunks_mut(rows_per_stripe * nx).enumerate().for_each(|(s, chunk)| {
            let first_row = s * rows_per_stripe;
            search.sweep(first_row..first_row + chunk.len() / nx, chunk, forward, iterations);
        });
    }
    densify(i0, &search, &patches, w, h)
}

/// Each pixel: the average of the flows of the patches covering it, weighted by
/// 1 / max(1, |I1(x + flow) − I0(x)|).
fn densify(i0: &ImageF32, search: &Search<'_>, patches: &[(f32, f32)], w: usize, h: usize) -> FlowField {
    let mut u = vec![0.0f32; w * h];
    let mut v = vec![0.0f32; w * h];
    for_rows2(&mut u, &mut v, w, w, |y, ru, rv| {
        let i0_row = &i0.data[y * w..(y + 1) * w];
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has AVX2.
            return unsafe { densify_row_avx2(search, patches, y, i0_row, [ru, rv]) };
        }
        densify_row(search, patches, y, i0_row, [ru, rv])
    });
    FlowField { width: w, height: h, u, v }
}

/// [`densify_row`] in AVX2 registers (the same arithmetic in the same order, eight lanes at a
/// time instead of four).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn densify_row_avx2(search: &Search<'_>, patches: &[(f32, f32)], y: usize, i0_row: &[f32], out: [&mut [f32]; 2]) {
    densify_row(search, patches, y, i0_row, out)
}

/// Row `y` of [`densify`] (`i0_row` that row of image 0) into `out` (`u`, `v`).
#[inline(always)]
fn densify_row(search: &Search<'_>, patches: &[(f32, f32)], y: usize, i0_row: &[f32], out: [&mut [f32]; 2]) {
    let (n, nx, w) = (search.n, search.xs.len(), i0_row.len());
    // Weighted sums of u and v and the sum of the weights, per pixel.
    // One allocation a row (the three sums were three, and the rows are a level's every pixel row).
    let mut sums = vec![0.0f32; 3 * w];
    let (sum_u, rest) = sums.split_at_mut(w);
    let (sum_v, sum_w) = rest.split_at_mut(w);
    let mut row = [0.0f32; MAX_PATCH];
    let row = &mut row[..n];
    for (r, &y0) in search.ys.iter().enumerate() {
        if y < y0 || y >= y0 + n {
            continue;
        }
        for (c, &x0) in search.xs.iter().enumerate() {
            let (pu, pv) = patches[r * nx + c];
            let at = search.i1.locate(x0 as f32 + pu, y0 as f32 + pv, n);
            search.i1.row(&at, y - y0, row);
            let (su, sv, sw) = (&mut sum_u[x0..x0 + n], &mut sum_v[x0..x0 + n], &mut sum_w[x0..x0 + n]);
            let i0 = &i0_row[x0..x0 + n];
            for i in 0..n {
                let wt = 1.0 / (row[i] - i0[i]).abs().max(1.0);
                su[i] += wt * pu;
                sv[i] += wt * pv;
                sw[i] += wt;
            }
        }
    }
    let [ru, rv] = out;
    for x in 0..w {
        if sum_w[x] > 0.0 {
            ru[x] = sum_u[x] / sum_w[x];
            rv[x] = sum_v[x] / sum_w[x];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_avx2_patch_cost_and_densification_are_the_portable_ones_bit_for_bit() {
        if !std::arch::is_x86_feature_detected!("avx2") {
            eprintln!("this CPU has no AVX2: only the portable kernel runs");
            return;
        }
        let (w, h) = (72, 52);
        let texture = |x: f32, y: f32| 128.0 + 60.0 * (0.31 * x + 0.17 * y).sin() + 40.0 * (0.23 * y - 0.41 * x).cos();
        let image = |shift: f32| ImageF32 {
            width: w,
            height: h,
            data: (0..w * h).map(|i| texture((i % w) as f32 - shift, (i / w) as f32 + 0.5 * shift)).collect(),
        };
        let (i0, i1) = (image(0.0), image(1.3));
        let padded = Padded::new(&i1, MAX_PATCH + 2);
        let (gx, gy) = sobel(&i0);
        for n in [8, 12, 16, 10] {
            let (xs, ys) = (origins(w, n, 5), origins(h, n, 5));
            let templates = (0..xs.len() * ys.len())
                .map(|k| Template::new(&i0, &gx, &gy, xs[k % xs.len()], ys[k / xs.len()], n))
                .collect();
            let search = Search { i0: &i0, gx: &gx, gy: &gy, i1: &padded, n, xs, ys, templates };
            for k in 0..search.templates.len() {
                for (u, v, grad) in [(0.0, 0.0, true), (1.25, -0.5, true), (-3.7, 2.1, false), (40.0, -60.0, true)] {
                    let portable = search.evaluate_any(k, u, v, grad);
                    // SAFETY: the CPU has AVX2 (checked above).
                    let avx2 = unsafe { search.evaluate_avx2(k, u, v, grad) };
                    assert!(portable.0.is_finite() && portable.0 >= 0.0, "{n} {k}: {portable:?}");
                    assert_eq!(portable, avx2, "side {n}, patch {k}, at ({u}, {v})");
                }
            }
            let patches: Vec<(f32, f32)> =
                (0..search.templates.len()).map(|k| (1.0 + 0.01 * k as f32, -0.02 * k as f32)).collect();
            for y in [0, n / 2, h - 1] {
                let i0_row = &i0.data[y * w..(y + 1) * w];
                let (mut pu, mut pv, mut au, mut av) = (vec![0.0; w], vec![0.0; w], vec![0.0; w], vec![0.0; w]);
                densify_row(&search, &patches, y, i0_row, [&mut pu, &mut pv]);
                // SAFETY: the CPU has AVX2 (checked above).
                unsafe { densify_row_avx2(&search, &patches, y, i0_row, [&mut au, &mut av]) };
                assert!(pu.iter().all(|&u| u >= 1.0), "row {y} of side {n} left a pixel out: {pu:?}");
                assert_eq!((pu, pv), (au, av), "row {y} of side {n}");
            }
        }
    }

    #[test]
    fn the_inline_floor_is_the_library_floor_on_patch_corners() {
        for k in -4000..4000 {
            let x = k as f32 * 0.0137;
            assert_eq!(floor_small(x), x.floor(), "{x}");
        }
        for x in [-3.0f32, -0.0, 0.0, 2.0, -1e-7, 1e-7, -2.5, 2.5, 511.99998] {
            assert_eq!(floor_small(x), x.floor(), "{x}");
        }
    }
}
