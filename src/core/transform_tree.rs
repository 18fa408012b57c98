//! A tree of named frames (what `/tf` and `/tf_static` describe), for looking up where the camera
//! sits on the vehicle: every frame has at most one parent, and a lookup composes the transforms
//! through the frames' closest common ancestor.

use std::collections::HashMap;

use nalgebra::Vector3;

use super::geometry::{base_from_optical_rotation, is_finite, CameraMount, Pose3};

/// Frames kept at most (a robot's tree has tens; this bounds what a flood of names can cost).
pub const MAX_FRAMES: usize = 10_000;

/// Why a transform could not be looked up or added.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TransformError {
    /// No transform at all was received so far.
    #[error("no transform received yet")]
    NoTransforms,
    /// A frame of the lookup is in no transform received so far.
    #[error("frame '{0}' is unknown")]
    UnknownFrame(String),
    /// Both frames are known but no chain of transforms joins them.
    #[error("frames '{0}' and '{1}' are not connected")]
    NotConnected(String, String),
    /// A transform was refused.
    #[error("transform {parent} -> {child} refused: {why}")]
    Refused {
        /// Parent frame.
        parent: String,
        /// Child frame.
        child: String,
        /// Why.
        why: String,
    },
}

/// The latest `parent_from_child` transform of every child frame.
#[derive(Debug, Clone, Default)]
pub struct TransformTree {
    parent_of: HashMap<String, (String, Pose3)>,
}

impl TransformTree {
    /// An empty tree.
    pub fn new() -> Self {
        Self::default()
    }

    /// Frames with a parent.
    pub fn len(&self) -> usize {
        self.parent_of.len()
    }

    /// Whether no transform was added.
    pub fn is_empty(&self) -> bool {
        self.parent_of.is_empty()
    }

    /// Adds (or replaces) the transform `parent_from_child`. Refused: empty or equal names, a
    /// non-finite transform, one that would close a loop, one frame too many.
    pub fn insert(&mut self, parent: &str, child: &str, parent_from_child: Pose3) -> Result<(), TransformError> {
        let parent = parent.trim_start_matches('/');
        let child = child.trim_start_matches('/');
        let refuse =
            |why: &str| TransformError::Refused { parent: parent.into(), child: child.into(), why: why.into() };
        if parent.is_empty() || child.is_empty() {
            return Err(refuse("empty frame name"));
        }
        if parent == child {
            return Err(refuse("a frame cannot be its own parent"));
        }
        if !is_finite(&parent_from_child) {
            return Err(refuse("not finite"));
        }
        if self.ancestors(parent).iter().any(|(frame, _)| frame == child) {
            return Err(refuse("it would close a loop"));
        }
        if !self.parent_of.contains_key(child) && self.parent_of.len() >= MAX_FRAMES {
            return Err(refuse("too many frames"));
        }
        self.parent_of.insert(child.to_string(), (parent.to_string(), parent_from_child));
        Ok(())
    }

    /// `frame` and its ancestors up to the root, each with `ancestor_from_frame`.
    fn ancestors(&self, frame: &str) -> Vec<(String, Pose3)> {
        let mut chain = vec![(frame.to_string(), Pose3::identity())];
        let mut current = frame.to_string();
        let mut accumulated = Pose3::identity();
        while let Some((parent, parent_from_current)) = self.parent_of.get(&current) {
            accumulated = parent_from_current * accumulated;
            chain.push((parent.clone(), accumulated));
            current = parent.clone();
            if chain.len() > self.parent_of.len() + 1 {
                break; // cannot happen (insert refuses loops); a guard all the same
            }
        }
        chain
    }

    fn is_known(&self, frame: &str) -> bool {
        self.parent_of.contains_key(frame) || self.parent_of.values().any(|(p, _)| p == frame)
    }

    /// `target_from_source`: maps points in `source` to points in `target`.
    pub fn lookup(&self, target: &str, source: &str) -> Result<Pose3, TransformError> {
        let target = target.trim_start_matches('/');
        let source = source.trim_start_matches('/');
        if self.is_empty() {
            return Err(TransformError::NoTransforms);
        }
        for frame in [target, source] {
            if !self.is_known(frame) {
                return Err(TransformError::UnknownFrame(frame.into()));
            }
        }
        let from_target = self.ancestors(target);
        let from_source = self.ancestors(source);
        for (ancestor, ancestor_from_source) in &from_source {
            if let Some((_, ancestor_from_target)) = from_target.iter().find(|(a, _)| a == ancestor) {
                return Ok(ancestor_from_target.inverse() * ancestor_from_source);
            }
        }
        Err(TransformError::NotConnected(target.into(), source.into()))
    }
}

/// A camera mount found in a transform tree.
#[derive(Debug, Clone, PartialEq)]
pub struct MountFromTree {
    /// `base_from_camera`, the camera being its optical frame (z forward, x right, y down).
    pub base_from_camera: Pose3,
    /// Whether the camera's frame had body axes (x forward, z up) rather than optical ones, and
    /// the optical frame was derived from it.
    pub converted_from_body_axes: bool,
}

impl MountFromTree {
    /// Looks up `base → camera` in `tree`. Image frames are optical frames by ROS convention
    /// (REP-103); a frame whose z axis points up (a camera *link*, x forward) cannot be one, so
    /// its optical axes are derived from it instead.
    pub fn lookup(tree: &TransformTree, base: &str, camera: &str) -> Result<Self, TransformError> {
        let base_from_frame = tree.lookup(base, camera)?;
        let frame_z_in_base = base_from_frame.rotation * Vector3::z();
        if frame_z_in_base.z > 0.8 {
            let optical = nalgebra::UnitQuaternion::from_rotation_matrix(&base_from_optical_rotation());
            let base_from_camera = Pose3::from_parts(base_from_frame.translation, base_from_frame.rotation * optical);
            return Ok(MountFromTree { base_from_camera, converted_from_body_axes: true });
        }
        Ok(MountFromTree { base_from_camera: base_from_frame, converted_from_body_axes: false })
    }

