//! The raw iceoryx2 hop: the baseline `snapcell bench` compares the
//! runtime's per-hop cost with.
//!
//! Two processes play ping-pong with a [`JointState`] (the sample of the
//! 250 Hz path, so the same sample size) over plain iceoryx2 ports, without
//! the runtime's wrappers: one publish-subscribe service per direction, and
//! in event mode an event service of the same name per direction. The
//! sender publishes and then notifies; the receiver blocks in a WaitSet with
//! the listener attached (as the runtime's cycle loop does), drains the
//! wake-ups and receives. In busy mode there are no events and the receiver
//! spins on `receive()`.
//!
//! [`measure`] is the ping side; it spawns the pong side as a separate
//! process (`current_exe() bench-pong --service <prefix> [--busy]`, which
//! must call [`pong_main`]) and reports, in the same CLOCK_MONOTONIC:
//! - the one-way time from the stamp the ping puts in the sample to the
//!   pong's receive time, which the pong echoes back in `stamp_ns`;
//! - the return leg (pong's receive time to the ping's receive time, which
//!   includes the pong's turnaround);
//! - the round trip, and half of it.

use core::time::Duration;
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use runtime::clock::{monotonic_ns, sleep_until_ns};
use runtime::stats::{FineHistogram, Histogram};
use serde::Serialize;
use shared_types::JointState;

use supervisor::report::{HopSegmentsUs, PercentilesUs};

type Svc = ipc::Service;

/// The hidden subcommand that runs [`pong_main`].
pub const PONG_SUBCOMMAND: &str = "bench-pong";
/// The `seq` of the sample that tells the pong side to exit.
pub const STOP_SEQ: u64 = u64::MAX;
/// The pace of the round trips: that of the cell.
pub const DEFAULT_PACE: Duration = Duration::from_millis(4);
/// Round trips done before recording (they set up the connections).
pub const DEFAULT_WARMUP: usize = 50;
/// The pong side exits after this long without a ping.
pub const PONG_SILENCE: Duration = Duration::from_secs(10);

/// The iceoryx2 file prefix of every raw-hop resource (apart from the cell's).
const FILE_PREFIX: &[u8] = b"snapcell_rawhop_";
/// Ping → pong topic, below the run's prefix.
const PING: &str = "ping";
/// Pong → ping topic, below the run's prefix.
const PONG: &str = "pong";
/// Interval between the hellos that wait for the pong side to connect.
const HELLO_INTERVAL: Duration = Duration::from_millis(20);
/// How long the pong process may take to exit after the stop sample.
const EXIT_GRACE: Duration = Duration::from_secs(2);

/// How to run the measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct RawHopOptions {
    /// Recorded round trips.
    pub samples: usize,
    /// Busy polling (no events) instead of event wake-ups.
    pub busy: bool,
    /// Time between the starts of two round trips (absolute deadlines).
    pub pace: Duration,
    /// Unrecorded round trips before the recorded ones.
    pub warmup: usize,
    /// How long the pong side may take to answer its first sample.
    pub connect_timeout: Duration,
    /// How long a round trip may take before the run fails.
    pub echo_timeout: Duration,
    /// The executable of the pong process; `None`: `std::env::current_exe()`.
    pub pong_exe: Option<PathBuf>,
    /// Arguments placed before [`pong_args`] (e.g. for a wrapper).
    pub pong_args_prefix: Vec<String>,
    /// Stamps inside both sides that cut the one-way hop into the
    /// segments the cell's first hop is cut into (`cell.hop_trace`):
    /// [`RawHopResult::segments`].
    pub hop_trace: bool,
}

impl Default for RawHopOptions {
    fn default() -> Self {
        Self {
            samples: 5_000,
            busy: false,
            pace: DEFAULT_PACE,
            warmup: DEFAULT_WARMUP,
            connect_timeout: Duration::from_secs(10),
            echo_timeout: Duration::from_secs(1),
            pong_exe: None,
            pong_args_prefix: Vec::new(),
            hop_trace: false,
        }
    }
}

