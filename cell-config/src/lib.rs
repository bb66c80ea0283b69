//! The cell configuration (`config/cell.toml`), typed and validated.
//!
//! One file describes the whole cell: its instance name, rates and budgets,
//! the robot model and limits, the laws of each process, how the launcher
//! starts and supervises each process, and free-form `[ext.NAME]` sections
//! for a user's own processes. Unknown keys are rejected; every error names
//! the file, the key and what is wrong (and the line where TOML knows it).
//!
//! The crate has no IPC dependency: tools, tests and the motion core can
//! read a cell's config without iceoryx2. Each section's type and rules
//! live in a module of their own ([`cell`], [`robot`], [`dmp`],
//! [`controller`], [`classifier`], [`logger`], [`library`], [`foxglove`],
//! [`topics`], [`processes`],
//! [`ext`]).

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

pub mod cell;
pub mod classifier;
pub mod controller;
pub mod dmp;
mod error;
pub mod ext;
pub mod foxglove;
pub mod library;
pub mod logger;
pub mod processes;
pub mod robot;
#[cfg(test)]
mod testing;
pub mod topics;

pub use cell::{CellSection, validate_instance};
pub use classifier::{ClassifierSection, DetectorKind};
pub use controller::{ControlLaw, ControllerSection};
pub use dmp::{DmpMode, DmpSection, TaskAction, TaskConfig, TaskKind};
pub use error::{ConfigError, Invalid};
pub use foxglove::FoxgloveSection;
pub use library::LibrarySection;
pub use logger::{LoggerSection, RecordMode};
pub use processes::{HandoverKind, ProcessConfig, RealtimeConfig, RestartPolicy, Role, SwapConfig};
pub use robot::{
    Backend, ConditionsConfig, DEFAULT_EGM_TIMEOUT_MS, EgmConfig, PartConfig, PerturbationConfig,
    PerturbationKind, RobotSection,
};

use error::{line_column, one_line};

/// Joints of the largest arm (the wire contract's `shared_types::MAX_JOINTS`,
/// which must agree: `shared-types` asserts it).
pub const MAX_JOINTS: usize = 7;

/// Supervised processes a cell may have (the wire contract's
/// `shared_types::MAX_PROCESSES`, which must agree).
pub const MAX_PROCESSES: usize = 16;

/// The whole cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellConfig {
    /// Cell-wide settings.
    pub cell: CellSection,
    /// The robot and its backend.
    pub robot: RobotSection,
    /// The motion generator.
    #[serde(default)]
    pub dmp: DmpSection,
    /// The feedback controller.
    #[serde(default)]
    pub controller: ControllerSection,
    /// The snap-fit classifier.
    #[serde(default)]
    pub classifier: ClassifierSection,
    /// The logger.
    #[serde(default)]
    pub logger: LoggerSection,
    /// The DMP library.
    #[serde(default, skip_serializing_if = "is_default")]
    pub library: LibrarySection,
    /// The Foxglove live bridge.
    #[serde(default, skip_serializing_if = "is_default")]
    pub foxglove: FoxgloveSection,
    /// Supervised processes by name.
    pub processes: BTreeMap<String, ProcessConfig>,
    /// Users' own sections, `[ext.NAME]`, free-form: a process reads its
    /// own with [`CellConfig::ext`].
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub ext: BTreeMap<String, toml::Table>,
}

