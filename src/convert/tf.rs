//! `tf2_msgs/TFMessage` into the core's [`TransformTree`].

use nalgebra::{Quaternion, Translation3, UnitQuaternion};

use crate::core::geometry::Pose3;
use crate::core::transform_tree::{TransformError, TransformTree};
use crate::msgs::geometry_msgs::Transform;
use crate::msgs::tf2_msgs::TFMessage;

/// The pose of a `geometry_msgs/Transform`; its quaternion is normalised (tf2 accepts slightly
/// unnormalised ones) unless it is zero or not finite.
pub fn pose_from_transform(t: &Transform) -> Result<Pose3, String> {
    let q = Quaternion::new(t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z);
    let v = [t.translation.x, t.translation.y, t.translation.z];
    if !(q.coords.iter().all(|c| c.is_finite()) && v.iter().all(|c| c.is_finite())) {
        return Err("not finite".into());
    }
    let norm = q.norm();
    if !(0.5..=1.5).contains(&norm) {
        return Err(format!("quaternion of norm {norm:.3}"));
    }
    Ok(Pose3::from_parts(Translation3::new(v[0], v[1], v[2]), UnitQuaternion::from_quaternion(q)))
}

/// Adds every transform of `msg` to `tree`; returns the ones refused, with why.
pub fn add_tf_message(tree: &mut TransformTree, msg: &TFMessage) -> Vec<TransformError> {
    let mut refused = Vec::new();
    for t in &msg.transforms {
        let (parent, child) = (&t.header.frame_id, &t.child_frame_id);
        let result = pose_from_transform(&t.transform)
            .map_err(|why| TransformError::Refused { parent: parent.clone(), child: child.clone(), why })
            .and_then(|pose| tree.insert(parent, child, pose));
        if let Err(e) = result {
            refused.push(e);
        }
    }
    refused
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::convert::outputs::transform_msg;
    use crate::core::geometry::CameraMount;
    use crate::msgs::geometry_msgs::TransformStamped;
    use crate::msgs::Header;

    fn stamped(parent: &str, child: &str, transform: Transform) -> TransformStamped {
        TransformStamped {
            header: Header { frame_id: parent.into(), ..Default::default() },
            child_frame_id: child.into(),
            transform,
        }
    }

    #[test]
    fn messages_fill_the_tree_and_bad_transforms_are_named() {
        let mount = CameraMount::forward_at_height(1.3).base_from_camera();
        let mut unnormalised = transform_msg(&Pose3::identity());
        unnormalised.rotation.w = 1.02;
        let mut zero = transform_msg(&Pose3::identity());
        zero.rotation.w = 0.0;
        let mut nan = transform_msg(&Pose3::identity());
        nan.translation.y = f64::NAN;
        let msg = TFMessage {
            transforms: vec![
                stamped("base_link", "camera_optical_frame", transform_msg(&mount)),
                stamped("base_link", "imu", unnormalised),
                stamped("base_link", "bad_rotation", zero),
                stamped("base_link", "bad_position", nan),
            ],
        };
        let mut tree = TransformTree::new();
        let refused = add_tf_message(&mut tree, &msg);
        assert_eq!(refused.len(), 2, "{refused:?}");
        assert!(refused[0].to_string().contains("bad_rotation") && refused[0].to_string().contains("norm 0.000"));
        assert!(refused[1].to_string().contains("not finite"));
        let found = tree.lookup("base_link", "camera_optical_frame").unwrap();
        assert!((found.translation.vector.z - 1.3).abs() < 1e-12);
        assert!(found.rotation.angle_to(&mount.rotation) < 1e-9);
        assert!(tree.lookup("base_link", "imu").unwrap().rotation.angle() < 1e-9);
    }
}
