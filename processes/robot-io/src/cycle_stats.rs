//! Cycle statistics of the clock: period jitter, wake latency, misses,
//! overruns, the state→command latency and each hop of the path.

use runtime::stats::{FineHistogram, Histogram};
use shared_types::{CycleStats, HopSegments, PathTrace};

use crate::gate::Outcome;

/// What a cycle counted as ([`CycleStatsCollector::judge`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Judged {
    /// No command was expected (the path does not run).
    NotExpected,
    /// A command answered in time (or the controller asked for a safe stop).
    Answered,
    /// A deadline miss: no command in time, or no state to answer (a robot
    /// clock's read that timed out).
    Miss,
    /// A command was refused, or robot-io's own state was not published.
    Rejected,
}

/// robot-io's own stamps of one cycle's first hop (`cell.hop_trace`;
/// CLOCK_MONOTONIC ns, 0 where not taken).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IoStamps {
    /// The state was published, before any notification.
    pub published_ns: u64,
    /// The path's listener (dmp) was notified.
    pub notified_ns: u64,
    /// robot-io began to wait for the command.
    pub waiting_ns: u64,
}

/// The six segments of the first hop, one histogram each.
#[derive(Debug, Clone, Default)]
struct Segments {
    publish: FineHistogram,
    notify: FineHistogram,
    to_wait: FineHistogram,
    wake: FineHistogram,
    clear: FineHistogram,
    take: FineHistogram,
}

/// Collects the statistics of every cycle (allocation-free after `new`).
#[derive(Debug, Clone)]
pub struct CycleStatsCollector {
    period_ns: u64,
    overrun_threshold_ns: u64,
    last_wake_ns: Option<u64>,
    last_late_ns: u64,
    jitter: Histogram,
    wake: Histogram,
    latency: Histogram,
    hop_dmp: Histogram,
    hop_ctl: Histogram,
    hop_robot: Histogram,
    /// Only with [`CycleStatsCollector::trace_hops`] (120 KiB).
    segments: Option<Box<Segments>>,
    plot: shared_types::LatencyHistogram,
    stats: CycleStats,
    read_timeouts: u64,
}

impl CycleStatsCollector {
    /// A collector for `period_ns` cycles; wake-ups later than
    /// `overrun_threshold_ns` count as overruns.
    pub fn new(period_ns: u64, overrun_threshold_ns: u64) -> Self {
        Self {
            period_ns,
            overrun_threshold_ns,
            last_wake_ns: None,
            last_late_ns: 0,
            jitter: Histogram::new(),
            wake: Histogram::new(),
            latency: Histogram::new(),
            hop_dmp: Histogram::new(),
            hop_ctl: Histogram::new(),
            hop_robot: Histogram::new(),
            segments: None,
            plot: shared_types::LatencyHistogram::default(),
            stats: CycleStats {
                period_ns: period_ns as u32,
                ..CycleStats::default()
            },
            read_timeouts: 0,
        }
    }

    /// Records a wake-up at `wake_ns` for the tick due at `due_ns`; returns
    /// the number of whole ticks the wake-up was late by.
    pub fn on_wake(&mut self, due_ns: u64, wake_ns: u64) -> u64 {
        self.stats.cycles += 1;
        let late = wake_ns.saturating_sub(due_ns);
        self.wake.record(late);
        if let Some(prev) = self.last_wake_ns {
            self.jitter
                .record((wake_ns.saturating_sub(prev)).abs_diff(self.period_ns));
        }
        self.last_wake_ns = Some(wake_ns);
        // The ticks run back to back after a stall are late too: one stall
        // is one overrun, the size of its first, latest wake-up.
        let catching_up = self.last_late_ns > self.period_ns;
        self.last_late_ns = late;
        if late > self.overrun_threshold_ns && !catching_up {
            self.stats.overruns += 1;
            self.stats.overrun_last_ns = late;
            self.stats.overrun_max_ns = self.stats.overrun_max_ns.max(late);
        }
        late / self.period_ns
    }

    /// Counts a cycle whose state did not come by its deadline (a robot
    /// clock's read that timed out): a cycle, not a wake-up, and not a miss
    /// of the path (no state was published); `late`: the robot was
    /// following, so its message is late (or lost), counted in
    /// [`CycleStatsCollector::read_timeouts`].
    pub fn on_read_timeout(&mut self, late: bool) {
        self.stats.cycles += 1;
        if late {
            self.read_timeouts += 1;
        }
        self.last_late_ns = 0;
    }

