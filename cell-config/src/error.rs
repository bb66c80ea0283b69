//! The config's errors and the helpers the section checks share.

/// A configuration error: which file, which key, what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config file '{file}': cannot read: {source}")]
    Read {
        /// The file.
        file: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the schema.
    #[error("config file '{file}': {}key '{key}': {message}", at(*.line, *.column))]
    Parse {
        /// The file.
        file: String,
        /// Dotted path of the offending key (`<root>` for the whole file).
        key: String,
        /// What is wrong.
        message: String,
        /// Line (1-based) where TOML places the error, if it does.
        line: Option<usize>,
        /// Column (1-based, in characters) where TOML places the error.
        column: Option<usize>,
    },
    /// A value is out of range or inconsistent with another.
    #[error("config file '{file}': key '{key}': {message}")]
    Invalid {
        /// The file.
        file: String,
        /// Dotted path of the offending key.
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A user's `[ext.NAME]` section does not match the type its process
    /// reads it as.
    #[error("config key '{key}': {message}")]
    Ext {
        /// Dotted path of the offending key (`ext.NAME.key`).
        key: String,
        /// What is wrong.
        message: String,
    },
}

fn at(line: Option<usize>, column: Option<usize>) -> String {
    match (line, column) {
        (Some(l), Some(c)) => format!("line {l}, column {c}: "),
        (Some(l), None) => format!("line {l}: "),
        _ => String::new(),
    }
}

impl ConfigError {
    /// The dotted key the error is about.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Read { .. } => None,
            ConfigError::Parse { key, .. }
            | ConfigError::Invalid { key, .. }
            | ConfigError::Ext { key, .. } => Some(key),
        }
    }

    /// The line (1-based) the error is on, where TOML says.
    pub fn line(&self) -> Option<usize> {
        match self {
            ConfigError::Parse { line, .. } => *line,
            _ => None,
        }
    }
}

/// A rule broken by a validated section: the key and what is wrong (the
/// file is added by [`crate::CellConfig::parse`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Invalid {
    /// Dotted path of the offending key.
    pub key: String,
    /// What is wrong.
    pub message: String,
}

/// `Err(Invalid)` for `key`.
pub(crate) fn bad<T>(key: impl Into<String>, message: impl Into<String>) -> Result<T, Invalid> {
    Err(Invalid {
        key: key.into(),
        message: message.into(),
    })
}

/// A per-joint list: one value for all joints or one per joint, each finite
/// (and satisfying `pred`).
pub(crate) fn check_per_joint(
    values: &[f64],
    key: &str,
    n: usize,
    pred: Option<fn(f64) -> bool>,
) -> Result<(), Invalid> {
    if values.len() != 1 && values.len() != n {
        return bad(
            key,
            format!("needs 1 value or {n} (one per joint), has {}", values.len()),
        );
    }
    check_finite(values, key, pred)
}

/// Every value finite (and satisfying `pred`); the key names the index.
pub(crate) fn check_finite(
    values: &[f64],
    key: &str,
    pred: Option<fn(f64) -> bool>,
) -> Result<(), Invalid> {
    for (i, v) in values.iter().enumerate() {
        if !v.is_finite() {
            return bad(format!("{key}[{i}]"), format!("{v} is not finite"));
        }
        if let Some(p) = pred
            && !p(*v)
        {
            return bad(format!("{key}[{i}]"), format!("{v} is out of range"));
        }
    }
    Ok(())
}

/// `v` finite and at least 0.
pub(crate) fn check_non_negative(key: &str, v: f64) -> Result<(), Invalid> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        bad(key, format!("{v} must be a finite value >= 0"))
    }
}

/// Line and column (1-based, the column in characters) of byte `offset`.
pub(crate) fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = text.get(..offset).unwrap_or(text);
    let line = before.matches('\n').count() + 1;
    let start = before.rfind('\n').map_or(0, |i| i + 1);
    (line, before[start..].chars().count() + 1)
}

/// Whitespace (and TOML's multi-line rendering) folded to one line.
pub(crate) fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_column_counts_from_one() {
        let t = "a = 1\nbé = 2\n";
        assert_eq!(line_column(t, 0), (1, 1));
        assert_eq!(line_column(t, 6), (2, 1));
        assert_eq!(line_column(t, t.find('=').unwrap()), (1, 3));
        assert_eq!(line_column(t, 10), (2, 4));
        assert_eq!(line_column(t, 999), (3, 1));
    }

    #[test]
    fn per_joint_lists_have_one_value_or_one_per_joint() {
        assert!(check_per_joint(&[1.0], "k", 3, None).is_ok());
        assert!(check_per_joint(&[1.0, 2.0, 3.0], "k", 3, None).is_ok());
        let e = check_per_joint(&[1.0, 2.0], "k", 3, None).unwrap_err();
        assert_eq!(e.key, "k");
        assert!(e.message.contains("needs 1 value or 3"));
        let e = check_per_joint(&[1.0, f64::NAN], "k", 2, None).unwrap_err();
        assert_eq!(e.key, "k[1]");
        let e = check_per_joint(&[0.0], "k", 2, Some(|v| v > 0.0)).unwrap_err();
        assert_eq!(
            (e.key.as_str(), e.message.as_str()),
            ("k[0]", "0 is out of range")
        );
        assert!(check_non_negative("k", -1.0).is_err());
        assert!(check_non_negative("k", f64::INFINITY).is_err());
    }
}
