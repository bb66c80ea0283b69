//! `snapcell bench --soak DURATION`: the cell of a config for a long run
//! with the faults of a working day — the classifier killed and stopped in
//! turn, the logger recording, a console attaching and leaving — and what
//! it cost: cycles, misses (excused / unexcused), restarts, faults, and the
//! memory of each process from the end of the warm-up to the end.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use runtime::config::{CellConfig, Role};
use serde::{Deserialize, Serialize};
use shared_types::services::{CELL_STATUS, CYCLE_STATS, SNAP_DETECTION};
use supervisor::report::RunReport;

/// How long a stopped classifier stays stopped: past the stall timeout
/// (reported unresponsive), short of the default hung timeout (killed).
pub const STALL: Duration = Duration::from_millis(1500);
/// How long a console stays attached.
pub const CONSOLE_SESSION: Duration = Duration::from_secs(5);

/// Options of a soak.
#[derive(Debug, Clone)]
pub struct SoakOptions {
    /// The cell config (from a file or the built-in default).
    pub config: CellConfig,
    /// What names the config in messages.
    pub config_name: PathBuf,
    /// The whole run.
    pub duration: Duration,
    /// A fault every this long: kill -9 and SIGSTOP of the classifier in turn.
    pub fault_every: Duration,
}

/// A fault the soak caused.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL of the classifier.
    KillClassifier,
    /// SIGSTOP of the classifier for [`STALL`], then SIGCONT.
    StallClassifier,
}

/// The fault due at slot `k` (0, 1, 2, ...): kills and stalls alternate.
pub fn fault_at(k: u64) -> FaultKind {
    if k.is_multiple_of(2) {
        FaultKind::KillClassifier
    } else {
        FaultKind::StallClassifier
    }
}

/// One fault caused.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Fault {
    /// Seconds into the run.
    pub t_s: f64,
    /// What.
    pub kind: FaultKind,
    /// The classifier's pid it hit.
    pub pid: i32,
}

/// The memory of one process over the soak.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Memory {
    /// Process name.
    pub name: String,
    /// The pid measured (the instance alive at the end).
    pub pid: i32,
    /// Resident set at that instance's first sample after the warm-up (KiB).
    pub first_kib: u64,
    /// Resident set at the end (KiB).
    pub last_kib: u64,
    /// The largest sample (KiB).
    pub max_kib: u64,
    /// `last_kib - first_kib` (KiB, may be negative).
    pub growth_kib: i64,
    /// Seconds between its first and last sample.
    pub measured_s: f64,
}

/// The result of a soak.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SoakReport {
    /// Seconds since the Unix epoch at the start.
    pub started_unix_s: u64,
    /// The run (s).
    pub duration_s: f64,
    /// A fault every this long (s).
    pub fault_every_s: f64,
    /// Every fault caused.
    pub faults: Vec<Fault>,
    /// Console sessions (attached, polled at 10 Hz, left).
    pub console_sessions: u64,
    /// Console status calls that got no answer.
    pub console_unanswered: u64,
    /// Memory of each process.
    pub memory: Vec<Memory>,
    /// Bytes recorded by the logger.
    pub recorded_bytes: u64,
    /// The cell's report (cycles, misses judged, restarts, canary, events).
    pub report: RunReport,
}

