//! The supervisor's shell: turns the world into events for the pure core
//! ([`crate::core`]) and performs its actions — spawning and signalling
//! children, the cell's ports, the command channel, the clock, the report.

use std::collections::{HashMap, VecDeque};
use std::os::fd::{AsRawFd, OwnedFd};
use std::path::Path;
use std::time::{Duration, Instant};

use runtime::cleanup;
use runtime::clock::monotonic_ns;
use runtime::config::{CellConfig, ConfigError, Role};
use runtime::handover::{HANDOVER_FD_ENV, Handover};
use runtime::instance_lock::InstanceLock;
use runtime::ipc::{CellNode, CommandServer, PendingRequest, Pub, Sub};
use runtime::process::{CONFIG_ENV, EXIT_NOTE_FD_ENV};
use runtime::signals;
use shared_types::services::{
    CELL_COMMAND, CELL_STATUS, CYCLE_STATS, HEARTBEAT, JOINT_STATE, LATENCY_HISTOGRAM,
    MOTION_REFERENCE, PATH_MISS, PRESS_RESULT, SNAP_TRUTH,
};
use shared_types::{
    CellCommand, CellStatus, CommandResponse, CycleStats, FixedStr, Heartbeat, JointState,
    LatencyHistogram, MAX_PROCESSES, MotionReference, PathMiss, PressResult, SnapTruth,
};

use crate::canary::{Canary, CanaryPlan, LATE_BUCKETS_US, Stall};
use crate::checks::Plan;

use crate::child::{self, Child, Program};
use crate::core::{Action, Beat, Core, Event, Phase, Slot};
use crate::report::{Event as LogEvent, ProcessReport, RunReport};
use crate::up::{UpError, UpOptions};

/// The supervisor's tick.
const TICK: Duration = Duration::from_millis(10);
/// How long a file a client names may take to read before the command is
/// refused (below the clients' 2 s wait for an answer).
const READ_TIMEOUT: Duration = Duration::from_millis(1500);
/// Files being read at once for clients' commands, at most.
const MAX_READING: usize = 4;

/// A command waiting for the file it names to be read.
struct Reading {
    line: String,
    file: String,
    pending: PendingRequest,
    result: std::sync::mpsc::Receiver<crate::core::Request>,
    since: Instant,
}

/// What the launcher refused in one tick.
#[derive(Default)]
struct Foreign {
    count: u64,
    /// The first refusal from each pid: (topic, pid).
    first: Vec<(&'static str, u32)>,
}

impl Foreign {
    fn saw(&mut self, topic: &'static str, pid: u32) {
        self.count += 1;
        if !self.first.iter().any(|&(_, p)| p == pid) {
            self.first.push((topic, pid));
        }
    }

    /// The newest sample of `sub` from `pid`; the rest are refused.
    fn newest<T: iceoryx2::prelude::ZeroCopySend + core::fmt::Debug + Copy + 'static>(
        &mut self,
        sub: &Sub<T>,
        pid: Option<u32>,
    ) -> Option<T> {
        let topic = sub.counters().topic();
        let mut last = None;
        sub.for_each_from(|from, v| {
            if Some(from) == pid {
                last = Some(*v);
            } else {
                self.saw(topic, from);
            }
        });
        last
    }
}
/// How often the CPU time of the children is sampled.
const CPU_SAMPLE: Duration = Duration::from_secs(1);
/// Misses and stalls kept for the report (beyond this they are counted
/// only: a miss not kept is judged unexcused).
const KEEP: usize = 100_000;

