//! The 1-DoF simulation scenario of Paper II, as in methods.md.
//!
//! Demonstration y(t) = max(0, −sin(2πt/2.5)) on 1000 samples from t = 0, then
//! 50 samples holding the last value (N = 1050). The 1000 sample times are
//! those of the authors' example, `linspace(0, 10, 2500)`, i.e. t_k =
//! 10k/2499 s, which gives g = 0.582893 (methods.md: g ≈ 0.58289; t_k = k·4 ms
//! would give 0.57962). The DMP is fitted at dt = 4 ms (τ = N·dt/3 = 1.4 s)
//! and the scenario runs 2N samples. The perturbation window is 2.0–3.0 s:
//! "stop" holds ẏ_a = 0, "move" holds ẏ_a = 0.15 m/s.
//!
//! Per sample k (t = k·dt): the plant's (delayed, noisy) measurement feeds the
//! coupled DMP, which returns the reference at k; the controller computes
//! ÿ_r from that reference and the same measurement; the plant applies ÿ_r
//! over [k, k+1). The uncoupled DMP y_u is logged alongside.

use crate::control::{Controller, ControllerConfig, Law};
use crate::coupled::{CoupledDmp, CouplingParams};
use crate::dmp::{Dmp, DmpParams};
use crate::plant::{ALL_JOINTS, Conditions, Perturbation, Plant};
use crate::{DT, MAX_JOINTS};

/// Number of samples of the sine part of the demonstration.
pub const DEMO_SINE_SAMPLES: usize = 1000;
/// Number of samples holding the last value.
pub const DEMO_HOLD_SAMPLES: usize = 50;
/// Total demonstration length N.
pub const DEMO_SAMPLES: usize = DEMO_SINE_SAMPLES + DEMO_HOLD_SAMPLES;

/// The demonstration (N = 1050 positions, metres).
pub fn demonstration() -> Vec<f64> {
    let mut v: Vec<f64> = (0..DEMO_SINE_SAMPLES)
        .map(|k| {
            let t = k as f64 * 10.0 / 2499.0;
            (-(std::f64::consts::TAU * t / 2.5).sin()).max(0.0)
        })
        .collect();
    let last = v[DEMO_SINE_SAMPLES - 1];
    v.extend(std::iter::repeat_n(last, DEMO_HOLD_SAMPLES));
    v
}

/// The scenario's DMP: the demonstration fitted with the default parameters.
pub fn paper_dmp() -> Dmp {
    Dmp::fit(&demonstration(), 1, DT, DmpParams::default())
        .expect("the built-in demonstration is valid")
}

/// k_t used with the baseline law. The thesis includes C_t = k_t e in its
/// baseline simulations but gives no value; with 1000 the ideal-condition
/// peaks are 92.3 / 229.2 m/s² against the published 94 / 231 (with k_t = 0:
/// 98.6 / 236.9). Its effect is small either way: during the hold the
/// temporal coupling dominates, as the thesis remarks.
pub const BASELINE_K_T: f64 = 1000.0;

/// Which perturbation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PerturbationKind {
    /// None (only noise, if any).
    None,
    /// Hold ẏ_a = 0 during the window.
    Stop,
    /// Hold ẏ_a = `move_velocity` during the window.
    Move,
}

/// Everything that defines a run.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScenarioConfig {
    /// Control law (gains are the paper's for that law).
    pub controller: Law,
    /// Perturbation.
    pub perturbation: PerturbationKind,
    /// Noise and delay.
    pub conditions: Conditions,
    /// Velocity low-pass cut-off, Hz (`None`: unfiltered).
    pub velocity_filter_hz: Option<f64>,
    /// Coupling gain k_t of C_t = k_t e in the ż equation; 0 means no C_t.
    /// [`ScenarioConfig::new`] sets [`BASELINE_K_T`] for the baseline and 0
    /// for the 2DOF method (which omits C_t).
    pub k_t: f64,
    /// Seed of the plant's noise.
    pub seed: u64,
    /// Number of samples (default 2N = 2100).
    pub steps: usize,
    /// Perturbation start, s.
    pub t0: f64,
    /// Perturbation end, s.
    pub t1: f64,
    /// Imposed velocity of "move", m/s.
    pub move_velocity: f64,
    /// Controller acceleration limit, m/s²; the default 1e4 is far above
    /// anything the paper's runs need, so peaks are not clipped.
    pub accel_limit: f64,
    /// Controller velocity limit, m/s (default 100: effectively none).
    pub velocity_limit: f64,
    /// Divergence bound on |ÿ_r|, m/s² (default 1000).
    pub diverge_accel: f64,
    /// Divergence bound on |y_a − y_c|, m (default 1).
    pub diverge_position: f64,
}

