//! The JSON report of a headless run.

use std::path::Path;

use serde::{Deserialize, Serialize};
use shared_types::{CycleStats, HopSegments, Percentiles, PressResult, Segment, SnapTruth};

use crate::misses::MissJudgement;

/// Percentiles in microseconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PercentilesUs {
    /// Observations.
    pub count: u64,
    /// Median (µs).
    pub p50: f64,
    /// 99th percentile (µs).
    pub p99: f64,
    /// 99.9th percentile (µs).
    pub p999: f64,
    /// Maximum (µs).
    pub max: f64,
}

impl From<Percentiles> for PercentilesUs {
    fn from(p: Percentiles) -> Self {
        let us = |ns: u64| ns as f64 / 1e3;
        Self {
            count: p.count,
            p50: us(p.p50_ns),
            p99: us(p.p99_ns),
            p999: us(p.p999_ns),
            max: us(p.max_ns),
        }
    }
}

/// Clock overruns: wake-ups later than the threshold (not misses).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Overruns {
    /// How many.
    pub count: u64,
    /// The largest (ms late).
    pub max_ms: f64,
    /// The most recent (ms late).
    pub last_ms: f64,
    /// Ticks given up because a wake-up was too late to catch up on.
    pub skipped_ticks: u64,
}

/// The link to a robot whose messages are the cell's clock (the EGM
/// backend), from robot-io's [`shared_types::RobotLink`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RobotLinkReport {
    /// The backend's mode at the end (`ready`, `motors-off`,
    /// `not-following`, `fault`).
    pub mode: String,
    /// Datagrams received (every one, before the checks).
    pub received: u64,
    /// Sequence numbers that never arrived.
    pub lost: u64,
    /// Datagrams older than one applied already (never applied).
    pub reordered: u64,
    /// Copies of one applied already.
    pub duplicated: u64,
    /// Datagrams that did not decode.
    pub malformed: u64,
    /// Datagrams from another address than the robot's.
    pub foreign: u64,
    /// Applied messages a newer one of the same read superseded (queued
    /// while robot-io was late; not answered).
    #[serde(default)]
    pub superseded: u64,
    /// Cycles whose robot message did not come in time (late or lost: the
    /// link's, not the path's misses).
    pub read_timeouts: u64,
    /// Silences longer than the configured timeout (each a safe stop).
    pub silences: u64,
    /// The longest silence when it was declared a fault (ms).
    pub silence_detected_after_max_ms: f64,
    /// Answers sent.
    pub answers: u64,
    /// Answers the socket did not take.
    pub answer_errors: u64,
    /// A robot message's arrival (kernel stamp) → its answer's send.
    pub answer_latency_us: PercentilesUs,
}

impl RobotLinkReport {
    /// The report of robot-io's link statistics; `None` for a backend
    /// without a link (the simulated arm).
    pub fn from_link(l: &shared_types::RobotLink) -> Option<Self> {
        (l.robot_clocked != 0 || l.received > 0).then(|| Self {
            mode: match l.backend_mode {
                0 => "ready",
                1 => "motors-off",
                2 => "not-following",
                3 => "fault",
                _ => "unknown",
            }
            .to_string(),
            received: l.received,
            lost: l.lost,
            reordered: l.reordered,
            duplicated: l.duplicated,
            malformed: l.malformed,
            foreign: l.foreign,
            superseded: l.superseded,
            read_timeouts: l.read_timeouts,
            silences: l.silences,
            silence_detected_after_max_ms: l.silence_detected_after_max_ns as f64 / 1e6,
            answers: l.answers,
            answer_errors: l.answer_errors,
            answer_latency_us: l.answer_latency.into(),
        })
    }
}

/// One segment of a hop in microseconds (100 ns resolution; the mean is
/// exact, so the means of a hop's segments add up to the hop's mean).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct SegmentUs {
    /// Observations.
    pub count: u64,
    /// Mean (µs).
    pub mean: f64,
    /// Median (µs).
    pub p50: f64,
    /// 99th percentile (µs).
    pub p99: f64,
    /// Maximum (µs).
    pub max: f64,
}