/// The running cell.
pub struct Supervisor {
    /// The cell directory (handed to every child in `SNAPCELL_RUN_DIR`).
    run_dir: std::path::PathBuf,
    cfg: CellConfig,
    config_file: String,
    config_text: String,
    programs: Vec<Program>,
    core: Core,
    _node: CellNode,
    heartbeats: Sub<Heartbeat>,
    states: Sub<JointState>,
    /// The arm's newest measured position (for `dmp run`'s path check).
    arm_q: Option<shared_types::Joints>,
    stats: Sub<CycleStats>,
    /// robot-io's misses, each with its window.
    misses: Sub<PathMiss>,
    miss_log: Vec<PathMiss>,
    /// The host's stalls, from the canary.
    canary: Option<Canary>,
    stalls: Vec<Stall>,
    histograms: Sub<LatencyHistogram>,
    /// dmp's references: which primitive of the task sequence runs.
    references: Sub<MotionReference>,
    /// robot-io's lead-through state.
    demos: Sub<shared_types::DemoStatus>,
    /// The logger's recordings.
    recordings: Sub<shared_types::RecordingStatus>,
    /// The logger's pid, kept after it exited (its last status counts).
    last_logger_pid: Option<u32>,
    /// dmp's press results and the simulated part's truth (bounded by
    /// [`KEEP`]).
    press_results: Sub<PressResult>,
    press_log: Vec<PressResult>,
    truths: Sub<SnapTruth>,
    truth_log: Vec<SnapTruth>,
    /// The detector's n_pre (0 without a windowed model).
    detector_n_pre: usize,
    status: Pub<CellStatus>,
    commands: Pub<CellCommand>,
    command_seq: u64,
    server: Option<CommandServer>,
    /// The read end of each live child's exit-note pipe, by pid.
    notes: HashMap<i32, OwnedFd>,
    t0: Instant,
    /// `t0` on the monotonic clock of the cell's stamps.
    t0_ns: u64,
    running_since: Option<Instant>,
    events: Vec<LogEvent>,
    last_stats: Option<CycleStats>,
    last_histogram: Option<LatencyHistogram>,
    scheduling: Vec<String>,
    cpu_sampled: Instant,
    /// The newest (minor, major) page faults of each armed cycle thread:
    /// by process name, (thread id, faults).
    thread_faults: HashMap<String, (u32, (u64, u64))>,
    steal_start_ms: f64,
    steal_end_ms: Option<f64>,
    /// Samples refused for their publisher so far.
    foreign_samples: u64,
    /// Pids already named in an alarm.
    intruders: std::collections::HashSet<u32>,
    /// Unknown nodes now in the instance.
    unknown_nodes: Vec<crate::intruders::NodeSeen>,
    /// The scan of the instance's nodes (none if its thread could not start).
    node_scan: Option<crate::intruders::NodeScanner>,
    /// Every unknown node seen during the run.
    nodes_ever: Vec<String>,
    /// Commands waiting for the files they name.
    reading: Vec<Reading>,
    /// robot-io's pid, kept after it exited (its last samples count).
    last_robot_pid: Option<u32>,
    /// The instance's lock, held for the launcher's life (dropped last:
    /// fields drop in order, so after the node and its ports).
    _lock: InstanceLock,
}

impl Supervisor {
    /// Validates the config, removes what crashed runs left, and opens the
    /// launcher's ports. Nothing is started yet.
    pub fn prepare(opts: &UpOptions) -> Result<Self, UpError> {
        let cfg = CellConfig::load(&opts.config)?;
        Self::prepare_config(cfg, opts)
    }

