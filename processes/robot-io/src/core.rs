//! One robot-io cycle as a pure function of its inputs: what the live
//! process and the in-process simulator both run.

use motion::plant::{ALL_JOINTS, Conditions, Knot, Perturbation};
use runtime::config::{CellConfig, PartConfig, PerturbationConfig, PerturbationKind, RobotSection};
use shared_types::{CellMode, JointCommand, JointState, Joints, MAX_JOINTS, SnapTruth};
use snapfit::physics::{PartRanges, StationConfig};

use crate::arm::{ArmParams, SimArm};
use crate::backend::{
    ClockSource, Command, Hardware, Lifecycle, LimitBreach, Read, RobotBackend, TransitionError,
};
use crate::gate::{Gate, Outcome, REST_EPS};
use crate::truth::FixedQueue;

/// Cycles a stopping robot-io brakes beyond what its limits need before it
/// exits anyway (see [`RobotCore::cycles_to_rest`]).
pub const EXIT_MARGIN_CYCLES: u64 = 10;

/// The arm (a backend in its lifecycle, [`crate::backend`]) and its gate,
/// stepped once per cycle; the simulated arm unless said otherwise.
#[derive(Debug, Clone)]
pub struct RobotCore<B = SimArm> {
    hw: Hardware<B>,
    gate: Gate,
    n: u32,
    dt: f64,
    seq: u64,
    measurement_margin: f64,
    /// The arm is the hand's (lead-through): commands are judged, not applied.
    lead: bool,
    /// The simulated part's events, with their states' `seq`, to publish.
    truth: FixedQueue<SnapTruth, 16>,
}

/// How far beyond a position limit a *measured* position may lie before
/// robot-io takes its own state as faulty (rad), besides
/// [`MEASUREMENT_SIGMAS`] standard deviations of the configured measurement
/// errors: the true position never passes a limit, its measurement may by
/// its noise.
pub const MEASUREMENT_MARGIN: f64 = 0.01;
/// Standard deviations of the measurement noise (white plus slow) allowed
/// beyond a limit.
pub const MEASUREMENT_SIGMAS: f64 = 10.0;

/// Why robot-io refused a command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Refusal {
    /// It is for another number of joints.
    JointCount {
        /// The command's.
        got: u32,
        /// The arm's.
        joints: u32,
    },
    /// A field is not finite.
    NotFinite,
    /// It would take a joint past its position limit.
    PassesLimit(LimitBreach),
}

impl std::fmt::Display for Refusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Refusal::JointCount { got, joints } => {
                write!(f, "it is for {got} joints, the arm has {joints}")
            }
            Refusal::NotFinite => write!(f, "a field is not finite"),
            Refusal::PassesLimit(b) => write!(f, "{b}"),
        }
    }
}

/// What is wrong with a joint state robot-io was about to publish.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StateFault {
    /// A field is not finite.
    NotFinite {
        /// The field (`q`, `qd`, `tau`, `sim_time`).
        field: &'static str,
        /// The joint (0 for `sim_time`).
        joint: usize,
        /// Its value.
        value: f64,
    },
    /// A position lies outside its joint's limits (the measured position by
    /// more than the measurement margin; the true one at all).
    OutOfLimits {
        /// `q` (measured) or `true q`.
        field: &'static str,
        /// The joint.
        joint: usize,
        /// Its value (rad).
        value: f64,
        /// The range it must lie in (rad).
        range: (f64, f64),
    },
}

impl std::fmt::Display for StateFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            StateFault::NotFinite {
                field,
                joint,
                value,
            } => write!(f, "{field}[{joint}] = {value} is not finite"),
            StateFault::OutOfLimits {
                field,
                joint,
                value,
                range,
            } => write!(
                f,
                "{field}[{joint}] = {value} rad is outside [{}, {}]",
                range.0, range.1
            ),
        }
    }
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

