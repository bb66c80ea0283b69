//! What the core hears ([`Event`]) and what it asks of the shell
//! ([`Action`]).

use runtime::handover::Handover;
use shared_types::{
    CellStatus, CommandKind, CommandResponse, FixedStr, InputCount, MotionStatus, OutputCount,
    ProcessState, RobotMode,
};

use super::Request;
use crate::policy::ExitKind;
use crate::report::Event as LogEvent;

/// Which instance of a process an event or action is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Slot {
    /// The process's running instance (start, restart).
    Main(usize),
    /// The successor of a hot swap.
    Successor(usize),
}

impl Slot {
    /// The process index.
    pub fn index(self) -> usize {
        match self {
            Slot::Main(i) | Slot::Successor(i) => i,
        }
    }
}

/// A heartbeat, as the core needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Beat<'a> {
    /// The process name it carries.
    pub name: &'a str,
    /// The sender's pid.
    pub pid: u32,
    /// Its state.
    pub state: Option<ProcessState>,
    /// Work items processed.
    pub processed: u64,
    /// Faults counted.
    pub faults: u64,
    /// Its status line.
    pub detail: FixedStr<160>,
    /// What it refused or lost of each topic it reads.
    pub inputs: &'a [InputCount],
    /// What it sent and failed to send of each topic it writes.
    pub outputs: &'a [OutputCount],
    /// Log lines it dropped because its output did not take them.
    pub log_dropped: u64,
    /// Its memory and its cycle thread's allocations after start-up.
    pub memory: &'a shared_types::MemoryWatch,
}

/// What happened in the world.
#[derive(Debug, Clone, PartialEq)]
pub enum Event<'a> {
    /// Begin the start-up (the first process is spawned).
    Start,
    /// The supervision clock ticked (every 10 ms in the shell).
    Tick,
    /// A spawn asked for by [`Action::Spawn`] worked.
    Spawned {
        /// The instance.
        slot: Slot,
        /// Its pid.
        pid: i32,
    },
    /// A spawn asked for by [`Action::Spawn`] failed.
    SpawnFailed {
        /// The instance.
        slot: Slot,
        /// Why.
        error: String,
    },
    /// A child was reaped.
    Exited {
        /// Its pid.
        pid: i32,
        /// How it ended.
        exit: ExitKind,
        /// CPU time it used (s).
        cpu_s: f64,
        /// What it said on its way out (its exit note; empty if nothing).
        said: &'a str,
    },
    /// A heartbeat arrived.
    Heartbeat(Beat<'a>),
    /// The CPU time a running child has used so far (s).
    Cpu {
        /// Its pid.
        pid: i32,
        /// CPU time (s).
        cpu_s: f64,
    },
    /// The robot's mode from its newest joint state.
    RobotMode(RobotMode),
    /// The motion generator's newest reference: which primitive, doing what.
    Reference {
        /// Primitive index.
        primitive: u32,
        /// Its status.
        status: Option<MotionStatus>,
    },
    /// robot-io's lead-through state (its newest).
    Demo(Box<shared_types::DemoStatus>),
    /// The logger's recordings (its newest status).
    Recordings(Box<shared_types::RecordingStatus>),
    /// A client's command, parsed and its files read by the shell.
    Request {
        /// The command line as received.
        line: &'a str,
        /// What it asks.
        request: Request,
    },
    /// Whether the command of the last [`Action::SendCommand`] reached a receiver.
    CommandSent {
        /// Taken by at least one receiver.
        taken: bool,
    },
    /// A stop is asked for (signal, duration elapsed).
    StopRequested(String),
    /// Begin the ordered shutdown.
    Shutdown,
    /// A second Ctrl-C: stop waiting during the shutdown.
    Force,
    /// What the shell found of processes it did not start (totals so far):
    /// samples refused for their publisher, and unknown nodes now in the
    /// instance.
    Intruders {
        /// Samples refused by the launcher for their publisher.
        foreign_samples: u64,
        /// Nodes in the instance that are not the cell's nor a known client's.
        unknown_nodes: u32,
    },
    /// Kill everything now (start-up failed).
    Abort,
}

/// What the shell must do.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Start an instance of process `slot.index()`, handing it `handover`;
    /// answer with [`Event::Spawned`] or [`Event::SpawnFailed`].
    Spawn {
        /// The instance.
        slot: Slot,
        /// What it is handed.
        handover: Handover,
    },
    /// Send `signal` to the process group of `pid`.
    Signal {
        /// The child.
        pid: i32,
        /// The signal (`libc::SIGTERM`, ...).
        signal: i32,
    },
    /// Publish the cell status (the shell stamps it).
    PublishStatus(Box<CellStatus>),
    /// Send a command to the cell's processes; answer with
    /// [`Event::CommandSent`].
    SendCommand {
        /// What.
        kind: CommandKind,
        /// Joint mask.
        joints: u32,
        /// Arguments.
        args: [f64; 4],
        /// Text argument (a file).
        text: String,
    },
    /// Answer the client's command.
    Answer(Box<CommandResponse>),
    /// Log (and record in the report).
    Log(LogEvent),
    /// Remove what dead nodes of the instance left (after an exit of the
    /// named process).
    RemoveStale(String),
}