    /// As [`Supervisor::prepare`], with a config already loaded (and
    /// perhaps changed by the caller, as the benchmark does);
    /// `opts.config` names it in messages and locates relative binaries.
    pub fn prepare_config(mut cfg: CellConfig, opts: &UpOptions) -> Result<Self, UpError> {
        if let Some(i) = &opts.instance {
            shared_types::services::validate_instance(i)
                .map_err(|m| UpError::Usage(format!("--instance: {m}")))?;
            cfg.cell.instance = i.clone();
        }
        let file = opts.config.display().to_string();
        crate::files::check(&cfg, &file)?;
        let config_dir = opts
            .config
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        let core = Core::new(&cfg, std::process::id());
        if core.procs().len() > MAX_PROCESSES {
            return Err(UpError::Usage(format!(
                "{} processes; at most {MAX_PROCESSES}",
                core.procs().len()
            )));
        }
        let programs = core
            .procs()
            .iter()
            .map(|p| {
                child::program(&p.cfg, &config_dir).map_err(|message| {
                    UpError::Config(ConfigError::Invalid {
                        file: file.clone(),
                        key: format!("processes.{}.binary", p.name),
                        message,
                    })
                })
            })
            .collect::<Result<Vec<_>, _>>()?;
        runtime::ipc::quiet_iceoryx_logs();
        signals::install();
        // Children must be reapable (an inherited SIG_IGN would reap them
        // behind the launcher's back).
        // SAFETY: restoring the default disposition of SIGCHLD.
        unsafe { libc::signal(libc::SIGCHLD, libc::SIG_DFL) };
        let instance = cfg.cell.instance.clone();
        // The cell directory is checked (or made) and the instance claimed
        // before anything of the instance is touched: shared memory is
        // looked at and stale files removed only by the lock's holder.
        let run_dir = runtime::cell_dir::ensure()?;
        runtime::cell_dir::check_socket_room(&run_dir, &instance)?;
        let lock = InstanceLock::acquire(&run_dir, &instance)?;
        runtime::cell_dir::check_shm(&instance)?;
        let found = cleanup::remove_stale_in(&instance, &run_dir);
        // Clients (console, recorders) may come and go; a live launcher or
        // cell process means the instance runs.
        let live: Vec<String> = found
            .alive
            .iter()
            .filter(|(_, n)| n == "launcher" || core.index_of(n).is_some())
            .map(|(p, n)| format!("{n} pid {p}"))
            .collect();
        if !live.is_empty() {
            return Err(UpError::AlreadyRunning {
                instance,
                pids: live.join(", "),
            });
        }
        if found.removed > 0 {
            tracing::info!(
                "removed the resources of {} dead node(s) of instance '{instance}' left by an earlier run",
                found.removed
            );
        }
        let node = CellNode::new(&instance, "launcher")?;
        let heartbeats = node.subscriber(HEARTBEAT)?;
        let states = node.subscriber(JOINT_STATE)?;
        let stats = node.subscriber(CYCLE_STATS)?;
        let misses = node.subscriber(PATH_MISS)?;
        let histograms = node.subscriber(LATENCY_HISTOGRAM)?;
        // Subscribed before the path runs: joining later would cost dmp a
        // connection set-up inside a send.
        let references = node.subscriber(MOTION_REFERENCE)?;
        let demos = node.subscriber(shared_types::services::DEMO_STATUS)?;
        let recordings = node.subscriber(shared_types::services::RECORDING_STATUS)?;
        let press_results = node.subscriber(PRESS_RESULT)?;
        let truths = node.subscriber(SNAP_TRUTH)?;
        let detector_n_pre = match (&cfg.classifier.detector, &cfg.classifier.model) {
            (runtime::config::DetectorKind::Rnn, Some(m)) => {
                snapfit::model::Model::load(m).map(|m| m.n_pre).unwrap_or(0)
            }
            _ => 0,
        };
        let status = node.publisher(CELL_STATUS)?;
        let commands = node.publisher(CELL_COMMAND)?;
        let server = node.command_server()?;
        let config_text = cfg.to_toml();
        let mut sup = Self {
            _lock: lock,
            run_dir,
            cfg,
            config_file: file,
            config_text,
            programs,
            core,
            _node: node,
            heartbeats,
            states,
            arm_q: None,
            stats,
            misses,
            miss_log: Vec::new(),
            canary: None,
            stalls: Vec::new(),
            histograms,
            references,
            demos,
            recordings,
            last_logger_pid: None,
            press_results,
            press_log: Vec::new(),
            truths,
            truth_log: Vec::new(),
            detector_n_pre,
            status,
            commands,
            command_seq: 0,
            server: Some(server),
            notes: HashMap::new(),
            t0: Instant::now(),
            t0_ns: monotonic_ns(),
            running_since: None,
            events: Vec::new(),
            last_stats: None,
            last_histogram: None,
            scheduling: Vec::new(),
            cpu_sampled: Instant::now(),
            thread_faults: HashMap::new(),
            steal_start_ms: 0.0,
            steal_end_ms: None,
            foreign_samples: 0,
            intruders: std::collections::HashSet::new(),
            unknown_nodes: Vec::new(),
            node_scan: crate::intruders::NodeScanner::start(&instance)
                .map_err(|e| tracing::warn!("no scan for unknown nodes: {e}"))
                .ok(),
            last_robot_pid: None,
            reading: Vec::new(),
            nodes_ever: Vec::new(),
        };
        if found.removed > 0 {
            sup.log(
                "cell",
                format!("removed {} stale node(s) of a crashed run", found.removed),
            );
        }
        Ok(sup)
    }

    fn now_ms(&self) -> u64 {
        self.t0.elapsed().as_millis() as u64
    }

    fn log(&mut self, process: &str, what: String) {
        let e = LogEvent {
            t_ms: self.now_ms(),
            process: process.into(),
            what,
        };
        tracing::info!("[{} ms] {}: {}", e.t_ms, e.process, e.what);
        self.events.push(e);
    }

    /// Hands `event` to the core and performs what it answers, including
    /// the events that performing causes (a spawn's pid, a send's
    /// outcome); returns the answer to a client's command, if any.
    fn dispatch(&mut self, event: Event<'_>) -> Option<CommandResponse> {
        let mut answer = None;
        let mut work: VecDeque<Action> = self.core.on(self.now_ms(), event).into();
        while let Some(action) = work.pop_front() {
            let follow = match action {
                Action::Spawn { slot, handover } => Some(match self.spawn(slot, &handover) {
                    Ok(pid) => Event::Spawned { slot, pid },
                    Err(error) => Event::SpawnFailed { slot, error },
                }),
                Action::Signal { pid, signal } => {
                    Child { pid }.signal_group(signal);
                    None
                }
                Action::PublishStatus(mut s) => {
                    s.stamp_ns = monotonic_ns();
                    s.launcher_log_dropped = runtime::log_output::dropped();
                    self.status.send(&s);
                    None
                }
                Action::SendCommand {
                    kind,
                    joints,
                    args,
                    text,
                } => {
                    self.command_seq += 1;
                    // Taken when it reached a receiver: a command nobody
                    // subscribed to is refused, not reported done.
                    self.commands.update_connections();
                    let reached = self.commands.send_reaching(&CellCommand {
                        seq: self.command_seq,
                        kind: kind.code(),
                        joints,
                        args,
                        text: FixedStr::new(&text),
                    });
                    Some(Event::CommandSent {
                        taken: reached.is_some_and(|n| n > 0),
                    })
                }
                Action::Answer(mut r) => {
                    r.cell.launcher_log_dropped = runtime::log_output::dropped();
                    answer = Some(*r);
                    None
                }
                Action::Log(e) => {
                    tracing::info!("[{} ms] {}: {}", e.t_ms, e.process, e.what);
                    self.events.push(e);
                    None
                }
                Action::RemoveStale(after) => {
                    let instance = self.cfg.cell.instance.clone();
                    let removed = at_low_priority(|| {
                        cleanup::remove_stale_in(&instance, &self.run_dir).removed
                    });
                    if removed > 0 {
                        self.log(&after, format!("removed {removed} stale node(s)"));
                    }
                    None
                }
            };
            if let Some(e) = follow {
                work.extend(self.core.on(self.now_ms(), e));
            }
        }
        answer
    }

