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
    /// The task sequence of mode `tasks`: steps run one after another.
    #[serde(default)]
    pub tasks: Vec<TaskConfig>,
    /// Mode `tasks`: after the last step, start again at the first (a
    /// press task that presses part after part).
    #[serde(default)]
    pub repeat: bool,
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

/// What a step of the task sequence does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum TaskKind {
    /// Run a movement primitive (`file`, optional `goal`).
    #[default]
    Dmp,
    /// Move the tool along `direction` at `speed_mm_s` until an event: a
    /// snap detection, the `timeout_s`, or a joint torque changed by more
    /// than `guard_nm` since the press began (Paper III's assembly press).
    Press,
    /// Go back to where the last press began (a smooth joint move at
    /// `speed_mm_s` of the tool), or hold if none ran.
    Retract,
}

impl TaskKind {
    /// The kind's name in the config.
    pub fn as_str(self) -> &'static str {
        match self {
            TaskKind::Dmp => "dmp",
            TaskKind::Press => "press",
            TaskKind::Retract => "retract",
        }
    }
}

/// What follows an event of a press step (`on_snap`, `on_timeout`,
/// `on_guard`): `"next"` (the following step; after the last, the first
/// again when `dmp.repeat`, else the sequence ends), `"stop"` (the
/// sequence ends: hold where the arm is), or the name of a step to go to.
pub type TaskAction = String;

/// One step of the task sequence.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Name, for status and logs (and for `on_*` to go to).
    pub name: String,
    /// What the step does (default `dmp`).
    #[serde(default)]
    pub kind: TaskKind,
    /// `dmp`: the DMP file (JSON), relative to the config file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<PathBuf>,
    /// `dmp`: goal override per joint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal: Option<Vec<f64>>,
    /// `press`: the tool's direction in the arm's base frame (normalised;
    /// default straight down, `[0, 0, -1]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub direction: Option<Vec<f64>>,
    /// `press`, `retract`: the tool's speed (mm/s; press 1.5 as in the
    /// paper, retract 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_mm_s: Option<f64>,
    /// `press`: the longest press (s; default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub timeout_s: Option<f64>,
    /// `press`: the largest change of any joint's measured torque from its
    /// value when the press began (Nm; default 5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guard_nm: Option<f64>,
    /// `press`: snap detections are not taken in the first `blank_s` of
    /// the press (the start's friction transient; default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blank_s: Option<f64>,
    /// `press`: what follows a snap (default `next`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on_snap: Option<TaskAction>,
    /// `press`: what follows the timeout (default `next`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on_timeout: Option<TaskAction>,
    /// `press`: what follows the torque guard (default `next`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub on_guard: Option<TaskAction>,
}

impl TaskConfig {
    /// A `dmp` step running `file`.
    pub fn dmp(name: impl Into<String>, file: impl Into<PathBuf>) -> Self {
        Self {
            name: name.into(),
            kind: TaskKind::Dmp,
            file: Some(file.into()),
            goal: None,
            direction: None,
            speed_mm_s: None,
            timeout_s: None,
            guard_nm: None,
            blank_s: None,
            on_snap: None,
            on_timeout: None,
            on_guard: None,
        }
    }

    /// The press direction (unit vector; default straight down).
    pub fn press_direction(&self) -> [f64; 3] {
        match self.direction.as_deref() {
            Some([x, y, z]) => {
                let n = (x * x + y * y + z * z).sqrt();
                [x / n, y / n, z / n]
            }
            _ => [0.0, 0.0, -1.0],
        }
    }

    /// The tool speed (m/s): the key's, or the kind's default.
    pub fn speed_m_s(&self) -> f64 {
        let mm = self.speed_mm_s.unwrap_or(match self.kind {
            TaskKind::Retract => 10.0,
            _ => 1.5,
        });
        mm * 1e-3
    }

    /// The press's timeout (s).
    pub fn timeout(&self) -> f64 {
        self.timeout_s.unwrap_or(10.0)
    }

    /// The press's torque guard (Nm).
    pub fn guard(&self) -> f64 {
        self.guard_nm.unwrap_or(5.0)
    }

    /// The press's blanking time (s).
    pub fn blank(&self) -> f64 {
        self.blank_s.unwrap_or(0.0)
    }
}

