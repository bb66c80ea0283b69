//! The cell configuration (`config/cell.toml`).
//!
//! One file describes the whole cell: its instance name, rates and budgets,
//! the robot model and limits, the laws of each process, and how the
//! launcher starts and supervises each process. Unknown keys are rejected;
//! every error names the file, the key and what is wrong.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use shared_types::MAX_JOINTS;

/// A configuration error: which file, which key, what is wrong.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("config file '{file}': cannot read: {source}")]
    Read {
        /// The file.
        file: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// The file is not valid TOML or does not match the schema.
    #[error("config file '{file}': key '{key}': {message}")]
    Parse {
        /// The file.
        file: String,
        /// Dotted path of the offending key (`<root>` for the whole file).
        key: String,
        /// What is wrong.
        message: String,
    },
    /// A value is out of range or inconsistent with another.
    #[error("config file '{file}': key '{key}': {message}")]
    Invalid {
        /// The file.
        file: String,
        /// Dotted path of the offending key.
        key: String,
        /// What is wrong.
        message: String,
    },
}

impl ConfigError {
    /// The dotted key the error is about.
    pub fn key(&self) -> Option<&str> {
        match self {
            ConfigError::Read { .. } => None,
            ConfigError::Parse { key, .. } | ConfigError::Invalid { key, .. } => Some(key),
        }
    }
}

/// The whole cell.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellConfig {
    /// Cell-wide settings.
    pub cell: CellSection,
    /// The robot and its backend.
    pub robot: RobotSection,
    /// The motion generator.
    #[serde(default)]
    pub dmp: DmpSection,
    /// The feedback controller.
    #[serde(default)]
    pub controller: ControllerSection,
    /// The snap-fit classifier.
    #[serde(default)]
    pub classifier: ClassifierSection,
    /// The logger.
    #[serde(default)]
    pub logger: LoggerSection,
    /// Supervised processes by name.
    pub processes: BTreeMap<String, ProcessConfig>,
}

/// Cell-wide settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellSection {
    /// Instance name: separates the shared memory of cells on one machine.
    #[serde(default = "default_instance")]
    pub instance: String,
    /// Control rate of robot-io (Hz).
    #[serde(default = "default_rate")]
    pub rate_hz: u32,
    /// How long robot-io waits for the command answering a state (µs).
    #[serde(default = "default_budget")]
    pub command_budget_us: u32,
    /// A clock wake-up later than this is reported as an overrun (µs).
    #[serde(default = "default_overrun")]
    pub overrun_threshold_us: u32,
    /// Cycles the last command is held when commands are missing, before the
    /// safe stop begins.
    #[serde(default = "default_hold")]
    pub hold_cycles: u32,
    /// Heartbeat period of every process (ms).
    #[serde(default = "default_heartbeat")]
    pub heartbeat_ms: u32,
    /// A process with no heartbeat for this long is reported unresponsive (ms).
    #[serde(default = "default_stall")]
    pub stall_timeout_ms: u32,
    /// How long a process may take to report readiness (ms).
    #[serde(default = "default_ready")]
    pub ready_timeout_ms: u32,
    /// How long the ordered shutdown waits for a process before SIGKILL (ms).
    #[serde(default = "default_shutdown")]
    pub shutdown_timeout_ms: u32,
    /// Busy-poll instead of sleeping on events (costs a whole core per process).
    #[serde(default)]
    pub busy_poll: bool,
}

/// The robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSection {
    /// Backend: `sim` (the built-in simulated arm).
    #[serde(default = "default_backend")]
    pub backend: String,
    /// Robot model name (informational; selects the default limits).
    #[serde(default = "default_model")]
    pub model: String,
    /// Number of joints (1..=7; 6 and 7 are the real arms).
    pub joints: u32,
    /// Initial joint positions (rad); missing joints start at 0.
    #[serde(default)]
    pub initial_position: Vec<f64>,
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

/// One scripted perturbation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerturbationConfig {
    /// `stop` (the arm is held), `move` (pushed at `velocity`),
    /// `velocity-profile` or `accel-profile` (piecewise linear `knots`).
    pub kind: String,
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

