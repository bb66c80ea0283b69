//! The supervision core: every rule of the launcher as a pure state
//! machine, `on(now, event) -> actions`.
//!
//! The core owns no process, port, clock or file. The shell
//! ([`crate::shell`]) turns the world into [`Event`]s (a child exited, a
//! heartbeat arrived, a tick of the clock, a command) and performs the
//! [`Action`]s the core answers with (spawn, signal, publish the status,
//! send a command to a process, answer a client, log). Time is the
//! milliseconds since the launcher started, handed in with every event, so
//! the unit tests drive the core with a fake clock.
//!
//! Where each rule lives:
//! - start order, readiness, start-up failure: [`lifecycle`] (`start_*`);
//! - restart policy and back-off, the restart budget, a refused input
//!   (exit status 2): [`crate::policy`], applied in [`restart`];
//! - criticality and safe stop, stall detection, hung processes,
//!   `ctl restart`, the cell mode: [`restart`];
//! - hand-over of resume data to a new instance: [`Core::handover_for`];
//! - make-before-break swap: [`swap`];
//! - commands: [`requests`];
//! - shutdown order and abort: [`lifecycle`] (`shutdown_*`, `abort`).

mod events;
mod lifecycle;
mod proc;
mod requests;
mod restart;
mod swap;
#[cfg(test)]
mod tests;

use runtime::config::{CellConfig, HandoverKind, Role};
use runtime::handover::{Handover, MotionHandover};
use shared_types::{
    CellMode, CellStatus, CommandKind, MAX_INPUTS, MAX_OUTPUTS, MotionStatus, ProcessState,
    RobotMode, SupervisedState, SwapStatus,
};

use crate::report::Event as LogEvent;

pub use events::{Action, Beat, Event, Slot};
pub use proc::{Proc, SwappedModel};
pub use requests::{MAX_QUEUED, Request};

/// Timeouts of the supervision, in milliseconds.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Timing {
    /// No heartbeat for this long: unresponsive.
    pub stall_ms: u64,
    /// No heartbeat for this long: hung, killed (its restart policy applies).
    pub hung_ms: u64,
    /// Spawned and not ready for this long: killed (a successor: given up).
    pub ready_ms: u64,
    /// The ordered shutdown waits this long for each process before SIGKILL.
    pub shutdown_ms: u64,
    /// The shutdown waits at most this long for the arm to come to rest.
    pub rest_ms: u64,
    /// A replaced instance may take this long to exit after SIGTERM.
    pub retire_ms: u64,
    /// How long to wait for a process to die after SIGKILL.
    pub kill_wait_ms: u64,
}

impl Timing {
    /// The timing of a cell config (and the launcher's fixed waits).
    pub fn of(cfg: &CellConfig) -> Self {
        Self {
            stall_ms: u64::from(cfg.cell.stall_timeout_ms),
            hung_ms: u64::from(cfg.cell.hung_timeout_ms()),
            ready_ms: u64::from(cfg.cell.ready_timeout_ms),
            shutdown_ms: u64::from(cfg.cell.shutdown_timeout_ms),
            rest_ms: 2000,
            retire_ms: 3000,
            kill_wait_ms: 5000,
        }
    }
}

/// Where the launcher is in the cell's life.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Nothing started yet.
    Idle,
    /// Starting process `index` (spawned at `since`).
    Starting {
        /// The process being started.
        index: usize,
        /// When it was spawned.
        since: u64,
    },
    /// The cell runs.
    Running,
    /// Waiting for the arm to rest before the processes are stopped.
    Resting {
        /// Since when.
        since: u64,
    },
    /// Waiting for instances a swap replaced.
    Retiring {
        /// Since when.
        since: u64,
    },
    /// Stopping process `index` (SIGTERM at `since`, SIGKILL at `killed`).
    Stopping {
        /// The process.
        index: usize,
        /// SIGTERM sent at.
        since: u64,
        /// SIGKILL sent at.
        killed: Option<u64>,
    },
    /// Killing everything (start-up failed).
    Aborting {
        /// Since when.
        since: u64,
    },
    /// Every process has ended (or was given up).
    Done,
}

/// Why the start-up failed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StartFailure {
    /// The process (or `cell`).
    pub process: String,
    /// Why.
    pub reason: String,
}

/// A command whose answer waits for [`Event::CommandSent`].
#[derive(Debug, Clone, PartialEq)]
struct PendingSend {
    line: String,
    ok: String,
    not_taken: String,
    /// A DMP file queued once the command is taken.
    queue: Option<String>,
    /// What was sent.
    kind: CommandKind,
    /// The name of a recording it starts.
    record: Option<String>,
}

