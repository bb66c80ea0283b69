//! The bridge process: drains the advertised topics fifty times a second,
//! keeps every Nth cycle of a decimated topic, and hands the samples to the
//! server thread ([`crate::server`]) without ever waiting for it.
//!
//! Its status line (the heartbeat's detail, in `snapcell status` and the
//! run report): `serving ADDR:PORT clients=N rx=R lost=L busy=B sent=S
//! drop=D gone=T refused=F` and the newest viewers as `@PORT=SENT/DROPPED`
//! (`+` while connected, `-` once gone). `rx` counts the samples taken,
//! `lost` the gaps in the states' sequence (the subscriber's buffer
//! overflowed), `busy` the samples the server thread had no room for,
//! `drop` the messages dropped from full viewer queues, `gone` the viewers
//! disconnected for taking nothing within `client_timeout_s`.

use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::process::ExitCode;
use std::rc::Rc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use runtime::config::Role;
use runtime::trust::{InputCounters, Source};
use runtime::{Flow, ProcessContext, ProcessError, Sub, Wake};
use shared_types::services::{
    JOINT_COMMAND, JOINT_STATE, MOTION_REFERENCE, PRESS_RESULT, SNAP_DETECTION, SNAP_TRUTH,
};
use shared_types::{
    JointCommand, JointState, MotionReference, PressResult, SnapDetection, SnapTruth,
};
use topic_json::{N_TOPICS, Sample};

use crate::hub::Hub;
use crate::server::{ServeError, Server, ServerConfig};

/// The process's entry point (`snapcell process foxglove`, started by the
/// launcher for the role `foxglove`).
pub fn main() -> ExitCode {
    runtime::process::main("foxglove", run)
}

/// How often the subscribers are drained.
pub const DRAIN_EVERY: Duration = Duration::from_millis(20);

/// Which cycles of each topic are sent: every Nth by the cycle's state
/// `seq` (1: all); `None`: the topic is not advertised.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decimation(pub [Option<u64>; N_TOPICS]);

impl Decimation {
    /// Whether `s` is sent.
    pub fn keeps(&self, s: &Sample) -> bool {
        match self.0[s.topic()] {
            None => false,
            Some(1) => true,
            Some(n) => s.cycle().is_multiple_of(n),
        }
    }

    /// Per topic, whether it is advertised.
    pub fn advertised(&self) -> [bool; N_TOPICS] {
        std::array::from_fn(|i| self.0[i].is_some())
    }
}

/// The subscribers of the advertised topics.
struct Inputs {
    states: Option<Sub<JointState>>,
    references: Option<Sub<MotionReference>>,
    commands: Option<Sub<JointCommand>>,
    detections: Option<Sub<SnapDetection>>,
    truths: Option<Sub<SnapTruth>>,
    presses: Option<Sub<PressResult>>,
}

impl Inputs {
    fn open(ctx: &mut ProcessContext, d: &Decimation) -> Result<Self, ProcessError> {
        let from = Source::Role;
        let on = |i: usize| d.0[i].is_some();
        // 256 samples: five drains' worth at 250 Hz, as the logger keeps.
        let buf = 256;
        Ok(Self {
            states: on(0)
                .then(|| ctx.subscriber_from_with_buffer(JOINT_STATE, from(Role::RobotIo), buf))
                .transpose()?
                .map(|s| s.count_gaps(|s| s.seq)),
            references: on(1)
                .then(|| ctx.subscriber_from_with_buffer(MOTION_REFERENCE, from(Role::Dmp), buf))
                .transpose()?,
            commands: on(2)
                .then(|| {
                    ctx.subscriber_from_with_buffer(JOINT_COMMAND, from(Role::Controller), buf)
                })
                .transpose()?,
            detections: on(3)
                .then(|| {
                    ctx.subscriber_from_with_buffer(SNAP_DETECTION, from(Role::Classifier), buf)
                })
                .transpose()?,
            truths: on(4)
                .then(|| ctx.subscriber_from(SNAP_TRUTH, from(Role::RobotIo)))
                .transpose()?,
            presses: on(5)
                .then(|| ctx.subscriber_from(PRESS_RESULT, from(Role::Dmp)))
                .transpose()?,
        })
    }

    /// Takes every waiting sample; `f` gets each. Returns how many.
    fn drain(&self, mut f: impl FnMut(Sample)) -> usize {
        let mut n = 0;
        if let Some(s) = &self.states {
            n += s.for_each(|x| f(Sample::State(*x)));
        }
        if let Some(s) = &self.references {
            n += s.for_each(|x| f(Sample::Reference(*x)));
        }
        if let Some(s) = &self.commands {
            n += s.for_each(|x| f(Sample::Command(*x)));
        }
        if let Some(s) = &self.detections {
            n += s.for_each(|x| f(Sample::Detection(*x)));
        }
        if let Some(s) = &self.truths {
            n += s.for_each(|x| f(Sample::Truth(*x)));
        }
        if let Some(s) = &self.presses {
            n += s.for_each(|x| f(Sample::Press(*x)));
        }
        n
    }
}

/// The drain's counters.
#[derive(Default)]
struct Counts {
    rx: u64,
    busy: u64,
    states: Option<Rc<InputCounters>>,
}

/// Writes the status line (see the module's doc).
fn status_line(
    out: &mut impl std::fmt::Write,
    addr: SocketAddr,
    c: &Counts,
    hub: &Hub,
) -> std::fmt::Result {
    let t = hub.totals();
    let lost = c.states.as_ref().map_or(0, |s| s.dropped());
    write!(
        out,
        "serving {addr} clients={} rx={} lost={lost} busy={} sent={} drop={} gone={} refused={}",
        t.clients,
        c.rx,
        c.busy,
        t.sent,
        t.dropped,
        hub.timed_out.load(Ordering::Relaxed),
        hub.refused.load(Ordering::Relaxed),
    )?;
    for (port, sent, dropped, open) in hub.recent() {
        let mark = if open { '+' } else { '-' };
        write!(out, " @{port}{mark}{sent}/{dropped}")?;
    }
    Ok(())
}

