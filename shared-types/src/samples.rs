//! The fixed-size samples of the cell. Enumerations travel as `u32` codes with
//! typed accessors, so a corrupted or newer sample can never produce an
//! invalid Rust enum.

use iceoryx2::prelude::ZeroCopySend;

use crate::{FixedStr, MAX_JOINTS, MAX_PROCESSES};

/// Fixed-size joint vector.
pub type Joints = [f64; MAX_JOINTS];

macro_rules! code_enum {
    ($(#[$m:meta])* $name:ident { $($(#[$vm:meta])* $v:ident = $n:expr => $s:literal),+ $(,)? }) => {
        $(#[$m])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        #[repr(u32)]
        pub enum $name { $($(#[$vm])* $v = $n),+ }
        impl $name {
            /// Decodes a wire code; `None` for a code this build does not know.
            pub fn from_code(code: u32) -> Option<Self> {
                match code { $($n => Some(Self::$v),)+ _ => None }
            }
            /// The wire code.
            pub fn code(self) -> u32 { self as u32 }
            /// A short lower-case name for reports and logs.
            pub fn as_str(self) -> &'static str {
                match self { $(Self::$v => $s),+ }
            }
        }
        impl core::fmt::Display for $name {
            fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result { f.write_str(self.as_str()) }
        }
    };
}

code_enum! {
    /// What the arm is doing, as reported by robot-io in every [`JointState`].
    RobotMode {
        /// Publishing states; commands are not yet expected (cell starting).
        Idle = 0 => "idle",
        /// Commands arrive and are applied.
        Running = 1 => "running",
        /// Commands are missing; the last one is held for the configured cycles.
        Holding = 2 => "holding",
        /// Decelerating to rest within the acceleration limit.
        SafeStopping = 3 => "safe-stopping",
        /// At rest after a safe stop; waits for the cell to resume.
        Stopped = 4 => "stopped",
        /// Lead-through: the arm follows the operator's hand (a scripted
        /// hand in the simulated arm); commands still arrive and are judged
        /// but not applied, and the measured positions are recorded as a
        /// demonstration (`snapcell ctl demo start`).
        LeadThrough = 5 => "lead-through",
    }
}

code_enum! {
    /// The cell-wide mode the launcher publishes in [`CellStatus`].
    CellMode {
        /// Processes are being started.
        Starting = 0 => "starting",
        /// All critical processes are ready; the arm follows commands.
        Running = 1 => "running",
        /// The arm is to be brought to rest and kept there.
        SafeStop = 2 => "safe-stop",
        /// Ordered shutdown in progress.
        ShuttingDown = 3 => "shutting-down",
    }
}

code_enum! {
    /// A process's own view of itself, sent in its [`Heartbeat`].
    ProcessState {
        /// Creating ports.
        Starting = 0 => "starting",
        /// Ports created; waiting for its inputs.
        Ready = 1 => "ready",
        /// Inputs arrive and are processed.
        Running = 2 => "running",
        /// Shutting down after a termination request.
        Stopping = 3 => "stopping",
        /// Running, but in a named fault (see the heartbeat detail).
        Faulted = 4 => "faulted",
    }
}

code_enum! {
    /// The launcher's view of a supervised process in [`ProcessStatus`].
    SupervisedState {
        /// Not started yet.
        Pending = 0 => "pending",
        /// Spawned, readiness not yet reported.
        Starting = 1 => "starting",
        /// Ready and sending heartbeats.
        Running = 2 => "running",
        /// Alive but its heartbeats stopped (stalled or stopped by a signal).
        Unresponsive = 3 => "unresponsive",
        /// Exited; waiting for the restart back-off.
        Restarting = 4 => "restarting",
        /// Exited and not restarted (policy or restart budget exhausted).
        Failed = 5 => "failed",
        /// Stopped on request (shutdown).
        Stopped = 6 => "stopped",
        /// Exited with status 2, refusing its input (a config, DMP or
        /// model file): not restarted until an operator asks
        /// (`snapcell ctl restart NAME`); the status detail says why.
        Refused = 7 => "refused",
    }
}

code_enum! {
    /// What the motion generator is doing, in [`MotionReference::status`].
    MotionStatus {
        /// Holding the position latched when the hold began.
        Holding = 0 => "holding",
        /// Executing a primitive.
        Executing = 1 => "executing",
        /// The task sequence is finished; holding its last goal.
        Done = 2 => "done",
        /// Input was rejected (non-finite state); holding.
        Fault = 3 => "fault",
    }
}

/// Monotonic stamps (CLOCK_MONOTONIC, ns) carried along the 250 Hz path, so
/// robot-io can measure every hop of the path from the command alone.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("snapcell.PathTrace.v2")]
pub struct PathTrace {
    /// robot-io published the state.
    pub state_tx_ns: u64,
    /// dmp's cycle loop came back from its wait (`ppoll`) for the state;
    /// 0 unless `cell.hop_trace` is on.
    pub dmp_woke_ns: u64,
    /// dmp had consumed the wake-ups and called its handler; 0 unless
    /// `cell.hop_trace` is on.
    pub dmp_cleared_ns: u64,
    /// dmp received the state.
    pub dmp_rx_ns: u64,
    /// dmp published the reference.
    pub dmp_tx_ns: u64,
    /// controller received the reference.
    pub ctl_rx_ns: u64,
    /// controller published the command.
    pub ctl_tx_ns: u64,
}

/// The measured state of the arm, published by robot-io every cycle.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.JointState.v1")]
pub struct JointState {
    /// Cycle number, starting at 1 for the first published state.
    pub seq: u64,
    /// When the state was published (CLOCK_MONOTONIC, ns).
    pub stamp_ns: u64,
    /// Number of valid joints (1..=7).
    pub n_joints: u32,
    /// [`RobotMode`] code.
    pub mode: u32,
    /// Joint positions (rad or m).
    pub q: Joints,
    /// Joint velocities.
    pub qd: Joints,
    /// Joint torques (Nm).
    pub tau: Joints,
    /// Simulated time of this state (s): `(seq - 1) * dt`.
    pub sim_time: f64,
}

impl JointState {
    /// A state of `n_joints` at rest at zero.
    pub fn zeroed(n_joints: u32) -> Self {
        Self {
            seq: 0,
            stamp_ns: 0,
            n_joints,
            mode: RobotMode::Idle.code(),
            q: [0.0; MAX_JOINTS],
            qd: [0.0; MAX_JOINTS],
            tau: [0.0; MAX_JOINTS],
            sim_time: 0.0,
        }
    }

    /// The decoded robot mode (`None` for an unknown code).
    pub fn robot_mode(&self) -> Option<RobotMode> {
        RobotMode::from_code(self.mode)
    }

    /// Whether joint count and all valid joint values are finite and in range.
    pub fn is_valid(&self) -> bool {
        let n = self.n_joints as usize;
        (1..=MAX_JOINTS).contains(&n)
            && self.q[..n].iter().all(|v| v.is_finite())
            && self.qd[..n].iter().all(|v| v.is_finite())
            && self.tau[..n].iter().all(|v| v.is_finite())
    }
}

/// The motion reference for one state, published by dmp.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.MotionReference.v2")]
pub struct MotionReference {
    /// The `seq` of the [`JointState`] this reference answers.
    pub state_seq: u64,
    /// Number of valid joints.
    pub n_joints: u32,
    /// [`MotionStatus`] code.
    pub status: u32,
    /// Reference position y_c.
    pub y: Joints,
    /// Reference velocity ẏ_c.
    pub yd: Joints,
    /// Reference acceleration ÿ_c (feedforward).
    pub ydd: Joints,
    /// DMP phase x (1 at the start, → 0 at the end; 0 when holding).
    pub phase: f64,
    /// Adapted time constant τ_a (s); 0 when holding.
    pub tau_a: f64,
    /// Nominal time constant τ of the active primitive (s); 0 when holding.
    pub tau: f64,
    /// Index of the active primitive in the task sequence.
    pub primitive: u32,
    /// Number of faults (rejected inputs) seen by dmp so far.
    pub faults: u32,
    /// Stamps of the path so far.
    pub trace: PathTrace,
}

impl MotionReference {
    /// A holding reference of `n_joints` at zero answering `state_seq`.
    pub fn new(state_seq: u64, n_joints: u32) -> Self {
        Self {
            state_seq,
            n_joints,
            status: MotionStatus::Holding.code(),
            y: [0.0; MAX_JOINTS],
            yd: [0.0; MAX_JOINTS],
            ydd: [0.0; MAX_JOINTS],
            phase: 0.0,
            tau_a: 0.0,
            tau: 0.0,
            primitive: 0,
            faults: 0,
            trace: PathTrace::default(),
        }
    }

    /// The decoded motion status.
    pub fn motion_status(&self) -> Option<MotionStatus> {
        MotionStatus::from_code(self.status)
    }
}

/// The acceleration command for one state, published by the controller.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.JointCommand.v2")]
pub struct JointCommand {
    /// The `seq` of the [`JointState`] this command answers.
    pub state_seq: u64,
    /// Number of valid joints.
    pub n_joints: u32,
    /// Non-zero when the controller rejected its inputs and asks for a safe stop.
    pub safe_stop: u32,
    /// Commanded joint accelerations ÿ_r.
    pub qdd: Joints,
    /// Number of faults (rejected inputs) seen by the controller so far.
    pub faults: u64,
    /// Stamps of the whole path.
    pub trace: PathTrace,
}

impl JointCommand {
    /// Whether the joint count and every valid acceleration are finite.
    pub fn is_valid(&self) -> bool {
        let n = self.n_joints as usize;
        (1..=MAX_JOINTS).contains(&n) && self.qdd[..n].iter().all(|v| v.is_finite())
    }
}

/// How the classifier's status detail begins when the robot backend
/// measures no joint torques (ABB EGM): it then publishes no
/// [`SnapDetection`]; the console shows the detail instead of a decision.
pub const NO_TORQUE_INPUT: &str = "no torque input";

/// A snap-fit decision, published by the classifier (off the 250 Hz path).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("snapcell.SnapDetection.v2")]
pub struct SnapDetection {
    /// The `seq` of the newest state in the classified window.
    pub state_seq: u64,
    /// When the decision was published (CLOCK_MONOTONIC, ns).
    pub stamp_ns: u64,
    /// Probability of a snap in the window (0..1), ŷ₁.
    pub probability: f64,
    /// The probability above which the detector decides "snap" (the
    /// model's `threshold`; 0.5 for the torque-rate detector, whose
    /// probability is rate / (rate + its threshold)); 0 when the detector
    /// does not say.
    pub threshold: f64,
    /// 1 when the detector decided "snap".
    pub decision: u32,
    /// Generation of the model that decided (increments on every swap).
    pub model_generation: u32,
    /// Total number of positive decisions so far.
    pub detections: u64,
    /// Short name of the detector ("torque-rate", "rnn", ...).
    pub detector: FixedStr<24>,
}

impl SnapDetection {
    /// A "no snap" decision about state `state_seq`, before the detector
    /// has looked: probability 0 (against `threshold`), not yet stamped.
    pub fn undecided(
        state_seq: u64,
        model_generation: u32,
        detections: u64,
        detector: &str,
        threshold: f64,
    ) -> Self {
        Self {
            state_seq,
            threshold,
            model_generation,
            detections,
            detector: FixedStr::new(detector),
            ..Self::default()
        }
    }
}

/// What the simulated snap-fit part under the tool did (robot-io's
/// simulated arm only; a real backend has no ground truth): one sample per
/// event, as it happens. Tests and automatic labels read it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("snapcell.SnapTruth.v1")]
pub struct SnapTruth {
    /// Which part (0 = the first of the run; the next one is placed when
    /// the tool has left the last one).
    pub part: u32,
    /// What happened: [`SnapTruth::CONTACT`], [`SnapTruth::SNAP`],
    /// [`SnapTruth::RELEASED`].
    pub event: u32,
    /// The `seq` of the joint state of the event's sample. For a snap: the
    /// sample at which the part gives way (the transient's peak, the
    /// centre of the paper's positive window), which may lie a few states
    /// after this sample is published.
    pub state_seq: u64,
    /// Arm time of that sample (s).
    pub sim_time: f64,
    /// Contact force at the event (N).
    pub force: f64,
    /// The part's snap threshold (N); infinite for a part that never snaps
    /// (a touch, a hard negative).
    pub snap_force: f64,
    /// When published (CLOCK_MONOTONIC, ns).
    pub stamp_ns: u64,
}

impl SnapTruth {
    /// The tool touched the part.
    pub const CONTACT: u32 = 1;
    /// The part gave way (`state_seq` is the peak sample).
    pub const SNAP: u32 = 2;
    /// The tool left the part; the next part is placed.
    pub const RELEASED: u32 = 3;
}

/// How a press step of the task sequence ended, published by dmp when it
/// ends (one sample per press).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("snapcell.PressResult.v1")]
pub struct PressResult {
    /// Press steps run since dmp started (0 = the first), counted over
    /// repetitions of the task list.
    pub index: u32,
    /// How it ended: [`PressResult::SNAP`], [`PressResult::TIMEOUT`],
    /// [`PressResult::GUARD`], [`PressResult::ABORTED`].
    pub outcome: u32,
    /// The `seq` of the state the press started at.
    pub start_seq: u64,
    /// The `seq` of the state whose reference first stopped the press.
    pub stop_seq: u64,
    /// Arm time of the stop (s).
    pub stop_time: f64,
    /// For a snap: the `state_seq` of the detection that ended the press.
    pub detection_seq: u64,
    /// For a snap: the detection's model generation (0 otherwise).
    pub generation: u32,
    /// The task step's index in the task list.
    pub step: u32,
    /// For a guard: the joint whose torque change tripped it (else 0).
    pub guard_joint: u32,
    /// For a guard: that joint's torque change from the press's start (Nm).
    pub guard_torque: f64,
    /// When published (CLOCK_MONOTONIC, ns).
    pub stamp_ns: u64,
}

impl PressResult {
    /// A snap detection ended the press.
    pub const SNAP: u32 = 1;
    /// The press ran out of time.
    pub const TIMEOUT: u32 = 2;
    /// A joint's torque changed by more than the guard since the press began.
    pub const GUARD: u32 = 3;
    /// The press was cut short (safe stop, a new command).
    pub const ABORTED: u32 = 4;

    /// The outcome's name: `snap`, `timeout`, `guard`, `aborted`.
    pub fn outcome_name(&self) -> &'static str {
        match self.outcome {
            Self::SNAP => "snap",
            Self::TIMEOUT => "timeout",
            Self::GUARD => "guard",
            Self::ABORTED => "aborted",
            _ => "unknown",
        }
    }
}

code_enum! {
    /// The kind of a task step ([`TaskStep::kind`]).
    StepKind {
        /// Run a movement primitive.
        Dmp = 1 => "dmp",
        /// Press the tool along a direction until an event.
        Press = 2 => "press",
        /// Back to where the last press began.
        Retract = 3 => "retract",
    }
}

/// The task sequence's current step, published by dmp when it changes (on
/// its tick, off the 250 Hz cycle; history 1 for late joiners). Only a dmp
/// that runs a task list publishes it.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("snapcell.TaskStep.v1")]
pub struct TaskStep {
    /// Changes published since dmp started (1 = the first).
    pub seq: u64,
    /// Steps begun since dmp started (a repeated list counts on).
    pub started: u64,
    /// The step's index in the task list (0 = the first).
    pub index: u32,
    /// Steps in the list (queued primitives included).
    pub count: u32,
    /// [`StepKind`] code.
    pub kind: u32,
    /// 1 when the sequence has ended (its last step finished, or an
    /// event's action was `stop`): `index` is the step it ended on.
    pub done: u32,
    /// Press steps ended since dmp started (a running press is number
    /// `presses + 1`).
    pub presses: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// The step's name (cut to 64 bytes).
    pub name: FixedStr<64>,
    /// When published (CLOCK_MONOTONIC, ns).
    pub stamp_ns: u64,
}

impl TaskStep {
    /// The decoded kind (`None` for a code this build does not know).
    pub fn step_kind(&self) -> Option<StepKind> {
        StepKind::from_code(self.kind)
    }

    /// Whether `other` says the same (all but `seq` and `stamp_ns`): dmp
    /// publishes only a change.
    pub fn same_step(&self, other: &TaskStep) -> bool {
        (
            self.started,
            self.index,
            self.count,
            self.kind,
            self.done,
            self.presses,
        ) == (
            other.started,
            other.index,
            other.count,
            other.kind,
            other.done,
            other.presses,
        ) && self.name == other.name
    }
}

/// Percentiles of a duration distribution, in nanoseconds.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("snapcell.Percentiles.v1")]
pub struct Percentiles {
    /// Number of observations.
    pub count: u64,
    /// Median.
    pub p50_ns: u64,
    /// 99th percentile.
    pub p99_ns: u64,
    /// 99.9th percentile.
    pub p999_ns: u64,
    /// Largest observation.
    pub max_ns: u64,
}

/// One segment of a hop: its distribution at 100 ns resolution and its
/// exact mean (means add up along a hop; percentiles do not).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("snapcell.Segment.v1")]
pub struct Segment {
    /// Observations.
    pub count: u64,
    /// Mean (ns).
    pub mean_ns: u64,
    /// Median (ns; the upper edge of its 100 ns bucket).
    pub p50_ns: u64,
    /// 99th percentile (ns).
    pub p99_ns: u64,
    /// Largest observation (ns).
    pub max_ns: u64,
}

/// The first hop (robot-io → dmp) cut into its segments, each from one
/// stamp to the next (`cell.hop_trace`; all counts 0 when it is off). The
/// six add up to the hop when the two processes share a CPU (robot-io
/// runs first, dmp only once robot-io waits).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("snapcell.HopSegments.v1")]
pub struct HopSegments {
    /// robot-io: the state's stamp → the sample published (loan, copy,
    /// delivery to every subscriber's queue), before any notification.
    pub publish: Segment,
    /// robot-io: published → the path's listener (dmp) notified.
    pub notify: Segment,
    /// robot-io: notified → it waits for the command (its own work between).
    pub to_wait: Segment,
    /// robot-io waits → dmp's `ppoll` returned: the kernel's switch.
    pub wake: Segment,
    /// dmp: woke → its wake-ups consumed, handler called.
    pub clear: Segment,
    /// dmp: handler called → the state taken (`latest()`, the hop's end).
    pub take: Segment,
}

/// Cycle statistics of the 250 Hz clock, published by robot-io.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("snapcell.CycleStats.v3")]
pub struct CycleStats {
    /// Cycles executed (states published).
    pub cycles: u64,
    /// Cycles executed while the cell was running (commands expected).
    pub running_cycles: u64,
    /// Commands that did not arrive within the budget after their state.
    pub misses: u64,
    /// Commands that arrived but were rejected (non-finite, wrong joint count).
    pub rejected: u64,
    /// Wake-ups of the clock later than the overrun threshold.
    pub overruns: u64,
    /// Ticks given up because the clock woke too late to catch up on them.
    pub skipped_ticks: u64,
    /// Size of the largest overrun (ns late).
    pub overrun_max_ns: u64,
    /// Size of the most recent overrun (ns late).
    pub overrun_last_ns: u64,
    /// Safe stops entered so far.
    pub safe_stops: u64,
    /// Largest |commanded acceleration| applied to the arm, any joint.
    pub max_applied_accel: f64,
    /// Deviation of each period from the nominal period.
    pub period_jitter: Percentiles,
    /// Lateness of each wake-up against its absolute deadline.
    pub wake_latency: Percentiles,
    /// State published → matching command received.
    pub state_to_command: Percentiles,
    /// robot-io → dmp.
    pub hop_state_dmp: Percentiles,
    /// dmp → controller.
    pub hop_dmp_controller: Percentiles,
    /// controller → robot-io.
    pub hop_controller_robot: Percentiles,
    /// The first hop's segments (`cell.hop_trace`).
    pub hop_segments: HopSegments,
    /// [`RobotMode`] code now.
    pub mode: u32,
    /// Nominal period (ns).
    pub period_ns: u32,
    /// The robot's link (a real robot's messages; all zero for the
    /// simulated arm).
    pub link: RobotLink,
}

/// How the link to a robot that is the cell's clock does (the EGM
/// backend's datagrams), inside [`CycleStats`]. Its faults are the link's,
/// not the path's: a robot message that did not come is counted here as a
/// read timeout, not as a deadline miss of the path.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("snapcell.RobotLink.v1")]
pub struct RobotLink {
    /// 1 when the robot's messages are the clock (a robot on a link).
    pub robot_clocked: u32,
    /// The backend's mode code (0 ready, 1 motors off, 2 not following, 3 fault).
    pub backend_mode: u32,
    /// Datagrams received (every one, before the checks).
    pub received: u64,
    /// Sequence numbers that never arrived.
    pub lost: u64,
    /// Datagrams older than one applied already (never applied).
    pub reordered: u64,
    /// Copies of one applied already.
    pub duplicated: u64,
    /// Datagrams that did not decode or lacked what the cell needs.
    pub malformed: u64,
    /// Datagrams from an address other than the robot's (not decoded).
    pub foreign: u64,
    /// Applied messages that a newer one, read in the same cycle,
    /// superseded (they queued while robot-io was late): never answered.
    pub superseded: u64,
    /// Cycles whose robot message did not come by its due time plus grace.
    pub read_timeouts: u64,
    /// Silences longer than the configured timeout (each a safe stop).
    pub silences: u64,
    /// The longest silence at the moment it was declared a fault (ns since
    /// the last applied message): the configured timeout plus at most a cycle.
    pub silence_detected_after_max_ns: u64,
    /// Answers sent to the robot.
    pub answers: u64,
    /// Answers the socket did not take (counted, never waited on).
    pub answer_errors: u64,
    /// A robot message's arrival (the kernel's receive stamp) to its
    /// answer's send.
    pub answer_latency: Percentiles,
}

/// One deadline miss of the 250 Hz path, published by robot-io when it
/// happens, so that the launcher can hold it against what the host did at
/// that moment (the canary's stalls).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("snapcell.PathMiss.v1")]
pub struct PathMiss {
    /// The state whose command missed its deadline.
    pub state_seq: u64,
    /// When that state was published (CLOCK_MONOTONIC, ns).
    pub state_tx_ns: u64,
    /// The command's deadline: `state_tx_ns` + the command budget (ns).
    pub deadline_ns: u64,
    /// Misses counted so far, this one included (a consumer that lost a
    /// sample sees the gap).
    pub count: u64,
}

/// A liveness and readiness report, sent by every process a few times a second.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.Heartbeat.v4")]
pub struct Heartbeat {
    /// The process's name in the cell config.
    pub process: FixedStr<32>,
    /// OS process id.
    pub pid: u32,
    /// [`ProcessState`] code.
    pub state: u32,
    /// Heartbeat counter of this process instance.
    pub seq: u64,
    /// When sent (CLOCK_MONOTONIC, ns).
    pub stamp_ns: u64,
    /// Work items processed (cycles, samples).
    pub processed: u64,
    /// Faults counted (rejected inputs, failed sends).
    pub faults: u64,
    /// One line of process-specific status.
    pub detail: FixedStr<160>,
    /// Log lines dropped so far because the process's output (its stderr)
    /// did not take them (`runtime::log_output`).
    pub log_dropped: u64,
    /// Valid entries in `inputs`.
    pub n_inputs: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// What this process refused or lost of each topic it reads.
    pub inputs: [InputCount; MAX_INPUTS],
    /// Valid entries in `outputs`.
    pub n_outputs: u32,
    /// Reserved, zero.
    pub reserved2: u32,
    /// What this process sent, and failed to send, of each topic it writes.
    pub outputs: [OutputCount; MAX_OUTPUTS],
    /// Its memory and the allocations of its cycle thread after start-up.
    pub memory: MemoryWatch,
}

/// A process's memory as its heartbeat reports it: whether it is locked,
/// and what its cycle thread (the one that counts its work, the 250 Hz
/// thread of a path process) allocated since its start-up ended
/// (`runtime::path_memory`).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
pub struct MemoryWatch {
    /// [`MemoryWatch::LOCKED`], [`MemoryWatch::STACK_PREFAULTED`],
    /// [`MemoryWatch::ARMED`], [`MemoryWatch::COUNTING`].
    pub flags: u32,
    /// The cycle thread's id (`/proc/PID/task/TID`; 0: not armed yet).
    pub tid: u32,
    /// Work items processed since the watch was armed.
    pub cycles: u64,
    /// Allocations (and reallocations) on the cycle thread since then.
    pub allocs: u64,
    /// Frees on the cycle thread since then.
    pub frees: u64,
    /// Bytes those allocations asked for.
    pub alloc_bytes: u64,
    /// Allocations inside the IPC's own calls (iceoryx2's: a reference
    /// count per sample it loans), counted apart from `allocs`.
    pub ipc_allocs: u64,
    /// The cycle thread's minor page faults when the watch was armed.
    pub minor_faults_at_arm: u64,
    /// Its major page faults then.
    pub major_faults_at_arm: u64,
}

impl MemoryWatch {
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` was granted.
    pub const LOCKED: u32 = 1;
    /// The cycle thread's stack was touched at start-up.
    pub const STACK_PREFAULTED: u32 = 2;
    /// The allocation watch is armed on the cycle thread.
    pub const ARMED: u32 = 4;
    /// The process's allocator counts (a probe allocation made when the
    /// watch was armed was counted): zero allocations mean none.
    pub const COUNTING: u32 = 8;

    /// Whether `flag` is set.
    pub fn has(&self, flag: u32) -> bool {
        self.flags & flag != 0
    }
}

/// The most topics a process reports in [`Heartbeat::inputs`].
pub const MAX_INPUTS: usize = 8;

/// The most topics a process reports in [`Heartbeat::outputs`].
pub const MAX_OUTPUTS: usize = 6;

/// What one publisher sent of one topic.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
pub struct OutputCount {
    /// The topic's name (`joint_state`, ...).
    pub topic: FixedStr<24>,
    /// Samples sent.
    pub sent: u64,
    /// Sends that failed (no sample could be loaned or the send failed):
    /// samples that never left the process.
    pub failed: u64,
}

/// What one consumer refused or lost of one topic it reads.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
pub struct InputCount {
    /// The topic's name (`joint_command`, ...).
    pub topic: FixedStr<24>,
    /// Samples taken from the topic and accepted.
    pub accepted: u64,
    /// Samples refused because they came from a process the launcher did
    /// not start for the topic's role (a rogue or a leftover publisher).
    pub foreign: u64,
    /// Samples lost before this consumer could take them (a gap in the
    /// publisher's sequence: its buffer overflowed), where the consumer
    /// counts gaps.
    pub dropped: u64,
    /// The pid of the last foreign publisher (0: none yet).
    pub last_foreign_pid: u32,
    /// Receives that failed (the drain of that call ended there).
    pub receive_errors: u32,
}

impl Heartbeat {
    /// The valid input counts.
    pub fn inputs(&self) -> &[InputCount] {
        &self.inputs[..(self.n_inputs as usize).min(MAX_INPUTS)]
    }

    /// The valid output counts.
    pub fn outputs(&self) -> &[OutputCount] {
        &self.outputs[..(self.n_outputs as usize).min(MAX_OUTPUTS)]
    }

    /// The decoded state.
    pub fn process_state(&self) -> Option<ProcessState> {
        ProcessState::from_code(self.state)
    }
}

/// The launcher's record of one supervised process.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("snapcell.ProcessStatus.v4")]
pub struct ProcessStatus {
    /// Name in the cell config.
    pub name: FixedStr<32>,
    /// OS process id (0 when not running).
    pub pid: u32,
    /// [`SupervisedState`] code.
    pub state: u32,
    /// Restarts so far.
    pub restarts: u32,
    /// 1 when a failure of this process puts the arm into safe stop.
    pub critical: u32,
    /// Milliseconds since the last heartbeat (u32::MAX: none yet).
    pub heartbeat_age_ms: u32,
    /// Model generation of the running instance (0 at start, +1 per hot swap).
    pub generation: u32,
    /// Work items the process reported.
    pub processed: u64,
    /// Faults the process reported.
    pub faults: u64,
    /// Why it last exited ("exit status 1", "killed by signal 9", ...).
    pub last_exit: FixedStr<96>,
    /// The process's own status line from its last heartbeat; while it is
    /// down (failed or refused), the launcher's account of why.
    pub detail: FixedStr<160>,
    /// Log lines the process dropped because its output did not take them
    /// (from its last heartbeat).
    pub log_dropped: u64,
    /// Another instance of this process that may publish for its role (0:
    /// none): a hot swap's successor while it runs beside this one, or the
    /// instance a swap replaced until it has exited.
    pub overlap_pid: u32,
    /// Valid entries in `inputs`.
    pub n_inputs: u32,
    /// What the process refused or lost of each topic it reads (from its
    /// last heartbeat).
    pub inputs: [InputCount; MAX_INPUTS],
    /// Valid entries in `outputs`.
    pub n_outputs: u32,
    /// Reserved, zero.
    pub reserved: u32,
    /// What the process sent, and failed to send, of each topic it writes
    /// (from its last heartbeat).
    pub outputs: [OutputCount; MAX_OUTPUTS],
}

impl ProcessStatus {
    /// The valid input counts.
    pub fn inputs(&self) -> &[InputCount] {
        &self.inputs[..(self.n_inputs as usize).min(MAX_INPUTS)]
    }

    /// The valid output counts.
    pub fn outputs(&self) -> &[OutputCount] {
        &self.outputs[..(self.n_outputs as usize).min(MAX_OUTPUTS)]
    }

    /// The decoded supervised state.
    pub fn supervised_state(&self) -> Option<SupervisedState> {
        SupervisedState::from_code(self.state)
    }
}

code_enum! {
    /// How a hot swap stands, in [`SwapStatus::outcome`].
    SwapOutcome {
        /// No swap was asked for.
        None = 0 => "none",
        /// The successor runs beside the old instance, not ready yet.
        InProgress = 1 => "in-progress",
        /// The successor took over; the old instance is stopping.
        TookOver = 2 => "took-over",
        /// The successor failed; the old instance runs on.
        Failed = 3 => "failed",
    }
}

/// The last hot swap of the cell.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
pub struct SwapStatus {
    /// The generation the swap started.
    pub generation: u32,
    /// [`SwapOutcome`] code.
    pub outcome: u32,
    /// The swapped process.
    pub process: FixedStr<32>,
    /// Why it failed (empty otherwise).
    pub reason: FixedStr<160>,
}

impl Default for SwapStatus {
    fn default() -> Self {
        Self {
            generation: 0,
            outcome: SwapOutcome::None.code(),
            process: FixedStr::empty(),
            reason: FixedStr::empty(),
        }
    }
}

impl SwapStatus {
    /// The decoded outcome.
    pub fn swap_outcome(&self) -> Option<SwapOutcome> {
        SwapOutcome::from_code(self.outcome)
    }
}

code_enum! {
    /// Where a lead-through demonstration stands, in [`DemoStatus::state`].
    DemoState {
        /// No demonstration was started.
        None = 0 => "none",
        /// Started: the hand is being read or planned; the arm is released
        /// and still.
        Preparing = 1 => "preparing",
        /// The arm follows the hand; every cycle's measured position is
        /// recorded.
        Recording = 2 => "recording",
        /// Ended; the writer thread stores it in the DMP library.
        Storing = 3 => "storing",
        /// Stored: `result` is the file.
        Stored = 4 => "stored",
        /// Failed or refused on the way (the hand, the buffer, a safe stop,
        /// the library): `result` says why; nothing was stored.
        Failed = 5 => "failed",
    }
}

code_enum! {
    /// Whether the cell formed the corrected DMP of a stored
    /// demonstration, in [`DemoStatus::correction_state`].
    CorrectionState {
        /// Not (yet) asked: no demonstration stored, or `--no-correct`.
        None = 0 => "none",
        /// Formed and stored: [`DemoStatus::dmp`] is its library entry.
        Formed = 1 => "formed",
        /// Not formed (no mark, no run before the demonstration, a failed
        /// solve, a name taken): [`DemoStatus::correction`] says why; the
        /// demonstration itself is stored.
        NotFormed = 2 => "not-formed",
    }
}

/// The lead-through state of robot-io (on `demo_status`, and in
/// [`CellStatus::demo`]).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.DemoStatus.v2")]
pub struct DemoStatus {
    /// Demo commands (start, mark, stop) robot-io has taken so far.
    pub commands_taken: u64,
    /// [`DemoState`] code.
    pub state: u32,
    /// 1 when the recording ended because its buffer was full
    /// (`robot.demo_max_s`).
    pub buffer_full: u32,
    /// The demonstration's name.
    pub name: FixedStr<64>,
    /// Rows recorded so far (one per cycle).
    pub rows: u64,
    /// The `seq` of the [`JointState`] recorded as row 0 (row k is state
    /// `first_seq + k`); 0 before recording.
    pub first_seq: u64,
    /// The mark's row (the separation point), -1 while there is none.
    pub mark_row: i64,
    /// Cycles in which the hand asked for more than the arm's limits
    /// (velocity, acceleration or position) and the arm was held at them.
    pub limited_cycles: u64,
    /// The first such cycle's row, -1 if none.
    pub first_limited_row: i64,
    /// The file the demonstration was stored in, or why it failed.
    pub result: FixedStr<256>,
    /// [`CorrectionState`] code: whether the corrected DMP was formed.
    pub correction_state: u32,
    /// M, the rows of the run kept by the correction (-1: none formed).
    pub retained_until: i64,
    /// The corrected DMP's library entry (empty unless formed).
    pub dmp: FixedStr<64>,
    /// The correction: its figures once formed, or why it was not.
    pub correction: FixedStr<256>,
}

impl Default for DemoStatus {
    fn default() -> Self {
        Self {
            commands_taken: 0,
            state: DemoState::None.code(),
            buffer_full: 0,
            name: FixedStr::empty(),
            rows: 0,
            first_seq: 0,
            mark_row: -1,
            limited_cycles: 0,
            first_limited_row: -1,
            result: FixedStr::empty(),
            correction_state: CorrectionState::None.code(),
            retained_until: -1,
            dmp: FixedStr::empty(),
            correction: FixedStr::empty(),
        }
    }
}

impl DemoStatus {
    /// The decoded state.
    pub fn demo_state(&self) -> Option<DemoState> {
        DemoState::from_code(self.state)
    }

    /// The decoded correction state.
    pub fn correction_state(&self) -> Option<CorrectionState> {
        CorrectionState::from_code(self.correction_state)
    }

    /// Whether a demonstration is under way (preparing or recording): a
    /// mark or stop applies to it, a start is refused.
    pub fn is_active(&self) -> bool {
        matches!(
            self.demo_state(),
            Some(DemoState::Preparing | DemoState::Recording)
        )
    }
}

code_enum! {
    /// Where one recording of the logger stands, in [`Recording::state`].
    RecordingState {
        /// An empty slot.
        None = 0 => "none",
        /// Being written (as `NAME.mcap.part`).
        Recording = 1 => "recording",
        /// The disk is full: the last part was closed at its last
        /// checkpoint; the logger looks for space and records on in the
        /// next part when there is some.
        DiskFull = 2 => "disk-full",
        /// Finished: every part renamed to its `.mcap` name.
        Done = 3 => "done",
        /// Failed (`reason` says why): what was written up to the last
        /// checkpoint is in the file named.
        Failed = 4 => "failed",
        /// Stopped: the writer finishes the file (its summary, a sync, the
        /// rename); done in a moment.
        Stopping = 5 => "stopping",
    }
}

/// Recordings a [`RecordingStatus`] lists (the newest; older ones are
/// dropped from the list, their files stay).
pub const MAX_RECORDINGS: usize = 8;

/// One recording of the logger.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.Recording.v1")]
pub struct Recording {
    /// Its name (the first part's file is `NAME.mcap`).
    pub name: FixedStr<64>,
    /// The file being written or last finished (absolute): `NAME.mcap.part`
    /// while recording, `NAME.mcap` (or its last part) once done.
    pub file: FixedStr<256>,
    /// [`RecordingState`] code.
    pub state: u32,
    /// Part files begun (1 unless it rolled over or met a full disk).
    pub parts: u32,
    /// Messages safely in its files (up to their last checkpoints).
    pub messages: u64,
    /// Bytes of its files (up to their last checkpoints).
    pub bytes: u64,
    /// Messages it received but could not keep (a full disk, a failure).
    pub lost: u64,
    /// Why it failed, or what went wrong on the way (empty if nothing).
    pub reason: FixedStr<160>,
}

impl Default for Recording {
    fn default() -> Self {
        Self {
            name: FixedStr::empty(),
            file: FixedStr::empty(),
            state: RecordingState::None.code(),
            parts: 0,
            messages: 0,
            bytes: 0,
            lost: 0,
            reason: FixedStr::empty(),
        }
    }
}

/// The longest recording name (bytes).
pub const MAX_RECORDING_NAME: usize = 64;

impl Recording {
    /// Checks a recording's name: 1 to [`MAX_RECORDING_NAME`] characters of
    /// `A-Z a-z 0-9 . _ -`, beginning with a letter or digit, and not
    /// ending in `.mcap` or `.part` (the logger adds `.mcap`). It is a
    /// plain file name: no `/`, no `..`, no hidden file.
    pub fn check_name(name: &str) -> Result<(), String> {
        if name.is_empty() || name.len() > MAX_RECORDING_NAME {
            return Err(format!(
                "recording name '{name}' is {} bytes long, out of range 1..={MAX_RECORDING_NAME}",
                name.len()
            ));
        }
        if let Some(c) = name
            .chars()
            .find(|c| !(c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-')))
        {
            return Err(format!(
                "recording name '{name}' has '{c}': a file name of A-Z a-z 0-9 . _ - only"
            ));
        }
        if !name.starts_with(|c: char| c.is_ascii_alphanumeric()) {
            return Err(format!(
                "recording name '{name}' must begin with a letter or digit"
            ));
        }
        for ext in [".mcap", ".part"] {
            if name.ends_with(ext) {
                return Err(format!(
                    "recording name '{name}' ends in '{ext}': give the name without it (the file is NAME.mcap)"
                ));
            }
        }
        Ok(())
    }

    /// The decoded state.
    pub fn recording_state(&self) -> Option<RecordingState> {
        RecordingState::from_code(self.state)
    }

    /// The state's name (`unknown(N)` for a code this build does not know).
    pub fn state_name(&self) -> String {
        self.recording_state()
            .map_or_else(|| format!("unknown({})", self.state), |s| s.to_string())
    }

    /// Whether it is still being written (recording, or waiting out a full
    /// disk): a `record stop` applies to it, a `record start` is refused.
    pub fn is_active(&self) -> bool {
        matches!(
            self.recording_state(),
            Some(RecordingState::Recording | RecordingState::DiskFull)
        )
    }
}

/// The logger's recordings (on `recording_status`, and in
/// [`CellStatus::recordings`]): the newest [`MAX_RECORDINGS`], oldest
/// first.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.RecordingStatus.v1")]
pub struct RecordingStatus {
    /// Record commands (start, stop) the logger has taken so far.
    pub commands_taken: u64,
    /// Recordings started in this run (including those dropped from the
    /// list).
    pub total: u32,
    /// Valid entries in `recordings`.
    pub n: u32,
    /// The recordings, oldest first.
    pub recordings: [Recording; MAX_RECORDINGS],
}

impl Default for RecordingStatus {
    fn default() -> Self {
        Self {
            commands_taken: 0,
            total: 0,
            n: 0,
            recordings: [Recording::default(); MAX_RECORDINGS],
        }
    }
}

impl RecordingStatus {
    /// The valid entries, oldest first.
    pub fn list(&self) -> &[Recording] {
        &self.recordings[..(self.n as usize).min(MAX_RECORDINGS)]
    }

    /// The recording being written, if one is.
    pub fn active(&self) -> Option<&Recording> {
        self.list().iter().find(|r| r.is_active())
    }

    /// The entry named `name`.
    pub fn get_mut(&mut self, name: &str) -> Option<&mut Recording> {
        let n = (self.n as usize).min(MAX_RECORDINGS);
        self.recordings[..n]
            .iter_mut()
            .find(|r| r.name.as_str() == name)
    }

    /// Adds `r` as the newest entry (dropping the oldest when the list is
    /// full); counts it in `total`.
    pub fn push(&mut self, r: Recording) {
        let n = (self.n as usize).min(MAX_RECORDINGS);
        if n == MAX_RECORDINGS {
            self.recordings.copy_within(1.., 0);
            self.recordings[MAX_RECORDINGS - 1] = r;
        } else {
            self.recordings[n] = r;
            self.n += 1;
        }
        self.total += 1;
    }
}

/// The state of the whole cell, published by the launcher.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.CellStatus.v7")]
pub struct CellStatus {
    /// Publication counter.
    pub seq: u64,
    /// When published (CLOCK_MONOTONIC, ns).
    pub stamp_ns: u64,
    /// [`CellMode`] code.
    pub mode: u32,
    /// Valid entries in `processes`.
    pub n_processes: u32,
    /// Launcher pid.
    pub launcher_pid: u32,
    /// Nodes seen in the instance that are neither the launcher, one of its
    /// processes nor a known client (`snapcell status`, `ctl`, the
    /// console): an alarm.
    pub unknown_nodes: u32,
    /// Samples the launcher refused because they came from a process it did
    /// not start for the topic's role (heartbeats, the arm's state, ...).
    pub foreign_samples: u64,
    /// How the last hot swap stands.
    pub last_swap: SwapStatus,
    /// One entry per configured process, in start order.
    pub processes: [ProcessStatus; MAX_PROCESSES],
    /// Log lines the launcher itself dropped because its output did not
    /// take them.
    pub launcher_log_dropped: u64,
    /// robot-io's lead-through demonstration (the newest), as it last said.
    pub demo: DemoStatus,
    /// The logger's recordings, as it last said (a recording the logger
    /// died in is marked failed by the launcher).
    pub recordings: RecordingStatus,
}

impl Default for CellStatus {
    fn default() -> Self {
        Self {
            seq: 0,
            stamp_ns: 0,
            mode: CellMode::Starting.code(),
            n_processes: 0,
            launcher_pid: 0,
            unknown_nodes: 0,
            foreign_samples: 0,
            last_swap: SwapStatus::default(),
            processes: [ProcessStatus::default(); MAX_PROCESSES],
            launcher_log_dropped: 0,
            demo: DemoStatus::default(),
            recordings: RecordingStatus::default(),
        }
    }
}

impl CellStatus {
    /// The decoded cell mode.
    pub fn cell_mode(&self) -> Option<CellMode> {
        CellMode::from_code(self.mode)
    }

    /// The valid process entries.
    pub fn processes(&self) -> &[ProcessStatus] {
        &self.processes[..(self.n_processes as usize).min(MAX_PROCESSES)]
    }
}

/// A text command to the running cell (`snapcell ctl ...`).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.CommandRequest.v1")]
pub struct CommandRequest {
    /// The command line, e.g. `status` or `stop`.
    pub line: FixedStr<256>,
}

/// The cell's answer to a [`CommandRequest`].
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.CommandResponse.v5")]
pub struct CommandResponse {
    /// 1 when the command was understood and carried out.
    pub ok: u32,
    /// The model generation a `swap` started (0 for every other command).
    pub generation: u32,
    /// A human-readable answer or error.
    pub message: FixedStr<1024>,
    /// The cell's state when answering.
    pub cell: CellStatus,
}

code_enum! {
    /// What a [`CellCommand`] asks for.
    CommandKind {
        /// Perturb the simulated arm: hold it for `args[0]` seconds.
        PerturbStop = 1 => "perturb-stop",
        /// Perturb the simulated arm: push it at `args[1]` for `args[0]` seconds.
        PerturbMove = 2 => "perturb-move",
        /// Queue the primitive in the DMP file `text`.
        DmpRun = 3 => "dmp-run",
        /// robot-io: release the arm to the operator and record a
        /// demonstration; `text` is the demonstration's name, a newline and
        /// the hand (see `robot_io::lead::HandSpec`).
        DemoStart = 4 => "demo-start",
        /// robot-io: the separation mark of the running demonstration, at
        /// the row recorded in the cycle it is taken.
        DemoMark = 5 => "demo-mark",
        /// robot-io: end the running demonstration and store it.
        DemoStop = 6 => "demo-stop",
        /// logger: start a recording; `text` is its name (checked by the
        /// launcher: a file name free in `logger.directory`).
        RecordStart = 7 => "record-start",
        /// logger: finish the running recording.
        RecordStop = 8 => "record-stop",
    }
}

/// A run-time command from the launcher to a process (robot-io, dmp),
/// already checked by the launcher.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.CellCommand.v2")]
pub struct CellCommand {
    /// Command counter of the launcher.
    pub seq: u64,
    /// [`CommandKind`] code.
    pub kind: u32,
    /// Joint mask (bit j = joint j; 0: all joints).
    pub joints: u32,
    /// Numeric arguments.
    pub args: [f64; 4],
    /// Text argument (a file path; the arguments of `demo start`, with
    /// what the launcher adds to them).
    pub text: FixedStr<512>,
}

impl CellCommand {
    /// The decoded kind.
    pub fn command_kind(&self) -> Option<CommandKind> {
        CommandKind::from_code(self.kind)
    }
}

/// Buckets of a [`LatencyHistogram`].
pub const LATENCY_BUCKETS: usize = 400;

/// The state→command latency distribution of robot-io, for plots:
/// `counts[i]` observations in `[i·bucket_ns, (i+1)·bucket_ns)`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("snapcell.LatencyHistogram.v1")]
pub struct LatencyHistogram {
    /// Width of a bucket (ns).
    pub bucket_ns: u64,
    /// Observations above the last bucket.
    pub overflow: u64,
    /// Counts per bucket.
    pub counts: [u32; LATENCY_BUCKETS],
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        Self {
            bucket_ns: 10_000,
            overflow: 0,
            counts: [0; LATENCY_BUCKETS],
        }
    }
}

impl LatencyHistogram {
    /// Records one duration.
    pub fn record(&mut self, ns: u64) {
        let i = (ns / self.bucket_ns.max(1)) as usize;
        match self.counts.get_mut(i) {
            Some(c) => *c = c.saturating_add(1),
            None => self.overflow += 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recording_names_are_plain_file_names() {
        for ok in ["press-1", "A.b_c", "2026-05-01T10-00-00Z"] {
            assert_eq!(Recording::check_name(ok), Ok(()), "{ok}");
        }
        let bad = |n: &str, why: &str| {
            let e = Recording::check_name(n).unwrap_err();
            assert!(e.contains(why), "{n}: {e}");
        };
        bad("", "0 bytes long");
        bad(&"x".repeat(65), "65 bytes long");
        bad("a/b", "has '/'");
        bad("../x", "has '/'");
        bad("a b", "has ' '");
        bad(".hidden", "must begin with a letter or digit");
        bad("-x", "must begin with a letter or digit");
        bad("run.mcap", "without it");
        bad("run.mcap.part", "without it");
    }

    #[test]
    fn the_recordings_list_keeps_the_newest() {
        let mut s = RecordingStatus::default();
        for i in 0..MAX_RECORDINGS + 3 {
            s.push(Recording {
                name: FixedStr::new(&format!("r{i}")),
                state: RecordingState::Done.code(),
                ..Recording::default()
            });
        }
        assert_eq!(s.total as usize, MAX_RECORDINGS + 3);
        assert_eq!(s.list().len(), MAX_RECORDINGS);
        assert_eq!(s.list()[0].name.as_str(), "r3");
        assert_eq!(s.list()[MAX_RECORDINGS - 1].name.as_str(), "r10");
        assert!(s.active().is_none());
        s.get_mut("r10").unwrap().state = RecordingState::DiskFull.code();
        assert_eq!(s.active().unwrap().name.as_str(), "r10");
        s.get_mut("r10").unwrap().state = RecordingState::Stopping.code();
        assert!(s.active().is_none(), "a stopping recording takes no stop");
    }
}
