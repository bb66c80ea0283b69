//! The process SDK: start-up, heartbeat and readiness, the event-driven
//! cycle loop, shutdown.
//!
//! A process is a pure core plus a short `main`:
//!
//! ```no_run
//! use runtime::process::{Flow, ProcessContext, Wake};
//! use shared_types::services::{JOINT_STATE, SNAP_DETECTION};
//!
//! fn main() -> std::process::ExitCode {
//!     runtime::process::main("my-detector", |ctx| {
//!         let states = ctx.node().subscriber(JOINT_STATE)?;
//!         ctx.ready();
//!         ctx.run(&[&states], |ctx, wake| {
//!             if wake == Wake::Input {
//!                 if let Some(s) = states.latest() {
//!                     ctx.processed(1);
//!                     let _ = s; // step the core here
//!                 }
//!             }
//!             Flow::Continue
//!         })
//!     })
//! }
//! ```

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use iceoryx2::prelude::*;
use std::rc::Rc;

use shared_types::services::{CELL_STATUS, HEARTBEAT};
use shared_types::{
    CellMode, FixedStr, Heartbeat, InputCount, MAX_INPUTS, MAX_OUTPUTS, MemoryWatch, OutputCount,
    ProcessState, Topic,
};

use crate::clock::monotonic_ns;
use crate::config::{CellConfig, ConfigError};
use crate::handover::Handover;
use crate::ipc::{CellNode, IpcError, Pub, Sub, Trigger};
use crate::path_memory;
use crate::rt::{self, RealtimeGrant};
use crate::signals;
use crate::trust::{self, InputCounters, OutputCounters, Peers, Source};

/// Environment variable through which the launcher hands every child the
/// validated config (TOML text), so a restarted child runs with the same
/// config as its first start even if the file changed since.
pub const CONFIG_ENV: &str = "SNAPCELL_CONFIG_TOML";

/// Exit status for usage and config errors.
pub const EXIT_USAGE: u8 = 2;

/// Work items a process processes after the cell's start-up ended (the
/// launcher's status says the cell is no longer starting) before the
/// allocation watch is armed on its cycle thread: 1 s of the 250 Hz path,
/// time for every connection of the start-up to be set up.
pub const WATCH_ARM_AFTER: u64 = 250;

/// The environment variable that names a descriptor (a pipe the launcher
/// reads once the process has been reaped) on which a process that ends
/// with an error leaves one line saying why: the launcher shows it as the
/// reason the process is down. Works for any program: `echo "why"
/// >&$SNAPCELL_EXIT_NOTE_FD; exit 2`.
pub const EXIT_NOTE_FD_ENV: &str = "SNAPCELL_EXIT_NOTE_FD";

/// The most of an exit note the launcher reads (bytes).
pub const MAX_EXIT_NOTE: usize = 1024;

/// Leaves `why` (cut to [`MAX_EXIT_NOTE`] bytes) on the descriptor
/// [`EXIT_NOTE_FD_ENV`] names, if the launcher gave one, and closes it.
/// Never blocks: one short write to an empty pipe.
pub fn leave_exit_note(why: &str) {
    let Some(fd) = std::env::var(EXIT_NOTE_FD_ENV)
        .ok()
        .and_then(|n| n.trim().parse::<i32>().ok())
    else {
        return;
    };
    let mut end = why.len().min(MAX_EXIT_NOTE);
    while !why.is_char_boundary(end) {
        end -= 1;
    }
    // SAFETY: a write of a valid buffer to a descriptor handed to this
    // process for it, then its close; a wrong number fails harmlessly
    // (EBADF) or writes to a pipe the launcher reads.
    unsafe {
        libc::write(fd, why.as_ptr().cast(), end);
        libc::close(fd);
    }
}

/// The subcommand by which one executable runs a built-in process:
/// `snapcell process ROLE [ARGS...]` runs ROLE's program in that process,
/// with `ARGS` as its own arguments. [`ProcessArgs::from_argv`] skips a
/// leading `process ROLE` pair, so a program reads the same arguments
/// whether it runs as its own executable (`snapcell-dmp --name dmp`) or
/// inside `snapcell` (`snapcell process dmp --name dmp`).
pub const BUILTIN_SUBCOMMAND: &str = "process";