    /// Reads that timed out while the robot was following, so far.
    pub fn read_timeouts(&self) -> u64 {
        self.read_timeouts
    }

    /// Counts a cycle's outcome: while a command was `expected`, a missing
    /// one is a miss and a rejected one is counted; what it counted as.
    pub fn judge(&mut self, expected: bool, outcome: &Outcome) -> Judged {
        if !expected {
            return Judged::NotExpected;
        }
        self.on_expected();
        match outcome {
            Outcome::Missing => {
                self.on_miss();
                Judged::Miss
            }
            Outcome::Rejected => {
                self.on_rejected();
                Judged::Rejected
            }
            Outcome::Command(_) | Outcome::SafeStopRequested => Judged::Answered,
        }
    }

    /// Counts ticks given up after a stall too long to catch up on.
    pub fn on_skipped(&mut self, ticks: u64) {
        self.stats.skipped_ticks += ticks;
    }

    /// Records a command received at `rx_ns` answering a state published at
    /// `trace.state_tx_ns`.
    pub fn on_command(&mut self, trace: &PathTrace, rx_ns: u64) {
        self.latency.record(rx_ns.saturating_sub(trace.state_tx_ns));
        self.plot.record(rx_ns.saturating_sub(trace.state_tx_ns));
        if trace.dmp_rx_ns != 0 {
            self.hop_dmp
                .record(trace.dmp_rx_ns.saturating_sub(trace.state_tx_ns));
        }
        if trace.ctl_rx_ns != 0 && trace.dmp_tx_ns != 0 {
            self.hop_ctl
                .record(trace.ctl_rx_ns.saturating_sub(trace.dmp_tx_ns));
        }
        if trace.ctl_tx_ns != 0 {
            self.hop_robot.record(rx_ns.saturating_sub(trace.ctl_tx_ns));
        }
    }

    /// Keeps the first hop's segments from now on (`cell.hop_trace`;
    /// allocates their histograms: call it at start-up).
    pub fn trace_hops(&mut self) {
        self.segments.get_or_insert_with(Box::default);
    }

    /// Records the first hop's segments of a command whose trace carries
    /// dmp's stamps, with robot-io's own `io` stamps of its state (a cycle
    /// without all of them, `cell.hop_trace` off, records nothing). A
    /// segment that would be negative (dmp woke before robot-io waited:
    /// the two on different CPUs) counts as 0.
    pub fn on_hop_segments(&mut self, trace: &PathTrace, io: &IoStamps) {
        let stamps = [
            trace.state_tx_ns,
            io.published_ns,
            io.notified_ns,
            io.waiting_ns,
            trace.dmp_woke_ns,
            trace.dmp_cleared_ns,
            trace.dmp_rx_ns,
        ];
        let Some(s) = self.segments.as_deref_mut() else {
            return;
        };
        if stamps.contains(&0) {
            return;
        }
        for (h, w) in [
            &mut s.publish,
            &mut s.notify,
            &mut s.to_wait,
            &mut s.wake,
            &mut s.clear,
            &mut s.take,
        ]
        .into_iter()
        .zip(stamps.windows(2))
        {
            h.record(w[1].saturating_sub(w[0]));
        }
    }

    /// Counts a cycle in which a command was expected.
    pub fn on_expected(&mut self) {
        self.stats.running_cycles += 1;
    }

    /// Counts a deadline miss.
    pub fn on_miss(&mut self) {
        self.stats.misses += 1;
    }

    /// Counts a rejected command.
    pub fn on_rejected(&mut self) {
        self.stats.rejected += 1;
    }

    /// Records the largest applied acceleration.
    pub fn on_applied(&mut self, max_abs_accel: f64) {
        if max_abs_accel > self.stats.max_applied_accel {
            self.stats.max_applied_accel = max_abs_accel;
        }
    }

    /// The counters so far, without computing percentiles (cheap).
    pub fn counters(&self) -> &CycleStats {
        &self.stats
    }

    /// The statistics so far (percentiles computed now).
    pub fn snapshot(&mut self, mode: u32, safe_stops: u64) -> CycleStats {
        self.stats.mode = mode;
        self.stats.safe_stops = safe_stops;
        self.stats.period_jitter = self.jitter.percentiles();
        self.stats.wake_latency = self.wake.percentiles();
        self.stats.state_to_command = self.latency.percentiles();
        self.stats.hop_state_dmp = self.hop_dmp.percentiles();
        self.stats.hop_dmp_controller = self.hop_ctl.percentiles();
        self.stats.hop_controller_robot = self.hop_robot.percentiles();
        if let Some(g) = self.segments.as_deref() {
            self.stats.hop_segments = HopSegments {
                publish: g.publish.segment(),
                notify: g.notify.segment(),
                to_wait: g.to_wait.segment(),
                wake: g.wake.segment(),
                clear: g.clear.segment(),
                take: g.take.segment(),
            };
        }
        self.stats
    }