/// What [`measure`] found. Times in µs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RawHopResult {
    /// Ping's stamp in the sample → pong's receive time (one hop, measured).
    pub one_way: PercentilesUs,
    /// Half of each round trip (one hop, estimated; includes half the
    /// pong's turnaround).
    pub half_round_trip: PercentilesUs,
    /// Pong's receive time → ping's receive time (the return hop plus the
    /// pong's turnaround).
    pub return_leg: PercentilesUs,
    /// Ping's send → ping's receive of the echo.
    pub round_trip: PercentilesUs,
    /// Recorded round trips.
    pub samples: usize,
    /// Busy polling instead of events.
    pub busy: bool,
    /// Pace of the round trips (µs).
    pub pace_us: f64,
    /// The one-way histogram: (lower edge ns, upper edge ns, count) of every
    /// non-empty bucket.
    pub one_way_hist: Vec<(u64, u64, u64)>,
    /// With [`RawHopOptions::hop_trace`]: the one-way hop in the segments
    /// of the cell's first hop (the ping's stamp → published → notified →
    /// waiting in its WaitSet; the pong's WaitSet returned → wake-ups
    /// consumed → sample received).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub segments: Option<HopSegmentsUs>,
}

/// The arguments (after the executable) that run the pong side of `prefix`.
pub fn pong_args(service_prefix: &str, busy: bool) -> Vec<String> {
    let mut args = vec![
        PONG_SUBCOMMAND.to_string(),
        "--service".to_string(),
        service_prefix.to_string(),
    ];
    if busy {
        args.push("--busy".to_string());
    }
    args
}

/// Where the pong's stamps of one echo ride back (bit patterns of the
/// echo's `tau`, which the raw hop does not use otherwise): the WaitSet
/// returned, the wake-ups consumed.
const PONG_WOKE_SLOT: usize = 0;
const PONG_CLEARED_SLOT: usize = 1;

/// The stamps of one side's wait ([`Ends::receive_until`]): 0 where not
/// taken (no wait, or no tracing).
#[derive(Debug, Clone, Copy, Default)]
struct WaitStamps {
    /// Just before the first wait.
    waiting_ns: u64,
    /// The first wait returned.
    woke_ns: u64,
    /// Its wake-ups consumed.
    cleared_ns: u64,
}

/// A service prefix no other run (of this or any other process) uses.
pub fn unique_prefix() -> String {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!(
        "rawhop-{}-{n}-{:x}",
        std::process::id(),
        monotonic_ns() & 0xffff_ffff
    )
}

/// Measures the raw hop: spawns the pong process, does the warm-up and
/// `opts.samples` recorded round trips, stops the pong process and reaps
/// it (it is killed on every error path too).
pub fn measure(opts: &RawHopOptions) -> Result<RawHopResult, String> {
    let prefix = unique_prefix();
    let exe = match &opts.pong_exe {
        Some(p) => p.clone(),
        None => std::env::current_exe()
            .map_err(|e| format!("raw hop: cannot find the running executable: {e}"))?,
    };
    let mut cmd = Command::new(&exe);
    cmd.args(&opts.pong_args_prefix)
        .args(pong_args(&prefix, opts.busy))
        .args(opts.hop_trace.then_some("--hop-trace"))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            // The pong dies with this thread even after a `kill -9`.
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            Ok(())
        });
    }
    let child = cmd
        .spawn()
        .map_err(|e| format!("raw hop: cannot start '{}': {e}", exe.display()))?;
    let mut pong = PongProcess(Some(child));
    let result = run_ping(opts, &prefix, &mut || pong.check_alive());
    let exit = pong.finish();
    let result = result?;
    exit?;
    Ok(result)
}

