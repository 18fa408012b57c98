//! Dense optical flow by DIS (Dense Inverse Search, Kroeger et al., ECCV 2016), coarse to fine:
//! at each pyramid level, inverse-compositional patch search with spatial propagation and
//! densification ([`super::dis`]), then variational refinement ([`super::variational`]).
//! Multi-threaded with rayon.

use std::io::Write;

use nalgebra::Vector2;

use crate::core::frame::GrayImage;

use super::dis::search_level;
use super::pyramid::{for_rows, for_rows2, ImageF32};
use super::variational::refine;
pub use super::variational::VariationalParams;

/// A dense flow field: `(u, v)` per pixel, in pixels, from image 0 to image 1.
#[derive(Debug, Clone, PartialEq)]
pub struct FlowField {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Horizontal displacement per pixel.
    pub u: Vec<f32>,
    /// Vertical displacement per pixel.
    pub v: Vec<f32>,
}

impl FlowField {
    fn zeros(width: usize, height: usize) -> Self {
        FlowField { width, height, u: vec![0.0; width * height], v: vec![0.0; width * height] }
    }

    /// Bilinear sample of the flow, clamped to the border.
    pub fn sample(&self, x: f32, y: f32) -> (f32, f32) {
        let x = x.clamp(0.0, (self.width - 1) as f32);
        let y = y.clamp(0.0, (self.height - 1) as f32);
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let lerp = |d: &[f32]| {
            let top = d[y0 * self.width + x0] * (1.0 - fx) + d[y0 * self.width + x1] * fx;
            let bottom = d[y1 * self.width + x0] * (1.0 - fx) + d[y1 * self.width + x1] * fx;
            top * (1.0 - fy) + bottom * fy
        };
        (lerp(&self.u), lerp(&self.v))
    }

    /// Flow at an integer pixel.
    #[inline]
    pub fn at(&self, x: usize, y: usize) -> (f32, f32) {
        let i = y * self.width + x;
        (self.u[i], self.v[i])
    }

    /// Twice the size, flow doubled (for the next finer level), cropped to `width × height`.
    fn upsample(&self, width: usize, height: usize) -> Self {
        let mut out = FlowField::zeros(width, height);
        // Output pixel x sits at x / 2 − 1/4 in the source: the two source columns and the weight
        // of the second, per column.
        let taps = |n: usize, len: usize| -> Vec<(usize, usize, f32)> {
            (0..n)
                .map(|x| {
                    let f = ((x as f32 + 0.5) / 2.0 - 0.5).clamp(0.0, (len - 1) as f32);
                    let i = f as usize;
                    (i, (i + 1).min(len - 1), f - i as f32)
                })
                .collect()
        };
        let (cols, rows) = (taps(width, self.width), taps(height, self.height));
        let sw = self.width;
        // Each source row interpolated along x once (an output row blends two of them, and each
        // is in up to four output rows), then the rows blended.
        let along_x = |src: &[f32]| {
            let mut out = vec![0.0f32; width * self.height];
            for_rows(&mut out, width, |y, row| {
                let r = &src[y * sw..(y + 1) * sw];
                for (d, &(x0, x1, fx)) in row.iter_mut().zip(&cols) {
                    *d = r[x0] + (r[x1] - r[x0]) * fx;
                }
            });
            out
        };
        let (u, v) = (along_x(&self.u), along_x(&self.v));
        for_rows2(&mut out.u, &mut out.v, width, width, |y, ru, rv| {
            let (y0, y1, fy) = rows[y];
            for (src, dst) in [(&u, ru), (&v, rv)] {
                let (top, bottom) = (&src[y0 * width..(y0 + 1) * width], &src[y1 * width..(y1 + 1) * width]);
                for ((d, &top), &bottom) in dst.iter_mut().zip(top).zip(bottom) {
                    *d = 2.0 * (top + (bottom - top) * fy);
                }
            }
        });
        out
    }

    /// Writes the Middlebury `.flo` format.
    pub fn write_flo<W: Write>(&self, mut w: W) -> std::io::Result<()> {
        w.write_all(b"PIEH")?;
        w.write_all(&(self.width as i32).to_le_bytes())?;
        w.write_all(&(self.height as i32).to_le_bytes())?;
        let mut buf = Vec::with_capacity(self.u.len() * 8);
        for (u, v) in self.u.iter().zip(&self.v) {
            buf.extend_from_slice(&u.to_le_bytes());
            buf.extend_from_slice(&v.to_le_bytes());
        }
        w.write_all(&buf)
    }

