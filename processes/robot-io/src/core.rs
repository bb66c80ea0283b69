//! One robot-io cycle as a pure function of its inputs: what the live
//! process and the in-process simulator both run.

use motion::plant::{ALL_JOINTS, Conditions, Knot, Perturbation};
use runtime::config::{CellConfig, PerturbationConfig, PerturbationKind, RobotSection};
use shared_types::{CellMode, JointCommand, JointState, Joints, MAX_JOINTS};

use crate::arm::{ArmParams, SimArm};
use crate::gate::{Gate, Outcome};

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