/// The pong side: echoes every sample of `service_prefix`'s ping topic with
/// its receive time in `stamp_ns`, until a sample with `seq ==`
/// [`STOP_SEQ`] (`Ok`) or [`PONG_SILENCE`] without a sample (`Err`).
/// With `hop_trace`, the echo carries the pong's wait stamps in its `tau`
/// ([`RawHopResult::segments`]).
pub fn pong_main(service_prefix: &str, busy: bool, hop_trace: bool) -> Result<(), String> {
    let ends = Ends::open(service_prefix, "pong", PONG, PING, !busy)?;
    let waitset = ends.waitset()?;
    let _guard = match (&waitset, &ends.listener) {
        (Some(ws), Some(l)) => Some(
            ws.attach_notification(l)
                .map_err(|e| format!("raw hop pong: cannot attach the listener: {e:?}"))?,
        ),
        _ => None,
    };
    let silence = PONG_SILENCE.as_nanos() as u64;
    let mut last_heard = monotonic_ns();
    loop {
        let mut stamps = hop_trace.then(WaitStamps::default);
        let got = ends.receive_until(
            waitset.as_ref(),
            last_heard + silence,
            |_| true,
            stamps.as_mut(),
        )?;
        let Some((sample, rx_ns)) = got else {
            return Err(format!(
                "raw hop pong '{service_prefix}': no ping for {} s",
                PONG_SILENCE.as_secs()
            ));
        };
        if sample.seq == STOP_SEQ {
            return Ok(());
        }
        let mut echo = sample;
        echo.stamp_ns = rx_ns;
        if let Some(w) = stamps {
            echo.tau[PONG_WOKE_SLOT] = f64::from_bits(w.woke_ns);
            echo.tau[PONG_CLEARED_SLOT] = f64::from_bits(w.cleared_ns);
        }
        ends.send(&echo)?;
        last_heard = rx_ns;
    }
}

/// The pong process; killed and reaped when dropped.
struct PongProcess(Option<Child>);

impl PongProcess {
    /// An error if the pong process has exited.
    fn check_alive(&mut self) -> Result<(), String> {
        let Some(child) = self.0.as_mut() else {
            return Err("raw hop: the pong process is gone".into());
        };
        match child.try_wait() {
            Ok(None) => Ok(()),
            Ok(Some(status)) => {
                self.0 = None;
                Err(format!("raw hop: the pong process exited early ({status})"))
            }
            Err(e) => Err(format!("raw hop: cannot check the pong process: {e}")),
        }
    }

    /// Waits a little for the pong process to exit by itself (after the stop
    /// sample), then kills it; reaps it in any case.
    fn finish(&mut self) -> Result<(), String> {
        let Some(mut child) = self.0.take() else {
            return Ok(());
        };
        let deadline = monotonic_ns() + EXIT_GRACE.as_nanos() as u64;
        loop {
            match child.try_wait() {
                Ok(Some(status)) if status.success() => return Ok(()),
                Ok(Some(status)) => {
                    return Err(format!("raw hop: the pong process failed ({status})"));
                }
                Ok(None) if monotonic_ns() < deadline => {
                    std::thread::sleep(Duration::from_millis(5));
                }
                _ => break,
            }
        }
        let _ = child.kill();
        let _ = child.wait();
        Err("raw hop: the pong process did not exit after the stop sample; killed".into())
    }
}

