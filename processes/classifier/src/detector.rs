//! The detector a classifier runs, chosen from the config (and, on a hot
//! swap, from the launcher's environment).

use std::path::{Path, PathBuf};

use runtime::config::{ClassifierSection, DetectorKind};
use shared_types::{JointState, SnapDetection};
use snapfit::detector::RnnDetector;
use snapfit::model::Model;

use crate::torque_rate::TorqueRateDetector;

/// One of the detectors.
#[derive(Debug, Clone)]
pub enum Detector {
    /// |dτ/dt| over a threshold.
    TorqueRate(TorqueRateDetector),
    /// Paper III's RNN.
    Rnn(Box<RnnDetector>),
}

/// Loads and checks a model for a cell of `joints` joints at `rate_hz`;
/// the error names the file and the field.
pub fn load_model(path: &Path, joints: usize, rate_hz: u32) -> Result<Model, String> {
    let m = Model::load(path).map_err(|e| e.to_string())?;
    check_fits(&m, path, joints, rate_hz)?;
    Ok(m)
}

/// Checks that a model (read from `path`) fits a cell of `joints` joints
/// at `rate_hz`.
pub fn check_fits(m: &Model, path: &Path, joints: usize, rate_hz: u32) -> Result<(), String> {
    if m.channels() != joints {
        return Err(format!(
            "model file {}: channels = {}, but the cell has {joints} joints",
            path.display(),
            m.channels()
        ));
    }
    if m.rate_hz != rate_hz {
        return Err(format!(
            "model file {}: rate_hz = {}, but the cell runs at {rate_hz} Hz (its window would span another time)",
            path.display(),
            m.rate_hz
        ));
    }
    Ok(())
}

impl Detector {
    /// The detector of `cfg` for `joints` joints at `rate_hz`. A
    /// swapped-in model (its file and the text the launcher checked, handed
    /// over) replaces whatever the config names; `generation` is published
    /// with every decision.
    pub fn from_config(
        cfg: &ClassifierSection,
        joints: usize,
        rate_hz: u32,
        swapped: Option<(PathBuf, String)>,
        generation: u32,
    ) -> Result<Self, String> {
        let model = match (swapped, cfg.detector) {
            (Some((path, text)), _) => Some((path, Some(text))),
            (None, DetectorKind::Rnn) => Some((
                cfg.model
                    .clone()
                    .ok_or("classifier.model: the rnn detector needs a model file")?,
                None,
            )),
            (None, _) => None,
        };
        Ok(match model {
            Some((path, text)) => {
                // A swapped-in model comes as the text the launcher checked.
                let m = match text {
                    Some(text) => {
                        let m = Model::parse(&text).map_err(|e| {
                            format!("model file {} (as handed on): {e}", path.display())
                        })?;
                        check_fits(&m, &path, joints, rate_hz)?;
                        m
                    }
                    None => load_model(&path, joints, rate_hz)?,
                };
                Self::Rnn(Box::new(RnnDetector::new(
                    m,
                    generation,
                    cfg.refractory_samples,
                )))
            }
            None => Self::TorqueRate(TorqueRateDetector::new(
                cfg.torque_rate_threshold,
                1.0 / f64::from(rate_hz),
                cfg.refractory_samples,
            )),
        })
    }

    /// Classifies the newest state.
    pub fn step(&mut self, s: &JointState) -> SnapDetection {
        match self {
            Self::TorqueRate(d) => d.step(s),
            Self::Rnn(d) => d.step(s),
        }
    }

    /// Positive decisions so far.
    pub fn detections(&self) -> u64 {
        match self {
            Self::TorqueRate(d) => d.detections(),
            Self::Rnn(d) => d.detections(),
        }
    }

    /// Invalid states rejected so far.
    pub fn rejected(&self) -> u64 {
        match self {
            Self::TorqueRate(d) => d.rejected(),
            Self::Rnn(d) => d.rejected(),
        }
    }

    /// A short description for the heartbeat's detail.
    pub fn describe(&self) -> String {
        match self {
            Self::TorqueRate(_) => "detector=torque-rate".into(),
            Self::Rnn(d) => {
                let m = d.model();
                format!("detector=rnn T={} n_post={}", m.window(), m.n_post)
            }
        }
    }
}