/// The supervision state of a whole cell.
#[derive(Debug, Clone)]
pub struct Core {
    timing: Timing,
    joints: u32,
    /// The arm's velocity limit per joint (bounds `perturb move`).
    max_velocity: [f64; shared_types::MAX_JOINTS],
    /// The config runs a task sequence (a restarted generator resumes it).
    task_sequence: bool,
    /// The robot backend, when it measures no joint torques: the classifier
    /// decides nothing, and a model swap is refused (notes §38).
    no_torque: Option<runtime::config::Backend>,
    launcher_pid: u32,
    procs: Vec<Proc>,
    phase: Phase,
    mode: CellMode,
    status_seq: u64,
    foreign_samples: u64,
    unknown_nodes: u32,
    robot_mode: Option<RobotMode>,
    /// Primitives of the config's task sequence (0 unless `tasks` mode).
    tasks: u32,
    /// The running primitive (once a sequence ran), an index into the live
    /// dmp's list: the config's tasks, then its DMP files.
    primitive: Option<u32>,
    /// The DMP files queued by `dmp run` that wait or run (at most
    /// [`requests::MAX_QUEUED`]); the first `queue_done` files of the live
    /// dmp's list have finished and are no longer kept.
    queued: Vec<String>,
    queue_done: u32,
    /// The DMP files of the config's task sequence (absolute).
    task_files: Vec<Option<String>>,
    /// The file of the newest primitive that ran (a `demo start`'s
    /// correction names its library entry as the corrected DMP's parent).
    ran_file: Option<String>,
    last_swap: SwapStatus,
    stop_asked: Option<String>,
    fatal: Option<String>,
    start_failure: Option<StartFailure>,
    forced: bool,
    running_since: Option<u64>,
    pending: Option<PendingSend>,
    /// The newest motion status of dmp.
    motion_status: Option<MotionStatus>,
    /// robot-io's lead-through state, as it last said.
    demo: shared_types::DemoStatus,
    /// Demo commands robot-io has been sent (and the channel took).
    demo_sent: u64,
    /// Whether a demonstration is under way, counting commands sent that
    /// robot-io has not yet reported taking.
    demo_active: bool,
    /// The logger's recordings, as it last said (merged by name over its
    /// restarts; the launcher marks those a dead logger left as failed).
    recordings: shared_types::RecordingStatus,
    /// Record commands the logger has been sent (since it last started).
    record_sent: u64,
    /// Whether a recording is under way, counting a start the logger has
    /// not yet reported taking: its name.
    record_active: Option<String>,
    /// Recordings the logger died in (never shown as running again).
    died_in: Vec<String>,
    out: Vec<Action>,
    now: u64,
}

impl Core {
    /// The core of the cell `cfg`: its enabled processes in start order.
    pub fn new(cfg: &CellConfig, launcher_pid: u32) -> Self {
        let procs = cfg
            .start_order()
            .into_iter()
            .map(|name| {
                let pc = cfg.processes[&name].clone();
                Proc::new(name, pc)
            })
            .collect();
        Self {
            timing: Timing::of(cfg),
            joints: cfg.robot.joints,
            max_velocity: runtime::config::RobotSection::per_joint(
                &cfg.robot.max_velocity,
                cfg.robot.joints,
            ),
            task_sequence: cfg.dmp.mode == runtime::config::DmpMode::Tasks,
            no_torque: (!cfg.robot.backend.measures_torque()).then_some(cfg.robot.backend),
            launcher_pid,
            procs,
            phase: Phase::Idle,
            mode: CellMode::Starting,
            status_seq: 0,
            foreign_samples: 0,
            unknown_nodes: 0,
            robot_mode: None,
            tasks: if cfg.dmp.mode == runtime::config::DmpMode::Tasks {
                cfg.dmp.tasks.len() as u32
            } else {
                0
            },
            primitive: None,
            queued: Vec::new(),
            queue_done: 0,
            task_files: cfg
                .dmp
                .tasks
                .iter()
                .map(|t| t.file.as_ref().map(|f| f.display().to_string()))
                .collect(),
            ran_file: None,
            last_swap: SwapStatus::default(),
            stop_asked: None,
            fatal: None,
            start_failure: None,
            forced: false,
            running_since: None,
            pending: None,
            motion_status: None,
            demo: shared_types::DemoStatus::default(),
            demo_sent: 0,
            demo_active: false,
            recordings: shared_types::RecordingStatus::default(),
            record_sent: 0,
            record_active: None,
            died_in: Vec::new(),
            out: Vec::new(),
            now: 0,
        }
    }

