//! The node's parameters: names, types, defaults, ranges, and the typed view the node reads.

use std::collections::BTreeMap;

use super::ParamError;

/// A parameter value, as in a ROS parameter file.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamValue {
    /// `true` / `false`.
    Bool(bool),
    /// A 64-bit integer.
    Integer(i64),
    /// A double.
    Double(f64),
    /// A string.
    String(String),
}

impl ParamValue {
    fn type_name(&self) -> &'static str {
        match self {
            ParamValue::Bool(_) => "a bool",
            ParamValue::Integer(_) => "an integer",
            ParamValue::Double(_) => "a double",
            ParamValue::String(_) => "a string",
        }
    }

    /// Converts `got` to the type of `self`, accepting an integer where a double is expected
    /// (as rclcpp does not, but every YAML author expects).
    fn coerce(&self, got: ParamValue) -> Option<ParamValue> {
        match (self, got) {
            (ParamValue::Bool(_), v @ ParamValue::Bool(_)) => Some(v),
            (ParamValue::Integer(_), v @ ParamValue::Integer(_)) => Some(v),
            (ParamValue::Double(_), v @ ParamValue::Double(_)) => Some(v),
            (ParamValue::Double(_), ParamValue::Integer(i)) => Some(ParamValue::Double(i as f64)),
            (ParamValue::String(_), v @ ParamValue::String(_)) => Some(v),
            _ => None,
        }
    }
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::Bool(b) => write!(f, "{b}"),
            ParamValue::Integer(i) => write!(f, "{i}"),
            ParamValue::Double(d) => write!(f, "{d}"),
            ParamValue::String(s) => write!(f, "'{s}'"),
        }
    }
}

/// One declared parameter.
pub struct ParamSpec {
    /// Dotted name (`camera.height`).
    pub name: &'static str,
    /// Default value (its variant is the parameter's type).
    pub default: fn() -> ParamValue,
    /// What it does, for `openvo node --help-params` and the README.
    pub description: &'static str,
    /// Whether a change at run time takes effect without a restart.
    pub dynamic: bool,
    /// Range check.
    pub check: fn(&ParamValue) -> Result<(), String>,
}

fn any(_: &ParamValue) -> Result<(), String> {
    Ok(())
}
fn positive(v: &ParamValue) -> Result<(), String> {
    match v {
        ParamValue::Double(d) if d.is_finite() && *d > 0.0 => Ok(()),
        ParamValue::Integer(i) if *i > 0 => Ok(()),
        _ => Err("must be finite and > 0".into()),
    }
}
fn finite(v: &ParamValue) -> Result<(), String> {
    match v {
        ParamValue::Double(d) if d.is_finite() => Ok(()),
        _ => Err("must be finite".into()),
    }
}
fn fov(v: &ParamValue) -> Result<(), String> {
    match v {
        ParamValue::Double(d) if *d == 0.0 || (*d > 0.0 && *d < 180.0) => Ok(()),
        _ => Err("must be 0 (unknown) or in (0, 180) degrees".into()),
    }
}
fn non_negative(v: &ParamValue) -> Result<(), String> {
    match v {
        ParamValue::Double(d) if d.is_finite() && *d >= 0.0 => Ok(()),
        ParamValue::Integer(i) if *i >= 0 => Ok(()),
        _ => Err("must be finite and >= 0 (0 = unknown)".into()),
    }
}
fn frame_name(v: &ParamValue) -> Result<(), String> {
    match v {
        ParamValue::String(s) if !s.is_empty() && !s.contains(char::is_whitespace) => Ok(()),
        _ => Err("must be a non-empty frame name without spaces".into()),
    }
}
fn estimator_choice(v: &ParamValue) -> Result<(), String> {
    match v {
        ParamValue::String(s) if s == "window" || s == "geometric" || s == "network-only" => Ok(()),
        _ => Err("must be 'window', 'geometric' or 'network-only'".into()),
    }
}
fn platform_choice(v: &ParamValue) -> Result<(), String> {
    match v {
        ParamValue::String(s) if s.parse::<crate::core::platform::Platform>().is_ok() => Ok(()),
        _ => Err("must be 'car', 'robot' or 'handheld'".into()),
    }
}
fn mount_choice(v: &ParamValue) -> Result<(), String> {
    match v {
        ParamValue::String(s) if s == "parameters" || s == "tf" => Ok(()),
        _ => Err("must be 'parameters' or 'tf'".into()),
    }
}
fn qos_choice(v: &ParamValue) -> Result<(), String> {
    match v {
        ParamValue::String(s) if s == "sensor_data" || s == "reliable" => Ok(()),
        _ => Err("must be 'sensor_data' or 'reliable'".into()),
    }
}

macro_rules! spec {
    ($name:literal, $default:expr, $dynamic:literal, $check:expr, $desc:literal) => {
        ParamSpec { name: $name, default: || $default, description: $desc, dynamic: $dynamic, check: $check }
    };
}