impl From<Segment> for SegmentUs {
    fn from(s: Segment) -> Self {
        let us = |ns: u64| ns as f64 / 1e3;
        Self {
            count: s.count,
            mean: us(s.mean_ns),
            p50: us(s.p50_ns),
            p99: us(s.p99_ns),
            max: us(s.max_ns),
        }
    }
}

/// The first hop (robot-io → dmp) in its segments, from `cell.hop_trace`'s
/// stamps: robot-io's `publish` (the state's stamp → published),
/// `notify` (→ dmp notified), `to_wait` (→ robot-io waits for the
/// command), the kernel's `wake` (→ dmp's `ppoll` returned), dmp's
/// `clear` (→ wake-ups consumed, handler called) and `take` (→ the state
/// taken, the hop's end).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct HopSegmentsUs {
    /// The state's stamp → published.
    pub publish: SegmentUs,
    /// Published → dmp notified.
    pub notify: SegmentUs,
    /// Notified → robot-io waits.
    pub to_wait: SegmentUs,
    /// robot-io waits → dmp woke.
    pub wake: SegmentUs,
    /// dmp woke → wake-ups consumed.
    pub clear: SegmentUs,
    /// Consumed → the state taken.
    pub take: SegmentUs,
}

impl HopSegmentsUs {
    /// The segments robot-io measured; `None` when it measured none
    /// (`cell.hop_trace` off).
    pub fn from_wire(s: &HopSegments) -> Option<Self> {
        (s.publish.count > 0).then(|| Self {
            publish: s.publish.into(),
            notify: s.notify.into(),
            to_wait: s.to_wait.into(),
            wake: s.wake.into(),
            clear: s.clear.into(),
            take: s.take.into(),
        })
    }

    /// The segments in order, with their names.
    pub fn named(&self) -> [(&'static str, SegmentUs); 6] {
        [
            ("publish", self.publish),
            ("notify", self.notify),
            ("to_wait", self.to_wait),
            ("wake", self.wake),
            ("clear", self.clear),
            ("take", self.take),
        ]
    }
}

/// Latency of each hop of the 250 Hz path.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Hops {
    /// robot-io → dmp.
    pub robot_io_to_dmp: PercentilesUs,
    /// dmp → controller.
    pub dmp_to_controller: PercentilesUs,
    /// controller → robot-io.
    pub controller_to_robot_io: PercentilesUs,
}

/// One process in the report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ProcessReport {
    /// Name in the config.
    pub name: String,
    /// Last pid.
    pub pid: u32,
    /// Final supervised state.
    pub state: String,
    /// Restarts during the run.
    pub restarts: u32,
    /// Every exit during the run (including the final one).
    pub exits: Vec<String>,
    /// Why it last exited.
    pub last_exit: String,
    /// Why it was down at the end (state `failed` or `refused`), else empty.
    #[serde(default)]
    pub down_reason: String,
    /// CPU time over the run, all its instances (s).
    pub cpu_s: f64,
    /// CPU time as a share of one core over the run (%).
    pub cpu_percent: f64,
    /// Work items it reported.
    pub processed: u64,
    /// Faults it reported.
    pub faults: u64,
    /// Its last status line (the logger's: recording state, part file,
    /// per-topic counts of received, dropped and lost samples).
    #[serde(default)]
    pub detail: String,
    /// Log lines it dropped because its output (stderr) did not take them
    /// (its last instance's count).
    #[serde(default)]
    pub log_dropped: u64,
    /// Times it was reported unresponsive.
    pub unresponsive: u32,
    /// Scheduling the OS granted it ("SCHED_FIFO 60, CPUs 0-1", ...).
    #[serde(default)]
    pub scheduling: String,
    /// Model generation at the end (hot swaps done; 0 without any).
    #[serde(default)]
    pub generation: u32,
    /// The swapped-in model file it ran at the end, if any.
    #[serde(default)]
    pub model: Option<String>,
    /// What it refused (from publishers the launcher did not start) or lost
    /// of each topic it reads, from its last heartbeat.
    #[serde(default)]
    pub inputs: Vec<runtime::trust::InputSummary>,
    /// What it sent and failed to send of each topic it writes, from its
    /// last heartbeat.
    #[serde(default)]
    pub outputs: Vec<runtime::trust::OutputSummary>,
    /// Its memory (locked?) and what its cycle thread allocated and
    /// faulted after start-up; `None` if no heartbeat said.
    #[serde(default)]
    pub memory: Option<MemoryReport>,
}

