//! DMP files: JSON documents with a schema version, validated on load and
//! written atomically on save.
//!
//! ```json
//! { "schema_version": 1, "name": "pick", "description": "", "created_at":
//!   "2026-01-02T03:04:05Z", "parent": null, "joints": 1, "tau": 1.4,
//!   "start": [0.0], "goal": [0.58], "weights": [[...15 numbers...]],
//!   "params": { "alpha_z": 25.0, "beta_z": 6.25, "alpha_x": 1.0, "n_basis": 15 } }
//! ```
//!
//! Schema version 2 adds the history of a DMP made from demonstrations
//! (Paper I): `demonstrations` (the library entries it was formed from),
//! `lambda` (the smoothing weight λ of the correction), `retained_until` (M,
//! the rows of the deficient trajectory kept). All three are optional and
//! written only when set; a version-1 file (without them) still loads, and
//! keeps its version when saved again. In version 2, `parent` and each
//! demonstration must be a library entry name
//! ([`crate::library::check_name`]), `created_at` an RFC 3339 time and the
//! description at most 4 KiB.
//!
//! Every load error names the file and the field, e.g.
//! `dmp file 'x.json': field 'weights[2][5]': not finite`. JSON has no NaN or
//! infinity: a non-finite number reaches a file either as a literal too large
//! for f64 (e.g. `1e999`, which the parser rejects as out of range) or as
//! `null` (what serde_json and many other writers emit for NaN/inf); both are
//! reported as "not finite". [`DmpFile::save`] refuses non-finite values
//! instead of writing `null`.

use std::io::Write;
use std::path::{Path, PathBuf};

use crate::MAX_JOINTS;
use crate::dmp::{Dmp, DmpError, DmpParams, MAX_BASIS};

/// The schema version this crate writes ([`DmpFile::from_dmp`]).
pub const SCHEMA_VERSION: u32 = 2;

/// The schema versions this crate reads.
pub const READABLE_VERSIONS: [u32; 2] = [1, 2];

/// Largest `retained_until` accepted (rows; an hour at 250 Hz is 900 000).
pub const MAX_RETAINED_ROWS: usize = 100_000_000;

/// The on-disk document.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpFile {
    /// Must equal [`SCHEMA_VERSION`].
    pub schema_version: u32,
    /// Human name / id of the primitive.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Creation time, RFC 3339 (see [`rfc3339_utc`]).
    pub created_at: String,
    /// Name/id of the primitive this one was derived from (e.g. corrected).
    #[serde(default)]
    pub parent: Option<String>,
    /// Number of joints.
    pub joints: usize,
    /// Time constant τ, s.
    pub tau: f64,
    /// Start y₀ per joint.
    pub start: Vec<f64>,
    /// Goal g per joint.
    pub goal: Vec<f64>,
    /// Weights per joint (`joints` rows of `params.n_basis`).
    pub weights: Vec<Vec<f64>>,
    /// DMP constants.
    pub params: DmpParams,
    /// The library demonstrations this DMP was formed from (schema 2).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub demonstrations: Vec<String>,
    /// λ, the weight of ‖Δ²y_m‖ in the correction that formed it (schema 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lambda: Option<f64>,
    /// M, the rows of the deficient trajectory retained (schema 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub retained_until: Option<usize>,
}

/// What is wrong with a field.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Problem {
    /// The field is absent.
    #[error("missing")]
    Missing,
    /// Another schema version.
    #[error("unsupported schema version {found} (this build reads 1 and {SCHEMA_VERSION})")]
    UnsupportedVersion {
        /// Version in the file.
        found: String,
    },
    /// Joint count outside 1..=MAX_JOINTS or not the expected one.
    #[error("{found} joints{}", match expected { Some(e) => format!(", expected {e}"), None => format!(", supported 1..={MAX_JOINTS}") })]
    JointCount {
        /// Joint count in the file.
        found: usize,
        /// Joint count the caller expected.
        expected: Option<usize>,
    },
    /// NaN, infinity, a literal beyond f64 or `null` where a number belongs.
    #[error("not finite{0}")]
    NotFinite(String),
    /// An array of the wrong length.
    #[error("length {found}, expected {expected}")]
    Length {
        /// Length found.
        found: usize,
        /// Length required.
        expected: usize,
    },
    /// A value out of its allowed range.
    #[error("invalid: {0}")]
    Invalid(String),
    /// Malformed or truncated JSON, or a value of the wrong type.
    #[error("malformed: {0}")]
    Malformed(String),
}