impl Drop for PongProcess {
    fn drop(&mut self) {
        if let Some(mut child) = self.0.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}

/// The ports of one side: publisher (and notifier) of `tx`, subscriber (and
/// listener) of `rx`. Dropped in field order: ports before the node.
struct Ends {
    publisher: Publisher<Svc, JointState, ()>,
    subscriber: Subscriber<Svc, JointState, ()>,
    notifier: Option<Notifier<Svc>>,
    listener: Option<Listener<Svc>>,
    node: Node<Svc>,
}

impl Ends {
    fn open(prefix: &str, side: &str, tx: &str, rx: &str, events: bool) -> Result<Self, String> {
        let ctx = |what: &str, e: String| format!("raw hop {side} '{prefix}': {what}: {e}");
        let mut config = Config::default();
        config.global.prefix =
            FileName::new(FILE_PREFIX).map_err(|e| ctx("file prefix", format!("{e:?}")))?;
        // The cell's own directory, not iceoryx2's shared default root.
        let dir = runtime::cell_dir::ensure().map_err(|e| ctx("cell directory", e.to_string()))?;
        config.global.set_root_path(&runtime::ipc::root_path(&dir));
        let node_name = NodeName::new(&format!("rawhop-{side}"))
            .map_err(|e| ctx("node name", format!("{e:?}")))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map_err(|e| ctx("cannot create the node", format!("{e:?}")))?;
        let name = |topic: &str| {
            let full = format!("{prefix}/{topic}");
            ServiceName::new(&full).map_err(|e| ctx(&full, format!("{e:?}")))
        };
        let pubsub = |topic: &str| {
            node.service_builder(&name(topic)?)
                .publish_subscribe::<JointState>()
                .enable_safe_overflow(true)
                .history_size(0)
                .subscriber_max_buffer_size(2)
                .subscriber_max_borrowed_samples(2)
                .max_publishers(1)
                .max_subscribers(1)
                .max_nodes(2)
                .open_or_create()
                .map_err(|e| ctx(&format!("service {topic}"), format!("{e:?}")))
        };
        let event = |topic: &str| {
            node.service_builder(&name(topic)?)
                .event()
                .max_notifiers(1)
                .max_listeners(1)
                .max_nodes(2)
                .open_or_create()
                .map_err(|e| ctx(&format!("event {topic}"), format!("{e:?}")))
        };
        let publisher = pubsub(tx)?
            .publisher_builder()
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| ctx(&format!("publisher {tx}"), format!("{e:?}")))?;
        let subscriber = pubsub(rx)?
            .subscriber_builder()
            .buffer_size(2)
            .create()
            .map_err(|e| ctx(&format!("subscriber {rx}"), format!("{e:?}")))?;
        let (notifier, listener) = if events {
            let notifier = event(tx)?
                .notifier_builder()
                .create()
                .map_err(|e| ctx(&format!("notifier {tx}"), format!("{e:?}")))?;
            let listener = event(rx)?
                .listener_builder()
                .create()
                .map_err(|e| ctx(&format!("listener {rx}"), format!("{e:?}")))?;
            (Some(notifier), Some(listener))
        } else {
            (None, None)
        };
        Ok(Self {
            publisher,
            subscriber,
            notifier,
            listener,
            node,
        })
    }

    /// A WaitSet for the listener (event mode only).
    fn waitset(&self) -> Result<Option<WaitSet<Svc>>, String> {
        if self.listener.is_none() {
            return Ok(None);
        }
        WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Svc>()
            .map(Some)
            .map_err(|e| {
                format!(
                    "raw hop {}: cannot create a WaitSet: {e:?}",
                    self.node.name()
                )
            })
    }

    /// Publishes `value`, then notifies (event mode).
    fn send(&self, value: &JointState) -> Result<(), String> {
        self.publish(value)?;
        self.notify()
    }

    /// Publishes `value` (no notification).
    fn publish(&self, value: &JointState) -> Result<(), String> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| format!("raw hop: cannot loan a sample: {e:?}"))?;
        sample
            .write_payload(*value)
            .send()
            .map_err(|e| format!("raw hop: cannot send: {e:?}"))?;
        Ok(())
    }

    /// Notifies (event mode).
    fn notify(&self) -> Result<(), String> {
        if let Some(n) = &self.notifier {
            n.notify()
                .map_err(|e| format!("raw hop: cannot notify: {e:?}"))?;
        }
        Ok(())
    }

    /// Receives until a sample `accept`s (returned with its receive time,
    /// taken right after `receive()`) or `deadline_ns` passes (`None`).
    /// Blocks in `waitset` between receives, or spins without one.
    /// `stamps`: the first wait's stamps are taken into it.
    fn receive_until(
        &self,
        waitset: Option<&WaitSet<Svc>>,
        deadline_ns: u64,
        mut accept: impl FnMut(&JointState) -> bool,
        mut stamps: Option<&mut WaitStamps>,
    ) -> Result<Option<(JointState, u64)>, String> {
        loop {
            while let Some(sample) = self
                .subscriber
                .receive()
                .map_err(|e| format!("raw hop: cannot receive: {e:?}"))?
            {
                let rx_ns = monotonic_ns();
                let value = *sample.payload();
                if accept(&value) {
                    return Ok(Some((value, rx_ns)));
                }
            }
            let now = monotonic_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            let first_wait = stamps.as_ref().is_some_and(|w| w.waiting_ns == 0);
            if first_wait && let Some(w) = stamps.as_deref_mut() {
                w.waiting_ns = now;
            }
            match (waitset, &self.listener) {
                (Some(ws), Some(listener)) => {
                    ws.wait_and_process_once_with_timeout(
                        |_| CallbackProgression::Continue,
                        Duration::from_nanos(deadline_ns - now),
                    )
                    .map_err(|e| format!("raw hop: WaitSet: {e:?}"))?;
                    let woke = if first_wait { monotonic_ns() } else { 0 };
                    // Consume the wake-ups, as the cycle loop does, so the
                    // next wait blocks.
                    listener
                        .try_wait(|_| {})
                        .map_err(|e| format!("raw hop: listener: {e:?}"))?;
                    if first_wait && let Some(w) = stamps.as_deref_mut() {
                        w.woke_ns = woke;
                        w.cleared_ns = monotonic_ns();
                    }
                }
                _ => core::hint::spin_loop(),
            }
        }
    }
}