/// A process's memory and its cycle thread after start-up (notes §NN):
/// from its last heartbeat, and the page faults the launcher read from
/// `/proc/PID/task/TID/stat` while it ran.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct MemoryReport {
    /// `mlockall` granted.
    pub locked: bool,
    /// Its cycle thread's stack touched at start-up.
    pub stack_prefaulted: bool,
    /// The allocation watch was armed on the cycle thread (the start-up
    /// was over).
    pub watched: bool,
    /// Its allocator counts (a probe allocation was counted when armed):
    /// without it, zero allocations prove nothing.
    pub counting: bool,
    /// The cycle thread's id.
    pub cycle_thread: u32,
    /// Work items (cycles) processed since the watch was armed.
    pub cycles_watched: u64,
    /// Allocations on the cycle thread since then.
    pub allocs: u64,
    /// Frees on the cycle thread since then.
    pub frees: u64,
    /// Bytes those allocations asked for.
    pub alloc_bytes: u64,
    /// Allocations inside the IPC's own calls (iceoryx2 0.10 allocates a
    /// reference count for every sample it loans), counted apart.
    #[serde(default)]
    pub ipc_allocs: u64,
    /// Minor page faults of the cycle thread since then (at the launcher's
    /// last reading; `None`: never read).
    pub minor_faults: Option<u64>,
    /// Major page faults of the cycle thread since then.
    pub major_faults: Option<u64>,
}

impl MemoryReport {
    /// From a heartbeat's watch and the launcher's newest (minor, major)
    /// reading of the thread's faults; `None` for a watch never reported.
    pub fn of(w: &shared_types::MemoryWatch, faults: Option<(u64, u64)>) -> Option<Self> {
        use shared_types::MemoryWatch as W;
        if w.flags == 0 {
            return None;
        }
        let watched = w.has(W::ARMED);
        let faults = faults.filter(|_| watched);
        Some(Self {
            locked: w.has(W::LOCKED),
            stack_prefaulted: w.has(W::STACK_PREFAULTED),
            watched,
            counting: w.has(W::COUNTING),
            cycle_thread: w.tid,
            cycles_watched: w.cycles,
            allocs: w.allocs,
            frees: w.frees,
            alloc_bytes: w.alloc_bytes,
            ipc_allocs: w.ipc_allocs,
            minor_faults: faults.map(|(m, _)| m.saturating_sub(w.minor_faults_at_arm)),
            major_faults: faults.map(|(_, m)| m.saturating_sub(w.major_faults_at_arm)),
        })
    }
}

/// One bucket of the canary's wake-up lateness.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct LateBucket {
    /// Wake-ups less late than this (µs); `None` for the last bucket.
    pub below_us: Option<u64>,
    /// How many.
    pub count: u64,
}

/// What the canary saw of the host (see `crate::canary`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CanaryReport {
    /// Period of its threads (µs).
    pub period_us: u64,
    /// A stall at least this long in a miss's window excuses the miss (µs).
    pub excuse_us: u64,
    /// The CPUs it watched (those of the 250 Hz path).
    pub cpus: Vec<usize>,
    /// What the OS granted each thread.
    pub scheduling: Vec<String>,
    /// Wake-ups, all threads.
    pub wakeups: u64,
    /// The latest wake-up (ms late).
    pub max_late_ms: f64,
    /// Stalls at least `excuse_us` long.
    pub stalls: u64,
    /// Share of the run inside such stalls' sleeps (%): how much of the run
    /// a miss could be excused in by chance.
    pub coverage_percent: f64,
    /// Records lost (the launcher did not drain them in time).
    pub dropped: u64,
    /// Wake-ups by lateness.
    pub late_histogram: Vec<LateBucket>,
}

