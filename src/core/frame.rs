//! What the pipeline consumes: a stamped grey image, optionally with intrinsics and depth.

use super::camera::PinholeCamera;

/// An 8-bit single-channel image, row-major, tightly packed.
#[derive(Debug, Clone, PartialEq)]
pub struct GrayImage {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `width * height` intensities.
    pub pixels: Vec<u8>,
}

impl GrayImage {
    /// Wraps pixels; `None` when the buffer does not hold exactly `width * height` bytes or the
    /// image is empty.
    pub fn new(width: u32, height: u32, pixels: Vec<u8>) -> Option<Self> {
        let expected = (width as usize).checked_mul(height as usize)?;
        (expected > 0 && pixels.len() == expected).then_some(GrayImage { width, height, pixels })
    }

    /// Intensity at a pixel, `None` outside the image.
    pub fn get(&self, x: u32, y: u32) -> Option<u8> {
        if x >= self.width || y >= self.height {
            return None;
        }
        self.pixels.get(y as usize * self.width as usize + x as usize).copied()
    }
}

/// Metric depth along the optical axis, metres, row-major; invalid pixels are NaN.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthImage {
    /// Columns.
    pub width: u32,
    /// Rows.
    pub height: u32,
    /// `width * height` depths in metres (NaN where unknown).
    pub metres: Vec<f32>,
}

impl DepthImage {
    /// The depth of a 16-bit reading in millimetres (`16UC1`, a depth PNG), metres: 0 is no
    /// reading (NaN).
    pub fn metres_from_millimetres(mm: u16) -> f32 {
        if mm == 0 {
            f32::NAN
        } else {
            mm as f32 * 1e-3
        }
    }

    /// Fraction of pixels with a finite, positive depth.
    pub fn valid_fraction(&self) -> f64 {
        if self.metres.is_empty() {
            return 0.0;
        }
        let valid = self.metres.iter().filter(|d| d.is_finite() && **d > 0.0).count();
        valid as f64 / self.metres.len() as f64
    }
}

/// One camera frame as the core sees it.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Header stamp of the image, nanoseconds (the only time the core uses).
    pub stamp_ns: i64,
    /// The image, converted to grey.
    pub image: GrayImage,
    /// Intrinsics of this image, when known.
    pub camera: Option<PinholeCamera>,
    /// Metric depth registered to this image, when a depth source has one.
    pub depth: Option<DepthImage>,
}
