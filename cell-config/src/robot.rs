//! `[robot]`: the arm, its limits, the simulated measurement conditions and
//! the scripted perturbations.

use serde::{Deserialize, Serialize};

use crate::error::{Invalid, bad, check_finite, check_non_negative, check_per_joint};
use crate::{CellConfig, MAX_JOINTS};

/// Where the joint states come from and the commands go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The built-in simulated arm.
    #[default]
    Sim,
    /// An ABB robot over Externally Guided Motion (UDP; `[robot.egm]`).
    /// Reserved: the config accepts it, robot-io refuses to start with it
    /// until the EGM backend is built (notes §36).
    Egm,
}

impl Backend {
    /// The backend's name in the config.
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Sim => "sim",
            Backend::Egm => "egm",
        }
    }

    /// Whether the backend measures joint torques (`JointState.tau`). The
    /// base EGM schema carries none, so over `egm` robot-io publishes zeros
    /// and the classifier, which decides on torques, says "no torque input"
    /// and decides nothing (notes §38). robot-io's
    /// `RobotBackend::measures_torque` says the same of each backend.
    pub fn measures_torque(self) -> bool {
        match self {
            Backend::Sim => true,
            Backend::Egm => false,
        }
    }
}

/// The robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// Backend: `sim` (the built-in simulated arm) or `egm` (an ABB robot
    /// over EGM, `[robot.egm]`; reserved, see [`Backend::Egm`]).
    #[serde(default)]
    pub backend: Backend,
    /// The EGM link (`backend = "egm"`; ignored by the simulated arm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub egm: Option<EgmConfig>,
    /// Robot model name (informational; selects the default limits).
    #[serde(default = "default_model")]
    pub model: String,
    /// Number of joints (1..=7; 6 and 7 are the real arms).
    pub joints: u32,
    /// Initial joint positions (rad); missing joints start at 0.
    #[serde(default)]
    pub initial_position: Vec<f64>,
    /// Lowest position per joint (rad), one value per joint; empty:
    /// [`DEFAULT_POSITION_LIMIT`] below 0 for every joint.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub position_min: Vec<f64>,
    /// Highest position per joint (rad), one value per joint; empty:
    /// [`DEFAULT_POSITION_LIMIT`] for every joint.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub position_max: Vec<f64>,
    /// Velocity limit per joint (rad/s); one value applies to all.
    pub max_velocity: Vec<f64>,
    /// Acceleration limit per joint (rad/s²); one value applies to all.
    pub max_acceleration: Vec<f64>,
    /// Simulated link inertia per joint for the torque model (kg m²); one
    /// value applies to all.
    #[serde(default = "default_inertia")]
    pub inertia: Vec<f64>,
    /// Simulated viscous friction per joint (Nm s/rad); one value applies to all.
    #[serde(default = "default_friction")]
    pub viscous_friction: Vec<f64>,
    /// Standard deviation of the simulated torque sensor noise (Nm).
    #[serde(default)]
    pub torque_noise: f64,
    /// Seed of every random number of the simulated arm.
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// Measurement conditions of the simulated arm (Paper II's realistic mode).
    #[serde(default)]
    pub conditions: ConditionsConfig,
    /// Scripted perturbations, like a human co-worker holding or pushing the
    /// arm; times are seconds since the cell started running.
    #[serde(default)]
    pub perturbations: Vec<PerturbationConfig>,
    /// A simulated snap-fit part under the tool (`backend = "sim"` only):
    /// with it, the simulated arm's joint torques come from the press
    /// physics the synthetic training data uses (snapfit's `physics`), and
    /// robot-io publishes the part's ground truth (`snap_truth`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub part: Option<PartConfig>,
    /// The longest lead-through demonstration robot-io records (s, 1..=600):
    /// its buffer is allocated for this many seconds when robot-io starts,
    /// and a recording that reaches it ends there, with a warning.
    #[serde(default = "default_demo_max_s")]
    pub demo_max_s: f64,
}