/// One supervisor event.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Event {
    /// Milliseconds since the launcher started.
    pub t_ms: u64,
    /// Process (or `cell`).
    pub process: String,
    /// What happened.
    pub what: String,
}

/// The report of a run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunReport {
    /// Instance name.
    pub instance: String,
    /// Config file.
    pub config: String,
    /// Nominal rate (Hz).
    pub rate_hz: u32,
    /// Wall time from cell running to shutdown (s).
    pub duration_s: f64,
    /// Cycles executed by robot-io.
    pub cycles: u64,
    /// Cycles executed while the cell was running (commands expected).
    pub running_cycles: u64,
    /// Commands that did not arrive within the budget.
    pub misses: u64,
    /// The misses held against the canary's stalls: excused (the host's),
    /// unexcused (the cell's), and each one with its stall.
    #[serde(default)]
    pub misses_judged: MissJudgement,
    /// What the canary saw of the host; `None` when it was off.
    #[serde(default)]
    pub canary: Option<CanaryReport>,
    /// Commands rejected as invalid.
    pub rejected: u64,
    /// Clock overruns.
    pub overruns: Overruns,
    /// Deviation of each period from nominal.
    pub period_jitter_us: PercentilesUs,
    /// Lateness of the clock's wake-ups against their absolute deadlines.
    pub wake_latency_us: PercentilesUs,
    /// State published → command received.
    pub state_to_command_us: PercentilesUs,
    /// Per hop.
    pub hops_us: Hops,
    /// The first hop in its segments (`cell.hop_trace`; absent when off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hop_segments_us: Option<HopSegmentsUs>,
    /// Safe stops entered.
    pub safe_stops: u64,
    /// Largest |acceleration| applied to any joint.
    pub max_applied_accel: f64,
    /// The robot's link, for a robot on one (the EGM backend); absent for
    /// the simulated arm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub robot_link: Option<RobotLinkReport>,
    /// Every press step of the task sequence, in order (none without
    /// press steps): how it ended and, on the simulated arm, against the
    /// part's true snap.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub presses: Vec<PressReport>,
    /// The presses in figures (absent without press steps).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub press_summary: Option<PressSummary>,
    /// Processes in start order.
    pub processes: Vec<ProcessReport>,
    /// Total CPU of the cell's processes, share of one core (%).
    pub cpu_percent_total: f64,
    /// CPU time the hypervisor stole from this machine during the run, summed
    /// over CPUs (ms; from /proc/stat). Non-zero on a shared virtual machine:
    /// a steal of a few ms that hits the path is a miss nobody in the cell caused.
    pub steal_ms: f64,
    /// Samples the launcher refused because the launcher did not start their
    /// publisher for the topic's role (heartbeats, robot-io's topics, ...).
    #[serde(default)]
    pub foreign_samples: u64,
    /// Every unknown node seen in the instance during the run ("name (pid
    /// P)"): each was an alarm.
    #[serde(default)]
    pub unknown_nodes: Vec<String>,
    /// Log lines the launcher itself dropped because its output did not
    /// take them (each process's own count is in `processes`).
    #[serde(default)]
    pub launcher_log_dropped: u64,
    /// Supervisor events.
    pub events: Vec<Event>,
    /// True when the cell ran and shut down as asked; false when a critical
    /// process failed for good (`ended_by` says which and why).
    pub ok: bool,
    /// Why the run ended.
    pub ended_by: String,
}

