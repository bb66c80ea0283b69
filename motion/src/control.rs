//! Reference-tracking control laws with limits (Paper II).
//!
//! - [`Law::TwoDof`]: ÿ_r = k_p(y_c − y_a) + k_v(ẏ_c − ẏ_a) + ÿ_c, k_p = 25,
//!   k_v = 10 (double closed-loop pole at −5 rad/s, delay margin ≈ 130 ms).
//! - [`Law::Baseline`] (Ijspeert et al. 2013): ÿ_r = K_p(y_c − y_a) +
//!   K_v(ẏ_c − ẏ_a), K_p = 1000, K_v = 125 (delay margin ≈ 12 ms).
//!
//! The measured ẏ_a passes a first-order low-pass filter (optional, see
//! [`DEFAULT_VELOCITY_FILTER_HZ`]). The output is clamped so that the next
//! velocity stays within ±`velocity_limit` and then to ±`accel_limit`.
//! A NaN/inf anywhere in the reference or measurement, or a non-finite
//! result, gives a [`ControlFault`] and leaves the controller state untouched:
//! the caller safe-stops and counts it. [`Controller::step`] does not allocate.

use crate::coupled::Reference;
use crate::plant::Measurement;
use crate::{Joints, MAX_JOINTS};

/// Default cut-off of the velocity low-pass filter, in Hz.
///
/// Why 20 Hz: the filter exists because ẏ_a is differentiated from noisy
/// positions (1 mm white noise at 250 Hz gives ≈0.35 m/s of velocity noise,
/// 3.5 m/s² of ÿ_r noise through k_v = 10 unfiltered). A lower cut-off
/// removes more noise, but its lag (T = 1/(2πf)) makes y_a trail y_c
/// during fast motion, which the temporal coupling (k_c = 1e4) turns into
/// slow-down, and it eats delay margin. Measured in the Paper II scenario
/// under realistic conditions (no perturbation): 10 Hz: ÿ_r noise σ ≈ 0.6
/// m/s², τ_a/τ up to 2.6; 20 Hz: σ ≈ 1.0 m/s², τ_a/τ up to 1.6; 40 Hz:
/// σ ≈ 1.5 m/s², τ_a/τ up to 1.3. At 20 Hz the 2DOF delay margin drops
/// only from 129 ms to 120 ms ([`crate::margin::pd_double_integrator_filtered`]),
/// so 100 ms of delay stays stable. The high-gain baseline cannot afford any
/// such filter (45° of lag at its 125 rad/s crossover), which is why the
/// noise-free Paper II runs use none.
pub const DEFAULT_VELOCITY_FILTER_HZ: f64 = 20.0;

/// Which control law.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Law {
    /// Feedback + feedforward of ÿ_c (the paper's method).
    TwoDof,
    /// High-gain PD feedback only (Ijspeert et al. 2013).
    Baseline,
}

/// Controller configuration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ControllerConfig {
    /// Control law.
    pub law: Law,
    /// Position gain.
    pub kp: f64,
    /// Velocity gain.
    pub kv: f64,
    /// Cut-off of the first-order low-pass filter on measured ẏ_a in Hz;
    /// `None` uses the measurement as is.
    pub velocity_filter_hz: Option<f64>,
    /// |ÿ_r| limit (m/s² or rad/s²), finite and > 0.
    pub accel_limit: f64,
    /// |ẏ| limit (m/s or rad/s) enforced through ÿ_r, finite and > 0.
    pub velocity_limit: f64,
}

impl ControllerConfig {
    /// The 2DOF law with k_p = 25, k_v = 10, the default velocity filter and
    /// limits of 50 m/s² and 2 m/s.
    pub fn two_dof() -> Self {
        Self {
            law: Law::TwoDof,
            kp: 25.0,
            kv: 10.0,
            velocity_filter_hz: Some(DEFAULT_VELOCITY_FILTER_HZ),
            accel_limit: 50.0,
            velocity_limit: 2.0,
        }
    }

    /// The baseline law with K_p = 1000, K_v = 125, same filter and limits.
    pub fn baseline() -> Self {
        Self {
            law: Law::Baseline,
            kp: 1000.0,
            kv: 125.0,
            ..Self::two_dof()
        }
    }

    /// The configuration for `law` with the paper's gains.
    pub fn for_law(law: Law) -> Self {
        match law {
            Law::TwoDof => Self::two_dof(),
            Law::Baseline => Self::baseline(),
        }
    }
}

/// Invalid controller configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// Joint count outside `1..=MAX_JOINTS`.
    #[error("joint count {0} is not in 1..={MAX_JOINTS}")]
    JointCount(usize),
    /// A gain, limit or cut-off is not finite and > 0 (gains may be 0).
    #[error("controller parameter '{name}' is invalid: {value}")]
    Parameter {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
    },
}

/// Which input carried a non-finite value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub enum Signal {
    /// Reference position y_c.
    RefPosition,
    /// Reference velocity ẏ_c.
    RefVelocity,
    /// Reference acceleration ÿ_c.
    RefAcceleration,
    /// Measured position y_a.
    MeasPosition,
    /// Measured velocity ẏ_a.
    MeasVelocity,
    /// The computed command (overflow).
    Output,
}