/// The parts of a (validated) `[robot.part]` for a cell of sample time `dt`.
pub fn station_config(p: &PartConfig, dt: f64) -> StationConfig {
    let r = PartConfig::range;
    StationConfig {
        top: nalgebra::Vector3::new(p.top[0], p.top[1], p.top[2]),
        radius: p.radius,
        clearance: p.clearance,
        ranges: PartRanges {
            height_jitter: r(&p.height_jitter),
            snap_force: r(&p.snap_force),
            stiffness: r(&p.stiffness),
            drop_share: r(&p.drop_share),
            drop_samples: r(&p.drop_samples),
            ring_hz: r(&p.ring_hz),
            ring_tau: r(&p.ring_tau_s),
            tilt: r(&p.tilt),
            touch_share: p.touch_share,
            bump_share: p.bump_share,
            bump_start: r(&p.bump_start_s),
            bump_samples: r(&p.bump_samples),
            bump_force: r(&p.bump_force),
        },
        dt,
    }
}

impl RobotCore<SimArm> {
    /// The simulated arm of a (validated) cell config, configured and active.
    pub fn from_config(cfg: &CellConfig) -> Result<Self, String> {
        let r = &cfg.robot;
        let n = r.joints;
        let c = &r.conditions;
        let (position_min, position_max) = r.position_limits();
        let params = ArmParams {
            n: n as usize,
            max_velocity: RobotSection::per_joint(&r.max_velocity, n),
            max_acceleration: RobotSection::per_joint(&r.max_acceleration, n),
            position_min,
            position_max,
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
            part: r.part.as_ref().map(|p| station_config(p, cfg.dt())),
        };
        let mut q0 = [0.0; MAX_JOINTS];
        for (q, v) in q0.iter_mut().zip(&r.initial_position) {
            *q = *v;
        }
        let mut arm = SimArm::new(params, q0).map_err(|e| format!("config key 'robot': {e}"))?;
        for p in &r.perturbations {
            arm.add_perturbation(perturbation(p, n));
        }
        let mut core = RobotCore::new(cfg, arm).map_err(|e| format!("robot backend sim: {e}"))?;
        core.activate()
            .map_err(|e| format!("robot backend sim: {e}"))?;
        Ok(core)
    }
}

impl<B: RobotBackend> RobotCore<B> {
    /// The robot of a (validated) cell config on `backend`, configured
    /// (lifecycle inactive: [`RobotCore::activate`] lets the path run).
    pub fn new(cfg: &CellConfig, backend: B) -> Result<Self, TransitionError> {
        let c = &cfg.robot.conditions;
        let measurement_margin =
            MEASUREMENT_MARGIN + MEASUREMENT_SIGMAS * (c.position_noise + c.slow_error);
        let mut hw = Hardware::new(backend);
        hw.configure()?;
        Ok(Self {
            hw,
            gate: Gate::new(cfg.cell.hold_cycles),
            n: cfg.robot.joints,
            dt: cfg.dt(),
            seq: 0,
            measurement_margin,
            lead: false,
            truth: FixedQueue::default(),
        })
    }

    /// The simulated part's next event to publish (oldest first), its
    /// `state_seq` the state that carries its sample (`stamp_ns` is the
    /// caller's). Only a simulated arm with a part has any.
    pub fn take_truth(&mut self) -> Option<SnapTruth> {
        self.truth.pop()
    }

    /// Events lost because nobody took them (the queue holds 16).
    pub fn truth_dropped(&self) -> u64 {
        self.truth.dropped()
    }

    /// The arm (its backend).
    pub fn arm(&self) -> &B {
        self.hw.backend()
    }

    /// The arm (its backend), mutable: for what a backend is told besides
    /// its cycle (its own settings, a test's script).
    pub fn arm_mut(&mut self) -> &mut B {
        self.hw.backend_mut()
    }

    /// The backend in its lifecycle.
    pub fn hardware(&self) -> &Hardware<B> {
        &self.hw
    }

    /// The backend's lifecycle state.
    pub fn lifecycle(&self) -> Lifecycle {
        self.hw.state()
    }

    /// inactive → active: the path may run (while the robot is ready).
    pub fn activate(&mut self) -> Result<(), TransitionError> {
        self.hw.activate()
    }

    /// active → inactive: the path stops (the gate brakes the arm).
    pub fn deactivate(&mut self) -> Result<(), TransitionError> {
        self.hw.deactivate()
    }

    /// Puts the backend's lifecycle into error: safe stop.
    pub fn fail(&mut self) {
        self.hw.fail();
    }

