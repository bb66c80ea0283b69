//! The built-in default cell, and the commands that read configs without
//! starting anything: `snapcell check`, `snapcell config default`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use runtime::config::{CellConfig, ConfigError};

/// The default cell (`config/cell.toml`), compiled in: `snapcell up`,
/// `check` and `bench` run it when given no config, from any folder.
pub const DEFAULT_CONFIG: &str = include_str!("../../config/cell.toml");

/// What names the built-in default in messages and reports. It has no `/`:
/// as a path its folder is the working directory, against which the
/// launcher resolves the built-in config's relative paths.
pub const BUILTIN_NAME: &str = "<built-in default cell>";

/// Where a command's config comes from.
#[derive(Debug, Clone)]
pub enum Source {
    /// The built-in default cell.
    BuiltIn,
    /// A config file.
    File(PathBuf),
}

impl Source {
    /// The file if one is given, else the built-in default.
    pub fn from_arg(config: Option<PathBuf>) -> Self {
        config.map_or(Source::BuiltIn, Source::File)
    }

    /// Reads, parses and validates the config. The relative paths of a
    /// file are resolved beside it; those of the built-in default against
    /// the working directory.
    pub fn load(&self) -> Result<CellConfig, ConfigError> {
        match self {
            Source::File(path) => CellConfig::load(path),
            Source::BuiltIn => {
                let mut cfg = CellConfig::parse(DEFAULT_CONFIG, BUILTIN_NAME)?;
                cfg.resolve_paths(Path::new("."));
                Ok(cfg)
            }
        }
    }

    /// What names the config in messages; as a path, its folder is the
    /// one the launcher resolves relative binaries against.
    pub fn name(&self) -> PathBuf {
        match self {
            Source::File(path) => path.clone(),
            Source::BuiltIn => PathBuf::from(BUILTIN_NAME),
        }
    }
}

/// `snapcell config default`: prints the built-in default, byte for byte.
pub fn print_default() -> ExitCode {
    print!("{DEFAULT_CONFIG}");
    ExitCode::SUCCESS
}

/// `snapcell check [CONFIG]`: validates the config and the files it names
/// (as `up` checks them) and prints the start order.
pub fn check(source: &Source) -> ExitCode {
    let name = source.name();
    let checked = source.load().and_then(|c| {
        // The files the config names, as `up` checks them.
        supervisor::files::check_file(&c, &name)?;
        Ok(c)
    });
    match checked {
        Ok(c) => {
            println!(
                "{}: ok; instance '{}', {} joints at {} Hz; start order: {}",
                name.display(),
                c.cell.instance,
                c.robot.joints,
                c.cell.rate_hz,
                c.start_order().join(" -> ")
            );
            ExitCode::SUCCESS
        }
        Err(e) => crate::usage(&e.to_string()),
    }
}
