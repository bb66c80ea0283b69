//! The robot backend seam: what robot-io needs from an arm, shaped like
//! ros2_control's hardware interface (notes §36).
//!
//! A backend ([`RobotBackend`]) is an arm behind robot-io: the built-in
//! simulated arm ([`crate::arm::SimArm`]) or a real robot's driver (the EGM
//! backend, to come). robot-io drives it through a **lifecycle**
//! ([`Hardware`]: unconfigured → configure → inactive → activate → active
//! → deactivate → inactive; any state → error) and, every cycle, **read**
//! (the arm's state) and **write** (this cycle's command). The gate, the
//! safe stop, the limits and the cycle statistics are written once, against
//! this interface ([`crate::core::RobotCore`], [`crate::gate::Gate`],
//! [`crate::pace::Pace`]).
//!
//! The **clock source** is part of the seam ([`ClockSource`]): the
//! simulated arm ticks on robot-io's timer (an absolute-deadline sleep; its
//! read never waits); a real robot's messages are the clock, and its
//! [`RobotBackend::read`] waits for the next one until a deadline: a read
//! that times out is a cycle without a state (a miss while the path runs).

use shared_types::{Joints, MAX_JOINTS, Percentiles, RobotMode};

/// Where a backend's cycles come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockSource {
    /// robot-io's own timer: an absolute-deadline sleep each period; the
    /// backend's read returns at once (the simulated arm).
    Timer,
    /// The robot's messages: [`RobotBackend::read`] waits for the next state
    /// (EGM: one `EgmRobot` every ~4 ms); robot-io's cycle, deadlines,
    /// misses and overruns are judged against their arrival.
    Robot,
}

/// What a read gave.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Read {
    /// A new state (the backend's accessors show it), received at `rx_ns`
    /// (monotonic; 0 from a timer backend, whose state is made on demand).
    State {
        /// When it arrived (monotonic ns), 0 for a timer backend.
        rx_ns: u64,
    },
    /// No new state by the deadline.
    Timeout,
    /// The wait was cut short (a signal) before the deadline; nothing read.
    Interrupted,
}

/// The robot's own mode, as the backend sees it. The path runs only while
/// it is [`BackendMode::Ready`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackendMode {
    /// Motors on, the robot follows robot-io's commands.
    Ready,
    /// The robot's motors are off (its own brakes hold it).
    MotorsOff,
    /// Motors on, but the robot does not follow external commands (EGM not
    /// running, its program stopped).
    NotFollowing,
    /// The backend lost the robot (silence longer than its timeout, a
    /// broken link): the lifecycle goes to error, the cell to safe stop.
    Fault,
}

impl BackendMode {
    /// Its name in logs and status lines.
    pub fn as_str(self) -> &'static str {
        match self {
            BackendMode::Ready => "ready",
            BackendMode::MotorsOff => "motors-off",
            BackendMode::NotFollowing => "not-following",
            BackendMode::Fault => "fault",
        }
    }
}

impl BackendMode {
    /// Its code in [`shared_types::RobotLink::backend_mode`].
    pub fn code(self) -> u32 {
        match self {
            BackendMode::Ready => 0,
            BackendMode::MotorsOff => 1,
            BackendMode::NotFollowing => 2,
            BackendMode::Fault => 3,
        }
    }

    /// The mode of a code (`None` for an unknown one).
    pub fn from_code(code: u32) -> Option<Self> {
        [
            BackendMode::Ready,
            BackendMode::MotorsOff,
            BackendMode::NotFollowing,
            BackendMode::Fault,
        ]
        .into_iter()
        .find(|m| m.code() == code)
    }

    /// Whether the robot follows commands.
    pub fn is_ready(self) -> bool {
        self == BackendMode::Ready
    }
}

