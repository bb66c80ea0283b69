//! Who may publish into a topic a process reads.
//!
//! Every topic of the cell allows several publishers (a restarted process
//! overlaps its predecessor, a hot swap runs two classifiers), so iceoryx2
//! lets any process of the same user publish into it. A consumer therefore
//! takes a sample only from the process the launcher started for the
//! topic's [`Source`]: each sample's header names the node that sent it,
//! and a node id carries its process id. The launcher is this process's
//! parent (the launcher checks that at spawn); the pids of the other
//! processes come from the launcher's [`CellStatus`], itself taken from the
//! launcher's pid only. Everything else is refused and counted per topic
//! ([`InputCounters`]), and each process reports its counts in its heartbeat.

use core::cell::{Cell, RefCell};

use cell_config::{CellConfig, Role};
use shared_types::{CellStatus, FixedStr, InputCount, OutputCount};

use crate::ipc::Sub;

/// Who may publish into a topic, as a consumer declares it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// Any process (a display that trusts nothing it shows).
    Any,
    /// The launcher of the cell (cell status, cell commands).
    Launcher,
    /// The process the launcher started for this role (and a hot swap's
    /// successor while it runs beside it).
    Role(Role),
}

/// What one consumer took, refused and lost of one topic.
#[derive(Debug)]
pub struct InputCounters {
    topic: &'static str,
    accepted: Cell<u64>,
    foreign: Cell<u64>,
    dropped: Cell<u64>,
    last_foreign_pid: Cell<u32>,
    receive_errors: Cell<u32>,
}

impl InputCounters {
    /// Fresh counters of `topic`.
    pub fn new(topic: &'static str) -> Self {
        Self {
            topic,
            accepted: Cell::new(0),
            foreign: Cell::new(0),
            dropped: Cell::new(0),
            last_foreign_pid: Cell::new(0),
            receive_errors: Cell::new(0),
        }
    }

    /// The topic's name.
    pub fn topic(&self) -> &'static str {
        self.topic
    }

    /// Samples accepted.
    pub fn accepted(&self) -> u64 {
        self.accepted.get()
    }

    /// Samples refused for their publisher.
    pub fn foreign(&self) -> u64 {
        self.foreign.get()
    }

    /// Samples lost before they could be taken (gaps in a sequence).
    pub fn dropped(&self) -> u64 {
        self.dropped.get()
    }

    /// The pid of the last refused publisher (0: none).
    pub fn last_foreign_pid(&self) -> u32 {
        self.last_foreign_pid.get()
    }

    pub(crate) fn on_accepted(&self) {
        self.accepted.set(self.accepted.get() + 1);
    }

    pub(crate) fn on_foreign(&self, pid: u32) {
        self.foreign.set(self.foreign.get() + 1);
        self.last_foreign_pid.set(pid);
    }

    pub(crate) fn on_dropped(&self, n: u64) {
        self.dropped.set(self.dropped.get() + n);
    }

    /// Receives that failed.
    pub fn receive_errors(&self) -> u32 {
        self.receive_errors.get()
    }

    pub(crate) fn on_receive_error(&self) {
        self.receive_errors
            .set(self.receive_errors.get().saturating_add(1));
    }

    /// The counts as they travel in a heartbeat.
    pub fn to_wire(&self) -> InputCount {
        InputCount {
            topic: FixedStr::new(self.topic),
            accepted: self.accepted(),
            foreign: self.foreign(),
            dropped: self.dropped(),
            last_foreign_pid: self.last_foreign_pid(),
            receive_errors: self.receive_errors(),
        }
    }
}

/// What one publisher of a process sent of its topic, and failed to send
/// (shared by the [`crate::ipc::Pub`] and the heartbeats that report it).
#[derive(Debug)]
pub struct OutputCounters {
    topic: &'static str,
    sent: Cell<u64>,
    failed: Cell<u64>,
}