/// A DMP file could not be read, validated or written.
#[derive(Debug, thiserror::Error)]
pub enum DmpFileError {
    /// The file could not be read or written.
    #[error("dmp file '{path}': {action}: {source}")]
    Io {
        /// File path.
        path: PathBuf,
        /// What was being done.
        action: &'static str,
        /// OS error.
        source: std::io::Error,
    },
    /// A field is missing, malformed or invalid.
    #[error("dmp file '{path}': field '{field}': {problem}")]
    Field {
        /// File path.
        path: PathBuf,
        /// Field path, e.g. `weights[2][5]`.
        field: String,
        /// What is wrong.
        problem: Problem,
    },
}

impl DmpFileError {
    /// The field named by the error, if any.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::Field { field, .. } => Some(field),
            Self::Io { .. } => None,
        }
    }
    /// The problem, if a field error.
    pub fn problem(&self) -> Option<&Problem> {
        match self {
            Self::Field { problem, .. } => Some(problem),
            Self::Io { .. } => None,
        }
    }
}

fn field_err(path: &Path, field: impl Into<String>, problem: Problem) -> DmpFileError {
    DmpFileError::Field {
        path: path.to_path_buf(),
        field: field.into(),
        problem,
    }
}

fn classify(msg: String) -> Problem {
    if msg.contains("number out of range") {
        Problem::NotFinite(format!(" (number beyond f64: {msg})"))
    } else if msg.contains("invalid type: null") {
        Problem::NotFinite(" (null where a number belongs, how JSON writers encode NaN/inf)".into())
    } else {
        Problem::Malformed(msg)
    }
}

fn path_field(p: &serde_path_to_error::Path) -> String {
    let s = p.to_string();
    if s == "." { "(document)".into() } else { s }
}

impl DmpFile {
    /// A document for `dmp` with the given metadata and the current schema.
    pub fn from_dmp(
        dmp: &Dmp,
        name: impl Into<String>,
        description: impl Into<String>,
        created_at: impl Into<String>,
        parent: Option<String>,
    ) -> Self {
        let n = dmp.n_joints();
        Self {
            schema_version: SCHEMA_VERSION,
            name: name.into(),
            description: description.into(),
            created_at: created_at.into(),
            parent,
            joints: n,
            tau: dmp.tau(),
            start: dmp.start()[..n].to_vec(),
            goal: dmp.goal()[..n].to_vec(),
            weights: (0..n).map(|j| dmp.weights(j).to_vec()).collect(),
            params: *dmp.params(),
            demonstrations: Vec::new(),
            lambda: None,
            retained_until: None,
        }
    }

    /// The document as pretty JSON with a final newline, validated first
    /// (`path` is only used in the messages).
    pub fn to_json(&self, path: &Path) -> Result<String, DmpFileError> {
        self.validate(path, None)?;
        let mut text = serde_json::to_string_pretty(self)
            .map_err(|e| field_err(path, "(document)", Problem::Malformed(e.to_string())))?;
        text.push('\n');
        Ok(text)
    }

    /// Checks the document as [`load_file`] does; `path` is only used in
    /// the messages.
    pub fn validate(
        &self,
        path: &Path,
        expected_joints: Option<usize>,
    ) -> Result<(), DmpFileError> {
        let fe = |field: String, problem| Err(field_err(path, field, problem));
        if !READABLE_VERSIONS.contains(&self.schema_version) {
            return fe(
                "schema_version".into(),
                Problem::UnsupportedVersion {
                    found: self.schema_version.to_string(),
                },
            );
        }
        if self.name.trim().is_empty() {
            return fe("name".into(), Problem::Invalid("empty".into()));
        }
        if self.created_at.trim().is_empty() {
            return fe("created_at".into(), Problem::Invalid("empty".into()));
        }
        self.validate_history(path)?;
        let n = self.joints;
        if !(1..=MAX_JOINTS).contains(&n) {
            return fe(
                "joints".into(),
                Problem::JointCount {
                    found: n,
                    expected: None,
                },
            );
        }
        if let Some(e) = expected_joints
            && e != n
        {
            return fe(
                "joints".into(),
                Problem::JointCount {
                    found: n,
                    expected: Some(e),
                },
            );
        }
        let p = &self.params;
        for (name, v) in [
            ("params.alpha_z", p.alpha_z),
            ("params.beta_z", p.beta_z),
            ("params.alpha_x", p.alpha_x),
            ("tau", self.tau),
        ] {
            if !v.is_finite() {
                return fe(name.into(), Problem::NotFinite(String::new()));
            }
            if v <= 0.0 {
                return fe(name.into(), Problem::Invalid(format!("{v} is not > 0")));
            }
        }
        if !(2..=MAX_BASIS).contains(&p.n_basis) {
            return fe(
                "params.n_basis".into(),
                Problem::Invalid(format!("{} is not in 2..={MAX_BASIS}", p.n_basis)),
            );
        }
        for (name, v) in [("start", &self.start), ("goal", &self.goal)] {
            if v.len() != n {
                return fe(
                    name.into(),
                    Problem::Length {
                        found: v.len(),
                        expected: n,
                    },
                );
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return fe(format!("{name}[{i}]"), Problem::NotFinite(String::new()));
            }
        }
        if self.weights.len() != n {
            return fe(
                "weights".into(),
                Problem::Length {
                    found: self.weights.len(),
                    expected: n,
                },
            );
        }
        for (j, row) in self.weights.iter().enumerate() {
            if row.len() != p.n_basis {
                return fe(
                    format!("weights[{j}]"),
                    Problem::Length {
                        found: row.len(),
                        expected: p.n_basis,
                    },
                );
            }
            if let Some(i) = row.iter().position(|x| !x.is_finite()) {
                return fe(
                    format!("weights[{j}][{i}]"),
                    Problem::NotFinite(String::new()),
                );
            }
        }
        Ok(())
    }

