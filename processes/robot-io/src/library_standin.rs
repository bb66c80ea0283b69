//! A private stand-in for `motion::library` (being written on branch
//! `p1-lib`), with exactly the API robot-io uses: deleted when that branch
//! is merged.

use std::path::{Path, PathBuf};

/// A recorded demonstration.
#[derive(Debug, Clone, PartialEq)]
pub struct Demonstration {
    /// Its name in the library.
    pub name: String,
    /// Columns per row.
    pub dims: usize,
    /// Joint positions, row-major.
    pub rows: Vec<f64>,
    /// The separation mark's row.
    pub mark_row: Option<usize>,
    /// When it was recorded (RFC 3339, UTC).
    pub created_at: String,
    /// Where it came from.
    pub source: String,
}

/// The DMP library on disk.
#[derive(Debug, Clone)]
pub struct Library {
    dir: PathBuf,
}

impl Library {
    /// Opens (creates) the library in `dir`.
    pub fn open(dir: &Path) -> Result<Self, String> {
        std::fs::create_dir_all(dir)
            .map_err(|e| format!("library '{}': {e}", dir.display()))?;
        Ok(Self { dir: dir.into() })
    }

    fn path_of(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.demo.csv"))
    }

    /// Whether an entry named `name` exists.
    pub fn contains(&self, name: &str) -> bool {
        self.path_of(name).exists()
    }

    /// Stores `d` (refuses an existing name), atomically.
    pub fn save_demonstration(&self, d: &Demonstration) -> Result<PathBuf, String> {
        let path = self.path_of(&d.name);
        let mut text = String::new();
        use std::fmt::Write;
        let _ = writeln!(text, "# created_at {} source {}", d.created_at, d.source);
        let _ = writeln!(
            text,
            "# mark_row {}",
            d.mark_row.map_or("none".to_string(), |m| m.to_string())
        );
        let names: Vec<String> = (0..d.dims).map(|j| format!("q{j}")).collect();
        let _ = writeln!(text, "{}", names.join(","));
        for r in d.rows.chunks(d.dims) {
            let cells: Vec<String> = r.iter().map(|v| format!("{v:?}")).collect();
            let _ = writeln!(text, "{}", cells.join(","));
        }
        let tmp = self.dir.join(format!(".{}.tmp", d.name));
        std::fs::write(&tmp, text).map_err(|e| format!("{}: {e}", tmp.display()))?;
        // link + unlink: refuses an existing name without a race.
        std::fs::hard_link(&tmp, &path).map_err(|e| {
            let _ = std::fs::remove_file(&tmp);
            if e.kind() == std::io::ErrorKind::AlreadyExists {
                format!("the library already has '{}' ({})", d.name, path.display())
            } else {
                format!("{}: {e}", path.display())
            }
        })?;
        let _ = std::fs::remove_file(&tmp);
        Ok(path)
    }
}

/// The library directory: `SNAPCELL_LIBRARY`, else `library` in the working
/// directory.
pub fn library_dir() -> PathBuf {
    std::env::var_os("SNAPCELL_LIBRARY")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("library"))
}
