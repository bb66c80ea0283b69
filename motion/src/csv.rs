//! Trajectory CSV: the plain format of `snapcell dmp` (issue 8, item 4).
//!
//! ```text
//! q0,q1,q2
//! 0.0,-0.5,0.0
//! 0.0012,-0.4991,0.0003
//! ```
//!
//! A header row of column names, then one row per 4 ms sample ([`crate::DT`]),
//! one column per dimension, 1..=[`MAX_COLUMNS`] columns. Rows are counted
//! from 0, the header excluded (row 0 is the file's second line); columns
//! from 0. Values are decimal numbers as Rust's `f64` parser reads them and
//! must be finite. Surrounding spaces and `\r\n` line ends are accepted;
//! empty lines at the end of the file are ignored, an empty line between
//! rows is an error (it would shift every row after it). There is no
//! quoting: a name holds no comma.
//!
//! Every error names the file and, where it has them, the row and the column
//! (index and name), e.g. `demo.csv: row 12 (line 14), column 3 ('q3'):
//! not finite: 'inf'`. [`write`] writes the same format, each `f64` in its
//! shortest form that reads back to the same value.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Columns a trajectory may have (a 7-joint arm).
pub const MAX_COLUMNS: usize = crate::MAX_JOINTS;

/// Longest column name accepted.
pub const MAX_NAME_LEN: usize = 64;

/// Largest file [`load`] reads (64 MiB: 7 columns of about 20 characters at
/// 250 Hz for over an hour).
pub const MAX_FILE_BYTES: u64 = 64 << 20;

/// A trajectory read from or written to CSV: named columns, row-major values.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Column names, one per dimension.
    pub columns: Vec<String>,
    /// Values, row-major: `rows.len() == n_rows() * dims()`.
    pub rows: Vec<f64>,
}

impl Trajectory {
    /// A trajectory with columns `q0..q{dims-1}`.
    pub fn with_default_names(dims: usize, rows: Vec<f64>) -> Self {
        Self {
            columns: default_names(dims),
            rows,
        }
    }

    /// Number of dimensions (columns).
    pub fn dims(&self) -> usize {
        self.columns.len()
    }

    /// Number of rows (samples).
    pub fn n_rows(&self) -> usize {
        self.rows.len().checked_div(self.dims()).unwrap_or(0)
    }

    /// Row `k` (panics when out of range).
    pub fn row(&self, k: usize) -> &[f64] {
        let d = self.dims();
        &self.rows[k * d..(k + 1) * d]
    }

    /// Refuses a trajectory with fewer than `min` rows, saying what they are
    /// needed for (`path` names the file in the error).
    pub fn require_rows(
        &self,
        path: &Path,
        min: usize,
        what: &'static str,
    ) -> Result<(), CsvError> {
        let n = self.n_rows();
        if n < min {
            return Err(CsvError {
                path: path.to_path_buf(),
                row: Some(n),
                line: None,
                column: None,
                problem: CsvProblem::TooFewRows {
                    found: n,
                    needed: min,
                    what,
                },
            });
        }
        Ok(())
    }
}

/// Column names `q0`, `q1`, ... (what the library and `rollout` write).
pub fn default_names(dims: usize) -> Vec<String> {
    (0..dims).map(|j| format!("q{j}")).collect()
}

/// What is wrong (the position is in [`CsvError`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CsvProblem {
    /// The file could not be read or written.
    #[error("{action}: {message}")]
    Io {
        /// What was being done.
        action: &'static str,
        /// The OS error.
        message: String,
    },
    /// The file is empty: not even a header.
    #[error("empty file: expected a header row of column names, then one row per 4 ms sample")]
    Empty,
    /// A header but no data row.
    #[error("no data rows after the header")]
    NoRows,
    /// Fewer rows than the use needs.
    #[error("{found} rows, at least {needed} are needed {what}")]
    TooFewRows {
        /// Rows in the file.
        found: usize,
        /// Rows needed.
        needed: usize,
        /// What for (e.g. "to fit a DMP").
        what: &'static str,
    },
    /// More columns than [`MAX_COLUMNS`].
    #[error("{found} columns, at most {max} are supported")]
    TooManyColumns {
        /// Columns in the header.
        found: usize,
        /// The limit.
        max: usize,
    },
    /// An empty header name.
    #[error("empty column name")]
    EmptyName,
    /// A header name used twice.
    #[error("duplicate column name (also column {first})")]
    DuplicateName {
        /// The earlier column of that name.
        first: usize,
    },
    /// A header name too long or with characters that cannot be written back.
    #[error("bad column name: {0}")]
    BadName(String),
    /// A row with another number of values than the header.
    #[error("{found} values, the header has {expected} columns")]
    ColumnCount {
        /// Values in the row.
        found: usize,
        /// Columns of the header.
        expected: usize,
    },
    /// A value that is not a number.
    #[error("not a number: '{0}'")]
    NotNumber(String),
    /// NaN or infinity.
    #[error("not finite: '{0}'")]
    NotFinite(String),
    /// A required column is not in the header.
    #[error("no column '{0}' in the header")]
    MissingColumn(String),
}