    fn spawn(&mut self, slot: Slot, handover: &Handover) -> Result<i32, String> {
        let i = slot.index();
        let p = &self.core.procs()[i];
        let program = &self.programs[i];
        let mut args = program.args.clone();
        args.extend(["--name".to_string(), p.name.clone()]);
        args.extend(p.cfg.args.iter().cloned());
        // The hand-over travels in a memfd only this child inherits (closed
        // here once it is spawned).
        let memfd = (!handover.is_empty())
            .then(|| handover.to_memfd())
            .transpose()
            .map_err(|e| format!("cannot write the hand-over: {e}"))?;
        let fd = memfd.as_ref().map(AsRawFd::as_raw_fd);
        let fd_text = fd.map(|f| f.to_string()).unwrap_or_default();
        // The pipe on which it may say why it ended (read once it is reaped).
        let (note, note_w) =
            child::note_pipe().map_err(|e| format!("cannot make the exit-note pipe: {e}"))?;
        let note_text = note_w.as_raw_fd().to_string();
        let run_dir = self.run_dir.to_string_lossy();
        let mut envs = vec![
            (CONFIG_ENV, self.config_text.as_str()),
            (EXIT_NOTE_FD_ENV, note_text.as_str()),
            (runtime::cell_dir::RUN_DIR_ENV, run_dir.as_ref()),
        ];
        let mut inherit = vec![note_w.as_raw_fd()];
        if let Some(fd) = fd {
            envs.push((HANDOVER_FD_ENV, fd_text.as_str()));
            inherit.push(fd);
        }
        let rt = &p.cfg.realtime;
        let affinity =
            (!rt.cpu_affinity.is_empty()).then(|| runtime::rt::CpuSet::of(&rt.cpu_affinity));
        let death = child::death_signal(p.cfg.role);
        let pid = child::spawn(
            &program.path,
            &args,
            &envs,
            &inherit,
            death,
            rt.nice,
            affinity,
        )
        .map(|c| c.pid)
        .map_err(|e| format!("{}: {e}", program.path.display()))?;
        self.notes.insert(pid, note);
        Ok(pid)
    }

    /// One pass of supervision: commands, the cell's topics, heartbeats,
    /// CPU, exits, then the core's tick.
    fn tick(&mut self) {
        self.serve_commands();
        // What robot-io and dmp publish counts only from the instances the
        // launcher started (runtime::trust); the rest is refused and counted.
        let robot = self.role_pid(Role::RobotIo).or(self.last_robot_pid);
        self.last_robot_pid = robot;
        let dmp = self.role_pid(Role::Dmp);
        let mut foreign = Foreign::default();
        if let Some(s) = foreign.newest(&self.states, robot) {
            self.arm_q = Some(s.q);
            if let Some(m) = s.robot_mode() {
                self.dispatch(Event::RobotMode(m));
            }
        }
        if let Some(s) = foreign.newest(&self.stats, robot) {
            self.last_stats = Some(s);
        }
        if let Some(h) = foreign.newest(&self.histograms, robot) {
            self.last_histogram = Some(h);
        }
        self.take_misses_and_stalls(robot, &mut foreign);
        self.take_presses(robot, dmp, &mut foreign);
        if let Some(d) = foreign.newest(&self.demos, robot) {
            self.dispatch(Event::Demo(Box::new(d)));
        }
        let logger = self.role_pid(Role::Logger).or(self.last_logger_pid);
        self.last_logger_pid = logger;
        if let Some(r) = foreign.newest(&self.recordings, logger) {
            self.dispatch(Event::Recordings(Box::new(r)));
        }
        let reference = foreign.newest(&self.references, dmp);
        if let Some(r) = reference {
            self.dispatch(Event::Reference {
                primitive: r.primitive,
                status: r.motion_status(),
            });
        }
        // A heartbeat counts for the process it names only if it comes from
        // that process's pid (by the sample's origin, not its own word).
        let mut beats = Vec::new();
        let live = self.core.live_pids();
        self.heartbeats.for_each_from(|from, hb| {
            if hb.pid == from && live.contains(&(from as i32)) {
                beats.push(*hb);
            } else {
                foreign.saw(HEARTBEAT.name, from);
            }
        });
        for hb in &beats {
            self.dispatch(Event::Heartbeat(Beat {
                name: hb.process.as_str(),
                pid: hb.pid,
                state: hb.process_state(),
                processed: hb.processed,
                faults: hb.faults,
                detail: hb.detail,
                inputs: hb.inputs(),
                outputs: hb.outputs(),
                log_dropped: hb.log_dropped,
                memory: &hb.memory,
            }));
        }
        self.on_foreign(&foreign);
        self.take_node_scan();
        if self.cpu_sampled.elapsed() >= CPU_SAMPLE {
            self.sample_cpu();
        }
        self.reap();
        self.dispatch(Event::Tick);
    }