/// Resident set of `pid` (KiB), from /proc.
fn rss_kib(pid: i32) -> Option<u64> {
    let s = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    s.lines()
        .find(|l| l.starts_with("VmRSS:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// Memory samples of one process instance.
struct Samples {
    name: String,
    pid: i32,
    t_first: f64,
    first: u64,
    t_last: f64,
    last: u64,
    max: u64,
}

/// Memory samples of the processes: per name, the instance seen last.
#[derive(Default)]
struct MemoryLog {
    by_name: Vec<Samples>,
}

impl MemoryLog {
    fn sample(&mut self, t_s: f64, name: &str, pid: i32) {
        let Some(kib) = rss_kib(pid) else { return };
        let fresh = Samples {
            name: name.into(),
            pid,
            t_first: t_s,
            first: kib,
            t_last: t_s,
            last: kib,
            max: kib,
        };
        match self.by_name.iter_mut().find(|e| e.name == name) {
            Some(e) if e.pid == pid => {
                e.t_last = t_s;
                e.last = kib;
                e.max = e.max.max(kib);
            }
            // A restarted process: its new instance is measured from now.
            Some(e) => *e = fresh,
            None => self.by_name.push(fresh),
        }
    }

    fn report(&self) -> Vec<Memory> {
        self.by_name
            .iter()
            .map(|e| Memory {
                name: e.name.clone(),
                pid: e.pid,
                first_kib: e.first,
                last_kib: e.last,
                max_kib: e.max,
                growth_kib: e.last as i64 - e.first as i64,
                measured_s: e.t_last - e.t_first,
            })
            .collect()
    }
}

/// Attaches a console to `instance` every `every` for [`CONSOLE_SESSION`]:
/// the TUI's ports (command client, status, statistics and detections),
/// polled at 10 Hz, then closed.
fn consoles(
    instance: String,
    every: Duration,
    stop: Arc<AtomicBool>,
    sessions: Arc<AtomicU64>,
    unanswered: Arc<AtomicU64>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        // A display yields to the cell, as the real console does.
        // SAFETY: plain syscall on this thread.
        unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) };
        let nap = |d: Duration| {
            let t = Instant::now();
            while t.elapsed() < d && !stop.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(50));
            }
        };
        nap(every / 2);
        while !stop.load(Ordering::Relaxed) {
            if let (Ok(c), Ok(node)) = (
                console::Console::connect(&instance),
                runtime::CellNode::new(&instance, &format!("soak-tui-{}", std::process::id())),
            ) && let (Ok(status), Ok(stats), Ok(snaps)) = (
                node.subscriber(CELL_STATUS),
                node.subscriber(CYCLE_STATS),
                node.subscriber_with_buffer(SNAP_DETECTION, 64),
            ) {
                sessions.fetch_add(1, Ordering::Relaxed);
                let t = Instant::now();
                let mut n = 0u64;
                while t.elapsed() < CONSOLE_SESSION && !stop.load(Ordering::Relaxed) {
                    let _ = (status.latest(), stats.latest());
                    snaps.for_each(|_| {});
                    if n.is_multiple_of(10) && c.call("status").is_err() {
                        unanswered.fetch_add(1, Ordering::Relaxed);
                    }
                    n += 1;
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
            nap(every);
        }
    })
}

fn dir_bytes(dir: &std::path::Path) -> u64 {
    std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(Result::ok)
                .filter_map(|e| e.metadata().ok())
                .map(|m| m.len())
                .sum()
        })
        .unwrap_or(0)
}

