//! What reaches the arm each cycle.
//!
//! The gate takes the outcome of a cycle (a valid command answering the
//! state, a rejected one, or none within the budget) and the cell mode, and
//! decides the acceleration the arm gets and the robot mode it reports:
//! commands are followed while they come; a missing command is covered by
//! holding the last one for `hold_cycles`; after that, or at once for a
//! rejected command or a cell-wide safe stop, the arm is braked to rest
//! within its acceleration limit. It never jumps.

use shared_types::{CellMode, Joints, RobotMode};

use crate::backend::RobotBackend;

/// The outcome of one cycle's wait for its command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Outcome {
    /// A valid command answering this cycle's state.
    Command(Joints),
    /// The controller itself asked for a safe stop (it rejected its inputs).
    SafeStopRequested,
    /// A command arrived but was invalid (non-finite, wrong joint count).
    Rejected,
    /// No command within the budget.
    Missing,
}

/// Velocity below which the arm counts as at rest.
pub const REST_EPS: f64 = 1e-6;

/// The command gate.
#[derive(Debug, Clone)]
pub struct Gate {
    hold_cycles: u32,
    mode: RobotMode,
    last: Joints,
    missed_in_row: u32,
    safe_stops: u64,
}

impl Gate {
    /// A gate that holds a missing command for `hold_cycles` cycles.
    pub fn new(hold_cycles: u32) -> Self {
        Self {
            hold_cycles,
            mode: RobotMode::Idle,
            last: [0.0; shared_types::MAX_JOINTS],
            missed_in_row: 0,
            safe_stops: 0,
        }
    }

    /// The mode after the last [`Gate::decide`].
    pub fn mode(&self) -> RobotMode {
        self.mode
    }

    /// Safe stops entered so far.
    pub fn safe_stops(&self) -> u64 {
        self.safe_stops
    }

    /// Consecutive cycles without a command.
    pub fn missed_in_row(&self) -> u32 {
        self.missed_in_row
    }

    /// Called at the start of a cycle, before the state is published: an
    /// idle arm starts following once the cell runs, so the first state of
    /// the run already says `running` (the same in the live cell and in the
    /// simulator).
    pub fn begin_cycle(&mut self, cell: CellMode) -> RobotMode {
        if cell == CellMode::Running && self.mode == RobotMode::Idle {
            self.mode = RobotMode::Running;
        }
        self.mode
    }

    fn begin_safe_stop(&mut self) {
        if !matches!(self.mode, RobotMode::SafeStopping | RobotMode::Stopped) {
            self.safe_stops += 1;
        }
        self.mode = RobotMode::SafeStopping;
    }

    /// Decides this cycle's acceleration (already within the arm's limits),
    /// for any backend: its limits, from the state it judges safety on.
    pub fn decide<B: RobotBackend + ?Sized>(
        &mut self,
        outcome: Outcome,
        cell: CellMode,
        arm: &B,
        dt: f64,
    ) -> Joints {
        let limits = arm.limits();
        match outcome {
            Outcome::Missing => self.missed_in_row += 1,
            _ => self.missed_in_row = 0,
        }
        match cell {
            CellMode::Starting => {
                // Not following commands yet; keep (or bring) the arm at rest.
                self.mode = if arm.at_rest(REST_EPS) {
                    RobotMode::Idle
                } else {
                    RobotMode::SafeStopping
                };
                return limits.brake(arm.true_qd(), dt);
            }
            CellMode::SafeStop | CellMode::ShuttingDown => self.begin_safe_stop(),
            CellMode::Running => match outcome {
                Outcome::Command(a) => {
                    self.last = a;
                    self.mode = RobotMode::Running;
                }
                Outcome::SafeStopRequested | Outcome::Rejected => self.begin_safe_stop(),
                Outcome::Missing => match self.mode {
                    RobotMode::Running | RobotMode::Holding
                        if self.missed_in_row <= self.hold_cycles =>
                    {
                        self.mode = RobotMode::Holding
                    }
                    RobotMode::Idle => {}
                    _ => self.begin_safe_stop(),
                },
            },
        }
        match self.mode {
            // The gate itself never enters lead-through (RobotCore reports it).
            RobotMode::Running | RobotMode::Holding | RobotMode::LeadThrough => {
                limits.limit(arm.true_qd(), &self.last, dt)
            }
            RobotMode::Idle | RobotMode::SafeStopping | RobotMode::Stopped => {
                let brake = limits.brake(arm.true_qd(), dt);
                if self.mode == RobotMode::SafeStopping && brake_reaches_rest(arm, &brake, dt) {
                    self.mode = RobotMode::Stopped;
                }
                brake
            }
        }
    }
}