/// A trajectory CSV could not be read or written: the file, the position
/// (row counted from 0 without the header, the line of the file, the column
/// with its name) and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}", self.render())]
pub struct CsvError {
    /// The file.
    pub path: PathBuf,
    /// Data row (from 0, header excluded), when the problem has one.
    pub row: Option<usize>,
    /// Line of the file (from 1), when the problem has one.
    pub line: Option<u32>,
    /// Column index and name, when the problem has one.
    pub column: Option<(usize, String)>,
    /// What is wrong.
    pub problem: CsvProblem,
}

impl CsvError {
    fn render(&self) -> String {
        let mut pos = String::new();
        match (self.row, self.line) {
            (Some(r), Some(l)) => {
                let _ = write!(pos, "row {r} (line {l})");
            }
            (Some(r), None) => {
                let _ = write!(pos, "row {r}");
            }
            (None, Some(1)) => pos.push_str("header (line 1)"),
            (None, Some(l)) => {
                let _ = write!(pos, "line {l}");
            }
            (None, None) => {}
        }
        if let Some((c, name)) = &self.column {
            if !pos.is_empty() {
                pos.push_str(", ");
            }
            if name.is_empty() {
                let _ = write!(pos, "column {c}");
            } else {
                let _ = write!(pos, "column {c} ('{name}')");
            }
        }
        if pos.is_empty() {
            format!("{}: {}", self.path.display(), self.problem)
        } else {
            format!("{}: {pos}: {}", self.path.display(), self.problem)
        }
    }
}

/// Options of [`parse_with`].
#[derive(Debug, Clone, Copy)]
pub struct ParseOptions {
    /// Most columns accepted (a sim CSV has more than a trajectory).
    pub max_columns: usize,
}

impl Default for ParseOptions {
    fn default() -> Self {
        Self {
            max_columns: MAX_COLUMNS,
        }
    }
}

/// Parses a trajectory CSV read from `path` (named in errors).
pub fn parse(text: &str, path: &Path) -> Result<Trajectory, CsvError> {
    parse_with(text, path, ParseOptions::default())
}

/// Parses a CSV of the same format with other limits.
pub fn parse_with(text: &str, path: &Path, opts: ParseOptions) -> Result<Trajectory, CsvError> {
    let err = |row, line, column, problem| CsvError {
        path: path.to_path_buf(),
        row,
        line,
        column,
        problem,
    };
    let mut lines: Vec<&str> = text.split('\n').collect();
    // Empty lines at the end (including the one after the final newline).
    while lines
        .last()
        .is_some_and(|l| l.trim_end_matches('\r').trim().is_empty())
    {
        lines.pop();
    }
    let Some(header) = lines.first() else {
        return Err(err(None, None, None, CsvProblem::Empty));
    };
    let header = header.trim_end_matches('\r');
    let header = header.strip_prefix('\u{feff}').unwrap_or(header);
    let columns: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
    if columns.len() > opts.max_columns {
        return Err(err(
            None,
            Some(1),
            None,
            CsvProblem::TooManyColumns {
                found: columns.len(),
                max: opts.max_columns,
            },
        ));
    }
    for (c, name) in columns.iter().enumerate() {
        if name.is_empty() {
            return Err(err(
                None,
                Some(1),
                Some((c, String::new())),
                CsvProblem::EmptyName,
            ));
        }
        check_name(name).map_err(|m| {
            err(
                None,
                Some(1),
                Some((c, String::new())),
                CsvProblem::BadName(m),
            )
        })?;
        if let Some(first) = columns[..c].iter().position(|n| n == name) {
            return Err(err(
                None,
                Some(1),
                Some((c, name.clone())),
                CsvProblem::DuplicateName { first },
            ));
        }
    }
    let d = columns.len();
    if lines.len() < 2 {
        return Err(err(None, None, None, CsvProblem::NoRows));
    }
    let mut rows = Vec::with_capacity((lines.len() - 1) * d);
    for (r, l) in lines[1..].iter().enumerate() {
        let line = u32::try_from(r + 2).unwrap_or(u32::MAX);
        let l = l.trim_end_matches('\r');
        let fields: Vec<&str> = if l.trim().is_empty() {
            Vec::new()
        } else {
            l.split(',').collect()
        };
        if fields.len() != d {
            return Err(err(
                Some(r),
                Some(line),
                None,
                CsvProblem::ColumnCount {
                    found: fields.len(),
                    expected: d,
                },
            ));
        }
        for (c, f) in fields.iter().enumerate() {
            let f = f.trim();
            let col = Some((c, columns[c].clone()));
            match f.parse::<f64>() {
                Ok(v) if v.is_finite() => rows.push(v),
                Ok(_) => {
                    return Err(err(
                        Some(r),
                        Some(line),
                        col,
                        CsvProblem::NotFinite(short(f)),
                    ));
                }
                Err(_) => {
                    return Err(err(
                        Some(r),
                        Some(line),
                        col,
                        CsvProblem::NotNumber(short(f)),
                    ));
                }
            }
        }
    }
    Ok(Trajectory { columns, rows })
}