/// Errors of a process's start-up or loop.
#[derive(Debug, thiserror::Error)]
pub enum ProcessError {
    /// Bad command line.
    #[error("{0}")]
    Usage(String),
    /// Bad config.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A bad input file named by the config (a DMP or model file).
    #[error("{0}")]
    BadInput(String),
    /// Transport failure.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The wait set failed.
    #[error("event loop of '{process}': {reason}")]
    Loop {
        /// Process name.
        process: String,
        /// What failed.
        reason: String,
    },
    /// Anything else, with context.
    #[error("{0}")]
    Other(String),
}

impl ProcessError {
    /// The exit status this error maps to (2 for usage and config errors).
    pub fn exit_code(&self) -> ExitCode {
        match self {
            ProcessError::Usage(_) | ProcessError::Config(_) | ProcessError::BadInput(_) => {
                ExitCode::from(EXIT_USAGE)
            }
            _ => ExitCode::from(1),
        }
    }
}

/// Why the cycle loop woke the handler.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// A trigger topic has new data.
    Input,
    /// The periodic tick (the heartbeat period) elapsed.
    Tick,
}

/// What the handler wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep running.
    Continue,
    /// Leave the loop (clean exit).
    Stop,
}

/// Command-line arguments every process understands.
#[derive(Debug, Clone, Default)]
pub struct ProcessArgs {
    /// Process name (as in the config's `[processes.<name>]`).
    pub name: Option<String>,
    /// Instance name override.
    pub instance: Option<String>,
    /// Config file (when not started by the launcher).
    pub config: Option<PathBuf>,
    /// Remaining arguments for the process itself.
    pub rest: Vec<String>,
}

impl ProcessArgs {
    /// Parses a whole command line, `argv[0]` included: skips the program
    /// name and a leading [`BUILTIN_SUBCOMMAND`] pair (`process ROLE`),
    /// then [`ProcessArgs::parse`]s the rest.
    pub fn from_argv(argv: impl IntoIterator<Item = String>) -> Result<Self, ProcessError> {
        let mut it = argv.into_iter().skip(1).peekable();
        if it.peek().map(String::as_str) == Some(BUILTIN_SUBCOMMAND) {
            it.next();
            it.next();
        }
        Self::parse(it)
    }

    /// Parses `--name N`, `--instance I`, `--config F` (and `--x=v` forms);
    /// positional arguments are kept in `rest`; any other option is a usage error.
    pub fn parse(args: impl IntoIterator<Item = String>) -> Result<Self, ProcessError> {
        let mut out = ProcessArgs::default();
        let mut it = args.into_iter();
        while let Some(a) = it.next() {
            let (key, inline) = match a.split_once('=') {
                Some((k, v)) if k.starts_with("--") => (k.to_string(), Some(v.to_string())),
                _ => (a.clone(), None),
            };
            let mut value = |k: &str| -> Result<String, ProcessError> {
                inline
                    .clone()
                    .or_else(|| it.next())
                    .ok_or_else(|| ProcessError::Usage(format!("option '{k}' needs a value")))
            };
            match key.as_str() {
                "--name" => out.name = Some(value("--name")?),
                "--instance" => out.instance = Some(value("--instance")?),
                "--config" => out.config = Some(PathBuf::from(value("--config")?)),
                "-h" | "--help" => {
                    return Err(ProcessError::Usage(
                        "usage: <process> [--config cell.toml] [--instance NAME] [--name NAME]\n\
                         Normally started by `snapcell up`, which passes the config in the environment."
                            .into(),
                    ));
                }
                _ if key.starts_with('-') => {
                    return Err(ProcessError::Usage(format!("unknown option '{key}'")));
                }
                _ => out.rest.push(a),
            }
        }
        Ok(out)
    }
}

/// Everything a running process needs: its identity, the cell config, its
/// node, and its heartbeat.
pub struct ProcessContext {
    name: String,
    config: CellConfig,
    node: CellNode,
    heartbeat: Pub<Heartbeat>,
    state: ProcessState,
    hb_seq: u64,
    processed: u64,
    faults: u64,
    detail: FixedStr<160>,
    grant: RealtimeGrant,
    tick: Option<Duration>,
    handover: Handover,
    peers: Rc<Peers>,
    inputs: Vec<Rc<InputCounters>>,
    outputs: Vec<Rc<OutputCounters>>,
    watch: Watch,
    hop: HopStamps,
}