    /// error → inactive → active again (configure, activate); only with the
    /// arm at rest.
    pub fn recover(&mut self) -> Result<(), TransitionError> {
        if !self.at_rest() {
            return Err(TransitionError::NotFrom {
                transition: "recover (the arm still moves)",
                state: self.hw.state(),
            });
        }
        self.hw.configure()?;
        self.hw.activate()
    }

    /// Where the cycles come from.
    pub fn clock(&self) -> ClockSource {
        self.hw.backend().clock()
    }

    /// Reads the backend's next state until `deadline_ns` (see
    /// [`RobotBackend::read`]; the simulated arm returns at once).
    pub fn read(&mut self, deadline_ns: u64) -> Read {
        self.hw.read(deadline_ns)
    }

    /// Whether the path runs in cell mode `cell`: the cell runs, the
    /// backend is active and the robot ready (motors on, following).
    pub fn path_runs(&self, cell: CellMode) -> bool {
        cell == CellMode::Running && self.hw.path_runs()
    }

    /// The cell mode the gate goes by: a running cell whose robot cannot
    /// run the path (motors off, not following, lifecycle not active) is a
    /// safe stop for the gate; it follows commands again when it can.
    pub fn gate_cell(&self, cell: CellMode) -> CellMode {
        if cell == CellMode::Running && !self.hw.path_runs() {
            CellMode::SafeStop
        } else {
            cell
        }
    }

    /// The gate.
    pub fn gate(&self) -> &Gate {
        &self.gate
    }

    /// Whether the arm is at rest (every joint's true |q̇| below [`REST_EPS`]).
    pub fn at_rest(&self) -> bool {
        self.arm().at_rest(REST_EPS)
    }

    /// The most cycles the safe-stop brake needs to bring the arm to rest
    /// from now, plus [`EXIT_MARGIN_CYCLES`]: per joint its speed (or its
    /// velocity limit, if higher) over its acceleration limit. A robot-io
    /// asked to exit while the arm moves brakes (cell mode shutting down)
    /// until the arm rests or this many cycles have passed (a coworker
    /// pushing the arm can keep it from rest), then exits.
    pub fn cycles_to_rest(&self) -> u64 {
        let p = self.arm().limits();
        let qd = self.arm().true_qd();
        let seconds = (0..p.n)
            .map(|j| qd[j].abs().max(p.max_velocity[j]) / p.max_acceleration[j])
            .fold(0.0f64, f64::max);
        (seconds / self.dt).ceil() as u64 + EXIT_MARGIN_CYCLES
    }

    /// What a received command means for the gate, or why it is refused:
    /// one for another arm, with a non-finite field, or one that would take
    /// a joint past its position limit (or so fast towards it that the
    /// brake could no longer stop it there) is refused. The limit is
    /// checked on the acceleration the arm would really get (clamped to
    /// its limits) from its true state.
    pub fn classify(&self, cmd: &JointCommand) -> Result<Outcome, Refusal> {
        // In lead-through a command is not applied: only its shape counts.
        if self.lead && cmd.n_joints == self.n && cmd.is_valid() {
            return Ok(classify(cmd, self.n));
        }
        if cmd.n_joints != self.n {
            return Err(Refusal::JointCount {
                got: cmd.n_joints,
                joints: self.n,
            });
        }
        if !cmd.is_valid() {
            return Err(Refusal::NotFinite);
        }
        if cmd.safe_stop != 0 {
            return Ok(Outcome::SafeStopRequested);
        }
        let (arm, limits) = (self.arm(), self.arm().limits());
        let accel = limits.limit(arm.true_qd(), &cmd.qdd, self.dt);
        match limits.limit_breach(arm.true_q(), arm.true_qd(), &accel, self.dt) {
            Some(b) => Err(Refusal::PassesLimit(b)),
            None => Ok(Outcome::Command(cmd.qdd)),
        }
    }

    /// [`RobotCore::classify`] as the gate takes it: a refusal is
    /// [`Outcome::Rejected`].
    pub fn outcome(&self, cmd: &JointCommand) -> Outcome {
        self.classify(cmd).unwrap_or(Outcome::Rejected)
    }

