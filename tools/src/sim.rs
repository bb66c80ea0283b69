//! The in-process simulator: the cores of robot-io, dmp and controller
//! called in lockstep, in the order the live cell runs them (state →
//! reference → command → arm), faster than real time and deterministic for
//! a seed. With no missed cycle the live cell produces the same numbers.

use std::io::Write;
use std::path::Path;

use controller::Tracker;
use dmp_process::generator::{Generator, Mode};
use dmp_process::sequencer::{Primitive, Step};
use motion::paper2::{self, PerturbationKind, Row};
use robot_io::core::RobotCore;
use runtime::config::{CellConfig, ControlLaw};
use serde::Serialize;
use shared_types::CellMode;

/// The figures of a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimSummary {
    /// Joint the rows describe.
    pub joint: usize,
    /// Cycles simulated.
    pub steps: usize,
    /// Largest |ÿ_r|.
    pub peak_abs_ydd_r: f64,
    /// Largest |ÿ_u|.
    pub peak_abs_ydd_u: f64,
    /// |y_a − g| at the end (g of the last primitive).
    pub final_abs_error: f64,
    /// Whether the loop diverged (non-finite, |ÿ_r| ≥ 1000, or |y_a − y_c| > 1).
    pub diverged: bool,
    /// Largest τ_a/τ.
    pub max_tau_ratio: f64,
    /// Whether the task sequence finished.
    pub done: bool,
}

/// A simulated run.
#[derive(Debug, Clone)]
pub struct SimRun {
    /// One row per cycle for the chosen joint (y_u and ÿ_u: the first
    /// primitive's rollout, or the reference itself without primitives).
    pub rows: Vec<Row>,
    /// Summary.
    pub summary: SimSummary,
}

/// The generator the config asks for, with `primitives` for mode `tasks`
/// ([`Mode::from_config`], as the live dmp starts).
pub fn generator(cfg: &CellConfig, steps: Vec<Step>) -> Generator {
    Generator::new(Mode::from_config(cfg, steps))
}

/// Runs `steps` cycles of the cell `cfg` (with the task `primitives`, for
/// mode `tasks`) and records `joint`.
pub fn run(
    cfg: &CellConfig,
    primitives: Vec<Step>,
    steps: usize,
    joint: usize,
) -> Result<SimRun, String> {
    let n = cfg.robot.joints;
    if joint >= n as usize {
        return Err(format!("joint {joint} does not exist ({n} joints)"));
    }
    let dt = cfg.dt();
    let first = primitives
        .iter()
        .find_map(Step::primitive)
        .map(|p| p.dmp.clone());
    let goal = primitives
        .iter()
        .rev()
        .find_map(Step::primitive)
        .map(|p| p.dmp.goal()[joint])
        .or_else(|| cfg.robot.initial_position.get(joint).copied())
        .unwrap_or(0.0);
    let uncoupled = first.as_ref().map(|d| d.rollout(steps, dt));
    let mut robot = RobotCore::from_config(cfg)?;
    let mut generator = generator(cfg, primitives);
    let mut tracker = Tracker::new(cfg)?;
    let mut rows = Vec::with_capacity(steps);
    let mut diverged = false;
    let mut max_tau_ratio: f64 = 0.0;
    for k in 0..steps {
        let y_a = robot.arm().true_q()[joint];
        let state = robot.begin_cycle(CellMode::Running);
        let reference = generator.step(&state);
        let command = tracker.step(&reference, &state);
        robot.end_cycle(robot.outcome(&command), CellMode::Running);
        let (y_u, ydd_u) = match &uncoupled {
            Some(u) => (u[k].y[joint], u[k].ydd[joint]),
            None => (reference.y[joint], reference.ydd[joint]),
        };
        let row = Row {
            t: state.sim_time,
            y_a,
            y_m: state.q[joint],
            y_c: reference.y[joint],
            y_u,
            ydd_r: command.qdd[joint],
            ydd_c: reference.ydd[joint],
            ydd_u,
            e: generator.coupling_error()[joint],
            tau_a: reference.tau_a,
        };
        if reference.tau > 0.0 {
            max_tau_ratio = max_tau_ratio.max(reference.tau_a / reference.tau);
        }
        let finite = [row.y_a, row.y_c, row.ydd_r, row.ydd_c, row.tau_a]
            .iter()
            .all(|v| v.is_finite());
        if !finite
            || command.safe_stop != 0
            || row.ydd_r.abs() >= 1000.0
            || (row.y_a - row.y_c).abs() > 1.0
        {
            diverged = true;
        }
        rows.push(row);
    }
    let summary = SimSummary {
        joint,
        steps,
        peak_abs_ydd_r: rows.iter().fold(0.0, |m, r| m.max(r.ydd_r.abs())),
        peak_abs_ydd_u: rows.iter().fold(0.0, |m, r| m.max(r.ydd_u.abs())),
        final_abs_error: (robot.arm().true_q()[joint] - goal).abs(),
        diverged,
        max_tau_ratio,
        done: generator.is_done(),
    };
    Ok(SimRun { rows, summary })
}