    /// Reads the Middlebury `.flo` format.
    pub fn read_flo(bytes: &[u8]) -> Result<Self, String> {
        if bytes.len() < 12 || &bytes[..4] != b"PIEH" {
            return Err("not a .flo file (no PIEH tag)".into());
        }
        let w = i32::from_le_bytes([bytes[4], bytes[5], bytes[6], bytes[7]]);
        let h = i32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
        if w <= 0 || h <= 0 || (w as u64) * (h as u64) > 1 << 28 {
            return Err(format!("bad .flo size {w}x{h}"));
        }
        let n = w as usize * h as usize;
        if bytes.len() != 12 + n * 8 {
            return Err(format!(".flo of {w}x{h} needs {} bytes, has {}", 12 + n * 8, bytes.len()));
        }
        let f = |i: usize| f32::from_le_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
        let mut out = FlowField::zeros(w as usize, h as usize);
        for i in 0..n {
            out.u[i] = f(12 + 8 * i);
            out.v[i] = f(16 + 8 * i);
        }
        Ok(out)
    }
}

/// Revision of the flow algorithm; bumped whenever its output changes for the same settings (so
/// that flow caches, such as the trainer's, are rebuilt).
pub const ALGORITHM_REVISION: u32 = 2;

/// Settings of the flow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowParams {
    /// Side of the square patches, pixels.
    pub patch: usize,
    /// Distance between patch origins, pixels.
    pub stride: usize,
    /// Gauss–Newton iterations per patch and level (half in each propagation sweep).
    pub iterations: usize,
    /// Finest level computed (0 = full resolution; 1 = half, then upsampled).
    pub finest_level: usize,
    /// Radius of the exhaustive integer search at the coarsest level, pixels of that level
    /// (so that motions beyond the reach of Gauss–Newton are found; 0 = off).
    pub coarse_search: usize,
    /// Variational refinement after each level's densification.
    pub variational: VariationalParams,
}

impl FlowParams {
    /// Fast: patches of 8 every 4 pixels down to the quarter-resolution level, no refinement.
    pub const FAST: FlowParams = FlowParams {
        patch: 8,
        stride: 4,
        iterations: 12,
        finest_level: 2,
        coarse_search: 4,
        variational: VariationalParams::OFF,
    };
    /// Medium: as fast with more iterations and variational refinement at every level (about
    /// half the time of OpenCV's DIS MEDIUM: on the renderer's frame pairs less error than it, on
    /// real images warped by a known homography about twice its error; see BENCHMARKS.md).
    pub const MEDIUM: FlowParams = FlowParams { iterations: 16, variational: VariationalParams::DEFAULT, ..Self::FAST };
    /// Accurate: OpenCV's DIS MEDIUM settings — patches of 8 every 3 pixels down to the
    /// half-resolution level, with refinement — but medium's 16 Gauss–Newton iterations instead
    /// of 25 (on the renderer's frame pairs, the development set, 25 gave the same error to
    /// within 0.005 px: 2.118 against 2.113 px at 10 Hz, 12.126 against 12.128 px at 2.5 Hz;
    /// the pairs of other renderers and real images are reported in BENCHMARKS.md). About three
    /// times the time of medium.
    pub const ACCURATE: FlowParams = FlowParams { stride: 3, finest_level: 1, ..Self::MEDIUM };

    /// The coarsest pyramid level for an image of `width × height` (OpenCV's rule: about four
    /// patches across the longer side, and at least one patch across the shorter).
    pub fn coarsest_level(&self, width: usize, height: usize) -> usize {
        let p = self.patch as f64;
        let by_long = ((width.max(height) as f64 / (4.0 * p)).log2() + 0.5).floor();
        let by_short = (height.min(width) as f64 / p).log2().floor();
        by_long.min(by_short).max(0.0) as usize
    }
}

/// The smallest image side flow is computed for (patches shrink to fit smaller images).
pub const MIN_SIDE: usize = 8;

/// Why flow cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlowError {
    /// The images differ in size.
    #[error("images differ in size: {0:?} vs {1:?}")]
    SizeMismatch((usize, usize), (usize, usize)),
    /// An image smaller than one patch.
    #[error("image {0}x{1} is too small for flow")]
    TooSmall(usize, usize),
}