/// Runs the soak.
pub fn run(opts: &SoakOptions) -> Result<SoakReport, String> {
    let started_unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let dir = tempfile::tempdir().map_err(|e| format!("temp dir: {e}"))?;
    let mut cfg = opts.config.clone();
    cfg.logger.directory = Some(dir.path().join("rec"));
    let instance = format!("soak-{}", std::process::id());
    let mut sup = crate::bench::start_cell(cfg, &opts.config_name, &instance, opts.duration)?;
    let stop = Arc::new(AtomicBool::new(false));
    let sessions = Arc::new(AtomicU64::new(0));
    let unanswered = Arc::new(AtomicU64::new(0));
    let console = consoles(
        instance,
        opts.fault_every,
        stop.clone(),
        sessions.clone(),
        unanswered.clone(),
    );
    let warm_up = (opts.duration / 10).min(Duration::from_secs(60));
    let t0 = Instant::now();
    let mut faults = Vec::new();
    let mut next_fault = 1u64;
    let mut stopped: Option<(i32, Instant)> = None;
    let mut memory = MemoryLog::default();
    let mut sampled: Option<Instant> = None;
    sup.supervise_with(Some(opts.duration), |sup| {
        let now = t0.elapsed();
        if let Some((pid, since)) = stopped
            && since.elapsed() >= STALL
        {
            // SAFETY: plain syscall on a child of this process.
            unsafe { libc::kill(pid, libc::SIGCONT) };
            stopped = None;
        }
        // No fault so close to the end that its recovery would not be seen.
        let room = now + 4 * STALL <= opts.duration;
        if room && now >= opts.fault_every * next_fault as u32 && stopped.is_none() {
            let classifier = sup.core().with_role(Role::Classifier).and_then(|p| p.pid);
            if let Some(pid) = classifier {
                let kind = fault_at(next_fault - 1);
                let sig = match kind {
                    FaultKind::KillClassifier => libc::SIGKILL,
                    FaultKind::StallClassifier => libc::SIGSTOP,
                };
                // SAFETY: as above.
                unsafe { libc::kill(pid, sig) };
                if kind == FaultKind::StallClassifier {
                    stopped = Some((pid, Instant::now()));
                }
                faults.push(Fault {
                    t_s: now.as_secs_f64(),
                    kind,
                    pid,
                });
                next_fault += 1;
            }
        }
        if now >= warm_up && sampled.is_none_or(|s| s.elapsed() >= Duration::from_secs(10)) {
            sampled = Some(Instant::now());
            for p in sup.core().procs() {
                if let Some(pid) = p.pid {
                    memory.sample(now.as_secs_f64(), &p.name, pid);
                }
            }
        }
    });
    if let Some((pid, _)) = stopped {
        // SAFETY: as above.
        unsafe { libc::kill(pid, libc::SIGCONT) };
    }
    // The last memory sample, before the processes stop.
    let end = t0.elapsed().as_secs_f64();
    for p in sup.core().procs() {
        if let Some(pid) = p.pid {
            memory.sample(end, &p.name, pid);
        }
    }
    stop.store(true, Ordering::Relaxed);
    let _ = console.join();
    sup.shutdown();
    let report = sup.report();
    Ok(SoakReport {
        started_unix_s,
        duration_s: end,
        fault_every_s: opts.fault_every.as_secs_f64(),
        faults,
        console_sessions: sessions.load(Ordering::Relaxed),
        console_unanswered: unanswered.load(Ordering::Relaxed),
        memory: memory.report(),
        recorded_bytes: dir_bytes(&dir.path().join("rec")),
        report,
    })
}

/// A summary for people.
pub fn summary(s: &SoakReport) -> String {
    let r = &s.report;
    let j = &r.misses_judged;
    let mut out = format!(
        "soak of {:.0} s: {} cycles ({} running), {} misses: {} unexcused, {} excused by host stalls; {} faults caused, {} console sessions ({} unanswered calls); {} bytes recorded\n",
        s.duration_s,
        r.cycles,
        r.running_cycles,
        r.misses,
        j.unexcused,
        j.excused,
        s.faults.len(),
        s.console_sessions,
        s.console_unanswered,
        s.recorded_bytes
    );
    out.push_str("process      restarts  faults   RSS first   last    max (KiB)  growth over\n");
    for p in &r.processes {
        let m = s.memory.iter().find(|m| m.name == p.name);
        out.push_str(&format!(
            "{:<12} {:>8} {:>7} {:>11} {:>6} {:>6}   {:>+8} KiB in {:.0} s\n",
            p.name,
            p.restarts,
            p.faults,
            m.map_or(0, |m| m.first_kib),
            m.map_or(0, |m| m.last_kib),
            m.map_or(0, |m| m.max_kib),
            m.map_or(0, |m| m.growth_kib),
            m.map_or(0.0, |m| m.measured_s)
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kills_and_stalls_alternate() {
        assert_eq!(fault_at(0), FaultKind::KillClassifier);
        assert_eq!(fault_at(1), FaultKind::StallClassifier);
        assert_eq!(fault_at(2), FaultKind::KillClassifier);
    }

    #[test]
    fn memory_follows_the_instance_alive_at_the_end() {
        let me = std::process::id() as i32;
        let mut m = MemoryLog::default();
        m.sample(1.0, "a", me);
        m.sample(2.0, "a", me);
        let r = m.report();
        assert_eq!(r.len(), 1);
        assert_eq!(r[0].pid, me);
        assert!(r[0].first_kib > 0 && r[0].max_kib >= r[0].last_kib);
        assert_eq!(r[0].measured_s, 1.0);
        // A gone pid is not sampled.
        m.sample(3.0, "b", i32::MAX);
        assert_eq!(m.report().len(), 1);
    }
}
