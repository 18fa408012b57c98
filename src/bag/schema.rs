//! `ros2msg` schema texts: the top-level `.msg` then, for every dependency, a line of 80 `=`,
//! `MSG: pkg/Type` and its `.msg` text (the layout rosbag2 writes). The definitions are the
//! repository's `msg/` files, compiled in.

/// The `.msg` definitions openvo speaks, as `pkg/Type` → text.
pub const DEFINITIONS: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", include_str!("../../msg/builtin_interfaces/Time.msg")),
    ("std_msgs/Header", include_str!("../../msg/std_msgs/Header.msg")),
    ("sensor_msgs/Image", include_str!("../../msg/sensor_msgs/Image.msg")),
    ("sensor_msgs/CompressedImage", include_str!("../../msg/sensor_msgs/CompressedImage.msg")),
    ("sensor_msgs/RegionOfInterest", include_str!("../../msg/sensor_msgs/RegionOfInterest.msg")),
    ("sensor_msgs/CameraInfo", include_str!("../../msg/sensor_msgs/CameraInfo.msg")),
    ("geometry_msgs/Point", include_str!("../../msg/geometry_msgs/Point.msg")),
    ("geometry_msgs/Vector3", include_str!("../../msg/geometry_msgs/Vector3.msg")),
    ("geometry_msgs/Quaternion", include_str!("../../msg/geometry_msgs/Quaternion.msg")),
    ("geometry_msgs/Pose", include_str!("../../msg/geometry_msgs/Pose.msg")),
    ("geometry_msgs/PoseWithCovariance", include_str!("../../msg/geometry_msgs/PoseWithCovariance.msg")),
    ("geometry_msgs/Twist", include_str!("../../msg/geometry_msgs/Twist.msg")),
    ("geometry_msgs/TwistWithCovariance", include_str!("../../msg/geometry_msgs/TwistWithCovariance.msg")),
    ("geometry_msgs/Transform", include_str!("../../msg/geometry_msgs/Transform.msg")),
    ("geometry_msgs/TransformStamped", include_str!("../../msg/geometry_msgs/TransformStamped.msg")),
    ("geometry_msgs/PoseStamped", include_str!("../../msg/geometry_msgs/PoseStamped.msg")),
    ("nav_msgs/Odometry", include_str!("../../msg/nav_msgs/Odometry.msg")),
    ("nav_msgs/Path", include_str!("../../msg/nav_msgs/Path.msg")),
    ("tf2_msgs/TFMessage", include_str!("../../msg/tf2_msgs/TFMessage.msg")),
    ("rosgraph_msgs/Clock", include_str!("../../msg/rosgraph_msgs/Clock.msg")),
    ("diagnostic_msgs/KeyValue", include_str!("../../msg/diagnostic_msgs/KeyValue.msg")),
    ("diagnostic_msgs/DiagnosticStatus", include_str!("../../msg/diagnostic_msgs/DiagnosticStatus.msg")),
    ("diagnostic_msgs/DiagnosticArray", include_str!("../../msg/diagnostic_msgs/DiagnosticArray.msg")),
];

fn definition(name: &str) -> Option<&'static str> {
    DEFINITIONS.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// The complex field types of a `.msg` text, in field order (`pkg/Type`, arrays stripped).
fn dependencies(text: &str) -> Vec<String> {
    text.lines()
        .map(|l| l.split('#').next().unwrap_or("").trim())
        .filter(|l| !l.is_empty() && !l.contains('='))
        .filter_map(|l| l.split_whitespace().next())
        .map(|t| t.split('[').next().unwrap_or(t).to_string())
        .filter(|t| t.contains('/'))
        .collect()
}

/// The full `ros2msg` schema of `pkg/Type` (or `pkg/msg/Type`), or `None` if unknown.
pub fn ros2msg_schema(type_name: &str) -> Option<String> {
    let name = type_name.replace("/msg/", "/");
    let top = definition(&name)?;
    let mut out = top.trim_end().to_string();
    out.push('\n');
    let mut seen = vec![name.clone()];
    let mut queue = dependencies(top);
    while let Some(dep) = (!queue.is_empty()).then(|| queue.remove(0)) {
        if seen.contains(&dep) {
            continue;
        }
        let text = definition(&dep)?;
        out.push_str(&"=".repeat(80));
        out.push('\n');
        out.push_str(&format!("MSG: {dep}\n"));
        out.push_str(text.trim_end());
        out.push('\n');
        queue.extend(dependencies(text));
        seen.push(dep);
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn odometry_schema_has_every_dependency_once() {
        let s = ros2msg_schema("nav_msgs/msg/Odometry").unwrap();
        assert!(s.starts_with("std_msgs/Header header\n"));
        for dep in [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/PoseWithCovariance",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/TwistWithCovariance",
            "geometry_msgs/Twist",
            "geometry_msgs/Vector3",
        ] {
            assert_eq!(s.matches(&format!("MSG: {dep}\n")).count(), 1, "{dep} in\n{s}");
        }
        assert!(ros2msg_schema("unknown_msgs/Thing").is_none());
    }
}