    /// Overrides the timing (tests, benchmarks).
    pub fn set_timing(&mut self, timing: Timing) {
        self.timing = timing;
    }

    /// Handles `event` at `now` (ms since the launcher started) and returns
    /// what the shell must do, in order.
    pub fn on(&mut self, now: u64, event: Event<'_>) -> Vec<Action> {
        self.now = self.now.max(now);
        match event {
            Event::Start => self.start_begin(),
            Event::Tick => self.tick(),
            Event::Spawned { slot, pid } => self.spawned(slot, pid),
            Event::SpawnFailed { slot, error } => self.spawn_failed(slot, error),
            Event::Exited {
                pid,
                exit,
                cpu_s,
                said,
            } => self.exited(pid, exit, cpu_s, said),
            Event::Heartbeat(b) => self.heartbeat(&b),
            Event::Cpu { pid, cpu_s } => {
                if let Some(p) = self.procs.iter_mut().find(|p| p.pid == Some(pid)) {
                    p.cpu_live_s = cpu_s;
                }
            }
            Event::RobotMode(m) => self.robot_mode = Some(m),
            Event::Demo(d) => {
                self.demo = *d;
                if d.commands_taken >= self.demo_sent {
                    self.demo_active = d.is_active();
                }
            }
            Event::Reference { primitive, status } => {
                self.motion_status = status;
                if matches!(status, Some(MotionStatus::Executing | MotionStatus::Done)) {
                    self.primitive = Some(primitive);
                    // Files before the running primitive have finished.
                    while !self.queued.is_empty() && self.tasks + self.queue_done < primitive {
                        self.queued.remove(0);
                        self.queue_done += 1;
                    }
                    let file = if primitive < self.tasks {
                        self.task_files
                            .get(primitive as usize)
                            .and_then(Option::as_ref)
                    } else {
                        (primitive - self.tasks)
                            .checked_sub(self.queue_done)
                            .and_then(|i| self.queued.get(i as usize))
                    };
                    if let Some(f) = file {
                        self.ran_file = Some(f.clone());
                    }
                }
            }
            Event::Recordings(r) => self.recordings_said(&r),
            Event::Request { line, request } => self.request(line, request),
            Event::CommandSent { taken } => self.command_sent(taken),
            Event::StopRequested(why) => self.ask_stop(why),
            Event::Shutdown => self.shutdown_begin(),
            Event::Force => self.forced = true,
            Event::Intruders {
                foreign_samples,
                unknown_nodes,
            } => {
                self.foreign_samples = foreign_samples;
                self.unknown_nodes = unknown_nodes;
            }
            Event::Abort => self.abort(),
        }
        std::mem::take(&mut self.out)
    }

    /// One pass of the clock: restarts due, swaps, stalls, the mode, the
    /// phase's progress, and the status.
    fn tick(&mut self) {
        self.restart_due();
        self.advance_swaps();
        self.check_stalls();
        self.update_mode();
        match self.phase {
            Phase::Starting { .. } => self.start_progress(),
            Phase::Resting { .. } | Phase::Retiring { .. } | Phase::Stopping { .. } => {
                self.shutdown_progress()
            }
            Phase::Aborting { since } => self.abort_progress(since),
            Phase::Idle | Phase::Running | Phase::Done => {}
        }
        self.publish_status();
    }

    fn log(&mut self, process: &str, what: impl Into<String>) {
        self.out.push(Action::Log(LogEvent {
            t_ms: self.now,
            process: process.into(),
            what: what.into(),
        }));
    }

    fn set_mode(&mut self, mode: CellMode) {
        if self.mode != mode {
            self.mode = mode;
            self.log("cell", format!("mode {mode}"));
            self.publish_status();
        }
    }

    fn publish_status(&mut self) {
        self.status_seq += 1;
        let s = self.status();
        self.out.push(Action::PublishStatus(Box::new(s)));
    }

    fn signal(&mut self, pid: i32, signal: i32) {
        self.out.push(Action::Signal { pid, signal });
    }