/// `[robot.part]`: snap-fit parts under the simulated arm's tool, one
/// after another. Each range `[lo, hi]` is drawn from per part (seeded by
/// `robot.seed`); the defaults are the synthetic training data's
/// (snapfit's `physics::PartRanges`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartConfig {
    /// The nominal top of a part, `[x, y, z]` in the arm's base frame (m).
    pub top: Vec<f64>,
    /// The tool point touches a part only within this horizontal distance
    /// of the top (m, > 0).
    #[serde(default = "default_part_radius")]
    pub radius: f64,
    /// After contact, the tool this far above the part's top has left it
    /// (m, > 0): the part is released and the next one placed.
    #[serde(default = "default_part_clearance")]
    pub clearance: f64,
    /// Each part's top lies this far above the nominal top (m; negative:
    /// below).
    #[serde(default = "default_height_jitter")]
    pub height_jitter: Vec<f64>,
    /// Force at which a part snaps (N, > 0).
    #[serde(default = "default_snap_force")]
    pub snap_force: Vec<f64>,
    /// Contact stiffness before the snap (N/m, > 0).
    #[serde(default = "default_stiffness")]
    pub stiffness: Vec<f64>,
    /// Share of the force lost at the snap (0..1).
    #[serde(default = "default_drop_share")]
    pub drop_share: Vec<f64>,
    /// Samples the drop takes (drawn in [lo, hi), truncated; >= 1).
    #[serde(default = "default_drop_samples")]
    pub drop_samples: Vec<f64>,
    /// Ringing after the snap: frequency (Hz, > 0).
    #[serde(default = "default_ring_hz")]
    pub ring_hz: Vec<f64>,
    /// Ringing after the snap: decay time (s, > 0).
    #[serde(default = "default_ring_tau_s")]
    pub ring_tau_s: Vec<f64>,
    /// Sideways tilt of the contact force (its horizontal share, >= 0).
    #[serde(default = "default_tilt")]
    pub tilt: Vec<f64>,
    /// Share of parts that never snap (touches, hard negatives; 0..=1).
    #[serde(default = "default_touch_share")]
    pub touch_share: f64,
    /// Share of parts that come with a bump on the tool (0..=1).
    #[serde(default = "default_bump_share")]
    pub bump_share: f64,
    /// A bump's start: seconds after the tool, moving down, came within
    /// 3 mm of the part's top (>= 0).
    #[serde(default = "default_bump_start_s")]
    pub bump_start_s: Vec<f64>,
    /// A bump's length (samples, truncated; >= 1).
    #[serde(default = "default_bump_samples")]
    pub bump_samples: Vec<f64>,
    /// A bump's peak force (N, >= 0).
    #[serde(default = "default_bump_force")]
    pub bump_force: Vec<f64>,
}

fn default_part_radius() -> f64 {
    0.02
}
fn default_part_clearance() -> f64 {
    0.001
}
fn default_height_jitter() -> Vec<f64> {
    vec![-0.00075, 0.00075]
}
fn default_snap_force() -> Vec<f64> {
    vec![2.5, 4.5]
}
fn default_stiffness() -> Vec<f64> {
    vec![2000.0, 5000.0]
}
fn default_drop_share() -> Vec<f64> {
    vec![0.55, 0.75]
}
fn default_drop_samples() -> Vec<f64> {
    vec![5.0, 9.0]
}
fn default_ring_hz() -> Vec<f64> {
    vec![25.0, 50.0]
}
fn default_ring_tau_s() -> Vec<f64> {
    vec![0.01, 0.03]
}
fn default_tilt() -> Vec<f64> {
    vec![0.0, 0.15]
}
fn default_touch_share() -> f64 {
    10.0 / 60.0
}
fn default_bump_share() -> f64 {
    0.4
}
fn default_bump_start_s() -> Vec<f64> {
    vec![0.3, 1.5]
}
fn default_bump_samples() -> Vec<f64> {
    vec![15.0, 40.0]
}
fn default_bump_force() -> Vec<f64> {
    vec![0.5, 2.0]
}

impl PartConfig {
    /// A range's `(lo, hi)` (validated: two values).
    pub fn range(values: &[f64]) -> (f64, f64) {
        (
            values.first().copied().unwrap_or(0.0),
            values.get(1).copied().unwrap_or(0.0),
        )
    }