impl RunReport {
    /// Fills the cycle figures from robot-io's statistics.
    pub fn set_cycle_stats(&mut self, s: &CycleStats) {
        self.cycles = s.cycles;
        self.running_cycles = s.running_cycles;
        self.misses = s.misses;
        self.rejected = s.rejected;
        self.overruns = Overruns {
            count: s.overruns,
            max_ms: s.overrun_max_ns as f64 / 1e6,
            last_ms: s.overrun_last_ns as f64 / 1e6,
            skipped_ticks: s.skipped_ticks,
        };
        self.period_jitter_us = s.period_jitter.into();
        self.wake_latency_us = s.wake_latency.into();
        self.state_to_command_us = s.state_to_command.into();
        self.hops_us = Hops {
            robot_io_to_dmp: s.hop_state_dmp.into(),
            dmp_to_controller: s.hop_dmp_controller.into(),
            controller_to_robot_io: s.hop_controller_robot.into(),
        };
        self.hop_segments_us = HopSegmentsUs::from_wire(&s.hop_segments);
        self.safe_stops = s.safe_stops;
        self.max_applied_accel = s.max_applied_accel;
        self.robot_link = RobotLinkReport::from_link(&s.link);
    }

    /// Writes the report as JSON atomically (temporary file, then rename),
    /// so a reader never sees half a report.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        write_atomic(path, text.as_bytes())
    }
}

/// Writes `bytes` to `path` through a temporary file in the same folder.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other("report path has no file name"))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Total steal time of the machine so far (ms), from the `cpu` line of /proc/stat.
pub fn steal_ms_now() -> f64 {
    let Ok(stat) = std::fs::read_to_string("/proc/stat") else {
        return 0.0;
    };
    let Some(line) = stat.lines().find(|l| l.starts_with("cpu ")) else {
        return 0.0;
    };
    let steal: f64 = line
        .split_whitespace()
        .nth(8)
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    // SAFETY: plain sysconf query.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
    steal * 1000.0 / hz
}

/// One press step of a run (`presses` in the report; scripts rely on it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PressReport {
    /// Press steps before it in the run.
    pub index: u32,
    /// `snap`, `timeout`, `guard`, `aborted` (the arm stopped following),
    /// or `false_alarm`: it ended on a detection more than n_pre samples
    /// before the part's true snap, or where the part did not snap at all
    /// (outside every positive window; simulated arm only).
    pub outcome: String,
    /// The task step's index in the task list.
    pub step: u32,
    /// Arm time the press began (s).
    pub start_s: f64,
    /// Arm time of the state whose reference stopped the press (s).
    pub stopped_s: f64,
    /// Arm time of the part's true snap (the peak sample: the centre of the
    /// paper's positive window) during the press or the steps after it up
    /// to the next press; simulated arm only.
    pub true_snap_s: Option<f64>,
    /// Arm time of the state the ending detection was about (s).
    pub detected_s: Option<f64>,
    /// Detection − true snap (samples; slightly negative inside the
    /// positive window).
    pub delay_samples: Option<i64>,
    /// The press's stop − true snap (samples): the detection latency end to
    /// end, classifier, its topic and dmp's next cycle included.
    pub stop_delay_samples: Option<i64>,
    /// The model generation whose detection ended the press.
    pub generation: Option<u32>,
    /// For a guard: the joint and its torque change (Nm).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub guard: Option<(u32, f64)>,
}

/// Min, median and max of a set of sample counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SampleSpread {
    /// Smallest.
    pub min: i64,
    /// Median (the upper one of an even count).
    pub p50: i64,
    /// Largest.
    pub max: i64,
}

impl SampleSpread {
    /// The spread of `v` (any order); `None` when it is empty.
    pub fn of(v: impl IntoIterator<Item = i64>) -> Option<Self> {
        let mut v: Vec<i64> = v.into_iter().collect();
        v.sort_unstable();
        Some(Self {
            min: *v.first()?,
            p50: v[v.len() / 2],
            max: *v.last()?,
        })
    }
}

