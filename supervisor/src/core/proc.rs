//! The core's record of one supervised process.

use runtime::config::ProcessConfig;
use runtime::handover::ModelHandover;
use shared_types::{
    FixedStr, InputCount, MAX_INPUTS, MAX_OUTPUTS, OutputCount, ProcessStatus, SupervisedState,
};

use crate::policy::RestartTracker;

/// A swapped-in model: its file and the text the launcher checked.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SwappedModel {
    /// Absolute path.
    pub path: String,
    /// Its text as checked.
    pub text: String,
}

impl SwappedModel {
    pub(super) fn handover(&self) -> ModelHandover {
        ModelHandover {
            path: self.path.clone(),
            text: self.text.clone(),
        }
    }
}

/// The new instance of a process being hot-swapped in.
#[derive(Debug, Clone)]
pub(super) struct Successor {
    /// Its pid, once spawned.
    pub pid: Option<i32>,
    pub model: SwappedModel,
    pub generation: u32,
    pub spawned_at: u64,
    /// Reported ready and processed what the config's `swap` asks.
    pub ready: bool,
    /// What its last heartbeat said (shown once it has taken over).
    pub detail: FixedStr<160>,
    pub processed: u64,
}

/// An instance a swap replaced or gave up on, until it has exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Retiring {
    pub pid: i32,
    pub since: u64,
    pub killed: bool,
}

/// One supervised process.
#[derive(Debug, Clone)]
pub struct Proc {
    /// Its name in the config.
    pub name: String,
    /// Its config section.
    pub cfg: ProcessConfig,
    /// The running instance's pid.
    pub pid: Option<i32>,
    /// Supervised state.
    pub state: SupervisedState,
    pub(super) tracker: RestartTracker,
    /// Restarts so far.
    pub restarts: u32,
    /// Every exit so far.
    pub exits: Vec<String>,
    /// Why it last exited.
    pub last_exit: String,
    pub(super) restart_at: Option<u64>,
    pub(super) spawned_at: Option<u64>,
    pub(super) last_hb: Option<u64>,
    /// Why the launcher sent this instance SIGKILL (not ready in time, hung).
    pub(super) killed_for: Option<String>,
    /// Why it is down (failed or refused), for the status.
    pub down_reason: String,
    /// Work items it reported.
    pub processed: u64,
    /// Faults it reported.
    pub faults: u64,
    /// Log lines it reported dropped (its output did not take them).
    pub log_dropped: u64,
    /// What its last heartbeat said of its memory and its cycle thread's
    /// allocations after start-up.
    pub memory: shared_types::MemoryWatch,
    /// Its last status line.
    pub detail: FixedStr<160>,
    /// Valid entries of `inputs`.
    pub n_inputs: u32,
    /// What its last heartbeat said it refused or lost, per topic it reads.
    pub inputs: [InputCount; MAX_INPUTS],
    /// Valid entries of `outputs`.
    pub n_outputs: u32,
    /// What its last heartbeat said it sent and failed to send, per topic.
    pub outputs: [OutputCount; MAX_OUTPUTS],
    /// Whether its last heartbeat said it runs in a named fault (the
    /// logger with a full disk): entering and leaving it are events.
    pub(super) faulted: bool,
    /// CPU time of instances that ended (s).
    pub cpu_done_s: f64,
    /// CPU time of the running instance so far (s).
    pub cpu_live_s: f64,
    /// Times it was found unresponsive.
    pub unresponsive: u32,
    /// Model generation (0 at start, +1 per hot swap).
    pub generation: u32,
    /// The swapped-in model a restart must run again.
    pub model: Option<SwappedModel>,
    pub(super) successor: Option<Successor>,
    pub(super) retiring: Vec<Retiring>,
}

impl Proc {
    pub(super) fn new(name: String, cfg: ProcessConfig) -> Self {
        Self {
            tracker: RestartTracker::new(&cfg),
            name,
            cfg,
            pid: None,
            state: SupervisedState::Pending,
            restarts: 0,
            exits: Vec::new(),
            last_exit: String::new(),
            restart_at: None,
            spawned_at: None,
            last_hb: None,
            killed_for: None,
            down_reason: String::new(),
            processed: 0,
            faults: 0,
            log_dropped: 0,
            memory: Default::default(),
            detail: FixedStr::empty(),
            n_inputs: 0,
            inputs: [InputCount::default(); MAX_INPUTS],
            n_outputs: 0,
            outputs: [OutputCount::default(); MAX_OUTPUTS],
            faulted: false,
            cpu_done_s: 0.0,
            cpu_live_s: 0.0,
            unresponsive: 0,
            generation: 0,
            model: None,
            successor: None,
            retiring: Vec::new(),
        }
    }

    /// Whether an instance runs.
    pub fn alive(&self) -> bool {
        self.pid.is_some()
    }

    /// Whether a swap is under way: a successor, or an instance it replaced
    /// that has not exited yet.
    pub fn swapping(&self) -> bool {
        self.successor.is_some() || !self.retiring.is_empty()
    }

    /// Every pid of this process that may still need reaping.
    pub fn pids(&self) -> impl Iterator<Item = i32> + '_ {
        self.pid
            .into_iter()
            .chain(self.successor.as_ref().and_then(|s| s.pid))
            .chain(self.retiring.iter().map(|r| r.pid))
    }

    /// CPU time of all its instances so far (s).
    pub fn cpu_s(&self) -> f64 {
        self.cpu_done_s + self.cpu_live_s
    }

    pub(super) fn status(&self, now: u64) -> ProcessStatus {
        ProcessStatus {
            name: FixedStr::new(&self.name),
            pid: self.pid.map_or(0, |p| p as u32),
            state: self.state.code(),
            restarts: self.restarts,
            critical: u32::from(self.cfg.critical),
            heartbeat_age_ms: self.last_hb.map_or(u32::MAX, |t| {
                now.saturating_sub(t).min(u64::from(u32::MAX - 1)) as u32
            }),
            generation: self.generation,
            processed: self.processed,
            faults: self.faults,
            log_dropped: self.log_dropped,
            last_exit: FixedStr::new(&self.last_exit),
            overlap_pid: self
                .successor
                .as_ref()
                .and_then(|s| s.pid)
                .or_else(|| self.retiring.last().map(|r| r.pid))
                .map_or(0, |p| p as u32),
            n_inputs: self.n_inputs,
            inputs: self.inputs,
            n_outputs: self.n_outputs,
            reserved: 0,
            outputs: self.outputs,
            detail: if self.down_reason.is_empty() {
                self.detail
            } else {
                FixedStr::new(&self.down_reason)
            },
        }
    }
}
