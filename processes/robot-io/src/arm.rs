//! The built-in simulated arm: per joint a double integrator following the
//! commanded acceleration ([`motion::plant::Plant`], with Paper II's
//! measurement delay and noise and human-like perturbations as options),
//! within velocity and acceleration limits, with a simple joint-torque model
//! or, with a snap-fit part under the tool ([`ArmParams::part`]), the press
//! physics of the synthetic training data ([`snapfit::physics`]: gravity,
//! friction with stick-slip, Jᵀ·F of the part's contact force, noise).
//!
//! What the cell sees ([`SimArm::q`], [`SimArm::qd`]) is the plant's
//! measurement; limits and the safe-stop brake act on the true state, as a
//! robot's own joint controllers do.
//!
//! Joint position limits: the arm itself never passes one. Whatever moves
//! it (a command, a co-worker's push), a joint's velocity towards a limit
//! is capped so that braking at its acceleration limit stops it at the
//! limit ([`motion::plant::stoppable_velocity`]). A command that would need
//! that cap ([`SimArm::limit_breach`]) is the caller's to refuse.

use motion::plant::{Conditions, Perturbation, Plant, PlantError, PositionLimits};
use motion::rng::Rng;
use shared_types::{Joints, MAX_JOINTS, SnapTruth};
use snapfit::kinematics::Arm;
use snapfit::physics::{FrictionParams, PartEvent, Sensor, Station, StationConfig};

use crate::backend::{
    BackendMode, ClockSource, Command, JointLimits, Read, RobotBackend, TruthEvent,
};
use crate::truth::FixedQueue;

/// Limits and model parameters of the simulated arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmParams {
    /// Number of joints.
    pub n: usize,
    /// Velocity limit per joint.
    pub max_velocity: Joints,
    /// Acceleration limit per joint.
    pub max_acceleration: Joints,
    /// Lowest position per joint (rad).
    pub position_min: Joints,
    /// Highest position per joint (rad).
    pub position_max: Joints,
    /// Link inertia per joint (torque model).
    pub inertia: Joints,
    /// Viscous friction per joint (torque model).
    pub viscous_friction: Joints,
    /// Torque sensor noise (σ, Nm).
    pub torque_noise: f64,
    /// Seed of every random number of the arm.
    pub seed: u64,
    /// Measurement conditions.
    pub conditions: Conditions,
    /// Snap-fit parts under the tool (6 or 7 joints): the torques then
    /// come from the press physics, `inertia` adds M·q̈, `viscous_friction`
    /// is not used (the physics draws its friction from `seed`), and
    /// `torque_noise` is the sensor's σ.
    pub part: Option<StationConfig>,
}

/// Salt of the press physics' friction draws (from the arm's seed).
const FRICTION_SALT: u64 = 0x6672_6963_7469_6f6e;
/// Salt of the parts' draws.
const PART_SALT: u64 = 0x7061_7274_7321;

/// The press physics of an arm with parts under its tool.
#[derive(Debug, Clone)]
struct Press {
    kin: Arm,
    station: Station,
    sensor: Sensor,
    truth: FixedQueue<TruthEvent, 8>,
}

pub use crate::backend::LimitBreach;

/// Why a simulated arm cannot be built.
#[derive(Debug, Clone, PartialEq)]
pub enum ArmError {
    /// The plant's configuration.
    Plant(PlantError),
    /// A snap-fit part under an arm of this many joints (the part is
    /// placed for the 6- or 7-joint iiwa-like kinematics).
    PartJoints(usize),
}

impl std::fmt::Display for ArmError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ArmError::Plant(e) => write!(f, "{e}"),
            ArmError::PartJoints(n) => {
                write!(f, "a snap-fit part needs an arm of 6 or 7 joints, not {n}")
            }
        }
    }
}

impl std::error::Error for ArmError {}

impl From<PlantError> for ArmError {
    fn from(e: PlantError) -> Self {
        ArmError::Plant(e)
    }
}

