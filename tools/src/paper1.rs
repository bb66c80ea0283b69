//! Paper I's work flow in one process: the same cores as the live cell
//! (robot-io's arm, gate and lead-through, dmp's generator, the
//! controller), stepped in lockstep, for the scenarios of
//! [`motion::paper1`].
//!
//! One attempt: the deficient DMP (fitted to the attempt's taught
//! demonstration) runs from the start pose; the operator model leads the
//! arm back along the path the arm took and on along the corrected one
//! (the mark where the corrected part starts), every cycle's measured
//! position recorded as in robot-io; the correction core forms the new
//! DMP; a homing DMP takes the arm back to the start pose; the new DMP
//! runs; [`motion::paper1::judge`] says whether it did the task. The live
//! test (`tests/paper1_live.rs`) drives the same steps through `snapcell
//! ctl`.

use controller::Tracker;
use correction::{Problem, Solver};
use dmp_process::generator::{Generator, Mode};
use dmp_process::sequencer::Primitive;
use motion::coupled::CouplingParams;
use motion::dmp::Dmp;
use motion::operator::{self, OperatorParams};
use motion::paper1::{self, Attempt, Scenario, Verdict};
use robot_io::core::RobotCore;
use robot_io::lead::{LastRun, REST_SPEED};
use runtime::config::CellConfig;
use serde::Serialize;
use shared_types::{CellMode, Joints, MAX_JOINTS};

/// The λ of the correction in the scenarios.
pub const LAMBDA: f64 = correction::DEFAULT_LAMBDA;

/// The operator's peak hand speed in the scenarios (rad/s).
pub const HAND_SPEED: f64 = 0.25;

/// The most cycles a motion may take before the attempt fails (60 s).
const MAX_CYCLES: usize = 15_000;

/// What one attempt did.
#[derive(Debug, Clone, Serialize)]
pub struct AttemptReport {
    /// "A" or "B".
    pub scenario: &'static str,
    /// Its seed.
    pub seed: u64,
    /// The deficient run, judged.
    pub deficient_end_error_mm: f64,
    /// The deficient run's least distance from the obstacle (mm; null
    /// without one).
    pub deficient_clearance_mm: Option<f64>,
    /// The corrected run, judged.
    pub end_error_mm: f64,
    /// The corrected run's least distance from the obstacle (mm).
    pub clearance_mm: Option<f64>,
    /// The corrected run did the task.
    pub success: bool,
    /// M, the deficient rows kept.
    pub retained_until: usize,
    /// Rows of the demonstration, and its mark.
    pub demo_rows: usize,
    /// The mark's row.
    pub mark_row: usize,
    /// The solver's report.
    pub solver: String,
}

fn mm(v: f64) -> f64 {
    v * 1e3
}

fn finite_mm(v: f64) -> Option<f64> {
    v.is_finite().then(|| mm(v))
}

fn joints(row: &[f64]) -> Joints {
    let mut q = [0.0; MAX_JOINTS];
    q[..row.len()].copy_from_slice(row);
    q
}

fn seven(row: &[f64]) -> [f64; 7] {
    let mut q = [0.0; 7];
    q.copy_from_slice(&row[..7]);
    q
}

/// The cell's cores in one process.
pub struct Lab {
    cfg: CellConfig,
    robot: RobotCore,
    generator: Generator,
    tracker: Tracker,
    last_run: LastRun,
}

impl Lab {
    /// The cores of `cfg` (a 7-joint simulated arm), the arm at its start
    /// pose, dmp holding.
    pub fn new(cfg: &CellConfig) -> Result<Self, String> {
        let n = cfg.robot.joints as usize;
        if n != 7 {
            return Err(format!(
                "Paper I's scenarios need 7 joints, the config has {n}"
            ));
        }
        Ok(Self {
            cfg: cfg.clone(),
            robot: RobotCore::from_config(cfg)?,
            generator: Generator::new(Mode::Hold),
            tracker: Tracker::new(cfg)?,
            last_run: LastRun::new(n, MAX_CYCLES),
        })
    }

    /// One cycle as robot-io, dmp and the controller run it; with `hand`
    /// the arm follows the hand (lead-through). The measured position.
    fn cycle(&mut self, hand: Option<&Joints>) -> Joints {
        self.robot.set_lead(hand.is_some());
        let state = self.robot.begin_cycle(CellMode::Running);
        if hand.is_none() {
            let at_rest = self.robot.arm().at_rest(REST_SPEED);
            self.last_run.push(&state.q, at_rest);
        }
        let reference = self.generator.step(&state);
        let command = self.tracker.step(&reference, &state);
        let outcome = self.robot.outcome(&command);
        match hand {
            Some(h) => {
                self.robot.end_cycle_led(outcome, CellMode::Running, h);
            }
            None => {
                self.robot.end_cycle(outcome, CellMode::Running);
            }
        }
        state.q
    }