/// Where the cycle loop stood when it last called the handler for an
/// input, for `cell.hop_trace` (both 0 while it is off).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HopStamps {
    /// The wait (`ppoll`) returned (CLOCK_MONOTONIC, ns).
    pub woke_ns: u64,
    /// The wake-ups were consumed and the handler called.
    pub cleared_ns: u64,
}

/// The allocation watch of the cycle thread (see [`crate::path_memory`]).
#[derive(Debug, Clone, Copy, Default)]
struct Watch {
    /// `processed` when the cell's start-up was first seen to be over.
    startup_over_at: Option<u64>,
    /// `processed` when the watch was armed.
    armed_at: Option<u64>,
    /// The cycles are over (the loop ended, or the process is stopping):
    /// the counts were taken and the watch disarmed, so that the shutdown's
    /// own allocations (ports dropped, the final log lines) are not counted.
    frozen: bool,
    /// What the heartbeats report.
    wire: MemoryWatch,
}

impl core::fmt::Debug for ProcessContext {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "ProcessContext({})", self.name)
    }
}

/// Initialises tracing (stderr, filter from `SNAPCELL_LOG`, default `info`)
/// through the non-blocking queue of [`crate::log_output`]: a line that
/// the output cannot take is dropped and counted, never waited for.
pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_env("SNAPCELL_LOG")
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(crate::log_output::install())
        .with_target(false)
        .try_init();
}

/// Runs a process: parses arguments, builds the [`ProcessContext`], calls
/// `body`, and maps errors to exit statuses (2 for usage and config errors).
pub fn main(
    default_name: &str,
    body: impl FnOnce(&mut ProcessContext) -> Result<(), ProcessError>,
) -> ExitCode {
    init_tracing();
    let result = ProcessContext::from_env(default_name).and_then(|mut ctx| {
        let r = body(&mut ctx);
        ctx.farewell(r.as_ref().err());
        r
    });
    let code = match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{default_name}: {e}");
            crate::log_output::write_line(&format!("{default_name}: error: {e}"));
            leave_exit_note(&e.to_string());
            e.exit_code()
        }
    };
    // What is still queued goes out now, if the output takes it in time.
    crate::log_output::flush(crate::log_output::EXIT_FLUSH);
    code
}

impl ProcessContext {
    /// Builds the context from the command line and the environment.
    pub fn from_env(default_name: &str) -> Result<Self, ProcessError> {
        let args = ProcessArgs::from_argv(std::env::args())?;
        let config = match (&args.config, std::env::var(CONFIG_ENV)) {
            (Some(path), _) => CellConfig::load(path)?,
            (None, Ok(text)) => CellConfig::parse(&text, &format!("${CONFIG_ENV}"))?,
            (None, Err(_)) => {
                return Err(ProcessError::Usage(format!(
                    "no config: pass --config cell.toml (or start the cell with `snapcell up`, which sets ${CONFIG_ENV})"
                )));
            }
        };
        let name = args
            .name
            .clone()
            .unwrap_or_else(|| default_name.to_string());
        let handover = Handover::from_process_env();
        let mut ctx = Self::new(&name, config, args.instance.as_deref())?;
        match handover {
            Ok(h) => ctx.handover = h,
            Err(m) => {
                let e = ProcessError::BadInput(m);
                ctx.farewell(Some(&e));
                return Err(e);
            }
        }
        Ok(ctx)
    }

    /// The last heartbeat, state stopping, with the error that ends the
    /// process (if any) as its detail, for whoever watches heartbeats (the
    /// launcher takes the reason from the exit note, which cannot be lost).
    pub fn farewell(&mut self, error: Option<&ProcessError>) {
        self.say_watch();
        self.set_state(ProcessState::Stopping);
        if let Some(e) = error {
            self.set_detail(&e.to_string());
        }
        self.send_heartbeat();
    }