    /// Checks a state before it is published: every field finite, each
    /// measured position within its limits widened by the measurement
    /// margin, and the arm's true position within its limits.
    pub fn check_state(&self, state: &JointState) -> Result<(), StateFault> {
        let n = self.n as usize;
        let p = self.arm().limits();
        if !state.sim_time.is_finite() {
            return Err(StateFault::NotFinite {
                field: "sim_time",
                joint: 0,
                value: state.sim_time,
            });
        }
        for (field, values) in [("q", &state.q), ("qd", &state.qd), ("tau", &state.tau)] {
            if let Some(j) = (0..n).find(|&j| !values[j].is_finite()) {
                return Err(StateFault::NotFinite {
                    field,
                    joint: j,
                    value: values[j],
                });
            }
        }
        let m = self.measurement_margin;
        for (field, values, margin) in [("q", &state.q, m), ("true q", self.arm().true_q(), 0.0)] {
            for j in 0..n {
                let range = (p.position_min[j] - margin, p.position_max[j] + margin);
                if !(range.0..=range.1).contains(&values[j]) {
                    return Err(StateFault::OutOfLimits {
                        field,
                        joint: j,
                        value: values[j],
                        range,
                    });
                }
            }
        }
        Ok(())
    }

    /// Adds a perturbation starting `after_s` from now (a command at run
    /// time); `false`: the backend has no simulated co-worker.
    pub fn perturb_from_now(&mut self, p: &PerturbationConfig) -> bool {
        let mut p = p.clone();
        let now = self.arm().time();
        p.t0 += now;
        p.t1 += now;
        for k in &mut p.knots {
            if let Some(t) = k.first_mut() {
                *t += now;
            }
        }
        let p = perturbation(&p, self.n);
        self.hw.backend_mut().perturb(p)
    }

    /// Puts the arm in the hand's control (lead-through) or gives it back.
    pub fn set_lead(&mut self, lead: bool) {
        self.lead = lead;
    }

    /// Whether the arm is in lead-through.
    pub fn lead(&self) -> bool {
        self.lead
    }

    /// Starts a cycle: the state to publish (its `stamp_ns` is the caller's),
    /// from the backend's last read (the simulated arm needs none). In
    /// lead-through the state's mode says so while the gate would follow
    /// commands.
    pub fn begin_cycle(&mut self, cell: CellMode) -> JointState {
        let cell = self.gate_cell(cell);
        self.seq += 1;
        let mut mode = self.gate.begin_cycle(cell);
        if self.lead
            && cell == CellMode::Running
            && matches!(
                mode,
                shared_types::RobotMode::Running | shared_types::RobotMode::Holding
            )
        {
            mode = shared_types::RobotMode::LeadThrough;
        }
        let arm = self.hw.backend();
        JointState {
            seq: self.seq,
            stamp_ns: 0,
            n_joints: self.n,
            mode: mode.code(),
            q: arm.q(),
            qd: arm.qd(),
            tau: *arm.tau(),
            sim_time: arm.time(),
        }
    }

    /// Ends a cycle with its outcome: decides the acceleration and writes
    /// it to the backend; returns it. An idle arm of a starting cell stands
    /// (the simulated one is not stepped: its time starts when the cell runs).
    pub fn end_cycle(&mut self, outcome: Outcome, cell: CellMode) -> Joints {
        let cell = self.gate_cell(cell);
        let accel = self.gate.decide(outcome, cell, self.hw.backend(), self.dt);
        let stand = cell == CellMode::Starting && self.gate.mode() == shared_types::RobotMode::Idle;
        self.write(accel, stand);
        accel
    }

    fn write(&mut self, qdd: Joints, stand: bool) {
        let cmd = Command {
            qdd,
            dt: self.dt,
            mode: self.gate.mode(),
            stand,
        };
        self.hw.write(&cmd);
        // The sample just written is published with the next state.
        while let Some(e) = self.hw.backend_mut().take_truth() {
            self.truth.push(SnapTruth {
                part: e.part,
                event: e.event,
                state_seq: self.seq + 1 + u64::from(e.ahead),
                sim_time: e.sim_time,
                force: e.force,
                snap_force: e.snap_force,
                stamp_ns: 0,
            });
        }
    }
}