fn short(s: &str) -> String {
    if s.chars().count() > 40 {
        format!("{}...", s.chars().take(40).collect::<String>())
    } else {
        s.to_string()
    }
}

fn check_name(name: &str) -> Result<(), String> {
    if name.len() > MAX_NAME_LEN {
        return Err(format!("{} bytes, at most {MAX_NAME_LEN}", name.len()));
    }
    if let Some(ch) = name.chars().find(|c| c.is_control() || *c == '"') {
        return Err(format!("contains {ch:?}"));
    }
    Ok(())
}

/// Reads and parses a trajectory CSV (at most [`MAX_FILE_BYTES`]).
pub fn load(path: &Path) -> Result<Trajectory, CsvError> {
    load_with(path, ParseOptions::default())
}

/// Reads and parses a CSV of the same format with other limits.
pub fn load_with(path: &Path, opts: ParseOptions) -> Result<Trajectory, CsvError> {
    let io = |action, e: std::io::Error| CsvError {
        path: path.to_path_buf(),
        row: None,
        line: None,
        column: None,
        problem: CsvProblem::Io {
            action,
            message: e.to_string(),
        },
    };
    let meta = std::fs::metadata(path).map_err(|e| io("cannot read", e))?;
    if !meta.is_file() {
        return Err(io(
            "cannot read",
            std::io::Error::new(std::io::ErrorKind::InvalidInput, "not a regular file"),
        ));
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(io(
            "cannot read",
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("{} bytes, at most {MAX_FILE_BYTES}", meta.len()),
            ),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| io("cannot read", e))?;
    let text = String::from_utf8(bytes).map_err(|e| {
        io(
            "cannot read",
            std::io::Error::new(
                std::io::ErrorKind::InvalidData,
                format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
            ),
        )
    })?;
    parse_with(&text, path, opts)
}

/// Picks the named columns of `t`, in that order (e.g. `y_a` of a sim CSV);
/// `path` names the file in the error.
pub fn select(t: &Trajectory, path: &Path, names: &[&str]) -> Result<Trajectory, CsvError> {
    let mut idx = Vec::with_capacity(names.len());
    for n in names {
        match t.columns.iter().position(|c| c == n) {
            Some(i) => idx.push(i),
            None => {
                return Err(CsvError {
                    path: path.to_path_buf(),
                    row: None,
                    line: Some(1),
                    column: None,
                    problem: CsvProblem::MissingColumn(n.to_string()),
                });
            }
        }
    }
    let mut rows = Vec::with_capacity(t.n_rows() * idx.len());
    for k in 0..t.n_rows() {
        let r = t.row(k);
        rows.extend(idx.iter().map(|&i| r[i]));
    }
    Ok(Trajectory {
        columns: names.iter().map(|s| s.to_string()).collect(),
        rows,
    })
}

/// The CSV text of `t` (header, then one line per row; each value in the
/// shortest form that parses back to the same `f64`).
pub fn to_string(t: &Trajectory) -> String {
    let d = t.dims().max(1);
    let mut s = String::with_capacity(t.rows.len() * 20 + 64);
    s.push_str(&t.columns.join(","));
    s.push('\n');
    for row in t.rows.chunks(d) {
        for (i, v) in row.iter().enumerate() {
            if i > 0 {
                s.push(',');
            }
            let _ = write!(s, "{v:?}");
        }
        s.push('\n');
    }
    s
}

/// Checks that `t` can be written and read back: 1..=[`MAX_COLUMNS`] valid,
/// distinct names, a whole number of rows, at least one, all finite.
pub fn check(t: &Trajectory, path: &Path) -> Result<(), CsvError> {
    let text_err = |row, column, problem| CsvError {
        path: path.to_path_buf(),
        row,
        line: None,
        column,
        problem,
    };
    let d = t.dims();
    if d == 0 {
        return Err(text_err(None, None, CsvProblem::Empty));
    }
    if d > MAX_COLUMNS {
        return Err(text_err(
            None,
            None,
            CsvProblem::TooManyColumns {
                found: d,
                max: MAX_COLUMNS,
            },
        ));
    }
    for (c, name) in t.columns.iter().enumerate() {
        if name.trim().is_empty() || name.trim() != name || name.contains(',') {
            return Err(text_err(
                None,
                Some((c, name.clone())),
                CsvProblem::BadName("empty, padded or with a comma".into()),
            ));
        }
        check_name(name)
            .map_err(|m| text_err(None, Some((c, name.clone())), CsvProblem::BadName(m)))?;
        if let Some(first) = t.columns[..c].iter().position(|n| n == name) {
            return Err(text_err(
                None,
                Some((c, name.clone())),
                CsvProblem::DuplicateName { first },
            ));
        }
    }
    if t.rows.is_empty() {
        return Err(text_err(None, None, CsvProblem::NoRows));
    }
    if !t.rows.len().is_multiple_of(d) {
        return Err(text_err(
            Some(t.rows.len() / d),
            None,
            CsvProblem::ColumnCount {
                found: t.rows.len() % d,
                expected: d,
            },
        ));
    }
    if let Some(i) = t.rows.iter().position(|v| !v.is_finite()) {
        return Err(text_err(
            Some(i / d),
            Some((i % d, t.columns[i % d].clone())),
            CsvProblem::NotFinite(format!("{:?}", t.rows[i])),
        ));
    }
    Ok(())
}

/// Writes `t` to `path` atomically (a temporary file in the same directory,
/// synced, then renamed over `path`). Refuses what [`check`] refuses.
pub fn write(path: &Path, t: &Trajectory) -> Result<(), CsvError> {
    check(t, path)?;
    let io = |action, e: std::io::Error| CsvError {
        path: path.to_path_buf(),
        row: None,
        line: None,
        column: None,
        problem: CsvProblem::Io {
            action,
            message: e.to_string(),
        },
    };
    crate::library::write_file_atomic(path, to_string(t).as_bytes(), true)
        .map_err(|(action, e)| io(action, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("t.csv")
    }

    fn refuse(text: &str) -> CsvError {
        parse(text, p()).unwrap_err()
    }

    #[test]
    fn parses_and_round_trips() {
        let t = parse("q0, q1\r\n1.5,-2\n3e-3 , 4\n\n", p()).unwrap();
        assert_eq!(t.columns, ["q0", "q1"]);
        assert_eq!(t.rows, [1.5, -2.0, 0.003, 4.0]);
        assert_eq!((t.dims(), t.n_rows()), (2, 2));
        let vals = vec![0.1, 1e-300, -1.0 / 3.0, 12_345.678_901_234_567, 5e300, 0.0];
        let t = Trajectory::with_default_names(3, vals.clone());
        let back = parse(&to_string(&t), p()).unwrap();
        assert_eq!(back, t);
        for (a, b) in back.rows.iter().zip(&vals) {
            assert_eq!(a.to_bits(), b.to_bits());
        }
    }

    #[test]
    fn every_error_names_file_row_and_column() {
        let e = refuse("");
        assert_eq!(e.problem, CsvProblem::Empty);
        assert!(e.to_string().starts_with("t.csv: empty file"), "{e}");
        assert_eq!(refuse("\n\n").problem, CsvProblem::Empty);

        let e = refuse("q0,q1\n");
        assert_eq!(e.problem, CsvProblem::NoRows);
        assert_eq!(e.to_string(), "t.csv: no data rows after the header");

        let e = refuse("a,b\n1,2\n3,inf\n");
        assert_eq!((e.row, e.line), (Some(1), Some(3)));
        assert_eq!(e.column, Some((1, "b".into())));
        assert_eq!(
            e.to_string(),
            "t.csv: row 1 (line 3), column 1 ('b'): not finite: 'inf'"
        );
        let e = refuse("a\n1\nNaN\n");
        assert_eq!(e.problem, CsvProblem::NotFinite("NaN".into()));
        assert_eq!(e.row, Some(1));

        let e = refuse("a,b\n1,2\n3,4\n5,x7\n");
        assert_eq!(
            e.to_string(),
            "t.csv: row 2 (line 4), column 1 ('b'): not a number: 'x7'"
        );
        let e = refuse("a,b\n1,\n");
        assert_eq!(e.problem, CsvProblem::NotNumber(String::new()));
        assert_eq!(e.column, Some((1, "b".into())));

        let e = refuse("a,b\n1,2\n3\n");
        assert_eq!(
            e.to_string(),
            "t.csv: row 1 (line 3): 1 values, the header has 2 columns"
        );
        let e = refuse("a,b\n1,2\n\n3,4\n");
        assert_eq!(
            e.problem,
            CsvProblem::ColumnCount {
                found: 0,
                expected: 2
            }
        );
        assert_eq!(e.row, Some(1));
        let e = refuse("a,b\n1,2,3\n");
        assert_eq!((e.row, e.line), (Some(0), Some(2)));

        let e = refuse("a,b,c,d,e,f,g,h\n1,2,3,4,5,6,7,8\n");
        assert_eq!(
            e.to_string(),
            "t.csv: header (line 1): 8 columns, at most 7 are supported"
        );
        let e = refuse("a,,c\n1,2,3\n");
        assert_eq!(
            e.to_string(),
            "t.csv: header (line 1), column 1: empty column name"
        );
        let e = refuse("a,b,a\n1,2,3\n");
        assert_eq!(
            e.to_string(),
            "t.csv: header (line 1), column 2 ('a'): duplicate column name (also column 0)"
        );

        let t = parse("a\n1\n2\n", p()).unwrap();
        let e = t.require_rows(p(), 3, "to fit a DMP").unwrap_err();
        assert_eq!(
            e.to_string(),
            "t.csv: row 2: 2 rows, at least 3 are needed to fit a DMP"
        );
        assert!(t.require_rows(p(), 2, "x").is_ok());
    }

    #[test]
    fn select_and_more_columns() {
        let text = "t,y_a,y_c,y_u,a,b,c,d\n0.004,1,2,3,4,5,6,7\n0.008,1.5,2,3,4,5,6,7\n";
        assert!(matches!(
            refuse(text).problem,
            CsvProblem::TooManyColumns { found: 8, .. }
        ));
        let t = parse_with(text, p(), ParseOptions { max_columns: 64 }).unwrap();
        let y = select(&t, p(), &["y_a"]).unwrap();
        assert_eq!(y.rows, [1.0, 1.5]);
        let e = select(&t, p(), &["y_b"]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "t.csv: header (line 1): no column 'y_b' in the header"
        );
    }

    #[test]
    fn the_writer_refuses_what_cannot_be_read_back() {
        let mut t = Trajectory::with_default_names(2, vec![1.0, 2.0, f64::NAN, 3.0]);
        let e = check(&t, p()).unwrap_err();
        assert_eq!((e.row, e.column.clone()), (Some(1), Some((0, "q0".into()))));
        t.rows = vec![1.0, 2.0, 3.0];
        assert!(matches!(
            check(&t, p()).unwrap_err().problem,
            CsvProblem::ColumnCount { .. }
        ));
        t.rows.clear();
        assert_eq!(check(&t, p()).unwrap_err().problem, CsvProblem::NoRows);
        let t = Trajectory {
            columns: vec!["a".into(), "a".into()],
            rows: vec![1.0, 2.0],
        };
        assert!(matches!(
            check(&t, p()).unwrap_err().problem,
            CsvProblem::DuplicateName { first: 0 }
        ));
    }

    #[test]
    fn write_and_load_a_file() {
        let d = std::env::temp_dir().join(format!("motion-csv-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        let path = d.join("x.csv");
        let t = Trajectory::with_default_names(7, (0..70).map(|i| i as f64 * 0.1).collect());
        write(&path, &t).unwrap();
        assert_eq!(load(&path).unwrap(), t);
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        let e = load(&d.join("missing.csv")).unwrap_err();
        assert!(e.to_string().contains("missing.csv: cannot read"), "{e}");
        std::fs::remove_dir_all(&d).unwrap();
    }
}
