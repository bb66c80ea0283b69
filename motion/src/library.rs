//! The DMP library on disk (issue 8, item 3): a directory of named entries,
//! each a DMP (with its history) or a recorded demonstration.
//!
//! ```text
//! LIBRARY/
//!   reach/dmp.json                     a DMP: the DMP file of [`crate::file`]
//!   reach-fixed/dmp.json               parent "reach", demonstrations ["demo-1"], λ, M
//!   demo-1/demonstration.csv           a demonstration: the trajectory ([`crate::csv`], q0..)
//!   demo-1/demonstration.json          ... and its metadata (mark row, created_at, source)
//!   .tmp-4242-0-demo-2/                an entry being written (ignored; removed by the next open
//!                                      once process 4242 is gone)
//! ```
//!
//! **One name, one entry, one directory.** An entry is written complete in a
//! temporary directory of the library (each file synced, then the directory),
//! then renamed into place with `renameat2(RENAME_NOREPLACE)` and the library
//! directory synced. So an entry appears whole or not at all (a crash leaves
//! at most a `.tmp-` directory, which [`Library::list`] ignores and the next
//! [`Library::open`] removes once its writer is gone), and of two writers of
//! the same name exactly one wins: the other is refused with
//! [`LibraryError::Exists`] and the entry that exists is not touched. A DMP and
//! a demonstration share the namespace. On a file system without
//! `RENAME_NOREPLACE` a plain `rename` is used, which also refuses to replace
//! an entry (a non-empty directory).
//!
//! **Names**: 1..=[`MAX_NAME_LEN`] characters of `[A-Za-z0-9._-]`, not
//! starting with `.` or `-`, not ending in `.json` (so `ctl dmp run X` can tell
//! a file from an entry).
//!
//! **Removing** an entry renames it out of the way (`.rm-...`, atomic) and then
//! deletes it. Removing a DMP that is another's parent, or a demonstration a
//! DMP came from, is allowed: the child keeps the name, and
//! [`Library::lineage`] (`snapcell dmp show`) says the parent is gone.
//!
//! Where the library is: [`resolve_dir`].

use std::ffi::OsString;
use std::io::Write;
use std::os::unix::fs::DirBuilderExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use crate::csv::{self, CsvError, Trajectory};
use crate::file::{self, DmpFile, DmpFileError};

/// Longest entry name.
pub const MAX_NAME_LEN: usize = 64;

/// Longest `source` of a demonstration and `description` of a DMP written by
/// the library (bytes).
pub const MAX_TEXT_LEN: usize = 4096;

/// The file of a DMP entry.
pub const DMP_FILE: &str = "dmp.json";
/// The trajectory of a demonstration entry.
pub const DEMO_CSV: &str = "demonstration.csv";
/// The metadata of a demonstration entry.
pub const DEMO_META: &str = "demonstration.json";

/// Schema version of [`DEMO_META`].
pub const DEMO_SCHEMA_VERSION: u32 = 1;

const TMP_PREFIX: &str = ".tmp-";
const RM_PREFIX: &str = ".rm-";

/// A recorded demonstration: joint positions at 4 ms ([`crate::DT`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    /// Entry name (see the module's name rule).
    pub name: String,
    /// Joints (columns), 1..=7.
    pub dims: usize,
    /// Row-major `n × dims` joint positions, one row per 4 ms sample.
    pub rows: Vec<f64>,
    /// The row where the operator pressed "mark" (the start of the retained
    /// corrective part), if they did.
    pub mark_row: Option<usize>,
    /// Creation time, RFC 3339 ([`file::rfc3339_utc`]).
    pub created_at: String,
    /// Free text, e.g. "lead-through, instance X".
    pub source: String,
}

impl Demonstration {
    /// Number of rows (samples).
    pub fn n_rows(&self) -> usize {
        self.rows.len().checked_div(self.dims).unwrap_or(0)
    }

    /// The trajectory with columns `q0..`.
    pub fn trajectory(&self) -> Trajectory {
        Trajectory::with_default_names(self.dims, self.rows.clone())
    }
}