/// One lead-through step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LedStep {
    /// The acceleration applied.
    pub accel: Joints,
    /// The hand asked for more than the arm's limits.
    pub limited: bool,
    /// The arm followed the hand; `false`: the cell or the gate went into
    /// safe stop (or the cell is not running), the arm was braked instead,
    /// and lead-through is over.
    pub led: bool,
}

impl<B: RobotBackend> RobotCore<B> {
    /// Ends a lead-through cycle: the gate judges the cycle's outcome as
    /// always (a missing or refused command still counts), but while it
    /// would follow commands, the arm follows the hand to `target`
    /// instead of the controller's command.
    pub fn end_cycle_led(&mut self, outcome: Outcome, cell: CellMode, target: &Joints) -> LedStep {
        let cell = self.gate_cell(cell);
        let accel = self.gate.decide(outcome, cell, self.hw.backend(), self.dt);
        let following = cell == CellMode::Running
            && matches!(
                self.gate.mode(),
                shared_types::RobotMode::Running | shared_types::RobotMode::Holding
            );
        if following {
            let arm = self.hw.backend();
            let (a, limited) = arm
                .limits()
                .follow(arm.true_q(), arm.true_qd(), target, self.dt);
            self.write(a, false);
            LedStep {
                accel: a,
                limited,
                led: true,
            }
        } else {
            self.write(accel, false);
            LedStep {
                accel,
                limited: false,
                led: false,
            }
        }
    }
}