/// The simulated arm's state.
#[derive(Debug, Clone)]
pub struct SimArm {
    params: ArmParams,
    limits: JointLimits,
    plant: Plant,
    tau: Joints,
    rng: Rng,
    press: Option<Box<Press>>,
}

impl SimArm {
    /// An arm at rest at `q0`.
    pub fn new(params: ArmParams, q0: Joints) -> Result<Self, ArmError> {
        let mut plant = Plant::new(params.n, params.conditions, params.seed)?;
        plant.set_position_limits(PositionLimits {
            min: params.position_min,
            max: params.position_max,
            brake: params.max_acceleration,
        });
        plant.reset(&q0);
        // The torque noise has its own stream, so that it never shifts the
        // plant's noise (the numbers the paper's scenario depends on).
        let rng = Rng::new(params.seed ^ 0x746f_7271_7565);
        let limits = JointLimits {
            n: params.n,
            max_velocity: params.max_velocity,
            max_acceleration: params.max_acceleration,
            position_min: params.position_min,
            position_max: params.position_max,
        };
        let press = match &params.part {
            Some(station) => {
                if !(params.n == 6 || params.n == 7) {
                    return Err(ArmError::PartJoints(params.n));
                }
                let friction = FrictionParams::random(&mut Rng::new(params.seed ^ FRICTION_SALT));
                Some(Box::new(Press {
                    kin: Arm::iiwa_like(params.n),
                    station: Station::new(station.clone(), params.seed ^ PART_SALT),
                    sensor: Sensor::new(params.n, friction, params.torque_noise, [0.0; MAX_JOINTS]),
                    truth: FixedQueue::default(),
                }))
            }
            None => None,
        };
        // With the press physics the arm holds itself against gravity from
        // the first state on (the simple model starts at rest at zero).
        let tau = match &press {
            Some(p) => p.kin.gravity_torque(&q0),
            None => [0.0; MAX_JOINTS],
        };
        Ok(Self {
            params,
            limits,
            plant,
            tau,
            rng,
            press,
        })
    }

    /// The parts under the tool, if the arm has them.
    pub fn station(&self) -> Option<&Station> {
        self.press.as_ref().map(|p| &p.station)
    }

    /// The tool point of the arm's true position (m, base frame), if it
    /// has parts under its tool (the iiwa-like kinematics).
    pub fn tool_position(&self) -> Option<nalgebra::Vector3<f64>> {
        self.press
            .as_ref()
            .map(|p| p.kin.tool_position(self.true_q()))
    }

    /// Adds a perturbation (times in seconds of arm time, see [`SimArm::time`]).
    pub fn add_perturbation(&mut self, p: Perturbation) {
        self.plant.add_perturbation(p);
    }

    /// The parameters.
    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// Measured joint positions (delayed and noisy per the conditions).
    pub fn q(&self) -> Joints {
        self.plant.measured().y
    }

    /// Measured joint velocities.
    pub fn qd(&self) -> Joints {
        self.plant.measured().yd
    }

    /// True joint positions.
    pub fn true_q(&self) -> &Joints {
        &self.plant.true_state().y
    }

    /// True joint velocities.
    pub fn true_qd(&self) -> &Joints {
        &self.plant.true_state().yd
    }

    /// Arm time: seconds of steps taken.
    pub fn time(&self) -> f64 {
        self.plant.true_state().t
    }

    /// Joint torques of the last step.
    pub fn tau(&self) -> &Joints {
        &self.tau
    }

    /// Whether every joint is at rest (true |q̇| below `eps`).
    pub fn at_rest(&self, eps: f64) -> bool {
        self.limits.at_rest(self.true_qd(), eps)
    }

    /// Clamps `accel` to the acceleration limit and to what keeps the
    /// velocity within its limit after a step of `dt`.
    pub fn limit(&self, accel: &Joints, dt: f64) -> Joints {
        self.limits.limit(self.true_qd(), accel, dt)
    }

