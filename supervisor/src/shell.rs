//! The supervisor behind `snapcell up`: starts the processes in dependency
//! order, watches their exits and heartbeats, restarts them by policy,
//! puts the arm into safe stop when a critical process fails, serves the
//! command channel, and shuts the cell down in order.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use runtime::cleanup;
use runtime::clock::monotonic_ns;
use runtime::config::{CellConfig, ConfigError, ProcessConfig};
use runtime::ipc::{CellNode, CommandServer, IpcError, Pub, Sub};
use runtime::process::CONFIG_ENV;
use runtime::signals;
use shared_types::services::{
    CELL_COMMAND, CELL_STATUS, CYCLE_STATS, HEARTBEAT, JOINT_STATE, LATENCY_HISTOGRAM,
    MOTION_REFERENCE,
};
use shared_types::{
    CellMode, CellStatus, CommandKind, CommandResponse, CycleStats, FixedStr, Heartbeat,
    JointState, MAX_PROCESSES, MotionStatus, ProcessState, ProcessStatus, RobotMode,
    SupervisedState,
};

use crate::child::{self, Child};
use crate::commands::{self, CellCommand};
use crate::policy::{Decision, RestartTracker};
use crate::report::{Event, ProcessReport, RunReport};

/// The supervisor's tick.
const TICK: Duration = Duration::from_millis(10);
/// How often the CPU time of the children is sampled.
const CPU_SAMPLE: Duration = Duration::from_secs(1);
/// How long the launcher waits for a child to die after SIGKILL.
const KILL_WAIT: Duration = Duration::from_secs(5);
/// How long the ordered shutdown waits for the arm to come to rest.
const REST_TIMEOUT: Duration = Duration::from_secs(2);

/// Options of `snapcell up`.
#[derive(Debug, Clone, Default)]
pub struct UpOptions {
    /// The config file.
    pub config: PathBuf,
    /// Instance name override.
    pub instance: Option<String>,
    /// Stop after this long (headless runs).
    pub duration: Option<Duration>,
    /// Write the JSON report here.
    pub report: Option<PathBuf>,
}

/// Why `snapcell up` failed.
#[derive(Debug, thiserror::Error)]
pub enum UpError {
    /// Bad config (exit status 2).
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Bad usage (exit status 2).
    #[error("{0}")]
    Usage(String),
    /// The instance runs already.
    #[error("instance '{instance}' is already running (live processes: {pids})")]
    AlreadyRunning {
        /// Instance.
        instance: String,
        /// Their pids.
        pids: String,
    },
    /// Transport failure.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// A process could not be started or did not become ready.
    #[error("cannot start process '{process}': {reason}")]
    Start {
        /// Process.
        process: String,
        /// Why.
        reason: String,
    },
    /// The report could not be written.
    #[error("cannot write report '{path}': {source}")]
    Report {
        /// Path.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
}

struct Proc {
    name: String,
    cfg: ProcessConfig,
    path: PathBuf,
    child: Option<Child>,
    state: SupervisedState,
    tracker: RestartTracker,
    restarts: u32,
    exits: Vec<String>,
    last_exit: String,
    restart_at: Option<Instant>,
    spawned_at: Option<Instant>,
    last_hb: Option<Instant>,
    processed: u64,
    faults: u64,
    detail: FixedStr<160>,
    cpu_done_s: f64,
    cpu_live_s: f64,
    unresponsive: u32,
    /// Model generation (0 at start, +1 per hot swap) and the swapped-in
    /// model a restart must run again.
    generation: u32,
    model: Option<SwappedModel>,
    /// A hot swap in progress: the new instance, until it is ready.
    successor: Option<Successor>,
    /// Instances a swap replaced or gave up on, until they have exited
    /// (SIGKILL after [`RETIRE_TIMEOUT`]).
    retiring: Vec<(Child, Instant)>,
}

/// A swapped-in model: its file and the text the launcher checked.
#[derive(Clone)]
struct SwappedModel {
    path: String,
    text: String,
}

/// The new instance of a process being hot-swapped in.
struct Successor {
    child: Child,
    model: SwappedModel,
    generation: u32,
    spawned_at: Instant,
    /// Ready and its window full (it has classified a window's worth).
    ready: bool,
    /// What its last heartbeat said (shown once it has taken over).
    detail: FixedStr<160>,
    processed: u64,
}

impl Proc {
    fn status(&self, now: Instant) -> ProcessStatus {
        ProcessStatus {
            name: FixedStr::new(&self.name),
            pid: self.child.as_ref().map_or(0, |c| c.pid as u32),
            state: self.state.code(),
            restarts: self.restarts,
            critical: u32::from(self.cfg.critical),
            heartbeat_age_ms: self
                .last_hb
                .map_or(u32::MAX, |t| now.duration_since(t).as_millis() as u32),
            processed: self.processed,
            faults: self.faults,
            last_exit: FixedStr::new(&self.last_exit),
            detail: self.detail,
        }
    }

