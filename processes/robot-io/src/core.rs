//! One robot-io cycle as a pure function of its inputs: what the live
//! process and the in-process simulator both run.

use motion::plant::{ALL_JOINTS, Conditions, Knot, Perturbation};
use runtime::config::{CellConfig, PerturbationConfig, PerturbationKind, RobotSection};
use shared_types::{CellMode, JointCommand, JointState, Joints, MAX_JOINTS};

use crate::arm::{ArmParams, SimArm};
use crate::gate::{Gate, Outcome, REST_EPS};

/// Cycles a stopping robot-io brakes beyond what its limits need before it
/// exits anyway (see [`RobotCore::cycles_to_rest`]).
pub const EXIT_MARGIN_CYCLES: u64 = 10;

/// The arm and its gate, stepped once per cycle.
#[derive(Debug, Clone)]
pub struct RobotCore {
    arm: SimArm,
    gate: Gate,
    n: u32,
    dt: f64,
    seq: u64,
}

/// Converts a configured perturbation to the plant's.
pub fn perturbation(p: &PerturbationConfig, n: u32) -> Perturbation {
    let joints = if p.joints.is_empty() {
        ALL_JOINTS
    } else {
        p.joints.iter().fold(0u8, |m, j| m | (1 << j))
    };
    let knots = || -> Vec<Knot> {
        p.knots
            .iter()
            .map(|k| {
                let mut value = [0.0; MAX_JOINTS];
                for (v, x) in value.iter_mut().zip(&k[1..]) {
                    *v = *x;
                }
                Knot { t: k[0], value }
            })
            .collect()
    };
    match p.kind {
        PerturbationKind::Stop => Perturbation::Stop {
            t0: p.t0,
            t1: p.t1,
            joints,
        },
        PerturbationKind::Move => Perturbation::Move {
            t0: p.t0,
            t1: p.t1,
            velocity: RobotSection::per_joint(&p.velocity, n),
            joints,
        },
        PerturbationKind::VelocityProfile => Perturbation::VelocityProfile {
            knots: knots(),
            joints,
        },
        PerturbationKind::AccelProfile => Perturbation::AccelProfile { knots: knots() },
    }
}

impl RobotCore {
    /// The robot of a (validated) cell config.
    pub fn from_config(cfg: &CellConfig) -> Result<Self, String> {
        let r = &cfg.robot;
        let n = r.joints;
        let c = &r.conditions;
        let params = ArmParams {
            n: n as usize,
            max_velocity: RobotSection::per_joint(&r.max_velocity, n),
            max_acceleration: RobotSection::per_joint(&r.max_acceleration, n),
            inertia: RobotSection::per_joint(&r.inertia, n),
            viscous_friction: RobotSection::per_joint(&r.viscous_friction, n),
            torque_noise: r.torque_noise,
            seed: r.seed,
            conditions: Conditions {
                delay_samples: c.delay_samples as usize,
                position_noise: c.position_noise,
                slow_error: c.slow_error,
                slow_error_tau: c.slow_error_tau_s,
                velocity_noise: c.velocity_noise,
            },
        };
        let mut q0 = [0.0; MAX_JOINTS];
        for (q, v) in q0.iter_mut().zip(&r.initial_position) {
            *q = *v;
        }
        let mut arm = SimArm::new(params, q0).map_err(|e| format!("config key 'robot': {e}"))?;
        for p in &r.perturbations {
            arm.add_perturbation(perturbation(p, n));
        }
        Ok(Self {
            arm,
            gate: Gate::new(cfg.cell.hold_cycles),
            n,
            dt: cfg.dt(),
            seq: 0,
        })
    }

    /// The arm.
    pub fn arm(&self) -> &SimArm {
        &self.arm
    }

    /// The gate.
    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// Whether the arm is at rest (every joint's true |q̇| below [`REST_EPS`]).
    pub fn at_rest(&self) -> bool {
        self.arm.at_rest(REST_EPS)
    }

    /// The most cycles the safe-stop brake needs to bring the arm to rest
    /// from now, plus [`EXIT_MARGIN_CYCLES`]: per joint its speed (or its
    /// velocity limit, if higher) over its acceleration limit. A robot-io
    /// asked to exit while the arm moves brakes (cell mode shutting down)
    /// until the arm rests or this many cycles have passed (a coworker
    /// pushing the arm can keep it from rest), then exits.
    pub fn cycles_to_rest(&self) -> u64 {
        let p = self.arm.params();
        let qd = self.arm.true_qd();
        let seconds = (0..p.n)
            .map(|j| qd[j].abs().max(p.max_velocity[j]) / p.max_acceleration[j])
            .fold(0.0f64, f64::max);
        (seconds / self.dt).ceil() as u64 + EXIT_MARGIN_CYCLES
    }

    /// Adds a perturbation starting `after_s` from now (a command at run time).
    pub fn perturb_from_now(&mut self, p: &PerturbationConfig) {
        let mut p = p.clone();
        let now = self.arm.time();
        p.t0 += now;
        p.t1 += now;
        for k in &mut p.knots {
            if let Some(t) = k.first_mut() {
                *t += now;
            }
        }
        self.arm.add_perturbation(perturbation(&p, self.n));
    }