impl std::fmt::Display for BackendMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// What a backend counts about its link, for robot-io's status (all zero
/// for the simulated arm).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BackendCounters {
    /// States received and taken.
    pub received: u64,
    /// States the robot sent that never came (sequence gaps).
    pub lost: u64,
    /// States that came after a newer one (reordered or late): never
    /// applied (`egm::link::LinkCounters::reordered`).
    pub reordered: u64,
    /// States that came twice: dropped.
    pub duplicated: u64,
    /// Datagrams that did not parse: dropped.
    pub malformed: u64,
    /// Datagrams from an unexpected sender: dropped.
    pub foreign: u64,
    /// Taken states that a newer one read in the same cycle superseded.
    pub superseded: u64,
    /// Silences longer than the backend's timeout (each a fault).
    pub silences: u64,
    /// The longest silence when it was declared a fault (ns since the
    /// last state taken).
    pub silence_detected_after_max_ns: u64,
    /// Answers (commands) sent to the robot.
    pub answers: u64,
    /// Answers the link did not take (counted, never waited on).
    pub answer_errors: u64,
}

impl BackendCounters {
    /// Whether anything went wrong on the link.
    pub fn any_fault(&self) -> bool {
        self.lost + self.reordered + self.duplicated + self.malformed + self.foreign > 0
    }
}

/// This cycle's command to the arm: the acceleration the gate decided
/// (already within the limits), and the robot mode it decided with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    /// Joint accelerations (rad/s²), within the arm's limits.
    pub qdd: Joints,
    /// The step they are for (s): the cycle's period.
    pub dt: f64,
    /// The gate's mode after this cycle (a real robot's backend may answer
    /// a safe stop's rest with a hold of its position).
    pub mode: RobotMode,
    /// The arm stands (an idle arm of a starting cell): not stepped, its
    /// time does not run; a real robot is answered with a hold.
    pub stand: bool,
}

/// A simulated part's event (`shared_types::SnapTruth` without the
/// state's `seq`, which robot-io adds: the backend knows samples, not
/// states).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TruthEvent {
    /// Which part (0 = the first).
    pub part: u32,
    /// `SnapTruth::CONTACT`, `SNAP` or `RELEASED`.
    pub event: u32,
    /// Samples from the write that brought it to the event's sample (a
    /// snap's peak lies a few samples ahead; 0 otherwise).
    pub ahead: u32,
    /// Arm time of the event's sample (s).
    pub sim_time: f64,
    /// Contact force then (N).
    pub force: f64,
    /// The part's snap threshold (N; infinite for a touch).
    pub snap_force: f64,
}

/// A backend's error (a failed lifecycle transition).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BackendError(pub String);

impl std::fmt::Display for BackendError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for BackendError {}

/// A command that would take a joint past its position limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitBreach {
    /// The joint.
    pub joint: usize,
    /// Its position after the command's step (rad).
    pub position: f64,
    /// Its velocity after the step (rad/s).
    pub velocity: f64,
    /// The limit it would pass or could no longer stop before (rad).
    pub limit: f64,
}

impl std::fmt::Display for LimitBreach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "joint {} would reach {:.4} rad at {:.3} rad/s, past or unable to stop before its limit {} rad",
            self.joint, self.position, self.velocity, self.limit
        )
    }
}

/// An arm's joint limits, and the limit arithmetic robot-io applies to any
/// backend (from its state, [`RobotBackend::true_q`] / `true_qd`).
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    /// Number of joints.
    pub n: usize,
    /// Velocity limit per joint (rad/s).
    pub max_velocity: Joints,
    /// Acceleration limit per joint (rad/s²).
    pub max_acceleration: Joints,
    /// Lowest position per joint (rad).
    pub position_min: Joints,
    /// Highest position per joint (rad).
    pub position_max: Joints,
}

impl JointLimits {
    /// Whether every joint is at rest (|`qd`| below `eps`).
    pub fn at_rest(&self, qd: &Joints, eps: f64) -> bool {
        qd[..self.n].iter().all(|v| v.abs() < eps)
    }

