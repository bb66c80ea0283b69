//! logger: drains every topic ten times a second, counts, and (with
//! `logger.directory`) records every sample to MCAP, synced to disk at
//! every drain.

use std::collections::BTreeMap;
use std::process::ExitCode;
use std::time::Duration;

use crate::SeqCounter;
use crate::mcap_log::{LogError, McapLog, wall_offset_ns};
use runtime::config::Role;
use runtime::trust::Source;
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::services::{JOINT_COMMAND, JOINT_STATE, MOTION_REFERENCE, SNAP_DETECTION};

/// The process's entry point (its own executable, or `snapcell` started by
/// the launcher for this role).
pub fn main() -> ExitCode {
    runtime::process::main("logger", run)
}

/// Starts a recording named for the instance and the UTC start time
/// (`-2`, `-3`, ... when a restarted logger starts within the same second).
fn start_recording(ctx: &ProcessContext, dir: &std::path::Path) -> Result<McapLog, LogError> {
    let cfg = ctx.config();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    let started = motion::file::rfc3339_utc(now);
    let base = format!("{}-{}", cfg.cell.instance, started.replace(':', "-"));
    let metadata = BTreeMap::from([
        ("instance".to_string(), cfg.cell.instance.clone()),
        ("started_utc".to_string(), started),
        ("rate_hz".to_string(), cfg.cell.rate_hz.to_string()),
        ("joints".to_string(), cfg.robot.joints.to_string()),
        ("config_toml".to_string(), cfg.to_toml()),
        (
            "snapcell_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
    ]);
    let offset = wall_offset_ns();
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
            r => return r,
        }
    }
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    let from = |role| Source::Role(role);
    let states = ctx
        .subscriber_from_with_buffer(JOINT_STATE, from(Role::RobotIo), 256)?
        .count_gaps(|s| s.seq);
    let references = ctx.subscriber_from_with_buffer(MOTION_REFERENCE, from(Role::Dmp), 256)?;
    let commands = ctx.subscriber_from_with_buffer(JOINT_COMMAND, from(Role::Controller), 256)?;
    let detections =
        ctx.subscriber_from_with_buffer(SNAP_DETECTION, from(Role::Classifier), 256)?;
    let (mut s, mut r, mut c, mut d) = (
        SeqCounter::default(),
        SeqCounter::default(),
        SeqCounter::default(),
        SeqCounter::default(),
    );
    let mut recording = match &ctx.config().logger.directory {
        Some(dir) => match start_recording(ctx, dir) {
            Ok(rec) => {
                tracing::info!(
                    "recording every topic to {} (.part until it is finished)",
                    rec.path().display()
                );
                Some(rec)
            }
            Err(e) => {
                tracing::error!("cannot record: {e}; counting only");
                ctx.fault();
                None
            }
        },
        None => None,
    };
    // Every topic is drained at a pace that keeps a quarter of the
    // 256-sample buffers free: 100 ms (25 cycles) at 250 Hz.
    let rate = u64::from(ctx.config().cell.rate_hz.max(1));
    let drain_every = Duration::from_millis((256 * 1000 / rate / 4).clamp(1, 100));
    ctx.set_tick_period(drain_every);
    // Drains every topic into the counters and the recording; a failed
    // write or checkpoint ends the recording (never back-pressure the cell:
    // the `.part` file keeps every chunk up to the last checkpoint).
    let mut drain = |ctx: &mut ProcessContext, recording: &mut Option<McapLog>| -> usize {
        let mut failed: Option<LogError> = None;
        let mut w = |rec: &mut Option<McapLog>,
                     f: &mut dyn FnMut(&mut McapLog) -> Result<(), LogError>| {
            if let Some(rec) = rec
                && failed.is_none()
                && let Err(e) = f(rec)
            {
                failed = Some(e);
            }
        };
        let n = states.for_each(|x| {
            s.record(x.seq);
            w(recording, &mut |r| r.joint_state(x));
        }) + references.for_each(|x| {
            r.record(x.state_seq);
            w(recording, &mut |r| r.motion_reference(x));
        }) + commands.for_each(|x| {
            c.record(x.state_seq);
            w(recording, &mut |r| r.joint_command(x));
        }) + detections.for_each(|x| {
            d.record(x.state_seq);
            w(recording, &mut |r| r.snap_detection(x));
        });
        if let Some(rec) = recording.as_mut()
            && failed.is_none()
            && let Err(e) = rec.checkpoint()
        {
            failed = Some(e);
        }
        if let Some(e) = failed {
            tracing::error!("recording failed: {e}; counting only from now on");
            ctx.fault();
            *recording = None;
        }
        ctx.processed(n as u64);
        let detail = format!(
            "rx state={} ref={} cmd={} det={} dropped={}{}",
            s.received,
            r.received,
            c.received,
            d.received,
            s.dropped + r.dropped + c.dropped + d.dropped,
            if recording.is_some() {
                " recording"
            } else {
                ""
            }
        );
        ctx.set_detail(&detail);
        n
    };
    ctx.ready();
    let result = ctx.run(&[], |ctx, wake| {
        if wake == Wake::Tick {
            drain(ctx, &mut recording);
        }
        Flow::Continue
    });
    // What arrived since the last tick goes into the recording too.
    drain(ctx, &mut recording);
    if let Some(rec) = recording {
        let messages = rec.messages();
        match rec.finish() {
            Ok(path) => tracing::info!("recorded {messages} messages to {}", path.display()),
            Err(e) => {
                tracing::error!("finishing the recording failed: {e}");
                ctx.fault();
            }
        }
    }
    result
}
