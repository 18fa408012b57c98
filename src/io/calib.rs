//! Calibration files: KITTI `calib.txt` (`P0: 12 numbers`, first line used), bare rows of 12
//! numbers (a 3×4 projection matrix per line), or a ROS camera-calibration YAML (what
//! `camera_calibration` writes and camera drivers load as their CameraInfo).

use crate::core::camera::PinholeCamera;
use crate::core::distortion::Distortion;

/// A calibration file that cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CalibError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// No usable projection matrix.
    #[error("{path}: {why}")]
    Parse {
        /// The file.
        path: String,
        /// What is wrong.
        why: String,
    },
}

/// The intrinsics of the first projection matrix in a KITTI-style calibration text, for an
/// image of `width × height`.
pub fn parse_projection(path: &str, text: &str, width: u32, height: u32) -> Result<PinholeCamera, CalibError> {
    let bad = |why: String| CalibError::Parse { path: path.into(), why };
    let line = text
        .lines()
        .map(str::trim)
        .find(|l| !l.is_empty() && !l.starts_with('#'))
        .ok_or_else(|| bad("empty file".into()))?;
    let numbers = match line.split_once(':') {
        Some((_, rest)) => rest,
        None => line,
    };
    let p: Result<Vec<f64>, _> = numbers.split_whitespace().map(str::parse::<f64>).collect();
    let p = p.map_err(|e| bad(format!("not a number: {e}")))?;
    if p.len() != 12 {
        return Err(bad(format!("first matrix has {} numbers, a 3x4 projection needs 12", p.len())));
    }
    PinholeCamera::new(p[0], p[5], p[2], p[6], width, height).map_err(|e| bad(e.to_string()))
}

/// The intrinsics of a ROS camera-calibration YAML (`image_width`, `image_height`,
/// `camera_matrix.data`), scaled to an image of `width × height` when the sizes differ. The
/// distortion is read by [`parse_distortion_yaml`].
pub fn parse_camera_info_yaml(path: &str, text: &str, width: u32, height: u32) -> Result<PinholeCamera, CalibError> {
    let bad = |why: String| CalibError::Parse { path: path.into(), why };
    let doc: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| bad(e.to_string()))?;
    let k: Vec<f64> = doc["camera_matrix"]["data"]
        .as_sequence()
        .ok_or_else(|| bad("no camera_matrix.data".into()))?
        .iter()
        .map(|v| v.as_f64().ok_or_else(|| bad(format!("camera_matrix.data: {v:?} is not a number"))))
        .collect::<Result<_, _>>()?;
    if k.len() != 9 {
        return Err(bad(format!("camera_matrix.data has {} numbers, a 3x3 matrix needs 9", k.len())));
    }
    let size = |key: &str| doc[key].as_u64().filter(|v| *v > 0 && *v <= u32::MAX as u64).map(|v| v as f64);
    let (sx, sy) = match (size("image_width"), size("image_height")) {
        (Some(w), Some(h)) => (width as f64 / w, height as f64 / h),
        _ => (1.0, 1.0),
    };
    let (fx, cx, fy, cy) = (k[0] * sx, (k[2] + 0.5) * sx - 0.5, k[4] * sy, (k[5] + 0.5) * sy - 0.5);
    PinholeCamera::new(fx, fy, cx, cy, width, height).map_err(|e| bad(e.to_string()))
}

/// The lens distortion of a ROS camera-calibration YAML (`distortion_model`, plumb_bob when
/// absent, and `distortion_coefficients.data`): `None` when it declares none or only zeros.
pub fn parse_distortion_yaml(path: &str, text: &str) -> Result<Option<(String, Distortion)>, CalibError> {
    let bad = |why: String| CalibError::Parse { path: path.into(), why };
    let doc: serde_yaml::Value = serde_yaml::from_str(text).map_err(|e| bad(e.to_string()))?;
    let Some(data) = doc["distortion_coefficients"]["data"].as_sequence() else { return Ok(None) };
    let d: Vec<f64> = data
        .iter()
        .map(|v| v.as_f64().ok_or_else(|| bad(format!("distortion_coefficients.data: {v:?} is not a number"))))
        .collect::<Result<_, _>>()?;
    let model = doc["distortion_model"].as_str().unwrap_or("plumb_bob").to_string();
    let distortion = Distortion::from_ros(&model, &d).map_err(|e| bad(e.to_string()))?;
    Ok(distortion.map(|d| (model, d)))
}

