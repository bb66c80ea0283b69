//! `[logger]`: where the recorder writes.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

/// The logger. It has no rules of its own: any folder will do (the logger
/// creates it and says so when it cannot).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct LoggerSection {
    /// Directory for log files (none: count only).
    #[serde(default)]
    pub directory: Option<PathBuf>,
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
}