    /// Whether the (already limited) acceleration `accel` for a step of
    /// `dt` drives a joint towards a position limit it would then pass, or
    /// approach so fast that braking within the acceleration limit could no
    /// longer stop it there: the first such joint. (The arm would cap that
    /// joint's velocity; a command is to be refused before that.) Only an
    /// acceleration towards the limit counts: a joint that something else
    /// (a co-worker's push) drives towards it is the arm's to stop, and a
    /// command that holds or slows it is not refused for that.
    pub fn limit_breach(&self, accel: &Joints, dt: f64) -> Option<LimitBreach> {
        self.limits
            .limit_breach(self.true_q(), self.true_qd(), accel, dt)
    }

    /// Lead-through: the acceleration that takes the arm to `target` at the
    /// end of a step of `dt` (the hand's position), within the arm's
    /// acceleration and velocity limits, and whether the hand asked for more
    /// than they allow or than the position limits do (a target outside
    /// them, or approaching one faster than the arm could stop): the arm
    /// then goes as far as its limits let it (the plant stops it at a
    /// position limit), and the caller counts the cycle.
    pub fn follow(&self, target: &Joints, dt: f64) -> (Joints, bool) {
        self.limits
            .follow(self.true_q(), self.true_qd(), target, dt)
    }

    /// The acceleration that brings the arm to rest fastest within the
    /// acceleration limit (zero at rest): the safe-stop brake.
    pub fn brake(&self, dt: f64) -> Joints {
        self.limits.brake(self.true_qd(), dt)
    }

    /// Advances one step of `dt` with the (already limited) acceleration
    /// `accel`, and updates the torques.
    pub fn step(&mut self, accel: &Joints, dt: f64) {
        self.plant.step(accel, dt);
        let p = &self.params;
        let qd = self.plant.true_state().yd;
        if let Some(press) = self.press.as_mut() {
            // The press physics on the true state: a stiff position-
            // controlled arm, whose motion the contact does not change.
            let q = self.plant.true_state().y;
            let t = self.plant.true_state().t;
            let tool = press.kin.tool_position(&q);
            let s = press.station.step(&tool);
            let tau = press
                .sensor
                .measure(&press.kin, &q, &qd, &s.force, dt, &mut self.rng);
            for j in 0..p.n {
                self.tau[j] = tau[j] + p.inertia[j] * accel[j];
            }
            if let Some(e) = s.event {
                let (event, ahead) = match e.event {
                    PartEvent::Contact => (SnapTruth::CONTACT, 0),
                    PartEvent::Snap { peak_in } => (SnapTruth::SNAP, peak_in),
                    PartEvent::Released => (SnapTruth::RELEASED, 0),
                };
                press.truth.push(TruthEvent {
                    part: e.part,
                    event,
                    ahead: ahead as u32,
                    sim_time: t + ahead as f64 * dt,
                    force: e.force,
                    snap_force: e.snap_force,
                });
            }
            return;
        }
        for j in 0..p.n {
            let noise = if p.torque_noise > 0.0 {
                p.torque_noise * self.rng.normal()
            } else {
                0.0
            };
            self.tau[j] = p.inertia[j] * accel[j] + p.viscous_friction[j] * qd[j] + noise;
        }
    }
}

/// The simulated arm as a backend: it ticks on robot-io's timer, its read
/// never waits (the state is the plant's measurement, current whenever
/// asked), its write steps the plant by the gate's acceleration, and it is
/// always ready.
impl RobotBackend for SimArm {
    fn name(&self) -> &'static str {
        "sim"
    }

    fn clock(&self) -> ClockSource {
        ClockSource::Timer
    }

    fn read(&mut self, _deadline_ns: u64) -> Read {
        Read::State { rx_ns: 0 }
    }

    fn write(&mut self, cmd: &Command) {
        if !cmd.stand {
            self.step(&cmd.qdd, cmd.dt);
        }
    }

    fn mode(&self) -> BackendMode {
        BackendMode::Ready
    }

    fn limits(&self) -> &JointLimits {
        &self.limits
    }

    fn q(&self) -> Joints {
        SimArm::q(self)
    }

    fn qd(&self) -> Joints {
        SimArm::qd(self)
    }

    fn tau(&self) -> &Joints {
        SimArm::tau(self)
    }

    fn time(&self) -> f64 {
        SimArm::time(self)
    }

    fn true_q(&self) -> &Joints {
        SimArm::true_q(self)
    }

    fn true_qd(&self) -> &Joints {
        SimArm::true_qd(self)
    }

    fn at_rest(&self, eps: f64) -> bool {
        SimArm::at_rest(self, eps)
    }

    fn perturb(&mut self, p: Perturbation) -> bool {
        self.add_perturbation(p);
        true
    }

    fn take_truth(&mut self) -> Option<TruthEvent> {
        self.press.as_mut().and_then(|p| p.truth.pop())
    }
}