    /// What a new instance of process `i` is handed: its generation, the
    /// swapped-in model, and (for a restarted generator of a sequence) the
    /// running primitive and the queued files.
    fn handover_for(&mut self, i: usize) -> Handover {
        let p = &self.procs[i];
        let mut h = Handover {
            generation: p.generation,
            ..Handover::default()
        };
        if p.cfg.handover.contains(&HandoverKind::Model) {
            h.model = p.model.as_ref().map(SwappedModel::handover);
        }
        // Where there is a sequence: the config's tasks or queued files (a
        // file queued but not started yet counts as index 0 of a sequence
        // of queued files when the generator was holding).
        let sequence = self.task_sequence || !self.queued.is_empty();
        let restart = !p.exits.is_empty();
        let generator = p.cfg.role == Role::Dmp;
        if p.cfg.handover.contains(&HandoverKind::Motion) && restart && sequence {
            // The new dmp's list: the config's tasks, then the files kept
            // (the finished ones are not handed on).
            let primitive = self.primitive.unwrap_or(0).saturating_sub(self.queue_done);
            let m = MotionHandover {
                primitive,
                queued: self.queued.clone(),
            };
            let name = p.name.clone();
            self.log(&name, format!("resuming at primitive {}", m.primitive + 1));
            h.motion = Some(m);
            self.primitive = self.primitive.map(|_| primitive);
            self.queue_done = 0;
        } else if generator && restart {
            // A dmp handed nothing starts its own list: the queue is gone.
            self.primitive = None;
            self.queued.clear();
            self.queue_done = 0;
        }
        h
    }

    fn spawn(&mut self, slot: Slot) {
        let handover = match slot {
            Slot::Main(i) => self.handover_for(i),
            Slot::Successor(i) => {
                let s = self.procs[i]
                    .successor
                    .as_ref()
                    .expect("a successor is set before it is spawned");
                Handover {
                    generation: s.generation,
                    model: Some(s.model.handover()),
                    motion: None,
                }
            }
        };
        self.out.push(Action::Spawn { slot, handover });
    }

    fn spawned(&mut self, slot: Slot, pid: i32) {
        let now = self.now;
        match slot {
            Slot::Main(i) => {
                let p = &mut self.procs[i];
                p.pid = Some(pid);
                p.state = SupervisedState::Starting;
                p.spawned_at = Some(now);
                p.last_hb = None;
                p.cpu_live_s = 0.0;
                p.killed_for = None;
                p.down_reason.clear();
                let name = p.name.clone();
                self.log(&name, format!("started, pid {pid}"));
            }
            Slot::Successor(i) => self.successor_spawned(i, pid),
        }
    }

    fn spawn_failed(&mut self, slot: Slot, error: String) {
        match slot {
            Slot::Main(i) => {
                let name = self.procs[i].name.clone();
                if matches!(self.phase, Phase::Starting { index, .. } if index == i) {
                    self.start_failed(&name, error);
                    return;
                }
                self.procs[i].state = SupervisedState::Failed;
                self.log(&name, format!("restart failed: {error}"));
                if self.procs[i].cfg.critical && self.fatal.is_none() {
                    self.fatal = Some(format!("critical process '{name}' cannot restart: {error}"));
                }
            }
            Slot::Successor(i) => self.successor_spawn_failed(i, error),
        }
    }

    fn heartbeat(&mut self, b: &Beat<'_>) {
        let now = self.now;
        let Some(i) = self.procs.iter().position(|p| p.name == b.name) else {
            return;
        };
        let p = &mut self.procs[i];
        if let Some(succ) = &mut p.successor
            && succ.pid.is_some_and(|pid| pid as u32 == b.pid)
        {
            // Ready once it has processed what the config asks (a
            // classifier: its window is full): the old generation decides
            // until the new one can.
            let need = p.cfg.swap.as_ref().map_or(0, |s| s.ready_after_processed);
            succ.ready |= matches!(b.state, Some(ProcessState::Ready | ProcessState::Running))
                && b.processed >= need;
            succ.detail = b.detail;
            succ.processed = b.processed;
            return;
        }
        if p.pid.map(|pid| pid as u32) != Some(b.pid) {
            return; // from a previous instance of the process
        }
        p.last_hb = Some(now);
        p.n_inputs = b.inputs.len().min(MAX_INPUTS) as u32;
        for (slot, c) in p.inputs.iter_mut().zip(b.inputs) {
            *slot = *c;
        }
        p.n_outputs = b.outputs.len().min(MAX_OUTPUTS) as u32;
        for (slot, c) in p.outputs.iter_mut().zip(b.outputs) {
            *slot = *c;
        }
        p.processed = b.processed;
        p.faults = b.faults;
        p.log_dropped = b.log_dropped;
        p.memory = *b.memory;
        p.detail = b.detail;
        let ready = matches!(
            b.state,
            Some(ProcessState::Ready | ProcessState::Running | ProcessState::Faulted)
        );
        // A process that runs on in a named fault (the logger on a full
        // disk) says so in its state; the report's events show when.
        let faulted = b.state == Some(ProcessState::Faulted);
        let fault_change = (faulted != p.faulted).then(|| {
            p.faulted = faulted;
            if faulted {
                format!("running in a fault: {}", b.detail)
            } else {
                format!("fault cleared: {}", b.detail)
            }
        });
        let what = match p.state {
            SupervisedState::Starting if ready => {
                p.state = SupervisedState::Running;
                let ms = now.saturating_sub(p.spawned_at.unwrap_or(now));
                Some(format!("ready after {ms} ms"))
            }
            SupervisedState::Unresponsive => {
                p.state = SupervisedState::Running;
                Some("responsive again".to_string())
            }
            _ => None,
        };
        let name = p.name.clone();
        for w in [what, fault_change].into_iter().flatten() {
            self.log(&name, w);
        }
    }