    /// The state→command latency histogram (for plots).
    pub fn latency_histogram(&self) -> &shared_types::LatencyHistogram {
        &self.plot
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overruns_are_counted_apart_with_their_size() {
        let mut c = CycleStatsCollector::new(4_000_000, 1_000_000);
        assert_eq!(c.on_wake(4_000_000, 4_000_050), 0);
        assert_eq!(c.on_wake(8_000_000, 8_000_010), 0);
        // the OS stalled the clock for 9 ms
        assert_eq!(c.on_wake(12_000_000, 21_000_000), 2);
        // the two catch-up ticks right after are late too, but the same stall
        assert_eq!(c.on_wake(16_000_000, 21_000_100), 1);
        assert_eq!(c.on_wake(20_000_000, 21_000_200), 0);
        c.on_skipped(2);
        c.on_expected();
        let s = c.snapshot(1, 0);
        assert_eq!(s.cycles, 5);
        assert_eq!(s.overruns, 1, "one stall, one overrun");
        assert_eq!(s.overrun_max_ns, 9_000_000);
        assert_eq!(s.skipped_ticks, 2);
        assert_eq!(s.misses, 0, "an overrun is not a miss");
        assert_eq!(s.period_jitter.count, 4);
        assert!(s.period_jitter.max_ns >= 8_999_000);
    }

    #[test]
    fn hop_latencies_from_the_trace() {
        let mut c = CycleStatsCollector::new(4_000_000, 1_000_000);
        c.trace_hops();
        let t = PathTrace {
            state_tx_ns: 1_000_000,
            dmp_rx_ns: 1_040_000,
            dmp_tx_ns: 1_045_000,
            ctl_rx_ns: 1_085_000,
            ctl_tx_ns: 1_090_000,
            ..PathTrace::default()
        };
        c.on_command(&t, 1_130_000);
        // Without hop tracing (no dmp stamps, no robot-io stamps): no segments.
        c.on_hop_segments(&t, &IoStamps::default());
        let s = c.snapshot(1, 0);
        assert_eq!(s.state_to_command.max_ns, 130_000);
        assert_eq!(s.hop_state_dmp.max_ns, 40_000);
        assert_eq!(s.hop_dmp_controller.max_ns, 40_000);
        assert_eq!(s.hop_controller_robot.max_ns, 40_000);
        assert_eq!(s.hop_segments, HopSegments::default());
    }

    #[test]
    fn the_first_hops_segments_add_up_to_the_hop() {
        let mut c = CycleStatsCollector::new(4_000_000, 1_000_000);
        c.trace_hops();
        let t = PathTrace {
            state_tx_ns: 1_000_000,
            dmp_woke_ns: 1_012_000,
            dmp_cleared_ns: 1_013_500,
            dmp_rx_ns: 1_014_000,
            dmp_tx_ns: 1_015_000,
            ctl_rx_ns: 1_020_000,
            ctl_tx_ns: 1_021_000,
        };
        let io = IoStamps {
            published_ns: 1_000_800,
            notified_ns: 1_003_800,
            waiting_ns: 1_010_000,
        };
        c.on_command(&t, 1_025_000);
        c.on_hop_segments(&t, &io);
        let s = c.snapshot(1, 0);
        let g = s.hop_segments;
        let means = [
            g.publish.mean_ns,
            g.notify.mean_ns,
            g.to_wait.mean_ns,
            g.wake.mean_ns,
            g.clear.mean_ns,
            g.take.mean_ns,
        ];
        assert_eq!(means, [800, 3_000, 6_200, 2_000, 1_500, 500]);
        assert_eq!(
            means.iter().sum::<u64>(),
            14_000,
            "the hop, state_tx -> dmp_rx"
        );
        assert_eq!(g.notify.count, 1);
        // dmp woke before robot-io waited (another CPU): 0, not a wrap.
        let early = PathTrace {
            dmp_woke_ns: 1_009_000,
            ..t
        };
        c.on_hop_segments(&early, &io);
        let wake = c.snapshot(1, 0).hop_segments.wake;
        assert_eq!((wake.count, wake.mean_ns), (2, 1_000), "(2000 + 0) / 2");
    }
}