/// The Paper II scenario as a cell config: one joint, the paper's
/// controller gains and conditions, limits far above what it needs.
pub fn paper2_config(
    law: &str,
    perturbation: PerturbationKind,
    noise: bool,
    delay_samples: Option<u32>,
    seed: u64,
) -> CellConfig {
    let mut cfg = CellConfig::parse(PAPER2_TOML, "paper2 (built in)")
        .expect("the built-in scenario is valid");
    // The command line checked the name; anything but `baseline` is 2DOF.
    let law = law.parse().unwrap_or(ControlLaw::TwoDof);
    cfg.controller.law = law;
    cfg.dmp.k_t = if law == ControlLaw::Baseline {
        paper2::BASELINE_K_T
    } else {
        0.0
    };
    let c = &mut cfg.robot.conditions;
    if noise {
        c.position_noise = 1e-3;
        c.slow_error = 1e-3;
        c.velocity_noise = 1e-3;
        c.delay_samples = 3;
        cfg.controller.velocity_filter_hz = motion::control::DEFAULT_VELOCITY_FILTER_HZ;
    } else {
        cfg.controller.velocity_filter_hz = 0.0;
    }
    if let Some(d) = delay_samples {
        c.delay_samples = d;
    }
    cfg.robot.seed = seed;
    cfg.robot.perturbations.clear();
    let kind = match perturbation {
        PerturbationKind::None => None,
        PerturbationKind::Stop => Some(runtime::config::PerturbationKind::Stop),
        PerturbationKind::Move => Some(runtime::config::PerturbationKind::Move),
    };
    if let Some(kind) = kind {
        cfg.robot
            .perturbations
            .push(runtime::config::PerturbationConfig {
                kind,
                t0: 2.0,
                t1: 3.0,
                velocity: vec![0.15],
                joints: vec![],
                knots: vec![],
            });
    }
    cfg
}

/// The paper's primitive, fitted from its demonstration.
pub fn paper2_primitives() -> Vec<Step> {
    vec![Step::Dmp(Primitive {
        name: "paper2".into(),
        dmp: paper2::paper_dmp(),
    })]
}

/// The built-in Paper II scenario (tasks are supplied in memory).
pub const PAPER2_TOML: &str = r#"
[cell]
instance = "sim"

[robot]
joints = 1
initial_position = [0.0]
max_velocity = [100.0]
max_acceleration = [10000.0]
torque_noise = 0.0
seed = 1

[dmp]
mode = "tasks"
tasks = [{ name = "paper2", file = "dmp/paper2.json" }]

[controller]
law = "twodof"

[processes.robot-io]
role = "robot-io"
"#;

