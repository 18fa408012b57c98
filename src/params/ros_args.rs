//! `--ros-args` as `rcl` reads them.

use super::names::{normalize_namespace, validate_node_name, NameResolver, RemapRule};
use super::table::NodeParams;
use super::yaml::{parameters_from_file, parse_scalar};
use super::ParamError;

/// Everything the node is told at start: identity, remappings and parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeConfig {
    /// Names and remappings.
    pub names: NameResolver,
    /// Parameter values.
    pub params: NodeParams,
    /// `--log-level`, when given.
    pub log_level: Option<String>,
    /// DDS domain (`ROS_DOMAIN_ID`; the caller fills it in, parsing reads no environment).
    pub domain_id: u16,
}

/// Default node name.
pub const DEFAULT_NODE_NAME: &str = "openvo";

/// Remappings the node applies before the user's, so that a bare `openvo node` listens where
/// camera drivers publish.
pub const DEFAULT_REMAPS: &[(&str, &str)] = &[("image", "/camera/image_raw")];

/// Reads the arguments after the subcommand. Arguments outside `--ros-args ... [--]` are an
/// error (the node has no other arguments).
pub fn parse_node_args<S: AsRef<str>>(
    args: &[S],
    read_file: &dyn Fn(&str) -> Result<String, String>,
) -> Result<NodeConfig, ParamError> {
    let mut namespace = "/".to_string();
    let mut node_name = DEFAULT_NODE_NAME.to_string();
    let mut rules = Vec::new();
    let mut param_sets: Vec<(String, String)> = Vec::new();
    let mut files = Vec::new();
    let mut log_level = None;

    let mut in_ros_args = false;
    let mut it = args.iter().map(|a| a.as_ref());
    while let Some(arg) = it.next() {
        if arg == "--ros-args" {
            in_ros_args = true;
            continue;
        }
        if !in_ros_args {
            return Err(ParamError::BadArgument(format!(
                "unexpected argument '{arg}' (node options go after --ros-args)"
            )));
        }
        let mut value = |flag: &str| {
            it.next().map(str::to_string).ok_or_else(|| ParamError::BadArgument(format!("{flag} needs a value")))
        };
        match arg {
            "--" => in_ros_args = false,
            "-r" | "--remap" => {
                let rule = value(arg)?;
                let (lhs, to) = rule
                    .split_once(":=")
                    .ok_or_else(|| ParamError::BadArgument(format!("remap '{rule}' is not from:=to")))?;
                let (node, from) = match lhs.split_once(':') {
                    Some((node, from)) => (Some(node.to_string()), from.to_string()),
                    None => (None, lhs.to_string()),
                };
                if node.as_deref().is_some_and(|n| n != node_name && n != DEFAULT_NODE_NAME) {
                    rules.push(RemapRule { node, from, to: to.into() });
                    continue;
                }
                match from.as_str() {
                    "__ns" => namespace = normalize_namespace(to)?,
                    "__node" | "__name" => {
                        validate_node_name(to)?;
                        node_name = to.into();
                    }
                    _ => rules.push(RemapRule { node: None, from, to: to.into() }),
                }
            }
            "-p" | "--param" => {
                let set = value(arg)?;
                let (name, v) = set
                    .split_once(":=")
                    .ok_or_else(|| ParamError::BadArgument(format!("parameter '{set}' is not name:=value")))?;
                param_sets.push((name.into(), v.into()));
            }
            "--params-file" => files.push(value(arg)?),
            "--log-level" => log_level = Some(value(arg)?),
            "-e" | "--enclave" => {
                value(arg)?;
            }
            "--disable-rosout-logs" | "--disable-stdout-logs" | "--enable-rosout-logs" | "--enable-stdout-logs" => {}
            other => return Err(ParamError::BadArgument(format!("unknown --ros-args flag '{other}'"))),
        }
    }

    let mut names = NameResolver::new(&namespace, &node_name)?;
    // Node-specific rules for other nodes never match; keep ours, then the defaults.
    names.rules = rules;
    for (from, to) in DEFAULT_REMAPS {
        names.rules.push(RemapRule { node: None, from: (*from).into(), to: (*to).into() });
    }
    for rule in &names.rules {
        names.expand(&rule.from)?;
        names.expand(&rule.to)?;
    }

    let fqn = names.fully_qualified_node_name();
    let mut params = NodeParams::default();
    for path in &files {
        let text = read_file(path).map_err(|why| ParamError::BadFile { path: path.clone(), why })?;
        for (name, value) in parameters_from_file(path, &text, &fqn)? {
            params.set(&name, value, &format!("--params-file {path}"))?;
        }
    }
    for (name, text) in &param_sets {
        let value = parse_scalar(text).map_err(|why| ParamError::BadArgument(format!("-p {name}:={text}: {why}")))?;
        params.set(name, value, "-p")?;
    }
    Ok(NodeConfig { names, params, log_level, domain_id: 0 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::ParamValue;

    fn no_files(_: &str) -> Result<String, String> {
        Err("no files in this test".into())
    }

    #[test]
    fn defaults() {
        let c = parse_node_args::<&str>(&[], &no_files).unwrap();
        assert_eq!(c.names.fully_qualified_node_name(), "/openvo");
        assert_eq!(c.names.resolve_topic("image").unwrap(), "/camera/image_raw");
        assert_eq!(c.names.resolve_topic("~/odom").unwrap(), "/openvo/odom");
    }

    #[test]
    fn remaps_namespace_node_and_params() {
        let args = [
            "--ros-args",
            "-r",
            "__ns:=/car",
            "-r",
            "__node:=vo",
            "-r",
            "image:=/front/image",
            "-p",
            "camera.height:=1.4",
            "-p",
            "publish_tf:=false",
        ];
        let c = parse_node_args(&args, &no_files).unwrap();
        assert_eq!(c.names.fully_qualified_node_name(), "/car/vo");
        assert_eq!(c.names.resolve_topic("image").unwrap(), "/front/image");
        assert_eq!(c.names.resolve_topic("~/odom").unwrap(), "/car/vo/odom");
        assert_eq!(c.params.double("camera.height"), 1.4);
        assert!(!c.params.bool("publish_tf"));
    }

    #[test]
    fn params_file_then_command_line() {
        let file = |_: &str| {
            Ok("openvo:\n  ros__parameters:\n    camera:\n      height: 1.2\n    odom_frame: world\n".to_string())
        };
        let args = ["--ros-args", "--params-file", "x.yaml", "-p", "camera.height:=1.3"];
        let c = parse_node_args(&args, &file).unwrap();
        assert_eq!(c.params.double("camera.height"), 1.3);
        assert_eq!(c.params.get("odom_frame"), Some(&ParamValue::String("world".into())));
    }

    #[test]
    fn errors_are_clear() {
        let e = parse_node_args(&["--ros-args", "-p", "camera.heigth:=1"], &no_files).unwrap_err();
        assert!(e.to_string().contains("unknown parameter 'camera.heigth'"), "{e}");
        let e = parse_node_args(&["--ros-args", "-p", "publish_tf:=maybe"], &no_files).unwrap_err();
        assert!(e.to_string().contains("must be a bool"), "{e}");
        assert!(parse_node_args(&["--ros-args", "-r", "image"], &no_files).is_err());
        assert!(parse_node_args(&["stray"], &no_files).is_err());
        assert!(parse_node_args(&["--ros-args", "--params-file", "missing.yaml"], &no_files).is_err());
        assert!(parse_node_args(&["--ros-args", "-r", "__node:=bad-name"], &no_files).is_err());
    }
}

#[cfg(test)]
mod shipped_config_tests {
    use super::*;

    #[test]
    fn the_shipped_parameter_file_is_valid() {
        let text = include_str!("../../config/openvo.yaml");
        let file = |_: &str| Ok(text.to_string());
        let c = parse_node_args(&["--ros-args", "--params-file", "config/openvo.yaml"], &file).unwrap();
        assert_eq!(c.params, NodeParams::default(), "config/openvo.yaml should spell out the defaults");
    }
}