    /// The ranges by key, with the lowest value each allows and whether
    /// that bound is exclusive.
    fn ranges(&self) -> [(&'static str, &[f64], f64, bool); 11] {
        [
            (
                "height_jitter",
                &self.height_jitter,
                f64::NEG_INFINITY,
                false,
            ),
            ("snap_force", &self.snap_force, 0.0, true),
            ("stiffness", &self.stiffness, 0.0, true),
            ("drop_share", &self.drop_share, 0.0, false),
            ("drop_samples", &self.drop_samples, 1.0, false),
            ("ring_hz", &self.ring_hz, 0.0, true),
            ("ring_tau_s", &self.ring_tau_s, 0.0, true),
            ("tilt", &self.tilt, 0.0, false),
            ("bump_start_s", &self.bump_start_s, 0.0, false),
            ("bump_samples", &self.bump_samples, 1.0, false),
            ("bump_force", &self.bump_force, 0.0, false),
        ]
    }
}

/// The rules of `[robot.part]`.
fn validate_part(r: &RobotSection) -> Result<(), Invalid> {
    let Some(p) = &r.part else {
        return Ok(());
    };
    if r.backend != Backend::Sim {
        return bad(
            "robot.part",
            format!(
                "a simulated part needs backend \"sim\" (backend \"{}\" presses real parts; remove [robot.part])",
                r.backend.as_str()
            ),
        );
    }
    if !(r.joints == 6 || r.joints == 7) {
        return bad(
            "robot.part",
            format!(
                "needs an arm of 6 or 7 joints (the part is placed for the iiwa-like kinematics), robot.joints = {}",
                r.joints
            ),
        );
    }
    if p.top.len() != 3 {
        return bad(
            "robot.part.top",
            format!("needs 3 values [x, y, z] (m), has {}", p.top.len()),
        );
    }
    check_finite(&p.top, "robot.part.top", None)?;
    for (key, v) in [
        ("robot.part.radius", p.radius),
        ("robot.part.clearance", p.clearance),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return bad(key, format!("{v} m must be a finite value > 0"));
        }
    }
    for (key, v) in [
        ("robot.part.touch_share", p.touch_share),
        ("robot.part.bump_share", p.bump_share),
    ] {
        if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
            return bad(key, format!("{v} is outside [0, 1]"));
        }
    }
    for (name, values, min, exclusive) in p.ranges() {
        let key = format!("robot.part.{name}");
        if values.len() != 2 {
            return bad(
                key,
                format!("needs 2 values [lo, hi], has {}", values.len()),
            );
        }
        check_finite(values, &key, None)?;
        let (lo, hi) = PartConfig::range(values);
        if lo > hi {
            return bad(key, format!("[{lo}, {hi}]: lo must not exceed hi"));
        }
        if (exclusive && lo <= min) || lo < min {
            let op = if exclusive { ">" } else { ">=" };
            return bad(format!("{key}[0]"), format!("{lo} must be {op} {min}"));
        }
    }
    let (_, hi) = PartConfig::range(&p.drop_share);
    if hi >= 1.0 {
        return bad(
            "robot.part.drop_share[1]",
            format!("{hi} must be below 1 (a share of the force)"),
        );
    }
    Ok(())
}

/// `[robot.egm]`: where robot-io meets the robot's EGM messages.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EgmConfig {
    /// The local address robot-io listens on for the robot's `EgmRobot`
    /// datagrams (an IP address; `0.0.0.0`: every interface).
    #[serde(default = "default_egm_address")]
    pub address: String,
    /// The UDP port (1..=65535; the robot controller's UDP device sends to it).
    pub port: u16,
    /// Silence from the robot longer than this is a fault: safe stop (ms,
    /// 1..=10000).
    #[serde(default = "default_egm_timeout_ms")]
    pub timeout_ms: u32,
    /// The robot controller's IP address: datagrams from any other address
    /// are ignored and counted (`foreign`). Unset: any sender is taken.
    #[serde(default)]
    pub controller: Option<String>,
}

fn default_egm_address() -> String {
    "0.0.0.0".into()
}

/// The default of `robot.egm.timeout_ms`.
pub const DEFAULT_EGM_TIMEOUT_MS: u32 = 100;

fn default_egm_timeout_ms() -> u32 {
    DEFAULT_EGM_TIMEOUT_MS
}

/// The rules of `[robot.egm]` (and that `backend = "egm"` has one).
fn validate_egm(r: &RobotSection) -> Result<(), Invalid> {
    let Some(e) = &r.egm else {
        if r.backend == Backend::Egm {
            return bad(
                "robot.egm",
                "backend \"egm\" needs a [robot.egm] table with at least port",
            );
        }
        return Ok(());
    };
    if e.address.parse::<std::net::IpAddr>().is_err() {
        return bad(
            "robot.egm.address",
            format!("'{}' is not an IP address", e.address),
        );
    }
    if e.port == 0 {
        return bad("robot.egm.port", "0 is out of range 1..=65535");
    }
    if let Some(c) = &e.controller
        && c.parse::<std::net::IpAddr>().is_err()
    {
        return bad(
            "robot.egm.controller",
            format!("'{c}' is not an IP address"),
        );
    }
    if !(1..=10_000).contains(&e.timeout_ms) {
        return bad(
            "robot.egm.timeout_ms",
            format!("{} ms is out of range 1..=10000 ms", e.timeout_ms),
        );
    }
    Ok(())
}

/// The default of `robot.demo_max_s` (s).
pub const DEFAULT_DEMO_MAX_S: f64 = 120.0;

fn default_demo_max_s() -> f64 {
    DEFAULT_DEMO_MAX_S
}

/// Noise and delay of the simulated arm's measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConditionsConfig {
    /// Samples between the arm and what the controller sees (3 = 12 ms).
    #[serde(default)]
    pub delay_samples: u32,
    /// σ of white position measurement noise (m or rad).
    #[serde(default)]
    pub position_noise: f64,
    /// σ of a slowly varying position error (kinematics error).
    #[serde(default)]
    pub slow_error: f64,
    /// Correlation time of the slowly varying error (s).
    #[serde(default = "default_slow_tau")]
    pub slow_error_tau_s: f64,
    /// σ of white velocity process noise per sample.
    #[serde(default)]
    pub velocity_noise: f64,
}