    /// Runs `dmp` (as `ctl dmp run` does) until it has finished and the arm
    /// has rested; the path the arm took (as robot-io keeps it).
    pub fn run(&mut self, name: &str, dmp: Dmp) -> Result<Vec<f64>, String> {
        let coupling = CouplingParams::from_config(&self.cfg.dmp);
        self.generator.run_primitive(
            Primitive {
                name: name.to_string(),
                dmp,
            },
            coupling,
            self.cfg.dt(),
        );
        let mut rested = 0;
        for _ in 0..MAX_CYCLES {
            self.cycle(None);
            let done = self.generator.is_done() && self.robot.arm().at_rest(REST_SPEED);
            rested = if done { rested + 1 } else { 0 };
            if rested > 2 * robot_io::lead::REST_CYCLES as usize {
                return self
                    .last_run
                    .path()
                    .map(<[f64]>::to_vec)
                    .map_err(|e| format!("{name}: {e}"));
            }
        }
        Err(format!("{name} did not finish within {MAX_CYCLES} cycles"))
    }

    /// Leads the arm along `hand` (row-major, 7 per row): the measured
    /// position of every cycle, as robot-io records a demonstration.
    pub fn lead(&mut self, hand: &[f64]) -> Vec<f64> {
        let mut rows = Vec::with_capacity(hand.len());
        for h in hand.chunks(7) {
            let q = self.cycle(Some(&joints(h)));
            rows.extend_from_slice(&q[..7]);
        }
        // The hand lets go; dmp holds where it left the arm.
        self.cycle(None);
        rows
    }

    /// The arm's true position.
    pub fn q(&self) -> [f64; 7] {
        seven(self.robot.arm().true_q())
    }
}

/// The homing move between attempts: a minimum-jerk line in joint space
/// from `from` to `to` in `seconds`, one row per 4 ms (both ends included).
pub fn homing_line(from: &[f64; 7], to: &[f64; 7], seconds: f64) -> Vec<[f64; 7]> {
    let n = (seconds / motion::DT).ceil() as usize;
    (0..=n)
        .map(|k| {
            let s = operator::min_jerk(k as f64 / n as f64);
            std::array::from_fn(|j| from[j] + s * (to[j] - from[j]))
        })
        .collect()
}

/// The DMP of [`homing_line`].
pub fn homing(from: &[f64; 7], to: &[f64; 7], seconds: f64) -> Result<Dmp, String> {
    Dmp::fit_rows(&homing_line(from, to, seconds), motion::DT)
        .map_err(|e| format!("homing DMP: {e}"))
}

/// The operator for `attempt` after the deficient run `path`: back along
/// it to the attempt's turn, then through the corrective waypoints (joint
/// configurations by inverse kinematics from the turn) into the target.
pub fn operator_for(attempt: &Attempt, path: &[f64], seed: u64) -> Result<OperatorParams, String> {
    let rows = path.len() / 7;
    // The turn as the operator model finds it: a fraction of the arc length.
    let turn = seven(&path[turn_row(path, attempt.turn_fraction) * 7..][..7]);
    let corrective = attempt.corrective_path(&turn).map_err(|e| e.to_string())?;
    // The joint configurations at the waypoints, along the continuation.
    let mut points: Vec<Vec<f64>> = Vec::new();
    let mut w = 0;
    for q in &corrective {
        if w < attempt.corrective_waypoints.len() {
            let p = motion::kinematics::tool_position(q);
            let t = attempt.corrective_waypoints[w];
            if motion::kinematics::norm3([p[0] - t[0], p[1] - t[1], p[2] - t[2]]) < 1e-6 {
                points.push(q.to_vec());
                w += 1;
            }
        }
    }
    if w != attempt.corrective_waypoints.len() || rows == 0 {
        return Err("the corrective path misses a waypoint".into());
    }
    let target = points.pop().expect("the target is a waypoint");
    Ok(OperatorParams {
        back_to: attempt.turn_fraction,
        target,
        via: points,
        speed: HAND_SPEED,
        pause_s: 0.4,
        settle_s: 0.3,
        noise: 1e-3,
        seed,
    })
}