impl OutputCounters {
    /// Fresh counters of `topic`.
    pub fn new(topic: &'static str) -> Self {
        Self {
            topic,
            sent: Cell::new(0),
            failed: Cell::new(0),
        }
    }

    /// The topic's name.
    pub fn topic(&self) -> &'static str {
        self.topic
    }

    /// Samples sent.
    pub fn sent(&self) -> u64 {
        self.sent.get()
    }

    /// Sends that failed.
    pub fn failed(&self) -> u64 {
        self.failed.get()
    }

    pub(crate) fn on_sent(&self) {
        self.sent.set(self.sent.get() + 1);
    }

    pub(crate) fn on_failed(&self) {
        self.failed.set(self.failed.get() + 1);
    }

    /// The counts as they travel in a heartbeat.
    pub fn to_wire(&self) -> OutputCount {
        OutputCount {
            topic: FixedStr::new(self.topic),
            sent: self.sent(),
            failed: self.failed(),
        }
    }
}

/// The most pids the table holds (a process and a successor per slot).
const MAX_PEERS: usize = 2 * shared_types::MAX_PROCESSES;

/// The processes the launcher started, by role, from its newest
/// [`CellStatus`]; refreshed whenever a sample comes from a pid it does not
/// know (a process restarted since), so a new peer is trusted as soon as the
/// launcher has said so, without a start-up race.
pub struct Peers {
    launcher: u32,
    status: Sub<CellStatus>,
    /// Process names of the config with their roles.
    roles: Vec<(String, Role)>,
    /// (role, pid) of every running instance; capacity fixed at start, so a
    /// refresh never allocates.
    pids: RefCell<Vec<(Role, u32)>>,
    newest: RefCell<Option<Box<CellStatus>>>,
    fresh: Cell<bool>,
    statuses: Cell<u64>,
}

impl core::fmt::Debug for Peers {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "Peers(launcher {}, {:?})",
            self.launcher,
            self.pids.borrow()
        )
    }
}

impl Peers {
    /// The table of a process whose launcher is `launcher` (its parent),
    /// reading the launcher's status from `status`.
    pub fn new(launcher: u32, status: Sub<CellStatus>, config: &CellConfig) -> Self {
        let roles = config
            .processes
            .iter()
            .map(|(name, p)| (name.clone(), p.role))
            .collect();
        Self {
            launcher,
            status,
            roles,
            pids: RefCell::new(Vec::with_capacity(MAX_PEERS)),
            newest: RefCell::new(None),
            fresh: Cell::new(false),
            statuses: Cell::new(0),
        }
    }

    /// The launcher's pid.
    pub fn launcher(&self) -> u32 {
        self.launcher
    }

    /// The pid the launcher started for `role` (its current instance).
    pub fn pid_of(&self, role: Role) -> Option<u32> {
        self.pids
            .borrow()
            .iter()
            .find(|(r, _)| *r == role)
            .map(|(_, p)| *p)
    }

    /// Whether `pid` is an instance the launcher started for `role`, by the
    /// table as it stands (no refresh: cheap enough for every cycle).
    pub fn is_role(&self, role: Role, pid: u32) -> bool {
        self.knows(Source::Role(role), pid)
    }

    /// Whether `pid` may publish for `source`, by the table as it stands.
    fn knows(&self, source: Source, pid: u32) -> bool {
        match source {
            Source::Any => true,
            Source::Launcher => pid == self.launcher,
            Source::Role(role) => self
                .pids
                .borrow()
                .iter()
                .any(|(r, p)| *r == role && *p == pid),
        }
    }

    /// Whether `pid` may publish for `source`; an unknown pid first makes
    /// the table take the launcher's newest status.
    pub fn admits(&self, source: Source, pid: u32) -> bool {
        if self.knows(source, pid) {
            return true;
        }
        if matches!(source, Source::Role(_)) && self.refresh() {
            return self.knows(source, pid);
        }
        false
    }

