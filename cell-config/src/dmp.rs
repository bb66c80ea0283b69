//! `[dmp]`: the motion generator's mode, its task sequence and the
//! temporal coupling.

use std::fmt;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::CellConfig;
use crate::error::{Invalid, bad, check_finite, check_non_negative, check_per_joint};

/// What the motion generator does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DmpMode {
    /// Hold the position latched when the arm started following.
    #[default]
    Hold,
    /// A jog test: every joint moves sinusoidally about that position.
    Sine,
    /// Run the task sequence `[[dmp.tasks]]`.
    Tasks,
}

impl DmpMode {
    /// The mode's name in the config.
    pub fn as_str(self) -> &'static str {
        match self {
            DmpMode::Hold => "hold",
            DmpMode::Sine => "sine",
            DmpMode::Tasks => "tasks",
        }
    }
}

impl fmt::Display for DmpMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The motion generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpSection {
    /// What the generator does: `hold`, `sine` or `tasks` (see [`DmpMode`]).
    #[serde(default)]
    pub mode: DmpMode,
    /// Amplitude of the `sine` jog per joint (rad); one value applies to all.
    #[serde(default = "default_sine_amplitude")]
    pub sine_amplitude: Vec<f64>,
    /// Period of the `sine` jog (s).
    #[serde(default = "default_sine_period")]
    pub sine_period_s: f64,
    /// The task sequence of mode `tasks`: primitives run one after another.
    #[serde(default)]
    pub tasks: Vec<TaskConfig>,
    /// Filter constant α_e of the coupling error.
    #[serde(default = "default_alpha_e")]
    pub alpha_e: f64,
    /// Temporal coupling gain k_c.
    #[serde(default = "default_k_c")]
    pub k_c: f64,
    /// Spatial coupling gain k_t of the baseline (0: none).
    #[serde(default)]
    pub k_t: f64,
}

/// One primitive of the task sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Name, for status and logs.
    pub name: String,
    /// DMP file (JSON), relative to the config file.
    pub file: PathBuf,
    /// Goal override per joint.
    #[serde(default)]
    pub goal: Option<Vec<f64>>,
}

impl Default for DmpSection {
    fn default() -> Self {
        Self {
            mode: DmpMode::default(),
            sine_amplitude: default_sine_amplitude(),
            sine_period_s: default_sine_period(),
            tasks: Vec::new(),
            alpha_e: default_alpha_e(),
            k_c: default_k_c(),
            k_t: 0.0,
        }
    }
}

fn default_sine_amplitude() -> Vec<f64> {
    vec![0.2]
}
fn default_sine_period() -> f64 {
    2.0
}
fn default_alpha_e() -> f64 {
    5.0
}
fn default_k_c() -> f64 {
    1e4
}

/// The rules of `[dmp]`.
pub(crate) fn validate(cfg: &CellConfig) -> Result<(), Invalid> {
    let d = &cfg.dmp;
    let n = cfg.robot.joints as usize;
    if d.mode == DmpMode::Tasks && d.tasks.is_empty() {
        return bad("dmp.tasks", "mode 'tasks' needs at least one task");
    }
    for (i, t) in d.tasks.iter().enumerate() {
        if let Some(g) = &t.goal {
            let key = format!("dmp.tasks[{i}].goal");
            if g.len() != n {
                return bad(key, format!("has {} values for {n} joints", g.len()));
            }
            check_finite(g, &key, None)?;
            let (min, max) = cfg.robot.position_limits();
            for (j, q) in g.iter().enumerate() {
                if !(min[j]..=max[j]).contains(q) {
                    return bad(
                        format!("{key}[{j}]"),
                        format!(
                            "{q} rad is outside the joint's position limits [{}, {}] (robot.position_min, robot.position_max)",
                            min[j], max[j]
                        ),
                    );
                }
            }
        }
    }
    for (key, v) in [
        ("dmp.alpha_e", d.alpha_e),
        ("dmp.k_c", d.k_c),
        ("dmp.k_t", d.k_t),
    ] {
        check_non_negative(key, v)?;
    }
    let rate_hz = cfg.cell.rate_hz;
    if d.alpha_e / f64::from(rate_hz) >= 1.0 {
        return bad(
            "dmp.alpha_e",
            format!(
                "{} is too fast for {rate_hz} Hz: alpha_e / rate_hz must stay below 1 (the error filter would diverge)",
                d.alpha_e
            ),
        );
    }
    Ok(())
}

