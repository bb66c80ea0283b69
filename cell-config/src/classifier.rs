//! `[classifier]`: the snap-fit detector and its parameters.

use std::fmt;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::CellConfig;
use crate::error::{Invalid, bad};

/// The snap-fit detector.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DetectorKind {
    /// The classic threshold on |dτ/dt|.
    #[default]
    TorqueRate,
    /// Paper III's recurrent network, from `classifier.model`.
    Rnn,
}

impl DetectorKind {
    /// The detector's name in the config.
    pub fn as_str(self) -> &'static str {
        match self {
            DetectorKind::TorqueRate => "torque-rate",
            DetectorKind::Rnn => "rnn",
        }
    }
}

impl fmt::Display for DetectorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The snap-fit classifier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassifierSection {
    /// Detector: `torque-rate` or `rnn` (see [`DetectorKind`]).
    #[serde(default)]
    pub detector: DetectorKind,
    /// Model file of the `rnn` detector (from `snapcell train`), relative
    /// to the config file.
    #[serde(default)]
    pub model: Option<PathBuf>,
    /// Threshold on the torque rate of any joint (Nm/s).
    #[serde(default = "default_rate_threshold")]
    pub torque_rate_threshold: f64,
    /// Samples after a detection before another may fire.
    #[serde(default = "default_refractory")]
    pub refractory_samples: u32,
}

impl Default for ClassifierSection {
    fn default() -> Self {
        Self {
            detector: DetectorKind::default(),
            model: None,
            torque_rate_threshold: default_rate_threshold(),
            refractory_samples: default_refractory(),
        }
    }
}

fn default_rate_threshold() -> f64 {
    50.0
}
fn default_refractory() -> u32 {
    50
}

/// The rules of `[classifier]`.
pub(crate) fn validate(cfg: &CellConfig) -> Result<(), Invalid> {
    let cl = &cfg.classifier;
    match (cl.detector, &cl.model) {
        (DetectorKind::TorqueRate, None) | (DetectorKind::Rnn, Some(_)) => {}
        (DetectorKind::TorqueRate, Some(_)) => {
            return bad(
                "classifier.model",
                "a model file is set, but classifier.detector = \"torque-rate\" would ignore it; set detector = \"rnn\" or remove the model",
            );
        }
        (DetectorKind::Rnn, None) => {
            return bad(
                "classifier.model",
                "the rnn detector needs a model file (make one with `snapcell train`)",
            );
        }
    }
    if !(cl.torque_rate_threshold.is_finite() && cl.torque_rate_threshold > 0.0) {
        return bad(
            "classifier.torque_rate_threshold",
            format!("{} must be a finite value > 0", cl.torque_rate_threshold),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{BASE, accepted, assert_rules, with};

    #[test]
    fn every_rule_names_its_key() {
        assert_rules(&[
            (
                with("[classifier]\ndetector = \"cnn\""),
                "classifier.detector",
                "unknown variant `cnn`",
            ),
            (
                with("[classifier]\ndetector = \"rnn\""),
                "classifier.model",
                "needs a model file",
            ),
            (
                with("[classifier]\nmodel = \"m.json\""),
                "classifier.model",
                "would ignore it",
            ),
            (
                with("[classifier]\ntorque_rate_threshold = 0.0"),
                "classifier.torque_rate_threshold",
                "> 0",
            ),
        ]);
    }

    #[test]
    fn detectors_keep_their_spellings() {
        assert_eq!(accepted(BASE).classifier.detector, DetectorKind::TorqueRate);
        let c = accepted(&with(
            "[classifier]\ndetector = \"rnn\"\nmodel = \"m.json\"",
        ));
        assert_eq!(c.classifier.detector, DetectorKind::Rnn);
        let c = accepted(&with("[classifier]\ndetector = \"torque-rate\""));
        assert_eq!(c.classifier.detector.to_string(), "torque-rate");
    }
}
