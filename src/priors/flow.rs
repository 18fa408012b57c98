//! Dense optical flow in the manner of DIS (Dense Inverse Search, Kroeger et al., ECCV 2016):
//! coarse-to-fine, inverse-compositional Lucas–Kanade on a grid of overlapping patches at each
//! pyramid level, then densification by photometric-error–weighted averaging of the patches that
//! cover a pixel. (DIS's optional variational refinement is not done.) Parallel over patch rows.

use std::io::Write;

use rayon::prelude::*;

use super::pyramid::{pyramid, ImageF32};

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
        let (su, sv) = (
            ImageF32 { width: self.width, height: self.height, data: self.u.clone() },
            ImageF32 { width: self.width, height: self.height, data: self.v.clone() },
        );
        out.u.par_chunks_mut(width).zip(out.v.par_chunks_mut(width)).enumerate().for_each(|(y, (ru, rv))| {
            let fy = (y as f32 + 0.5) / 2.0 - 0.5;
            for x in 0..width {
                let fx = (x as f32 + 0.5) / 2.0 - 0.5;
                ru[x] = 2.0 * su.sample(fx, fy);
                rv[x] = 2.0 * sv.sample(fx, fy);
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

/// Settings of the flow.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowParams {
    /// Side of the square patches, pixels.
    pub patch: usize,
    /// Distance between patch origins, pixels.
    pub stride: usize,
    /// Most Gauss–Newton iterations per patch.
    pub iterations: usize,
    /// Coarsest level side, pixels.
    pub min_side: usize,
    /// Finest level computed (0 = full resolution; 1 = half, then upsampled).
    pub finest_level: usize,
    /// Radius of the exhaustive integer search at the coarsest level, pixels of that level
    /// (so that motions beyond the reach of Lucas–Kanade are found).
    pub coarse_search: usize,
}

impl FlowParams {
    /// Fast: half-resolution finest level, sparse patches.
    pub const FAST: FlowParams =
        FlowParams { patch: 8, stride: 6, iterations: 8, min_side: 8, finest_level: 1, coarse_search: 6 };
    /// Balanced: full resolution, patches every 6 pixels, fewer iterations (about half the time
    /// of medium).
    pub const BALANCED: FlowParams =
        FlowParams { patch: 8, stride: 6, iterations: 8, min_side: 8, finest_level: 0, coarse_search: 6 };
    /// Medium: full resolution, patches every 4 pixels.
    pub const MEDIUM: FlowParams =
        FlowParams { patch: 8, stride: 4, iterations: 12, min_side: 8, finest_level: 0, coarse_search: 6 };
}

/// Gradients of a level by central differences.
fn gradients(img: &ImageF32) -> (ImageF32, ImageF32) {
    let (w, h) = (img.width, img.height);
    let mut gx = vec![0.0f32; w * h];
    let mut gy = vec![0.0f32; w * h];
    gx.par_chunks_mut(w).zip(gy.par_chunks_mut(w)).enumerate().for_each(|(y, (rx, ry))| {
        for x in 0..w {
            let (xi, yi) = (x as isize, y as isize);
            rx[x] = 0.5 * (img.at(xi + 1, yi) - img.at(xi - 1, yi));
            ry[x] = 0.5 * (img.at(xi, yi + 1) - img.at(xi, yi - 1));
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

/// Inverse-compositional search of one patch; returns its flow.
#[allow(clippy::too_many_arguments)]
fn search_patch(
    i0: &ImageF32,
    i1: &ImageF32,
    gx: &ImageF32,
    gy: &ImageF32,
    x0: usize,
    y0: usize,
    init: (f32, f32),
    p: &FlowParams,
) -> (f32, f32) {
    let n = p.patch;
    // The residual is mean-normalised (robust to exposure changes), so the Jacobian is too:
    // gradients minus their patch mean.
    let (mut mgx, mut mgy, mut t_mean) = (0.0f32, 0.0f32, 0.0f32);
    for y in y0..y0 + n {
        for x in x0..x0 + n {
            let i = y * i0.width + x;
            mgx += gx.data[i];
            mgy += gy.data[i];
            t_mean += i0.data[i];
        }
    }
    let count = (n * n) as f32;
    let (mgx, mgy) = (mgx / count, mgy / count);
    let (mut h11, mut h12, mut h22) = (0.0f32, 0.0f32, 0.0f32);
    for y in y0..y0 + n {
        for x in x0..x0 + n {
            let i = y * i0.width + x;
            let (a, b) = (gx.data[i] - mgx, gy.data[i] - mgy);
            h11 += a * a;
            h12 += a * b;
            h22 += b * b;
        }
    }
    t_mean /= count;
    // Regularised so that textureless patches stay at their initial flow.
    let reg = 1e-2 * count;
    let det = (h11 + reg) * (h22 + reg) - h12 * h12;
    if det <= 1e-6 {
        return init;
    }
    let (inv11, inv12, inv22) = ((h22 + reg) / det, -h12 / det, (h11 + reg) / det);
    let (mut u, mut v) = init;
    let max_move = 2.0 * n as f32;
    // The warped patch is sampled once per iteration into this buffer.
    let mut warped = vec![0.0f32; n * n];
    for _ in 0..p.iterations {
        let mut w_mean = 0.0f32;
        for (j, y) in (y0..y0 + n).enumerate() {
            for (i, x) in (x0..x0 + n).enumerate() {
                let value = i1.sample(x as f32 + u, y as f32 + v);
                warped[j * n + i] = value;
                w_mean += value;
            }
        }
        w_mean /= count;
        let (mut b1, mut b2) = (0.0f32, 0.0f32);
        for (j, y) in (y0..y0 + n).enumerate() {
            for (i, x) in (x0..x0 + n).enumerate() {
                let k = y * i0.width + x;
                let e = (warped[j * n + i] - w_mean) - (i0.data[k] - t_mean);
                b1 += (gx.data[k] - mgx) * e;
                b2 += (gy.data[k] - mgy) * e;
            }
        }
        let (du, dv) = (inv11 * b1 + inv12 * b2, inv12 * b1 + inv22 * b2);
        u -= du;
        v -= dv;
        if (u - init.0).abs() > max_move || (v - init.1).abs() > max_move || !u.is_finite() || !v.is_finite() {
            return init;
        }
        if du * du + dv * dv < 1e-4 {
            break;
        }
    }
    (u, v)
}

/// Best integer displacement of a patch within `radius`, by mean-normalised SSD.
fn exhaustive_search(i0: &ImageF32, i1: &ImageF32, x0: usize, y0: usize, n: usize, radius: usize) -> (f32, f32) {
    let count = (n * n) as f32;
    let t_mean: f32 = (y0..y0 + n)
        .flat_map(|y| (x0..x0 + n).map(move |x| (x, y)))
        .map(|(x, y)| i0.data[y * i0.width + x])
        .sum::<f32>()
        / count;
    let r = radius as isize;
    let mut best = (f32::INFINITY, 0isize, 0isize);
    for dy in -r..=r {
        for dx in -r..=r {
            let mut w_mean = 0.0;
            for y in y0..y0 + n {
                for x in x0..x0 + n {
                    w_mean += i1.at(x as isize + dx, y as isize + dy);
                }
            }
            w_mean /= count;
            let mut ssd = 0.0;
            for y in y0..y0 + n {
                for x in x0..x0 + n {
                    let e = (i1.at(x as isize + dx, y as isize + dy) - w_mean) - (i0.data[y * i0.width + x] - t_mean);
                    ssd += e * e;
                }
            }
            // Prefer small motions on ties.
            let ssd = ssd * (1.0 + 1e-3 * ((dx * dx + dy * dy) as f32).sqrt());
            if ssd < best.0 {
                best = (ssd, dx, dy);
            }
        }
    }
    (best.1 as f32, best.2 as f32)
}

/// One pyramid level: patch search then densification, starting from `init` (or, at the
/// coarsest level, from an exhaustive search when `coarse` is set).
fn refine_level(i0: &ImageF32, i1: &ImageF32, init: &FlowField, p: &FlowParams, coarse: bool) -> FlowField {
    let (w, h) = (i0.width, i0.height);
    let (gx, gy) = gradients(i0);
    let xs = origins(w, p.patch, p.stride);
    let ys = origins(h, p.patch, p.stride);
    let n = p.patch.min(w).min(h);
    let p = FlowParams { patch: n, ..*p };
    let patches: Vec<Vec<(f32, f32)>> = ys
        .par_iter()
        .map(|&y0| {
            xs.iter()
                .map(|&x0| {
                    let c = if coarse && p.coarse_search > 0 {
                        exhaustive_search(i0, i1, x0, y0, n, p.coarse_search)
                    } else {
                        init.at(x0 + n / 2, y0 + n / 2)
                    };
                    search_patch(i0, i1, &gx, &gy, x0, y0, c, &p)
                })
                .collect()
        })
        .collect();
    // Densify: each pixel averages the patches covering it, weighted by 1 / max(1, |residual|).
    let mut acc_u = vec![0.0f32; w * h];
    let mut acc_v = vec![0.0f32; w * h];
    let mut acc_w = vec![0.0f32; w * h];
    for (row, &y0) in patches.iter().zip(&ys) {
        for (&(u, v), &x0) in row.iter().zip(&xs) {
            for y in y0..y0 + n {
                for x in x0..x0 + n {
                    let i = y * w + x;
                    let r = (i1.sample(x as f32 + u, y as f32 + v) - i0.data[i]).abs();
                    let wt = 1.0 / r.max(1.0);
                    acc_u[i] += wt * u;
                    acc_v[i] += wt * v;
                    acc_w[i] += wt;
                }
            }
        }
    }
    let mut out = FlowField::zeros(w, h);
    for i in 0..w * h {
        if acc_w[i] > 0.0 {
            out.u[i] = acc_u[i] / acc_w[i];
            out.v[i] = acc_v[i] / acc_w[i];
        } else {
            out.u[i] = init.u[i];
            out.v[i] = init.v[i];
        }
    }
    out
}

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
    pyramid(image, params.min_side.max(params.patch))
}

/// Dense flow from `i0` to `i1`.
pub fn dense_flow(i0: &ImageF32, i1: &ImageF32, params: &FlowParams) -> Result<FlowField, FlowError> {
    dense_flow_between(&flow_pyramid(i0.clone(), params), &flow_pyramid(i1.clone(), params), params)
}

/// Dense flow from the image of pyramid `p0` to that of `p1` (both from [`flow_pyramid`] with the
/// same `params`).
pub fn dense_flow_between(p0: &[ImageF32], p1: &[ImageF32], params: &FlowParams) -> Result<FlowField, FlowError> {
    let (Some(i0), Some(i1)) = (p0.first(), p1.first()) else { return Err(FlowError::TooSmall(0, 0)) };
    if (i0.width, i0.height) != (i1.width, i1.height) || p0.len() != p1.len() {
        return Err(FlowError::SizeMismatch((i0.width, i0.height), (i1.width, i1.height)));
    }
    if i0.width < params.patch || i0.height < params.patch {
        return Err(FlowError::TooSmall(i0.width, i0.height));
    }
    let coarsest = p0.len() - 1;
    let finest = params.finest_level.min(coarsest);
    let mut flow = FlowField::zeros(p0[coarsest].width, p0[coarsest].height);
    for level in (finest..=coarsest).rev() {
        if level != coarsest {
            flow = flow.upsample(p0[level].width, p0[level].height);
        }
        flow = refine_level(&p0[level], &p1[level], &flow, params, level == coarsest);
    }
    for level in (0..finest).rev() {
        flow = flow.upsample(p0[level].width, p0[level].height);
    }
    Ok(flow)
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

#[cfg(test)]
mod tests {
    use super::*;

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
