//! The canary: one thread on each CPU of the 250 Hz path, at the path's
//! priority, that sleeps to absolute deadlines and records every wake-up
//! the host delivered late. When the hypervisor steals the CPU or the
//! kernel holds it, the canary wakes late exactly as the path does; its
//! records are the evidence that a deadline miss was the host's, not the
//! cell's ([`crate::misses`] holds them against robot-io's misses).
//!
//! The canary never blocks: its records go into a bounded channel with
//! `try_send`, and a full channel counts a drop.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;

use runtime::clock::{monotonic_ns, sleep_until_ns};
use runtime::config::{CellConfig, Role};

/// Records buffered between two drains by the launcher (every 10 ms).
const CHANNEL: usize = 4096;

/// Upper bounds (µs) of the buckets of the canary's wake-up lateness; the
/// last bucket holds everything later.
pub const LATE_BUCKETS_US: [u64; 7] = [50, 100, 250, 500, 1000, 2000, 5000];

/// One late wake-up of the canary: the CPU was not given to a thread at the
/// path's priority from (at least) `due_ns` to `wake_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stall {
    /// The CPU the canary ran on.
    pub cpu: u32,
    /// When the canary went to sleep (the stall began after this).
    pub slept_ns: u64,
    /// When it was due to wake.
    pub due_ns: u64,
    /// When it woke.
    pub wake_ns: u64,
}

impl Stall {
    /// How late the wake-up was: the stall lasted at least this long.
    pub fn late_ns(&self) -> u64 {
        self.wake_ns.saturating_sub(self.due_ns)
    }
}

/// What the canary is to do.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CanaryPlan {
    /// Period of each thread (ns).
    pub period_ns: u64,
    /// Wake-ups at least this late are recorded (ns).
    pub record_ns: u64,
    /// One thread per CPU.
    pub cpus: Vec<usize>,
    /// SCHED_FIFO priority of the threads (the path's highest), if any.
    pub fifo_priority: Option<u32>,
}

impl CanaryPlan {
    /// The plan for `cfg`, or `None` when the canary is off: the CPUs the
    /// path processes (roles robot-io, dmp, controller) are pinned to (all
    /// online CPUs if one of them is not pinned), at their highest FIFO
    /// priority.
    pub fn for_config(cfg: &CellConfig) -> Option<Self> {
        if cfg.cell.canary_period_us == 0 {
            return None;
        }
        let path: Vec<_> = cfg
            .processes
            .values()
            .filter(|p| p.enabled && matches!(p.role, Role::RobotIo | Role::Dmp | Role::Controller))
            .collect();
        let mut cpus: Vec<usize> =
            if path.is_empty() || path.iter().any(|p| p.realtime.cpu_affinity.is_empty()) {
                (0..online_cpus()).collect()
            } else {
                path.iter()
                    .flat_map(|p| p.realtime.cpu_affinity.iter().copied())
                    .collect()
            };
        cpus.sort_unstable();
        cpus.dedup();
        Some(Self {
            period_ns: u64::from(cfg.cell.canary_period_us) * 1_000,
            record_ns: u64::from(cfg.cell.canary_excuse_us) * 1_000,
            cpus,
            fifo_priority: path.iter().filter_map(|p| p.realtime.fifo_priority).max(),
        })
    }
}

fn online_cpus() -> usize {
    // SAFETY: plain sysconf query.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    usize::try_from(n).unwrap_or(1).max(1)
}

/// Counters of one canary thread (shared with the launcher).
#[derive(Debug, Default)]
struct Counters {
    wakeups: AtomicU64,
    max_late_ns: AtomicU64,
    dropped: AtomicU64,
    late: [AtomicU64; LATE_BUCKETS_US.len() + 1],
}

/// The counters of the canary so far.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct CanaryCounts {
    /// Wake-ups, all threads.
    pub wakeups: u64,
    /// The latest wake-up (ns late), any thread.
    pub max_late_ns: u64,
    /// Records lost because the launcher did not drain in time.
    pub dropped: u64,
    /// Wake-ups per lateness bucket ([`LATE_BUCKETS_US`], then the rest).
    pub late_histogram: Vec<u64>,
}

/// The running canary threads.
pub struct Canary {
    plan: CanaryPlan,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    counters: Vec<Arc<Counters>>,
    stalls: Receiver<Stall>,
    scheduling: Vec<String>,
}

impl Canary {
    /// Starts one thread per CPU of `plan`; each reports what the OS granted
    /// it before the call returns.
    pub fn start(plan: CanaryPlan) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = sync_channel(CHANNEL);
        let (granted_tx, granted_rx) = sync_channel(plan.cpus.len());
        let mut threads = Vec::new();
        let mut counters = Vec::new();
        for &cpu in &plan.cpus {
            let c = Arc::new(Counters::default());
            counters.push(c.clone());
            let (stop, tx, granted_tx) = (stop.clone(), tx.clone(), granted_tx.clone());
            let plan = plan.clone();
            threads.push(
                std::thread::Builder::new()
                    .name(format!("canary-{cpu}"))
                    .spawn(move || {
                        let grant = take_cpu(cpu, plan.fifo_priority);
                        let _ = granted_tx.send(format!("CPU {cpu}: {grant}"));
                        drop(granted_tx);
                        run(cpu, &plan, &stop, &tx, &c);
                    })?,
            );
        }
        drop(granted_tx);
        let mut scheduling: Vec<String> = granted_rx.iter().collect();
        scheduling.sort();
        Ok(Self {
            plan,
            stop,
            threads,
            counters,
            stalls: rx,
            scheduling,
        })
    }

    /// The plan it runs.
    pub fn plan(&self) -> &CanaryPlan {
        &self.plan
    }

    /// What the OS granted each thread ("CPU 1: SCHED_FIFO 61", ...).
    pub fn scheduling(&self) -> &[String] {
        &self.scheduling
    }

    /// Moves the stalls recorded since the last call into `out`.
    pub fn drain(&self, out: &mut Vec<Stall>) {
        out.extend(self.stalls.try_iter());
    }

    /// The counters so far.
    pub fn counts(&self) -> CanaryCounts {
        let mut s = CanaryCounts {
            late_histogram: vec![0; LATE_BUCKETS_US.len() + 1],
            ..CanaryCounts::default()
        };
        for c in &self.counters {
            s.wakeups += c.wakeups.load(Ordering::Relaxed);
            s.max_late_ns = s.max_late_ns.max(c.max_late_ns.load(Ordering::Relaxed));
            s.dropped += c.dropped.load(Ordering::Relaxed);
            for (sum, b) in s.late_histogram.iter_mut().zip(&c.late) {
                *sum += b.load(Ordering::Relaxed);
            }
        }
        s
    }
}

