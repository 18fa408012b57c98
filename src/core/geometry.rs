//! Rigid transforms and the frame conventions of the project.
//!
//! Names say their frames: `odom_from_base` maps points in `base` to points in `odom`
//! (`p_in_odom = odom_from_base * p_in_base`). Body frames follow REP-103 (x forward, y left,
//! z up); camera optical frames look along z with x right and y down.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A rigid transform in 3D, `target_from_source`.
pub type Pose3 = Isometry3<f64>;

/// `base_from_optical` rotation for a camera looking along the base's x axis: optical z → base x,
/// optical x → base −y, optical y → base −z.
pub fn base_from_optical_rotation() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::new(
        0.0, 0.0, 1.0, //
        -1.0, 0.0, 0.0, //
        0.0, -1.0, 0.0,
    ))
}

/// Mounting of a camera on the vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraMount {
    /// Position of the camera centre in the base frame, metres (z is the height above the base
    /// origin, which for a car is usually the ground).
    pub translation: Vector3<f64>,
    /// Roll of the camera about its viewing direction, radians.
    pub roll: f64,
    /// Pitch, positive looking down, radians.
    pub pitch: f64,
    /// Yaw, positive to the left, radians.
    pub yaw: f64,
}

impl CameraMount {
    /// A forward-looking camera at `height` metres above the base origin.
    pub fn forward_at_height(height: f64) -> Self {
        CameraMount { translation: Vector3::new(0.0, 0.0, height), roll: 0.0, pitch: 0.0, yaw: 0.0 }
    }

    /// The mount of a camera whose optical frame is at `base_from_camera` (the inverse of
    /// [`CameraMount::base_from_camera`]).
    pub fn from_base_from_camera(base_from_camera: &Pose3) -> Self {
        let optical = UnitQuaternion::from_rotation_matrix(&base_from_optical_rotation());
        let housing = base_from_camera.rotation * optical.inverse();
        let (roll, pitch, yaw) = housing.euler_angles();
        CameraMount { translation: base_from_camera.translation.vector, roll, pitch, yaw }
    }

    /// `base_from_camera`, where `camera` is the optical frame.
    pub fn base_from_camera(&self) -> Pose3 {
        // Body-style rotation of the camera housing (x forward) then the optical axes.
        let housing = UnitQuaternion::from_euler_angles(self.roll, self.pitch, self.yaw);
        let optical = UnitQuaternion::from_rotation_matrix(&base_from_optical_rotation());
        Isometry3::from_parts(Translation3::from(self.translation), housing * optical)
    }
}

impl std::fmt::Display for CameraMount {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // `+ 0.0` turns -0.0 (a round trip through a rotation) into 0.
        let deg = |radians: f64| radians.to_degrees() + 0.0;
        write!(
            f,
            "height {:.3} m, pitch {:.2} deg, roll {:.2} deg, yaw {:.2} deg, x {:.3} m, y {:.3} m",
            self.translation.z + 0.0,
            deg(self.pitch),
            deg(self.roll),
            deg(self.yaw),
            self.translation.x + 0.0,
            self.translation.y + 0.0
        )
    }
}

/// Whether every number of a transform is finite.
pub fn is_finite(pose: &Pose3) -> bool {
    pose.translation.vector.iter().all(|v| v.is_finite()) && pose.rotation.coords.iter().all(|v| v.is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn optical_axis_points_forward_in_base() {
        let mount = CameraMount::forward_at_height(1.65);
        let base_from_camera = mount.base_from_camera();
        // A point 10 m ahead on the optical axis is 10 m ahead of the camera in base.
        let p = base_from_camera * Point3::new(0.0, 0.0, 10.0);
        assert!((p - Point3::new(10.0, 0.0, 1.65)).norm() < 1e-12);
        // Image right (optical +x) is base −y; image down (optical +y) is base −z.
        let right = base_from_camera.rotation * Vector3::x();
        let down = base_from_camera.rotation * Vector3::y();
        assert!((right + Vector3::y()).norm() < 1e-12);
        assert!((down + Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn positive_pitch_looks_down() {
        let mut mount = CameraMount::forward_at_height(1.5);
        mount.pitch = 0.1;
        let axis = mount.base_from_camera().rotation * Vector3::z();
        assert!(axis.z < 0.0, "optical axis {axis:?} should point below the horizon");
    }
}