/// Ideal, noise-free arm parameters with the same limits on every joint (tests).
#[cfg(test)]
pub(crate) fn uniform_params(n: usize, vmax: f64, amax: f64, inertia: f64, seed: u64) -> ArmParams {
    ArmParams {
        n,
        max_velocity: [vmax; MAX_JOINTS],
        max_acceleration: [amax; MAX_JOINTS],
        position_min: [-100.0; MAX_JOINTS],
        position_max: [100.0; MAX_JOINTS],
        inertia: [inertia; MAX_JOINTS],
        viscous_friction: [0.0; MAX_JOINTS],
        torque_noise: 0.0,
        seed,
        conditions: Conditions::ideal(),
        part: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> ArmParams {
        uniform_params(2, 1.0, 10.0, 0.5, 1)
    }

    #[test]
    fn follows_acceleration_within_limits() {
        let mut arm = SimArm::new(params(), [0.0; MAX_JOINTS]).unwrap();
        let dt = 0.004;
        let mut cmd = [0.0; MAX_JOINTS];
        cmd[0] = 100.0; // above the limit
        cmd[1] = -2.0;
        for _ in 0..500 {
            let a = arm.limit(&cmd, dt);
            assert!(a[0] <= 10.0 && a[1] >= -10.0);
            arm.step(&a, dt);
            assert!(arm.qd()[0] <= 1.0 + 1e-9);
        }
        assert!(
            (arm.qd()[0] - 1.0).abs() < 1e-9,
            "saturates at the velocity limit"
        );
        assert!((arm.qd()[1] + 1.0).abs() < 1e-9);
        assert_eq!(arm.tau()[0], 0.0, "no acceleration at the velocity limit");
        assert!((arm.time() - 2.0).abs() < 1e-9);
    }

    #[test]
    fn a_hand_within_the_limits_is_followed_exactly_and_one_beyond_them_is_held_at_them() {
        let mut p = params();
        p.position_max = [0.5; MAX_JOINTS];
        let mut arm = SimArm::new(p, [0.0; MAX_JOINTS]).unwrap();
        let dt = 0.004;
        // A slow hand (0.2 rad/s, smooth): followed to the last bit.
        for k in 1..=250 {
            let s = k as f64 / 250.0;
            let mut t = [0.0; MAX_JOINTS];
            t[0] = 0.2 * s * s * (3.0 - 2.0 * s);
            t[1] = -0.1 * s * s * (3.0 - 2.0 * s);
            let (a, limited) = arm.follow(&t, dt);
            assert!(!limited, "step {k}");
            arm.step(&a, dt);
            assert!((arm.true_q()[0] - t[0]).abs() < 1e-12, "step {k}");
            assert!((arm.true_q()[1] - t[1]).abs() < 1e-12, "step {k}");
        }
        // A hand that jumps 1 rad: the arm goes within its limits, counted.
        let mut t = *arm.true_q();
        t[0] += 1.0;
        let before = *arm.true_qd();
        let (a, limited) = arm.follow(&t, dt);
        assert!(limited);
        assert!(a[0].abs() <= 10.0 + 1e-12);
        arm.step(&a, dt);
        assert!((arm.true_qd()[0] - before[0]).abs() <= 10.0 * dt + 1e-12);
        // Held there, it stops at the position limit (0.5) and never passes it.
        for _ in 0..500 {
            let (a, _) = arm.follow(&t, dt);
            arm.step(&a, dt);
            assert!(arm.true_q()[0] <= 0.5);
        }
        assert!((arm.true_q()[0] - 0.5).abs() < 1e-9, "{}", arm.true_q()[0]);
    }

    #[test]
    fn brake_stops_within_the_acceleration_limit() {
        let mut arm = SimArm::new(params(), [0.0; MAX_JOINTS]).unwrap();
        let dt = 0.004;
        let mut up = [0.0; MAX_JOINTS];
        up[0] = 10.0;
        for _ in 0..25 {
            let a = arm.limit(&up, dt);
            arm.step(&a, dt);
        }
        assert!((arm.true_qd()[0] - 1.0).abs() < 1e-9);
        let mut cycles = 0;
        while !arm.at_rest(1e-9) {
            let b = arm.brake(dt);
            assert!(b[0].abs() <= 10.0 + 1e-12);
            arm.step(&b, dt);
            cycles += 1;
            assert!(cycles < 100);
        }
        // v0 / amax = 0.1 s = 25 cycles
        assert_eq!(cycles, 25);
    }

    #[test]
    fn the_arm_stops_at_its_limit_and_names_a_command_that_would_pass_it() {
        let mut p = params();
        p.position_max = [0.3; MAX_JOINTS];
        p.position_min = [-0.3; MAX_JOINTS];
        let mut arm = SimArm::new(p, [0.0; MAX_JOINTS]).unwrap();
        let dt = 0.004;
        // Commanded at full acceleration towards +0.3: followed while the
        // arm could still stop before the limit, then named.
        let mut up = [0.0; MAX_JOINTS];
        up[0] = 10.0;
        let mut steps = 0;
        let breach = loop {
            let a = arm.limit(&up, dt);
            if let Some(b) = arm.limit_breach(&a, dt) {
                break b;
            }
            arm.step(&a, dt);
            steps += 1;
            assert!(steps < 500);
        };
        assert_eq!((breach.joint, breach.limit), (0, 0.3));
        assert!(
            breach.to_string().contains("joint 0 would reach"),
            "{breach}"
        );
        // Braking from there stops inside the limit, within the acceleration limit.
        assert!(arm.true_q()[0] < 0.3);
        while !arm.at_rest(1e-9) {
            let b = arm.brake(dt);
            assert!(b[0].abs() <= 10.0 + 1e-12);
            arm.step(&b, dt);
            assert!(arm.true_q()[0] <= 0.3, "{}", arm.true_q()[0]);
        }
        // Moving away from a limit is never a breach; a pushed arm stops at it.
        let mut down = [0.0; MAX_JOINTS];
        down[0] = -10.0;
        assert_eq!(arm.limit_breach(&arm.limit(&down, dt), dt), None);
        arm.add_perturbation(Perturbation::Move {
            t0: 0.0,
            t1: 10.0,
            velocity: [1e30; MAX_JOINTS],
            joints: 0b11,
        });
        for _ in 0..200 {
            arm.step(&[0.0; MAX_JOINTS], dt);
            assert!(arm.true_q()[..2].iter().all(|q| q.abs() <= 0.3));
        }
        assert_eq!(arm.true_q()[..2], [0.3, 0.3]);
    }

    #[test]
    fn a_held_arm_stops_and_measurements_are_delayed() {
        let mut p = params();
        p.conditions.delay_samples = 3;
        let mut arm = SimArm::new(p, [0.0; MAX_JOINTS]).unwrap();
        arm.add_perturbation(Perturbation::Stop {
            t0: 0.0,
            t1: 1.0,
            joints: 0b01,
        });
        let mut cmd = [0.0; MAX_JOINTS];
        cmd[0] = 1.0;
        cmd[1] = 1.0;
        for _ in 0..10 {
            arm.step(&cmd, 0.004);
        }
        assert_eq!(arm.true_qd()[0], 0.0, "joint 0 is held");
        assert!((arm.true_qd()[1] - 0.04).abs() < 1e-12);
        assert!(
            (arm.qd()[1] - 0.028).abs() < 1e-9,
            "the measurement is 3 samples old"
        );
    }
}