/// The ping side against a pong side that is already starting;
/// `peer_alive` fails once the pong side is known to be gone.
fn run_ping(
    opts: &RawHopOptions,
    prefix: &str,
    peer_alive: &mut dyn FnMut() -> Result<(), String>,
) -> Result<RawHopResult, String> {
    if opts.samples == 0 {
        return Err("raw hop: at least one sample is needed".into());
    }
    let ends = Ends::open(prefix, "ping", PING, PONG, !opts.busy)?;
    let waitset = ends.waitset()?;
    let _guard = match (&waitset, &ends.listener) {
        (Some(ws), Some(l)) => Some(
            ws.attach_notification(l)
                .map_err(|e| format!("raw hop ping: cannot attach the listener: {e:?}"))?,
        ),
        _ => None,
    };
    let ws = waitset.as_ref();
    let mut sample = JointState::zeroed(7);
    let mut seq = 0u64;

    // Hellos until the pong side is connected both ways.
    let start = monotonic_ns();
    let hello = HELLO_INTERVAL.as_nanos() as u64;
    loop {
        peer_alive()?;
        seq += 1;
        sample.seq = seq;
        sample.stamp_ns = monotonic_ns();
        ends.send(&sample)?;
        let now = monotonic_ns();
        if ends
            .receive_until(ws, now + hello, |s| (1..=seq).contains(&s.seq), None)?
            .is_some()
        {
            break;
        }
        if monotonic_ns() - start > opts.connect_timeout.as_nanos() as u64 {
            peer_alive()?;
            return Err(format!(
                "raw hop: the pong side did not answer within {} s",
                opts.connect_timeout.as_secs_f64()
            ));
        }
    }

    let mut one_way = Histogram::new();
    let mut half = Histogram::new();
    let mut back = Histogram::new();
    let mut round = Histogram::new();
    let mut segments = opts.hop_trace.then(RawSegments::default);
    let pace = opts.pace.as_nanos() as u64;
    let echo_timeout = opts.echo_timeout.as_nanos() as u64;
    let mut next = monotonic_ns();
    for i in 0..opts.warmup + opts.samples {
        next += pace;
        let now = monotonic_ns();
        if next > now {
            sleep_until_ns(next);
        } else {
            // Behind by a period or more: start again from now, no burst.
            next = now;
        }
        seq += 1;
        let tx_ns = monotonic_ns();
        sample.seq = seq;
        sample.stamp_ns = tx_ns;
        let mut mine = WaitStamps::default();
        let (mut published_ns, mut notified_ns) = (0, 0);
        if segments.is_some() {
            ends.publish(&sample)?;
            published_ns = monotonic_ns();
            ends.notify()?;
            notified_ns = monotonic_ns();
        } else {
            ends.send(&sample)?;
        }
        let got = ends.receive_until(
            ws,
            tx_ns + echo_timeout,
            |s| s.seq == seq,
            segments.is_some().then_some(&mut mine),
        )?;
        let Some((echo, rx_ns)) = got else {
            peer_alive()?;
            return Err(format!(
                "raw hop: no echo of round trip {i} within {} ms",
                opts.echo_timeout.as_millis()
            ));
        };
        if i >= opts.warmup {
            if let Some(g) = segments.as_mut() {
                g.record(&[
                    tx_ns,
                    published_ns,
                    notified_ns,
                    mine.waiting_ns,
                    echo.tau[PONG_WOKE_SLOT].to_bits(),
                    echo.tau[PONG_CLEARED_SLOT].to_bits(),
                    echo.stamp_ns,
                ]);
            }
            let rtt = rx_ns - tx_ns;
            one_way.record(echo.stamp_ns.saturating_sub(tx_ns));
            back.record(rx_ns.saturating_sub(echo.stamp_ns));
            half.record(rtt / 2);
            round.record(rtt);
        }
    }
    sample.seq = STOP_SEQ;
    sample.stamp_ns = monotonic_ns();
    ends.send(&sample)?;

    Ok(RawHopResult {
        one_way: one_way.percentiles().into(),
        half_round_trip: half.percentiles().into(),
        return_leg: back.percentiles().into(),
        round_trip: round.percentiles().into(),
        samples: opts.samples,
        busy: opts.busy,
        pace_us: opts.pace.as_nanos() as f64 / 1e3,
        one_way_hist: one_way.buckets().collect(),
        segments: segments.map(|g| g.report()),
    })
}

