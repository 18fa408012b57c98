//! Camera intrinsics as a type.

/// A pinhole camera: focal lengths and principal point in pixels, for an image of a given size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinholeCamera {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

/// Intrinsics that cannot describe a camera.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// A focal length that is zero, negative or not finite.
    #[error("focal lengths must be finite and positive, got fx = {fx}, fy = {fy}")]
    BadFocal {
        /// fx as given.
        fx: f64,
        /// fy as given.
        fy: f64,
    },
    /// A principal point that is not finite.
    #[error("principal point must be finite, got ({cx}, {cy})")]
    BadPrincipalPoint {
        /// cx as given.
        cx: f64,
        /// cy as given.
        cy: f64,
    },
    /// A zero-size image.
    #[error("image size {width}x{height} has no pixels")]
    EmptyImage {
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
    /// A field of view outside (0°, 180°).
    #[error("horizontal field of view must be in (0, 180) degrees, got {0}")]
    BadFov(f64),
}

impl PinholeCamera {
    /// Checked constructor.
    pub fn new(fx: f64, fy: f64, cx: f64, cy: f64, width: u32, height: u32) -> Result<Self, CameraError> {
        if !(fx.is_finite() && fy.is_finite() && fx > 0.0 && fy > 0.0) {
            return Err(CameraError::BadFocal { fx, fy });
        }
        if !(cx.is_finite() && cy.is_finite()) {
            return Err(CameraError::BadPrincipalPoint { cx, cy });
        }
        if width == 0 || height == 0 {
            return Err(CameraError::EmptyImage { width, height });
        }
        Ok(PinholeCamera { fx, fy, cx, cy, width, height })
    }

    /// A camera with square pixels, the principal point at the image centre, and the given
    /// horizontal field of view in degrees.
    pub fn from_hfov(hfov_deg: f64, width: u32, height: u32) -> Result<Self, CameraError> {
        if !(hfov_deg > 0.0 && hfov_deg < 180.0) {
            return Err(CameraError::BadFov(hfov_deg));
        }
        let f = width as f64 / 2.0 / (hfov_deg.to_radians() / 2.0).tan();
        Self::new(f, f, (width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0, width, height)
    }

    /// Horizontal field of view, degrees.
    pub fn hfov_deg(&self) -> f64 {
        2.0 * (self.width as f64 / 2.0 / self.fx).atan().to_degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hfov_round_trip() {
        let cam = PinholeCamera::from_hfov(80.0, 640, 384).unwrap();
        assert!((cam.hfov_deg() - 80.0).abs() < 1e-9);
    }

    #[test]
    fn rejects_bad_intrinsics() {
        assert!(PinholeCamera::new(0.0, 500.0, 1.0, 1.0, 10, 10).is_err());
        assert!(PinholeCamera::new(f64::NAN, 500.0, 1.0, 1.0, 10, 10).is_err());
        assert!(PinholeCamera::new(500.0, 500.0, f64::INFINITY, 1.0, 10, 10).is_err());
        assert!(PinholeCamera::new(500.0, 500.0, 1.0, 1.0, 0, 10).is_err());
        assert!(PinholeCamera::from_hfov(180.0, 10, 10).is_err());
    }
}