impl Drop for Canary {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
    }
}

/// Pins the calling thread to `cpu` and asks for SCHED_FIFO `priority`;
/// says what was granted.
fn take_cpu(cpu: usize, priority: Option<u32>) -> String {
    let mut parts = Vec::new();
    if let Err(e) = runtime::rt::CpuSet::of(&[cpu]).pin_calling_thread() {
        parts.push(format!("not pinned ({e})"));
    }
    match priority {
        Some(p) => {
            let param = libc::sched_param {
                sched_priority: p as i32,
            };
            // SAFETY: valid sched_param; pid 0 is the calling thread on Linux.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
                parts.push(format!("SCHED_FIFO {p}"));
            } else {
                parts.push(format!(
                    "normal scheduling (SCHED_FIFO {p} refused: {})",
                    std::io::Error::last_os_error()
                ));
            }
        }
        None => parts.push("normal scheduling, as the path".into()),
    }
    parts.join(", ")
}

fn run(cpu: usize, plan: &CanaryPlan, stop: &AtomicBool, tx: &SyncSender<Stall>, c: &Counters) {
    let mut slept = monotonic_ns();
    let mut due = slept + plan.period_ns;
    while !stop.load(Ordering::Relaxed) {
        sleep_until_ns(due);
        let wake = monotonic_ns();
        if wake < due {
            continue; // a signal
        }
        let late = wake - due;
        c.wakeups.fetch_add(1, Ordering::Relaxed);
        c.max_late_ns.fetch_max(late, Ordering::Relaxed);
        let bucket = LATE_BUCKETS_US
            .iter()
            .position(|&us| late < us * 1_000)
            .unwrap_or(LATE_BUCKETS_US.len());
        c.late[bucket].fetch_add(1, Ordering::Relaxed);
        if late >= plan.record_ns {
            let stall = Stall {
                cpu: cpu as u32,
                slept_ns: slept,
                due_ns: due,
                wake_ns: wake,
            };
            if let Err(TrySendError::Full(_)) = tx.try_send(stall) {
                c.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
        // After a stall, the next deadline is one period after the wake-up:
        // the canary measures the host, it has no ticks to catch up on.
        due = (due + plan.period_ns).max(wake + plan.period_ns / 2);
        slept = monotonic_ns();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plan_follows_the_path_processes() {
        let cfg = CellConfig::parse(include_str!("../../config/cell.toml"), "cell.toml").unwrap();
        let plan = CanaryPlan::for_config(&cfg).expect("on by default");
        assert_eq!(plan.cpus, vec![1], "the path is pinned to CPU 1");
        assert_eq!(plan.fifo_priority, Some(61), "robot-io's priority");
        assert_eq!(plan.period_ns, 1_000_000);
        assert_eq!(plan.record_ns, 500_000);

        let off = CellConfig::parse(
            &include_str!("../../config/cell.toml")
                .replace("canary_period_us = 1000", "canary_period_us = 0"),
            "cell.toml",
        )
        .unwrap();
        assert_eq!(CanaryPlan::for_config(&off), None);
    }

    #[test]
    fn an_unpinned_path_process_watches_every_cpu() {
        let text = include_str!("../../config/cell.toml").replace(
            "realtime = { fifo_priority = 60, cpu_affinity = [1], lock_memory = true }\n\n[processes.dmp]",
            "realtime = { fifo_priority = 60 }\n\n[processes.dmp]",
        );
        let cfg = CellConfig::parse(&text, "cell.toml").unwrap();
        let plan = CanaryPlan::for_config(&cfg).unwrap();
        assert_eq!(plan.cpus, (0..online_cpus()).collect::<Vec<_>>());
    }

    #[test]
    fn a_canary_runs_counts_and_stops() {
        let canary = Canary::start(CanaryPlan {
            period_ns: 1_000_000,
            record_ns: 0, // record every wake-up
            cpus: vec![0],
            fifo_priority: None,
        })
        .unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let mut stalls = Vec::new();
        canary.drain(&mut stalls);
        let counts = canary.counts();
        assert!(counts.wakeups >= 10, "{counts:?}");
        assert_eq!(counts.late_histogram.iter().sum::<u64>(), counts.wakeups);
        assert!(!stalls.is_empty());
        for s in &stalls {
            assert!(s.slept_ns <= s.due_ns && s.due_ns <= s.wake_ns, "{s:?}");
        }
        assert_eq!(canary.scheduling().len(), 1);
        drop(canary); // joins
    }
}
