//! Test helpers: a small valid config, changed by a fragment.

use crate::{CellConfig, ConfigError};

/// A small valid config.
pub(crate) const BASE: &str = r#"
[cell]
[robot]
joints = 2
max_velocity = [1.0]
max_acceleration = [10.0]
[processes.a]
binary = "a"
"#;

fn merge(into: &mut toml::Table, from: toml::Table) {
    for (k, v) in from {
        match (into.get_mut(&k), v) {
            (Some(toml::Value::Table(a)), toml::Value::Table(b)) => merge(a, b),
            (_, v) => {
                into.insert(k, v);
            }
        }
    }
}

/// [`BASE`] with the tables and keys of `fragment` merged over it.
pub(crate) fn with(fragment: &str) -> String {
    let mut base: toml::Table = BASE.parse().expect("BASE is TOML");
    merge(&mut base, fragment.parse().expect("the fragment is TOML"));
    toml::to_string(&base).expect("a table serialises")
}

/// Parses `text`, which must be refused naming `key` with a message
/// containing `fragment`.
pub(crate) fn assert_refused(text: &str, key: &str, fragment: &str) {
    match CellConfig::parse(text, "t.toml") {
        Ok(_) => panic!("accepted, expected '{key}' ({fragment}):\n{text}"),
        Err(e) => {
            let msg = e.to_string();
            assert!(
                matches!(e, ConfigError::Parse { .. } | ConfigError::Invalid { .. }),
                "{msg}"
            );
            assert_eq!(e.key(), Some(key), "{msg}\n{text}");
            assert!(msg.contains(fragment), "'{fragment}' not in: {msg}\n{text}");
            assert!(msg.starts_with("config file 't.toml': "), "{msg}");
        }
    }
}

/// [`assert_refused`] for each (text, key, message fragment).
pub(crate) fn assert_rules(cases: &[(String, &str, &str)]) {
    for (text, key, fragment) in cases {
        assert_refused(text, key, fragment);
    }
}

/// Parses `text`, which must be accepted.
pub(crate) fn accepted(text: &str) -> CellConfig {
    CellConfig::parse(text, "t.toml").unwrap_or_else(|e| panic!("{e}\n{text}"))
}