    fn validate_history(&self, path: &Path) -> Result<(), DmpFileError> {
        let fe = |field: String, problem| Err(field_err(path, field, problem));
        if self.schema_version < 2 {
            let set = [
                ("demonstrations", !self.demonstrations.is_empty()),
                ("lambda", self.lambda.is_some()),
                ("retained_until", self.retained_until.is_some()),
            ];
            if let Some((name, _)) = set.iter().find(|(_, s)| *s) {
                return fe(
                    (*name).into(),
                    Problem::Invalid(format!(
                        "not in schema version {} (set schema_version to {SCHEMA_VERSION})",
                        self.schema_version
                    )),
                );
            }
            return Ok(());
        }
        let invalid = |m: String| Problem::Invalid(m);
        if let Err(m) = crate::library::check_rfc3339(&self.created_at) {
            return fe("created_at".into(), invalid(m));
        }
        if let Err(m) = crate::library::check_text(&self.description) {
            return fe("description".into(), invalid(m));
        }
        if let Some(p) = &self.parent
            && let Err(e) = crate::library::check_name(p)
        {
            return fe("parent".into(), invalid(e.to_string()));
        }
        for (i, d) in self.demonstrations.iter().enumerate() {
            if let Err(e) = crate::library::check_name(d) {
                return fe(format!("demonstrations[{i}]"), invalid(e.to_string()));
            }
            if let Some(first) = self.demonstrations[..i].iter().position(|x| x == d) {
                return fe(
                    format!("demonstrations[{i}]"),
                    invalid(format!("'{d}' again (also demonstrations[{first}])")),
                );
            }
        }
        if let Some(l) = self.lambda {
            if !l.is_finite() {
                return fe("lambda".into(), Problem::NotFinite(String::new()));
            }
            if l < 0.0 {
                return fe("lambda".into(), invalid(format!("{l} is not >= 0")));
            }
        }
        if let Some(m) = self.retained_until
            && m > MAX_RETAINED_ROWS
        {
            return fe(
                "retained_until".into(),
                invalid(format!("{m} is not in 0..={MAX_RETAINED_ROWS}")),
            );
        }
        Ok(())
    }

    /// The DMP described by a validated document.
    pub fn to_dmp(&self) -> Result<Dmp, DmpError> {
        let rows: Vec<&[f64]> = self.weights.iter().map(|r| r.as_slice()).collect();
        Dmp::new(self.params, self.tau, &self.start, &self.goal, &rows)
    }

    /// Writes the document atomically: it is validated, serialised to a
    /// temporary file in the same directory, flushed to disk and renamed over
    /// `path`, so `path` holds either the old or the new complete document.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), DmpFileError> {
        let path = path.as_ref();
        let text = self.to_json(path)?;
        let dir = match path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let file_name = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .ok_or_else(|| DmpFileError::Io {
                path: path.to_path_buf(),
                action: "save",
                source: std::io::Error::new(std::io::ErrorKind::InvalidInput, "no file name"),
            })?;
        let tmp = dir.join(format!(".{file_name}.tmp-{}", std::process::id()));
        let io = |action, source| DmpFileError::Io {
            path: path.to_path_buf(),
            action,
            source,
        };
        let result = (|| {
            let mut f = std::fs::File::create(&tmp).map_err(|e| io("create temporary file", e))?;
            f.write_all(text.as_bytes())
                .map_err(|e| io("write temporary file", e))?;
            f.sync_all().map_err(|e| io("sync temporary file", e))?;
            std::fs::rename(&tmp, path).map_err(|e| io("rename temporary file", e))
        })();
        if result.is_err() {
            let _ = std::fs::remove_file(&tmp);
            return result;
        }
        // Persist the rename itself (best effort: not all systems allow it).
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    }
}