/// What an entry is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum EntryKind {
    /// A DMP.
    Dmp,
    /// A demonstration.
    Demonstration,
    /// A directory that cannot be read as either (the reason is in
    /// [`EntrySummary::problem`]).
    Unreadable,
}

impl std::fmt::Display for EntryKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Dmp => "dmp",
            Self::Demonstration => "demonstration",
            Self::Unreadable => "unreadable",
        })
    }
}

/// One line of [`Library::list`].
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct EntrySummary {
    /// Entry name.
    pub name: String,
    /// What it is.
    pub kind: EntryKind,
    /// Creation time (empty when unreadable).
    pub created_at: String,
    /// Joints.
    pub dims: usize,
    /// Samples of a demonstration.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rows: Option<usize>,
    /// The parent of a DMP.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub parent: Option<String>,
    /// A DMP's description or a demonstration's source.
    pub description: String,
    /// Why an entry is unreadable.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub problem: Option<String>,
}

/// A step of a DMP's parent chain ([`Library::lineage`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Ancestor {
    /// The parent is in the library.
    Present(Box<DmpFile>),
    /// The parent names no entry (removed, or never in this library).
    Missing(String),
    /// The parent is an entry but not a readable DMP.
    Unreadable(String, String),
    /// The chain comes back to a name already in it.
    Cycle(String),
}

/// A library operation failed.
#[derive(Debug, thiserror::Error)]
pub enum LibraryError {
    /// The name breaks the name rule.
    #[error("library entry name '{name}': {reason}")]
    BadName {
        /// The name given.
        name: String,
        /// Which rule.
        reason: String,
    },
    /// An entry of that name exists (nothing was written).
    #[error(
        "library entry '{name}' exists ({path}); a saved entry is never replaced: choose another name or remove it first"
    )]
    Exists {
        /// The name.
        name: String,
        /// The existing entry.
        path: PathBuf,
    },
    /// No entry of that name.
    #[error("no library entry '{name}' in {dir}")]
    NotFound {
        /// The name.
        name: String,
        /// The library directory.
        dir: PathBuf,
    },
    /// The entry is of another kind.
    #[error("library entry '{name}' is a {found}, not a {expected}")]
    WrongKind {
        /// The name.
        name: String,
        /// Kind asked for.
        expected: EntryKind,
        /// Kind found.
        found: EntryKind,
    },
    /// A file or directory operation failed.
    #[error("library '{path}': {action}: {source}")]
    Io {
        /// The path.
        path: PathBuf,
        /// What was being done.
        action: &'static str,
        /// The OS error.
        source: std::io::Error,
    },
    /// A DMP file is invalid.
    #[error(transparent)]
    Dmp(#[from] DmpFileError),
    /// A demonstration's trajectory is invalid.
    #[error(transparent)]
    Csv(#[from] CsvError),
    /// A demonstration's field is invalid.
    #[error("library entry '{path}': field '{field}': {message}")]
    Invalid {
        /// The entry's metadata file (or the entry name when saving).
        path: PathBuf,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// No library directory: none given and neither `XDG_DATA_HOME` nor `HOME` set.
    #[error(
        "no DMP library directory: pass --library DIR, set SNAPCELL_LIBRARY or library.dir in the cell config (XDG_DATA_HOME and HOME are unset)"
    )]
    NoDirectory,
}