/// Every parameter of the node.
pub const PARAMS: &[ParamSpec] = &[
    spec!("odom_frame", ParamValue::String("odom".into()), false, frame_name, "Fixed frame of the odometry (header.frame_id of odom and path)."),
    spec!("base_frame", ParamValue::String("base_link".into()), false, frame_name, "Body frame of the vehicle (child_frame_id of odom)."),
    spec!("camera_frame", ParamValue::String("camera_optical_frame".into()), false, frame_name, "Optical frame of the camera, child of base_frame in the static transform."),
    spec!("publish_tf", ParamValue::Bool(true), true, any, "Publish odom -> base on /tf."),
    spec!("invert_tf", ParamValue::Bool(false), true, any, "Publish base -> odom instead (when base already has a parent)."),
    spec!("publish_camera_tf", ParamValue::Bool(true), false, any, "Publish base -> camera on /tf_static from the camera.* mount (never with camera.mount_source 'tf': the robot publishes it)."),
    spec!("input_qos", ParamValue::String("sensor_data".into()), false, qos_choice, "QoS of the image subscriptions: 'sensor_data' (best effort, keep last 5) or 'reliable' (keep last 100; for bags)."),
    spec!("estimator", ParamValue::String("window".into()), false, estimator_choice, "Motion estimator: 'window' (the keyframe window over flow tracks, the ground plane at the camera height giving the scale, with the network's step of every pair as a factor gated by its consistency), 'geometric' (the same window without the network) or 'network-only' (the network's own steps alone, 0.2 s apart: an ablation); see BENCHMARKS.md for their accuracy side by side."),
    spec!("weights", ParamValue::String(String::new()), false, any, "Network weights (burnpack, its .json configuration beside it); empty: the weights shipped in the binary."),
    spec!("depth_model", ParamValue::String(String::new()), false, any, "An ONNX monocular metric-depth model (1 input [1, 1|3, H, W] grey in [0, 1], 1 output: depth in metres) as the network's depth prior instead of the road plane (window, network-only); needs openvo built with the `onnx` feature and ORT_DYLIB_PATH. Empty: the road plane."),
    spec!("use_depth", ParamValue::Bool(false), false, any, "Subscribe the 'depth' topic (16UC1 mm or 32FC1 m, registered to the image)."),
    spec!("keyframe_interval_s", ParamValue::Double(-1.0), true, finite, "Time between keyframes, seconds: each frame is measured from the last keyframe, and a frame this long after it becomes the next one (at most max_gap_s / 2). Negative: the estimator's own (window and geometric 0: every frame; network-only 0.2 s)."),
    spec!("max_gap_s", ParamValue::Double(1.0), true, positive, "A stamp gap longer than this is not bridged: pose held, covariance inflated, diagnostics WARN."),
    spec!("backward_reset_s", ParamValue::Double(1.0), true, positive, "A stamp jumping back by more than this restarts the trajectory (bag loop, clock reset)."),
    spec!("path_max_length", ParamValue::Integer(10_000), true, positive, "Most poses kept in the published path (oldest dropped first)."),
    spec!("diagnostics_period_s", ParamValue::Double(1.0), false, positive, "Period of /diagnostics."),
    spec!("camera.mount_source", ParamValue::String("parameters".into()), false, mount_choice, "Where the camera mount (height, pitch, roll, yaw, offsets) comes from: 'parameters' (camera.*) or 'tf' (the transform base_frame -> the images' frame_id, or camera_frame when they carry none, from /tf_static and /tf, e.g. a robot_state_publisher; base_frame's origin must be on the ground, as base_footprint is; the camera.* values are used until it arrives)."),
    spec!("camera.height", ParamValue::Double(1.65), false, positive, "Height of the camera above the base origin (the ground for a car), metres; the metric-scale prior."),
    spec!("platform", ParamValue::String("car".into()), true, platform_choice, "What carries the camera: 'car' (up to 70 m/s), 'robot' (3 m/s) or 'handheld' (5 m/s). A step faster than that is limited to it, the length measured added to its sigma, and diagnostics say so (implausible_steps, a WARN)."),
    spec!("camera.height_sigma", ParamValue::Double(0.05), true, non_negative, "Standard deviation of camera.height, metres: with the focal length's (calibrated, configured, estimated or the default FoV's wide one), the uncertainty of the metric scale that the published pose covariance carries."),
    spec!("camera.x", ParamValue::Double(0.0), false, finite, "Forward offset of the camera from the base origin, metres."),
    spec!("camera.y", ParamValue::Double(0.0), false, finite, "Left offset of the camera from the base origin, metres."),
    spec!("camera.roll_deg", ParamValue::Double(0.0), false, finite, "Camera roll about its viewing direction, degrees."),
    spec!("camera.pitch_deg", ParamValue::Double(0.0), false, finite, "Camera pitch, positive looking down, degrees."),
    spec!("camera.yaw_deg", ParamValue::Double(0.0), false, finite, "Camera yaw, positive to the left, degrees: the prior of the platform's forward direction in the camera, which the window solves from the steps of a wheeled platform (the yaw it finds turns the base's motion and the published base -> camera); between ±50 and ±130 (looking sideways) the window goes without the network's steps."),
    spec!("camera.hfov_deg", ParamValue::Double(0.0), false, fov, "Horizontal field of view when no CameraInfo arrives, degrees (0: estimate)."),
    spec!("camera.fx", ParamValue::Double(0.0), false, non_negative, "Focal length in pixels when no CameraInfo arrives (0: use hfov_deg or estimate)."),
    spec!("camera.self_calibration_frames", ParamValue::Integer(150), false, non_negative, "With no CameraInfo, fx or hfov_deg: estimate the focal length over up to this many first frames (the road while the car turns), then on the later frames that turn, and use it once reliable; until then, and if it never is, the default 80 deg FoV (0: never estimate)."),
    spec!("use_sim_time", ParamValue::Bool(false), false, any, "Follow rosgraph_msgs/Clock on /clock for the node's own clock (diagnostics stamps)."),
];