/// The one-way hop's segments, one histogram each (as the cell's first
/// hop's: publish, notify, to_wait, wake, clear, take).
#[derive(Default)]
struct RawSegments([FineHistogram; 6]);

impl RawSegments {
    /// Records the segments between seven stamps; a round trip with a
    /// stamp missing (0) records nothing.
    fn record(&mut self, stamps: &[u64; 7]) {
        if stamps.contains(&0) {
            return;
        }
        for (h, w) in self.0.iter_mut().zip(stamps.windows(2)) {
            h.record(w[1].saturating_sub(w[0]));
        }
    }

    fn report(&self) -> HopSegmentsUs {
        let [a, b, c, d, e, f] = &self.0;
        HopSegmentsUs {
            publish: a.segment().into(),
            notify: b.segment().into(),
            to_wait: c.segment().into(),
            wake: d.segment().into(),
            clear: e.segment().into(),
            take: f.segment().into(),
        }
    }
}

#[cfg(test)]
mod tests {
    //! The mechanics with the pong side in a thread; the real measurement
    //! ([`measure`]) runs it in a separate process.

    use super::*;

    fn ping_pong_in_threads(busy: bool) -> RawHopResult {
        let prefix = unique_prefix();
        let pong = {
            let prefix = prefix.clone();
            std::thread::spawn(move || pong_main(&prefix, busy, !busy))
        };
        let opts = RawHopOptions {
            samples: 200,
            busy,
            pace: Duration::from_micros(200),
            warmup: 20,
            hop_trace: !busy,
            ..RawHopOptions::default()
        };
        let result = run_ping(&opts, &prefix, &mut || {
            if pong.is_finished() {
                Err("the pong thread ended".into())
            } else {
                Ok(())
            }
        });
        let pong = pong.join().expect("pong thread panicked");
        let result = result.expect("ping side");
        pong.expect("pong side stops on the stop sample");
        result
    }