fn brake_reaches_rest<B: RobotBackend + ?Sized>(arm: &B, brake: &Joints, dt: f64) -> bool {
    let n = arm.limits().n;
    (0..n).all(|j| (arm.true_qd()[j] + brake[j] * dt).abs() < REST_EPS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::{SimArm, uniform_params};
    use shared_types::MAX_JOINTS;

    fn arm() -> SimArm {
        SimArm::new(uniform_params(1, 2.0, 5.0, 1.0, 0), [0.0; MAX_JOINTS]).unwrap()
    }

    fn run(gate: &mut Gate, arm: &mut SimArm, o: Outcome, cell: CellMode) -> Joints {
        gate.begin_cycle(cell);
        let a = gate.decide(o, cell, arm, 0.004);
        arm.step(&a, 0.004);
        a
    }

    #[test]
    fn holds_then_brakes_within_limit_then_resumes() {
        let mut g = Gate::new(5);
        let mut a = arm();
        let mut cmd = [0.0; MAX_JOINTS];
        cmd[0] = 3.0;
        for _ in 0..100 {
            run(&mut g, &mut a, Outcome::Command(cmd), CellMode::Running);
        }
        assert_eq!(g.mode(), RobotMode::Running);
        let v = a.true_qd()[0];
        assert!((v - 1.2).abs() < 1e-9);
        for i in 1..=5 {
            let acc = run(&mut g, &mut a, Outcome::Missing, CellMode::Running);
            assert_eq!(g.mode(), RobotMode::Holding, "cycle {i}");
            assert_eq!(acc[0], 3.0, "the last command is held");
        }
        let acc = run(&mut g, &mut a, Outcome::Missing, CellMode::Running);
        assert_eq!(g.mode(), RobotMode::SafeStopping);
        assert_eq!(acc[0], -5.0);
        assert_eq!(g.safe_stops(), 1);
        let mut n = 0;
        while g.mode() != RobotMode::Stopped {
            let acc = run(&mut g, &mut a, Outcome::Missing, CellMode::Running);
            assert!(acc[0].abs() <= 5.0);
            n += 1;
            assert!(n < 200);
        }
        assert!(a.at_rest(REST_EPS));
        assert_eq!(g.safe_stops(), 1, "one safe stop, not one per cycle");
        // commands return: the arm follows them again
        run(&mut g, &mut a, Outcome::Command(cmd), CellMode::Running);
        assert_eq!(g.mode(), RobotMode::Running);
    }

    #[test]
    fn rejected_command_stops_at_once_and_cell_safe_stop_overrides() {
        let mut g = Gate::new(5);
        let mut a = arm();
        let mut cmd = [0.0; MAX_JOINTS];
        cmd[0] = 1.0;
        run(&mut g, &mut a, Outcome::Command(cmd), CellMode::Running);
        run(&mut g, &mut a, Outcome::Rejected, CellMode::Running);
        assert!(matches!(
            g.mode(),
            RobotMode::SafeStopping | RobotMode::Stopped
        ));
        let mut g = Gate::new(5);
        run(&mut g, &mut a, Outcome::Command(cmd), CellMode::Running);
        let acc = run(&mut g, &mut a, Outcome::Command(cmd), CellMode::SafeStop);
        assert!(
            acc[0] <= 0.0,
            "commands are ignored during a cell safe stop"
        );
        assert!(matches!(
            g.mode(),
            RobotMode::SafeStopping | RobotMode::Stopped
        ));
    }

    #[test]
    fn idle_until_the_cell_runs() {
        let mut g = Gate::new(5);
        let mut a = arm();
        let mut cmd = [0.0; MAX_JOINTS];
        cmd[0] = 1.0;
        let acc = run(&mut g, &mut a, Outcome::Command(cmd), CellMode::Starting);
        assert_eq!(acc[0], 0.0);
        assert_eq!(g.mode(), RobotMode::Idle);
        // the cell runs: the arm follows from the first cycle on
        run(&mut g, &mut a, Outcome::Command(cmd), CellMode::Running);
        assert_eq!(g.mode(), RobotMode::Running);
        assert_eq!(g.safe_stops(), 0);
    }
}