    /// Logs, once at the end, what the cycle thread allocated and faulted
    /// after its start-up (the watch is disarmed first: the line allocates).
    fn say_watch(&mut self) {
        self.freeze_watch();
        if self.watch.armed_at.take().is_none() {
            return;
        }
        let w = self.watch.wire;
        let faults = path_memory::thread_faults().map_or_else(
            || "page faults unknown".to_string(),
            |(minor, major)| {
                format!(
                    "{} minor and {} major page faults",
                    minor.saturating_sub(w.minor_faults_at_arm),
                    major.saturating_sub(w.major_faults_at_arm)
                )
            },
        );
        tracing::info!(
            "{}: after start-up, over {} cycles, its cycle thread made {} allocations ({} bytes) \
             and {} frees{} besides the IPC's own {}, {faults} (memory {})",
            self.name,
            w.cycles,
            w.allocs,
            w.alloc_bytes,
            w.frees,
            if w.has(MemoryWatch::COUNTING) {
                ""
            } else {
                " (NOT counted: the executable's allocator does not count)"
            },
            w.ipc_allocs,
            if w.has(MemoryWatch::LOCKED) {
                "locked"
            } else {
                "not locked"
            },
        );
    }

    /// Builds the context for `name` with an explicit config.
    pub fn new(
        name: &str,
        mut config: CellConfig,
        instance: Option<&str>,
    ) -> Result<Self, ProcessError> {
        if let Some(i) = instance {
            shared_types::services::validate_instance(i).map_err(ProcessError::Usage)?;
            config.cell.instance = i.to_string();
        }
        signals::install();
        crate::ipc::quiet_iceoryx_logs();
        let grant = match config.processes.get(name) {
            Some(p) => rt::apply(&p.realtime),
            None => RealtimeGrant::default(),
        };
        let node = CellNode::new(&config.cell.instance, name)?;
        let heartbeat = node.publisher(HEARTBEAT)?;
        let heartbeat_counts = Rc::clone(heartbeat.counters());
        let launcher = trust::launcher_pid();
        let status = node.subscriber(CELL_STATUS)?.trust_only(launcher);
        let status_counts = Rc::clone(status.counters());
        let peers = Rc::new(Peers::new(launcher, status, &config));
        let mut ctx = Self {
            name: name.into(),
            config,
            node,
            heartbeat,
            state: ProcessState::Starting,
            hb_seq: 0,
            processed: 0,
            faults: 0,
            detail: FixedStr::empty(),
            grant,
            tick: None,
            handover: Handover::default(),
            peers,
            inputs: vec![status_counts],
            outputs: vec![heartbeat_counts],
            watch: Watch::default(),
            hop: HopStamps::default(),
        };
        if ctx.grant.memory_locked {
            ctx.watch.wire.flags |= MemoryWatch::LOCKED;
        }
        if ctx.grant.stack_prefaulted {
            ctx.watch.wire.flags |= MemoryWatch::STACK_PREFAULTED;
        }
        ctx.send_heartbeat();
        tracing::info!(
            "{} started in instance '{}' ({})",
            ctx.name,
            ctx.config.cell.instance,
            ctx.grant.summary()
        );
        Ok(ctx)
    }

    /// The process name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The cell config.
    pub fn config(&self) -> &CellConfig {
        &self.config
    }

    /// What the launcher handed this instance (a restart or a swap's
    /// successor): its generation, a swapped-in model, the motion to resume.
    pub fn handover(&self) -> &Handover {
        &self.handover
    }

    /// The node, to create ports.
    pub fn node(&self) -> &CellNode {
        &self.node
    }

