//! ROS name resolution and remapping.

use super::ParamError;

/// One remapping rule `from:=to`, optionally restricted to a node name (`node:from:=to`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RemapRule {
    /// Only for this node name, when given.
    pub node: Option<String>,
    /// Name to match (before resolution).
    pub from: String,
    /// Replacement (before resolution).
    pub to: String,
}

/// Node identity and topic remappings in force.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct NameResolver {
    /// Node namespace, absolute (`/` or `/a/b`).
    pub namespace: String,
    /// Node base name.
    pub node_name: String,
    /// Topic rules, in order (the first match wins, as in rcl).
    pub rules: Vec<RemapRule>,
}

fn check_token_chars(name: &str) -> Result<(), ParamError> {
    let ok = name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '/' || c == '~');
    if !ok || name.contains("//") {
        return Err(ParamError::BadName {
            name: name.into(),
            why: "only letters, digits, '_', '/' and a leading '~' are allowed".into(),
        });
    }
    Ok(())
}

/// Checks a node base name.
pub fn validate_node_name(name: &str) -> Result<(), ParamError> {
    let ok = !name.is_empty()
        && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !name.starts_with(|c: char| c.is_ascii_digit());
    if ok {
        Ok(())
    } else {
        Err(ParamError::BadName {
            name: name.into(),
            why: "a node name is letters, digits and '_', not starting with a digit".into(),
        })
    }
}

/// Normalises a namespace to an absolute one without a trailing slash (`/` for the root).
pub fn normalize_namespace(ns: &str) -> Result<String, ParamError> {
    check_token_chars(ns)?;
    if ns.contains('~') {
        return Err(ParamError::BadName { name: ns.into(), why: "a namespace cannot contain '~'".into() });
    }
    let trimmed = ns.trim_matches('/');
    Ok(if trimmed.is_empty() { "/".into() } else { format!("/{trimmed}") })
}

impl NameResolver {
    /// A resolver with no rules.
    pub fn new(namespace: &str, node_name: &str) -> Result<Self, ParamError> {
        validate_node_name(node_name)?;
        Ok(NameResolver { namespace: normalize_namespace(namespace)?, node_name: node_name.into(), rules: Vec::new() })
    }

    /// Fully qualified node name, `/ns/node`.
    pub fn fully_qualified_node_name(&self) -> String {
        join(&self.namespace, &self.node_name)
    }

    /// Expands a name against the namespace: `~/x` → `/ns/node/x`, `x` → `/ns/x`, `/x` stays.
    pub fn expand(&self, name: &str) -> Result<String, ParamError> {
        check_token_chars(name)?;
        let expanded = if let Some(rest) = name.strip_prefix('~') {
            join(&self.fully_qualified_node_name(), rest.trim_start_matches('/'))
        } else if name.starts_with('/') {
            name.to_string()
        } else {
            join(&self.namespace, name)
        };
        if expanded.contains('~') || expanded.ends_with('/') && expanded.len() > 1 {
            return Err(ParamError::BadName {
                name: name.into(),
                why: "'~' is allowed only at the start, and a name cannot end in '/'".into(),
            });
        }
        Ok(expanded)
    }

    /// The topic a name refers to after expansion and remapping.
    pub fn resolve_topic(&self, name: &str) -> Result<String, ParamError> {
        let expanded = self.expand(name)?;
        for rule in &self.rules {
            if rule.node.as_deref().is_some_and(|n| n != self.node_name) {
                continue;
            }
            if self.expand(&rule.from)? == expanded {
                return self.expand(&rule.to);
            }
        }
        Ok(expanded)
    }

    /// Whether some rule remaps this name.
    pub fn is_remapped(&self, name: &str) -> Result<bool, ParamError> {
        Ok(self.resolve_topic(name)? != self.expand(name)?)
    }
}

/// `/a` + `b` → `/a/b`; `/` + `b` → `/b`.
fn join(prefix: &str, name: &str) -> String {
    if prefix == "/" {
        format!("/{name}")
    } else {
        format!("{prefix}/{name}")
    }
}

/// Splits an absolute topic name into (namespace, base name) as ros2-client's `Name` wants.
pub fn split_topic(resolved: &str) -> (String, String) {
    match resolved.rfind('/') {
        Some(0) | None => ("/".into(), resolved.trim_start_matches('/').into()),
        Some(i) => (resolved[..i].into(), resolved[i + 1..].into()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn expands_private_relative_and_absolute() {
        let r = NameResolver::new("/robot", "openvo").unwrap();
        assert_eq!(r.expand("~/odom").unwrap(), "/robot/openvo/odom");
        assert_eq!(r.expand("image").unwrap(), "/robot/image");
        assert_eq!(r.expand("/tf").unwrap(), "/tf");
        let root = NameResolver::new("", "openvo").unwrap();
        assert_eq!(root.expand("~/odom").unwrap(), "/openvo/odom");
        assert!(root.expand("a~b").is_err());
        assert!(root.expand("a b").is_err());
    }

    #[test]
    fn first_matching_rule_wins_and_node_prefix_filters() {
        let mut r = NameResolver::new("/", "openvo").unwrap();
        r.rules.push(RemapRule { node: Some("other".into()), from: "image".into(), to: "/nope".into() });
        r.rules.push(RemapRule { node: None, from: "image".into(), to: "/cam/left".into() });
        r.rules.push(RemapRule { node: None, from: "image".into(), to: "/cam/right".into() });
        r.rules.push(RemapRule { node: None, from: "~/odom".into(), to: "odometry".into() });
        assert_eq!(r.resolve_topic("image").unwrap(), "/cam/left");
        assert_eq!(r.resolve_topic("/openvo/odom").unwrap(), "/odometry");
        assert!(!r.is_remapped("camera_info").unwrap());
    }

    #[test]
    fn splits_topics() {
        assert_eq!(split_topic("/openvo/odom"), ("/openvo".into(), "odom".into()));
        assert_eq!(split_topic("/tf"), ("/".into(), "tf".into()));
        assert_eq!(split_topic("/a/b/c"), ("/a/b".into(), "c".into()));
    }

    #[test]
    fn node_names_are_checked() {
        assert!(validate_node_name("openvo_1").is_ok());
        assert!(validate_node_name("1openvo").is_err());
        assert!(validate_node_name("open-vo").is_err());
        assert!(normalize_namespace("/a/b/").unwrap() == "/a/b");
    }
}