impl ScenarioConfig {
    /// The paper's scenario. `realistic` selects [`Conditions::realistic`]
    /// (with the velocity filter at
    /// [`crate::control::DEFAULT_VELOCITY_FILTER_HZ`]) instead of ideal
    /// conditions (no filter, as in the paper's noise-free runs, where ẏ_a is
    /// exact).
    pub fn new(controller: Law, perturbation: PerturbationKind, realistic: bool) -> Self {
        let (conditions, filter) = if realistic {
            (
                Conditions::realistic(),
                Some(crate::control::DEFAULT_VELOCITY_FILTER_HZ),
            )
        } else {
            (Conditions::ideal(), None)
        };
        Self {
            controller,
            perturbation,
            conditions,
            velocity_filter_hz: filter,
            k_t: match controller {
                Law::Baseline => BASELINE_K_T,
                Law::TwoDof => 0.0,
            },
            seed: 1,
            steps: 2 * DEMO_SAMPLES,
            t0: 2.0,
            t1: 3.0,
            move_velocity: 0.15,
            accel_limit: 1e4,
            velocity_limit: 100.0,
            diverge_accel: 1000.0,
            diverge_position: 1.0,
        }
    }

    /// Same with another measurement delay (samples of 4 ms).
    pub fn with_delay(mut self, samples: usize) -> Self {
        self.conditions.delay_samples = samples;
        self
    }

    /// Same with another seed.
    pub fn with_seed(mut self, seed: u64) -> Self {
        self.seed = seed;
        self
    }
}

/// One logged sample of one joint: a row of this reference model's run,
/// of the in-process simulator of the cell's cores (`tools::sim`), and of
/// the two-panel figure drawn from either (`tools::plot`).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Row {
    /// Time, s (k·dt).
    pub t: f64,
    /// True arm position.
    pub y_a: f64,
    /// Measured position: what the controller saw (with noise, slow error
    /// and delay; `JointState.q` in the live cell).
    pub y_m: f64,
    /// Coupled reference position.
    pub y_c: f64,
    /// Uncoupled DMP position.
    pub y_u: f64,
    /// Commanded acceleration.
    pub ydd_r: f64,
    /// Coupled reference acceleration.
    pub ydd_c: f64,
    /// Uncoupled DMP acceleration.
    pub ydd_u: f64,
    /// Coupling error e.
    pub e: f64,
    /// Adapted time parameter τ_a.
    pub tau_a: f64,
}

/// Figures of a run.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Summary {
    /// Goal g.
    pub goal: f64,
    /// Nominal τ.
    pub tau: f64,
    /// max |ÿ_r|.
    pub peak_abs_ydd_r: f64,
    /// max |ÿ_c|.
    pub peak_abs_ydd_c: f64,
    /// max |ÿ_u|.
    pub peak_abs_ydd_u: f64,
    /// |y_a − g| at the last sample.
    pub final_abs_error: f64,
    /// max τ_a/τ.
    pub max_tau_ratio: f64,
    /// Diverged: some logged value non-finite, a controller fault, |ÿ_r| ≥
    /// `diverge_accel` or |y_a − y_c| > `diverge_position`.
    pub diverged: bool,
    /// Time of the first divergent sample.
    pub diverged_at: Option<f64>,
    /// Number of controller faults (each answered by ÿ_r = 0).
    pub controller_faults: u64,
}

/// A run: its configuration, rows and summary.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Run {
    /// Configuration used.
    pub config: ScenarioConfig,
    /// One row per sample.
    pub rows: Vec<Row>,
    /// Figures.
    pub summary: Summary,
}