    /// Starts a cycle: the state to publish (its `stamp_ns` is the caller's).
    pub fn begin_cycle(&mut self, cell: CellMode) -> JointState {
        self.seq += 1;
        let mode = self.gate.begin_cycle(cell);
        JointState {
            seq: self.seq,
            stamp_ns: 0,
            n_joints: self.n,
            mode: mode.code(),
            q: self.arm.q(),
            qd: self.arm.qd(),
            tau: *self.arm.tau(),
            sim_time: self.arm.time(),
        }
    }

    /// Ends a cycle with its outcome: decides and applies the acceleration;
    /// returns it. An idle arm of a starting cell is not stepped (its time
    /// starts when the cell runs).
    pub fn end_cycle(&mut self, outcome: Outcome, cell: CellMode) -> Joints {
        let accel = self.gate.decide(outcome, cell, &self.arm, self.dt);
        let idle = cell == CellMode::Starting && self.gate.mode() == shared_types::RobotMode::Idle;
        if !idle {
            self.arm.step(&accel, self.dt);
        }
        accel
    }
}

/// What a received command means for the gate.
pub fn classify(cmd: &JointCommand, n: u32) -> Outcome {
    if cmd.n_joints != n || !cmd.is_valid() {
        Outcome::Rejected
    } else if cmd.safe_stop != 0 {
        Outcome::SafeStopRequested
    } else {
        Outcome::Command(cmd.qdd)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::RobotMode;

    fn core(extra: &str) -> RobotCore {
        let text = format!(
            "[cell]\n[robot]\njoints = 2\nmax_velocity = [1.0, 2.0]\nmax_acceleration = [10.0, 5.0]\ntorque_noise = 0.0\n{extra}[processes.a]\nbinary = \"a\"\n"
        );
        RobotCore::from_config(&CellConfig::parse(&text, "t.toml").unwrap()).unwrap()
    }

    fn command(a0: f64, a1: f64) -> Outcome {
        let mut a = [0.0; MAX_JOINTS];
        a[0] = a0;
        a[1] = a1;
        Outcome::Command(a)
    }

    /// Steps `core` like the live loop on an exit: brakes (cell shutting
    /// down) until rest or the bound; returns the cycles it braked.
    fn brake_to_exit(core: &mut RobotCore) -> u64 {
        let bound = core.cycles_to_rest();
        let limit = [10.0, 5.0];
        let mut cycles = 0;
        while !core.at_rest() && cycles < bound {
            let before = *core.arm().true_qd();
            core.begin_cycle(CellMode::ShuttingDown);
            let a = core.end_cycle(command(10.0, 5.0), CellMode::ShuttingDown);
            for j in 0..2 {
                assert!(a[j].abs() <= limit[j] + 1e-12, "joint {j}: {}", a[j]);
                assert!(
                    core.arm().true_qd()[j].abs() <= before[j].abs() + 1e-12,
                    "the brake only slows the arm"
                );
            }
            cycles += 1;
        }
        cycles
    }

    #[test]
    fn an_exit_brakes_the_moving_arm_to_rest_within_its_limits() {
        let mut c = core("");
        // At rest: nothing to brake; the bound is the limits' worst case
        // (joint 1: 2 rad/s at 5 rad/s² = 0.4 s = 100 cycles) plus the margin.
        assert!(c.at_rest());
        assert_eq!(c.cycles_to_rest(), 100 + EXIT_MARGIN_CYCLES);
        assert_eq!(brake_to_exit(&mut c), 0);
        // Moving at both velocity limits.
        for _ in 0..200 {
            c.begin_cycle(CellMode::Running);
            c.end_cycle(command(10.0, -5.0), CellMode::Running);
        }
        assert_eq!(c.gate().mode(), RobotMode::Running);
        assert!((c.arm().true_qd()[0] - 1.0).abs() < 1e-9);
        assert!((c.arm().true_qd()[1] + 2.0).abs() < 1e-9);
        let cycles = brake_to_exit(&mut c);
        assert!(c.at_rest(), "at rest after {cycles} cycles");
        // 2 rad/s at 5 rad/s²: 100 cycles, the commands ignored.
        assert_eq!(cycles, 100);
        assert_eq!(c.gate().mode(), RobotMode::Stopped);
        assert_eq!(c.gate().safe_stops(), 1);
    }

    #[test]
    fn an_arm_held_in_motion_ends_the_exit_brake_at_its_bound() {
        // A coworker pushes joint 0 at 3 rad/s for 10 s: the brake cannot
        // stop it, and the exit waits no longer than the bound.
        let mut c = core(
            "[[robot.perturbations]]\nkind = \"move\"\nt0 = 0.0\nt1 = 10.0\nvelocity = [3.0]\njoints = [0]\n",
        );
        for _ in 0..10 {
            c.begin_cycle(CellMode::Running);
            c.end_cycle(command(0.0, 0.0), CellMode::Running);
        }
        assert!(!c.at_rest());
        let bound = c.cycles_to_rest();
        // 3 rad/s (above the limit of 1) at 10 rad/s² = 75 cycles; joint 1's
        // limit needs 100.
        assert_eq!(bound, 100 + EXIT_MARGIN_CYCLES);
        assert_eq!(brake_to_exit(&mut c), bound);
        assert!(!c.at_rest());
    }
}