    /// Clamps `accel` to the acceleration limit and to what keeps the
    /// velocity `qd` within its limit after a step of `dt`.
    pub fn limit(&self, qd: &Joints, accel: &Joints, dt: f64) -> Joints {
        let mut a = [0.0; MAX_JOINTS];
        for j in 0..self.n {
            let amax = self.max_acceleration[j];
            let vmax = self.max_velocity[j];
            let mut aj = accel[j].clamp(-amax, amax);
            let v_next = qd[j] + aj * dt;
            if v_next > vmax {
                aj = ((vmax - qd[j]) / dt).clamp(-amax, amax);
            } else if v_next < -vmax {
                aj = ((-vmax - qd[j]) / dt).clamp(-amax, amax);
            }
            a[j] = aj;
        }
        a
    }

    /// The acceleration that brings the arm moving at `qd` to rest fastest
    /// within the acceleration limit (zero at rest): the safe-stop brake.
    pub fn brake(&self, qd: &Joints, dt: f64) -> Joints {
        let mut a = [0.0; MAX_JOINTS];
        for j in 0..self.n {
            let amax = self.max_acceleration[j];
            a[j] = (-qd[j] / dt).clamp(-amax, amax);
        }
        a
    }

    /// Whether the (already limited) acceleration `accel` for a step of
    /// `dt` from (`q`, `qd`) drives a joint towards a position limit it
    /// would then pass, or approach so fast that braking within the
    /// acceleration limit could no longer stop it there: the first such
    /// joint. Only an acceleration towards the limit counts.
    pub fn limit_breach(
        &self,
        q: &Joints,
        qd: &Joints,
        accel: &Joints,
        dt: f64,
    ) -> Option<LimitBreach> {
        use motion::plant::stoppable_velocity;
        (0..self.n).find_map(|j| {
            let v = qd[j] + accel[j] * dt;
            let up = stoppable_velocity(self.position_max[j] - q[j], self.max_acceleration[j], dt);
            let down =
                stoppable_velocity(q[j] - self.position_min[j], self.max_acceleration[j], dt);
            let limit = if v > up && accel[j] > 0.0 {
                self.position_max[j]
            } else if v < -down && accel[j] < 0.0 {
                self.position_min[j]
            } else {
                return None;
            };
            Some(LimitBreach {
                joint: j,
                position: q[j] + v * dt,
                velocity: v,
                limit,
            })
        })
    }

    /// Lead-through: the acceleration that takes the arm from (`q`, `qd`)
    /// to `target` at the end of a step of `dt`, within the limits, and
    /// whether the hand asked for more than they allow.
    pub fn follow(&self, q: &Joints, qd: &Joints, target: &Joints, dt: f64) -> (Joints, bool) {
        let mut want = [0.0; MAX_JOINTS];
        let mut limited = false;
        for j in 0..self.n {
            let t = target[j].clamp(self.position_min[j], self.position_max[j]);
            limited |= t != target[j];
            want[j] = ((t - q[j]) / dt - qd[j]) / dt;
        }
        let a = self.limit(qd, &want, dt);
        limited |= (0..self.n).any(|j| (a[j] - want[j]).abs() > 1e-9 * (1.0 + want[j].abs()));
        limited |= self.limit_breach(q, qd, &a, dt).is_some();
        (a, limited)
    }
}

/// An arm behind robot-io (notes §36). The lifecycle callbacks are called by
/// [`Hardware`] in its order only; [`RobotBackend::read`] and
/// [`RobotBackend::write`] once per cycle, from the 250 Hz thread: neither
/// may allocate, and `write` never blocks (a UDP backend sends without
/// waiting, and drops what the socket cannot take, counting it).
pub trait RobotBackend {
    /// The backend's name (`sim`, `egm`), for logs and status.
    fn name(&self) -> &'static str;

    /// Where the cycles come from.
    fn clock(&self) -> ClockSource;

    /// unconfigured → inactive: take the resources (a socket, a buffer).
    fn on_configure(&mut self) -> Result<(), BackendError> {
        Ok(())
    }

    /// inactive → active: the robot is to follow commands from now on.
    fn on_activate(&mut self) -> Result<(), BackendError> {
        Ok(())
    }

    /// active → inactive: the robot no longer follows commands (it holds).
    fn on_deactivate(&mut self) -> Result<(), BackendError> {
        Ok(())
    }

