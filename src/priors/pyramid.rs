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

    /// Half-size image after a separable [1 4 6 4 1]/16 blur.
    pub fn downsample(&self) -> Self {
        let (w, h) = (self.width, self.height);
        let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
        const K: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];
        // Horizontal pass at every row, keeping even columns.
        let mut tmp = vec![0.0f32; nw * h];
        tmp.par_chunks_mut(nw).enumerate().for_each(|(y, row)| {
            for (nx, out) in row.iter_mut().enumerate() {
                let x = (2 * nx) as isize;
                *out = (0..5).map(|k| K[k] * self.at(x + k as isize - 2, y as isize)).sum();
            }
        });
        let tmp = ImageF32 { width: nw, height: h, data: tmp };
        let mut data = vec![0.0f32; nw * nh];
        data.par_chunks_mut(nw).enumerate().for_each(|(ny, row)| {
            let y = (2 * ny) as isize;
            for (x, out) in row.iter_mut().enumerate() {
                *out = (0..5).map(|k| K[k] * tmp.at(x as isize, y + k as isize - 2)).sum();
            }
        });
        ImageF32 { width: nw, height: nh, data }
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