/// What a received command means for the gate, by its shape alone (joint
/// count, finite fields); [`RobotCore::classify`] checks the position
/// limits too.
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

    fn joint_command(seq: u64, a0: f64, a1: f64) -> JointCommand {
        let mut c = JointCommand {
            state_seq: seq,
            n_joints: 2,
            safe_stop: 0,
            qdd: [0.0; MAX_JOINTS],
            faults: 0,
            trace: Default::default(),
        };
        c.qdd[0] = a0;
        c.qdd[1] = a1;
        c
    }

    #[test]
    fn a_command_that_would_pass_a_position_limit_is_refused_like_a_non_finite_one() {
        // Joint 0 starts 0.1 rad below its limit of 0.5.
        let mut c = core(
            "initial_position = [0.4, 0.0]\nposition_min = [-0.5, -1.0]\nposition_max = [0.5, 1.0]\n",
        );
        let s = c.begin_cycle(CellMode::Running);
        // Shape first: a wrong joint count or a non-finite field.
        let mut wrong = joint_command(s.seq, 0.0, 0.0);
        wrong.n_joints = 3;
        assert_eq!(
            c.classify(&wrong),
            Err(Refusal::JointCount { got: 3, joints: 2 })
        );
        assert_eq!(
            c.classify(&joint_command(s.seq, f64::NAN, 0.0)),
            Err(Refusal::NotFinite)
        );
        // Full acceleration towards the limit is followed while the arm can
        // still stop before it: 0.1 rad at 10 rad/s² allows 1 rad/s.
        let mut followed = 0;
        let refusal = loop {
            match c.classify(&joint_command(0, 10.0, 0.0)) {
                Ok(o) => {
                    assert_eq!(o, command(10.0, 0.0));
                    c.end_cycle(o, CellMode::Running);
                    c.begin_cycle(CellMode::Running);
                    followed += 1;
                    assert!(followed < 100, "never refused");
                }
                Err(r) => break r,
            }
        };
        let Refusal::PassesLimit(b) = refusal else {
            panic!("{refusal:?}")
        };
        assert_eq!((b.joint, b.limit), (0, 0.5));
        assert!(
            refusal
                .to_string()
                .contains("past or unable to stop before its limit 0.5 rad")
        );
        // The arm moves at most at the stoppable speed (1 rad/s here, about 25 cycles in).
        assert!((20..30).contains(&followed), "{followed} commands followed");
        // Refused: a safe stop that brakes inside the limit.
        assert_eq!(c.outcome(&joint_command(0, 10.0, 0.0)), Outcome::Rejected);
        c.end_cycle(Outcome::Rejected, CellMode::Running);
        assert_eq!(c.gate().mode(), RobotMode::SafeStopping);
        assert_eq!(c.gate().safe_stops(), 1);
        for _ in 0..100 {
            let s = c.begin_cycle(CellMode::Running);
            assert!(c.check_state(&s).is_ok());
            assert!(c.arm().true_q()[0] <= 0.5);
            c.end_cycle(Outcome::Missing, CellMode::Running);
        }
        assert!(c.at_rest());
        assert!(c.arm().true_q()[0] < 0.5);
        // Away from the limit is fine; towards it, from rest so close, is not.
        assert!(c.classify(&joint_command(0, -10.0, 0.0)).is_ok());
        assert!(c.classify(&joint_command(0, 0.0, 5.0)).is_ok());
    }

    #[test]
    fn a_push_past_a_limit_stops_the_joint_at_it_within_the_acceleration_limit() {
        // A co-worker pushes joint 1 at 1e30 rad/s (or 1.5) towards -1.0 for 2 s.
        for push in ["1e30", "-1.5"] {
            let mut c = core(&format!(
                "position_min = [-1.0, -1.0]\nposition_max = [1.0, 1.0]\n[[robot.perturbations]]\nkind = \"move\"\nt0 = 0.5\nt1 = 2.5\nvelocity = [{}]\njoints = [1]\n",
                if push == "1e30" { "-1e30" } else { push }
            ));
            let mut last_qd = 0.0f64;
            let mut pushed = 0;
            for k in 0..1000 {
                let s = c.begin_cycle(CellMode::Running);
                c.check_state(&s)
                    .unwrap_or_else(|e| panic!("{push}, cycle {k}: {e}"));
                assert!(s.q[1] >= -1.0 && s.q[1] <= 1.0, "{push}: q = {}", s.q[1]);
                let qd = c.arm().true_qd()[1];
                if s.q[1] <= -1.0 + 1e-12 {
                    pushed += 1;
                }
                // Once at speed, the arm slows within its limit (5 rad/s²)
                // for the stop (the push itself sets the speed at its start).
                if qd.abs() < last_qd.abs() {
                    assert!(
                        (qd - last_qd).abs() / 0.004 <= 5.0 * (1.0 + 1e-9),
                        "{push}, cycle {k}"
                    );
                }
                last_qd = qd;
                let o = c.outcome(&joint_command(s.seq, 0.0, 0.0));
                c.end_cycle(o, CellMode::Running);
            }
            assert!(
                pushed > 100,
                "{push}: held at the limit for {pushed} cycles"
            );
            assert_eq!(
                c.gate().safe_stops(),
                0,
                "{push}: holding still is never refused"
            );
        }
    }

    #[test]
    fn a_state_with_a_bad_field_is_not_for_publishing() {
        let mut c = core("position_min = [-1.0, -1.0]\nposition_max = [1.0, 1.0]\n");
        let good = c.begin_cycle(CellMode::Running);
        assert_eq!(c.check_state(&good), Ok(()));
        let mut s = good;
        s.qd[1] = f64::INFINITY;
        assert_eq!(
            c.check_state(&s).unwrap_err().to_string(),
            "qd[1] = inf is not finite"
        );
        let mut s = good;
        s.tau[0] = f64::NAN;
        assert!(
            c.check_state(&s)
                .unwrap_err()
                .to_string()
                .starts_with("tau[0] = NaN")
        );
        let mut s = good;
        s.sim_time = f64::NAN;
        assert!(c.check_state(&s).is_err());
        // A measured position may lie beyond a limit by its noise, not more.
        let mut s = good;
        s.q[0] = 1.009;
        assert_eq!(c.check_state(&s), Ok(()));
        s.q[0] = -1.02;
        assert_eq!(
            c.check_state(&s).unwrap_err().to_string(),
            "q[0] = -1.02 rad is outside [-1.01, 1.01]"
        );
        // Noisy measurements of an arm resting at its limit are fine.
        let mut c = core(
            "initial_position = [1.0, -1.0]\nposition_min = [-1.0, -1.0]\nposition_max = [1.0, 1.0]\n[robot.conditions]\nposition_noise = 0.01\nslow_error = 0.01\n",
        );
        for _ in 0..2000 {
            let s = c.begin_cycle(CellMode::Running);
            assert_eq!(c.check_state(&s), Ok(()));
            c.end_cycle(Outcome::Missing, CellMode::Running);
        }
    }
}