impl RobotSection {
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

/// The motion generator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DmpSection {
    /// What the generator does: `hold` the position latched when the arm
    /// started following, or `sine`: a jog test that moves every joint
    /// sinusoidally about that position.
    #[serde(default = "default_dmp_mode")]
    pub mode: String,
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
            mode: default_dmp_mode(),
            sine_amplitude: default_sine_amplitude(),
            sine_period_s: default_sine_period(),
            tasks: Vec::new(),
            alpha_e: default_alpha_e(),
            k_c: default_k_c(),
            k_t: 0.0,
        }
    }
}

/// The feedback controller.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// Control law: `twodof` (feedback plus feedforward of ÿ_c, Paper II) or
    /// `baseline` (high-gain PD, Ijspeert et al. 2013).
    #[serde(default = "default_law")]
    pub law: String,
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
            law: default_law(),
            kp: None,
            kv: None,
            velocity_filter_hz: default_velocity_filter(),
        }
    }
}

/// The snap-fit classifier.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassifierSection {
    /// Detector: `torque-rate` (the classic threshold on |dτ/dt|) or `rnn`
    /// (Paper III's recurrent network, from `model`).
    #[serde(default = "default_detector")]
    pub detector: String,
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
            detector: default_detector(),
            model: None,
            torque_rate_threshold: default_rate_threshold(),
            refractory_samples: default_refractory(),
        }
    }
}

/// The logger.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct LoggerSection {
    /// Directory for log files (none: count only).
    #[serde(default)]
    pub directory: Option<PathBuf>,
}

/// When the launcher restarts a process that exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never restart.
    Never,
    /// Restart after an exit that was not a clean exit 0.
    OnFailure,
    /// Restart after any exit.
    Always,
}

/// What a process is to the cell. The launcher finds processes by role,
/// never by their name in the config: `[processes.my-detector]` with
/// `role = "classifier"` is the cell's classifier.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, Default,
)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// The clock and the owner of the arm; the shutdown waits for its arm to rest.
    RobotIo,
    /// The motion generator; takes the running primitive and the queued DMP files on a restart.
    Dmp,
    /// The feedback controller.
    Controller,
    /// The snap-fit classifier; the target of `swap classifier MODEL`.
    Classifier,
    /// The recorder.
    Logger,
    /// Any other supervised process (a user's own, built with the SDK).
    #[default]
    Custom,
}

impl Role {
    /// The role's name in the config.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::RobotIo => "robot-io",
            Role::Dmp => "dmp",
            Role::Controller => "controller",
            Role::Classifier => "classifier",
            Role::Logger => "logger",
            Role::Custom => "custom",
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Data the launcher hands to a new instance of a process (a restart or a
/// swap's successor), through the SDK's hand-over (`ProcessContext::handover`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HandoverKind {
    /// The primitive of the task sequence that was running and the DMP
    /// files queued by `ctl dmp run`: a restarted generator carries on.
    Motion,
    /// The model file swapped in by `ctl swap` and its generation: a
    /// restart after a swap runs the swapped-in model.
    Model,
}

/// How a process is hot-swapped (make before break).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapConfig {
    /// The successor takes over once it reports ready and has processed at
    /// least this many inputs (a classifier: its longest window), so the
    /// old instance decides until the new one can.
    #[serde(default)]
    pub ready_after_processed: u64,
}

/// How the launcher runs and supervises one process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    /// What the process is to the cell.
    #[serde(default)]
    pub role: Role,
    /// Executable name (looked up beside `snapcell`) or path; empty (no
    /// `binary` key) for a built-in role, which runs inside `snapcell`
    /// (`snapcell process ROLE`). Interim: the launcher side makes this an
    /// `Option<String>`.
    #[serde(default)]
    pub binary: String,
    /// Present when the process can be hot-swapped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub swap: Option<SwapConfig>,
    /// What a new instance of it is handed.
    #[serde(default)]
    pub handover: Vec<HandoverKind>,
    /// Extra arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// Whether the launcher starts it.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Processes that must be ready before this one starts.
    #[serde(default)]
    pub depends_on: Vec<String>,
    /// Whether its failure puts the arm into safe stop before the restart.
    #[serde(default)]
    pub critical: bool,
    /// Restart policy.
    #[serde(default = "default_restart")]
    pub restart: RestartPolicy,
    /// Restarts allowed within `restart_window_s` before giving up.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Window for `max_restarts` (s).
    #[serde(default = "default_window")]
    pub restart_window_s: u32,
    /// Delay before the first restart (ms); doubles on each further restart
    /// within the window, up to `backoff_max_ms`.
    #[serde(default = "default_backoff")]
    pub backoff_ms: u32,
    /// Upper bound of the back-off (ms).
    #[serde(default = "default_backoff_max")]
    pub backoff_max_ms: u32,
    /// Real-time options.
    #[serde(default)]
    pub realtime: RealtimeConfig,
}