/// The row of `path` at `fraction` of its arc length.
fn turn_row(path: &[f64], fraction: f64) -> usize {
    let rows: Vec<&[f64]> = path.chunks(7).collect();
    let d = |a: &[f64], b: &[f64]| -> f64 {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt()
    };
    let total: f64 = rows.windows(2).map(|w| d(w[0], w[1])).sum();
    let mut s = 0.0;
    for (i, w) in rows.windows(2).enumerate() {
        if s >= fraction * total {
            return i;
        }
        s += d(w[0], w[1]);
    }
    rows.len() - 1
}

/// Runs attempt `seed` of `scenario` in the cell `cfg`.
pub fn attempt_in_sim(
    cfg: &CellConfig,
    scenario: Scenario,
    seed: u64,
) -> Result<AttemptReport, String> {
    let attempt = paper1::attempt(scenario, seed).map_err(|e| e.to_string())?;
    let mut lab = Lab::new(cfg)?;
    let deficient_dmp =
        Dmp::fit_rows(&attempt.deficient_demo, motion::DT).map_err(|e| e.to_string())?;
    let deficient = lab.run("deficient", deficient_dmp)?;
    let d_rows: Vec<[f64; 7]> = deficient.chunks(7).map(seven).collect();
    let before = paper1::judge(&attempt, &d_rows);
    // The operator leads the arm back and on; the mark at the turn.
    let params = operator_for(&attempt, &deficient, seed)?;
    let hand = operator::plan(&deficient, 7, &params, motion::DT, MAX_CYCLES)
        .map_err(|e| e.to_string())?;
    let demo = lab.lead(&hand.rows);
    let mark_row = hand.turn_row;
    let outcome = correction::correct(
        &Problem {
            dims: 7,
            deficient: &deficient,
            corrective: &demo,
            split: mark_row,
            lambda: LAMBDA,
            retain_until: None,
        },
        Solver::Auto,
    )
    .map_err(|e| e.to_string())?;
    let corrected =
        correction::fit_merged(&outcome.merged, 7, motion::DT).map_err(|e| e.to_string())?;
    // Home, then the corrected DMP.
    let here = lab.q();
    lab.run("home", homing(&here, &paper1::START, 3.0)?)?;
    let run = lab.run("corrected", corrected)?;
    let rows: Vec<[f64; 7]> = run.chunks(7).map(seven).collect();
    let after: Verdict = paper1::judge(&attempt, &rows);
    Ok(AttemptReport {
        scenario: scenario.as_str(),
        seed,
        deficient_end_error_mm: mm(before.end_error),
        deficient_clearance_mm: finite_mm(before.clearance),
        end_error_mm: mm(after.end_error),
        clearance_mm: finite_mm(after.clearance),
        success: after.success,
        retained_until: outcome.report.retained_until,
        demo_rows: demo.len() / 7,
        mark_row,
        solver: outcome.report.solver.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> CellConfig {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../config/scenarios/paper1.toml");
        CellConfig::load(&path).unwrap()
    }

    #[test]
    fn fifty_attempts_of_each_scenario_in_the_simulator() {
        let cfg = config();
        for scenario in [Scenario::A, Scenario::B] {
            let reports: Vec<AttemptReport> = (0..50)
                .map(|seed| attempt_in_sim(&cfg, scenario, seed).unwrap())
                .collect();
            let ok = reports.iter().filter(|r| r.success).count();
            let worst = reports.iter().map(|r| r.end_error_mm).fold(0.0, f64::max);
            let least = reports
                .iter()
                .filter_map(|r| r.clearance_mm)
                .fold(f64::INFINITY, f64::min);
            println!(
                "scenario {}: {ok}/50, worst end error {worst:.3} mm, least clearance {least:.1} mm",
                scenario.as_str()
            );
            for r in reports.iter().filter(|r| !r.success) {
                println!("  failed: {r:?}");
            }
            assert_eq!(ok, 50);
        }
    }

    #[test]
    fn one_attempt_of_each_scenario_succeeds_in_the_simulator() {
        let cfg = config();
        for scenario in [Scenario::A, Scenario::B] {
            let r = attempt_in_sim(&cfg, scenario, 1).unwrap();
            println!("{r:?}");
            assert!(r.deficient_end_error_mm > 2.0 || r.deficient_clearance_mm == Some(0.0));
            assert!(r.success, "{r:?}");
        }
    }
}