impl Default for ConditionsConfig {
    fn default() -> Self {
        Self {
            delay_samples: 0,
            position_noise: 0.0,
            slow_error: 0.0,
            slow_error_tau_s: default_slow_tau(),
            velocity_noise: 0.0,
        }
    }
}

/// What a scripted perturbation does to the arm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum PerturbationKind {
    /// The arm is held still during `[t0, t1)`.
    Stop,
    /// The arm is pushed at `velocity` during `[t0, t1)`.
    Move,
    /// The arm's velocity follows the piecewise linear `knots`.
    VelocityProfile,
    /// The arm's acceleration follows the piecewise linear `knots`.
    AccelProfile,
}

impl PerturbationKind {
    /// The kind's name in the config.
    pub fn as_str(self) -> &'static str {
        match self {
            PerturbationKind::Stop => "stop",
            PerturbationKind::Move => "move",
            PerturbationKind::VelocityProfile => "velocity-profile",
            PerturbationKind::AccelProfile => "accel-profile",
        }
    }
}

/// One scripted perturbation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbationConfig {
    /// `stop` (the arm is held), `move` (pushed at `velocity`),
    /// `velocity-profile` or `accel-profile` (piecewise linear `knots`).
    pub kind: PerturbationKind,
    /// Start (s) of `stop` and `move`.
    #[serde(default)]
    pub t0: f64,
    /// End (s) of `stop` and `move`.
    #[serde(default)]
    pub t1: f64,
    /// Imposed velocity of `move`, per joint (one value applies to all).
    #[serde(default)]
    pub velocity: Vec<f64>,
    /// Joints affected (empty: all).
    #[serde(default)]
    pub joints: Vec<u32>,
    /// Knots `[t, v_0, v_1, ...]` of the profiles.
    #[serde(default)]
    pub knots: Vec<Vec<f64>>,
}

/// The position limit of a joint without `robot.position_min` /
/// `robot.position_max` (rad): ±2.9 rad, about ±166°, inside the range of
/// every joint of the common 6- and 7-axis arms.
pub const DEFAULT_POSITION_LIMIT: f64 = 2.9;

impl RobotSection {
    /// The position limits per joint (rad): `(min, max)`, the defaults
    /// where the config gives none (entries beyond `joints` are 0).
    pub fn position_limits(&self) -> ([f64; MAX_JOINTS], [f64; MAX_JOINTS]) {
        let n = (self.joints as usize).min(MAX_JOINTS);
        let mut min = [0.0; MAX_JOINTS];
        let mut max = [0.0; MAX_JOINTS];
        for j in 0..n {
            min[j] = self
                .position_min
                .get(j)
                .copied()
                .unwrap_or(-DEFAULT_POSITION_LIMIT);
            max[j] = self
                .position_max
                .get(j)
                .copied()
                .unwrap_or(DEFAULT_POSITION_LIMIT);
        }
        (min, max)
    }

    /// `values` expanded to one entry per joint (a single value applies to all).
    pub fn per_joint(values: &[f64], joints: u32) -> [f64; MAX_JOINTS] {
        let mut out = [0.0; MAX_JOINTS];
        for (j, o) in out.iter_mut().enumerate().take(joints as usize) {
            *o = if values.len() == 1 {
                values[0]
            } else {
                values.get(j).copied().unwrap_or(0.0)
            };
        }
        out
    }
}

fn default_model() -> String {
    "sim-7dof".into()
}
fn default_inertia() -> Vec<f64> {
    vec![0.5]
}
fn default_friction() -> Vec<f64> {
    vec![0.2]
}
fn default_seed() -> u64 {
    1
}
fn default_slow_tau() -> f64 {
    1.0
}

/// The rules of `[robot]` but its conditions and perturbations.
pub(crate) fn validate(cfg: &CellConfig) -> Result<(), Invalid> {
    // `robot.backend` is a closed set: serde refuses an unknown one.
    let r = &cfg.robot;
    if !(1..=MAX_JOINTS as u32).contains(&r.joints) {
        return bad(
            "robot.joints",
            format!("{} is out of range 1..={MAX_JOINTS}", r.joints),
        );
    }
    let n = r.joints as usize;
    if r.initial_position.len() > n {
        return bad(
            "robot.initial_position",
            format!("has {} values for {n} joints", r.initial_position.len()),
        );
    }
    check_finite(&r.initial_position, "robot.initial_position", None)?;
    if !(r.demo_max_s.is_finite() && (1.0..=600.0).contains(&r.demo_max_s)) {
        return bad(
            "robot.demo_max_s",
            format!("{} s is out of range [1, 600] s", r.demo_max_s),
        );
    }
    validate_position_limits(r)?;
    validate_egm(r)?;
    validate_part(r)?;
    for (key, values) in [
        ("robot.max_velocity", &r.max_velocity),
        ("robot.max_acceleration", &r.max_acceleration),
        ("robot.inertia", &r.inertia),
    ] {
        check_per_joint(values, key, n, Some(|v: f64| v > 0.0))?;
    }
    check_per_joint(
        &r.viscous_friction,
        "robot.viscous_friction",
        n,
        Some(|v: f64| v >= 0.0),
    )?;
    check_non_negative("robot.torque_noise", r.torque_noise)
}