/// Checks an entry name against the name rule.
pub fn check_name(name: &str) -> Result<(), LibraryError> {
    let bad = |reason: &str| {
        Err(LibraryError::BadName {
            name: name.chars().take(80).collect(),
            reason: reason.to_string(),
        })
    };
    if name.is_empty() {
        return bad("empty");
    }
    if name.len() > MAX_NAME_LEN {
        return bad(&format!(
            "{} characters, at most {MAX_NAME_LEN}",
            name.len()
        ));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-')))
    {
        return bad(&format!(
            "character {c:?} is not allowed (only A-Z a-z 0-9 . _ -)"
        ));
    }
    if name.starts_with('.') {
        return bad("starts with '.'");
    }
    if name.starts_with('-') {
        return bad("starts with '-'");
    }
    if name.ends_with(".json") {
        return bad("ends in '.json' (that names a file, not an entry)");
    }
    Ok(())
}

/// Where the library is: `cli` (`--library DIR`), else the environment's
/// `SNAPCELL_LIBRARY`, else `config` (the cell config's `library.dir`), else
/// `$XDG_DATA_HOME/snapcell/library`, else `~/.local/share/snapcell/library`.
pub fn resolve_dir(cli: Option<&Path>, config: Option<&Path>) -> Result<PathBuf, LibraryError> {
    resolve_dir_with(cli, config, &|k| std::env::var_os(k))
}

/// [`resolve_dir`] with the environment as a function (for tests).
pub fn resolve_dir_with(
    cli: Option<&Path>,
    config: Option<&Path>,
    env: &dyn Fn(&str) -> Option<OsString>,
) -> Result<PathBuf, LibraryError> {
    if let Some(d) = cli {
        return Ok(d.to_path_buf());
    }
    let set = |k: &str| env(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    if let Some(d) = set("SNAPCELL_LIBRARY") {
        return Ok(d);
    }
    if let Some(d) = config {
        return Ok(d.to_path_buf());
    }
    if let Some(d) = set("XDG_DATA_HOME").filter(|d| d.is_absolute()) {
        return Ok(d.join("snapcell").join("library"));
    }
    if let Some(h) = set("HOME") {
        return Ok(h.join(".local/share/snapcell/library"));
    }
    Err(LibraryError::NoDirectory)
}

/// A library directory.
#[derive(Debug, Clone)]
pub struct Library {
    dir: PathBuf,
}

static SEQ: AtomicU64 = AtomicU64::new(0);

fn io_err(path: &Path, action: &'static str) -> impl FnOnce(std::io::Error) -> LibraryError {
    let path = path.to_path_buf();
    move |source| LibraryError::Io {
        path,
        action,
        source,
    }
}

fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

/// Renames `from` to `to` unless `to` exists (`renameat2(RENAME_NOREPLACE)`;
/// where the file system does not support it, a plain rename, which refuses
/// to replace a non-empty directory). `Ok(false)`: `to` exists.
fn rename_noreplace(from: &Path, to: &Path) -> std::io::Result<bool> {
    use std::os::unix::ffi::OsStrExt;
    let cstr = |p: &Path| {
        std::ffi::CString::new(p.as_os_str().as_bytes())
            .map_err(|_| std::io::Error::new(std::io::ErrorKind::InvalidInput, "NUL in path"))
    };
    let (f, t) = (cstr(from)?, cstr(to)?);
    // SAFETY: two valid NUL-terminated paths; AT_FDCWD for relative ones.
    let rc = unsafe {
        libc::renameat2(
            libc::AT_FDCWD,
            f.as_ptr(),
            libc::AT_FDCWD,
            t.as_ptr(),
            libc::RENAME_NOREPLACE,
        )
    };
    if rc == 0 {
        return Ok(true);
    }
    let e = std::io::Error::last_os_error();
    match e.raw_os_error() {
        Some(libc::EEXIST) | Some(libc::ENOTEMPTY) => Ok(false),
        Some(libc::EINVAL) | Some(libc::ENOSYS) => {
            if std::fs::symlink_metadata(to).is_ok() {
                return Ok(false);
            }
            match std::fs::rename(from, to) {
                Ok(()) => Ok(true),
                Err(e)
                    if matches!(e.raw_os_error(), Some(libc::EEXIST) | Some(libc::ENOTEMPTY)) =>
                {
                    Ok(false)
                }
                Err(e) => Err(e),
            }
        }
        _ => Err(e),
    }
}

/// Writes `bytes` to `path` through a synced temporary file in the same
/// directory and a rename; with `replace` false an existing `path` is
/// refused (`AlreadyExists`). Syncs the directory (best effort). The error
/// says what was being done.
pub(crate) fn write_file_atomic(
    path: &Path,
    bytes: &[u8],
    replace: bool,
) -> Result<(), (&'static str, std::io::Error)> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or((
            "write",
            std::io::Error::new(std::io::ErrorKind::InvalidInput, "no file name"),
        ))?
        .to_string_lossy()
        .into_owned();
    let tmp = dir.join(format!(
        ".{name}.tmp-{}-{}",
        std::process::id(),
        SEQ.fetch_add(1, Ordering::Relaxed)
    ));
    let result = (|| {
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&tmp)
            .map_err(|e| ("create temporary file", e))?;
        f.write_all(bytes)
            .map_err(|e| ("write temporary file", e))?;
        f.sync_all().map_err(|e| ("sync temporary file", e))?;
        if replace {
            std::fs::rename(&tmp, path).map_err(|e| ("rename temporary file", e))
        } else {
            match rename_noreplace(&tmp, path) {
                Ok(true) => Ok(()),
                Ok(false) => Err((
                    "rename temporary file",
                    std::io::Error::new(std::io::ErrorKind::AlreadyExists, "exists"),
                )),
                Err(e) => Err(("rename temporary file", e)),
            }
        }
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
        return result;
    }
    let _ = sync_dir(&dir);
    Ok(())
}

