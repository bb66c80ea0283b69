//! Step-by-step DMP execution with temporal coupling (Paper II).
//!
//! Per sample, with the measured position y_a:
//! 1. ė = α_e(y_a − y_c − e), e ← e + ė·dt (per joint; e is updated first so
//!    τ_a reacts to the newest measurement, the order of the authors' example);
//! 2. τ_a = τ(1 + k_c‖e‖²), τ̇_a = 2τk_c eᵀė (ė re-evaluated with the new e);
//! 3. the reference at this sample is y_c, ẏ_c = z/τ_a and the analytic
//!    ÿ_c = (żτ_a − zτ̇_a)/τ_a² with τ_a ż = α_z(β_z(g − y_c) − z) + f(x) + C_t,
//!    C_t = k_t e (0 by default: the 2DOF method omits it);
//! 4. the state (z, y_c, x) advances by semi-implicit Euler with τ_a.
//!
//! With y_a == y_c exactly, e stays exactly 0, τ_a == τ and every reference
//! equals the corresponding [`Dmp::rollout`] sample bit for bit.

use crate::dmp::{Dmp, DmpState};
use crate::{Joints, MAX_JOINTS};

/// Temporal coupling constants.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CouplingParams {
    /// α_e, bandwidth of the error filter ė = α_e(y_a − y_c − e) (default 5).
    pub alpha_e: f64,
    /// k_c in τ_a = τ(1 + k_c‖e‖²) (default 1e4, y in m or rad).
    pub k_c: f64,
    /// k_t of the baseline coupling term C_t = k_t e in the ż equation
    /// (default 0: the 2DOF method does not use it).
    pub k_t: f64,
}

impl Default for CouplingParams {
    fn default() -> Self {
        Self {
            alpha_e: 5.0,
            k_c: 1e4,
            k_t: 0.0,
        }
    }
}

/// The reference the DMP publishes for one sample (fixed arrays).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Reference {
    /// Number of meaningful joints.
    pub n: usize,
    /// Coupled position y_c.
    pub y_c: Joints,
    /// Coupled velocity ẏ_c = z/τ_a.
    pub yd_c: Joints,
    /// Analytic coupled acceleration ÿ_c.
    pub ydd_c: Joints,
    /// Phase x at this sample.
    pub phase: f64,
    /// Adapted time parameter τ_a at this sample.
    pub tau_a: f64,
    /// True if some entry of the measurement was not finite: the coupling
    /// error of that joint was held at its last value for this sample. The
    /// caller should count it (and usually safe-stop).
    pub measurement_fault: bool,
}

/// A DMP being executed with temporal coupling; allocation-free [`step`].
///
/// [`step`]: CoupledDmp::step
#[derive(Debug, Clone)]
pub struct CoupledDmp {
    dmp: Dmp,
    params: CouplingParams,
    state: DmpState,
    e: Joints,
    tau_a: f64,
    faults: u64,
}

impl CoupledDmp {
    /// Starts an execution of `dmp` at its start y₀ with e = 0.
    pub fn new(dmp: Dmp, params: CouplingParams) -> Self {
        let state = dmp.initial_state();
        let tau_a = dmp.tau();
        Self {
            dmp,
            params,
            state,
            e: [0.0; MAX_JOINTS],
            tau_a,
            faults: 0,
        }
    }

    /// Restarts the execution from y₀ (keeps the fault counter).
    pub fn reset(&mut self) {
        self.state = self.dmp.initial_state();
        self.e = [0.0; MAX_JOINTS];
        self.tau_a = self.dmp.tau();
    }

    /// One sample: update the coupling with the measured `y_a`, return the
    /// reference at this sample and advance the primitive by `dt`.
    pub fn step(&mut self, y_a: &Joints, dt: f64) -> Reference {
        let n = self.dmp.n_joints();
        let p = self.params;
        let tau = self.dmp.tau();
        let mut fault = false;
        let mut edot = [0.0; MAX_JOINTS];
        let mut e2 = 0.0;
        for j in 0..n {
            if y_a[j].is_finite() {
                let d = p.alpha_e * (y_a[j] - self.state.y[j] - self.e[j]);
                self.e[j] += d * dt;
                edot[j] = p.alpha_e * (y_a[j] - self.state.y[j] - self.e[j]);
            } else {
                fault = true;
            }
            e2 += self.e[j] * self.e[j];
        }
        let mut tau_dot = 0.0;
        for j in 0..n {
            tau_dot += self.e[j] * edot[j];
        }
        let tau_a = tau * (1.0 + p.k_c * e2);
        let tau_a_dot = 2.0 * tau * p.k_c * tau_dot;
        let mut ct = [0.0; MAX_JOINTS];
        if p.k_t != 0.0 {
            for j in 0..n {
                ct[j] = p.k_t * self.e[j];
            }
        }
        let y_c = self.state.y;
        let phase = self.state.x;
        let (yd_c, ydd_c) = self.dmp.advance(&mut self.state, tau_a, tau_a_dot, &ct, dt);
        self.tau_a = tau_a;
        if fault {
            self.faults += 1;
        }
        Reference {
            n,
            y_c,
            yd_c,
            ydd_c,
            phase,
            tau_a,
            measurement_fault: fault,
        }
    }

    /// The primitive being executed.
    pub fn dmp(&self) -> &Dmp {
        &self.dmp
    }
    /// Coupling constants.
    pub fn params(&self) -> &CouplingParams {
        &self.params
    }
    /// Current filtered coupling error e.
    pub fn error(&self) -> &Joints {
        &self.e
    }
    /// Current integration state (phase, z, y_c), i.e. the next sample's.
    pub fn state(&self) -> &DmpState {
        &self.state
    }
    /// τ_a of the last step (τ before the first).
    pub fn tau_a(&self) -> f64 {
        self.tau_a
    }
    /// Number of steps that saw a non-finite measurement.
    pub fn faults(&self) -> u64 {
        self.faults
    }
}
