//! Float images and Gaussian pyramids.

use rayon::prelude::*;

use crate::core::frame::GrayImage;

/// A single-channel `f32` image, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageF32 {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `width * height` values.
    pub data: Vec<f32>,
}

impl ImageF32 {
    /// From an 8-bit image.
    pub fn from_gray(img: &GrayImage) -> Self {
        ImageF32 {
            width: img.width as usize,
            height: img.height as usize,
            data: img.pixels.iter().map(|&p| p as f32).collect(),
        }
    }

    /// Value at integer coordinates, clamped to the border.
    #[inline]
    pub fn at(&self, x: isize, y: isize) -> f32 {
        let x = x.clamp(0, self.width as isize - 1) as usize;
        let y = y.clamp(0, self.height as isize - 1) as usize;
        self.data[y * self.width + x]
    }

    /// Bilinear sample, clamped to the border.
    #[inline]
    pub fn sample(&self, x: f32, y: f32) -> f32 {
        let x = x.clamp(0.0, (self.width - 1) as f32);
        let y = y.clamp(0.0, (self.height - 1) as f32);
        // Non-negative after the clamp, so truncation is the floor (and much cheaper).
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let row0 = y0 * self.width;
        let row1 = y1 * self.width;
        let top = self.data[row0 + x0] * (1.0 - fx) + self.data[row0 + x1] * fx;
        let bottom = self.data[row1 + x0] * (1.0 - fx) + self.data[row1 + x1] * fx;
        top * (1.0 - fy) + bottom * fy
    }

    /// The `n` × `n` samples ([`Self::sample`]) at `(x + i, y + j)`, row by row, where they all
    /// lie inside the image (`None` where one would be clamped at the border): every sample
    /// shares the bilinear weights of `(x, y)`.
    pub fn grid(&self, x: f32, y: f32, n: usize) -> Option<Vec<f32>> {
        let inside = |c: f32, len: usize| c >= 0.0 && c + (n as f32) < len as f32;
        if n == 0 || !inside(x, self.width) || !inside(y, self.height) {
            return None;
        }
        let (x0, y0) = (x as usize, y as usize);
        let (fx, fy) = (x - x0 as f32, y - y0 as f32);
        let mut out = Vec::with_capacity(n * n);
        for j in 0..n {
            let row0 = &self.data[(y0 + j) * self.width + x0..][..n + 1];
            let row1 = &self.data[(y0 + j + 1) * self.width + x0..][..n + 1];
            out.extend((0..n).map(|i| {
                let top = row0[i] * (1.0 - fx) + row0[i + 1] * fx;
                let bottom = row1[i] * (1.0 - fx) + row1[i + 1] * fx;
                top * (1.0 - fy) + bottom * fy
            }));
        }
        Some(out)
    }

    /// Half-size image after a separable [1 4 6 4 1]/16 blur.
    pub fn downsample(&self) -> Self {
        let (w, h) = (self.width, self.height);
        let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
        const K: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
        // Horizontal pass at every row, keeping even columns (the row padded by two replicated
        // pixels on each side).
        let mut tmp = vec![0.0f32; nw * h];
        for_rows(&mut tmp, nw, |y, out| {
            let src = &self.data[y * w..(y + 1) * w];
            let mut padded = Vec::with_capacity(w + 5);
            padded.extend_from_slice(&[src[0], src[0]]);
            padded.extend_from_slice(src);
            padded.extend_from_slice(&[src[w - 1], src[w - 1], src[w - 1]]);
            for (nx, o) in out.iter_mut().enumerate() {
                let p = &padded[2 * nx..2 * nx + 5];
                *o = K[0] * p[0] + K[1] * p[1] + K[2] * p[2] + K[3] * p[3] + K[4] * p[4];
            }
        });
        let mut data = vec![0.0f32; nw * nh];
        for_rows(&mut data, nw, |ny, out| {
            let row = |k: isize| {
                let y = (2 * ny as isize + k - 2).clamp(0, h as isize - 1) as usize;
                &tmp[y * nw..(y + 1) * nw]
            };
            let (r0, r1, r2, r3, r4) = (row(0), row(1), row(2), row(3), row(4));
            for x in 0..nw {
                out[x] = K[0] * r0[x] + K[1] * r1[x] + K[2] * r2[x] + K[3] * r3[x] + K[4] * r4[x];
            }
        });
        ImageF32 { width: nw, height: nh, data }
    }
}

/// Below this many values a per-row loop runs on the calling thread: waking the pool costs more
/// than the work.
const PARALLEL_MIN: usize = 16_384;

/// Calls `f(y, row)` for every row of `width` values of `data`, in parallel when it is large.
pub(crate) fn for_rows<T: Send>(data: &mut [T], width: usize, f: impl Fn(usize, &mut [T]) + Sync + Send) {
    for_rows_of(data, width, data.len(), f)
}

/// [`for_rows`], in parallel when `work` (the values the rows stand for, where a row holds
/// several fields' worth) is large.
pub(crate) fn for_rows_of<T: Send>(
    data: &mut [T],
    width: usize,
    work: usize,
    f: impl Fn(usize, &mut [T]) + Sync + Send,
) {
    if work >= PARALLEL_MIN {
        data.par_chunks_mut(width).enumerate().for_each(|(y, row)| f(y, row));
    } else {
        data.chunks_mut(width).enumerate().for_each(|(y, row)| f(y, row));
    }
}

/// [`for_rows`] over two fields of the same shape at once.
pub(crate) fn for_rows2<T: Send, U: Send>(
    a: &mut [T],
    b: &mut [U],
    width_a: usize,
    width_b: usize,
    f: impl Fn(usize, &mut [T], &mut [U]) + Sync + Send,
) {
    if a.len() >= PARALLEL_MIN {
        a.par_chunks_mut(width_a).zip(b.par_chunks_mut(width_b)).enumerate().for_each(|(y, (ra, rb))| f(y, ra, rb));
    } else {
        a.chunks_mut(width_a).zip(b.chunks_mut(width_b)).enumerate().for_each(|(y, (ra, rb))| f(y, ra, rb));
    }
}

/// Levels from full resolution down, stopping before either side goes under `min_side` pixels.
pub fn pyramid(base: ImageF32, min_side: usize) -> Vec<ImageF32> {
    let mut levels = vec![base];
    loop {
        let last = &levels[levels.len() - 1];
        if last.width / 2 < min_side || last.height / 2 < min_side {
            break;
        }
        let next = last.downsample();
        levels.push(next);
    }
    levels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grid_is_the_samples_it_stands_for_and_none_where_one_would_be_clamped() {
        let (w, h) = (12, 9);
        let image = ImageF32 { width: w, height: h, data: (0..w * h).map(|i| ((i * 37) % 101) as f32).collect() };
        let (x, y) = (2.3f32, 1.6f32);
        let grid = image.grid(x, y, 5).expect("inside");
        for j in 0..5 {
            for i in 0..5 {
                let sample = image.sample(x + i as f32, y + j as f32);
                assert!((grid[j * 5 + i] - sample).abs() < 1e-4, "{i} {j}: {} vs {sample}", grid[j * 5 + i]);
            }
        }
        // The last column would need the pixel past the right border: clamped, so none.
        assert!(image.grid(w as f32 - 4.5, 1.0, 5).is_none());
        assert!(image.grid(w as f32 - 5.5, 1.0, 5).is_some());
        assert!(image.grid(-0.5, 1.0, 5).is_none());
        assert!(image.grid(1.0, h as f32 - 5.0, 5).is_none());
        assert!(image.grid(1.0, 1.0, 0).is_none());
    }
}
