//! The files a config names, checked before anything starts: the DMP
//! files of its task sequence and the classifier's model.

use std::path::Path;

use runtime::config::{CellConfig, ConfigError};

/// Checks the files `cfg` names; a bad one is a config error naming the
/// key (exit status 2), before any process starts.
pub fn check(cfg: &CellConfig, file: &str) -> Result<(), ConfigError> {
    let bad = |key: &str, message: String| ConfigError::Invalid {
        file: file.into(),
        key: key.into(),
        message,
    };
    if cfg.dmp.mode == runtime::config::DmpMode::Tasks {
        dmp_process::load_steps(cfg).map_err(|m| bad("dmp.tasks", m))?;
    }
    if cfg.classifier.detector == runtime::config::DetectorKind::Rnn
        && let Some(model) = &cfg.classifier.model
    {
        classifier::detector::load_model(model, cfg.robot.joints as usize, cfg.cell.rate_hz)
            .map_err(|m| bad("classifier.model", m))?;
    }
    Ok(())
}

/// As [`check`], for a config file at `path`.
pub fn check_file(cfg: &CellConfig, path: &Path) -> Result<(), ConfigError> {
    check(cfg, &path.display().to_string())
}