/// The pyramid [`dense_flow_between`] works on, so that a caller computing flow both ways (or
/// over a sequence) builds each image's pyramid once.
pub fn flow_pyramid(image: ImageF32, params: &FlowParams) -> Vec<ImageF32> {
    let levels = params.coarsest_level(image.width, image.height).max(params.finest_level);
    let mut out = vec![image];
    for _ in 0..levels {
        let next = out[out.len() - 1].downsample();
        if next.width < params.patch || next.height < params.patch {
            break;
        }
        out.push(next);
    }
    out
}

/// A flow field left at the pyramid level its coarse-to-fine search ended at
/// ([`FlowParams::finest_level`]), sampled at full-resolution pixels: what tracking needs of it
/// (a few thousand pixels' flow) without upsampling the field to every pixel, which both ways
/// took 5 % of a frame's CPU time.
#[derive(Debug, Clone, PartialEq)]
pub struct LevelFlow {
    /// The field at `level`.
    pub field: FlowField,
    /// Its pyramid level: the full resolution has 2^level times its pixels across.
    pub level: usize,
    /// The full resolution's columns.
    pub width: usize,
    /// The full resolution's rows.
    pub height: usize,
}

impl LevelFlow {
    /// A full-resolution field as it is.
    pub fn full(field: FlowField) -> Self {
        LevelFlow { width: field.width, height: field.height, field, level: 0 }
    }

    /// The flow at full-resolution pixel `(x, y)`: bilinear on the level's field (its pixels
    /// placed as [`Self::into_full`]'s upsampling places them), scaled to full-resolution pixels.
    pub fn sample(&self, x: f32, y: f32) -> (f32, f32) {
        let s = (1usize << self.level) as f32;
        let (u, v) = self.field.sample((x + 0.5) / s - 0.5, (y + 0.5) / s - 0.5);
        (u * s, v * s)
    }

    /// The field upsampled level by level to every full-resolution pixel.
    pub fn into_full(self) -> FlowField {
        let mut flow = self.field;
        for level in (0..self.level).rev() {
            let (w, h) = (self.width.div_ceil(1 << level), self.height.div_ceil(1 << level));
            flow = flow.upsample(w, h);
        }
        flow
    }
}

/// Dense flow from `i0` to `i1`.
pub fn dense_flow(i0: &ImageF32, i1: &ImageF32, params: &FlowParams) -> Result<FlowField, FlowError> {
    dense_flow_between(&flow_pyramid(i0.clone(), params), &flow_pyramid(i1.clone(), params), params)
}

/// Dense flow from the image of pyramid `p0` to that of `p1` (both from [`flow_pyramid`] with the
/// same `params`).
pub fn dense_flow_between(p0: &[ImageF32], p1: &[ImageF32], params: &FlowParams) -> Result<FlowField, FlowError> {
    level_flow_between(p0, p1, params).map(LevelFlow::into_full)
}

/// [`dense_flow_between`] without the last upsampling: the field at the finest level searched.
pub fn level_flow_between(p0: &[ImageF32], p1: &[ImageF32], params: &FlowParams) -> Result<LevelFlow, FlowError> {
    let (Some(i0), Some(i1)) = (p0.first(), p1.first()) else { return Err(FlowError::TooSmall(0, 0)) };
    if (i0.width, i0.height) != (i1.width, i1.height) || p0.len() != p1.len() {
        return Err(FlowError::SizeMismatch((i0.width, i0.height), (i1.width, i1.height)));
    }
    if i0.width < MIN_SIDE || i0.height < MIN_SIDE {
        return Err(FlowError::TooSmall(i0.width, i0.height));
    }
    let coarsest = p0.len() - 1;
    let finest = params.finest_level.min(coarsest);
    let mut flow = FlowField::zeros(p0[coarsest].width, p0[coarsest].height);
    for level in (finest..=coarsest).rev() {
        if level != coarsest {
            flow = flow.upsample(p0[level].width, p0[level].height);
        }
        flow = search_level(&p0[level], &p1[level], &flow, params, level == coarsest);
        refine(&p0[level], &p1[level], &mut flow, &params.variational);
    }
    Ok(LevelFlow { field: flow, level: finest, width: i0.width, height: i0.height })
}

/// The flow from `p0` to `p1` and back ([`level_flow_between`] each way), the two side by side
/// on the thread pool: much of a flow's work is in stages too small to spread over cores.
pub fn flow_both_ways(
    p0: &[ImageF32],
    p1: &[ImageF32],
    params: &FlowParams,
) -> (Result<LevelFlow, FlowError>, Result<LevelFlow, FlowError>) {
    rayon::join(|| level_flow_between(p0, p1, params), || level_flow_between(p1, p0, params))
}

