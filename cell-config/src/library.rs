//! `[library]`: where the cell's DMP library is (issue 8, item 3).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::CellConfig;
use crate::error::{Invalid, bad};

/// Longest library path accepted (bytes; Linux's `PATH_MAX`).
pub const MAX_LIBRARY_PATH: usize = 4096;

/// The DMP library: `ctl dmp run NAME` and `snapcell dmp` find entries in
/// `dir`. Without it, the environment's `SNAPCELL_LIBRARY`, else
/// `$XDG_DATA_HOME/snapcell/library` or `~/.local/share/snapcell/library`
/// (a `--library DIR` or `SNAPCELL_LIBRARY` comes before this key).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LibrarySection {
    /// The library directory (relative to the config file); created, mode
    /// 0700, when first opened.
    #[serde(default)]
    pub dir: Option<PathBuf>,
}

/// The rules of `[library]`.
pub(crate) fn validate(cfg: &CellConfig) -> Result<(), Invalid> {
    if let Some(d) = &cfg.library.dir {
        let s = d.as_os_str();
        if s.is_empty() {
            return bad("library.dir", "empty (leave the key out for the default)");
        }
        if s.len() > MAX_LIBRARY_PATH {
            return bad(
                "library.dir",
                format!("{} bytes, at most {MAX_LIBRARY_PATH}", s.len()),
            );
        }
        if let Some(c) = d.to_string_lossy().chars().find(|c| c.is_control()) {
            return bad(
                "library.dir",
                format!("contains the control character {c:?}"),
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::testing::{BASE, accepted, assert_rules, with};

    #[test]
    fn the_dir_is_optional_checked_and_made_absolute_on_load() {
        assert_eq!(accepted(BASE).library.dir, None);
        let mut c = accepted(&with("[library]\ndir = \"lib\""));
        c.resolve_paths(std::path::Path::new("/cells/a"));
        assert_eq!(
            c.library.dir.as_deref(),
            Some(std::path::Path::new("/cells/a/lib"))
        );
        let long = format!("[library]\ndir = \"/{}\"", "x".repeat(5000));
        assert_rules(&[
            (with("[library]\ndir = \"\""), "library.dir", "empty"),
            (
                with("[library]\ndir = \"a\\u0007b\""),
                "library.dir",
                "control character",
            ),
            (with(&long), "library.dir", "at most 4096"),
            (
                with("[library]\ndirectory = \"x\""),
                "library.directory",
                "unknown field",
            ),
            (with("[library]\ndir = 3"), "library.dir", ""),
        ]);
    }
}