    /// A subscriber of `topic` that takes samples only from `source` (the
    /// process the launcher started for a role, or the launcher), with its
    /// counts in this process's heartbeats (see [`crate::trust`]).
    pub fn subscriber_from<T: ZeroCopySend + core::fmt::Debug + Copy + 'static>(
        &mut self,
        topic: Topic<T>,
        source: Source,
    ) -> Result<Sub<T>, IpcError> {
        self.subscriber_from_with_buffer(topic, source, topic.qos.subscriber_buffer)
    }

    /// As [`ProcessContext::subscriber_from`], buffering up to `buffer` samples.
    pub fn subscriber_from_with_buffer<T: ZeroCopySend + core::fmt::Debug + Copy + 'static>(
        &mut self,
        topic: Topic<T>,
        source: Source,
        buffer: usize,
    ) -> Result<Sub<T>, IpcError> {
        let sub = self
            .node
            .subscriber_with_buffer(topic, buffer)?
            .trust(Rc::clone(&self.peers), source);
        self.report_input(sub.counters());
        Ok(sub)
    }

    /// Reports `counters` in this process's heartbeats (the first
    /// [`MAX_INPUTS`] registered are reported).
    pub fn report_input(&mut self, counters: &Rc<InputCounters>) {
        self.inputs.push(Rc::clone(counters));
    }

    /// A publisher of `topic` whose sends and failed sends this process's
    /// heartbeats report (see [`ProcessContext::report_output`]).
    pub fn publisher<T: ZeroCopySend + core::fmt::Debug + Copy + 'static>(
        &mut self,
        topic: Topic<T>,
    ) -> Result<Pub<T>, IpcError> {
        let p = self.node.publisher(topic)?;
        self.report_output(p.counters());
        Ok(p)
    }

    /// Reports `counters` in this process's heartbeats (the first
    /// [`MAX_OUTPUTS`] registered are reported).
    pub fn report_output(&mut self, counters: &Rc<OutputCounters>) {
        self.outputs.push(Rc::clone(counters));
    }

    /// The launcher's processes as its newest status says: whom this
    /// process's subscribers take samples from, and the launcher's status.
    pub fn peers(&self) -> &Rc<Peers> {
        &self.peers
    }

    /// Reports readiness (ports created) to the launcher at once.
    pub fn ready(&mut self) {
        self.set_state(ProcessState::Ready);
        self.send_heartbeat();
    }

    /// Sets the state reported in the next heartbeat. Stopping ends the
    /// cycles the allocation watch counts.
    pub fn set_state(&mut self, state: ProcessState) {
        self.state = state;
        if state == ProcessState::Stopping {
            self.freeze_watch();
        }
    }

    /// Takes the watch's counts for the last time and disarms it.
    fn freeze_watch(&mut self) {
        if self.watch.armed_at.is_some() && !self.watch.frozen {
            self.watch.wire = self.memory_watch();
            self.watch.frozen = true;
            path_memory::disarm();
        }
    }

    /// The state reported in heartbeats.
    pub fn state(&self) -> ProcessState {
        self.state
    }

    /// Counts processed work items (and moves a ready process to running).
    ///
    /// The thread that calls it is the process's cycle thread: once the
    /// cell's start-up is over and [`WATCH_ARM_AFTER`] more items are
    /// processed, the allocation watch is armed on it, and every heartbeat
    /// reports what it allocated since ([`MemoryWatch`]).
    pub fn processed(&mut self, n: u64) {
        self.processed += n;
        if self.state == ProcessState::Ready {
            self.state = ProcessState::Running;
        }
        if self.watch.armed_at.is_none() {
            self.maybe_arm();
        }
    }

    fn maybe_arm(&mut self) {
        let at = match self.watch.startup_over_at {
            Some(at) => at,
            None => {
                let over = self
                    .peers
                    .newest_mode()
                    .is_some_and(|m| m != CellMode::Starting);
                if !over {
                    return;
                }
                self.watch.startup_over_at = Some(self.processed);
                self.processed
            }
        };
        if self.processed < at + WATCH_ARM_AFTER {
            return;
        }
        let w = &mut self.watch.wire;
        w.tid = path_memory::gettid();
        if let Some((minor, major)) = path_memory::thread_faults() {
            w.minor_faults_at_arm = minor;
            w.major_faults_at_arm = major;
        }
        w.flags |= MemoryWatch::ARMED;
        // Last: the probe and the counting start from here.
        if path_memory::arm() {
            w.flags |= MemoryWatch::COUNTING;
        }
        self.watch.armed_at = Some(self.processed);
    }

    /// What the next heartbeat says of the memory and of the cycle
    /// thread's allocations since the watch was armed.
    pub fn memory_watch(&self) -> MemoryWatch {
        let mut w = self.watch.wire;
        if let Some(at) = self.watch.armed_at
            && !self.watch.frozen
        {
            let c = path_memory::counts();
            w.cycles = self.processed - at;
            w.allocs = c.allocs;
            w.frees = c.frees;
            w.alloc_bytes = c.bytes;
            w.ipc_allocs = c.ipc_allocs;
        }
        w
    }

    /// Counts a fault.
    pub fn fault(&mut self) {
        self.faults += 1;
    }

    /// Faults counted so far.
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// The one-line status of the next heartbeats, to format into without
    /// allocating (`detail_mut().clear(); write!(ctx.detail_mut(), ...)`).
    pub fn detail_mut(&mut self) -> &mut FixedStr<160> {
        &mut self.detail
    }

    /// Sets the one-line status of the next heartbeats.
    pub fn set_detail(&mut self, detail: &str) {
        self.detail.set(detail);
    }

    /// Sends a heartbeat now.
    pub fn send_heartbeat(&mut self) {
        self.hb_seq += 1;
        let mut hb = Heartbeat {
            process: FixedStr::new(&self.name),
            pid: std::process::id(),
            state: self.state.code(),
            seq: self.hb_seq,
            stamp_ns: monotonic_ns(),
            processed: self.processed,
            faults: self.faults,
            detail: self.detail,
            n_inputs: self.inputs.len().min(MAX_INPUTS) as u32,
            reserved: 0,
            inputs: [InputCount::default(); MAX_INPUTS],
            log_dropped: crate::log_output::dropped(),
            n_outputs: self.outputs.len().min(MAX_OUTPUTS) as u32,
            reserved2: 0,
            outputs: [OutputCount::default(); MAX_OUTPUTS],
            memory: self.memory_watch(),
        };
        for (slot, c) in hb.inputs.iter_mut().zip(&self.inputs) {
            *slot = c.to_wire();
        }
        for (slot, c) in hb.outputs.iter_mut().zip(&self.outputs) {
            *slot = c.to_wire();
        }
        self.heartbeat.send(&hb);
    }

    /// Where the cycle loop stood for the input the handler is called
    /// for: when its wait returned and when the handler was called
    /// (`cell.hop_trace`; zeros while it is off, when no clock is read for
    /// them).
    pub fn hop_stamps(&self) -> HopStamps {
        self.hop
    }

    /// The heartbeat period.
    pub fn heartbeat_period(&self) -> Duration {
        Duration::from_millis(u64::from(self.config.cell.heartbeat_ms))
    }

    /// Makes [`Wake::Tick`] come every `period` instead of every heartbeat
    /// period (a process that drains buffers, say, needs its own pace);
    /// heartbeats still go out at the heartbeat period.
    pub fn set_tick_period(&mut self, period: Duration) {
        self.tick = Some(period.max(Duration::from_millis(1)));
    }

    fn tick_period(&self) -> Duration {
        self.tick.unwrap_or_else(|| self.heartbeat_period())
    }

    /// The event-driven cycle loop. Sleeps until a trigger topic notifies or
    /// the tick period (by default the heartbeat period) elapses (no busy spinning unless
    /// `cell.busy_poll` asks for it), calls `handler`, sends heartbeats, and
    /// returns on a termination signal or when `handler` returns
    /// [`Flow::Stop`].
    pub fn run(
        &mut self,
        triggers: &[&dyn Trigger],
        mut handler: impl FnMut(&mut Self, Wake) -> Flow,
    ) -> Result<(), ProcessError> {
        if self.config.cell.busy_poll {
            return self.run_busy(triggers, handler);
        }
        let process = self.name.clone();
        let loop_err = move |reason: String| ProcessError::Loop {
            process: process.clone(),
            reason,
        };
        // The triggers' event sockets, polled with `ppoll` (a
        // high-resolution timeout, no allocation; iceoryx2's WaitSet
        // allocates two vectors per wake-up), and the tick as an absolute
        // deadline on the monotonic clock.
        let mut fds = Vec::with_capacity(triggers.len());
        for t in triggers {
            let fd = t
                .wakeup_fd()
                .ok_or_else(|| loop_err("a trigger topic has no event".into()))?;
            fds.push(libc::pollfd {
                fd,
                events: libc::POLLIN,
                revents: 0,
            });
        }
        let tick_ns = (self.tick_period().as_nanos() as u64).max(1);
        let heartbeat_every = self.heartbeat_period().as_nanos() as u64;
        let mut next_tick = monotonic_ns() + tick_ns;
        let mut last_heartbeat = monotonic_ns();
        let mut stop = false;
        let hop_trace = self.config.cell.hop_trace;
        while !stop && !signals::stop_requested() {
            let now = monotonic_ns();
            let mut woke_input = false;
            if now < next_tick {
                let wait = next_tick - now;
                let ts = libc::timespec {
                    tv_sec: (wait / 1_000_000_000) as libc::time_t,
                    tv_nsec: (wait % 1_000_000_000) as libc::c_long,
                };
                for p in &mut fds {
                    p.revents = 0;
                }
                // SAFETY: valid pollfds owned here, a valid timespec, no signal mask.
                let n = unsafe {
                    libc::ppoll(
                        fds.as_mut_ptr(),
                        fds.len() as libc::nfds_t,
                        &ts,
                        core::ptr::null(),
                    )
                };
                if n < 0 {
                    let e = std::io::Error::last_os_error();
                    if e.kind() == std::io::ErrorKind::Interrupted {
                        continue; // a signal: check the stop flag
                    }
                    return Err(loop_err(format!("ppoll: {e}")));
                }
                if let Some(p) = fds
                    .iter()
                    .find(|p| p.revents & (libc::POLLERR | libc::POLLNVAL) != 0)
                {
                    return Err(loop_err(format!(
                        "a trigger's event socket failed (revents {:#x})",
                        p.revents
                    )));
                }
                woke_input = n > 0;
            }
            let now = monotonic_ns();
            let woke_tick = now >= next_tick;
            if woke_tick {
                next_tick += tick_ns;
                if next_tick <= now {
                    // Behind by a whole period (a stall): no burst of ticks.
                    next_tick = now + tick_ns;
                }
            }
            if woke_input {
                // Only the triggers that woke the poll have wake-ups to
                // consume (each consumption is a system call).
                for (t, p) in triggers.iter().zip(&fds) {
                    if p.revents & libc::POLLIN != 0 {
                        t.clear_wakeups();
                    }
                }
                if hop_trace {
                    // `now` was read right after the poll returned.
                    self.hop = HopStamps {
                        woke_ns: now,
                        cleared_ns: monotonic_ns(),
                    };
                }
                if handler(self, Wake::Input) == Flow::Stop {
                    stop = true;
                }
            }
            if woke_tick {
                self.peers.refresh();
                if handler(self, Wake::Tick) == Flow::Stop {
                    stop = true;
                }
                if now - last_heartbeat + tick_ns / 2 >= heartbeat_every {
                    last_heartbeat = now;
                    self.send_heartbeat();
                }
            }
        }
        self.freeze_watch();
        Ok(())
    }

    fn run_busy(
        &mut self,
        triggers: &[&dyn Trigger],
        mut handler: impl FnMut(&mut Self, Wake) -> Flow,
    ) -> Result<(), ProcessError> {
        let period = self.tick_period().as_nanos() as u64;
        let heartbeat_every = self.heartbeat_period().as_nanos() as u64;
        let mut next_tick = monotonic_ns() + period;
        let mut last_heartbeat = monotonic_ns();
        while !signals::stop_requested() {
            let mut input = false;
            for t in triggers {
                if t.clear_wakeups() > 0 {
                    input = true;
                }
            }
            if input && handler(self, Wake::Input) == Flow::Stop {
                return Ok(());
            }
            if monotonic_ns() >= next_tick {
                next_tick += period;
                if handler(self, Wake::Tick) == Flow::Stop {
                    return Ok(());
                }
                let now = monotonic_ns();
                if now - last_heartbeat + period / 2 >= heartbeat_every {
                    last_heartbeat = now;
                    self.send_heartbeat();
                }
            }
            std::thread::yield_now();
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn argv(words: &[&str]) -> Vec<String> {
        words.iter().map(|w| w.to_string()).collect()
    }

    #[test]
    fn a_leading_process_role_pair_is_skipped() {
        let own = ProcessArgs::from_argv(argv(&["snapcell-dmp", "--name", "dmp2"])).unwrap();
        let inside = ProcessArgs::from_argv(argv(&[
            "/usr/bin/snapcell",
            "process",
            "dmp",
            "--name",
            "dmp2",
            "--instance=x",
        ]))
        .unwrap();
        assert_eq!(own.name.as_deref(), Some("dmp2"));
        assert_eq!(inside.name.as_deref(), Some("dmp2"));
        assert_eq!(inside.instance.as_deref(), Some("x"));
        assert!(inside.rest.is_empty(), "{:?}", inside.rest);
        // Only a leading pair: a later `process` is a positional argument.
        let later =
            ProcessArgs::from_argv(argv(&["snapcell-dmp", "--name", "d", "process", "dmp"]))
                .unwrap();
        assert_eq!(later.rest, ["process", "dmp"]);
        // The arguments after the pair are parsed as ever: unknown options are refused.
        let bad = ProcessArgs::from_argv(argv(&["snapcell", "process", "dmp", "--frobnicate"]));
        assert!(matches!(bad, Err(ProcessError::Usage(m)) if m.contains("--frobnicate")));
        assert!(ProcessArgs::from_argv(argv(&["snapcell", "process"])).is_ok());
    }
}
