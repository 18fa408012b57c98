//! Core outputs → `nav_msgs/Odometry`, `PoseStamped`, `TransformStamped`.

use nalgebra::Matrix6;

use crate::core::geometry::Pose3;
use crate::core::pipeline::PoseOutput;
use crate::msgs::geometry_msgs::{
    Point, Pose, PoseStamped, PoseWithCovariance, Quaternion, Transform, TransformStamped, Twist, TwistWithCovariance,
    Vector3,
};
use crate::msgs::nav_msgs::Odometry;
use crate::msgs::{Header, Time};

/// Frame names used on the outputs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OutputFrames {
    /// Fixed odometry frame (`odom`).
    pub odom: String,
    /// Vehicle body frame (`base_link`).
    pub base: String,
}

/// A 6×6 matrix as the row-major array ROS uses.
pub fn covariance_array(m: &Matrix6<f64>) -> [f64; 36] {
    let mut out = [0.0; 36];
    for r in 0..6 {
        for c in 0..6 {
            out[r * 6 + c] = m[(r, c)];
        }
    }
    out
}

/// A transform as a `geometry_msgs/Pose`.
pub fn pose_msg(pose: &Pose3) -> Pose {
    let t = pose.translation.vector;
    let q = pose.rotation.quaternion();
    Pose { position: Point { x: t.x, y: t.y, z: t.z }, orientation: Quaternion { x: q.i, y: q.j, z: q.k, w: q.w } }
}

/// A transform as a `geometry_msgs/Transform`.
pub fn transform_msg(pose: &Pose3) -> Transform {
    let p = pose_msg(pose);
    Transform { translation: Vector3 { x: p.position.x, y: p.position.y, z: p.position.z }, rotation: p.orientation }
}

fn vector(v: &nalgebra::Vector3<f64>) -> Vector3 {
    Vector3 { x: v.x, y: v.y, z: v.z }
}

/// The `Odometry` of one pipeline output, stamped with the input frame's stamp.
pub fn odometry_msg(output: &PoseOutput, frames: &OutputFrames) -> Odometry {
    Odometry {
        header: Header { stamp: Time::from_nanos(output.stamp_ns), frame_id: frames.odom.clone() },
        child_frame_id: frames.base.clone(),
        pose: PoseWithCovariance {
            pose: pose_msg(&output.odom_from_base),
            covariance: covariance_array(&output.pose_covariance),
        },
        twist: TwistWithCovariance {
            twist: Twist { linear: vector(&output.twist.linear), angular: vector(&output.twist.angular) },
            covariance: covariance_array(&output.twist.covariance),
        },
    }
}

/// The `PoseStamped` of one output, for a `Path`.
pub fn pose_stamped_msg(output: &PoseOutput, frames: &OutputFrames) -> PoseStamped {
    PoseStamped {
        header: Header { stamp: Time::from_nanos(output.stamp_ns), frame_id: frames.odom.clone() },
        pose: pose_msg(&output.odom_from_base),
    }
}

/// The `odom → base` transform of one output; with `invert`, `base → odom` (for a robot whose
/// TF tree already has a parent of `base`).
pub fn odom_transform_msg(output: &PoseOutput, frames: &OutputFrames, invert: bool) -> TransformStamped {
    let stamp = Time::from_nanos(output.stamp_ns);
    if invert {
        TransformStamped {
            header: Header { stamp, frame_id: frames.base.clone() },
            child_frame_id: frames.odom.clone(),
            transform: transform_msg(&output.odom_from_base.inverse()),
        }
    } else {
        TransformStamped {
            header: Header { stamp, frame_id: frames.odom.clone() },
            child_frame_id: frames.base.clone(),
            transform: transform_msg(&output.odom_from_base),
        }
    }
}

/// Whether every number of an odometry message is finite.
pub fn odometry_is_finite(odom: &Odometry) -> bool {
    let p = &odom.pose.pose;
    let t = &odom.twist.twist;
    [p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w]
        .iter()
        .chain([t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z].iter())
        .chain(odom.pose.covariance.iter())
        .chain(odom.twist.covariance.iter())
        .all(|v| v.is_finite())
}