/// The position limits: one finite value per joint each, min below max,
/// the start pose (`robot.initial_position`, missing joints at 0) inside.
fn validate_position_limits(r: &RobotSection) -> Result<(), Invalid> {
    let n = r.joints as usize;
    for (key, values) in [
        ("robot.position_min", &r.position_min),
        ("robot.position_max", &r.position_max),
    ] {
        if !values.is_empty() && values.len() != n {
            return bad(
                key,
                format!("has {} values for {n} joints (one per joint)", values.len()),
            );
        }
        check_finite(values, key, None)?;
    }
    let (min, max) = r.position_limits();
    for j in 0..n {
        if min[j] >= max[j] {
            return bad(
                format!("robot.position_max[{j}]"),
                format!(
                    "{} must be above robot.position_min[{j}] = {}",
                    max[j], min[j]
                ),
            );
        }
    }
    for j in 0..n {
        let q = r.initial_position.get(j).copied().unwrap_or(0.0);
        if !(min[j]..=max[j]).contains(&q) {
            return bad(
                format!("robot.initial_position[{j}]"),
                format!(
                    "{q} rad is outside the joint's position limits [{}, {}] (robot.position_min, robot.position_max)",
                    min[j], max[j]
                ),
            );
        }
    }
    Ok(())
}