    /// Takes the clients' commands. One that names a file is answered once
    /// a reader thread has read and checked the file (a stalled file system
    /// stalls that thread, never supervision), or refused after
    /// [`READ_TIMEOUT`]; the rest are answered at once.
    fn serve_commands(&mut self) {
        let Some(server) = self.server.take() else {
            return;
        };
        while let Some(pending) = server.take() {
            let line = pending.line().to_string();
            match crate::checks::plan(&line, &self.core, self.arm_q.as_ref()) {
                Plan::Now(request) => {
                    let answer = self.answer(&line, request);
                    pending.answer(answer);
                }
                Plan::Read(_) if self.reading.len() >= MAX_READING => {
                    let why = format!(
                        "{MAX_READING} files named by earlier commands are still being read: refused"
                    );
                    pending.answer(refused(&self.core, &why));
                }
                Plan::Read(job) => {
                    let (tx, rx) = std::sync::mpsc::channel();
                    let cfg = self.cfg.clone();
                    let file = job.file().to_string();
                    let spawned =
                        std::thread::Builder::new()
                            .name("file-check".into())
                            .spawn(move || {
                                let _ = tx.send(job.run(&cfg));
                            });
                    match spawned {
                        Ok(_) => self.reading.push(Reading {
                            line,
                            file,
                            pending,
                            result: rx,
                            since: Instant::now(),
                        }),
                        Err(e) => {
                            let why = format!("cannot start a reader for '{file}': {e}");
                            pending.answer(refused(&self.core, &why));
                        }
                    }
                }
            }
        }
        self.server = Some(server);
        // The files read since, or given up on.
        let mut i = 0;
        while i < self.reading.len() {
            let r = &self.reading[i];
            let request = match r.result.try_recv() {
                Ok(request) => Some(request),
                Err(std::sync::mpsc::TryRecvError::Empty) if r.since.elapsed() < READ_TIMEOUT => {
                    i += 1;
                    continue;
                }
                _ => None,
            };
            let r = self.reading.swap_remove(i);
            let answer = match request {
                Some(request) => self.answer(&r.line, request),
                None => {
                    let why = format!(
                        "reading '{}' took longer than {} ms (a stalled file system?): refused",
                        r.file,
                        READ_TIMEOUT.as_millis()
                    );
                    self.log("cell", why.clone());
                    refused(&self.core, &why)
                }
            };
            r.pending.answer(answer);
        }
    }

    /// The core's answer to `request`.
    fn answer(&mut self, line: &str, request: crate::core::Request) -> CommandResponse {
        self.dispatch(Event::Request { line, request })
            .unwrap_or_else(|| refused(&self.core, "the cell gave no answer"))
    }

    /// The pid of the running instance of `role`.
    fn role_pid(&self, role: Role) -> Option<u32> {
        self.core
            .with_role(role)
            .and_then(|p| p.pid)
            .map(|p| p as u32)
    }

    /// Counts what was refused this tick; the first refusal from each pid
    /// is an alarm in the log.
    fn on_foreign(&mut self, f: &Foreign) {
        if f.count == 0 {
            return;
        }
        self.foreign_samples += f.count;
        for &(topic, pid) in &f.first {
            if self.intruders.insert(pid) {
                self.log(
                    "cell",
                    format!(
                        "ALARM: refused a sample on '{topic}' from pid {pid} ({}), which the launcher did not start for it",
                        crate::intruders::describe_pid(pid)
                    ),
                );
            }
        }
        self.dispatch(Event::Intruders {
            foreign_samples: self.foreign_samples,
            unknown_nodes: self.unknown_nodes.len() as u32,
        });
    }

    /// Looks for nodes in the instance that are neither the cell's nor a
    /// known client's: each new one is an alarm in the log and counted in
    /// the cell status while it lives.
    fn take_node_scan(&mut self) {
        let Some(scanner) = &self.node_scan else {
            return;
        };
        let live = self.core.live_pids();
        scanner.set_known(live.iter().map(|&p| p as u32).chain([std::process::id()]));
        let Some(unknown) = scanner.take() else {
            return;
        };
        let before = self.unknown_nodes.len();
        for node in &unknown {
            if !self.unknown_nodes.iter().any(|n| n == node) {
                self.nodes_ever
                    .push(format!("{} (pid {})", node.name, node.pid));
                self.log(
                    "cell",
                    format!(
                        "ALARM: unknown node '{}' (pid {}, {}) joined the instance",
                        node.name,
                        node.pid,
                        crate::intruders::describe_pid(node.pid)
                    ),
                );
            }
        }
        self.unknown_nodes = unknown;
        if self.unknown_nodes.len() != before {
            self.dispatch(Event::Intruders {
                foreign_samples: self.foreign_samples,
                unknown_nodes: self.unknown_nodes.len() as u32,
            });
        }
    }

