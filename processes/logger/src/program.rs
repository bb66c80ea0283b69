//! logger: drains every topic ten times a second, counts, and (with
//! `logger.directory`) hands every sample to the writer thread
//! ([`crate::writer`]), which records it to MCAP part files synced at every
//! drain. The drain thread sends the heartbeats and never waits for the
//! disk.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::rc::Rc;
use std::time::Duration;

use crate::mcap_log::{LogError, McapLog, PartLimits, TOPICS, wall_offset_ns};
use crate::writer::{Msg, Sample, Writer, WriterConfig, WriterState};
use runtime::config::Role;
use runtime::trust::{InputCounters, Source};
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::ProcessState;
use shared_types::services::{JOINT_COMMAND, JOINT_STATE, MOTION_REFERENCE, SNAP_DETECTION};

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

/// Starts the writer thread on a new recording, or says why it cannot.
fn start_writer(ctx: &ProcessContext, dir: &std::path::Path, delay: Duration) -> Option<Writer> {
    // One offset and one metadata record for every part: log times stay
    // comparable across parts.
    let offset = wall_offset_ns();
    let metadata = metadata(ctx);
    let (first, base) = match start_recording(ctx, dir, &metadata, offset) {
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
        Err((e, _)) => {
            tracing::error!("cannot record: {e}; counting only");
            return None;
        }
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
    match Writer::start(wcfg, first) {
        Ok(w) => Some(w),
        Err(e) => {
            tracing::error!("cannot start the writer thread: {e}; counting only");
            None
        }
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
    busy: [u64; 4],
    /// Writer faults already counted in the heartbeat.
    faults_seen: u64,
}

fn slash(out: &mut impl std::fmt::Write, key: &str, v: [u64; 4]) {
    let _ = write!(out, " {key}={}/{}/{}/{}", v[0], v[1], v[2], v[3]);
}

/// The heartbeat's status line, per topic in the order
/// state/reference/command/detection: `STATE part=N rx=.. drop=.. busy=..
/// lost=.. full=EPISODES`. STATE is `recording`, `disk-full`,
/// `record-failed`, `stopped` or `counting` (no recording); `drop` counts
/// gaps in the topic's sequence (the subscriber's buffer overflowed),
/// `busy` the samples dropped because the writer was behind, `lost` those
/// the writer could not keep (cut off at a full disk, or arrived while it
/// was full).
fn report(ctx: &mut ProcessContext, c: &mut Counts, writer: Option<&Writer>) {
    use std::fmt::Write as _;
    let status = writer.map(Writer::status);
    let state = status.map_or("counting", |s| s.state().as_str());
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
        slash(d, "busy", c.busy);
        slash(d, "lost", s.lost());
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
    let mut c = Counts {
        topics: vec![
            Rc::clone(states.counters()),
            Rc::clone(references.counters()),
            Rc::clone(commands.counters()),
            Rc::clone(detections.counters()),
        ],
        ..Counts::default()
    };
    let mut writer = match ctx.config().logger.directory.clone() {
        Some(dir) => {
            let w = start_writer(ctx, &dir, delay);
            if w.is_none() {
                ctx.fault();
            }
            w
        }
        None => None,
    };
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
        });
        if let Some(w) = writer {
            // Dropped when the channel is full: the writer checkpoints
            // after what it has anyway.
            w.try_send(Msg::Checkpoint);
        }
        ctx.processed(n as u64);
        report(ctx, c, writer);
    };
    ctx.ready();
    let result = ctx.run(&[], |ctx, wake| {
        if wake == Wake::Tick {
            drain(ctx, &mut c, writer.as_ref());
        }
        Flow::Continue
    });
    // What arrived since the last tick goes into the recording too.
    drain(ctx, &mut c, writer.as_ref());
    if let Some(w) = &mut writer {
        // The writer finishes the part (a slow disk: a sync or two); the
        // heartbeats go on meanwhile, so the logger never looks hung.
        w.close();
        let mut last = std::time::Instant::now();
        while !w.is_done() {
            std::thread::sleep(Duration::from_millis(10));
            if last.elapsed() >= ctx.heartbeat_period() {
                last = std::time::Instant::now();
                report(ctx, &mut c, Some(w));
                ctx.send_heartbeat();
            }
        }
        w.finish();
    }
    // The farewell heartbeat carries the final counts.
    report(ctx, &mut c, writer.as_ref());
    result
}