/// Looks a parameter up by name.
pub fn spec(name: &str) -> Option<&'static ParamSpec> {
    PARAMS.iter().find(|p| p.name == name)
}

/// Checks that `value` is a valid value of parameter `name`, returning it in the declared type.
pub fn validate(name: &str, value: ParamValue, source_of: &str) -> Result<ParamValue, ParamError> {
    let spec = spec(name).ok_or_else(|| ParamError::Unknown {
        name: name.into(),
        source_of: source_of.into(),
        known: PARAMS.iter().map(|p| p.name).collect::<Vec<_>>().join(", "),
    })?;
    let default = (spec.default)();
    let got = value.to_string();
    let value = default.coerce(value).ok_or_else(|| ParamError::WrongType {
        name: name.into(),
        source_of: source_of.into(),
        expected: default.type_name(),
        got,
    })?;
    (spec.check)(&value).map_err(|why| ParamError::OutOfRange { name: name.into(), value: value.to_string(), why })?;
    Ok(value)
}

/// The node's parameter values: defaults overridden by files and `-p`.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeParams {
    values: BTreeMap<&'static str, ParamValue>,
}

impl Default for NodeParams {
    fn default() -> Self {
        NodeParams { values: PARAMS.iter().map(|p| (p.name, (p.default)())).collect() }
    }
}

impl NodeParams {
    /// Sets one parameter after checking name, type and range.
    pub fn set(&mut self, name: &str, value: ParamValue, source_of: &str) -> Result<(), ParamError> {
        let value = validate(name, value, source_of)?;
        if let Some(spec) = spec(name) {
            self.values.insert(spec.name, value);
        }
        Ok(())
    }

    /// All values, by name.
    pub fn iter(&self) -> impl Iterator<Item = (&'static str, &ParamValue)> {
        self.values.iter().map(|(k, v)| (*k, v))
    }

    /// The value of a parameter.
    pub fn get(&self, name: &str) -> Option<&ParamValue> {
        self.values.get(name)
    }

    /// A bool parameter (false if the name is not a bool parameter).
    pub fn bool(&self, name: &str) -> bool {
        matches!(self.values.get(name), Some(ParamValue::Bool(true)))
    }

    /// A double parameter (NaN if the name is not a double parameter).
    pub fn double(&self, name: &str) -> f64 {
        match self.values.get(name) {
            Some(ParamValue::Double(d)) => *d,
            _ => f64::NAN,
        }
    }

    /// An integer parameter (0 if the name is not an integer parameter).
    pub fn integer(&self, name: &str) -> i64 {
        match self.values.get(name) {
            Some(ParamValue::Integer(i)) => *i,
            _ => 0,
        }
    }

    /// A string parameter (empty if the name is not a string parameter).
    pub fn string(&self, name: &str) -> String {
        match self.values.get(name) {
            Some(ParamValue::String(s)) => s.clone(),
            _ => String::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_pass_their_own_checks() {
        for p in PARAMS {
            assert!(validate(p.name, (p.default)(), "default").is_ok(), "{}", p.name);
        }
    }

    #[test]
    fn unknown_wrong_type_and_range_are_errors() {
        let mut params = NodeParams::default();
        assert!(matches!(params.set("no_such", ParamValue::Bool(true), "-p"), Err(ParamError::Unknown { .. })));
        assert!(matches!(params.set("publish_tf", ParamValue::Integer(1), "-p"), Err(ParamError::WrongType { .. })));
        assert!(matches!(
            params.set("camera.height", ParamValue::Double(-1.0), "-p"),
            Err(ParamError::OutOfRange { .. })
        ));
        assert!(matches!(
            params.set("input_qos", ParamValue::String("fast".into()), "-p"),
            Err(ParamError::OutOfRange { .. })
        ));
        // An integer is a fine double.
        params.set("camera.height", ParamValue::Integer(2), "-p").unwrap();
        assert_eq!(params.double("camera.height"), 2.0);
    }
}
