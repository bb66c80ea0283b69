//! logger: drains every topic ten times a second, counts, and (with
//! `logger.directory`) hands every sample to the writer thread
//! ([`crate::writer`]), which records it to MCAP part files synced at every
//! drain. The drain thread sends the heartbeats and never waits for the
//! disk.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::rc::Rc;
use std::time::Duration;

use crate::mcap_log::{LogError, McapLog, N_TOPICS, PartLimits, TOPICS, wall_offset_ns};
use crate::writer::{Msg, Sample, Writer, WriterConfig, WriterState};
use runtime::config::{RecordMode, Role};
use runtime::trust::{InputCounters, Source};
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::services::{
    CELL_COMMAND, JOINT_COMMAND, JOINT_STATE, MOTION_REFERENCE, PRESS_RESULT, RECORDING_STATUS,
    SNAP_DETECTION, SNAP_TRUTH,
};
use shared_types::{
    CellCommand, CommandKind, FixedStr, ProcessState, Recording, RecordingState, RecordingStatus,
};

/// The process's entry point (its own executable, or `snapcell` started by
/// the launcher for this role).
pub fn main() -> ExitCode {
    runtime::process::main("logger", run)
}

fn started_utc() -> String {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    motion::file::rfc3339_utc(now)
}

/// The `snapcell` metadata record of every part file.
fn metadata(ctx: &ProcessContext) -> BTreeMap<String, String> {
    let cfg = ctx.config();
    BTreeMap::from([
        ("instance".to_string(), cfg.cell.instance.clone()),
        ("started_utc".to_string(), started_utc()),
        ("rate_hz".to_string(), cfg.cell.rate_hz.to_string()),
        ("joints".to_string(), cfg.robot.joints.to_string()),
        ("config_toml".to_string(), cfg.to_toml()),
        (
            "snapcell_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
    ])
}

/// Starts a recording named for the instance and the UTC start time
/// (`-2`, `-3`, ... when a restarted logger starts within the same second);
/// on an error, also the name it tried.
fn start_recording(
    ctx: &ProcessContext,
    dir: &std::path::Path,
    metadata: &BTreeMap<String, String>,
    offset: i128,
) -> Result<McapLog, (LogError, String)> {
    let started = metadata.get("started_utc").map_or("", String::as_str);
    let base = format!(
        "{}-{}",
        ctx.config().cell.instance,
        started.replace(':', "-")
    );
    let mut n = 1;
    loop {
        let name = if n == 1 {
            base.clone()
        } else {
            format!("{base}-{n}")
        };
        match McapLog::create(dir, &name, metadata.clone(), offset) {
            Err(LogError::Io { source, .. })
                if source.kind() == std::io::ErrorKind::AlreadyExists && n < 100 =>
            {
                n += 1;
            }
            r => return r.map_err(|e| (e, name)),
        }
    }
}

/// Environment variable: a sleep (ms) before every sync of the recording,
/// on the writer thread — a slow disk, injected for tests.
pub const SYNC_DELAY_ENV: &str = "SNAPCELL_LOGGER_SYNC_DELAY_MS";

fn sync_delay() -> Result<Duration, ProcessError> {
    match std::env::var(SYNC_DELAY_ENV) {
        Err(_) => Ok(Duration::ZERO),
        Ok(v) => v
            .trim()
            .parse::<u64>()
            .ok()
            .filter(|&ms| ms <= 60_000)
            .map(Duration::from_millis)
            .ok_or_else(|| {
                ProcessError::Usage(format!(
                    "${SYNC_DELAY_ENV} = '{v}': expected milliseconds, 0..=60000"
                ))
            }),
    }
}

/// Starts the writer thread on a new recording: the run's (`name` None:
/// named for the instance and the start time) or a named one; or says why
/// it cannot.
fn start_writer(
    ctx: &ProcessContext,
    dir: &std::path::Path,
    delay: Duration,
    name: Option<&str>,
) -> Result<Writer, String> {
    // One offset and one metadata record for every part: log times stay
    // comparable across parts.
    let offset = wall_offset_ns();
    let mut metadata = metadata(ctx);
    if let Some(n) = name {
        metadata.insert("recording".into(), n.to_string());
    }
    let started = match name {
        None => start_recording(ctx, dir, &metadata, offset),
        Some(n) => McapLog::create(dir, n, metadata.clone(), offset).map_err(|e| (e, n.into())),
    };
    let (first, base) = match started {
        Ok(rec) => {
            tracing::info!(
                "recording every topic to {} (.part until it is finished)",
                rec.path().display()
            );
            let base = rec
                .path()
                .file_stem()
                .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
            (Some(rec), base)
        }
        // A full disk at the start: the writer looks for space like after
        // any full disk, and starts the first part when there is some.
        Err((e, name)) if e.is_disk_full() => (None, name),
        Err((LogError::Io { source, path }, _))
            if source.kind() == std::io::ErrorKind::AlreadyExists =>
        {
            return Err(format!(
                "{path} exists: a recording never replaces a file; choose another name"
            ));
        }
        Err((e, _)) => return Err(format!("cannot record: {e}")),
    };
    let cfg = ctx.config();
    let rate = cfg.cell.rate_hz.max(1) as usize;
    let wcfg = WriterConfig {
        dir: dir.to_path_buf(),
        base,
        metadata,
        wall_offset_ns: offset,
        limits: PartLimits {
            max_bytes: u64::from(cfg.logger.part_max_mb) << 20,
            max_age: Duration::from_secs(u64::from(cfg.logger.part_max_s)),
        },
        sync_delay: delay,
        probe_every: Duration::from_secs(1),
        // Four seconds of every topic: a sync may take that long before
        // the drain has to drop.
        capacity: 4 * TOPICS.len() * rate,
    };
    Writer::start(wcfg, first).map_err(|e| format!("cannot start the writer thread: {e}"))
}

/// The recording's entry as its writer stands now.
fn refresh(entry: &mut Recording, w: &Writer, stopping: bool) {
    let st = w.status();
    let state = match st.state() {
        WriterState::Recording if stopping => RecordingState::Stopping,
        WriterState::Recording => RecordingState::Recording,
        WriterState::DiskFull if stopping => RecordingState::Stopping,
        WriterState::DiskFull => RecordingState::DiskFull,
        WriterState::Failed => RecordingState::Failed,
        WriterState::Stopped if st.failed() => RecordingState::Failed,
        WriterState::Stopped => RecordingState::Done,
    };
    entry.state = state.code();
    entry.parts = st.part();
    entry.messages = st.recorded().iter().sum();
    entry.lost = st.lost().iter().sum();
    entry.bytes = st.bytes();
    let file = st.file();
    if !file.as_os_str().is_empty() {
        entry.file = FixedStr::new(&file.display().to_string());
    }
    let note = st.note();
    entry.reason = FixedStr::new(&note);
}

/// The logger's recordings: the one being written, those whose writers
/// finish their files, and the list the status reports.
struct Recordings {
    dir: Option<std::path::PathBuf>,
    delay: Duration,
    active: Option<(String, Writer)>,
    finishing: Vec<(String, Writer)>,
    /// The writer finished last (its counts end the farewell heartbeat).
    last_done: Option<Writer>,
    status: RecordingStatus,
}

impl Recordings {
    /// The writer being written to (the drain sends it the samples).
    fn writer(&self) -> Option<&Writer> {
        self.active.as_ref().map(|(_, w)| w)
    }

    /// Starts recording `name` (None: the run's recording); an entry in
    /// the list either way (failed, with why, if it cannot start).
    fn start(&mut self, ctx: &mut ProcessContext, name: Option<&str>) {
        let mut entry = Recording {
            name: FixedStr::new(name.unwrap_or("")),
            ..Recording::default()
        };
        let result = match (&self.dir, &self.active) {
            (None, _) => {
                Err("no [logger] directory in the cell config: nothing is recorded".to_string())
            }
            (Some(_), Some((other, _))) => Err(format!(
                "recording '{other}' is under way: stop it first (record stop)"
            )),
            (Some(dir), None) => match name.map(Recording::check_name) {
                Some(Err(e)) => Err(e),
                _ => start_writer(ctx, dir, self.delay, name),
            },
        };
        match result {
            Ok(w) => {
                let base = w.status().file();
                // The run's recording is named for its first part.
                let name = name.map_or_else(
                    || {
                        base.file_name()
                            .map_or_else(String::new, |f| f.to_string_lossy().into_owned())
                            .trim_end_matches(".part")
                            .trim_end_matches(".mcap")
                            .to_string()
                    },
                    str::to_string,
                );
                entry.name = FixedStr::new(&name);
                refresh(&mut entry, &w, false);
                tracing::info!("recording '{name}' started: {}", base.display());
                self.status.push(entry);
                self.active = Some((name, w));
            }
            Err(e) => {
                tracing::error!(
                    "recording '{}' not started: {e}",
                    name.unwrap_or("(the run)")
                );
                ctx.fault();
                entry.state = RecordingState::Failed.code();
                entry.reason = FixedStr::new(&e);
                if let Some(d) = &self.dir
                    && let Some(n) = name
                {
                    entry.file = FixedStr::new(&d.join(format!("{n}.mcap")).display().to_string());
                }
                self.status.push(entry);
            }
        }
    }

    /// Stops the running recording: its writer finishes the file while the
    /// drain goes on.
    fn stop(&mut self) {
        match self.active.take() {
            Some((name, mut w)) => {
                tracing::info!("recording '{name}' stops: finishing its file");
                w.close();
                if let Some(e) = self.status.get_mut(&name) {
                    refresh(e, &w, true);
                }
                self.finishing.push((name, w));
            }
            None => tracing::warn!("record stop: no recording is under way"),
        }
    }

    /// Takes the record commands of the launcher.
    fn command(&mut self, ctx: &mut ProcessContext, c: &CellCommand) {
        match c.command_kind() {
            Some(CommandKind::RecordStart) => {
                self.status.commands_taken += 1;
                let name = c.text.as_str().trim().to_string();
                self.start(ctx, Some(&name));
            }
            Some(CommandKind::RecordStop) => {
                self.status.commands_taken += 1;
                self.stop();
            }
            _ => {}
        }
    }

    /// Brings the list up to date: every writer's counts, and the writers
    /// that have finished their files are joined.
    fn refresh(&mut self) {
        if let Some((name, w)) = &self.active
            && let Some(e) = self.status.get_mut(name)
        {
            refresh(e, w, false);
        }
        let mut i = 0;
        while i < self.finishing.len() {
            let (name, w) = &mut self.finishing[i];
            let done = w.is_done();
            if done {
                w.finish();
            }
            if let Some(e) = self.status.get_mut(name) {
                refresh(e, w, !done);
            }
            if done {
                let (name, w) = self.finishing.remove(i);
                let st = w.status();
                tracing::info!(
                    "recording '{name}' finished: {} ({} messages, {} bytes)",
                    st.file().display(),
                    st.recorded().iter().sum::<u64>(),
                    st.bytes()
                );
                self.last_done = Some(w);
            } else {
                i += 1;
            }
        }
    }

    fn all_done(&self) -> bool {
        self.active.is_none() && self.finishing.iter().all(|(_, w)| w.is_done())
    }
}

/// The drain thread's counters.
#[derive(Default)]
struct Counts {
    /// Per topic: accepted, and gaps in their sequence numbers (the
    /// subscriber's buffer overflowed, or a publisher lost them), as the
    /// subscribers count them (and the heartbeat's `inputs` report them).
    topics: Vec<Rc<InputCounters>>,
    /// Per topic: dropped because the writer's channel was full.
    busy: [u64; N_TOPICS],
    /// Writer faults already counted in the heartbeat.
    faults_seen: u64,
}

fn slash(out: &mut impl std::fmt::Write, key: &str, v: [u64; 4]) {
    let _ = write!(out, " {key}={}/{}/{}/{}", v[0], v[1], v[2], v[3]);
}

/// The heartbeat's status line, per topic in the order
/// state/reference/command/detection: `STATE part=N rx=.. drop=.. busy=..
/// lost=.. full=EPISODES`. STATE is `recording`, `disk-full`,
/// `record-failed`, `stopped`, `idle` (a directory, no recording under
/// way) or `counting` (no directory); `drop` counts
/// gaps in the topic's sequence (the subscriber's buffer overflowed),
/// `busy` the samples dropped because the writer was behind, `lost` those
/// the writer could not keep (cut off at a full disk, or arrived while it
/// was full).
fn report(ctx: &mut ProcessContext, c: &mut Counts, writer: Option<&Writer>, idle: &'static str) {
    use std::fmt::Write as _;
    let status = writer.map(Writer::status);
    let state = status.map_or(idle, |s| s.state().as_str());
    let faults = status.map_or(0, |s| s.faults());
    for _ in c.faults_seen..faults {
        ctx.fault();
    }
    c.faults_seen = faults;
    let disk_full = status.is_some_and(|s| s.state() == WriterState::DiskFull);
    match (ctx.state(), disk_full) {
        (ProcessState::Running | ProcessState::Ready, true) => {
            ctx.set_state(ProcessState::Faulted);
        }
        (ProcessState::Faulted, false) => ctx.set_state(ProcessState::Running),
        _ => {}
    }
    let d = ctx.detail_mut();
    d.clear();
    let _ = write!(d, "{state}");
    if let Some(s) = status {
        let _ = write!(d, " part={}", s.part());
    }
    let of = |i: usize, f: fn(&InputCounters) -> u64| c.topics.get(i).map_or(0, |t| f(t));
    slash(
        d,
        "rx",
        std::array::from_fn(|i| of(i, InputCounters::accepted)),
    );
    slash(
        d,
        "drop",
        std::array::from_fn(|i| of(i, InputCounters::dropped)),
    );
    if let Some(s) = status {
        let lost = s.lost();
        slash(d, "busy", std::array::from_fn(|i| c.busy[i]));
        slash(d, "lost", std::array::from_fn(|i| lost[i]));
        let _ = write!(d, " full={}", s.disk_full_episodes());
    }
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    let delay = sync_delay()?;
    // Recorded only from the processes the launcher started for each topic
    // (runtime::trust); the rest is refused and counted.
    let from = Source::Role;
    let states = ctx
        .subscriber_from_with_buffer(JOINT_STATE, from(Role::RobotIo), 256)?
        .count_gaps(|s| s.seq);
    // The answers carry the state they answer: a gap there is a state whose
    // answer the recording lacks (lost in the buffer, or never sent).
    let references = ctx
        .subscriber_from_with_buffer(MOTION_REFERENCE, from(Role::Dmp), 256)?
        .count_gaps(|s| s.state_seq);
    let commands = ctx
        .subscriber_from_with_buffer(JOINT_COMMAND, from(Role::Controller), 256)?
        .count_gaps(|s| s.state_seq);
    let detections = ctx
        .subscriber_from_with_buffer(SNAP_DETECTION, from(Role::Classifier), 256)?
        .count_gaps(|s| s.state_seq);
    // Rare events: the topics' own buffers hold a burst.
    let truths = ctx.subscriber_from(SNAP_TRUTH, from(Role::RobotIo))?;
    let presses = ctx.subscriber_from(PRESS_RESULT, from(Role::Dmp))?;
    let cell_commands = ctx.subscriber_from(CELL_COMMAND, Source::Launcher)?;
    let status_pub = ctx.node().publisher(RECORDING_STATUS)?;
    let mut c = Counts {
        topics: vec![
            Rc::clone(states.counters()),
            Rc::clone(references.counters()),
            Rc::clone(commands.counters()),
            Rc::clone(detections.counters()),
        ],
        ..Counts::default()
    };
    let dir = ctx.config().logger.directory.clone();
    let idle = if dir.is_some() { "idle" } else { "counting" };
    let mut recs = Recordings {
        dir,
        delay,
        active: None,
        finishing: Vec::new(),
        last_done: None,
        status: RecordingStatus::default(),
    };
    if recs.dir.is_some() && ctx.config().logger.record == RecordMode::Run {
        recs.start(ctx, None);
    }
    status_pub.send(&recs.status);
    // Every topic is drained at a pace that keeps a quarter of the
    // 256-sample buffers free: 100 ms (25 cycles) at 250 Hz.
    let rate = u64::from(ctx.config().cell.rate_hz.max(1));
    let drain_every = Duration::from_millis((256 * 1000 / rate / 4).clamp(1, 100));
    ctx.set_tick_period(drain_every);
    // Drains every topic into the counters and the writer's channel; never
    // waits for the writer (a full channel drops and counts).
    let drain = |ctx: &mut ProcessContext, c: &mut Counts, writer: Option<&Writer>| {
        let send = |c: &mut Counts, s: Sample| {
            if let Some(w) = writer
                && !w.try_send(Msg::Sample(s))
            {
                c.busy[s.topic()] += 1;
            }
        };
        let n = states.for_each(|x| {
            send(c, Sample::State(*x));
        }) + references.for_each(|x| {
            send(c, Sample::Reference(*x));
        }) + commands.for_each(|x| {
            send(c, Sample::Command(*x));
        }) + detections.for_each(|x| {
            send(c, Sample::Detection(*x));
        }) + truths.for_each(|x| {
            send(c, Sample::Truth(*x));
        }) + presses.for_each(|x| {
            send(c, Sample::Press(*x));
        });
        if let Some(w) = writer {
            // Dropped when the channel is full: the writer checkpoints
            // after what it has anyway.
            w.try_send(Msg::Checkpoint);
        }
        ctx.processed(n as u64);
        report(ctx, c, writer, idle);
    };
    ctx.ready();
    let result = ctx.run(&[], |ctx, wake| {
        if wake == Wake::Tick {
            // What arrived before a command goes to the recording it was
            // meant for: a stop ends after this drain, a start begins
            // with the next.
            drain(ctx, &mut c, recs.writer());
            let mut taken = Vec::new();
            cell_commands.for_each(|x| taken.push(*x));
            let before = recs.status.total;
            for x in &taken {
                recs.command(ctx, x);
            }
            let started = recs.status.list().last().is_some_and(Recording::is_active);
            if recs.status.total != before && started {
                // A new recording's writer counts its faults from 0.
                c.faults_seen = 0;
            }
            recs.refresh();
            status_pub.send(&recs.status);
        }
        Flow::Continue
    });
    // What arrived since the last tick goes into the recording too.
    drain(ctx, &mut c, recs.writer());
    recs.stop();
    // The writers finish their files (a slow disk: a sync or two); the
    // heartbeats go on meanwhile, so the logger never looks hung.
    let mut last = std::time::Instant::now();
    while !recs.all_done() {
        std::thread::sleep(Duration::from_millis(10));
        if last.elapsed() >= ctx.heartbeat_period() {
            last = std::time::Instant::now();
            recs.refresh();
            status_pub.send(&recs.status);
            let w = recs.finishing.last().map(|(_, w)| w);
            report(ctx, &mut c, w.or(recs.last_done.as_ref()), idle);
            ctx.send_heartbeat();
        }
    }
    recs.refresh();
    status_pub.send(&recs.status);
    // The farewell heartbeat carries the final counts (of the recording
    // finished last).
    report(ctx, &mut c, recs.last_done.as_ref(), idle);
    result
}