fn server_config(ctx: &ProcessContext, d: &Decimation) -> Result<ServerConfig, ProcessError> {
    let cfg = ctx.config();
    let f = &cfg.foxglove;
    let ip: IpAddr = f.address.parse().map_err(|_| {
        ProcessError::BadInput(format!(
            "foxglove.address: '{}' is not an IP address",
            f.address
        ))
    })?;
    let instance = cfg.cell.instance.clone();
    let started = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_millis());
    let metadata = HashMap::from([
        ("instance".to_string(), instance.clone()),
        ("rate_hz".to_string(), cfg.cell.rate_hz.to_string()),
        ("joints".to_string(), cfg.robot.joints.to_string()),
        (
            "snapcell_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        ),
    ]);
    Ok(ServerConfig {
        addr: SocketAddr::new(ip, f.port),
        advertised: d.advertised(),
        client_queue: f.client_queue as usize,
        send_buffer: f.send_buffer_kib.saturating_mul(1024),
        client_timeout: Duration::from_secs(u64::from(f.client_timeout_s)),
        max_clients: f.max_clients as usize,
        name: format!("snapcell {instance}"),
        session_id: format!("{instance}-{started}"),
        metadata,
        wall_offset_ns: topic_json::wall_offset_ns(runtime::clock::monotonic_ns()),
    })
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    let rate = ctx.config().cell.rate_hz;
    let d = Decimation(ctx.config().foxglove.every(rate));
    let inputs = Inputs::open(ctx, &d)?;
    let scfg = server_config(ctx, &d)?;
    // One second of every topic at full rate: the server thread may fall
    // that far behind (a burst of new viewers) before the drain drops.
    let feed_capacity = N_TOPICS * rate as usize;
    let server = Server::start(scfg, feed_capacity).map_err(|e| match e {
        ServeError::Bind { .. } => ProcessError::BadInput(format!(
            "foxglove.address/foxglove.port: {e}; choose another port (0: any free one)"
        )),
        other => ProcessError::Other(other.to_string()),
    })?;
    let addr = server.local_addr;
    tracing::info!(
        "serving the Foxglove WebSocket protocol on ws://{addr} ({} topics)",
        d.advertised().iter().filter(|a| **a).count()
    );
    let mut c = Counts {
        states: inputs.states.as_ref().map(|s| Rc::clone(s.counters())),
        ..Counts::default()
    };
    ctx.set_tick_period(DRAIN_EVERY);
    let hub = std::sync::Arc::clone(&server.hub);
    let feed = server.feed.clone();
    let report = |ctx: &mut ProcessContext, c: &Counts| {
        let d = ctx.detail_mut();
        d.clear();
        let _ = status_line(d, addr, c, &hub);
    };
    report(ctx, &c);
    ctx.ready();
    let result = ctx.run(&[], |ctx, wake| {
        if wake == Wake::Tick {
            let n = inputs.drain(|s| {
                c.rx += 1;
                if d.keeps(&s) && feed.try_send(s).is_err() {
                    c.busy += 1;
                }
            });
            ctx.processed(n as u64);
            report(ctx, &c);
        }
        Flow::Continue
    });
    drop(feed);
    server.stop(Duration::from_secs(1));
    // The farewell heartbeat carries the final counts.
    report(ctx, &c);
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decimation_keeps_every_nth_cycle_and_all_events() {
        let d = Decimation([Some(5), Some(1), None, Some(5), Some(1), Some(1)]);
        let mut s = JointState::zeroed(7);
        let kept: Vec<u64> = (1..=20)
            .filter(|&q| {
                s.seq = q;
                d.keeps(&Sample::State(s))
            })
            .collect();
        assert_eq!(kept, [5, 10, 15, 20]);
        assert!(d.keeps(&Sample::Reference(MotionReference::new(3, 7))));
        let truth = SnapTruth {
            state_seq: 3,
            ..SnapTruth::default()
        };
        assert!(d.keeps(&Sample::Truth(truth)));
        let det = SnapDetection {
            state_seq: 10,
            ..SnapDetection::default()
        };
        assert!(d.keeps(&Sample::Detection(det)));
        assert_eq!(d.advertised(), [true, true, false, true, true, true]);
    }

    #[test]
    fn the_status_line_names_the_counts_and_the_newest_viewers() {
        let hub = Hub::default();
        let a = hub
            .add(SocketAddr::from(([127, 0, 0, 1], 50001)), 4, 8)
            .unwrap();
        a.counters.sent.store(7, Ordering::Relaxed);
        a.counters.dropped.store(3, Ordering::Relaxed);
        let b = hub
            .add(SocketAddr::from(([127, 0, 0, 1], 50002)), 4, 8)
            .unwrap();
        hub.remove(&b);
        let c = Counts {
            rx: 100,
            busy: 1,
            states: None,
        };
        let mut s = String::new();
        status_line(&mut s, SocketAddr::from(([127, 0, 0, 1], 8765)), &c, &hub).unwrap();
        assert_eq!(
            s,
            "serving 127.0.0.1:8765 clients=1 rx=100 lost=0 busy=1 sent=7 drop=3 gone=0 refused=0 @50001+7/3 @50002-0/0"
        );
        assert!(s.len() + 2 * 20 <= 160, "fits the heartbeat's detail: {s}");
    }
}
