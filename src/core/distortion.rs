//! Lens distortion of a calibrated camera (the ROS `CameraInfo` models) and undistortion of its
//! images to the pinhole camera of the same `K`, which the estimators assume.
//!
//! Models, on normalised coordinates `(x, y) = ((u − cx)/fx, (v − cy)/fy)`, as OpenCV and ROS
//! define them:
//! - `plumb_bob` (`k1, k2, p1, p2, k3`) and `rational_polynomial` (`k1, k2, p1, p2, k3, k4, k5,
//!   k6`): radial `(1 + k1 r² + k2 r⁴ + k3 r⁶) / (1 + k4 r² + k5 r⁴ + k6 r⁶)` and tangential terms;
//! - `equidistant` (fisheye, `k1..k4`): `θ_d = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸)`.

use crate::core::camera::PinholeCamera;
use crate::core::frame::GrayImage;

/// A lens distortion model with its coefficients.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Distortion {
    /// Radial (rational, `k1..k6`) and tangential (`p1, p2`) distortion; `plumb_bob` has
    /// `k4 = k5 = k6 = 0`.
    Radial {
        /// Radial numerator `k1, k2, k3`.
        k: [f64; 3],
        /// Radial denominator `k4, k5, k6`.
        k_denominator: [f64; 3],
        /// Tangential `p1, p2`.
        p: [f64; 2],
    },
    /// Fisheye (`equidistant`) `k1..k4`.
    Equidistant {
        /// `k1..k4`.
        k: [f64; 4],
    },
}

/// Why a distortion description cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DistortionError {
    /// A model openvo does not implement.
    #[error("distortion model '{0}' is not supported (plumb_bob, rational_polynomial, equidistant)")]
    UnknownModel(String),
    /// Too few coefficients or a non-finite one.
    #[error("distortion model '{model}' needs {needed} finite coefficients, got {got:?}")]
    BadCoefficients {
        /// The model.
        model: String,
        /// How many it needs.
        needed: usize,
        /// What came.
        got: Vec<f64>,
    },
}

impl Distortion {
    /// The distortion of a ROS `distortion_model` and `D`; `None` when every coefficient is 0
    /// (or there are none): the image is already a pinhole image.
    pub fn from_ros(model: &str, d: &[f64]) -> Result<Option<Distortion>, DistortionError> {
        if d.iter().all(|c| *c == 0.0) {
            return Ok(None);
        }
        let needed = match model {
            "plumb_bob" => 5,
            "rational_polynomial" => 8,
            "equidistant" | "fisheye" => 4,
            other => return Err(DistortionError::UnknownModel(other.to_string())),
        };
        if d.len() < needed || d.iter().any(|c| !c.is_finite()) {
            return Err(DistortionError::BadCoefficients { model: model.into(), needed, got: d.to_vec() });
        }
        let c = |i: usize| d.get(i).copied().unwrap_or(0.0);
        Ok(Some(match needed {
            4 => Distortion::Equidistant { k: [c(0), c(1), c(2), c(3)] },
            _ => Distortion::Radial { k: [c(0), c(1), c(4)], k_denominator: [c(5), c(6), c(7)], p: [c(2), c(3)] },
        }))
    }

    /// Distorts the normalised point `(x, y)` of the pinhole camera: where it appears in the
    /// raw image, normalised. `None` where the model is not defined (behind a fisheye, or a
    /// rational denominator at zero).
    pub fn distort(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        match *self {
            Distortion::Radial { k, k_denominator: q, p } => {
                let r2 = x * x + y * y;
                let num = 1.0 + r2 * (k[0] + r2 * (k[1] + r2 * k[2]));
                let den = 1.0 + r2 * (q[0] + r2 * (q[1] + r2 * q[2]));
                if den.abs() < 1e-9 {
                    return None;
                }
                let radial = num / den;
                let xd = x * radial + 2.0 * p[0] * x * y + p[1] * (r2 + 2.0 * x * x);
                let yd = y * radial + p[0] * (r2 + 2.0 * y * y) + 2.0 * p[1] * x * y;
                Some((xd, yd))
            }
            Distortion::Equidistant { k } => {
                let r = (x * x + y * y).sqrt();
                if r < 1e-12 {
                    return Some((x, y));
                }
                let theta = r.atan();
                let t2 = theta * theta;
                let theta_d = theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))));
                Some((x * theta_d / r, y * theta_d / r))
            }
        }
    }
}

