//! `sensor_msgs/CameraInfo` → [`PinholeCamera`].

use crate::core::camera::{CameraError, PinholeCamera};
use crate::msgs::sensor_msgs::CameraInfo;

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
