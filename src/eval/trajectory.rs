//! Trajectory files: KITTI (3×4 row-major `world_from_camera` per line) and TUM
//! (`t x y z qx qy qz qw`).

use std::fmt::Write as _;

use nalgebra::{Matrix3, Quaternion, Rotation3, Translation3, UnitQuaternion};

use crate::core::geometry::Pose3;

/// File layouts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TrajectoryFormat {
    /// 12 numbers per line: the top three rows of a 4×4 pose, row-major.
    Kitti,
    /// `timestamp tx ty tz qx qy qz qw` per line; `#` starts a comment.
    Tum,
}

/// A sequence of poses, optionally with timestamps (seconds).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Trajectory {
    /// `world_from_body` of every frame.
    pub poses: Vec<Pose3>,
    /// Stamps in seconds, when the format carries them.
    pub stamps: Option<Vec<f64>>,
}

/// A trajectory file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// A line that is not a pose.
    #[error("{path}:{line}: {why}")]
    Parse {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        why: String,
    },
    /// No pose at all.
    #[error("{0}: no poses")]
    Empty(String),
}

/// Guesses the format from the first data line: 12 numbers → KITTI, 8 → TUM.
pub fn detect_format(text: &str) -> Option<TrajectoryFormat> {
    let line = text.lines().map(str::trim).find(|l| !l.is_empty() && !l.starts_with('#'))?;
    match line.split_whitespace().count() {
        12 => Some(TrajectoryFormat::Kitti),
        8 => Some(TrajectoryFormat::Tum),
        _ => None,
    }
}

/// Parses trajectory text; `path` only names the source in errors.
pub fn parse_trajectory(
    path: &str,
    text: &str,
    format: Option<TrajectoryFormat>,
) -> Result<Trajectory, TrajectoryError> {
    let parse_err = |line: usize, why: String| TrajectoryError::Parse { path: path.into(), line, why };
    let format = match format.or_else(|| detect_format(text)) {
        Some(f) => f,
        None => return Err(parse_err(1, "neither KITTI (12 numbers per line) nor TUM (8 numbers per line)".into())),
    };
    let mut traj = Trajectory { poses: Vec::new(), stamps: (format == TrajectoryFormat::Tum).then(Vec::new) };
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let numbers: Result<Vec<f64>, _> = line.split_whitespace().map(str::parse::<f64>).collect();
        let numbers = numbers.map_err(|e| parse_err(i + 1, format!("not a number: {e}")))?;
        if numbers.iter().any(|v| !v.is_finite()) {
            return Err(parse_err(i + 1, "non-finite value".into()));
        }
        let pose = match format {
            TrajectoryFormat::Kitti => {
                if numbers.len() != 12 {
                    return Err(parse_err(i + 1, format!("{} numbers, KITTI needs 12", numbers.len())));
                }
                let n = &numbers;
                let m = Matrix3::new(n[0], n[1], n[2], n[4], n[5], n[6], n[8], n[9], n[10]);
                let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
                Pose3::from_parts(Translation3::new(n[3], n[7], n[11]), rotation)
            }
            TrajectoryFormat::Tum => {
                if numbers.len() != 8 {
                    return Err(parse_err(i + 1, format!("{} numbers, TUM needs 8", numbers.len())));
                }
                let n = &numbers;
                let q = Quaternion::new(n[7], n[4], n[5], n[6]);
                if q.norm() < 1e-9 {
                    return Err(parse_err(i + 1, "zero quaternion".into()));
                }
                if let Some(stamps) = traj.stamps.as_mut() {
                    stamps.push(n[0]);
                }
                Pose3::from_parts(Translation3::new(n[1], n[2], n[3]), UnitQuaternion::from_quaternion(q))
            }
        };
        traj.poses.push(pose);
    }
    if traj.poses.is_empty() {
        return Err(TrajectoryError::Empty(path.into()));
    }
    Ok(traj)
}

/// Reads a trajectory file, detecting the format when `format` is `None`.
pub fn read_trajectory(path: &str, format: Option<TrajectoryFormat>) -> Result<Trajectory, TrajectoryError> {
    let text = std::fs::read_to_string(path).map_err(|source| TrajectoryError::Io { path: path.into(), source })?;
    parse_trajectory(path, &text, format)
}

/// KITTI text of a trajectory.
pub fn to_kitti(poses: &[Pose3]) -> String {
    let mut out = String::new();
    for p in poses {
        let m = p.to_homogeneous();
        let v: Vec<String> =
            (0..3).flat_map(|r| (0..4).map(move |c| (r, c))).map(|(r, c)| format!("{:.9e}", m[(r, c)])).collect();
        let _ = writeln!(out, "{}", v.join(" "));
    }
    out
}

/// TUM text of a trajectory with stamps in seconds.
pub fn to_tum(poses: &[Pose3], stamps: &[f64]) -> String {
    let mut out = String::new();
    for (p, t) in poses.iter().zip(stamps) {
        let v = p.translation.vector;
        let q = p.rotation.quaternion();
        let _ = writeln!(out, "{t:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9} {:.9}", v.x, v.y, v.z, q.i, q.j, q.k, q.w);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kitti_and_tum_round_trip() {
        let poses = vec![
            Pose3::identity(),
            Pose3::from_parts(Translation3::new(1.0, 2.0, 3.0), UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3)),
        ];
        let k = parse_trajectory("k", &to_kitti(&poses), None).unwrap();
        let t = parse_trajectory("t", &to_tum(&poses, &[0.0, 0.1]), None).unwrap();
        for (a, b) in poses.iter().zip(&k.poses).chain(poses.iter().zip(&t.poses)) {
            assert!((a.to_homogeneous() - b.to_homogeneous()).norm() < 1e-8);
        }
        assert_eq!(t.stamps, Some(vec![0.0, 0.1]));
    }

    #[test]
    fn bad_lines_name_the_line() {
        let e = parse_trajectory("f", "1 0 0 0 0 1 0 0 0 0 1 0\n1 2 3\n", None).unwrap_err();
        assert!(e.to_string().contains("f:2"), "{e}");
        assert!(parse_trajectory("f", "# only a comment\n", None).is_err());
        assert!(parse_trajectory("f", "0 0 0 0 0 0 0 0\n", Some(TrajectoryFormat::Tum)).is_err());
    }
}