/// Mean end-point error between two flows over pixels where `mask` is true (all when `None`).
pub fn end_point_error(a: &FlowField, b: &FlowField, mask: Option<&[bool]>) -> f64 {
    let mut sum = 0.0f64;
    let mut n = 0usize;
    for i in 0..a.u.len().min(b.u.len()) {
        if mask.is_some_and(|m| !m[i]) {
            continue;
        }
        let (du, dv) = ((a.u[i] - b.u[i]) as f64, (a.v[i] - b.v[i]) as f64);
        sum += (du * du + dv * dv).sqrt();
        n += 1;
    }
    if n == 0 {
        0.0
    } else {
        sum / n as f64
    }
}

/// A colour picture of a flow field: hue is the direction, saturation the magnitude (white = no
/// motion, full colour = the largest motion in the field or `max_magnitude`).
pub fn flow_to_rgb(flow: &FlowField, max_magnitude: Option<f32>) -> image::RgbImage {
    let max = max_magnitude.unwrap_or_else(|| {
        flow.u.iter().zip(&flow.v).map(|(u, v)| (u * u + v * v).sqrt()).filter(|m| m.is_finite()).fold(1e-6, f32::max)
    });
    let mut img = image::RgbImage::new(flow.width as u32, flow.height as u32);
    for (i, px) in img.pixels_mut().enumerate() {
        let (u, v) = (flow.u[i], flow.v[i]);
        let mag = ((u * u + v * v).sqrt() / max).clamp(0.0, 1.0);
        let hue = (v.atan2(u).to_degrees() + 360.0) % 360.0;
        let c = mag;
        let h = hue / 60.0;
        let x = c * (1.0 - (h % 2.0 - 1.0).abs());
        let (r, g, b) = match h as u32 {
            0 => (c, x, 0.0),
            1 => (x, c, 0.0),
            2 => (0.0, c, x),
            3 => (0.0, x, c),
            4 => (x, 0.0, c),
            _ => (c, 0.0, x),
        };
        let m = 1.0 - c;
        *px = image::Rgb([((r + m) * 255.0) as u8, ((g + m) * 255.0) as u8, ((b + m) * 255.0) as u8]);
    }
    img
}

/// Downscales (area average of a bilinear pyramid step) so that the width is at most `max_width`.
pub fn resize_to_width(img: &GrayImage, max_width: u32) -> ImageF32 {
    let mut f = ImageF32::from_gray(img);
    while f.width > max_width as usize * 3 / 2 {
        f = f.downsample();
    }
    if f.width > max_width as usize {
        let scale = f.width as f32 / max_width as f32;
        let (w, h) = (max_width as usize, ((f.height as f32 / scale).round() as usize).max(1));
        // Bilinear samples ([`ImageF32::sample`]) at the pixel centres, its weights taken once
        // a column and once a row, the rows side by side.
        let columns: Vec<(usize, usize, f32)> =
            (0..w).map(|x| bilinear_tap((x as f32 + 0.5) * scale - 0.5, f.width)).collect();
        let mut data = vec![0.0; w * h];
        crate::priors::pyramid::for_rows_of(&mut data, w, w * h, |y, row| {
            let (y0, y1, fy) = bilinear_tap((y as f32 + 0.5) * scale - 0.5, f.height);
            let (top, bottom) = (&f.data[y0 * f.width..][..f.width], &f.data[y1 * f.width..][..f.width]);
            for (out, &(x0, x1, fx)) in row.iter_mut().zip(&columns) {
                let upper = top[x0] * (1.0 - fx) + top[x1] * fx;
                let lower = bottom[x0] * (1.0 - fx) + bottom[x1] * fx;
                *out = upper * (1.0 - fy) + lower * fy;
            }
        });
        f = ImageF32 { width: w, height: h, data };
    }
    f
}

/// The two neighbours and the weight of the second of a bilinear sample at `c` along an axis
/// of `len` pixels, clamped to it as [`ImageF32::sample`] clamps.
fn bilinear_tap(c: f32, len: usize) -> (usize, usize, f32) {
    let c = c.clamp(0.0, (len - 1) as f32);
    let c0 = c as usize;
    (c0, (c0 + 1).min(len - 1), c - c0 as f32)
}