    /// Takes the launcher's newest status, if one came; true if it did.
    pub fn refresh(&self) -> bool {
        let Some(status) = self.status.latest() else {
            return false;
        };
        {
            let mut pids = self.pids.borrow_mut();
            pids.clear();
            for p in status.processes() {
                let Some(role) = self
                    .roles
                    .iter()
                    .find(|(n, _)| n == p.name.as_str())
                    .map(|(_, r)| *r)
                else {
                    continue;
                };
                for pid in [p.pid, p.overlap_pid] {
                    if pid != 0 && pids.len() < pids.capacity() {
                        pids.push((role, pid));
                    }
                }
            }
        }
        let mut newest = self.newest.borrow_mut();
        match newest.as_mut() {
            Some(b) => **b = status,
            None => *newest = Some(Box::new(status)),
        }
        self.fresh.set(true);
        self.statuses.set(self.statuses.get() + 1);
        true
    }

    /// The launcher's newest status if one came since the last call (taking
    /// what has arrived first): what robot-io's status watch needs.
    pub fn poll(&self) -> Option<CellStatus> {
        self.refresh();
        if !self.fresh.replace(false) {
            return None;
        }
        self.newest.borrow().as_deref().copied()
    }

    /// The cell's mode in the newest status taken so far (no copy of it).
    pub fn newest_mode(&self) -> Option<shared_types::CellMode> {
        self.newest.borrow().as_ref().and_then(|s| s.cell_mode())
    }

    /// The newest status taken so far.
    pub fn newest(&self) -> Option<CellStatus> {
        self.newest.borrow().as_deref().copied()
    }

    /// The cell-status subscriber's counts (samples refused for not coming
    /// from the launcher among them).
    pub fn status_counters(&self) -> &std::rc::Rc<InputCounters> {
        self.status.counters()
    }
}

/// The launcher of this process: its parent, which the launcher checks at
/// spawn (a child whose parent changed before it ran exits at once).
pub fn launcher_pid() -> u32 {
    // SAFETY: plain syscall.
    unsafe { libc::getppid() as u32 }
}

/// One consumer's counts of one topic, as `snapcell status --json` and the
/// run report show them.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct InputSummary {
    /// The topic.
    pub topic: String,
    /// Samples accepted.
    pub accepted: u64,
    /// Samples refused for their publisher.
    pub foreign: u64,
    /// Samples lost before they could be taken.
    pub dropped: u64,
    /// The pid of the last refused publisher (0: none).
    pub last_foreign_pid: u32,
    /// Receives that failed.
    #[serde(default)]
    pub receive_errors: u32,
}

impl From<&InputCount> for InputSummary {
    fn from(c: &InputCount) -> Self {
        Self {
            topic: c.topic.to_string(),
            accepted: c.accepted,
            foreign: c.foreign,
            dropped: c.dropped,
            last_foreign_pid: c.last_foreign_pid,
            receive_errors: c.receive_errors,
        }
    }
}

/// The summaries of `inputs`.
pub fn summaries(inputs: &[InputCount]) -> Vec<InputSummary> {
    inputs.iter().map(InputSummary::from).collect()
}

/// One publisher's counts of one topic, as `snapcell status --json` and the
/// run report show them.
#[derive(Debug, Clone, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct OutputSummary {
    /// The topic.
    pub topic: String,
    /// Samples sent.
    pub sent: u64,
    /// Sends that failed: samples that never left the process.
    pub failed: u64,
}

impl From<&OutputCount> for OutputSummary {
    fn from(c: &OutputCount) -> Self {
        Self {
            topic: c.topic.to_string(),
            sent: c.sent,
            failed: c.failed,
        }
    }
}

/// The summaries of `outputs`.
pub fn output_summaries(outputs: &[OutputCount]) -> Vec<OutputSummary> {
    outputs.iter().map(OutputSummary::from).collect()
}
