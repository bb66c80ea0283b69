//! Real-time options: memory locking, SCHED_FIFO, CPU affinity.
//!
//! Each option is tried once at start-up; where the OS refuses one, the
//! process says so once and carries on with normal scheduling.

use crate::config::RealtimeConfig;

/// What was asked and what the OS granted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RealtimeGrant {
    /// Memory locked.
    pub memory_locked: bool,
    /// SCHED_FIFO priority granted.
    pub fifo_priority: Option<u32>,
    /// CPUs pinned to.
    pub cpus: Vec<usize>,
    /// Nice value in force.
    pub nice: Option<i32>,
    /// One line per refused option.
    pub refused: Vec<String>,
}

impl RealtimeGrant {
    /// A one-line summary for logs and reports.
    pub fn summary(&self) -> String {
        let mut parts = Vec::new();
        if self.memory_locked {
            parts.push("memory locked".to_string());
        }
        if let Some(p) = self.fifo_priority {
            parts.push(format!("SCHED_FIFO {p}"));
        }
        if !self.cpus.is_empty() {
            parts.push(format!("CPUs {:?}", self.cpus));
        }
        if let Some(n) = self.nice {
            parts.push(format!("nice {n}"));
        }
        for r in &self.refused {
            parts.push(format!("refused: {r}"));
        }
        if parts.is_empty() {
            "normal scheduling".into()
        } else {
            parts.join(", ")
        }
    }
}

fn os_error() -> String {
    std::io::Error::last_os_error().to_string()
}

/// Applies `cfg` to the calling process and reports what was granted.
pub fn apply(cfg: &RealtimeConfig) -> RealtimeGrant {
    let mut grant = RealtimeGrant::default();
    if let Some(nice) = cfg.nice {
        // The launcher already set it before exec; a standalone start sets it here.
        // SAFETY: plain syscalls on the calling process.
        let now = unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
        if now == nice || unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, nice) } == 0 {
            grant.nice = Some(nice);
        } else {
            grant.refused.push(format!(
                "nice {nice}: {} (running at nice {now})",
                os_error()
            ));
        }
    }
    if cfg.lock_memory {
        // SAFETY: plain syscall with constant flags.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            grant.memory_locked = true;
        } else {
            grant.refused.push(format!("mlockall: {}", os_error()));
        }
    }
    if !cfg.cpu_affinity.is_empty() {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET stays in bounds (< 1024, validated).
        let ok = unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            for &cpu in &cfg.cpu_affinity {
                libc::CPU_SET(cpu, &mut set);
            }
            libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) == 0
        };
        if ok {
            grant.cpus = cfg.cpu_affinity.clone();
        } else {
            grant.refused.push(format!(
                "CPU affinity {:?}: {}",
                cfg.cpu_affinity,
                os_error()
            ));
        }
    }
    if let Some(prio) = cfg.fifo_priority {
        let param = libc::sched_param {
            sched_priority: prio as i32,
        };
        // SAFETY: valid sched_param for the calling process.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            grant.fifo_priority = Some(prio);
        } else {
            grant
                .refused
                .push(format!("SCHED_FIFO {prio}: {}", os_error()));
        }
    }
    for r in &grant.refused {
        tracing::warn!("real-time option refused by the OS, carrying on without it: {r}");
    }
    grant
}