/// Runs the scenario.
///
/// # Panics
/// If `cfg` holds invalid conditions or limits (negative noise, delay beyond
/// [`crate::plant::MAX_DELAY`], non-positive limits).
pub fn run(cfg: &ScenarioConfig) -> Run {
    let dmp = paper_dmp();
    let g = dmp.goal()[0];
    let tau = dmp.tau();
    let uncoupled = dmp.rollout(cfg.steps, DT);
    let coupling = CouplingParams {
        k_t: cfg.k_t,
        ..CouplingParams::default()
    };
    let mut cdmp = CoupledDmp::new(dmp.clone(), coupling);
    let mut ccfg = ControllerConfig::for_law(cfg.controller);
    ccfg.velocity_filter_hz = cfg.velocity_filter_hz;
    ccfg.accel_limit = cfg.accel_limit;
    ccfg.velocity_limit = cfg.velocity_limit;
    let mut ctrl = Controller::new(1, ccfg).expect("valid controller config");
    let mut plant = Plant::new(1, cfg.conditions, cfg.seed).expect("valid conditions");
    plant.reset(dmp.start());
    let mut v = [0.0; MAX_JOINTS];
    v[0] = cfg.move_velocity;
    match cfg.perturbation {
        PerturbationKind::None => {}
        PerturbationKind::Stop => plant.add_perturbation(Perturbation::Stop {
            t0: cfg.t0,
            t1: cfg.t1,
            joints: ALL_JOINTS,
        }),
        PerturbationKind::Move => plant.add_perturbation(Perturbation::Move {
            t0: cfg.t0,
            t1: cfg.t1,
            velocity: v,
            joints: ALL_JOINTS,
        }),
    }
    let mut rows = Vec::with_capacity(cfg.steps);
    let mut s = Summary {
        goal: g,
        tau,
        peak_abs_ydd_r: 0.0,
        peak_abs_ydd_c: 0.0,
        peak_abs_ydd_u: 0.0,
        final_abs_error: f64::NAN,
        max_tau_ratio: 0.0,
        diverged: false,
        diverged_at: None,
        controller_faults: 0,
    };
    for (k, u) in uncoupled.iter().enumerate() {
        let t = k as f64 * DT;
        let meas = plant.measured();
        let reference = cdmp.step(&meas.y, DT);
        let (cmd, fault) = match ctrl.step(&reference, &meas, DT) {
            Ok(c) => (c.ydd_r, false),
            Err(_) => ([0.0; MAX_JOINTS], true),
        };
        let row = Row {
            t,
            y_a: plant.true_state().y[0],
            y_m: meas.y[0],
            y_c: reference.y_c[0],
            y_u: u.y[0],
            ydd_r: cmd[0],
            ydd_c: reference.ydd_c[0],
            ydd_u: u.ydd[0],
            e: cdmp.error()[0],
            tau_a: reference.tau_a,
        };
        s.peak_abs_ydd_r = s.peak_abs_ydd_r.max(row.ydd_r.abs());
        s.peak_abs_ydd_c = s.peak_abs_ydd_c.max(row.ydd_c.abs());
        s.peak_abs_ydd_u = s.peak_abs_ydd_u.max(row.ydd_u.abs());
        s.max_tau_ratio = s.max_tau_ratio.max(row.tau_a / tau);
        let finite = [row.y_a, row.y_c, row.ydd_r, row.ydd_c, row.e, row.tau_a]
            .iter()
            .all(|v| v.is_finite());
        let bad = fault
            || !finite
            || row.ydd_r.abs() >= cfg.diverge_accel
            || (row.y_a - row.y_c).abs() > cfg.diverge_position;
        if fault {
            s.controller_faults += 1;
        }
        if bad && !s.diverged {
            s.diverged = true;
            s.diverged_at = Some(t);
        }
        rows.push(row);
        plant.step(&cmd, DT);
    }
    if let Some(last) = rows.last() {
        s.final_abs_error = (last.y_a - g).abs();
    }
    Run {
        config: cfg.clone(),
        rows,
        summary: s,
    }
}
