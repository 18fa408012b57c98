//! `sensor_msgs/CameraInfo` → [`PinholeCamera`] and its lens [`Distortion`].

use crate::core::camera::{CameraError, PinholeCamera};
use crate::core::distortion::{Distortion, DistortionError, Undistorter};
use crate::core::frame::GrayImage;
use crate::msgs::sensor_msgs::CameraInfo;

/// The lens distortion a `CameraInfo` declares (`None`: a pinhole image already).
pub fn distortion_of(info: &CameraInfo) -> Result<Option<Distortion>, DistortionError> {
    Distortion::from_ros(&info.distortion_model, &info.d)
}

/// What an undistortion map depends on: model, `D` and `K` (bit patterns), image size.
type UndistortKey = (String, Vec<u64>, [u64; 9], u32, u32);

/// Undistortion of images of `width × height` from a camera described by `info`, kept until the
/// calibration or the image size changes.
#[derive(Debug, Clone, Default)]
pub struct UndistortCache {
    key: Option<UndistortKey>,
    undistorter: Option<Undistorter>,
}

impl UndistortCache {
    /// The pinhole image of `image` for `camera` (the intrinsics `info` gives at the image's
    /// size); `None` when `info` declares no distortion (the image is a pinhole image).
    pub fn apply(
        &mut self,
        info: &CameraInfo,
        camera: &PinholeCamera,
        image: &GrayImage,
    ) -> Result<Option<GrayImage>, DistortionError> {
        let key = (
            info.distortion_model.clone(),
            info.d.iter().map(|v| v.to_bits()).collect(),
            info.k.map(f64::to_bits),
            image.width,
            image.height,
        );
        if self.key.as_ref() != Some(&key) {
            self.undistorter = distortion_of(info)?.map(|d| Undistorter::new(camera, &d));
            self.key = Some(key);
        }
        Ok(self.undistorter.as_ref().and_then(|u| u.apply(image)))
    }
}

/// Intrinsics of a `CameraInfo`, scaled to an image of `image_width × image_height` (a camera
/// may publish calibration for its full sensor and images binned or resized).
pub fn pinhole_from_camera_info(
    info: &CameraInfo,
    image_width: u32,
    image_height: u32,
) -> Result<PinholeCamera, CameraError> {
    let (fx, cx, fy, cy) = (info.k[0], info.k[2], info.k[4], info.k[5]);
    let camera = PinholeCamera::new(fx, fy, cx, cy, info.width.max(1), info.height.max(1))?;
    if info.width == 0 || info.height == 0 || (info.width == image_width && info.height == image_height) {
        return PinholeCamera::new(fx, fy, cx, cy, image_width, image_height);
    }
    let sx = image_width as f64 / camera.width as f64;
    let sy = image_height as f64 / camera.height as f64;
    PinholeCamera::new(fx * sx, fy * sy, (cx + 0.5) * sx - 0.5, (cy + 0.5) * sy - 0.5, image_width, image_height)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info(fx: f64, width: u32, height: u32) -> CameraInfo {
        let mut k = [0.0; 9];
        k[0] = fx;
        k[2] = (width as f64 - 1.0) / 2.0;
        k[4] = fx;
        k[5] = (height as f64 - 1.0) / 2.0;
        k[8] = 1.0;
        CameraInfo { width, height, k, ..Default::default() }
    }

    #[test]
    fn same_size_and_scaled() {
        let cam = pinhole_from_camera_info(&info(700.0, 1280, 720), 1280, 720).unwrap();
        assert_eq!(cam.fx, 700.0);
        let half = pinhole_from_camera_info(&info(700.0, 1280, 720), 640, 360).unwrap();
        assert!((half.fx - 350.0).abs() < 1e-12);
        assert!((half.cx - 319.5).abs() < 1e-12);
    }

    #[test]
    fn bad_focal_is_an_error() {
        assert!(pinhole_from_camera_info(&info(0.0, 10, 10), 10, 10).is_err());
        assert!(pinhole_from_camera_info(&info(f64::NAN, 10, 10), 10, 10).is_err());
    }
}