/// Reads a calibration file's lens distortion (camera-calibration YAML only; a KITTI
/// calibration has none): the model's name and the distortion.
pub fn read_distortion(path: &str) -> Result<Option<(String, Distortion)>, CalibError> {
    let text = std::fs::read_to_string(path).map_err(|source| CalibError::Io { path: path.into(), source })?;
    if text.contains("camera_matrix") {
        return parse_distortion_yaml(path, &text);
    }
    Ok(None)
}

/// Reads a calibration file (a KITTI calibration, or a camera-calibration YAML by its
/// `camera_matrix` key).
pub fn read_projection(path: &str, width: u32, height: u32) -> Result<PinholeCamera, CalibError> {
    let text = std::fs::read_to_string(path).map_err(|source| CalibError::Io { path: path.into(), source })?;
    if text.contains("camera_matrix") {
        return parse_camera_info_yaml(path, &text, width, height);
    }
    parse_projection(path, &text, width, height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_and_bare_rows() {
        let kitti =
            "P0: 7.070912e+02 0.0 6.018873e+02 0.0 0.0 7.070912e+02 1.831104e+02 0.0 0.0 0.0 1.0 0.0\nP1: 1 2 3\n";
        let cam = parse_projection("calib.txt", kitti, 1226, 370).unwrap();
        assert!((cam.fx - 707.0912).abs() < 1e-9 && (cam.cy - 183.1104).abs() < 1e-9);
        let bare = "707 0 601 0 0 707 183 0 0 0 1 0\n";
        assert_eq!(parse_projection("rows", bare, 10, 10).unwrap().cx, 601.0);
        assert!(parse_projection("x", "P0: 1 2 3\n", 10, 10).is_err());
        assert!(parse_projection("x", "0 0 0 0 0 0 0 0 0 0 1 0\n", 10, 10).is_err());
    }

    #[test]
    fn camera_calibration_yaml_distortion() {
        let yaml = |model: &str, d: &str| {
            format!("camera_matrix:\n  data: [500, 0, 320, 0, 500, 240, 0, 0, 1]\n{model}distortion_coefficients:\n  data: [{d}]\n")
        };
        let (model, d) = parse_distortion_yaml("c.yaml", &yaml("", "-0.25, 0.07, 0, 0, 0")).unwrap().unwrap();
        assert_eq!(model, "plumb_bob");
        assert_eq!(d, Distortion::from_ros("plumb_bob", &[-0.25, 0.07, 0.0, 0.0, 0.0]).unwrap().unwrap());
        let fisheye = parse_distortion_yaml("c.yaml", &yaml("distortion_model: equidistant\n", "0.1, 0.01, 0, 0"));
        assert_eq!(fisheye.unwrap().unwrap().0, "equidistant");
        assert!(parse_distortion_yaml("c.yaml", &yaml("", "0, 0, 0, 0, 0")).unwrap().is_none());
        assert!(parse_distortion_yaml("c.yaml", "camera_matrix:\n  data: [1]\n").unwrap().is_none());
        let unknown = parse_distortion_yaml("c.yaml", &yaml("distortion_model: mei\n", "0.1")).unwrap_err();
        assert!(unknown.to_string().contains("mei"), "{unknown}");
        assert!(parse_distortion_yaml("c.yaml", &yaml("", "0.1, x")).is_err());
    }

    #[test]
    fn camera_calibration_yaml_scales_to_the_image() {
        let yaml = "image_width: 1280\nimage_height: 720\ncamera_name: front\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
                    data: [900.0, 0.0, 639.5, 0.0, 900.0, 359.5, 0.0, 0.0, 1.0]\ndistortion_model: plumb_bob\n\
                    distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n";
        let same = parse_camera_info_yaml("c.yaml", yaml, 1280, 720).unwrap();
        assert_eq!((same.fx, same.cx, same.cy), (900.0, 639.5, 359.5));
        let half = parse_camera_info_yaml("c.yaml", yaml, 640, 360).unwrap();
        assert!((half.fx - 450.0).abs() < 1e-9 && (half.cx - 319.5).abs() < 1e-9 && (half.cy - 179.5).abs() < 1e-9);
        assert!(parse_camera_info_yaml("c.yaml", "camera_matrix: {data: [1, 2]}", 10, 10).is_err());
    }
}