/// The presses of a run in figures (`press_summary` in the report): how
/// they ended, and the detection latency end to end against the simulated
/// part's true snap.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PressSummary {
    /// Press steps.
    pub presses: usize,
    /// Ended on a snap detection inside its positive window.
    pub snap: usize,
    /// Ended by the torque guard.
    pub guard: usize,
    /// Ended by their timeout.
    pub timeout: usize,
    /// Ended because the arm stopped following (a safe stop, the run's end).
    pub aborted: usize,
    /// Ended on a detection outside every positive window.
    pub false_alarm: usize,
    /// Presses whose part truly snapped (simulated arm only).
    pub true_snaps: usize,
    /// Of those, the presses that did not end on their snap (by guard,
    /// timeout, abort or a false alarm before it).
    pub missed_snaps: usize,
    /// The ending detection − the true snap (samples): which state the
    /// classifier first called positive.
    pub detection_delay_samples: Option<SampleSpread>,
    /// The press's stop − the true snap (samples): the detection latency
    /// end to end (classifier, its topic, dmp's next cycle).
    pub stop_delay_samples: Option<SampleSpread>,
}

impl PressSummary {
    /// The summary of `presses`; `None` for a run without press steps.
    pub fn of(presses: &[PressReport]) -> Option<Self> {
        if presses.is_empty() {
            return None;
        }
        let count = |o: &str| presses.iter().filter(|p| p.outcome == o).count();
        let true_snaps = presses.iter().filter(|p| p.true_snap_s.is_some()).count();
        let snap = count("snap");
        Some(Self {
            presses: presses.len(),
            snap,
            guard: count("guard"),
            timeout: count("timeout"),
            aborted: count("aborted"),
            false_alarm: count("false_alarm"),
            true_snaps,
            missed_snaps: presses
                .iter()
                .filter(|p| p.true_snap_s.is_some() && p.outcome != "snap")
                .count(),
            detection_delay_samples: SampleSpread::of(
                presses.iter().filter_map(|p| p.delay_samples),
            ),
            stop_delay_samples: SampleSpread::of(
                presses.iter().filter_map(|p| p.stop_delay_samples),
            ),
        })
    }

    /// One line for a terminal (`presses: ...`).
    pub fn line(&self) -> String {
        let delay = match self.stop_delay_samples {
            Some(d) => format!(
                "; stop after the true snap (samples) min {} p50 {} max {}",
                d.min, d.p50, d.max
            ),
            None => String::new(),
        };
        let missed = if self.true_snaps > 0 {
            format!(
                "; true snaps {}, missed {}",
                self.true_snaps, self.missed_snaps
            )
        } else {
            String::new()
        };
        format!(
            "presses: {} (snap {}, guard {}, timeout {}, aborted {}, false alarm {}){missed}{delay}",
            self.presses, self.snap, self.guard, self.timeout, self.aborted, self.false_alarm,
        )
    }
}

