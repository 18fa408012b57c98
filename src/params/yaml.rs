//! ROS 2 parameter files (`node: ros__parameters: {...}`) and `-p` values.

use serde_yaml::Value;

use super::{ParamError, ParamValue};

/// Parses one YAML scalar as `-p name:=value` does (`true`, `3`, `2.5`, `text`).
pub fn parse_scalar(text: &str) -> Result<ParamValue, String> {
    let value: Value = serde_yaml::from_str(text).map_err(|e| e.to_string())?;
    match value {
        Value::Null => Ok(ParamValue::String(String::new())),
        other => scalar(&other),
    }
}

fn scalar(value: &Value) -> Result<ParamValue, String> {
    match value {
        Value::Bool(b) => Ok(ParamValue::Bool(*b)),
        Value::Number(n) => {
            if let Some(i) = n.as_i64() {
                Ok(ParamValue::Integer(i))
            } else if let Some(f) = n.as_f64() {
                Ok(ParamValue::Double(f))
            } else {
                Err(format!("number {n} is out of range"))
            }
        }
        Value::String(s) => Ok(ParamValue::String(s.clone())),
        Value::Sequence(_) => Err("array parameters are not used by this node".into()),
        Value::Mapping(_) => Err("a mapping where a value was expected".into()),
        Value::Null => Err("an empty value".into()),
        Value::Tagged(t) => scalar(&t.value),
    }
}

/// Whether a parameter-file node key (`/**`, `openvo`, `/ns/openvo`, `/**/openvo`, `/ns/*`)
/// applies to the node with this fully qualified name.
pub fn key_matches(key: &str, fully_qualified_node_name: &str) -> bool {
    let key = if key.starts_with('/') { key.to_string() } else { format!("/{key}") };
    let pattern: Vec<&str> = key.split('/').filter(|s| !s.is_empty()).collect();
    let name: Vec<&str> = fully_qualified_node_name.split('/').filter(|s| !s.is_empty()).collect();
    glob(&pattern, &name)
}

fn glob(pattern: &[&str], name: &[&str]) -> bool {
    match pattern.split_first() {
        None => name.is_empty(),
        Some((&"**", rest)) => (0..=name.len()).any(|skip| glob(rest, &name[skip..])),
        Some((first, rest)) => match name.split_first() {
            Some((n, name_rest)) => (*first == "*" || first == n) && glob(rest, name_rest),
            None => false,
        },
    }
}

/// The parameters a file gives to the node `fully_qualified_node_name`, dotted names for nested
/// groups, in file order.
pub fn parameters_from_file(
    path: &str,
    text: &str,
    fully_qualified_node_name: &str,
) -> Result<Vec<(String, ParamValue)>, ParamError> {
    let bad = |why: String| ParamError::BadFile { path: path.into(), why };
    let doc: Value = serde_yaml::from_str(text).map_err(|e| bad(e.to_string()))?;
    let Value::Mapping(nodes) = doc else {
        return Err(bad("the top level must map node names to 'ros__parameters'".into()));
    };
    let mut out = Vec::new();
    for (key, body) in &nodes {
        let Some(key) = key.as_str() else {
            return Err(bad(format!("node key {key:?} is not a string")));
        };
        if !key_matches(key, fully_qualified_node_name) {
            continue;
        }
        let params = body
            .as_mapping()
            .and_then(|m| m.get("ros__parameters"))
            .ok_or_else(|| bad(format!("node '{key}' has no 'ros__parameters' mapping")))?;
        flatten("", params, &mut out).map_err(bad)?;
    }
    Ok(out)
}

fn flatten(prefix: &str, value: &Value, out: &mut Vec<(String, ParamValue)>) -> Result<(), String> {
    let Value::Mapping(map) = value else {
        return Err(format!("'{prefix}' should be a mapping"));
    };
    for (key, child) in map {
        let key = key.as_str().ok_or_else(|| format!("parameter key {key:?} is not a string"))?;
        let name = if prefix.is_empty() { key.to_string() } else { format!("{prefix}.{key}") };
        match child {
            Value::Mapping(_) => flatten(&name, child, out)?,
            other => out.push((name.clone(), scalar(other).map_err(|e| format!("parameter '{name}': {e}"))?)),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalars() {
        assert_eq!(parse_scalar("true").unwrap(), ParamValue::Bool(true));
        assert_eq!(parse_scalar("3").unwrap(), ParamValue::Integer(3));
        assert_eq!(parse_scalar("2.5").unwrap(), ParamValue::Double(2.5));
        assert_eq!(parse_scalar("odom").unwrap(), ParamValue::String("odom".into()));
        assert!(parse_scalar("[1, 2]").is_err());
    }

    #[test]
    fn node_keys() {
        assert!(key_matches("/**", "/openvo"));
        assert!(key_matches("openvo", "/openvo"));
        assert!(key_matches("/robot/openvo", "/robot/openvo"));
        assert!(!key_matches("openvo", "/robot/openvo"));
        assert!(key_matches("/**/openvo", "/robot/openvo"));
        assert!(key_matches("/robot/*", "/robot/openvo"));
        assert!(!key_matches("other", "/openvo"));
    }

    #[test]
    fn nested_groups_flatten_to_dotted_names() {
        let text = "/**:\n  ros__parameters:\n    odom_frame: odom\n    camera:\n      height: 1.5\nother:\n  ros__parameters:\n    x: 1\n";
        let params = parameters_from_file("f.yaml", text, "/openvo").unwrap();
        assert_eq!(
            params,
            vec![
                ("odom_frame".into(), ParamValue::String("odom".into())),
                ("camera.height".into(), ParamValue::Double(1.5))
            ]
        );
        assert!(parameters_from_file("f.yaml", "- 1\n- 2\n", "/openvo").is_err());
        assert!(parameters_from_file("f.yaml", "openvo:\n  params:\n    a: 1\n", "/openvo").is_err());
    }
}