    /// Moves robot-io's misses and the canary's stalls into the run's
    /// records (bounded by [`KEEP`]).
    fn take_misses_and_stalls(&mut self, robot: Option<u32>, foreign: &mut Foreign) {
        let log = &mut self.miss_log;
        self.misses.for_each_from(|from, m| {
            if Some(from) != robot {
                foreign.saw(PATH_MISS.name, from);
            } else if log.len() < KEEP {
                log.push(*m);
            }
        });
        if let Some(c) = &self.canary {
            c.drain(&mut self.stalls);
            self.stalls.truncate(KEEP);
        }
    }

    /// Moves dmp's press results and robot-io's snap truth into the run's
    /// records (bounded by [`KEEP`]).
    fn take_presses(&mut self, robot: Option<u32>, dmp: Option<u32>, foreign: &mut Foreign) {
        let log = &mut self.press_log;
        self.press_results.for_each_from(|from, r| {
            if Some(from) != dmp {
                foreign.saw(PRESS_RESULT.name, from);
            } else if log.len() < KEEP {
                log.push(*r);
            }
        });
        let log = &mut self.truth_log;
        self.truths.for_each_from(|from, t| {
            if Some(from) != robot {
                foreign.saw(SNAP_TRUTH.name, from);
            } else if log.len() < KEEP {
                log.push(*t);
            }
        });
    }

    fn start_canary(&mut self) {
        let Some(plan) = CanaryPlan::for_config(&self.cfg) else {
            return;
        };
        match Canary::start(plan) {
            Ok(c) => {
                let what = format!(
                    "canary every {} µs on {}",
                    c.plan().period_ns / 1_000,
                    c.scheduling().join("; ")
                );
                self.canary = Some(c);
                self.log("cell", what);
            }
            Err(e) => self.log(
                "cell",
                format!(
                    "no canary (cannot start its threads: {e}): every miss is judged the cell's"
                ),
            ),
        }
    }

    fn reap(&mut self) {
        for pid in self.core.live_pids() {
            if let Some(r) = (Child { pid }).try_reap() {
                let said = self.notes.remove(&pid).map(child::read_note);
                self.dispatch(Event::Exited {
                    pid,
                    exit: r.exit,
                    cpu_s: r.cpu_s,
                    said: said.as_deref().unwrap_or_default(),
                });
            }
        }
    }

    fn sample_cpu(&mut self) {
        self.cpu_sampled = Instant::now();
        let pids: Vec<i32> = self.core.procs().iter().filter_map(|p| p.pid).collect();
        for pid in pids {
            if let Some(cpu_s) = (Child { pid }).cpu_s() {
                self.dispatch(Event::Cpu { pid, cpu_s });
            }
        }
        // The page faults of each cycle thread whose watch is armed, read
        // here (not by the thread: no system call in its cycles).
        // Kept by name, with the thread's id: the report (made once the
        // processes are gone) takes the last reading of the last instance.
        for p in self.core.procs() {
            if let Some(pid) = p.pid
                && p.memory.has(shared_types::MemoryWatch::ARMED)
                && let Some(f) = runtime::path_memory::faults_of(pid as u32, p.memory.tid)
            {
                self.thread_faults.insert(p.name.clone(), (p.memory.tid, f));
            }
        }
    }

    fn sleep_tick(&mut self) {
        std::thread::sleep(TICK);
        self.tick();
    }

    /// Starts every process in dependency order, each after the previous
    /// reported readiness.
    pub fn start(&mut self) -> Result<(), UpError> {
        self.start_canary();
        self.dispatch(Event::Start);
        loop {
            if let Some(f) = self.core.start_failure() {
                return Err(UpError::Start {
                    process: f.process.clone(),
                    reason: f.reason.clone(),
                });
            }
            if self.core.phase() == Phase::Running {
                break;
            }
            if signals::stop_requested() {
                self.dispatch(Event::StopRequested("signal".into()));
            }
            self.sleep_tick();
        }
        self.running_since = Some(Instant::now());
        self.steal_start_ms = crate::report::steal_ms_now();
        // What the OS granted each process, seen from outside.
        self.scheduling = self
            .core
            .procs()
            .iter()
            .map(|p| {
                p.pid
                    .map_or_else(String::new, |pid| Child { pid }.scheduling())
            })
            .collect();
        Ok(())
    }

