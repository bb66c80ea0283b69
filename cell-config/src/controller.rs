//! `[controller]`: the feedback law and its gains.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::CellConfig;
use crate::error::{Invalid, bad, check_non_negative};

/// The controller's law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
pub enum ControlLaw {
    /// Feedback plus feedforward of ÿ_c (Paper II).
    #[default]
    #[serde(rename = "twodof")]
    TwoDof,
    /// High-gain PD (Ijspeert et al. 2013).
    #[serde(rename = "baseline")]
    Baseline,
}

impl ControlLaw {
    /// The law's name in the config.
    pub fn as_str(self) -> &'static str {
        match self {
            ControlLaw::TwoDof => "twodof",
            ControlLaw::Baseline => "baseline",
        }
    }
}

impl fmt::Display for ControlLaw {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl std::str::FromStr for ControlLaw {
    type Err = String;

    /// The config's spelling: `twodof` or `baseline`.
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "twodof" => Ok(ControlLaw::TwoDof),
            "baseline" => Ok(ControlLaw::Baseline),
            other => Err(format!("unknown law '{other}'; known: twodof, baseline")),
        }
    }
}

/// The feedback controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// Control law: `twodof` or `baseline` (see [`ControlLaw`]).
    #[serde(default)]
    pub law: ControlLaw,
    /// Position gain k_p (1/s²); default 25 for twodof, 1000 for baseline.
    #[serde(default)]
    pub kp: Option<f64>,
    /// Velocity gain k_v (1/s); default 10 for twodof, 125 for baseline.
    #[serde(default)]
    pub kv: Option<f64>,
    /// Cut-off of the low-pass filter on the measured velocity (Hz); 0 turns
    /// the filter off.
    #[serde(default = "default_velocity_filter")]
    pub velocity_filter_hz: f64,
}

impl Default for ControllerSection {
    fn default() -> Self {
        Self {
            law: ControlLaw::default(),
            kp: None,
            kv: None,
            velocity_filter_hz: default_velocity_filter(),
        }
    }
}

fn default_velocity_filter() -> f64 {
    20.0
}

/// The rules of `[controller]`.
pub(crate) fn validate(cfg: &CellConfig) -> Result<(), Invalid> {
    let k = &cfg.controller;
    let rate_hz = cfg.cell.rate_hz;
    for (key, v) in [("controller.kp", k.kp), ("controller.kv", k.kv)] {
        if let Some(v) = v {
            check_non_negative(key, v)?;
        }
    }
    let dt = 1.0 / f64::from(rate_hz);
    let kv_high = k.kv.is_some_and(|kv| kv * dt >= 1.0);
    if kv_high || k.kp.is_some_and(|kp| kp * dt * dt >= 1.0) {
        return bad(
            if kv_high {
                "controller.kv"
            } else {
                "controller.kp"
            },
            format!(
                "gains (kp {:?}, kv {:?}) too high for {rate_hz} Hz: the sampled loop is unstable unless kv/rate < 1 and kp/rate² < 1",
                k.kp, k.kv
            ),
        );
    }
    check_non_negative("controller.velocity_filter_hz", k.velocity_filter_hz)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{BASE, accepted, assert_rules, with};

    #[test]
    fn every_rule_names_its_key() {
        assert_rules(&[
            (
                with("[controller]\nlaw = \"pid\""),
                "controller.law",
                "unknown variant `pid`",
            ),
            (with("[controller]\nkp = -1.0"), "controller.kp", ">= 0"),
            (with("[controller]\nkv = nan"), "controller.kv", ">= 0"),
            (
                with("[controller]\nkv = 250.0"),
                "controller.kv",
                "too high for 250 Hz",
            ),
            (
                with("[controller]\nkp = 62500.0"),
                "controller.kp",
                "too high for 250 Hz",
            ),
            (
                with("[controller]\nkp = 62500.0\nkv = 300.0"),
                "controller.kv",
                "too high",
            ),
            (
                with("[controller]\nvelocity_filter_hz = -1.0"),
                "controller.velocity_filter_hz",
                ">= 0",
            ),
        ]);
    }

    #[test]
    fn laws_keep_their_spellings() {
        assert_eq!(accepted(BASE).controller.law, ControlLaw::TwoDof);
        for law in [ControlLaw::TwoDof, ControlLaw::Baseline] {
            let c = accepted(&with(&format!("[controller]\nlaw = \"{law}\"")));
            assert_eq!(c.controller.law, law);
            assert_eq!(law.as_str().parse::<ControlLaw>(), Ok(law));
        }
        assert!(
            "pd".parse::<ControlLaw>()
                .unwrap_err()
                .contains("twodof, baseline")
        );
    }
}