/// Writes the rows as CSV (t, y_a, y_c, y_u, ydd_r, ydd_c, ydd_u, e, tau_a,
/// y_m), every number in its shortest exact form, atomically.
pub fn write_csv(rows: &[Row], path: &Path) -> std::io::Result<()> {
    let mut out = Vec::with_capacity(rows.len() * 160);
    writeln!(out, "t,y_a,y_c,y_u,ydd_r,ydd_c,ydd_u,e,tau_a,y_m")?;
    for r in rows {
        writeln!(
            out,
            "{},{},{},{},{},{},{},{},{},{}",
            r.t, r.y_a, r.y_c, r.y_u, r.ydd_r, r.ydd_c, r.ydd_u, r.e, r.tau_a, r.y_m
        )?;
    }
    supervisor::report::write_atomic(path, &out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use motion::control::Law;
    use motion::paper2::ScenarioConfig;

    fn compare(law: Law, name: &str, p: PerturbationKind, noise: bool) {
        let cfg = paper2_config(name, p, noise, None, 1);
        let ours = run(&cfg, paper2_primitives(), 2100, 0).unwrap();
        let theirs = paper2::run(&ScenarioConfig::new(law, p, noise));
        assert_eq!(ours.rows.len(), theirs.rows.len());
        // Identical values (0.0 and -0.0 are the same number) until the
        // reference model diverges; past that the arm's own limits act.
        let until = theirs.summary.diverged_at.unwrap_or(f64::INFINITY);
        for (a, b) in ours
            .rows
            .iter()
            .zip(&theirs.rows)
            .filter(|(_, b)| b.t < until)
        {
            assert_eq!(a.y_a, b.y_a, "y_a at t={}", b.t);
            assert_eq!(a.y_c, b.y_c, "y_c at t={}", b.t);
            assert_eq!(a.ydd_r, b.ydd_r, "ydd_r at t={}", b.t);
            assert_eq!(a.tau_a, b.tau_a, "tau_a at t={}", b.t);
        }
        assert_eq!(ours.summary.diverged, theirs.summary.diverged);
    }

    #[test]
    fn the_cell_cores_reproduce_the_paper2_reference_model_exactly() {
        compare(Law::TwoDof, "twodof", PerturbationKind::Stop, false);
        compare(Law::TwoDof, "twodof", PerturbationKind::Move, true);
        compare(Law::Baseline, "baseline", PerturbationKind::Stop, false);
        compare(Law::Baseline, "baseline", PerturbationKind::None, true);
    }

    #[test]
    fn published_figures_through_the_cell_cores() {
        let r = |law, p, noise| {
            run(
                &paper2_config(law, p, noise, None, 1),
                paper2_primitives(),
                2100,
                0,
            )
            .unwrap()
            .summary
        };
        let (b_stop, t_stop) = (
            r("baseline", PerturbationKind::Stop, false),
            r("twodof", PerturbationKind::Stop, false),
        );
        let (b_move, t_move) = (
            r("baseline", PerturbationKind::Move, false),
            r("twodof", PerturbationKind::Move, false),
        );
        assert!(b_stop.peak_abs_ydd_r >= 5.0 * t_stop.peak_abs_ydd_r);
        assert!(b_move.peak_abs_ydd_r >= 10.0 * t_move.peak_abs_ydd_r);
        assert!(r("baseline", PerturbationKind::None, true).diverged);
        for p in [PerturbationKind::Stop, PerturbationKind::Move] {
            let s = r("twodof", p, true);
            assert!(!s.diverged);
            assert!(s.peak_abs_ydd_r <= 20.0, "{}", s.peak_abs_ydd_r);
            assert!(s.final_abs_error <= 5e-3, "{}", s.final_abs_error);
            assert!(s.max_tau_ratio > 50.0);
        }
        // delay: 2DOF stable at 100 ms, baseline diverges at 16 ms
        let delayed = |law, d| {
            run(
                &paper2_config(law, PerturbationKind::None, false, Some(d), 1),
                paper2_primitives(),
                2100,
                0,
            )
            .unwrap()
            .summary
        };
        assert!(!delayed("twodof", 25).diverged);
        assert!(delayed("baseline", 4).diverged);
    }

    #[test]
    fn a_task_sequence_with_a_goal_override_runs_primitive_after_primitive() {
        let text = include_str!("../../config/scenarios/reach7.toml");
        let mut cfg = CellConfig::parse(text, "reach7.toml").unwrap();
        let mut elsewhere = cfg.dmp.tasks[0].clone();
        elsewhere.name = "elsewhere".into();
        elsewhere.goal = Some(vec![-0.3, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9]);
        cfg.dmp.tasks.push(elsewhere);
        cfg.resolve_paths(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios"));
        cfg.robot.torque_noise = 0.0;
        let prims = dmp_process::load_steps(&cfg).unwrap();
        let run = run(&cfg, prims, 3000, 0).unwrap();
        assert!(run.summary.done, "both primitives finished");
        assert!(
            run.summary.final_abs_error < 1e-3,
            "ends at the overridden goal"
        );
        // the first primitive reached its goal before the second began
        assert!(run.rows.iter().any(|r| (r.y_a - 0.4).abs() < 1e-3));
        assert!(!run.summary.diverged);
    }

    #[test]
    fn same_seed_same_numbers_other_seed_other_numbers() {
        let a = run(
            &paper2_config("twodof", PerturbationKind::Stop, true, None, 7),
            paper2_primitives(),
            600,
            0,
        )
        .unwrap();
        let b = run(
            &paper2_config("twodof", PerturbationKind::Stop, true, None, 7),
            paper2_primitives(),
            600,
            0,
        )
        .unwrap();
        let c = run(
            &paper2_config("twodof", PerturbationKind::Stop, true, None, 8),
            paper2_primitives(),
            600,
            0,
        )
        .unwrap();
        assert_eq!(a.rows, b.rows);
        assert_ne!(a.rows, c.rows);
    }
}