impl Default for DmpSection {
    fn default() -> Self {
        Self {
            mode: DmpMode::default(),
            sine_amplitude: default_sine_amplitude(),
            sine_period_s: default_sine_period(),
            tasks: Vec::new(),
            repeat: false,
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
        if d.tasks[..i].iter().any(|s| s.name == t.name) {
            return bad(
                format!("dmp.tasks[{i}].name"),
                format!(
                    "'{}' names an earlier step too: step names are unique",
                    t.name
                ),
            );
        }
        validate_step(cfg, i, t)?;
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

/// The rules of one task step: the keys of its kind only, values in range,
/// the events' actions naming steps that exist.
fn validate_step(cfg: &CellConfig, i: usize, t: &TaskConfig) -> Result<(), Invalid> {
    let key = |k: &str| format!("dmp.tasks[{i}].{k}");
    let kind = t.kind.as_str();
    let press = t.kind == TaskKind::Press;
    let not_for = |k: &str, set: bool, allowed: bool| -> Result<(), Invalid> {
        if set && !allowed {
            return bad(key(k), format!("a {kind} step has no '{k}'"));
        }
        Ok(())
    };
    let dmp = t.kind == TaskKind::Dmp;
    not_for("file", t.file.is_some(), dmp)?;
    not_for("goal", t.goal.is_some(), dmp)?;
    not_for("direction", t.direction.is_some(), press)?;
    not_for("speed_mm_s", t.speed_mm_s.is_some(), !dmp)?;
    not_for("timeout_s", t.timeout_s.is_some(), press)?;
    not_for("guard_nm", t.guard_nm.is_some(), press)?;
    not_for("blank_s", t.blank_s.is_some(), press)?;
    not_for("on_snap", t.on_snap.is_some(), press)?;
    not_for("on_timeout", t.on_timeout.is_some(), press)?;
    not_for("on_guard", t.on_guard.is_some(), press)?;
    if dmp && t.file.is_none() {
        return bad(key("file"), "a dmp step needs a DMP file");
    }
    if !dmp && !(6..=7).contains(&cfg.robot.joints) {
        return bad(
            key("kind"),
            format!(
                "a {kind} step moves the tool through the arm's kinematics: it needs a 6- or 7-joint arm (robot.joints = {})",
                cfg.robot.joints
            ),
        );
    }
    if let Some(d) = &t.direction {
        if d.len() != 3 {
            return bad(
                key("direction"),
                format!("has {} values, not 3 (x, y, z)", d.len()),
            );
        }
        check_finite(d, &key("direction"), None)?;
        if d.iter().map(|v| v * v).sum::<f64>().sqrt() < 1e-9 {
            return bad(key("direction"), "is the zero vector");
        }
    }
    let positive = |k: &str, v: Option<f64>, max: f64| -> Result<(), Invalid> {
        match v {
            Some(v) if !(v.is_finite() && v > 0.0 && v <= max) => bad(
                key(k),
                format!("{v} must be a finite value above 0 and at most {max}"),
            ),
            _ => Ok(()),
        }
    };
    positive("speed_mm_s", t.speed_mm_s, 500.0)?;
    positive("timeout_s", t.timeout_s, 3600.0)?;
    positive("guard_nm", t.guard_nm, 1000.0)?;
    if let Some(b) = t.blank_s
        && !(b.is_finite() && b >= 0.0 && b < t.timeout())
    {
        return bad(
            key("blank_s"),
            format!(
                "{b} must be at least 0 and below the press's timeout ({} s)",
                t.timeout()
            ),
        );
    }
    for (k, a) in [
        ("on_snap", &t.on_snap),
        ("on_timeout", &t.on_timeout),
        ("on_guard", &t.on_guard),
    ] {
        if let Some(a) = a
            && a != "next"
            && a != "stop"
            && !cfg.dmp.tasks.iter().any(|s| &s.name == a)
        {
            return bad(
                key(k),
                format!("'{a}' is neither 'next', 'stop' nor the name of a step"),
            );
        }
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

    /// A 7-joint cell with the task steps `steps` (TOML of `[[dmp.tasks]]`).
    fn steps(steps: &str) -> String {
        format!(
            "{}\n[dmp]\nmode = \"tasks\"\nrepeat = true\n{steps}\n",
            BASE.replace("joints = 2", "joints = 7")
        )
    }

    const PRESS: &str = "[[dmp.tasks]]\nname = \"press\"\nkind = \"press\"\n";
    const RETRACT: &str = "[[dmp.tasks]]\nname = \"back\"\nkind = \"retract\"\n";

    #[test]
    fn press_steps_take_their_keys_with_defaults() {
        let c = accepted(&steps(&format!(
            "{PRESS}speed_mm_s = 2.0\ntimeout_s = 4.0\nguard_nm = 3.0\nblank_s = 0.2\non_timeout = \"back\"\ndirection = [0.0, 0.0, -2.0]\n{RETRACT}"
        )));
        assert!(c.dmp.repeat);
        let p = &c.dmp.tasks[0];
        assert_eq!(p.kind, TaskKind::Press);
        assert_eq!(p.press_direction(), [0.0, 0.0, -1.0]);
        assert!((p.speed_m_s() - 0.002).abs() < 1e-15);
        assert_eq!((p.timeout(), p.guard(), p.blank()), (4.0, 3.0, 0.2));
        let r = &c.dmp.tasks[1];
        assert_eq!(r.kind, TaskKind::Retract);
        assert!(
            (r.speed_m_s() - 0.01).abs() < 1e-15,
            "retract default 10 mm/s"
        );
        let d = accepted(&steps(PRESS));
        assert_eq!(
            (
                d.dmp.tasks[0].timeout(),
                d.dmp.tasks[0].guard(),
                d.dmp.tasks[0].speed_m_s()
            ),
            (10.0, 5.0, 0.0015)
        );
    }

    #[test]
    fn press_rules_name_their_key() {
        assert_rules(&[
            (
                steps(&format!("{PRESS}file = \"a.json\"")),
                "dmp.tasks[0].file",
                "a press step has no 'file'",
            ),
            (
                steps(&format!("{RETRACT}timeout_s = 1.0")),
                "dmp.tasks[0].timeout_s",
                "a retract step has no 'timeout_s'",
            ),
            (
                steps("[[dmp.tasks]]\nname = \"a\"\nspeed_mm_s = 1.0\nfile = \"a.json\""),
                "dmp.tasks[0].speed_mm_s",
                "a dmp step has no 'speed_mm_s'",
            ),
            (
                steps("[[dmp.tasks]]\nname = \"a\""),
                "dmp.tasks[0].file",
                "needs a DMP file",
            ),
            (
                steps(&format!("{PRESS}direction = [0.0, 1.0]")),
                "dmp.tasks[0].direction",
                "not 3",
            ),
            (
                steps(&format!("{PRESS}direction = [0.0, 0.0, 0.0]")),
                "dmp.tasks[0].direction",
                "zero vector",
            ),
            (
                steps(&format!("{PRESS}direction = [0.0, nan, 1.0]")),
                "dmp.tasks[0].direction[1]",
                "not finite",
            ),
            (
                steps(&format!("{PRESS}speed_mm_s = -1.5")),
                "dmp.tasks[0].speed_mm_s",
                "above 0",
            ),
            (
                steps(&format!("{PRESS}timeout_s = inf")),
                "dmp.tasks[0].timeout_s",
                "finite",
            ),
            (
                steps(&format!("{PRESS}guard_nm = 0.0")),
                "dmp.tasks[0].guard_nm",
                "above 0",
            ),
            (
                steps(&format!("{PRESS}blank_s = 20.0")),
                "dmp.tasks[0].blank_s",
                "below the press's timeout (10 s)",
            ),
            (
                steps(&format!("{PRESS}on_snap = \"home\"")),
                "dmp.tasks[0].on_snap",
                "'home' is neither",
            ),
            (
                steps(&format!("{PRESS}{PRESS}")),
                "dmp.tasks[1].name",
                "unique",
            ),
            (
                steps("[[dmp.tasks]]\nname = \"p\"\nkind = \"push\""),
                "dmp.tasks[0].kind",
                "unknown variant `push`",
            ),
            (
                format!("{BASE}\n[dmp]\nmode = \"tasks\"\n{PRESS}"),
                "dmp.tasks[0].kind",
                "needs a 6- or 7-joint arm (robot.joints = 2)",
            ),
        ]);
    }
}
