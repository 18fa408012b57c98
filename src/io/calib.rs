//! Calibration files: KITTI `calib.txt` (`P0: 12 numbers`, first line used) or bare rows of 12
//! numbers (a 3×4 projection matrix per line).

use crate::core::camera::PinholeCamera;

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

/// Reads a calibration file.
pub fn read_projection(path: &str, width: u32, height: u32) -> Result<PinholeCamera, CalibError> {
    let text = std::fs::read_to_string(path).map_err(|source| CalibError::Io { path: path.into(), source })?;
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
}