/// The metadata file of a demonstration.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct DemoMeta {
    schema_version: u32,
    name: String,
    dims: usize,
    rows: usize,
    mark_row: Option<usize>,
    created_at: String,
    #[serde(default)]
    source: String,
}

fn pid_alive(pid: u32) -> bool {
    Path::new("/proc").join(pid.to_string()).exists()
}

/// The pid a `.tmp-PID-...` / `.rm-PID-...` leftover names.
fn leftover_pid(name: &str) -> Option<u32> {
    let rest = name
        .strip_prefix(TMP_PREFIX)
        .or_else(|| name.strip_prefix(RM_PREFIX))?;
    rest.split('-').next()?.parse().ok()
}

impl Library {
    /// Opens the library at `dir`, creating it (mode 0700, parents too) if
    /// missing, and removes the leftovers of writers that are gone.
    pub fn open(dir: &Path) -> Result<Library, LibraryError> {
        match std::fs::metadata(dir) {
            Ok(m) if m.is_dir() => {}
            Ok(_) => {
                return Err(LibraryError::Io {
                    path: dir.to_path_buf(),
                    action: "open",
                    source: std::io::Error::new(
                        std::io::ErrorKind::InvalidInput,
                        "not a directory",
                    ),
                });
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                std::fs::DirBuilder::new()
                    .recursive(true)
                    .mode(0o700)
                    .create(dir)
                    .map_err(io_err(dir, "create the directory"))?;
            }
            Err(e) => return Err(io_err(dir, "open")(e)),
        }
        let lib = Library {
            dir: dir.to_path_buf(),
        };
        lib.clean_leftovers()?;
        Ok(lib)
    }

    fn clean_leftovers(&self) -> Result<(), LibraryError> {
        let me = std::process::id();
        for e in std::fs::read_dir(&self.dir).map_err(io_err(&self.dir, "list"))? {
            let Ok(e) = e else { continue };
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(pid) = leftover_pid(&name)
                && pid != me
                && !pid_alive(pid)
            {
                let p = e.path();
                let _ = if p.is_dir() {
                    std::fs::remove_dir_all(&p)
                } else {
                    std::fs::remove_file(&p)
                };
            }
        }
        Ok(())
    }

