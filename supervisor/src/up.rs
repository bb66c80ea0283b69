//! `snapcell up` as a library call: its options, its errors, and the whole
//! run (prepare, start, supervise, shut down, report).

use std::path::PathBuf;
use std::time::Duration;

use runtime::config::{CellConfig, ConfigError};
use runtime::ipc::IpcError;

use crate::report::RunReport;
use crate::shell::Supervisor;

/// The exit status of `snapcell up` when a critical process failed for
/// good (not restarted: its policy, or its restart budget spent): the cell
/// went to safe stop and shut down in order.
pub const EXIT_CRITICAL_FAILED: u8 = 3;

/// Options of `snapcell up`.
#[derive(Debug, Clone, Default)]
pub struct UpOptions {
    /// The config file.
    pub config: PathBuf,
    /// Instance name override.
    pub instance: Option<String>,
    /// Stop after this long (headless runs).
    pub duration: Option<Duration>,
    /// Write the JSON report here.
    pub report: Option<PathBuf>,
}

/// Why `snapcell up` failed.
#[derive(Debug, thiserror::Error)]
pub enum UpError {
    /// Bad config (exit status 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Bad usage (exit status 2).
    #[error("{0}")]
    Usage(String),
    /// The cell directory, or a shared-memory file of the instance, cannot
    /// be trusted (exit status 2).
    #[error(transparent)]
    RunDir(#[from] runtime::cell_dir::CellDirError),
    /// Another launcher holds the instance's lock (exit status 2).
    #[error(transparent)]
    Locked(#[from] runtime::instance_lock::LockError),
    /// The instance runs already: its processes live, though no launcher
    /// holds the lock (exit status 2).
    #[error("instance '{instance}' is already running (live processes: {pids})")]
    AlreadyRunning {
        /// Instance.
        instance: String,
        /// Their pids.
        pids: String,
    },
    /// Transport failure.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A process could not be started or did not become ready.
    #[error("cannot start process '{process}': {reason}")]
    Start {
        /// Process.
        process: String,
        /// Why.
        reason: String,
    },
    /// The report could not be written.
    #[error("cannot write report '{path}': {source}")]
    Report {
        /// Path.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
}

/// `snapcell up`: runs the cell of the config file `opts.config` until
/// stopped and returns its report.
pub fn up(opts: &UpOptions) -> Result<RunReport, UpError> {
    up_config(CellConfig::load(&opts.config)?, opts)
}

/// As [`up`], for a config already loaded (the built-in default cell has
/// no file); `opts.config` names it in messages and the report.
pub fn up_config(cfg: CellConfig, opts: &UpOptions) -> Result<RunReport, UpError> {
    let mut sup = Supervisor::prepare_config(cfg, opts)?;
    if let Err(e) = sup.start() {
        sup.abort();
        return Err(e);
    }
    let instance = sup.config().cell.instance.clone();
    tracing::info!(
        "cell '{instance}' running ({} processes); `snapcell status --instance {instance}` to look, Ctrl-C to stop",
        sup.core().procs().len()
    );
    sup.supervise(opts.duration);
    sup.shutdown();
    let report = sup.report();
    if let Some(path) = &opts.report {
        report.write(path).map_err(|source| UpError::Report {
            path: path.display().to_string(),
            source,
        })?;
    }
    Ok(report)
}