    fn alive(&self) -> bool {
        self.child.is_some()
    }
}

/// The running cell.
pub struct Supervisor {
    cfg: CellConfig,
    config_file: String,
    config_text: String,
    procs: Vec<Proc>,
    _node: CellNode,
    heartbeats: Sub<Heartbeat>,
    states: Sub<JointState>,
    stats: Sub<CycleStats>,
    status: Pub<CellStatus>,
    commands: Pub<shared_types::CellCommand>,
    command_seq: u64,
    server: CommandServer,
    mode: CellMode,
    status_seq: u64,
    t0: Instant,
    running_since: Option<Instant>,
    events: Vec<Event>,
    last_stats: Option<CycleStats>,
    histograms: Sub<shared_types::LatencyHistogram>,
    /// dmp's references: which primitive of the task sequence runs.
    references: Sub<shared_types::MotionReference>,
    /// Progress handed to a restarted dmp: the running primitive (once a
    /// sequence ran) and the DMP files queued by `ctl dmp run`.
    dmp_primitive: Option<u32>,
    queued: Vec<String>,
    last_histogram: Option<shared_types::LatencyHistogram>,
    scheduling: Vec<String>,
    robot_mode: Option<RobotMode>,
    stop_asked: Option<String>,
    fatal: Option<String>,
    cpu_sampled: Instant,
    steal_start_ms: f64,
    steal_end_ms: Option<f64>,
    /// How the last hot swap ended ("generation N took over" / "... failed").
    last_swap: Option<String>,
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
        if cfg.dmp.mode == runtime::config::DmpMode::Tasks {
            // A bad DMP file is refused before anything starts.
            dmp_process::load_primitives(&cfg).map_err(|message| {
                UpError::Config(ConfigError::Invalid {
                    file: opts.config.display().to_string(),
                    key: "dmp.tasks".into(),
                    message,
                })
            })?;
        }
        if cfg.classifier.detector == runtime::config::DetectorKind::Rnn
            && let Some(model) = &cfg.classifier.model
        {
            // A bad model file is refused before anything starts.
            classifier::detector::load_model(model, cfg.robot.joints as usize, cfg.cell.rate_hz)
                .map_err(|message| {
                    UpError::Config(ConfigError::Invalid {
                        file: opts.config.display().to_string(),
                        key: "classifier.model".into(),
                        message,
                    })
                })?;
        }
        let config_dir = opts
            .config
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        let mut procs = Vec::new();
        for name in cfg.start_order() {
            let pc = cfg.processes[&name].clone();
            // Until the launcher runs the programs built into `snapcell`, a
            // role without a binary runs the role's own executable.
            let binary = pc
                .binary
                .clone()
                .unwrap_or_else(|| format!("snapcell-{}", pc.role));
            let path = child::locate(&binary, &config_dir).map_err(|reason| {
                UpError::Config(ConfigError::Invalid {
                    file: opts.config.display().to_string(),
                    key: format!("processes.{name}.binary"),
                    message: reason,
                })
            })?;
            procs.push(Proc {
                tracker: RestartTracker::new(&pc),
                name,
                cfg: pc,
                path,
                child: None,
                state: SupervisedState::Pending,
                restarts: 0,
                exits: Vec::new(),
                last_exit: String::new(),
                restart_at: None,
                spawned_at: None,
                last_hb: None,
                processed: 0,
                faults: 0,
                detail: FixedStr::empty(),
                cpu_done_s: 0.0,
                cpu_live_s: 0.0,
                unresponsive: 0,
                generation: 0,
                model: None,
                successor: None,
                retiring: Vec::new(),
            });
        }
        if procs.len() > MAX_PROCESSES {
            return Err(UpError::Usage(format!(
                "{} processes; at most {MAX_PROCESSES}",
                procs.len()
            )));
        }
        runtime::ipc::quiet_iceoryx_logs();
        signals::install();
        // Children must be reapable (an inherited SIG_IGN would reap them
        // behind the launcher's back).
        // SAFETY: restoring the default disposition of SIGCHLD.
        unsafe { libc::signal(libc::SIGCHLD, libc::SIG_DFL) };
        let instance = cfg.cell.instance.clone();
        let found = cleanup::remove_stale(&instance);
        // Clients (console, recorders) may come and go; a live launcher or
        // cell process means the instance runs.
        let live: Vec<String> = found
            .alive
            .iter()
            .filter(|(_, n)| n == "launcher" || procs.iter().any(|p| &p.name == n))
            .map(|(p, n)| format!("{n} pid {p}"))
            .collect();
        if !live.is_empty() {
            let pids = live;
            return Err(UpError::AlreadyRunning {
                instance,
                pids: pids.join(", "),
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
        let histograms = node.subscriber(LATENCY_HISTOGRAM)?;
        // Subscribed before the path runs: joining later would cost dmp a
        // connection set-up inside a send.
        let references = node.subscriber(MOTION_REFERENCE)?;
        let status = node.publisher(CELL_STATUS)?;
        let commands = node.publisher(CELL_COMMAND)?;
        let server = node.command_server()?;
        let config_text = cfg.to_toml();
        let mut sup = Self {
            cfg,
            config_file: opts.config.display().to_string(),
            config_text,
            procs,
            _node: node,
            heartbeats,
            states,
            stats,
            status,
            commands,
            command_seq: 0,
            server,
            mode: CellMode::Starting,
            status_seq: 0,
            t0: Instant::now(),
            running_since: None,
            events: Vec::new(),
            last_stats: None,
            histograms,
            references,
            dmp_primitive: None,
            queued: Vec::new(),
            last_histogram: None,
            scheduling: Vec::new(),
            robot_mode: None,
            stop_asked: None,
            fatal: None,
            cpu_sampled: Instant::now(),
            steal_start_ms: 0.0,
            steal_end_ms: None,
            last_swap: None,
        };
        if found.removed > 0 {
            sup.event(
                "cell",
                format!("removed {} stale node(s) of a crashed run", found.removed),
            );
        }
        Ok(sup)
    }

    fn event(&mut self, process: &str, what: String) {
        let t_ms = self.t0.elapsed().as_millis() as u64;
        tracing::info!("[{t_ms} ms] {process}: {what}");
        self.events.push(Event {
            t_ms,
            process: process.into(),
            what,
        });
    }

    fn set_mode(&mut self, mode: CellMode) {
        if self.mode != mode {
            self.mode = mode;
            self.event("cell", format!("mode {mode}"));
            self.publish_status();
        }
    }

    fn cell_status(&self) -> CellStatus {
        let now = Instant::now();
        let mut s = CellStatus {
            seq: self.status_seq,
            stamp_ns: monotonic_ns(),
            mode: self.mode.code(),
            n_processes: self.procs.len() as u32,
            launcher_pid: std::process::id(),
            ..CellStatus::default()
        };
        for (slot, p) in s.processes.iter_mut().zip(&self.procs) {
            *slot = p.status(now);
        }
        s
    }

    fn publish_status(&mut self) {
        self.status_seq += 1;
        let s = self.cell_status();
        self.status.send(&s);
    }

    fn spawn(&mut self, i: usize) -> Result<(), String> {
        let mut envs = vec![(CONFIG_ENV, self.config_text.clone())];
        // A restarted dmp carries on with the primitive its predecessor ran.
        // (Where there is a sequence: the config's tasks or queued files.
        // A file queued but not started yet still counts, as index 0 of a
        // sequence of queued files when the dmp was holding.)
        let sequence =
            self.cfg.dmp.mode == runtime::config::DmpMode::Tasks || !self.queued.is_empty();
        if self.procs[i].name == "dmp" && !self.procs[i].exits.is_empty() && sequence {
            let r = dmp_process::resume::Resume {
                primitive: self.dmp_primitive.unwrap_or(0),
                queued: self.queued.clone(),
            };
            envs.push((dmp_process::resume::RESUME_ENV, r.to_env()));
            let what = format!("resuming at primitive {}", r.primitive + 1);
            self.event("dmp", what);
        }
        // A classifier restarted after a swap runs the swapped-in model.
        if let Some(m) = &self.procs[i].model {
            envs.push((classifier::MODEL_ENV, m.path.clone()));
            envs.push((classifier::MODEL_TEXT_ENV, m.text.clone()));
            envs.push((
                classifier::GENERATION_ENV,
                self.procs[i].generation.to_string(),
            ));
        }
        let envs: Vec<(&str, &str)> = envs.iter().map(|(k, v)| (*k, v.as_str())).collect();
        let mut args = vec!["--name".to_string(), self.procs[i].name.clone()];
        args.extend(self.procs[i].cfg.args.iter().cloned());
        let rt = &self.procs[i].cfg.realtime;
        let affinity =
            (!rt.cpu_affinity.is_empty()).then(|| runtime::rt::CpuSet::of(&rt.cpu_affinity));
        let child = child::spawn(&self.procs[i].path, &args, &envs, rt.nice, affinity)
            .map_err(|e| format!("{}: {e}", self.procs[i].path.display()))?;
        let p = &mut self.procs[i];
        let pid = child.pid;
        p.child = Some(child);
        p.state = SupervisedState::Starting;
        p.spawned_at = Some(Instant::now());
        p.last_hb = None;
        p.cpu_live_s = 0.0;
        let name = p.name.clone();
        self.event(&name, format!("started, pid {pid}"));
        Ok(())
    }

    /// One pass of supervision: commands, heartbeats, exits, restarts,
    /// stalls, status.
    fn tick(&mut self) {
        let status = self.cell_status();
        let swap_ready = self.swap_ready();
        let last_swap = self.last_swap.clone();
        let mut stop = None;
        let mut swap = None;
        let mut log = Vec::new();
        let mut answer = Answer {
            cfg: &self.cfg,
            status: &status,
            commands: &self.commands,
            seq: &mut self.command_seq,
            stop: &mut stop,
            log: &mut log,
            queued: &mut self.queued,
            swap: &mut swap,
            swap_ready,
            last_swap: last_swap.as_deref(),
        };
        self.server.serve(|line| answer.answer(line));
        if let Some(model) = swap.take()
            && let Some(i) = self.procs.iter().position(|p| p.name == "classifier")
        {
            self.start_swap(i, model);
        }
        for l in log {
            if !l.starts_with("command 'status'") {
                self.event("cell", l);
            }
        }
        if let Some(why) = stop
            && self.stop_asked.is_none()
        {
            self.event("cell", format!("stop requested ({why})"));
            self.stop_asked = Some(why);
        }
        if let Some(s) = self.states.latest() {
            self.robot_mode = s.robot_mode();
        }
        if let Some(s) = self.stats.latest() {
            self.last_stats = Some(s);
        }
        if let Some(h) = self.histograms.latest() {
            self.last_histogram = Some(h);
        }
        if let Some(r) = self.references.latest()
            && matches!(
                r.motion_status(),
                Some(MotionStatus::Executing | MotionStatus::Done)
            )
        {
            self.dmp_primitive = Some(r.primitive);
        }
        let now = Instant::now();
        let mut ready_events = Vec::new();
        let procs = &mut self.procs;
        self.heartbeats.for_each(|hb| {
            let Some(p) = procs.iter_mut().find(|p| p.name == hb.process.as_str()) else {
                return;
            };
            if let Some(succ) = &mut p.successor
                && succ.child.pid as u32 == hb.pid
            {
                // Ready once its window is full: the old generation
                // decides until the new one can.
                succ.ready |= matches!(
                    hb.process_state(),
                    Some(ProcessState::Ready | ProcessState::Running)
                ) && hb.processed >= snapfit::model::MAX_WINDOW as u64;
                succ.detail = hb.detail;
                succ.processed = hb.processed;
                return;
            }
            if p.child.as_ref().map(|c| c.pid as u32) != Some(hb.pid) {
                return; // from a previous instance of the process
            }
            p.last_hb = Some(now);
            p.processed = hb.processed;
            p.faults = hb.faults;
            p.detail = hb.detail;
            let ready = matches!(
                hb.process_state(),
                Some(ProcessState::Ready | ProcessState::Running | ProcessState::Faulted)
            );
            match p.state {
                SupervisedState::Starting if ready => {
                    p.state = SupervisedState::Running;
                    let ms = p
                        .spawned_at
                        .map_or(0, |t| now.duration_since(t).as_millis());
                    ready_events.push((p.name.clone(), format!("ready after {ms} ms")));
                }
                SupervisedState::Unresponsive => {
                    p.state = SupervisedState::Running;
                    ready_events.push((p.name.clone(), "responsive again".to_string()));
                }
                _ => {}
            }
        });
        for (n, w) in ready_events {
            self.event(&n, w);
        }
        if now.duration_since(self.cpu_sampled) >= CPU_SAMPLE {
            self.sample_cpu();
        }
        self.reap_and_restart(now);
        self.advance_swaps(now);
        self.check_stalls(now);
        self.update_mode();
        self.publish_status();
    }

    /// The generation a swap of the classifier would start now, or why
    /// none can: the cell must run (or be in safe stop), the classifier must
    /// run, and no other swap may be under way.
    fn swap_ready(&self) -> Result<u32, String> {
        let p = self
            .procs
            .iter()
            .find(|p| p.name == "classifier")
            .ok_or("this cell has no classifier")?;
        if !matches!(self.mode, CellMode::Running | CellMode::SafeStop) {
            return Err(format!("the cell is {}; swap while it runs", self.mode));
        }
        if p.successor.is_some() || !p.retiring.is_empty() {
            return Err("a swap is in progress; wait until it is done".into());
        }
        if p.child.is_none() || p.state != SupervisedState::Running {
            return Err(format!("the classifier is {}; swap when it runs", p.state));
        }
        Ok(p.generation + 1)
    }

    /// Starts the successor of process `i` on `model` (make before break:
    /// the running instance goes on until the successor is ready).
    fn start_swap(&mut self, i: usize, model: SwappedModel) {
        let generation = self.procs[i].generation + 1;
        let envs = [
            (CONFIG_ENV, self.config_text.as_str()),
            (classifier::MODEL_ENV, model.path.as_str()),
            (classifier::MODEL_TEXT_ENV, model.text.as_str()),
            (classifier::GENERATION_ENV, &generation.to_string()),
        ];
        let mut args = vec!["--name".to_string(), self.procs[i].name.clone()];
        args.extend(self.procs[i].cfg.args.iter().cloned());
        let rt = &self.procs[i].cfg.realtime;
        let affinity =
            (!rt.cpu_affinity.is_empty()).then(|| runtime::rt::CpuSet::of(&rt.cpu_affinity));
        let name = self.procs[i].name.clone();
        match child::spawn(&self.procs[i].path, &args, &envs, rt.nice, affinity) {
            Ok(child) => {
                let pid = child.pid;
                self.procs[i].successor = Some(Successor {
                    child,
                    model: model.clone(),
                    generation,
                    spawned_at: Instant::now(),
                    ready: false,
                    detail: FixedStr::empty(),
                    processed: 0,
                });
                self.event(
                    &name,
                    format!(
                        "swap: generation {generation} started, pid {pid}, model '{}'",
                        model.path
                    ),
                );
            }
            Err(e) => {
                let what = format!("generation {generation} failed: cannot start: {e}");
                self.event(&name, format!("swap: {what}"));
                self.last_swap = Some(what);
            }
        }
    }

    /// Hands over to ready successors, gives up on failed ones, and reaps
    /// the instances they replaced.
    fn advance_swaps(&mut self, now: Instant) {
        let ready_timeout = Duration::from_millis(u64::from(self.cfg.cell.ready_timeout_ms));
        let shutting_down = self.mode == CellMode::ShuttingDown;
        let mut events = Vec::new();
        let mut outcome = None;
        for p in &mut self.procs {
            if let Some(succ) = p.successor.take() {
                let generation = succ.generation;
                let failed = if shutting_down {
                    Some((None, "the cell is shutting down".to_string()))
                } else if let Some(r) = succ.child.try_reap() {
                    let why = format!("exited before it was ready: {}", r.exit.describe());
                    Some((Some(r), why))
                } else if !succ.ready && now.duration_since(succ.spawned_at) > ready_timeout {
                    let why = format!("not ready within {} ms", ready_timeout.as_millis());
                    Some((None, why))
                } else {
                    None
                };
                match failed {
                    Some((reaped, why)) => {
                        match reaped {
                            Some(r) => p.cpu_done_s += r.cpu_s,
                            None => {
                                // Killed, and reaped with the retired ones.
                                succ.child.signal_group(libc::SIGKILL);
                                p.retiring.push((succ.child, now));
                            }
                        }
                        let what = format!("generation {generation} failed: {why}");
                        events.push((
                            p.name.clone(),
                            format!("swap: {what}; generation {} runs on", p.generation),
                        ));
                        outcome = Some(what);
                    }
                    None if succ.ready => {
                        let ms = now.duration_since(succ.spawned_at).as_millis();
                        if let Some(old) = p.child.take() {
                            old.signal_group(libc::SIGTERM);
                            // Its CPU time is counted when it is reaped.
                            p.cpu_live_s = 0.0;
                            p.retiring.push((old, now));
                        }
                        let from = p.generation;
                        p.child = Some(succ.child);
                        p.generation = generation;
                        p.model = Some(succ.model.clone());
                        p.state = SupervisedState::Running;
                        p.restart_at = None;
                        p.spawned_at = Some(succ.spawned_at);
                        p.last_hb = Some(now);
                        p.detail = succ.detail;
                        p.processed = succ.processed;
                        events.push((
                            p.name.clone(),
                            format!(
                                "swap: generation {generation} took over after {ms} ms (model '{}'); generation {from} stopping",
                                succ.model.path
                            ),
                        ));
                        outcome = Some(format!("generation {generation} took over"));
                    }
                    None => p.successor = Some(succ),
                }
            }
            let mut still = Vec::new();
            for (old, since) in p.retiring.drain(..) {
                if let Some(r) = old.try_reap() {
                    p.cpu_done_s += r.cpu_s;
                    events.push((
                        p.name.clone(),
                        format!(
                            "swap: replaced instance pid {} stopped: {}",
                            old.pid,
                            r.exit.describe()
                        ),
                    ));
                } else {
                    if now.duration_since(since) > RETIRE_TIMEOUT {
                        old.signal_group(libc::SIGKILL);
                    }
                    still.push((old, since));
                }
            }
            p.retiring = still;
        }
        if outcome.is_some() {
            self.last_swap = outcome;
        }
        for (n, w) in events {
            self.event(&n, w);
        }
    }

    fn sample_cpu(&mut self) {
        self.cpu_sampled = Instant::now();
        for p in &mut self.procs {
            if let Some(cpu) = p.child.as_ref().and_then(Child::cpu_s) {
                p.cpu_live_s = cpu;
            }
        }
    }

    fn reap_and_restart(&mut self, now: Instant) {
        let mut exited = Vec::new();
        for (i, p) in self.procs.iter_mut().enumerate() {
            if let Some(r) = p.child.as_ref().and_then(Child::try_reap) {
                p.cpu_done_s += r.cpu_s;
                p.cpu_live_s = 0.0;
                p.child = None;
                exited.push((i, r.exit));
            }
        }
        for (i, exit) in exited {
            let reason = exit.describe();
            let name = self.procs[i].name.clone();
            self.procs[i].last_exit = reason.clone();
            self.procs[i].exits.push(reason.clone());
            let stopping = self.mode == CellMode::ShuttingDown;
            if stopping {
                self.procs[i].state = SupervisedState::Stopped;
                self.event(&name, format!("stopped: {reason}"));
                continue;
            }
            self.event(&name, format!("exited: {reason}"));
            let instance = self.cfg.cell.instance.clone();
            let removed = at_low_priority(|| cleanup::remove_stale(&instance).removed);
            if removed > 0 {
                self.event(&name, format!("removed {removed} stale node(s)"));
            }
            let now_ms = self.t0.elapsed().as_millis() as u64;
            let decision = self.procs[i].tracker.on_exit(exit, now_ms);
            let critical = self.procs[i].cfg.critical;
            match decision {
                Decision::RestartAfter(ms) => {
                    self.procs[i].state = SupervisedState::Restarting;
                    self.procs[i].restart_at = Some(now + Duration::from_millis(ms));
                    self.event(&name, format!("restart in {ms} ms"));
                }
                Decision::NoRestart | Decision::BudgetExhausted => {
                    self.procs[i].state = SupervisedState::Failed;
                    let why = if decision == Decision::NoRestart {
                        format!("not restarted (restart = {:?})", self.procs[i].cfg.restart)
                    } else {
                        format!(
                            "not restarted: {} restarts within {} s",
                            self.procs[i].cfg.max_restarts, self.procs[i].cfg.restart_window_s
                        )
                    };
                    self.event(&name, why.clone());
                    if critical && self.fatal.is_none() {
                        self.fatal =
                            Some(format!("critical process '{name}' failed: {reason}; {why}"));
                    }
                }
            }
            if critical {
                self.set_mode(CellMode::SafeStop);
            }
        }
        if self.mode == CellMode::ShuttingDown {
            return;
        }
        let due: Vec<usize> = self
            .procs
            .iter()
            .enumerate()
            .filter(|(_, p)| {
                p.state == SupervisedState::Restarting && p.restart_at.is_some_and(|t| t <= now)
            })
            .map(|(i, _)| i)
            .collect();
        for i in due {
            self.procs[i].restart_at = None;
            self.procs[i].restarts += 1;
            if let Err(e) = self.spawn(i) {
                let name = self.procs[i].name.clone();
                self.procs[i].state = SupervisedState::Failed;
                self.event(&name, format!("restart failed: {e}"));
                if self.procs[i].cfg.critical {
                    self.fatal = Some(format!("critical process '{name}' cannot restart: {e}"));
                }
            }
        }
    }

    fn check_stalls(&mut self, now: Instant) {
        let stall = Duration::from_millis(u64::from(self.cfg.cell.stall_timeout_ms));
        let ready = Duration::from_millis(u64::from(self.cfg.cell.ready_timeout_ms));
        let mut events = Vec::new();
        for p in &mut self.procs {
            match p.state {
                SupervisedState::Running
                    if p.last_hb.is_some_and(|t| now.duration_since(t) > stall) =>
                {
                    p.state = SupervisedState::Unresponsive;
                    p.unresponsive += 1;
                    events.push((
                        p.name.clone(),
                        format!("unresponsive: no heartbeat for {} ms", stall.as_millis()),
                    ));
                }
                SupervisedState::Unresponsive
                    if p.cfg.critical
                        && p.last_hb.is_some_and(|t| now.duration_since(t) > 2 * stall) =>
                {
                    // A hung critical process is killed, so its restart
                    // policy can bring it back.
                    if let Some(c) = &p.child {
                        c.signal_group(libc::SIGKILL);
                        p.last_hb = None;
                        events.push((
                            p.name.clone(),
                            format!("no heartbeat for {} ms: killed", 2 * stall.as_millis()),
                        ));
                    }
                }
                SupervisedState::Starting
                    if p.spawned_at.is_some_and(|t| now.duration_since(t) > ready) =>
                {
                    if let Some(c) = &p.child {
                        c.signal_group(libc::SIGKILL);
                    }
                    events.push((
                        p.name.clone(),
                        format!("not ready within {} ms: killed", ready.as_millis()),
                    ));
                }
                _ => {}
            }
        }
        for (n, w) in events {
            self.event(&n, w);
        }
    }

    /// Running when every critical process runs; safe stop while one is down.
    fn update_mode(&mut self) {
        if matches!(self.mode, CellMode::Starting | CellMode::ShuttingDown) {
            return;
        }
        // A critical process that stopped answering counts as down.
        let critical_ok = self
            .procs
            .iter()
            .filter(|p| p.cfg.critical)
            .all(|p| p.state == SupervisedState::Running);
        if critical_ok && self.mode == CellMode::SafeStop {
            self.set_mode(CellMode::Running);
        } else if !critical_ok && self.mode == CellMode::Running {
            self.set_mode(CellMode::SafeStop);
        }
    }

    fn sleep_tick(&mut self) {
        std::thread::sleep(TICK);
        self.tick();
    }

    /// Starts every process in dependency order, each after the previous
    /// reported readiness.
    pub fn start(&mut self) -> Result<(), UpError> {
        self.publish_status();
        let ready_timeout = Duration::from_millis(u64::from(self.cfg.cell.ready_timeout_ms));
        for i in 0..self.procs.len() {
            let name = self.procs[i].name.clone();
            self.spawn(i).map_err(|reason| UpError::Start {
                process: name.clone(),
                reason,
            })?;
            let t = Instant::now();
            loop {
                self.sleep_tick();
                match self.procs[i].state {
                    SupervisedState::Running => break,
                    SupervisedState::Starting if t.elapsed() <= ready_timeout => {}
                    _ => {
                        let reason = if self.procs[i].last_exit.is_empty() {
                            format!("not ready within {} ms", ready_timeout.as_millis())
                        } else {
                            format!("exited before it was ready: {}", self.procs[i].last_exit)
                        };
                        return Err(UpError::Start {
                            process: name,
                            reason,
                        });
                    }
                }
                if signals::stop_requested() {
                    return Err(UpError::Start {
                        process: name,
                        reason: "interrupted".into(),
                    });
                }
            }
        }
        self.running_since = Some(Instant::now());
        self.steal_start_ms = crate::report::steal_ms_now();
        // What the OS granted each process, seen from outside.
        self.scheduling = self
            .procs
            .iter()
            .map(|p| p.child.as_ref().map_or_else(String::new, Child::scheduling))
            .collect();
        if let Some(f) = &self.fatal {
            return Err(UpError::Start {
                process: "cell".into(),
                reason: f.clone(),
            });
        }
        // A critical process that failed during the start-up is being
        // restarted: the cell starts in safe stop and runs once it is back.
        self.mode = CellMode::SafeStop;
        self.update_mode();
        if self.mode == CellMode::SafeStop {
            self.publish_status();
        }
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
        let until = duration.map(|d| Instant::now() + d);
        loop {
            // Sleep a tick, or exactly to the end of the run if that is sooner.
            let nap = until.map_or(TICK, |u| {
                TICK.min(u.saturating_duration_since(Instant::now()))
            });
            std::thread::sleep(nap);
            self.tick();
            hook(self);
            if signals::stop_requested() {
                self.stop_asked.get_or_insert_with(|| "signal".into());
            }
            if until.is_some_and(|u| Instant::now() >= u) {
                self.stop_asked
                    .get_or_insert_with(|| "duration elapsed".into());
            }
            if self.stop_asked.is_some() || self.fatal.is_some() {
                return;
            }
        }
    }

    /// Safe stop, then every process stopped in reverse start order
    /// (SIGTERM, SIGKILL after the shutdown timeout), then cleanup.
    pub fn shutdown(&mut self) {
        self.sample_cpu();
        self.steal_end_ms = Some(crate::report::steal_ms_now());
        self.set_mode(CellMode::ShuttingDown);
        let t = Instant::now();
        while t.elapsed() < REST_TIMEOUT
            && self.procs.iter().any(|p| p.name == "robot-io" && p.alive())
            && !matches!(self.robot_mode, Some(RobotMode::Stopped | RobotMode::Idle))
        {
            self.sleep_tick();
        }
        if self.procs.iter().any(|p| p.name == "robot-io" && p.alive()) {
            let m = self.robot_mode.map_or("unknown".into(), |m| m.to_string());
            self.event("robot-io", format!("arm {m} before shutdown"));
        }
        // A swap in progress is given up; a replaced instance is waited for.
        self.advance_swaps(Instant::now());
        let t = Instant::now();
        while self.procs.iter().any(|p| !p.retiring.is_empty())
            && signals::signal_count() < 2
            && t.elapsed() < RETIRE_TIMEOUT + KILL_WAIT
        {
            self.sleep_tick();
        }
        let timeout = Duration::from_millis(u64::from(self.cfg.cell.shutdown_timeout_ms));
        for i in (0..self.procs.len()).rev() {
            if let Some(c) = &self.procs[i].child {
                c.signal_group(libc::SIGTERM);
            } else {
                if !matches!(self.procs[i].state, SupervisedState::Failed) {
                    self.procs[i].state = SupervisedState::Stopped;
                }
                continue;
            }
            let t = Instant::now();
            while self.procs[i].alive() && t.elapsed() < timeout {
                // Force after a second Ctrl-C.
                if signals::signal_count() >= 2 {
                    break;
                }
                self.sleep_tick();
            }
            if let Some(c) = &self.procs[i].child {
                let name = self.procs[i].name.clone();
                c.signal_group(libc::SIGKILL);
                self.event(&name, "did not stop in time: SIGKILL".into());
                let t = Instant::now();
                while self.procs[i].alive() && t.elapsed() < KILL_WAIT {
                    self.sleep_tick();
                }
            }
        }
        // The final statistics robot-io published on its way out.
        if let Some(s) = self.stats.latest() {
            self.last_stats = Some(s);
        }
        if let Some(h) = self.histograms.latest() {
            self.last_histogram = Some(h);
        }
        let removed = cleanup::remove_stale(&self.cfg.cell.instance).removed;
        if removed > 0 {
            self.event("cell", format!("removed {removed} stale node(s)"));
        }
    }

    /// The pid of process `name` now, if it runs.
    pub fn pid_of(&self, name: &str) -> Option<i32> {
        self.procs
            .iter()
            .find(|p| p.name == name)
            .and_then(|p| p.child.as_ref().map(|c| c.pid))
    }

    /// The cell config in force.
    pub fn config(&self) -> &CellConfig {
        &self.cfg
    }

    /// The state→command latency histogram robot-io published last:
    /// (bucket width µs, counts, overflow).
    pub fn latency_histogram(&self) -> Option<&shared_types::LatencyHistogram> {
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
            events: self.events.clone(),
            ok: self.fatal.is_none(),
            ended_by: self
                .fatal
                .clone()
                .or_else(|| self.stop_asked.clone())
                .unwrap_or_default(),
            ..RunReport::default()
        };
        if let Some(s) = &self.last_stats {
            r.set_cycle_stats(s);
        }
        if self.running_since.is_some() {
            let end = self
                .steal_end_ms
                .unwrap_or_else(crate::report::steal_ms_now);
            r.steal_ms = (end - self.steal_start_ms).max(0.0);
        }
        for (i, p) in self.procs.iter().enumerate() {
            let cpu = p.cpu_done_s + p.cpu_live_s;
            r.processes.push(ProcessReport {
                name: p.name.clone(),
                pid: p.child.as_ref().map_or(0, |c| c.pid as u32),
                state: p.state.to_string(),
                restarts: p.restarts,
                exits: p.exits.clone(),
                last_exit: p.last_exit.clone(),
                cpu_s: cpu,
                cpu_percent: 100.0 * cpu / total,
                processed: p.processed,
                faults: p.faults,
                unresponsive: p.unresponsive,
                scheduling: self.scheduling.get(i).cloned().unwrap_or_default(),
                generation: p.generation,
                model: p.model.as_ref().map(|m| m.path.clone()),
            });
        }
        r.cpu_percent_total = r.processes.iter().map(|p| p.cpu_percent).sum();
        r
    }

    /// Kills whatever still runs (used when start-up fails).
    pub fn abort(&mut self) {
        // Exits are recorded from now on, never restarted.
        self.mode = CellMode::ShuttingDown;
        for p in &mut self.procs {
            p.restart_at = None;
            if let Some(c) = &p.child {
                c.signal_group(libc::SIGKILL);
            }
            // A successor or a replaced instance dies too, and is reaped.
            let others = p
                .successor
                .take()
                .map(|s| s.child)
                .into_iter()
                .chain(p.retiring.drain(..).map(|(c, _)| c));
            for c in others {
                c.signal_group(libc::SIGKILL);
                let t = Instant::now();
                while c.try_reap().is_none() && t.elapsed() < KILL_WAIT {
                    std::thread::sleep(TICK);
                }
            }
        }
        let t = Instant::now();
        while self.procs.iter().any(Proc::alive) && t.elapsed() < KILL_WAIT {
            std::thread::sleep(TICK);
            self.reap_and_restart(Instant::now());
        }
        cleanup::remove_stale(&self.cfg.cell.instance);
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        // No orphans and no zombies, whatever path led here.
        if self
            .procs
            .iter()
            .any(|p| p.alive() || p.successor.is_some() || !p.retiring.is_empty())
        {
            self.abort();
        }
    }
}

/// The largest model file `ctl swap` reads (a 7-channel model is about
/// 3 KiB).
const MAX_MODEL_FILE: u64 = 1 << 20;

/// Reads a regular file of at most `limit` bytes through one handle (so it
/// cannot be swapped for a FIFO or a huge file between check and read).
fn read_small_file(path: &Path, limit: u64) -> Result<String, String> {
    use std::io::Read;
    let f = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let m = f.metadata().map_err(|e| e.to_string())?;
    if !m.is_file() {
        return Err("not a regular file".into());
    }
    if m.len() > limit {
        return Err(format!(
            "{} bytes, more than a model has ({limit} at most)",
            m.len()
        ));
    }
    let mut text = String::new();
    f.take(limit)
        .read_to_string(&mut text)
        .map_err(|e| e.to_string())?;
    Ok(text)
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

/// How long a replaced instance may take to exit after SIGTERM.
const RETIRE_TIMEOUT: Duration = Duration::from_secs(3);

/// The largest DMP file `ctl dmp run` reads (a 7-joint DMP with 50 basis
/// functions is about 10 KiB).
const MAX_DMP_FILE: u64 = 1 << 20;

/// What answering a command line may change.
struct Answer<'a> {
    cfg: &'a CellConfig,
    status: &'a CellStatus,
    commands: &'a Pub<shared_types::CellCommand>,
    seq: &'a mut u64,
    stop: &'a mut Option<String>,
    log: &'a mut Vec<String>,
    queued: &'a mut Vec<String>,
    /// A swap asked for (a model file), the generation it would start or
    /// why none can, and how the last one ended.
    swap: &'a mut Option<SwappedModel>,
    swap_ready: Result<u32, String>,
    last_swap: Option<&'a str>,
}

impl Answer<'_> {
    /// Checks a hot swap: only the classifier swaps, one swap at a time,
    /// onto a model file that loads for this arm.
    fn swap(&mut self, process: &str, file: &str) -> Result<String, String> {
        if process != "classifier" {
            return Err(format!(
                "'{process}' cannot be swapped; only the classifier can"
            ));
        }
        let generation = self.swap_ready.clone()?;
        let abs = std::path::absolute(file)
            .map(|p| p.display().to_string())
            .unwrap_or(file.to_string());
        let text = read_small_file(Path::new(&abs), MAX_MODEL_FILE)
            .map_err(|e| format!("model file '{abs}': {e}"))?;
        let model =
            snapfit::model::Model::parse(&text).map_err(|e| format!("model file {abs}: {e}"))?;
        classifier::detector::check_fits(
            &model,
            Path::new(&abs),
            self.cfg.robot.joints as usize,
            self.cfg.cell.rate_hz,
        )?;
        *self.swap = Some(SwappedModel {
            path: abs.clone(),
            text,
        });
        // One swap per tick: a second request in the same batch waits.
        self.swap_ready = Err("a swap is in progress; wait until it is done".into());
        Ok(format!(
            "swapping the classifier to '{abs}' (generation {generation}); it takes over when ready"
        ))
    }