    /// The library directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The directory of entry `name` (whether it exists or not).
    pub fn entry_path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }

    /// The DMP file of entry `name` (whether it exists or not).
    pub fn dmp_path(&self, name: &str) -> PathBuf {
        self.entry_path(name).join(DMP_FILE)
    }

    /// The DMP entry whose file `file` is (`LIBRARY/NAME/dmp.json`, the
    /// same file after resolving links), if it is one.
    pub fn entry_of(&self, file: &Path) -> Option<String> {
        let name = file.parent()?.file_name()?.to_str()?.to_string();
        let same = |a: &Path, b: &Path| match (a.canonicalize(), b.canonicalize()) {
            (Ok(x), Ok(y)) => x == y,
            _ => a == b,
        };
        (file.file_name()? == DMP_FILE
            && check_name(&name).is_ok()
            && same(file, &self.dmp_path(&name)))
        .then_some(name)
    }

    /// Whether an entry of that name exists (of either kind).
    pub fn contains(&self, name: &str) -> bool {
        check_name(name).is_ok() && std::fs::symlink_metadata(self.entry_path(name)).is_ok()
    }

    fn refuse_existing(&self, name: &str) -> Result<(), LibraryError> {
        let path = self.entry_path(name);
        if std::fs::symlink_metadata(&path).is_ok() {
            return Err(LibraryError::Exists {
                name: name.to_string(),
                path,
            });
        }
        Ok(())
    }

    /// Writes `files` as entry `name`: complete in a temporary directory,
    /// then renamed into place unless the name exists.
    fn commit(&self, name: &str, files: &[(&str, Vec<u8>)]) -> Result<PathBuf, LibraryError> {
        self.refuse_existing(name)?;
        let tmp = self.dir.join(format!(
            "{TMP_PREFIX}{}-{}-{name}",
            std::process::id(),
            SEQ.fetch_add(1, Ordering::Relaxed)
        ));
        let target = self.entry_path(name);
        let result = (|| {
            std::fs::DirBuilder::new()
                .mode(0o700)
                .create(&tmp)
                .map_err(io_err(&tmp, "create a temporary directory"))?;
            for (file, bytes) in files {
                let p = tmp.join(file);
                let mut f = std::fs::OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(&p)
                    .map_err(io_err(&p, "create"))?;
                f.write_all(bytes).map_err(io_err(&p, "write"))?;
                f.sync_all().map_err(io_err(&p, "sync"))?;
            }
            sync_dir(&tmp).map_err(io_err(&tmp, "sync"))?;
            if !rename_noreplace(&tmp, &target).map_err(io_err(&target, "rename into place"))? {
                return Err(LibraryError::Exists {
                    name: name.to_string(),
                    path: target.clone(),
                });
            }
            Ok(())
        })();
        if let Err(e) = result {
            let _ = std::fs::remove_dir_all(&tmp);
            return Err(e);
        }
        sync_dir(&self.dir).map_err(io_err(&self.dir, "sync"))?;
        Ok(target)
    }

    /// Stores a demonstration (the trajectory as CSV with columns `q0..`
    /// and its metadata, as one entry) and returns the entry's directory. Refuses a bad name, an existing
    /// name and an invalid demonstration; nothing is written then.
    pub fn save_demonstration(&self, d: &Demonstration) -> Result<PathBuf, LibraryError> {
        check_name(&d.name)?;
        self.refuse_existing(&d.name)?;
        let at = self.entry_path(&d.name).join(DEMO_META);
        let inv = |field: &str, message: String| LibraryError::Invalid {
            path: at.clone(),
            field: field.into(),
            message,
        };
        if !(1..=csv::MAX_COLUMNS).contains(&d.dims) {
            return Err(inv(
                "dims",
                format!("{} is not in 1..={}", d.dims, csv::MAX_COLUMNS),
            ));
        }
        let traj = d.trajectory();
        csv::check(&traj, &self.entry_path(&d.name).join(DEMO_CSV))?;
        let n = traj.n_rows();
        if let Some(m) = d.mark_row
            && m >= n
        {
            return Err(inv(
                "mark_row",
                format!("{m} is not a row of the trajectory (0..{n})"),
            ));
        }
        check_rfc3339(&d.created_at).map_err(|m| inv("created_at", m))?;
        check_text(&d.source).map_err(|m| inv("source", m))?;
        let meta = DemoMeta {
            schema_version: DEMO_SCHEMA_VERSION,
            name: d.name.clone(),
            dims: d.dims,
            rows: n,
            mark_row: d.mark_row,
            created_at: d.created_at.clone(),
            source: d.source.clone(),
        };
        let mut json = serde_json::to_string_pretty(&meta).expect("plain data serialises");
        json.push('\n');
        self.commit(
            &d.name,
            &[
                (DEMO_CSV, csv::to_string(&traj).into_bytes()),
                (DEMO_META, json.into_bytes()),
            ],
        )
    }

    fn kind_of(&self, name: &str) -> Result<EntryKind, LibraryError> {
        check_name(name)?;
        let p = self.entry_path(name);
        match std::fs::metadata(&p) {
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Err(LibraryError::NotFound {
                name: name.into(),
                dir: self.dir.clone(),
            }),
            Err(e) => Err(io_err(&p, "open")(e)),
            Ok(m) if !m.is_dir() => Ok(EntryKind::Unreadable),
            Ok(_) => Ok(if p.join(DMP_FILE).exists() {
                EntryKind::Dmp
            } else if p.join(DEMO_META).exists() {
                EntryKind::Demonstration
            } else {
                EntryKind::Unreadable
            }),
        }
    }

    /// Reads demonstration `name` (both files, checked against each other).
    pub fn demonstration(&self, name: &str) -> Result<Demonstration, LibraryError> {
        let kind = self.kind_of(name)?;
        if kind != EntryKind::Demonstration {
            return Err(LibraryError::WrongKind {
                name: name.into(),
                expected: EntryKind::Demonstration,
                found: kind,
            });
        }
        let meta = self.demo_meta(name)?;
        let mp = self.entry_path(name).join(DEMO_META);
        let inv = |field: &str, message: String| LibraryError::Invalid {
            path: mp.clone(),
            field: field.into(),
            message,
        };
        let cp = self.entry_path(name).join(DEMO_CSV);
        let traj = csv::load(&cp)?;
        if traj.dims() != meta.dims {
            return Err(inv(
                "dims",
                format!(
                    "{}, but {} has {} columns",
                    meta.dims,
                    cp.display(),
                    traj.dims()
                ),
            ));
        }
        if traj.n_rows() != meta.rows {
            return Err(inv(
                "rows",
                format!(
                    "{}, but {} has {} rows",
                    meta.rows,
                    cp.display(),
                    traj.n_rows()
                ),
            ));
        }
        Ok(Demonstration {
            name: name.into(),
            dims: meta.dims,
            rows: traj.rows,
            mark_row: meta.mark_row,
            created_at: meta.created_at,
            source: meta.source,
        })
    }

    fn demo_meta(&self, name: &str) -> Result<DemoMeta, LibraryError> {
        let mp = self.entry_path(name).join(DEMO_META);
        let inv = |field: &str, message: String| LibraryError::Invalid {
            path: mp.clone(),
            field: field.into(),
            message,
        };
        let text = std::fs::read_to_string(&mp).map_err(io_err(&mp, "read"))?;
        let meta: DemoMeta = {
            let mut de = serde_json::Deserializer::from_str(&text);
            serde_path_to_error::deserialize(&mut de).map_err(|e| {
                let field = e.path().to_string();
                inv(&field, e.into_inner().to_string())
            })?
        };
        if meta.schema_version != DEMO_SCHEMA_VERSION {
            return Err(inv(
                "schema_version",
                format!(
                    "unsupported version {} (this build reads {DEMO_SCHEMA_VERSION})",
                    meta.schema_version
                ),
            ));
        }
        if meta.name != name {
            return Err(inv(
                "name",
                format!("'{}' is not the entry's name '{name}'", meta.name),
            ));
        }
        if !(1..=csv::MAX_COLUMNS).contains(&meta.dims) {
            return Err(inv(
                "dims",
                format!("{} is not in 1..={}", meta.dims, csv::MAX_COLUMNS),
            ));
        }
        if let Some(m) = meta.mark_row
            && m >= meta.rows
        {
            return Err(inv(
                "mark_row",
                format!("{m} is not a row of the trajectory (0..{})", meta.rows),
            ));
        }
        check_rfc3339(&meta.created_at).map_err(|m| inv("created_at", m))?;
        Ok(meta)
    }

    /// Stores a DMP as entry `name` (the document's `name` is set to it) and
    /// returns its file ([`Library::dmp_path`]).
    /// Refuses a bad name, an existing name (a corrected DMP never replaces
    /// its parent), a DMP that names itself as parent, and an invalid
    /// document; nothing is written then.
    pub fn save_dmp(&self, name: &str, file: &DmpFile) -> Result<PathBuf, LibraryError> {
        check_name(name)?;
        self.refuse_existing(name)?;
        let mut doc = file.clone();
        doc.name = name.to_string();
        let path = self.dmp_path(name);
        if doc.parent.as_deref() == Some(name) {
            return Err(LibraryError::Invalid {
                path,
                field: "parent".into(),
                message: format!("'{name}' cannot be its own parent"),
            });
        }
        let text = doc.to_json(&path)?;
        self.commit(name, &[(DMP_FILE, text.into_bytes())])?;
        Ok(path)
    }

    /// Reads DMP `name`.
    pub fn dmp(&self, name: &str) -> Result<DmpFile, LibraryError> {
        let kind = self.kind_of(name)?;
        if kind != EntryKind::Dmp {
            return Err(LibraryError::WrongKind {
                name: name.into(),
                expected: EntryKind::Dmp,
                found: kind,
            });
        }
        Ok(file::load_file(self.dmp_path(name), None)?)
    }

    /// Every entry, sorted by name; an entry that cannot be read is listed
    /// as [`EntryKind::Unreadable`] with the reason. Temporary and
    /// half-removed directories are not entries.
    pub fn list(&self) -> Result<Vec<EntrySummary>, LibraryError> {
        let mut out = Vec::new();
        for e in std::fs::read_dir(&self.dir).map_err(io_err(&self.dir, "list"))? {
            let e = e.map_err(io_err(&self.dir, "list"))?;
            let Some(name) = e.file_name().to_str().map(str::to_string) else {
                continue;
            };
            if check_name(&name).is_err() {
                continue;
            }
            out.push(self.summary(&name));
        }
        out.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(out)
    }

    /// The summary of entry `name` (as in [`Library::list`]).
    pub fn summary(&self, name: &str) -> EntrySummary {
        let unreadable = |problem: String| EntrySummary {
            name: name.into(),
            kind: EntryKind::Unreadable,
            created_at: String::new(),
            dims: 0,
            rows: None,
            parent: None,
            description: String::new(),
            problem: Some(problem),
        };
        match self.kind_of(name) {
            Err(e) => unreadable(e.to_string()),
            Ok(EntryKind::Dmp) => match self.dmp(name) {
                Ok(f) => EntrySummary {
                    name: name.into(),
                    kind: EntryKind::Dmp,
                    created_at: f.created_at,
                    dims: f.joints,
                    rows: None,
                    parent: f.parent,
                    description: f.description,
                    problem: None,
                },
                Err(e) => unreadable(e.to_string()),
            },
            Ok(EntryKind::Demonstration) => match self.demo_meta(name) {
                Ok(m) => EntrySummary {
                    name: name.into(),
                    kind: EntryKind::Demonstration,
                    created_at: m.created_at,
                    dims: m.dims,
                    rows: Some(m.rows),
                    parent: None,
                    description: m.source,
                    problem: None,
                },
                Err(e) => unreadable(e.to_string()),
            },
            Ok(EntryKind::Unreadable) => unreadable(format!(
                "neither {DMP_FILE} nor {DEMO_META} in {}",
                self.entry_path(name).display()
            )),
        }
    }

    /// Removes entry `name` (of either kind). The entry disappears at once
    /// (renamed aside, then deleted).
    pub fn remove(&self, name: &str) -> Result<(), LibraryError> {
        self.kind_of(name)?;
        let from = self.entry_path(name);
        let aside = self.dir.join(format!(
            "{RM_PREFIX}{}-{}-{name}",
            std::process::id(),
            SEQ.fetch_add(1, Ordering::Relaxed)
        ));
        std::fs::rename(&from, &aside).map_err(io_err(&from, "remove"))?;
        sync_dir(&self.dir).map_err(io_err(&self.dir, "sync"))?;
        let r = if aside.is_dir() {
            std::fs::remove_dir_all(&aside)
        } else {
            std::fs::remove_file(&aside)
        };
        r.map_err(io_err(&aside, "delete"))
    }

    /// The parent chain of DMP `name`, nearest first: each parent as found
    /// (present, missing, unreadable), ending at a DMP without a parent, a
    /// missing one, or a cycle.
    pub fn lineage(&self, name: &str) -> Result<Vec<Ancestor>, LibraryError> {
        let mut seen = vec![name.to_string()];
        let mut out = Vec::new();
        let mut next = self.dmp(name)?.parent;
        while let Some(p) = next.take() {
            if seen.contains(&p) {
                out.push(Ancestor::Cycle(p));
                break;
            }
            seen.push(p.clone());
            match self.dmp(&p) {
                Ok(f) => {
                    next = f.parent.clone();
                    out.push(Ancestor::Present(Box::new(f)));
                }
                Err(LibraryError::NotFound { .. }) | Err(LibraryError::BadName { .. }) => {
                    out.push(Ancestor::Missing(p));
                }
                Err(e) => out.push(Ancestor::Unreadable(p, e.to_string())),
            }
        }
        Ok(out)
    }
}