/// The rules of the `sine` jog (checked after the robot's conditions, as
/// they always were).
pub(crate) fn validate_sine(cfg: &CellConfig) -> Result<(), Invalid> {
    let d = &cfg.dmp;
    check_per_joint(
        &d.sine_amplitude,
        "dmp.sine_amplitude",
        cfg.robot.joints as usize,
        None,
    )?;
    if d.mode == DmpMode::Sine {
        let r = &cfg.robot;
        let (min, max) = r.position_limits();
        let amplitude = crate::RobotSection::per_joint(&d.sine_amplitude, r.joints);
        for j in 0..r.joints as usize {
            let q = r.initial_position.get(j).copied().unwrap_or(0.0);
            let a = amplitude[j].abs();
            if q - a < min[j] || q + a > max[j] {
                return bad(
                    format!("dmp.sine_amplitude[{j}]"),
                    format!(
                        "the jog of {a} rad about the start {q} rad leaves the joint's position limits [{}, {}]",
                        min[j], max[j]
                    ),
                );
            }
        }
    }
    if !(d.sine_period_s.is_finite() && d.sine_period_s >= 0.1) {
        return bad(
            "dmp.sine_period_s",
            format!("{} must be a finite value >= 0.1", d.sine_period_s),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{BASE, accepted, assert_rules, with};

    fn tasks(body: &str) -> String {
        format!(
            "{BASE}\n[dmp]\nmode = \"tasks\"\n[[dmp.tasks]]\nname = \"a\"\nfile = \"a.json\"\n{body}\n"
        )
    }

    #[test]
    fn every_rule_names_its_key() {
        assert_rules(&[
            (
                with("[dmp]\nmode = \"jog\""),
                "dmp.mode",
                "unknown variant `jog`",
            ),
            (
                with("[dmp]\nmode = \"tasks\""),
                "dmp.tasks",
                "at least one task",
            ),
            (
                tasks("goal = [1.0]"),
                "dmp.tasks[0].goal",
                "has 1 values for 2 joints",
            ),
            (
                tasks("goal = [1.0, inf]"),
                "dmp.tasks[0].goal[1]",
                "not finite",
            ),
            (
                tasks("goal = [1.0, -3.0]"),
                "dmp.tasks[0].goal[1]",
                "-3 rad is outside the joint's position limits [-2.9, 2.9]",
            ),
            (with("[dmp]\nalpha_e = -1.0"), "dmp.alpha_e", ">= 0"),
            (with("[dmp]\nk_c = nan"), "dmp.k_c", ">= 0"),
            (with("[dmp]\nk_t = -1.0"), "dmp.k_t", ">= 0"),
            (
                with("[dmp]\nalpha_e = 250.0"),
                "dmp.alpha_e",
                "too fast for 250 Hz",
            ),
            (
                with("[dmp]\nsine_amplitude = [0.1, 0.1, 0.1]"),
                "dmp.sine_amplitude",
                "needs 1 value or 2",
            ),
            (
                with("[dmp]\nsine_amplitude = [nan]"),
                "dmp.sine_amplitude[0]",
                "not finite",
            ),
            (
                with("[dmp]\nmode = \"sine\"\nsine_amplitude = [0.5, 3.0]"),
                "dmp.sine_amplitude[1]",
                "the jog of 3 rad about the start 0 rad leaves the joint's position limits [-2.9, 2.9]",
            ),
            (
                with("[dmp]\nsine_period_s = 0.05"),
                "dmp.sine_period_s",
                ">= 0.1",
            ),
        ]);
    }

    #[test]
    fn modes_keep_their_spellings() {
        assert_eq!(accepted(BASE).dmp.mode, DmpMode::Hold);
        for m in [DmpMode::Hold, DmpMode::Sine] {
            let c = accepted(&with(&format!("[dmp]\nmode = \"{m}\"")));
            assert_eq!(c.dmp.mode, m);
        }
        let c = accepted(&tasks("goal = [0.5, 0.5]"));
        assert_eq!(c.dmp.mode, DmpMode::Tasks);
        assert_eq!(c.dmp.tasks[0].goal.as_deref(), Some(&[0.5, 0.5][..]));
    }
}
