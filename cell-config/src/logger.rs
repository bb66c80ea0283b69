//! `[logger]`: where the recorder writes, and how big one file may grow.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::CellConfig;
use crate::error::{Invalid, bad};

/// The logger. Any folder will do (the logger creates it and says so when
/// it cannot). A recording is a series of part files: the next part starts
/// when the current one holds `part_max_mb` or is `part_max_s` old (so the
/// indexes a file keeps in memory for its summary stay bounded), and after
/// a full disk once space returns.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoggerSection {
    /// Directory for log files (none: count only; `ctl record start` is
    /// refused).
    #[serde(default)]
    pub directory: Option<PathBuf>,
    /// When the logger records into `directory`: from the start of the run
    /// (`"run"`, the default: one recording named for the instance and the
    /// start time, which `ctl record stop` may end), or only between `ctl
    /// record start [NAME]` and `ctl record stop` (`"command"`).
    #[serde(default)]
    pub record: RecordMode,
    /// A part file is finished and the next begun once it holds this many
    /// MiB (1..=65536).
    #[serde(default = "default_part_max_mb")]
    pub part_max_mb: u32,
    /// ... or once it is this many seconds old (1..=86400).
    #[serde(default = "default_part_max_s")]
    pub part_max_s: u32,
}

/// When the logger records (`logger.record`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RecordMode {
    /// The whole run from its start (and whatever `ctl record` asks after
    /// a `record stop`).
    #[default]
    Run,
    /// Only on command: `ctl record start [NAME]` ... `ctl record stop`.
    Command,
}

impl Default for LoggerSection {
    fn default() -> Self {
        Self {
            directory: None,
            record: RecordMode::default(),
            part_max_mb: default_part_max_mb(),
            part_max_s: default_part_max_s(),
        }
    }
}

fn default_part_max_mb() -> u32 {
    256
}
fn default_part_max_s() -> u32 {
    600
}

/// The rules of `[logger]`.
pub(crate) fn validate(cfg: &CellConfig) -> Result<(), Invalid> {
    let l = &cfg.logger;
    if l.record == RecordMode::Command && l.directory.is_none() {
        return bad(
            "logger.record",
            "\"command\" records into logger.directory, which is not set",
        );
    }
    for (key, v, lo, hi, unit) in [
        ("logger.part_max_mb", l.part_max_mb, 1, 65_536, "MiB"),
        ("logger.part_max_s", l.part_max_s, 1, 86_400, "s"),
    ] {
        if !(lo..=hi).contains(&v) {
            return bad(key, format!("{v} {unit} is out of range {lo}..={hi}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::testing::{BASE, accepted, assert_rules, with};

    #[test]
    fn the_directory_is_optional_and_made_absolute_on_load() {
        assert_eq!(accepted(BASE).logger.directory, None);
        let mut c = accepted(&with("[logger]\ndirectory = \"log\""));
        c.resolve_paths(std::path::Path::new("/cells/a"));
        assert_eq!(
            c.logger.directory.as_deref(),
            Some(std::path::Path::new("/cells/a/log"))
        );
        assert_rules(&[(
            with("[logger]\nfolder = \"log\""),
            "logger.folder",
            "unknown field",
        )]);
    }

    #[test]
    fn recording_on_command_needs_a_directory() {
        use super::RecordMode;
        assert_eq!(accepted(BASE).logger.record, RecordMode::Run);
        let l = accepted(&with("[logger]\ndirectory = \"rec\"\nrecord = \"command\"")).logger;
        assert_eq!(l.record, RecordMode::Command);
        assert_rules(&[
            (
                with("[logger]\nrecord = \"command\""),
                "logger.record",
                "which is not set",
            ),
            (
                with("[logger]\ndirectory = \"rec\"\nrecord = \"sometimes\""),
                "logger.record",
                "unknown variant",
            ),
        ]);
    }

    #[test]
    fn part_limits_have_defaults_and_ranges() {
        let l = accepted(BASE).logger;
        assert_eq!((l.part_max_mb, l.part_max_s), (256, 600));
        let l = accepted(&with("[logger]\npart_max_mb = 1\npart_max_s = 86400")).logger;
        assert_eq!((l.part_max_mb, l.part_max_s), (1, 86_400));
        assert_rules(&[
            (
                with("[logger]\npart_max_mb = 0"),
                "logger.part_max_mb",
                "0 MiB is out of range 1..=65536",
            ),
            (
                with("[logger]\npart_max_mb = 70000"),
                "logger.part_max_mb",
                "out of range",
            ),
            (
                with("[logger]\npart_max_s = 0"),
                "logger.part_max_s",
                "0 s is out of range 1..=86400",
            ),
            (with("[logger]\npart_max_s = -5"), "logger.part_max_s", ""),
        ]);
    }
}