    /// Any state → error: the backend has failed or lost the robot; what it
    /// still writes must be a hold, never a jump.
    fn on_error(&mut self) {}

    /// The next state. A [`ClockSource::Timer`] backend returns at once
    /// (its state is current whenever asked); a [`ClockSource::Robot`]
    /// backend waits for the robot's next message until `deadline_ns`
    /// (monotonic), then returns [`Read::Timeout`]. Stale, duplicated and
    /// malformed messages are never taken: they are counted
    /// ([`RobotBackend::counters`]).
    fn read(&mut self, deadline_ns: u64) -> Read;

    /// This cycle's command. Never blocks.
    fn write(&mut self, cmd: &Command);

    /// The robot's own mode (motors, external guidance), as of the last read.
    fn mode(&self) -> BackendMode;

    /// The link's counters.
    fn counters(&self) -> BackendCounters {
        BackendCounters::default()
    }

    /// The time from a robot message's arrival to its answer's send
    /// (percentiles computed now: call it a few times a second, not per
    /// cycle); empty for a backend without a link.
    fn answer_latency(&self) -> Percentiles {
        Percentiles::default()
    }

    /// The arm's joint limits.
    fn limits(&self) -> &JointLimits;

    /// Measured joint positions, as the cell sees them (rad).
    fn q(&self) -> Joints;

    /// Measured joint velocities (rad/s).
    fn qd(&self) -> Joints;

    /// Joint torques (Nm; zero where the backend has none).
    fn tau(&self) -> &Joints;

    /// Whether [`RobotBackend::tau`] is measured; `false`: the zeros stand
    /// for "none" (EGM's base schema has no torques). The config says the
    /// same per backend (`Backend::measures_torque`), which is what the
    /// classifier reads (notes §38).
    fn measures_torque(&self) -> bool {
        true
    }

    /// The arm's time (s): of the simulator's steps, or the robot's clock.
    fn time(&self) -> f64;

    /// The positions the limits and the safe stop are judged on: the
    /// simulator's true state; a real robot's best estimate (its measured
    /// position).
    fn true_q(&self) -> &Joints;

    /// The velocities the limits and the safe stop are judged on.
    fn true_qd(&self) -> &Joints;

    /// Whether every joint is at rest (|[`RobotBackend::true_qd`]| below `eps`).
    fn at_rest(&self, eps: f64) -> bool {
        self.limits().at_rest(self.true_qd(), eps)
    }

    /// What the simulated snap-fit part under the tool did, oldest first:
    /// the events of the samples written so far (each taken once). A real
    /// robot's backend has no ground truth (`None`).
    fn take_truth(&mut self) -> Option<TruthEvent> {
        None
    }

    /// A simulated co-worker's perturbation (times in arm time, see
    /// [`RobotBackend::time`]); `false`: this backend has none (a real
    /// robot's co-worker needs no simulating).
    fn perturb(&mut self, _p: motion::plant::Perturbation) -> bool {
        false
    }
}

/// A backend's lifecycle state (ros2_control's primary states; `Error`
/// stands for its error processing, left by configuring again).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Lifecycle {
    /// Created, no resources taken.
    Unconfigured,
    /// Configured: states are read, the path does not run.
    Inactive,
    /// The path runs (while the robot is [`BackendMode::Ready`]).
    Active,
    /// Failed: safe stop; left only by [`Hardware::configure`].
    Error,
}

impl Lifecycle {
    /// Its name in logs and status lines.
    pub fn as_str(self) -> &'static str {
        match self {
            Lifecycle::Unconfigured => "unconfigured",
            Lifecycle::Inactive => "inactive",
            Lifecycle::Active => "active",
            Lifecycle::Error => "error",
        }
    }
}

/// A lifecycle transition that is not allowed from the current state, or
/// that the backend failed (then the lifecycle is in error).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum TransitionError {
    /// Not allowed from this state.
    NotFrom {
        /// The transition.
        transition: &'static str,
        /// The state it was asked in.
        state: Lifecycle,
    },
    /// The backend's callback failed: the lifecycle is in error.
    Failed {
        /// The transition.
        transition: &'static str,
        /// The backend's reason.
        error: BackendError,
    },
}