/// A step that produced no command; the caller must safe-stop and count it.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ControlFault {
    /// NaN or infinity in an input (or an overflowing result).
    #[error("non-finite {signal:?} at joint {joint}")]
    NonFinite {
        /// Which signal.
        signal: Signal,
        /// Joint index.
        joint: usize,
    },
    /// The sample time is not finite and > 0.
    #[error("invalid sample time {0}")]
    BadDt(f64),
    /// The reference has another joint count than the controller.
    #[error("reference has {found} joints, controller {expected}")]
    JointMismatch {
        /// Joints in the reference.
        found: usize,
        /// Joints of the controller.
        expected: usize,
    },
}

/// One command: reference acceleration per joint.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Command {
    /// Number of meaningful joints.
    pub n: usize,
    /// Reference acceleration ÿ_r (limited).
    pub ydd_r: Joints,
    /// True if some joint was limited.
    pub saturated: bool,
}

/// The controller: configuration plus velocity filter state.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: ControllerConfig,
    n: usize,
    yd_f: Joints,
    primed: bool,
    faults: u64,
}

impl Controller {
    /// A controller for `n` joints.
    pub fn new(n: usize, cfg: ControllerConfig) -> Result<Self, ConfigError> {
        if !(1..=MAX_JOINTS).contains(&n) {
            return Err(ConfigError::JointCount(n));
        }
        for (name, value, zero_ok) in [
            ("kp", cfg.kp, true),
            ("kv", cfg.kv, true),
            ("accel_limit", cfg.accel_limit, false),
            ("velocity_limit", cfg.velocity_limit, false),
            (
                "velocity_filter_hz",
                cfg.velocity_filter_hz.unwrap_or(1.0),
                false,
            ),
        ] {
            let ok = value.is_finite() && (value > 0.0 || (zero_ok && value == 0.0));
            if !ok {
                return Err(ConfigError::Parameter { name, value });
            }
        }
        Ok(Self {
            cfg,
            n,
            yd_f: [0.0; MAX_JOINTS],
            primed: false,
            faults: 0,
        })
    }

    /// Configuration.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }
    /// Number of faulted steps so far.
    pub fn faults(&self) -> u64 {
        self.faults
    }
    /// Filtered velocity estimate.
    pub fn filtered_velocity(&self) -> &Joints {
        &self.yd_f
    }
    /// Forgets the filter state (e.g. after a safe stop).
    pub fn reset(&mut self) {
        self.yd_f = [0.0; MAX_JOINTS];
        self.primed = false;
    }

    fn check(&self, r: &Reference, m: &Measurement, dt: f64) -> Result<(), ControlFault> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(ControlFault::BadDt(dt));
        }
        if r.n != self.n {
            return Err(ControlFault::JointMismatch {
                found: r.n,
                expected: self.n,
            });
        }
        for j in 0..self.n {
            for (signal, v) in [
                (Signal::RefPosition, r.y_c[j]),
                (Signal::RefVelocity, r.yd_c[j]),
                (Signal::RefAcceleration, r.ydd_c[j]),
                (Signal::MeasPosition, m.y[j]),
                (Signal::MeasVelocity, m.yd[j]),
            ] {
                if !v.is_finite() {
                    return Err(ControlFault::NonFinite { signal, joint: j });
                }
            }
        }
        Ok(())
    }

    /// Computes ÿ_r for one sample. On error nothing changes but the fault
    /// counter.
    pub fn step(
        &mut self,
        r: &Reference,
        m: &Measurement,
        dt: f64,
    ) -> Result<Command, ControlFault> {
        if let Err(f) = self.check(r, m, dt) {
            self.faults += 1;
            return Err(f);
        }
        let alpha = match self.cfg.velocity_filter_hz {
            Some(fc) if self.primed => dt / (dt + 1.0 / (std::f64::consts::TAU * fc)),
            _ => 1.0,
        };
        let mut yd_f = self.yd_f;
        let mut out = [0.0; MAX_JOINTS];
        let mut saturated = false;
        let (kp, kv) = (self.cfg.kp, self.cfg.kv);
        let a_max = self.cfg.accel_limit;
        let v_max = self.cfg.velocity_limit;
        for j in 0..self.n {
            yd_f[j] += alpha * (m.yd[j] - yd_f[j]);
            let mut u = kp * (r.y_c[j] - m.y[j]) + kv * (r.yd_c[j] - yd_f[j]);
            if self.cfg.law == Law::TwoDof {
                u += r.ydd_c[j];
            }
            if !u.is_finite() {
                self.faults += 1;
                return Err(ControlFault::NonFinite {
                    signal: Signal::Output,
                    joint: j,
                });
            }
            let lo = (-v_max - yd_f[j]) / dt;
            let hi = (v_max - yd_f[j]) / dt;
            let limited = u.clamp(lo, hi).clamp(-a_max, a_max);
            saturated |= limited != u;
            out[j] = limited;
        }
        self.yd_f = yd_f;
        self.primed = true;
        Ok(Command {
            n: self.n,
            ydd_r: out,
            saturated,
        })
    }
}