    /// Supervises until a stop is asked (signal, `ctl stop`, duration) or a
    /// critical process fails for good.
    pub fn supervise(&mut self, duration: Option<Duration>) {
        self.supervise_with(duration, |_| {});
    }

    /// As [`Supervisor::supervise`], calling `hook` after every tick (the
    /// benchmark's load generators use it).
    pub fn supervise_with(&mut self, duration: Option<Duration>, mut hook: impl FnMut(&Self)) {
        self.supervise_while(duration, |sup| {
            hook(sup);
            None
        });
    }

    /// As [`Supervisor::supervise_with`], and a stop when `hook` gives a
    /// reason (the benchmark's checks that its robot answers use it).
    pub fn supervise_while(
        &mut self,
        duration: Option<Duration>,
        mut hook: impl FnMut(&Self) -> Option<String>,
    ) {
        let until = duration.map(|d| Instant::now() + d);
        loop {
            // Sleep a tick, or exactly to the end of the run if that is sooner.
            let nap = until.map_or(TICK, |u| {
                TICK.min(u.saturating_duration_since(Instant::now()))
            });
            std::thread::sleep(nap);
            self.tick();
            if let Some(why) = hook(self) {
                self.dispatch(Event::StopRequested(why));
            }
            if signals::stop_requested() {
                self.dispatch(Event::StopRequested("signal".into()));
            }
            if until.is_some_and(|u| Instant::now() >= u) {
                self.dispatch(Event::StopRequested("duration elapsed".into()));
            }
            if self.core.should_stop() {
                return;
            }
        }
    }

    /// Safe stop, then every process stopped in reverse start order
    /// (SIGTERM, SIGKILL after the shutdown timeout), then cleanup.
    pub fn shutdown(&mut self) {
        self.sample_cpu();
        self.steal_end_ms = Some(crate::report::steal_ms_now());
        self.dispatch(Event::Shutdown);
        let mut forced = false;
        while self.core.phase() != Phase::Done {
            // Force after a second Ctrl-C.
            if !forced && signals::signal_count() >= 2 {
                forced = true;
                self.dispatch(Event::Force);
            }
            self.sleep_tick();
        }
        // The final statistics robot-io published on its way out (it has
        // exited: its last pid).
        let robot = self.last_robot_pid;
        let mut foreign = Foreign::default();
        if let Some(s) = foreign.newest(&self.stats, robot) {
            self.last_stats = Some(s);
        }
        self.take_misses_and_stalls(robot, &mut foreign);
        let dmp = self.role_pid(Role::Dmp);
        self.take_presses(robot, dmp, &mut foreign);
        if let Some(d) = foreign.newest(&self.demos, robot) {
            self.dispatch(Event::Demo(Box::new(d)));
        }
        let logger = self.role_pid(Role::Logger).or(self.last_logger_pid);
        self.last_logger_pid = logger;
        if let Some(r) = foreign.newest(&self.recordings, logger) {
            self.dispatch(Event::Recordings(Box::new(r)));
        }
        if let Some(h) = foreign.newest(&self.histograms, robot) {
            self.last_histogram = Some(h);
        }
        self.on_foreign(&foreign);
        let removed = cleanup::remove_stale_in(&self.cfg.cell.instance, &self.run_dir).removed;
        if removed > 0 {
            self.log("cell", format!("removed {removed} stale node(s)"));
        }
    }

    /// Kills whatever still runs (used when start-up fails).
    pub fn abort(&mut self) {
        self.dispatch(Event::Abort);
        while self.core.phase() != Phase::Done {
            std::thread::sleep(TICK);
            self.reap();
            self.dispatch(Event::Tick);
        }
        cleanup::remove_stale_in(&self.cfg.cell.instance, &self.run_dir);
    }

    /// The pid of process `name` now, if it runs.
    pub fn pid_of(&self, name: &str) -> Option<i32> {
        self.core
            .index_of(name)
            .and_then(|i| self.core.procs()[i].pid)
    }

    /// The cell config in force.
    pub fn config(&self) -> &CellConfig {
        &self.cfg
    }

    /// The supervision core (its state, for tools and tests).
    pub fn core(&self) -> &Core {
        &self.core
    }

    /// The cycle statistics robot-io published last (during a run: at most
    /// 50 cycles old).
    pub fn cycle_stats(&self) -> Option<&CycleStats> {
        self.last_stats.as_ref()
    }

    /// The state→command latency histogram robot-io published last:
    /// (bucket width µs, counts, overflow).
    pub fn latency_histogram(&self) -> Option<&LatencyHistogram> {
        self.last_histogram.as_ref()
    }