impl Distortion {
    /// The pinhole normalised point that [`Distortion::distort`] maps to `(xd, yd)` (fixed-point
    /// iteration); `None` where it does not converge.
    pub fn undistort(&self, xd: f64, yd: f64) -> Option<(f64, f64)> {
        let (mut x, mut y) = (xd, yd);
        for _ in 0..100 {
            let (dx, dy) = self.distort(x, y)?;
            let (ex, ey) = (xd - dx, yd - dy);
            if ex.abs() < 1e-10 && ey.abs() < 1e-10 {
                return Some((x, y));
            }
            x += ex;
            y += ey;
            if !(x.is_finite() && y.is_finite()) {
                return None;
            }
        }
        None
    }

    /// The raw (distorted) image of a pinhole image of `camera` (bilinear; 0 where the ray falls
    /// outside the pinhole image): how a real lens would have recorded it.
    pub fn distort_image(&self, camera: &PinholeCamera, pinhole: &GrayImage) -> GrayImage {
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut pixels = vec![0u8; w * h];
        for v in 0..h {
            for u in 0..w {
                let (xd, yd) = ((u as f64 - camera.cx) / camera.fx, (v as f64 - camera.cy) / camera.fy);
                if let Some((x, y)) = self.undistort(xd, yd) {
                    let (pu, pv) = (camera.fx * x + camera.cx, camera.fy * y + camera.cy);
                    pixels[v * w + u] = bilinear(pinhole, pu as f32, pv as f32).unwrap_or(0);
                }
            }
        }
        GrayImage { width: camera.width, height: camera.height, pixels }
    }
}

/// Bilinear sample of `img` at `(u, v)`; `None` outside.
fn bilinear(img: &GrayImage, u: f32, v: f32) -> Option<u8> {
    let (w, h) = (img.width as usize, img.height as usize);
    if !(u >= 0.0 && v >= 0.0 && u <= (w - 1) as f32 && v <= (h - 1) as f32) {
        return None;
    }
    let px = |x: usize, y: usize| img.pixels[y * w + x] as f32;
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (fx, fy) = (u - x0 as f32, v - y0 as f32);
    let top = px(x0, y0) * (1.0 - fx) + px(x1, y0) * fx;
    let bottom = px(x0, y1) * (1.0 - fx) + px(x1, y1) * fx;
    Some((top * (1.0 - fy) + bottom * fy).round().clamp(0.0, 255.0) as u8)
}

/// Resamples raw images of a distorted camera into the pinhole images of the same `K` (bilinear;
/// pixels whose ray falls outside the raw image become 0). The map is computed once.
#[derive(Debug, Clone)]
pub struct Undistorter {
    width: u32,
    height: u32,
    /// For each output pixel, its raw-image position (NaN: outside).
    map: Vec<(f32, f32)>,
}

impl Undistorter {
    /// The undistortion of `camera`'s images (their size is the camera's).
    pub fn new(camera: &PinholeCamera, distortion: &Distortion) -> Self {
        let (w, h) = (camera.width, camera.height);
        let mut map = Vec::with_capacity((w * h) as usize);
        for v in 0..h {
            for u in 0..w {
                let (x, y) = ((u as f64 - camera.cx) / camera.fx, (v as f64 - camera.cy) / camera.fy);
                let raw =
                    distortion.distort(x, y).map(|(xd, yd)| (camera.fx * xd + camera.cx, camera.fy * yd + camera.cy));
                map.push(match raw {
                    Some((ru, rv)) if ru >= 0.0 && rv >= 0.0 && ru <= (w - 1) as f64 && rv <= (h - 1) as f64 => {
                        (ru as f32, rv as f32)
                    }
                    _ => (f32::NAN, f32::NAN),
                });
            }
        }
        Undistorter { width: w, height: h, map }
    }

    /// The size of the images it takes and gives.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }

    /// The pinhole image of a raw image (which must be of [`Undistorter::size`]).
    pub fn apply(&self, raw: &GrayImage) -> Option<GrayImage> {
        if (raw.width, raw.height) != (self.width, self.height) {
            return None;
        }
        let pixels =
            self.map.iter().map(|&(u, v)| if u.is_nan() { 0 } else { bilinear(raw, u, v).unwrap_or(0) }).collect();
        Some(GrayImage { width: self.width, height: self.height, pixels })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_descriptions() {
        assert_eq!(Distortion::from_ros("plumb_bob", &[0.0; 5]), Ok(None));
        assert_eq!(Distortion::from_ros("plumb_bob", &[]), Ok(None));
        let d = Distortion::from_ros("plumb_bob", &[-0.3, 0.1, 0.001, -0.002, 0.0]).unwrap().unwrap();
        assert_eq!(d, Distortion::Radial { k: [-0.3, 0.1, 0.0], k_denominator: [0.0; 3], p: [0.001, -0.002] });
        assert!(matches!(Distortion::from_ros("kannala", &[0.1]), Err(DistortionError::UnknownModel(_))));
        assert!(matches!(
            Distortion::from_ros("rational_polynomial", &[0.1, 0.0, 0.0, 0.0, 0.0]),
            Err(DistortionError::BadCoefficients { .. })
        ));
        assert!(Distortion::from_ros("plumb_bob", &[f64::NAN, 0.0, 0.0, 0.0, 0.0]).is_err());
        assert!(matches!(
            Distortion::from_ros("equidistant", &[0.1, 0.0, 0.0, 0.0]),
            Ok(Some(Distortion::Equidistant { .. }))
        ));
    }

    #[test]
    fn plumb_bob_and_equidistant_follow_their_formulas() {
        // The point (0.3, -0.2) with D = (-0.28, 0.07, 0.001, -0.0005, 0.01), term by term.
        let d = Distortion::from_ros("plumb_bob", &[-0.28, 0.07, 0.001, -0.0005, 0.01]).unwrap().unwrap();
        let (x, y) = d.distort(0.3, -0.2).unwrap();
        let r2: f64 = 0.13;
        let radial = 1.0 - 0.28 * r2 + 0.07 * r2 * r2 + 0.01 * r2 * r2 * r2;
        let ex = 0.3 * radial + 2.0 * 0.001 * 0.3 * -0.2 + -0.0005 * (r2 + 2.0 * 0.09);
        let ey = -0.2 * radial + 0.001 * (r2 + 2.0 * 0.04) + 2.0 * -0.0005 * 0.3 * -0.2;
        assert!((x - ex).abs() < 1e-12 && (y - ey).abs() < 1e-12);
        // Equidistant: θ_d = θ(1 + k1 θ²) for a point at 45°.
        let f = Distortion::Equidistant { k: [0.1, 0.0, 0.0, 0.0] };
        let (xf, _) = f.distort(1.0, 0.0).unwrap();
        let t = std::f64::consts::FRAC_PI_4;
        assert!((xf - t * (1.0 + 0.1 * t * t)).abs() < 1e-12);
    }

    #[test]
    fn undistorting_a_distorted_image_gives_the_pinhole_image_back() {
        // A pinhole picture of smooth texture, distorted with barrel distortion (each raw pixel
        // takes the pinhole picture where its ray is), then undistorted.
        let cam = PinholeCamera::new(300.0, 300.0, 159.5, 119.5, 320, 240).unwrap();
        let d = Distortion::from_ros("plumb_bob", &[-0.25, 0.05, 0.0, 0.0, 0.0]).unwrap().unwrap();
        let pinhole = |u: f64, v: f64| 128.0 + 60.0 * (u / 9.0).sin() * (v / 7.0).cos();
        let mut raw = Vec::new();
        for v in 0..240 {
            for u in 0..320 {
                let (xd, yd) = ((u as f64 - cam.cx) / cam.fx, (v as f64 - cam.cy) / cam.fy);
                let (x, y) = d.undistort(xd, yd).unwrap();
                raw.push(pinhole(cam.fx * x + cam.cx, cam.fy * y + cam.cy).round() as u8);
            }
        }
        let raw = GrayImage::new(320, 240, raw).unwrap();
        let out = Undistorter::new(&cam, &d).apply(&raw).unwrap();
        let (mut err, mut n, mut raw_err) = (0.0, 0, 0.0);
        for v in 20..220 {
            for u in 20..300 {
                let truth = pinhole(u as f64, v as f64);
                err += (out.pixels[v * 320 + u] as f64 - truth).abs();
                raw_err += (raw.pixels[v * 320 + u] as f64 - truth).abs();
                n += 1;
            }
        }
        let (err, raw_err) = (err / n as f64, raw_err / n as f64);
        assert!(err < 2.0, "undistorted mean error {err}");
        assert!(raw_err > 10.0 * err, "the raw image differs: {raw_err}");
        assert!(Undistorter::new(&cam, &d).apply(&GrayImage::new(10, 10, vec![0; 100]).unwrap()).is_none());
    }
}