/// The presses of a run from dmp's [`PressResult`]s and the simulated
/// part's [`SnapTruth`] events (`dt`: the cycle; `n_pre`: the detector's
/// samples before the peak that still count as its snap, 0 for a detector
/// without a window). A press is matched with the first true snap from its
/// start to the next press's start.
pub fn presses(
    results: &[PressResult],
    truths: &[SnapTruth],
    dt: f64,
    n_pre: usize,
) -> Vec<PressReport> {
    let snaps: Vec<&SnapTruth> = truths
        .iter()
        .filter(|t| t.event == SnapTruth::SNAP)
        .collect();
    let simulated = !truths.is_empty();
    results
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let time = |seq: u64| r.stop_time - (r.stop_seq as f64 - seq as f64) * dt;
            let until = results.get(i + 1).map_or(u64::MAX, |n| n.start_seq);
            let truth = snaps
                .iter()
                .find(|t| (r.start_seq..until).contains(&t.state_seq));
            let snap = r.outcome == PressResult::SNAP;
            let detection = snap.then_some(r.detection_seq);
            let delay = |seq: u64| truth.map(|t| seq as i64 - t.state_seq as i64);
            let early = match (detection, truth) {
                (Some(d), Some(t)) => d + (n_pre as u64) < t.state_seq,
                (Some(_), None) => simulated,
                _ => false,
            };
            PressReport {
                index: i as u32,
                outcome: if early {
                    "false_alarm".into()
                } else {
                    r.outcome_name().into()
                },
                step: r.step,
                start_s: time(r.start_seq),
                stopped_s: r.stop_time,
                true_snap_s: truth.map(|t| t.sim_time),
                detected_s: detection.map(time),
                delay_samples: detection.and_then(delay),
                stop_delay_samples: if snap { delay(r.stop_seq) } else { None },
                generation: snap.then_some(r.generation),
                guard: (r.outcome == PressResult::GUARD).then_some((r.guard_joint, r.guard_torque)),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(outcome: u32, start: u64, stop: u64, detection: u64) -> PressResult {
        PressResult {
            outcome,
            start_seq: start,
            stop_seq: stop,
            stop_time: (stop - 1) as f64 * 0.004,
            detection_seq: detection,
            generation: 3,
            ..PressResult::default()
        }
    }

    fn snap(seq: u64) -> SnapTruth {
        SnapTruth {
            event: SnapTruth::SNAP,
            state_seq: seq,
            sim_time: (seq - 1) as f64 * 0.004,
            ..SnapTruth::default()
        }
    }

    #[test]
    fn presses_are_matched_with_their_parts_true_snap() {
        let contact = SnapTruth {
            event: SnapTruth::CONTACT,
            state_seq: 150,
            ..SnapTruth::default()
        };
        let results = [
            result(PressResult::SNAP, 100, 505, 504), // 4 after the snap at 500
            result(PressResult::SNAP, 600, 700, 690), // 30 before the snap at 720: false alarm
            result(PressResult::SNAP, 800, 900, 899), // no snap at all: false alarm
            result(PressResult::GUARD, 1000, 1400, 0), // the snap at 1100 went undetected
            result(PressResult::SNAP, 1500, 1603, 1598), // 2 before the peak: inside n_pre
        ];
        let truths = [contact, snap(500), snap(720), snap(1100), snap(1600)];
        let p = presses(&results, &truths, 0.004, 5);
        let outcomes: Vec<&str> = p.iter().map(|p| p.outcome.as_str()).collect();
        assert_eq!(
            outcomes,
            ["snap", "false_alarm", "false_alarm", "guard", "snap"]
        );
        assert_eq!(p[0].delay_samples, Some(4));
        assert_eq!(p[0].stop_delay_samples, Some(5));
        assert!((p[0].true_snap_s.unwrap() - 499.0 * 0.004).abs() < 1e-12);
        assert!((p[0].detected_s.unwrap() - 503.0 * 0.004).abs() < 1e-12);
        assert!((p[0].start_s - 99.0 * 0.004).abs() < 1e-12);
        assert_eq!(p[0].generation, Some(3));
        assert_eq!(p[1].delay_samples, Some(-30));
        assert_eq!(p[2].true_snap_s, None);
        assert_eq!(p[3].true_snap_s, Some(1099.0 * 0.004));
        assert_eq!((p[3].delay_samples, p[3].generation), (None, None));
        assert_eq!(p[3].guard, Some((0, 0.0)));
        assert_eq!(p[4].delay_samples, Some(-2));
        assert_eq!(p[4].stop_delay_samples, Some(3));
    }

    #[test]
    fn without_ground_truth_a_snap_is_a_snap() {
        let p = presses(&[result(PressResult::SNAP, 1, 90, 88)], &[], 0.004, 5);
        assert_eq!(p[0].outcome, "snap");
        assert_eq!((p[0].true_snap_s, p[0].delay_samples), (None, None));
        assert!(p[0].detected_s.is_some());
    }
}