/// The rules of `[robot.conditions]` and `[[robot.perturbations]]`.
pub(crate) fn validate_conditions(cfg: &CellConfig) -> Result<(), Invalid> {
    let r = &cfg.robot;
    let n = r.joints as usize;
    let cond = &r.conditions;
    if cond.delay_samples > 250 {
        return bad(
            "robot.conditions.delay_samples",
            format!("{} is out of range 0..=250", cond.delay_samples),
        );
    }
    for (key, v) in [
        ("robot.conditions.position_noise", cond.position_noise),
        ("robot.conditions.slow_error", cond.slow_error),
        ("robot.conditions.velocity_noise", cond.velocity_noise),
    ] {
        check_non_negative(key, v)?;
    }
    if !(cond.slow_error_tau_s.is_finite() && cond.slow_error_tau_s > 0.0) {
        return bad(
            "robot.conditions.slow_error_tau_s",
            format!("{} must be a finite value > 0", cond.slow_error_tau_s),
        );
    }
    for (i, p) in r.perturbations.iter().enumerate() {
        let key = |k: &str| format!("robot.perturbations[{i}].{k}");
        match p.kind {
            PerturbationKind::Stop | PerturbationKind::Move => {
                if !(p.t0.is_finite() && p.t1.is_finite() && p.t0 >= 0.0 && p.t1 > p.t0) {
                    return bad(
                        key("t1"),
                        format!("window [{}, {}) must have 0 <= t0 < t1", p.t0, p.t1),
                    );
                }
                if p.kind == PerturbationKind::Move {
                    check_per_joint(&p.velocity, &key("velocity"), n, None)?;
                }
            }
            PerturbationKind::VelocityProfile | PerturbationKind::AccelProfile => {
                if p.knots.len() < 2 {
                    return bad(key("knots"), "needs at least 2 knots");
                }
                let mut last = f64::NEG_INFINITY;
                for (k, knot) in p.knots.iter().enumerate() {
                    let kkey = format!("robot.perturbations[{i}].knots[{k}]");
                    if knot.len() != n + 1 {
                        return bad(
                            kkey,
                            format!("needs [t, then {n} values], has {} values", knot.len()),
                        );
                    }
                    check_finite(knot, &kkey, None)?;
                    if knot[0] <= last {
                        return bad(kkey, "knot times must increase");
                    }
                    last = knot[0];
                }
            }
        }
        if let Some(j) = p.joints.iter().find(|&&j| j >= r.joints) {
            return bad(
                key("joints"),
                format!("joint {j} does not exist ({n} joints)"),
            );
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{accepted, assert_rules, with};

    fn perturbation(body: &str) -> String {
        // `with` merges tables, not arrays: the base has no perturbations.
        format!(
            "{}\n[[robot.perturbations]]\n{body}\n",
            crate::testing::BASE
        )
    }

    #[test]
    fn every_rule_names_its_key() {
        assert_rules(&[
            (
                with("[robot]\nbackend = \"real\""),
                "robot.backend",
                "unknown variant `real`",
            ),
            (
                with("[robot]\nbackend = \"egm\""),
                "robot.egm",
                "needs a [robot.egm] table",
            ),
            (
                with(
                    "[robot]\nbackend = \"egm\"\n[robot.egm]\naddress = \"localhost\"\nport = 6510",
                ),
                "robot.egm.address",
                "'localhost' is not an IP address",
            ),
            (
                with("[robot.egm]\nport = 0"),
                "robot.egm.port",
                "0 is out of range 1..=65535",
            ),
            (
                with("[robot.egm]\nport = 6510\ntimeout_ms = 0"),
                "robot.egm.timeout_ms",
                "0 ms is out of range 1..=10000 ms",
            ),
            (
                with("[robot.egm]\nport = 6510\nrate = 4"),
                "robot.egm.rate",
                "unknown field `rate`",
            ),
            (
                with("[robot]\njoints = 0"),
                "robot.joints",
                "out of range 1..=7",
            ),
            (
                with("[robot]\njoints = 8"),
                "robot.joints",
                "out of range 1..=7",
            ),
            (
                with("[robot]\ninitial_position = [0.0, 0.0, 0.0]"),
                "robot.initial_position",
                "has 3 values for 2 joints",
            ),
            (
                with("[robot]\ninitial_position = [0.0, nan]"),
                "robot.initial_position[1]",
                "not finite",
            ),
            (
                with("[robot]\nposition_min = [-1.0]"),
                "robot.position_min",
                "has 1 values for 2 joints",
            ),
            (
                with("[robot]\nposition_max = [1.0, 1.0, 1.0]"),
                "robot.position_max",
                "has 3 values for 2 joints",
            ),
            (
                with("[robot]\nposition_max = [1.0, inf]"),
                "robot.position_max[1]",
                "not finite",
            ),
            (
                with("[robot]\nposition_min = [nan, -1.0]"),
                "robot.position_min[0]",
                "not finite",
            ),
            (
                with("[robot]\nposition_min = [-1.0, 1.0]\nposition_max = [1.0, 1.0]"),
                "robot.position_max[1]",
                "1 must be above robot.position_min[1] = 1",
            ),
            (
                with("[robot]\nposition_min = [-1.0, 3.0]"),
                "robot.position_max[1]",
                "2.9 must be above robot.position_min[1] = 3",
            ),
            (
                with("[robot]\ninitial_position = [0.0, 3.0]"),
                "robot.initial_position[1]",
                "3 rad is outside the joint's position limits [-2.9, 2.9]",
            ),
            (
                // A joint the start pose leaves out starts at 0.
                with(
                    "[robot]\ninitial_position = [0.5]\nposition_min = [0.0, 0.5]\nposition_max = [1.0, 1.0]",
                ),
                "robot.initial_position[1]",
                "0 rad is outside the joint's position limits [0.5, 1]",
            ),
            (
                with("[robot]\nmax_velocity = [1.0, 2.0, 3.0]"),
                "robot.max_velocity",
                "needs 1 value or 2",
            ),
            (
                with("[robot]\nmax_velocity = [0.0]"),
                "robot.max_velocity[0]",
                "out of range",
            ),
            (
                with("[robot]\nmax_acceleration = [-1.0]"),
                "robot.max_acceleration[0]",
                "out of range",
            ),
            (
                with("[robot]\ninertia = [1.0, 0.0]"),
                "robot.inertia[1]",
                "out of range",
            ),
            (
                with("[robot]\nviscous_friction = [-0.1]"),
                "robot.viscous_friction[0]",
                "out of range",
            ),
            (
                with("[robot]\ntorque_noise = -1.0"),
                "robot.torque_noise",
                "finite value >= 0",
            ),
            (
                with("[robot.conditions]\ndelay_samples = 251"),
                "robot.conditions.delay_samples",
                "0..=250",
            ),
            (
                with("[robot.conditions]\nposition_noise = -1.0"),
                "robot.conditions.position_noise",
                ">= 0",
            ),
            (
                with("[robot.conditions]\nslow_error = inf"),
                "robot.conditions.slow_error",
                ">= 0",
            ),
            (
                with("[robot.conditions]\nvelocity_noise = -1e-3"),
                "robot.conditions.velocity_noise",
                ">= 0",
            ),
            (
                with("[robot.conditions]\nslow_error_tau_s = 0.0"),
                "robot.conditions.slow_error_tau_s",
                "> 0",
            ),
            (
                perturbation("kind = \"shove\""),
                "robot.perturbations[0].kind",
                "unknown variant `shove`",
            ),
            (
                perturbation("kind = \"stop\"\nt0 = 2.0\nt1 = 1.0"),
                "robot.perturbations[0].t1",
                "0 <= t0 < t1",
            ),
            (
                perturbation("kind = \"move\"\nt0 = -1.0\nt1 = 1.0\nvelocity = [0.1]"),
                "robot.perturbations[0].t1",
                "0 <= t0 < t1",
            ),
            (
                perturbation("kind = \"move\"\nt1 = 1.0\nvelocity = [0.1, 0.1, 0.1]"),
                "robot.perturbations[0].velocity",
                "needs 1 value or 2",
            ),
            (
                perturbation("kind = \"velocity-profile\"\nknots = [[0.0, 1.0, 1.0]]"),
                "robot.perturbations[0].knots",
                "at least 2 knots",
            ),
            (
                perturbation("kind = \"accel-profile\"\nknots = [[0.0, 1.0, 1.0], [1.0, 1.0]]"),
                "robot.perturbations[0].knots[1]",
                "needs [t, then 2 values], has 2",
            ),
            (
                perturbation(
                    "kind = \"accel-profile\"\nknots = [[0.0, 1.0, 1.0], [1.0, nan, 1.0]]",
                ),
                "robot.perturbations[0].knots[1][1]",
                "not finite",
            ),
            (
                perturbation(
                    "kind = \"velocity-profile\"\nknots = [[1.0, 1.0, 1.0], [1.0, 0.0, 0.0]]",
                ),
                "robot.perturbations[0].knots[1]",
                "times must increase",
            ),
            (
                perturbation("kind = \"stop\"\nt1 = 1.0\njoints = [2]"),
                "robot.perturbations[0].joints",
                "joint 2 does not exist",
            ),
        ]);
    }

    /// The base with a 7-joint arm and a part (`extra` merged into `[robot.part]`).
    fn part(extra: &str) -> String {
        let top = if extra.contains("top =") {
            ""
        } else {
            "top = [0.5, 0.0, 0.2]\n"
        };
        with(&format!("[robot]\njoints = 7\n[robot.part]\n{top}{extra}"))
    }

    #[test]
    fn every_part_rule_names_its_key() {
        assert_rules(&[
            (
                with(
                    "[robot]\njoints = 7\nbackend = \"egm\"\n[robot.egm]\nport = 6510\n[robot.part]\ntop = [0.5, 0.0, 0.2]",
                ),
                "robot.part",
                "a simulated part needs backend \"sim\"",
            ),
            (
                with("[robot.part]\ntop = [0.5, 0.0, 0.2]"),
                "robot.part",
                "needs an arm of 6 or 7 joints",
            ),
            (part("top = [0.5, 0.0]"), "robot.part.top", "needs 3 values"),
            (
                part("top = [0.5, nan, 0.2]"),
                "robot.part.top[1]",
                "not finite",
            ),
            (part("radius = 0.0"), "robot.part.radius", "> 0"),
            (part("clearance = -0.001"), "robot.part.clearance", "> 0"),
            (
                part("touch_share = 1.5"),
                "robot.part.touch_share",
                "outside [0, 1]",
            ),
            (
                part("bump_share = -0.1"),
                "robot.part.bump_share",
                "outside [0, 1]",
            ),
            (
                part("bump_share = nan"),
                "robot.part.bump_share",
                "outside [0, 1]",
            ),
            (
                part("stiffness = [-2000.0, 5000.0]"),
                "robot.part.stiffness[0]",
                "-2000 must be > 0",
            ),
            (
                part("stiffness = [5000.0, 2000.0]"),
                "robot.part.stiffness",
                "lo must not exceed hi",
            ),
            (
                part("stiffness = [2000.0]"),
                "robot.part.stiffness",
                "needs 2 values [lo, hi], has 1",
            ),
            (
                part("snap_force = [nan, 4.5]"),
                "robot.part.snap_force[0]",
                "not finite",
            ),
            (
                part("snap_force = [0.0, 4.5]"),
                "robot.part.snap_force[0]",
                "must be > 0",
            ),
            (
                part("drop_share = [0.5, 1.0]"),
                "robot.part.drop_share[1]",
                "below 1",
            ),
            (
                part("drop_share = [-0.1, 0.5]"),
                "robot.part.drop_share[0]",
                ">= 0",
            ),
            (
                part("drop_samples = [0.0, 9.0]"),
                "robot.part.drop_samples[0]",
                ">= 1",
            ),
            (
                part("ring_hz = [0.0, 50.0]"),
                "robot.part.ring_hz[0]",
                "> 0",
            ),
            (
                part("ring_tau_s = [0.03, 0.01]"),
                "robot.part.ring_tau_s",
                "lo must not exceed hi",
            ),
            (part("tilt = [-0.1, 0.1]"), "robot.part.tilt[0]", ">= 0"),
            (
                part("height_jitter = [0.001, inf]"),
                "robot.part.height_jitter[1]",
                "not finite",
            ),
            (
                part("bump_start_s = [-1.0, 1.0]"),
                "robot.part.bump_start_s[0]",
                ">= 0",
            ),
            (
                part("bump_samples = [0.5, 40.0]"),
                "robot.part.bump_samples[0]",
                ">= 1",
            ),
            (
                part("bump_force = [2.0, 0.5]"),
                "robot.part.bump_force",
                "lo must not exceed hi",
            ),
            (
                part("speed = 1.0"),
                "robot.part.speed",
                "unknown field `speed`",
            ),
        ]);
    }

    #[test]
    fn a_part_takes_the_synthetic_datas_defaults_and_round_trips() {
        let c = accepted(&part(""));
        let p = c.robot.part.clone().expect("a part");
        assert_eq!(p.snap_force, [2.5, 4.5]);
        assert_eq!(p.stiffness, [2000.0, 5000.0]);
        assert_eq!(p.radius, 0.02);
        assert!((p.touch_share - 1.0 / 6.0).abs() < 1e-12);
        let again = crate::CellConfig::parse(&c.to_toml(), "again.toml").unwrap();
        assert_eq!(again.robot, c.robot);
        // A fixed value is a range of one.
        let c = accepted(&part("stiffness = [3000.0, 3000.0]\ntouch_share = 0.0"));
        assert_eq!(
            PartConfig::range(&c.robot.part.unwrap().stiffness),
            (3000.0, 3000.0)
        );
        assert!(accepted(crate::testing::BASE).robot.part.is_none());
    }

    #[test]
    fn perturbation_kinds_keep_their_spellings() {
        for (text, kind) in [
            ("kind = \"stop\"\nt1 = 1.0", PerturbationKind::Stop),
            (
                "kind = \"move\"\nt1 = 1.0\nvelocity = [0.1]",
                PerturbationKind::Move,
            ),
            (
                "kind = \"velocity-profile\"\nknots = [[0.0, 1.0, 1.0], [1.0, 0.0, 0.0]]",
                PerturbationKind::VelocityProfile,
            ),
            (
                "kind = \"accel-profile\"\nknots = [[0.0, 1.0, 1.0], [1.0, 0.0, 0.0]]",
                PerturbationKind::AccelProfile,
            ),
        ] {
            let c = accepted(&perturbation(text));
            assert_eq!(c.robot.perturbations[0].kind, kind);
            assert!(text.contains(kind.as_str()));
        }
        assert_eq!(accepted(crate::testing::BASE).robot.backend, Backend::Sim);
        // `egm` is reserved: accepted with its link, the defaults filled in.
        let egm = accepted(&with(
            "[robot]\nbackend = \"egm\"\n[robot.egm]\nport = 6510",
        ));
        assert_eq!(egm.robot.backend, Backend::Egm);
        // The base EGM schema has no torques; the simulator has its model.
        assert!(!Backend::Egm.measures_torque());
        assert!(Backend::Sim.measures_torque());
        assert_eq!(
            egm.robot.egm,
            Some(EgmConfig {
                address: "0.0.0.0".into(),
                port: 6510,
                timeout_ms: DEFAULT_EGM_TIMEOUT_MS,
                controller: None,
            })
        );
    }

    #[test]
    fn position_limits_default_to_2_9_rad_and_round_trip() {
        let c = accepted(crate::testing::BASE);
        let (min, max) = c.robot.position_limits();
        assert_eq!(&min[..3], &[-2.9, -2.9, 0.0]);
        assert_eq!(&max[..3], &[2.9, 2.9, 0.0]);
        assert!(
            !c.to_toml().contains("position_m"),
            "defaults are not written"
        );
        let c = accepted(&with(
            "[robot]\ninitial_position = [0.5, -0.5]\nposition_min = [0.5, -1.0]\nposition_max = [1.0, 2.0]",
        ));
        assert_eq!(c.robot.position_limits().0[..2], [0.5, -1.0]);
        assert_eq!(c.robot.position_limits().1[..2], [1.0, 2.0]);
        let again = crate::CellConfig::parse(&c.to_toml(), "again.toml").unwrap();
        assert_eq!(again.robot, c.robot);
    }

    #[test]
    fn per_joint_expands_one_value() {
        let v = RobotSection::per_joint(&[2.0], 3);
        assert_eq!(&v[..4], &[2.0, 2.0, 2.0, 0.0]);
        let v = RobotSection::per_joint(&[1.0, 2.0], 3);
        assert_eq!(&v[..3], &[1.0, 2.0, 0.0]);
    }
}