/// Reads and validates a DMP file, keeping its metadata. With
/// `expected_joints`, a file with another joint count is refused.
pub fn load_file(
    path: impl AsRef<Path>,
    expected_joints: Option<usize>,
) -> Result<DmpFile, DmpFileError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| DmpFileError::Io {
        path: path.to_path_buf(),
        action: "cannot read",
        source,
    })?;
    parse_file(&text, path, expected_joints)
}

/// Parses and validates the text of a DMP file read from `path` (named in
/// errors). With `expected_joints`, a file with another joint count is refused.
pub fn parse_file(
    text: &str,
    path: impl AsRef<Path>,
    expected_joints: Option<usize>,
) -> Result<DmpFile, DmpFileError> {
    let path = path.as_ref();
    let doc: DmpFile = match serde_json::from_str::<serde_json::Value>(text) {
        Ok(v) => {
            // The version first, so a future schema is named as such rather
            // than as a puzzling field error.
            match v.get("schema_version") {
                None => return Err(field_err(path, "schema_version", Problem::Missing)),
                Some(sv)
                    if !sv
                        .as_u64()
                        .is_some_and(|v| READABLE_VERSIONS.iter().any(|&r| u64::from(r) == v)) =>
                {
                    return Err(field_err(
                        path,
                        "schema_version",
                        Problem::UnsupportedVersion {
                            found: sv.to_string(),
                        },
                    ));
                }
                Some(_) => {}
            }
            serde_path_to_error::deserialize(&v).map_err(|e| {
                let field = path_field(e.path());
                let msg = e.into_inner().to_string();
                if let Some(name) = msg
                    .strip_prefix("missing field `")
                    .and_then(|m| m.strip_suffix('`'))
                {
                    let field = if field == "(document)" {
                        name.to_string()
                    } else {
                        format!("{field}.{name}")
                    };
                    return field_err(path, field, Problem::Missing);
                }
                field_err(path, field, classify(msg))
            })?
        }
        Err(_) => {
            // Syntax error (truncated, bad literal): locate it with a
            // path-tracking pass over the text.
            let mut de = serde_json::Deserializer::from_str(text);
            match serde_path_to_error::deserialize::<_, DmpFile>(&mut de) {
                Err(e) => {
                    let field = path_field(e.path());
                    return Err(field_err(path, field, classify(e.into_inner().to_string())));
                }
                Ok(_) => {
                    return Err(field_err(
                        path,
                        "(document)",
                        Problem::Malformed("trailing characters after the document".into()),
                    ));
                }
            }
        }
    };
    doc.validate(path, expected_joints)?;
    Ok(doc)
}

/// Reads and validates a DMP file.
pub fn load(path: impl AsRef<Path>) -> Result<Dmp, DmpFileError> {
    load_expecting_opt(path.as_ref(), None)
}

/// Reads and validates a DMP file that must have `expected_joints` joints.
pub fn load_expecting(path: impl AsRef<Path>, expected_joints: usize) -> Result<Dmp, DmpFileError> {
    load_expecting_opt(path.as_ref(), Some(expected_joints))
}

fn load_expecting_opt(path: &Path, expected: Option<usize>) -> Result<Dmp, DmpFileError> {
    let doc = load_file(path, expected)?;
    doc.to_dmp()
        .map_err(|e| field_err(path, "(document)", Problem::Invalid(e.to_string())))
}

/// Parses the text of a DMP file read from `path` into a DMP that must have
/// `expected_joints` joints (as [`load_expecting`], for text already read).
pub fn parse_expecting(
    text: &str,
    path: impl AsRef<Path>,
    expected_joints: usize,
) -> Result<Dmp, DmpFileError> {
    let path = path.as_ref();
    let doc = parse_file(text, path, Some(expected_joints))?;
    doc.to_dmp()
        .map_err(|e| field_err(path, "(document)", Problem::Invalid(e.to_string())))
}

/// Formats unix seconds as an RFC 3339 UTC timestamp, e.g.
/// `1970-01-01T00:00:00Z` (for [`DmpFile::created_at`]; the caller owns
/// the clock).
pub fn rfc3339_utc(unix_seconds: i64) -> String {
    let days = unix_seconds.div_euclid(86_400);
    let secs = unix_seconds.rem_euclid(86_400);
    // Civil-from-days (H. Hinnant), proleptic Gregorian calendar.
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        secs / 3600,
        secs % 3600 / 60,
        secs % 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339() {
        assert_eq!(rfc3339_utc(0), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339_utc(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(rfc3339_utc(1_700_000_000), "2023-11-14T22:13:20Z");
        assert_eq!(rfc3339_utc(-1), "1969-12-31T23:59:59Z");
    }
}