impl CellConfig {
    /// Reads, parses and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: file.clone(),
            source,
        })?;
        let mut config = Self::parse(&text, &file)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        config.resolve_paths(dir);
        Ok(config)
    }

    /// Makes the relative paths in the config (DMP files, log folder,
    /// model, library) relative to `dir`, so that the config can be handed on as text.
    pub fn resolve_paths(&mut self, dir: &Path) {
        let abs = |p: &Path| {
            if p.is_relative() {
                let joined = dir.join(p);
                std::path::absolute(&joined).unwrap_or(joined)
            } else {
                p.to_path_buf()
            }
        };
        for t in &mut self.dmp.tasks {
            if let Some(f) = &t.file {
                t.file = Some(abs(f));
            }
        }
        if let Some(d) = &self.logger.directory {
            self.logger.directory = Some(abs(d));
        }
        if let Some(m) = &self.classifier.model {
            self.classifier.model = Some(abs(m));
        }
        if let Some(d) = &self.library.dir {
            self.library.dir = Some(abs(d));
        }
    }

    /// Parses and validates config text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, ConfigError> {
        let position = |e: &toml::de::Error| match e.span() {
            Some(span) => {
                let (l, c) = line_column(text, span.start);
                (Some(l), Some(c))
            }
            None => (None, None),
        };
        let de = toml::Deserializer::parse(text).map_err(|e| {
            let (line, column) = position(&e);
            ConfigError::Parse {
                file: file.into(),
                key: "<root>".into(),
                message: one_line(e.message()),
                line,
                column,
            }
        })?;
        let config: CellConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let (line, column) = position(e.inner());
            let message = one_line(e.inner().message());
            ConfigError::Parse {
                file: file.into(),
                key: error_key(&e.path().to_string(), &message),
                message,
                line,
                column,
            }
        })?;
        config.validate().map_err(|i| ConfigError::Invalid {
            file: file.into(),
            key: i.key,
            message: i.message,
        })?;
        Ok(config)
    }

    /// Every section's rules, in the order they were always checked.
    pub fn validate(&self) -> Result<(), Invalid> {
        cell::validate(self)?;
        robot::validate(self)?;
        dmp::validate(self)?;
        robot::validate_conditions(self)?;
        dmp::validate_sine(self)?;
        controller::validate(self)?;
        classifier::validate(self)?;
        logger::validate(self)?;
        library::validate(self)?;
        foxglove::validate(self)?;
        processes::validate(self)?;
        cell::validate_busy_poll(self)?;
        processes::validate_cycles(self)
    }

    /// The nominal period (ns).
    pub fn period_ns(&self) -> u64 {
        1_000_000_000 / u64::from(self.cell.rate_hz)
    }

    /// The cycle time (s).
    pub fn dt(&self) -> f64 {
        1.0 / f64::from(self.cell.rate_hz)
    }

    /// Serialises the (validated) config, e.g. to hand it to a child process.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a CellConfig always serialises")
    }

    /// The enabled processes in start order: every process after the
    /// processes it depends on, ties by name.
    pub fn start_order(&self) -> Vec<String> {
        processes::start_order(&self.processes)
    }

    /// The process of `role` and its name: the only one (a cell has at most
    /// one per role), or for [`Role::Custom`] the first by name.
    pub fn process_with_role(&self, role: Role) -> Option<(&str, &ProcessConfig)> {
        self.processes
            .iter()
            .find(|(_, p)| p.role == role)
            .map(|(n, p)| (n.as_str(), p))
    }
}

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// The dotted key of a serde error at `path`: where serde names an unknown
/// field in the message but not in the path, the field is added.
pub(crate) fn error_key(path: &str, message: &str) -> String {
    let mut key = path.to_string();
    if let Some(field) = message
        .strip_prefix("unknown field `")
        .and_then(|rest| rest.split('`').next())
        && key.rsplit('.').next() != Some(field)
    {
        key = if key.is_empty() || key == "." {
            field.to_string()
        } else {
            format!("{key}.{field}")
        };
    }
    if key.is_empty() || key == "." {
        "<root>".into()
    } else {
        key
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{BASE, accepted, with};

    #[test]
    fn the_base_config_is_valid_and_round_trips() {
        let c = accepted(BASE);
        assert_eq!(accepted(&c.to_toml()), c);
        assert_eq!(c.period_ns(), 4_000_000);
        assert!((c.dt() - 0.004).abs() < 1e-12);
    }

    #[test]
    fn parse_errors_give_line_and_column() {
        let e = CellConfig::parse("[cell]\nrate_hz = 250\n[robot\n", "x.toml").unwrap_err();
        let msg = e.to_string();
        assert_eq!(e.key(), Some("<root>"));
        assert_eq!(e.line(), Some(3), "{msg}");
        assert!(
            msg.starts_with("config file 'x.toml': line 3, column "),
            "{msg}"
        );
        assert!(!msg.contains('\n'), "{msg}");
    }

    #[test]
    fn schema_errors_give_line_and_key() {
        let text = format!("{BASE}[dmp]\nmode = \"jog\"\n");
        let line = text.lines().position(|l| l.starts_with("mode")).unwrap() + 1;
        let e = CellConfig::parse(&text, "x.toml").unwrap_err();
        let msg = e.to_string();
        assert_eq!(e.key(), Some("dmp.mode"));
        assert!(
            msg.starts_with(&format!(
                "config file 'x.toml': line {line}, column 8: key 'dmp.mode': unknown variant `jog`"
            )),
            "{msg}"
        );
        // An unknown key is named with its section, at its line.
        let text = format!("{BASE}[dmp]\nmdoe = \"hold\"\n");
        let e = CellConfig::parse(&text, "x.toml").unwrap_err();
        assert_eq!(e.key(), Some("dmp.mdoe"), "{e}");
        assert_eq!(e.line(), Some(line), "{e}");
        // A missing section is the whole file's.
        let e = CellConfig::parse("[cell]\n", "x.toml").unwrap_err();
        assert!(e.to_string().contains("missing field `robot`"), "{e}");
    }

    #[test]
    fn invalid_values_name_file_and_key() {
        let e = CellConfig::parse(&with("[cell]\nrate_hz = 0"), "y.toml").unwrap_err();
        assert!(matches!(e, ConfigError::Invalid { .. }));
        assert_eq!(
            e.to_string(),
            "config file 'y.toml': key 'cell.rate_hz': 0 is out of range 1..=2000"
        );
    }

    #[test]
    fn error_keys() {
        assert_eq!(error_key("", "x"), "<root>");
        assert_eq!(error_key(".", "unknown field `a`, expected"), "a");
        assert_eq!(error_key("cell", "unknown field `a`, expected"), "cell.a");
        assert_eq!(error_key("cell.a", "unknown field `a`, expected"), "cell.a");
        assert_eq!(error_key("dmp.mode", "unknown variant"), "dmp.mode");
    }

    #[test]
    fn a_missing_file_is_named() {
        let e = CellConfig::load(Path::new("/no/such/cell.toml")).unwrap_err();
        assert!(
            e.to_string()
                .starts_with("config file '/no/such/cell.toml': cannot read")
        );
        assert_eq!(e.key(), None);
    }
}