    fn ask_stop(&mut self, why: String) {
        if self.stop_asked.is_none() {
            self.log("cell", format!("stop requested ({why})"));
            self.stop_asked = Some(why);
        }
    }

    /// The cell status now.
    pub fn status(&self) -> CellStatus {
        let mut s = CellStatus {
            seq: self.status_seq,
            mode: self.mode.code(),
            n_processes: self.procs.len() as u32,
            launcher_pid: self.launcher_pid,
            unknown_nodes: self.unknown_nodes,
            foreign_samples: self.foreign_samples,
            last_swap: self.last_swap,
            demo: self.demo,
            recordings: self.recordings,
            ..CellStatus::default()
        };
        for (slot, p) in s.processes.iter_mut().zip(&self.procs) {
            *slot = p.status(self.now);
        }
        s
    }

    /// The logger's recordings, as the status lists them.
    pub fn recordings(&self) -> &shared_types::RecordingStatus {
        &self.recordings
    }

    /// The processes, in start order.
    pub fn procs(&self) -> &[Proc] {
        &self.procs
    }

    /// The index of the process named `name`.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.procs.iter().position(|p| p.name == name)
    }

    /// The process that has `role`.
    pub fn with_role(&self, role: Role) -> Option<&Proc> {
        self.procs.iter().find(|p| p.cfg.role == role)
    }

    /// Every pid the shell must reap: running instances, successors, and
    /// instances a swap replaced.
    pub fn live_pids(&self) -> Vec<i32> {
        self.procs.iter().flat_map(Proc::pids).collect()
    }

    /// The cell mode.
    pub fn mode(&self) -> CellMode {
        self.mode
    }

    /// Where the cell is in its life.
    pub fn phase(&self) -> Phase {
        self.phase
    }

    /// Why a stop was asked for, if it was.
    pub fn stop_asked(&self) -> Option<&str> {
        self.stop_asked.as_deref()
    }

    /// Why the cell cannot go on (a critical process failed for good).
    pub fn fatal(&self) -> Option<&str> {
        self.fatal.as_deref()
    }

    /// Why the start-up failed, once it has.
    pub fn start_failure(&self) -> Option<&StartFailure> {
        self.start_failure.as_ref()
    }

    /// When the start-up ended and the cell began to run (ms).
    pub fn running_since(&self) -> Option<u64> {
        self.running_since
    }

    /// The DMP files queued by `dmp run` that wait or run.
    pub fn queued(&self) -> &[String] {
        &self.queued
    }

    /// The newest primitive of the sequence that ran.
    pub fn primitive(&self) -> Option<u32> {
        self.primitive
    }

    /// Whether a primitive `dmp run` queues now starts at once from where
    /// the arm is (nothing queued or executing).
    pub fn starts_from_the_arm(&self) -> bool {
        // The live dmp's list: the config's tasks, the finished files, the
        // files kept (the last one that ran stays until the next starts).
        let len = self.tasks + self.queue_done + self.queued.len() as u32;
        let exhausted = match self.primitive {
            Some(p) => p + 1 == len,
            None => len == 0,
        };
        exhausted
            && self.pending.is_none()
            && self.motion_status != Some(shared_types::MotionStatus::Executing)
    }

    /// The DMP file of the newest primitive that ran (a task's or a `dmp
    /// run`'s), once one ran.
    pub fn ran_file(&self) -> Option<&str> {
        self.ran_file.as_deref()
    }

    /// How the last swap stands.
    pub fn last_swap(&self) -> &SwapStatus {
        &self.last_swap
    }
}
