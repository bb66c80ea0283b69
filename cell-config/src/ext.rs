//! `[ext.NAME]`: a user's own section, free-form, read by their process.
//!
//! The launcher does not look inside an ext section: it hands the whole
//! config (ext sections included) to every process, and a process reads
//! its own with [`CellConfig::ext`] as whatever type it defines.
//!
//! ```
//! # use cell_config::CellConfig;
//! #[derive(serde::Deserialize)]
//! struct Monitor { threshold: f64 }
//!
//! let text = r#"
//! [cell]
//! [robot]
//! joints = 1
//! max_velocity = [1.0]
//! max_acceleration = [1.0]
//! [processes.monitor]
//! binary = "my-monitor"
//! [ext.monitor]
//! threshold = 4.5
//! "#;
//! let cfg = CellConfig::parse(text, "cell.toml").unwrap();
//! let m: Monitor = cfg.ext("monitor").unwrap().unwrap();
//! assert_eq!(m.threshold, 4.5);
//! assert!(cfg.ext::<Monitor>("other").unwrap().is_none());
//! ```

use serde::de::DeserializeOwned;

use crate::{CellConfig, ConfigError, error_key};

impl CellConfig {
    /// The section `[ext.NAME]` as a `T`; `None` when the config has none.
    /// An error names the key (`ext.NAME.key`) and what is wrong.
    pub fn ext<T: DeserializeOwned>(&self, name: &str) -> Result<Option<T>, ConfigError> {
        let Some(table) = self.ext.get(name) else {
            return Ok(None);
        };
        serde_path_to_error::deserialize(table.clone())
            .map(Some)
            .map_err(|e| {
                let message = e.inner().message().to_string();
                let path = error_key(&e.path().to_string(), &message);
                ConfigError::Ext {
                    key: if path == "<root>" {
                        format!("ext.{name}")
                    } else {
                        format!("ext.{name}.{path}")
                    },
                    message,
                }
            })
    }
}

#[cfg(test)]
mod tests {
    use serde::Deserialize;

    use crate::testing::{BASE, accepted};

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Monitor {
        threshold: f64,
        #[serde(default)]
        joints: Vec<u32>,
        limits: Option<Limits>,
    }

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(deny_unknown_fields)]
    struct Limits {
        high: f64,
    }

    fn cfg(section: &str) -> crate::CellConfig {
        accepted(&format!("{BASE}[ext.torque-monitor]\n{section}\n"))
    }

    #[test]
    fn a_section_reads_as_the_users_type() {
        let c = cfg("threshold = 2.5\njoints = [0, 1]\nlimits = { high = 9.0 }");
        let m: Monitor = c.ext("torque-monitor").unwrap().unwrap();
        assert_eq!(m.threshold, 2.5);
        assert_eq!(m.joints, [0, 1]);
        assert_eq!(m.limits, Some(Limits { high: 9.0 }));
        assert!(c.ext::<Monitor>("nothing").unwrap().is_none());
        assert!(accepted(BASE).ext.is_empty());
    }

    #[test]
    fn ext_sections_survive_to_toml() {
        let c = cfg("threshold = 2.5\n[ext.other]\nx = \"y\"");
        let again = accepted(&c.to_toml());
        assert_eq!(again, c);
        assert_eq!(again.ext["other"]["x"].as_str(), Some("y"));
        assert!(!accepted(BASE).to_toml().contains("ext"));
    }

    #[test]
    fn errors_name_the_ext_key() {
        for (section, key, fragment) in [
            (
                "threshold = \"high\"",
                "ext.torque-monitor.threshold",
                "invalid type",
            ),
            (
                "joints = [1]",
                "ext.torque-monitor",
                "missing field `threshold`",
            ),
            (
                "threshold = 1.0\nthreshhold = 2.0",
                "ext.torque-monitor.threshhold",
                "unknown field",
            ),
            (
                "threshold = 1.0\njoints = [0, -1]",
                "ext.torque-monitor.joints[1]",
                "invalid value",
            ),
            (
                "threshold = 1.0\nlimits = { low = 1.0 }",
                "ext.torque-monitor.limits.low",
                "unknown field",
            ),
        ] {
            let e = cfg(section).ext::<Monitor>("torque-monitor").unwrap_err();
            let msg = e.to_string();
            assert_eq!(e.key(), Some(key), "{msg}");
            assert!(msg.contains(fragment), "{msg}");
            assert!(msg.starts_with(&format!("config key '{key}': ")), "{msg}");
        }
    }
}