    fn check(r: &RawHopResult, busy: bool) {
        assert_eq!(r.samples, 200);
        assert_eq!(r.busy, busy);
        for p in [r.one_way, r.half_round_trip, r.return_leg, r.round_trip] {
            assert_eq!(p.count, 200, "every round trip recorded: {p:?}");
            assert!(
                p.p50 <= p.p99 && p.p99 <= p.p999 && p.p999 <= p.max,
                "{p:?}"
            );
            assert!(p.max > 0.0, "{p:?}");
        }
        // Both may fall in the lowest (1 us) bucket on a fast host.
        assert!(r.one_way.p50 <= r.round_trip.p50, "{r:?}");
        assert!(r.one_way.max <= r.round_trip.max, "{r:?}");
        assert!(r.half_round_trip.p50 <= r.round_trip.p50, "{r:?}");
        let total: u64 = r.one_way_hist.iter().map(|b| b.2).sum();
        assert_eq!(total, 200);
        assert!(r.one_way_hist.iter().all(|&(lo, hi, n)| lo < hi && n > 0));
        let json = serde_json::to_string(r).expect("serializable");
        assert!(json.contains("\"one_way\"") && json.contains("\"round_trip\""));
        // Traced in event mode (the tests ask for it there), not in busy mode.
        assert_eq!(r.segments.is_some(), !busy, "{r:?}");
        if let Some(g) = &r.segments {
            let n = g.publish.count;
            // A round trip whose side found its sample without waiting has
            // no wait stamps and is left out.
            assert!(n > 0 && n <= 200, "{g:?}");
            for (name, s) in g.named() {
                assert_eq!(s.count, n, "{name}: {g:?}");
                assert!(s.p50 <= s.p99 && s.p99 <= s.max, "{name}: {s:?}");
            }
            assert!(json.contains("\"segments\""));
        }
    }

    #[test]
    fn events_ping_pong_echoes_every_sample() {
        let r = ping_pong_in_threads(false);
        check(&r, false);
    }

    #[test]
    fn busy_ping_pong_echoes_every_sample() {
        let r = ping_pong_in_threads(true);
        check(&r, true);
    }

    /// The pong side in a process of its own: the test binary runs this
    /// (ignored) test, which reads the pong arguments after `--`.
    #[test]
    #[ignore = "the pong process of `a_pong_process_answers`"]
    fn pong_process_entry() {
        let args: Vec<String> = std::env::args().collect();
        let Some(i) = args.iter().position(|a| a == "--service") else {
            return;
        };
        let busy = args.iter().any(|a| a == "--busy");
        let trace = args.iter().any(|a| a == "--hop-trace");
        pong_main(&args[i + 1], busy, trace).expect("pong process");
    }

    fn in_a_process(busy: bool) {
        let opts = RawHopOptions {
            samples: 200,
            busy,
            pace: Duration::from_micros(500),
            warmup: 20,
            pong_exe: Some(std::env::current_exe().expect("test binary")),
            hop_trace: !busy,
            pong_args_prefix: [
                "--ignored",
                "--exact",
                "--quiet",
                "raw_hop::tests::pong_process_entry",
                "--",
            ]
            .map(String::from)
            .to_vec(),
            ..RawHopOptions::default()
        };
        let r = measure(&opts).expect("measure with a pong process");
        check(&r, busy);
    }

    #[test]
    fn a_pong_process_answers_events() {
        in_a_process(false);
    }

    #[test]
    fn a_pong_process_answers_busy() {
        in_a_process(true);
    }

    #[test]
    fn pong_arguments() {
        assert_eq!(pong_args("p-1", false), ["bench-pong", "--service", "p-1"]);
        assert_eq!(
            pong_args("p-1", true),
            ["bench-pong", "--service", "p-1", "--busy"]
        );
        assert_ne!(unique_prefix(), unique_prefix());
    }

    #[test]
    fn a_missing_pong_executable_is_an_error() {
        let opts = RawHopOptions {
            samples: 1,
            pong_exe: Some("/nonexistent/snapcell-pong".into()),
            ..RawHopOptions::default()
        };
        let e = measure(&opts).expect_err("cannot spawn");
        assert!(e.contains("cannot start"), "{e}");
    }

    #[test]
    fn a_pong_process_that_exits_is_reported_and_reaped() {
        // `true` ignores its arguments and exits at once.
        let opts = RawHopOptions {
            samples: 1,
            pong_exe: Some("true".into()),
            ..RawHopOptions::default()
        };
        let e = measure(&opts).expect_err("no pong");
        assert!(e.contains("exited early"), "{e}");
    }
}