/// Real-time options of one process. Where the OS refuses one, the process
/// says so once and carries on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    /// `mlockall` current and future pages.
    #[serde(default)]
    pub lock_memory: bool,
    /// SCHED_FIFO priority (1..=99); none: normal scheduling.
    #[serde(default)]
    pub fifo_priority: Option<u32>,
    /// CPUs to pin to; empty: no pinning.
    #[serde(default)]
    pub cpu_affinity: Vec<usize>,
    /// Nice value (-20..=19) the process starts with: best-effort processes
    /// (classifier, logger) run above 0 so that even their start-up after a
    /// restart cannot delay the 250 Hz path; below 0 needs privileges.
    #[serde(default)]
    pub nice: Option<i32>,
}

fn default_instance() -> String {
    "default".into()
}
fn default_rate() -> u32 {
    250
}
fn default_budget() -> u32 {
    2000
}
fn default_overrun() -> u32 {
    1000
}
fn default_hold() -> u32 {
    5
}
fn default_heartbeat() -> u32 {
    100
}
fn default_stall() -> u32 {
    1000
}
fn default_ready() -> u32 {
    5000
}
fn default_shutdown() -> u32 {
    3000
}
fn default_backend() -> String {
    "sim".into()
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
fn default_dmp_mode() -> String {
    "hold".into()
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
fn default_law() -> String {
    "twodof".into()
}
fn default_velocity_filter() -> f64 {
    20.0
}
fn default_true() -> bool {
    true
}
fn default_detector() -> String {
    "torque-rate".into()
}
fn default_rate_threshold() -> f64 {
    50.0
}
fn default_refractory() -> u32 {
    50
}
fn default_restart() -> RestartPolicy {
    RestartPolicy::OnFailure
}
fn default_max_restarts() -> u32 {
    5
}
fn default_window() -> u32 {
    60
}
fn default_backoff() -> u32 {
    100
}
fn default_backoff_max() -> u32 {
    5000
}

impl CellConfig {
    /// Reads, parses and validates a config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            file: file.clone(),
            source,
        })?;
        let mut config = Self::parse(&text, &file)?;
        let dir = path.parent().unwrap_or(Path::new("."));
        config.resolve_paths(dir);
        Ok(config)
    }

    /// Makes the relative paths in the config (DMP files, log folder)
    /// relative to `dir`, so that the config can be handed on as text.
    pub fn resolve_paths(&mut self, dir: &Path) {
        let abs = |p: &Path| {
            if p.is_relative() {
                let joined = dir.join(p);
                std::path::absolute(&joined).unwrap_or(joined)
            } else {
                p.to_path_buf()
            }
        };
        for t in &mut self.dmp.tasks {
            t.file = abs(&t.file);
        }
        if let Some(d) = &self.logger.directory {
            self.logger.directory = Some(abs(d));
        }
        if let Some(m) = &self.classifier.model {
            self.classifier.model = Some(abs(m));
        }
    }

    /// Parses and validates config text; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, ConfigError> {
        let de = toml::Deserializer::parse(text).map_err(|e| ConfigError::Parse {
            file: file.into(),
            key: "<root>".into(),
            message: one_line(&e.to_string()),
        })?;
        let config: CellConfig = serde_path_to_error::deserialize(de).map_err(|e| {
            let message = one_line(&e.inner().to_string());
            let mut key = e.path().to_string();
            // serde names an unknown field in the message, not in the path.
            if let Some(field) = message
                .strip_prefix("unknown field `")
                .and_then(|rest| rest.split('`').next())
            {
                key = if key.is_empty() || key == "." {
                    field.to_string()
                } else {
                    format!("{key}.{field}")
                };
            }
            ConfigError::Parse {
                file: file.into(),
                key: path_or_root(&key),
                message,
            }
        })?;
        config.validate(file)?;
        Ok(config)
    }

    /// The nominal period (ns).
    pub fn period_ns(&self) -> u64 {
        1_000_000_000 / u64::from(self.cell.rate_hz)
    }

    /// The cycle time (s).
    pub fn dt(&self) -> f64 {
        1.0 / f64::from(self.cell.rate_hz)
    }

    /// Serialises the (validated) config, e.g. to hand it to a child process.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).expect("a CellConfig always serialises")
    }

    /// The enabled processes in start order: every process after the
    /// processes it depends on, ties by name.
    pub fn start_order(&self) -> Vec<String> {
        let mut order: Vec<String> = Vec::new();
        let enabled: Vec<&String> = self
            .processes
            .iter()
            .filter(|(_, p)| p.enabled)
            .map(|(n, _)| n)
            .collect();
        while order.len() < enabled.len() {
            let before = order.len();
            for name in &enabled {
                if order.contains(name) {
                    continue;
                }
                let deps = &self.processes[*name].depends_on;
                if deps
                    .iter()
                    .all(|d| order.contains(d) || !self.processes[d].enabled)
                {
                    order.push((*name).clone());
                }
            }
            assert!(order.len() > before, "validate() rejects dependency cycles");
        }
        order
    }

    fn validate(&self, file: &str) -> Result<(), ConfigError> {
        let bad = |key: &str, message: String| ConfigError::Invalid {
            file: file.into(),
            key: key.into(),
            message,
        };
        let c = &self.cell;
        shared_types::services::validate_instance(&c.instance)
            .map_err(|m| bad("cell.instance", m))?;
        if !(1..=2000).contains(&c.rate_hz) {
            return Err(bad(
                "cell.rate_hz",
                format!("{} is out of range 1..=2000", c.rate_hz),
            ));
        }
        let period_us = 1_000_000 / c.rate_hz;
        if c.command_budget_us == 0 || c.command_budget_us >= period_us {
            return Err(bad(
                "cell.command_budget_us",
                format!(
                    "{} µs must be above 0 and below the period of {period_us} µs",
                    c.command_budget_us
                ),
            ));
        }
        if c.overrun_threshold_us == 0 {
            return Err(bad("cell.overrun_threshold_us", "must be above 0".into()));
        }
        if c.hold_cycles > 10 * c.rate_hz {
            return Err(bad(
                "cell.hold_cycles",
                format!("{} is more than 10 s of cycles", c.hold_cycles),
            ));
        }
        for (key, v, lo, hi) in [
            ("cell.heartbeat_ms", c.heartbeat_ms, 10, 10_000),
            ("cell.stall_timeout_ms", c.stall_timeout_ms, 50, 600_000),
            ("cell.ready_timeout_ms", c.ready_timeout_ms, 100, 600_000),
            (
                "cell.shutdown_timeout_ms",
                c.shutdown_timeout_ms,
                100,
                600_000,
            ),
        ] {
            if !(lo..=hi).contains(&v) {
                return Err(bad(key, format!("{v} is out of range {lo}..={hi}")));
            }
        }
        if c.stall_timeout_ms < 2 * c.heartbeat_ms {
            return Err(bad(
                "cell.stall_timeout_ms",
                format!(
                    "{} ms must be at least twice cell.heartbeat_ms ({} ms)",
                    c.stall_timeout_ms, c.heartbeat_ms
                ),
            ));
        }

        let r = &self.robot;
        if r.backend != "sim" {
            return Err(bad(
                "robot.backend",
                format!("unknown backend '{}'; known: sim", r.backend),
            ));
        }
        if !(1..=MAX_JOINTS as u32).contains(&r.joints) {
            return Err(bad(
                "robot.joints",
                format!("{} is out of range 1..={MAX_JOINTS}", r.joints),
            ));
        }
        let n = r.joints as usize;
        if r.initial_position.len() > n {
            return Err(bad(
                "robot.initial_position",
                format!("has {} values for {n} joints", r.initial_position.len()),
            ));
        }
        check_finite(&r.initial_position, "robot.initial_position", &bad, None)?;
        for (key, values) in [
            ("robot.max_velocity", &r.max_velocity),
            ("robot.max_acceleration", &r.max_acceleration),
            ("robot.inertia", &r.inertia),
        ] {
            check_per_joint(values, key, n, &bad, Some(|v: f64| v > 0.0))?;
        }
        check_per_joint(
            &r.viscous_friction,
            "robot.viscous_friction",
            n,
            &bad,
            Some(|v: f64| v >= 0.0),
        )?;
        if !(r.torque_noise.is_finite() && r.torque_noise >= 0.0) {
            return Err(bad(
                "robot.torque_noise",
                format!("{} must be a finite value >= 0", r.torque_noise),
            ));
        }

        if !matches!(self.dmp.mode.as_str(), "hold" | "sine" | "tasks") {
            return Err(bad(
                "dmp.mode",
                format!("unknown mode '{}'; known: hold, sine, tasks", self.dmp.mode),
            ));
        }
        if self.dmp.mode == "tasks" && self.dmp.tasks.is_empty() {
            return Err(bad(
                "dmp.tasks",
                "mode 'tasks' needs at least one task".into(),
            ));
        }
        for (i, t) in self.dmp.tasks.iter().enumerate() {
            if let Some(g) = &t.goal {
                if g.len() != n {
                    return Err(bad(
                        &format!("dmp.tasks[{i}].goal"),
                        format!("has {} values for {n} joints", g.len()),
                    ));
                }
                check_finite(g, &format!("dmp.tasks[{i}].goal"), &bad, None)?;
            }
        }
        for (key, v) in [
            ("dmp.alpha_e", self.dmp.alpha_e),
            ("dmp.k_c", self.dmp.k_c),
            ("dmp.k_t", self.dmp.k_t),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, format!("{v} must be a finite value >= 0")));
            }
        }
        if self.dmp.alpha_e / f64::from(c.rate_hz) >= 1.0 {
            return Err(bad(
                "dmp.alpha_e",
                format!(
                    "{} is too fast for {} Hz: alpha_e / rate_hz must stay below 1 (the error filter would diverge)",
                    self.dmp.alpha_e, c.rate_hz
                ),
            ));
        }
        let cond = &r.conditions;
        if cond.delay_samples > 250 {
            return Err(bad(
                "robot.conditions.delay_samples",
                format!("{} is out of range 0..=250", cond.delay_samples),
            ));
        }
        for (key, v) in [
            ("robot.conditions.position_noise", cond.position_noise),
            ("robot.conditions.slow_error", cond.slow_error),
            ("robot.conditions.velocity_noise", cond.velocity_noise),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(key, format!("{v} must be a finite value >= 0")));
            }
        }
        if !(cond.slow_error_tau_s.is_finite() && cond.slow_error_tau_s > 0.0) {
            return Err(bad(
                "robot.conditions.slow_error_tau_s",
                format!("{} must be a finite value > 0", cond.slow_error_tau_s),
            ));
        }
        for (i, p) in r.perturbations.iter().enumerate() {
            let key = |k: &str| format!("robot.perturbations[{i}].{k}");
            match p.kind.as_str() {
                "stop" | "move" => {
                    if !(p.t0.is_finite() && p.t1.is_finite() && p.t0 >= 0.0 && p.t1 > p.t0) {
                        return Err(bad(
                            &key("t1"),
                            format!("window [{}, {}) must have 0 <= t0 < t1", p.t0, p.t1),
                        ));
                    }
                    if p.kind == "move" {
                        check_per_joint(&p.velocity, &key("velocity"), n, &bad, None)?;
                    }
                }
                "velocity-profile" | "accel-profile" => {
                    if p.knots.len() < 2 {
                        return Err(bad(&key("knots"), "needs at least 2 knots".into()));
                    }
                    let mut last = f64::NEG_INFINITY;
                    for (k, knot) in p.knots.iter().enumerate() {
                        if knot.len() != n + 1 {
                            return Err(bad(
                                &format!("robot.perturbations[{i}].knots[{k}]"),
                                format!("needs [t, then {n} values], has {} values", knot.len()),
                            ));
                        }
                        check_finite(
                            knot,
                            &format!("robot.perturbations[{i}].knots[{k}]"),
                            &bad,
                            None,
                        )?;
                        if knot[0] <= last {
                            return Err(bad(
                                &format!("robot.perturbations[{i}].knots[{k}]"),
                                "knot times must increase".into(),
                            ));
                        }
                        last = knot[0];
                    }
                }
                other => {
                    return Err(bad(
                        &key("kind"),
                        format!(
                            "unknown kind '{other}'; known: stop, move, velocity-profile, accel-profile"
                        ),
                    ));
                }
            }
            if let Some(j) = p.joints.iter().find(|&&j| j >= r.joints) {
                return Err(bad(
                    &key("joints"),
                    format!("joint {j} does not exist ({n} joints)"),
                ));
            }
        }
        check_per_joint(
            &self.dmp.sine_amplitude,
            "dmp.sine_amplitude",
            n,
            &bad,
            None,
        )?;
        if !(self.dmp.sine_period_s.is_finite() && self.dmp.sine_period_s >= 0.1) {
            return Err(bad(
                "dmp.sine_period_s",
                format!("{} must be a finite value >= 0.1", self.dmp.sine_period_s),
            ));
        }
        let k = &self.controller;
        if !matches!(k.law.as_str(), "twodof" | "baseline") {
            return Err(bad(
                "controller.law",
                format!("unknown law '{}'; known: twodof, baseline", k.law),
            ));
        }
        for (key, v) in [("controller.kp", k.kp), ("controller.kv", k.kv)] {
            if let Some(v) = v
                && !(v.is_finite() && v >= 0.0)
            {
                return Err(bad(key, format!("{v} must be a finite value >= 0")));
            }
        }
        let dt = 1.0 / f64::from(c.rate_hz);
        if k.kv.is_some_and(|kv| kv * dt >= 1.0) || k.kp.is_some_and(|kp| kp * dt * dt >= 1.0) {
            return Err(bad(
                if k.kv.is_some_and(|kv| kv * dt >= 1.0) {
                    "controller.kv"
                } else {
                    "controller.kp"
                },
                format!(
                    "gains (kp {:?}, kv {:?}) too high for {} Hz: the sampled loop is unstable unless kv/rate < 1 and kp/rate² < 1",
                    k.kp, k.kv, c.rate_hz
                ),
            ));
        }
        if !(k.velocity_filter_hz.is_finite() && k.velocity_filter_hz >= 0.0) {
            return Err(bad(
                "controller.velocity_filter_hz",
                format!("{} must be a finite value >= 0", k.velocity_filter_hz),
            ));
        }
        let cl = &self.classifier;
        match (cl.detector.as_str(), &cl.model) {
            ("torque-rate", None) | ("rnn", Some(_)) => {}
            ("torque-rate", Some(_)) => {
                return Err(bad(
                    "classifier.model",
                    "a model file is set, but classifier.detector = \"torque-rate\" would ignore it; set detector = \"rnn\" or remove the model".into(),
                ));
            }
            ("rnn", None) => {
                return Err(bad(
                    "classifier.model",
                    "the rnn detector needs a model file (make one with `snapcell train`)".into(),
                ));
            }
            (other, _) => {
                return Err(bad(
                    "classifier.detector",
                    format!("unknown detector '{other}'; known: torque-rate, rnn"),
                ));
            }
        }
        if !(cl.torque_rate_threshold.is_finite() && cl.torque_rate_threshold > 0.0) {
            return Err(bad(
                "classifier.torque_rate_threshold",
                format!("{} must be a finite value > 0", cl.torque_rate_threshold),
            ));
        }

        if self.processes.len() > shared_types::MAX_PROCESSES {
            return Err(bad(
                "processes",
                format!(
                    "{} processes; at most {} are supported",
                    self.processes.len(),
                    shared_types::MAX_PROCESSES
                ),
            ));
        }
        for (name, p) in &self.processes {
            let key = |k: &str| format!("processes.{name}.{k}");
            if name.is_empty() || name.len() > 31 || name.contains(|c: char| c.is_whitespace()) {
                return Err(bad(
                    &format!("processes.{name}"),
                    "a process name has 1 to 31 characters and no spaces".into(),
                ));
            }
            if p.role == Role::Custom && p.binary.trim().is_empty() {
                return Err(bad(
                    &key("binary"),
                    "a process of role custom needs a binary (the built-in roles run inside snapcell without one)".into(),
                ));
            }
            for d in &p.depends_on {
                if !self.processes.contains_key(d) {
                    return Err(bad(&key("depends_on"), format!("unknown process '{d}'")));
                }
                if d == name {
                    return Err(bad(
                        &key("depends_on"),
                        "a process cannot depend on itself".into(),
                    ));
                }
            }
            if p.backoff_ms < 10 {
                return Err(bad(
                    &key("backoff_ms"),
                    format!("{} ms is below the supervisor's 10 ms tick", p.backoff_ms),
                ));
            }
            if p.restart_window_s == 0 {
                return Err(bad(&key("restart_window_s"), "must be above 0".into()));
            }
            if p.backoff_max_ms < p.backoff_ms {
                return Err(bad(
                    &key("backoff_max_ms"),
                    format!(
                        "{} is below backoff_ms ({})",
                        p.backoff_max_ms, p.backoff_ms
                    ),
                ));
            }
            if let Some(prio) = p.realtime.fifo_priority
                && !(1..=99).contains(&prio)
            {
                return Err(bad(
                    &key("realtime.fifo_priority"),
                    format!("{prio} is out of range 1..=99"),
                ));
            }
            if let Some(nice) = p.realtime.nice
                && !(-20..=19).contains(&nice)
            {
                return Err(bad(
                    &key("realtime.nice"),
                    format!("{nice} is out of range -20..=19"),
                ));
            }
            if let Some(cpu) = p.realtime.cpu_affinity.iter().find(|&&c| c >= 1024) {
                return Err(bad(
                    &key("realtime.cpu_affinity"),
                    format!("CPU {cpu} is out of range 0..1024"),
                ));
            }
        }
        if c.busy_poll
            && let Some((name, _)) = self
                .processes
                .iter()
                .find(|(_, p)| p.realtime.fifo_priority.is_some())
        {
            return Err(bad(
                "cell.busy_poll",
                format!(
                    "busy-polling processes under SCHED_FIFO starve each other (processes.{name}.realtime.fifo_priority is set); remove the FIFO priorities to busy-poll"
                ),
            ));
        }
        if let Some(cycle) = self.find_cycle() {
            return Err(bad(
                &format!("processes.{}.depends_on", cycle[0]),
                format!("dependency cycle: {}", cycle.join(" -> ")),
            ));
        }
        Ok(())
    }

    fn find_cycle(&self) -> Option<Vec<String>> {
        fn visit(
            cfg: &CellConfig,
            name: &str,
            stack: &mut Vec<String>,
            done: &mut Vec<String>,
        ) -> Option<Vec<String>> {
            if let Some(pos) = stack.iter().position(|s| s == name) {
                let mut cycle = stack[pos..].to_vec();
                cycle.push(name.to_string());
                return Some(cycle);
            }
            if done.iter().any(|d| d == name) {
                return None;
            }
            stack.push(name.to_string());
            for d in &cfg.processes[name].depends_on {
                if let Some(c) = visit(cfg, d, stack, done) {
                    return Some(c);
                }
            }
            stack.pop();
            done.push(name.to_string());
            None
        }
        let mut done = Vec::new();
        for name in self.processes.keys() {
            if let Some(c) = visit(self, name, &mut Vec::new(), &mut done) {
                return Some(c);
            }
        }
        None
    }
}

/// A per-joint list: one value for all joints or one per joint, each finite
/// (and satisfying `pred`).
fn check_per_joint(
    values: &[f64],
    key: &str,
    n: usize,
    bad: &impl Fn(&str, String) -> ConfigError,
    pred: Option<fn(f64) -> bool>,
) -> Result<(), ConfigError> {
    if values.len() != 1 && values.len() != n {
        return Err(bad(
            key,
            format!("needs 1 value or {n} (one per joint), has {}", values.len()),
        ));
    }
    check_finite(values, key, bad, pred)
}

fn check_finite(
    values: &[f64],
    key: &str,
    bad: &impl Fn(&str, String) -> ConfigError,
    pred: Option<fn(f64) -> bool>,
) -> Result<(), ConfigError> {
    for (i, v) in values.iter().enumerate() {
        if !v.is_finite() {
            return Err(bad(&format!("{key}[{i}]"), format!("{v} is not finite")));
        }
        if let Some(p) = pred
            && !p(*v)
        {
            return Err(bad(&format!("{key}[{i}]"), format!("{v} is out of range")));
        }
    }
    Ok(())
}

fn path_or_root(p: &str) -> String {
    if p.is_empty() || p == "." {
        "<root>".into()
    } else {
        p.into()
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}