    /// The report of the run so far.
    pub fn report(&self) -> RunReport {
        let wall = self
            .running_since
            .map_or(0.0, |t| t.elapsed().as_secs_f64());
        let total = self.t0.elapsed().as_secs_f64().max(1e-9);
        let mut r = RunReport {
            instance: self.cfg.cell.instance.clone(),
            config: self.config_file.clone(),
            rate_hz: self.cfg.cell.rate_hz,
            duration_s: wall,
            launcher_log_dropped: runtime::log_output::dropped(),
            events: self.events.clone(),
            foreign_samples: self.foreign_samples,
            unknown_nodes: self.nodes_ever.clone(),
            ok: self.core.fatal().is_none(),
            ended_by: self
                .core
                .fatal()
                .or(self.core.stop_asked())
                .unwrap_or_default()
                .to_string(),
            ..RunReport::default()
        };
        if let Some(s) = &self.last_stats {
            r.set_cycle_stats(s);
        }
        self.judge_misses(&mut r);
        if self.running_since.is_some() {
            let end = self
                .steal_end_ms
                .unwrap_or_else(crate::report::steal_ms_now);
            r.steal_ms = (end - self.steal_start_ms).max(0.0);
        }
        for (i, p) in self.core.procs().iter().enumerate() {
            let cpu = p.cpu_s();
            r.processes.push(ProcessReport {
                name: p.name.clone(),
                pid: p.pid.map_or(0, |pid| pid as u32),
                state: p.state.to_string(),
                restarts: p.restarts,
                exits: p.exits.clone(),
                last_exit: p.last_exit.clone(),
                down_reason: p.down_reason.clone(),
                cpu_s: cpu,
                cpu_percent: 100.0 * cpu / total,
                processed: p.processed,
                faults: p.faults,
                detail: p.detail.to_string(),
                log_dropped: p.log_dropped,
                unresponsive: p.unresponsive,
                scheduling: self.scheduling.get(i).cloned().unwrap_or_default(),
                generation: p.generation,
                model: p.model.as_ref().map(|m| m.path.clone()),
                inputs: runtime::trust::summaries(&p.inputs[..p.n_inputs as usize]),
                outputs: runtime::trust::output_summaries(&p.outputs[..p.n_outputs as usize]),
                memory: crate::report::MemoryReport::of(
                    &p.memory,
                    self.thread_faults
                        .get(&p.name)
                        .filter(|(tid, _)| *tid == p.memory.tid)
                        .map(|(_, f)| *f),
                ),
            });
        }
        r.cpu_percent_total = r.processes.iter().map(|p| p.cpu_percent).sum();
        r.presses = crate::report::presses(
            &self.press_log,
            &self.truth_log,
            self.cfg.dt(),
            self.detector_n_pre,
        );
        r.press_summary = crate::report::PressSummary::of(&r.presses);
        r
    }
}

impl Supervisor {
    /// Holds the run's misses against the canary's stalls.
    fn judge_misses(&self, r: &mut RunReport) {
        let excuse_ns = u64::from(self.cfg.cell.canary_excuse_us) * 1_000;
        // Without a canary there is no evidence: every miss is the cell's.
        let stalls: &[Stall] = if self.canary.is_some() {
            &self.stalls
        } else {
            &[]
        };
        r.misses_judged =
            crate::misses::judge(r.misses, &self.miss_log, stalls, excuse_ns, self.t0_ns);
        if let Some(c) = &self.canary {
            let counts = c.counts();
            let span_ns = self.t0.elapsed().as_nanos() as u64;
            r.canary = Some(crate::report::CanaryReport {
                period_us: c.plan().period_ns / 1_000,
                excuse_us: excuse_ns / 1_000,
                cpus: c.plan().cpus.clone(),
                scheduling: c.scheduling().to_vec(),
                wakeups: counts.wakeups,
                max_late_ms: counts.max_late_ns as f64 / 1e6,
                stalls: self.stalls.len() as u64,
                coverage_percent: crate::misses::coverage_percent(&self.stalls, excuse_ns, span_ns),
                dropped: counts.dropped,
                late_histogram: counts
                    .late_histogram
                    .iter()
                    .enumerate()
                    .map(|(i, &count)| crate::report::LateBucket {
                        below_us: LATE_BUCKETS_US.get(i).copied(),
                        count,
                    })
                    .collect(),
            });
        }
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        // No orphans and no zombies, whatever path led here.
        if !self.core.live_pids().is_empty() {
            self.abort();
        }
    }
}

/// A refusal when the core gave no answer (it always answers a request).
fn refused(core: &Core, why: &str) -> CommandResponse {
    CommandResponse {
        ok: 0,
        generation: 0,
        message: FixedStr::new(why),
        cell: core.status(),
    }
}

/// Runs `f` on a short-lived thread at nice 10: the clean-up after a child's
/// exit takes the launcher a few milliseconds of CPU while the cell runs,
/// and on a machine that grants no SCHED_FIFO the path processes must win
/// the CPU from it. (A thread, because a process cannot lower its nice
/// value again without privilege; on Linux the nice value is per thread.)
fn at_low_priority<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    std::thread::scope(|s| {
        s.spawn(|| {
            // SAFETY: plain syscall on the calling thread (who = 0).
            unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) };
            f()
        })
        .join()
        .expect("the clean-up thread does not panic")
    })
}