/// Checks the shape of an RFC 3339 time: `YYYY-MM-DDTHH:MM:SS`, optional
/// fraction, then `Z` or `±HH:MM`.
pub fn check_rfc3339(s: &str) -> Result<(), String> {
    let b = s.as_bytes();
    let digits =
        |r: std::ops::Range<usize>| b.get(r).is_some_and(|d| d.iter().all(u8::is_ascii_digit));
    let num = |r: std::ops::Range<usize>| s[r].parse::<u32>().unwrap_or(99);
    let ok_head = b.len() >= 20
        && digits(0..4)
        && b[4] == b'-'
        && digits(5..7)
        && b[7] == b'-'
        && digits(8..10)
        && matches!(b[10], b'T' | b't')
        && digits(11..13)
        && b[13] == b':'
        && digits(14..16)
        && b[16] == b':'
        && digits(17..19);
    let bad = || {
        Err(format!(
            "'{}' is not an RFC 3339 time like 2026-01-02T03:04:05Z",
            s.chars().take(40).collect::<String>()
        ))
    };
    if !ok_head {
        return bad();
    }
    if !(1..=12).contains(&num(5..7))
        || !(1..=31).contains(&num(8..10))
        || num(11..13) > 23
        || num(14..16) > 59
        || num(17..19) > 60
    {
        return bad();
    }
    let mut i = 19;
    if b[i] == b'.' {
        i += 1;
        let start = i;
        while i < b.len() && b[i].is_ascii_digit() {
            i += 1;
        }
        if i == start {
            return bad();
        }
    }
    match &b[i..] {
        [b'Z' | b'z'] => Ok(()),
        [b'+' | b'-', h1, h2, b':', m1, m2]
            if [h1, h2, m1, m2].iter().all(|d| d.is_ascii_digit()) =>
        {
            Ok(())
        }
        _ => bad(),
    }
}

/// Checks free text written by the library: at most [`MAX_TEXT_LEN`] bytes,
/// no control characters other than newline and tab.
pub fn check_text(s: &str) -> Result<(), String> {
    if s.len() > MAX_TEXT_LEN {
        return Err(format!("{} bytes, at most {MAX_TEXT_LEN}", s.len()));
    }
    if let Some(c) = s
        .chars()
        .find(|c| c.is_control() && !matches!(c, '\n' | '\t'))
    {
        return Err(format!("contains the control character {c:?}"));
    }
    Ok(())
}