/// Grid samples [`consistent_matches`] checks: the denominator of its pass rate.
pub fn grid_samples(width: usize, height: usize, step: usize) -> usize {
    let margin = step / 2;
    let count = |n: usize| (margin..n.saturating_sub(margin)).step_by(step.max(1)).count();
    count(width) * count(height)
}

/// Grid samples of the flow that pass the forward–backward check: `(p0, p1)` in pixels.
pub fn consistent_matches(
    forward: &FlowField,
    backward: &FlowField,
    step: usize,
    fb: f32,
) -> Vec<(Vector2<f64>, Vector2<f64>)> {
    let (w, h) = (forward.width, forward.height);
    let mut out = Vec::new();
    let margin = step / 2;
    for y in (margin..h.saturating_sub(margin)).step_by(step) {
        for x in (margin..w.saturating_sub(margin)).step_by(step) {
            let (u, v) = forward.at(x, y);
            let (x1, y1) = (x as f32 + u, y as f32 + v);
            if x1 < 0.0 || y1 < 0.0 || x1 > (w - 1) as f32 || y1 > (h - 1) as f32 {
                continue;
            }
            let (bu, bv) = backward.sample(x1, y1);
            if ((u + bu).powi(2) + (v + bv).powi(2)).sqrt() > fb {
                continue;
            }
            out.push((Vector2::new(x as f64, y as f64), Vector2::new(x1 as f64, y1 as f64)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zero_flow_both_ways_passes_every_forward_backward_check() {
        let (w, h) = (160, 96);
        let zero = FlowField::zeros(w, h);
        assert_eq!(consistent_matches(&zero, &zero, 8, 1.0).len(), grid_samples(w, h, 8));
    }

    /// Multi-scale value noise (a stand-in for real texture), shifted by `(dx, dy)`.
    fn texture(w: usize, h: usize, dx: f32, dy: f32) -> ImageF32 {
        let mut seed = 12345u64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 33) as f32 / (1u64 << 31) as f32
        };
        let scales = [32.0f32, 12.0, 5.0, 2.5];
        let grids: Vec<(usize, Vec<f32>)> = scales
            .iter()
            .map(|s| {
                let n = ((w.max(h) as f32 + 200.0) / s) as usize + 3;
                (n, (0..n * n).map(|_| rnd()).collect())
            })
            .collect();
        let mut data = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let (fx, fy) = (x as f32 - dx + 100.0, y as f32 - dy + 100.0);
                let mut v = 0.0;
                for (s, (n, g)) in scales.iter().zip(&grids) {
                    let (gx, gy) = (fx / s, fy / s);
                    let (x0, y0) = (gx.floor() as usize, gy.floor() as usize);
                    let (tx, ty) = (gx - x0 as f32, gy - y0 as f32);
                    let at = |i: usize, j: usize| g[(j.min(n - 1)) * n + i.min(n - 1)];
                    let top = at(x0, y0) * (1.0 - tx) + at(x0 + 1, y0) * tx;
                    let bot = at(x0, y0 + 1) * (1.0 - tx) + at(x0 + 1, y0 + 1) * tx;
                    v += 50.0 * (top * (1.0 - ty) + bot * ty);
                }
                data[y * w + x] = v;
            }
        }
        ImageF32 { width: w, height: h, data }
    }

    #[test]
    fn recovers_a_large_translation() {
        let (w, h) = (160, 96);
        let (dx, dy) = (23.4f32, -7.7f32);
        let i0 = texture(w, h, 0.0, 0.0);
        let i1 = texture(w, h, dx, dy);
        let flow = dense_flow(&i0, &i1, &FlowParams::MEDIUM).unwrap();
        // Away from the borders, where the content leaves the image.
        let mut err = Vec::new();
        for y in 20..h - 20 {
            for x in 40..w - 40 {
                let (u, v) = flow.at(x, y);
                err.push(((u - dx).powi(2) + (v - dy).powi(2)).sqrt());
            }
        }
        err.sort_by(f32::total_cmp);
        let median = err[err.len() / 2];
        assert!(median < 0.1, "median end-point error {median}");
    }

    /// Mean end-point error of `params` on frame pairs of a rendered drive, against the exact
    /// flow (pixels whose true target stays inside the image).
    fn rendered_epe(params: &FlowParams, seed: u64, fps: f64) -> f64 {
        let mut config = crate::synth::SynthConfig::default_with_seed(seed);
        config.frames = 4;
        config.fps = fps;
        config.width = 640;
        config.height = 384;
        let seq = crate::synth::Sequence::new(config).unwrap();
        let mut total = 0.0;
        for k in [0, 2] {
            let (a, b) = (seq.render(k), seq.render(k + 1));
            let truth = seq.ground_truth_flow(k, &a.depth);
            let flow = dense_flow(&ImageF32::from_gray(&a.image), &ImageF32::from_gray(&b.image), params).unwrap();
            let (w, h) = (truth.width, truth.height);
            let mask: Vec<bool> = (0..w * h)
                .map(|i| {
                    let (x, y) = ((i % w) as f32 + truth.u[i], (i / w) as f32 + truth.v[i]);
                    x.is_finite() && y.is_finite() && x >= 0.0 && y >= 0.0 && x <= (w - 1) as f32 && y <= (h - 1) as f32
                })
                .collect();
            total += end_point_error(&flow, &truth, Some(&mask));
        }
        total / 2.0
    }

    #[test]
    fn rendered_drives_get_accurate_flow_and_the_refinement_helps() {
        // Scenes like those of benches/flow_vs_opencv.py (where OpenCV's DIS MEDIUM scores
        // 3.2 px and the old patch-only flow 12 px); this pair measures 3.95 px.
        let fast = rendered_epe(&FlowParams::FAST, 301, 10.0);
        let medium = rendered_epe(&FlowParams::MEDIUM, 301, 10.0);
        assert!(medium < 4.5, "medium preset: mean end-point error {medium:.2} px");
        assert!(medium < 0.9 * fast, "refinement should help: medium {medium:.2} px, fast {fast:.2} px");
        // Low frame rate: twice the motion.
        let slow = rendered_epe(&FlowParams::MEDIUM, 302, 5.0);
        assert!(slow < 6.5, "medium preset at 5 Hz (measures 5.3 px): mean end-point error {slow:.2} px");
    }

    #[test]
    fn a_resized_image_is_the_bilinear_sample_at_each_pixel_centre() {
        // 960 wide: resampled straight to 640; 1500: halved, then resampled.
        for (w, h) in [(960u32, 540u32), (1500, 301)] {
            let pixels = (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect();
            let image = GrayImage::new(w, h, pixels).unwrap();
            let resized = resize_to_width(&image, 640);
            let mut source = ImageF32::from_gray(&image);
            while source.width > 960 {
                source = source.downsample();
            }
            let scale = source.width as f32 / 640.0;
            assert_eq!(resized.width, 640);
            assert_eq!(resized.height, ((source.height as f32 / scale).round() as usize).max(1));
            for y in 0..resized.height {
                for x in 0..resized.width {
                    let expected = source.sample((x as f32 + 0.5) * scale - 0.5, (y as f32 + 0.5) * scale - 0.5);
                    assert_eq!(resized.data[y * resized.width + x], expected, "({x}, {y}) of {w}x{h}");
                }
            }
        }
    }

    #[test]
    fn tiny_and_odd_sized_images_work() {
        for (w, h) in [(8, 8), (13, 9), (37, 21), (101, 17)] {
            let i0 = texture(w, h, 0.0, 0.0);
            let i1 = texture(w, h, 1.5, -0.5);
            for params in [FlowParams::FAST, FlowParams::MEDIUM, FlowParams::ACCURATE] {
                let flow = dense_flow(&i0, &i1, &params).unwrap();
                assert_eq!((flow.width, flow.height), (w, h));
                assert!(flow.u.iter().chain(&flow.v).all(|x| x.is_finite()), "{w}x{h}: non-finite flow");
            }
        }
        assert!(matches!(
            dense_flow(&texture(6, 6, 0.0, 0.0), &texture(6, 6, 0.0, 0.0), &FlowParams::FAST),
            Err(FlowError::TooSmall(6, 6))
        ));
    }

    #[test]
    fn flo_round_trip_and_bad_files() {
        let mut f = FlowField::zeros(3, 2);
        f.u[4] = 1.5;
        f.v[5] = -2.0;
        let mut bytes = Vec::new();
        f.write_flo(&mut bytes).unwrap();
        assert_eq!(FlowField::read_flo(&bytes).unwrap(), f);
        assert!(FlowField::read_flo(&bytes[..20]).is_err());
        assert!(FlowField::read_flo(b"nope").is_err());
    }
}