impl std::fmt::Display for TransitionError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            TransitionError::NotFrom { transition, state } => {
                write!(
                    f,
                    "cannot {transition} a backend that is {}",
                    state.as_str()
                )
            }
            TransitionError::Failed { transition, error } => {
                write!(f, "{transition} failed: {error}")
            }
        }
    }
}

impl std::error::Error for TransitionError {}

/// A backend in its lifecycle: the state machine that calls the backend's
/// callbacks in their order, and says whether the path may run.
#[derive(Debug, Clone)]
pub struct Hardware<B> {
    backend: B,
    state: Lifecycle,
    errors: u64,
}

impl<B: RobotBackend> Hardware<B> {
    /// `backend`, unconfigured.
    pub fn new(backend: B) -> Self {
        Self {
            backend,
            state: Lifecycle::Unconfigured,
            errors: 0,
        }
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The backend, mutable.
    pub fn backend_mut(&mut self) -> &mut B {
        &mut self.backend
    }

    /// The lifecycle state.
    pub fn state(&self) -> Lifecycle {
        self.state
    }

    /// Times the lifecycle went into error.
    pub fn errors(&self) -> u64 {
        self.errors
    }

    fn run(
        &mut self,
        transition: &'static str,
        from: &[Lifecycle],
        to: Lifecycle,
        f: fn(&mut B) -> Result<(), BackendError>,
    ) -> Result<(), TransitionError> {
        if !from.contains(&self.state) {
            return Err(TransitionError::NotFrom {
                transition,
                state: self.state,
            });
        }
        match f(&mut self.backend) {
            Ok(()) => {
                self.state = to;
                Ok(())
            }
            Err(error) => {
                self.fail();
                Err(TransitionError::Failed { transition, error })
            }
        }
    }

    /// unconfigured (or error) → inactive.
    pub fn configure(&mut self) -> Result<(), TransitionError> {
        self.run(
            "configure",
            &[Lifecycle::Unconfigured, Lifecycle::Error],
            Lifecycle::Inactive,
            B::on_configure,
        )
    }

    /// inactive → active.
    pub fn activate(&mut self) -> Result<(), TransitionError> {
        self.run(
            "activate",
            &[Lifecycle::Inactive],
            Lifecycle::Active,
            B::on_activate,
        )
    }

    /// active → inactive.
    pub fn deactivate(&mut self) -> Result<(), TransitionError> {
        self.run(
            "deactivate",
            &[Lifecycle::Active],
            Lifecycle::Inactive,
            B::on_deactivate,
        )
    }

    /// Any state → error (once; the backend's `on_error` is called on entry).
    pub fn fail(&mut self) {
        if self.state != Lifecycle::Error {
            self.state = Lifecycle::Error;
            self.errors += 1;
            self.backend.on_error();
        }
    }

    /// Reads the next state (see [`RobotBackend::read`]); a backend that
    /// reports [`BackendMode::Fault`] puts the lifecycle into error. An
    /// unconfigured backend is not read ([`Read::Timeout`] at once).
    pub fn read(&mut self, deadline_ns: u64) -> Read {
        if self.state == Lifecycle::Unconfigured {
            return Read::Timeout;
        }
        let r = self.backend.read(deadline_ns);
        if self.backend.mode() == BackendMode::Fault {
            self.fail();
        }
        r
    }

    /// Writes this cycle's command (never to an unconfigured backend;
    /// inactive and in error the command is the gate's brake or hold).
    pub fn write(&mut self, cmd: &Command) {
        if self.state != Lifecycle::Unconfigured {
            self.backend.write(cmd);
        }
    }

    /// Whether the path may run: active, and the robot ready.
    pub fn path_runs(&self) -> bool {
        self.state == Lifecycle::Active && self.backend.mode() == BackendMode::Ready
    }
}