    fn send(&mut self, kind: CommandKind, joints: &[u32], args: [f64; 4], text: &str) -> bool {
        *self.seq += 1;
        let mask = joints.iter().fold(0u32, |m, j| m | (1 << j));
        self.commands.send(&shared_types::CellCommand {
            seq: *self.seq,
            kind: kind.code(),
            joints: mask,
            args,
            text: FixedStr::new(text),
        })
    }

    fn check_joints(&self, joints: &[u32]) -> Result<(), String> {
        match joints.iter().find(|&&j| j >= self.cfg.robot.joints) {
            Some(j) => Err(format!(
                "joint {j} does not exist (the arm has {} joints)",
                self.cfg.robot.joints
            )),
            None => Ok(()),
        }
    }

    fn answer(&mut self, line: &str) -> CommandResponse {
        let result: Result<String, String> = match commands::parse(line) {
            Ok(CellCommand::Status) => Ok(match self.last_swap {
                Some(w) => format!("ok; last swap: {w}"),
                None => "ok".into(),
            }),
            Ok(CellCommand::Stop) => {
                *self.stop = Some("ctl stop".into());
                Ok("stopping: safe stop, then ordered shutdown".into())
            }
            Ok(CellCommand::PerturbStop { seconds, joints }) => {
                self.check_joints(&joints).and_then(|()| {
                    self.send(
                        CommandKind::PerturbStop,
                        &joints,
                        [seconds, 0.0, 0.0, 0.0],
                        "",
                    )
                    .then(|| format!("holding the arm for {seconds} s"))
                    .ok_or_else(|| "robot-io did not take the command".to_string())
                })
            }
            Ok(CellCommand::PerturbMove {
                velocity,
                seconds,
                joints,
            }) => self.check_joints(&joints).and_then(|()| {
                self.send(
                    CommandKind::PerturbMove,
                    &joints,
                    [seconds, velocity, 0.0, 0.0],
                    "",
                )
                .then(|| format!("pushing the arm at {velocity} for {seconds} s"))
                .ok_or_else(|| "robot-io did not take the command".to_string())
            }),
            Ok(CellCommand::DmpRun { file }) => {
                let n = self.cfg.robot.joints as usize;
                // Checked here, so a bad file is refused with its field named
                // and the running primitive is never touched.
                let abs = std::path::absolute(&file)
                    .map(|p| p.display().to_string())
                    .unwrap_or(file.clone());
                match std::fs::metadata(&abs) {
                    Err(e) => Err(format!("dmp file '{abs}': {e}")),
                    Ok(m) if !m.is_file() => Err(format!("dmp file '{abs}': not a regular file")),
                    Ok(m) if m.len() > MAX_DMP_FILE => Err(format!(
                        "dmp file '{abs}': {} bytes, more than a DMP file has ({MAX_DMP_FILE} at most)",
                        m.len()
                    )),
                    Ok(_) if abs.len() > 256 => {
                        Err(format!("path '{abs}' is longer than 256 bytes"))
                    }
                    Ok(_) => match motion::file::load_expecting(&abs, n) {
                        Err(e) => Err(e.to_string()),
                        Ok(_) => {
                            if self.send(CommandKind::DmpRun, &[], [0.0; 4], &abs) {
                                let m = format!("queued the primitive of '{abs}'");
                                self.queued.push(abs);
                                Ok(m)
                            } else {
                                Err("dmp did not take the command".to_string())
                            }
                        }
                    },
                }
            }
            Ok(CellCommand::Swap { process, file }) => self.swap(&process, &file),
            Err(e) => Err(e),
        };
        let (ok, message) = match result {
            Ok(m) => (true, m),
            Err(m) => (false, m),
        };
        self.log.push(format!(
            "command '{line}': {}{message}",
            if ok { "" } else { "refused: " }
        ));
        CommandResponse {
            ok: u32::from(ok),
            reserved: 0,
            message: FixedStr::new(&message),
            cell: *self.status,
        }
    }
}

/// `snapcell up`: runs the cell until stopped and returns its report.
pub fn up(opts: &UpOptions) -> Result<RunReport, UpError> {
    let mut sup = Supervisor::prepare(opts)?;
    if let Err(e) = sup.start() {
        sup.abort();
        return Err(e);
    }
    let instance = sup.cfg.cell.instance.clone();
    tracing::info!(
        "cell '{instance}' running ({} processes); `snapcell status --instance {instance}` to look, Ctrl-C to stop",
        sup.procs.len()
    );
    sup.supervise(opts.duration);
    sup.shutdown();
    let report = sup.report();
    if let Some(path) = &opts.report {
        report.write(path).map_err(|source| UpError::Report {
            path: path.display().to_string(),
            source,
        })?;
    }
    Ok(report)
}