    /// The mount as height, roll, pitch and yaw.
    pub fn mount(&self) -> CameraMount {
        CameraMount::from_base_from_camera(&self.base_from_camera)
    }

    /// The mount, and how the camera frame was read when it had body axes: the description the
    /// node's diagnostics and the runner give.
    pub fn describe(&self) -> String {
        let axes = if self.converted_from_body_axes {
            " (its z axis points up: taken as a camera link, x forward, and turned to optical axes)"
        } else {
            ""
        };
        format!("{}{axes}", self.mount())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Translation3, UnitQuaternion};

    fn pose(x: f64, y: f64, z: f64, roll: f64, pitch: f64, yaw: f64) -> Pose3 {
        Pose3::from_parts(Translation3::new(x, y, z), UnitQuaternion::from_euler_angles(roll, pitch, yaw))
    }

    fn close(a: &Pose3, b: &Pose3) -> bool {
        (a.translation.vector - b.translation.vector).norm() < 1e-9 && a.rotation.angle_to(&b.rotation) < 1e-9
    }

    #[test]
    fn lookups_compose_through_the_common_ancestor() {
        let mut tree = TransformTree::new();
        let base_from_link = pose(1.2, 0.1, 1.4, 0.0, 0.05, 0.0);
        let link_from_optical = CameraMount::forward_at_height(0.0).base_from_camera();
        let base_from_imu = pose(0.0, 0.0, 0.3, 0.0, 0.0, 0.2);
        tree.insert("base_link", "camera_link", base_from_link).unwrap();
        tree.insert("camera_link", "camera_optical", link_from_optical).unwrap();
        tree.insert("/base_link", "imu", base_from_imu).unwrap();

        let base_from_optical = tree.lookup("base_link", "camera_optical").unwrap();
        assert!(close(&base_from_optical, &(base_from_link * link_from_optical)));
        let optical_from_base = tree.lookup("camera_optical", "base_link").unwrap();
        assert!(close(&optical_from_base, &base_from_optical.inverse()));
        // Siblings: through base_link.
        let imu_from_optical = tree.lookup("imu", "camera_optical").unwrap();
        assert!(close(&imu_from_optical, &(base_from_imu.inverse() * base_from_optical)));
        assert!(close(&tree.lookup("imu", "imu").unwrap(), &Pose3::identity()));
        // A point 10 m ahead of the camera is ahead of and below nothing odd: x grows.
        let p = base_from_optical * Point3::new(0.0, 0.0, 10.0);
        assert!(p.x > 10.0 && p.z < 1.4, "{p:?}");
    }

    #[test]
    fn unknown_unconnected_and_bad_transforms_are_errors() {
        let mut tree = TransformTree::new();
        tree.insert("base_link", "camera", Pose3::identity()).unwrap();
        tree.insert("map", "other", Pose3::identity()).unwrap();
        assert_eq!(tree.lookup("base_link", "lidar"), Err(TransformError::UnknownFrame("lidar".into())));
        assert_eq!(
            tree.lookup("base_link", "other"),
            Err(TransformError::NotConnected("base_link".into(), "other".into()))
        );
        assert!(tree.insert("camera", "base_link", Pose3::identity()).is_err(), "a loop");
        assert!(tree.insert("a", "a", Pose3::identity()).is_err());
        assert!(tree.insert("", "a", Pose3::identity()).is_err());
        let mut nan = Pose3::identity();
        nan.translation.vector.x = f64::NAN;
        assert!(tree.insert("base_link", "bad", nan).is_err());
        assert_eq!(tree.len(), 2);
        // A newer transform replaces the old one.
        tree.insert("base_link", "camera", pose(0.0, 0.0, 2.0, 0.0, 0.0, 0.0)).unwrap();
        assert_eq!(tree.lookup("base_link", "camera").unwrap().translation.vector.z, 2.0);
    }

    #[test]
    fn a_camera_link_with_body_axes_gives_its_optical_frame() {
        let mount = CameraMount { translation: Vector3::new(0.5, 0.0, 1.3), roll: 0.0, pitch: 0.06, yaw: 0.0 };
        let mut tree = TransformTree::new();
        // The optical frame itself.
        tree.insert("base_link", "cam_optical", mount.base_from_camera()).unwrap();
        // Only the housing (x forward, z up), as a URDF's camera link.
        let housing = pose(0.5, 0.0, 1.3, 0.0, 0.06, 0.0);
        tree.insert("base_link", "cam_link", housing).unwrap();

        let optical = MountFromTree::lookup(&tree, "base_link", "cam_optical").unwrap();
        let link = MountFromTree::lookup(&tree, "base_link", "cam_link").unwrap();
        assert!(!optical.converted_from_body_axes);
        assert!(link.converted_from_body_axes);
        assert!(close(&optical.base_from_camera, &link.base_from_camera));
        let m = link.mount();
        assert!((m.pitch - 0.06).abs() < 1e-9 && m.roll.abs() < 1e-9 && m.yaw.abs() < 1e-9, "{m:?}");
        assert!((m.translation - mount.translation).norm() < 1e-9);
    }
}
