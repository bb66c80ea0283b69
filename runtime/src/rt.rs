//! Real-time options: memory locking (and the calling thread's stack
//! pre-faulted), SCHED_FIFO, CPU affinity.
//!
//! Each option is tried once at start-up; where the OS refuses one, the
//! process says so once and carries on with normal scheduling.

use crate::config::RealtimeConfig;

/// What was asked and what the OS granted.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RealtimeGrant {
    /// Memory locked.
    pub memory_locked: bool,
    /// The calling thread's stack touched ([`crate::path_memory::prefault_stack`]).
    pub stack_prefaulted: bool,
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
        if self.stack_prefaulted {
            parts.push(format!(
                "stack pre-faulted {} KiB",
                crate::path_memory::STACK_PREFAULT / 1024
            ));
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
        // Where it is not granted, not even tried (`lock_refusal` says why):
        // never a failure.
        match crate::path_memory::lock_all() {
            Ok(()) => grant.memory_locked = true,
            Err(why) => grant.refused.push(format!("mlockall: {why}")),
        }
        // The cycles run on this thread: its stack's pages are mapped (and
        // locked, if granted) now, not in a cycle.
        crate::path_memory::prefault_stack(crate::path_memory::STACK_PREFAULT);
        grant.stack_prefaulted = true;
    }
    if !cfg.cpu_affinity.is_empty() {
        match CpuSet::of(&cfg.cpu_affinity).pin_calling_thread() {
            Ok(()) => grant.cpus = cfg.cpu_affinity.clone(),
            Err(e) => grant
                .refused
                .push(format!("CPU affinity {:?}: {e}", cfg.cpu_affinity)),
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

/// A set of CPUs (a `cpu_set_t`), for pinning threads and children.
#[derive(Clone, Copy)]
pub struct CpuSet(libc::cpu_set_t);

impl CpuSet {
    /// The CPUs in `cpus` (those of 1024 and above are left out; the
    /// config refuses them).
    pub fn of(cpus: &[usize]) -> Self {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET stays in bounds.
        let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
        for &cpu in cpus.iter().filter(|&&c| c < 1024) {
            unsafe { libc::CPU_SET(cpu, &mut set) };
        }
        Self(set)
    }

    /// The CPUs the calling thread may run on now.
    pub fn of_calling_thread() -> std::io::Result<Self> {
        Self::of_thread(0)
    }

    /// The CPUs thread (or process) `tid` may run on now; 0: the caller.
    pub fn of_thread(tid: i32) -> std::io::Result<Self> {
        // SAFETY: a zeroed cpu_set_t is valid; the kernel fills it.
        let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
        if unsafe {
            libc::sched_getaffinity(tid, core::mem::size_of::<libc::cpu_set_t>(), &mut set)
        } == 0
        {
            Ok(Self(set))
        } else {
            Err(std::io::Error::last_os_error())
        }
    }

    /// The CPUs of the set, in order.
    pub fn cpus(&self) -> Vec<usize> {
        // SAFETY: CPU_ISSET reads within the set.
        (0..1024)
            .filter(|&c| unsafe { libc::CPU_ISSET(c, &self.0) })
            .collect()
    }

    /// Pins the calling thread (and what it forks from now on) to the set.
    /// A plain syscall: async-signal-safe, usable between fork and exec.
    pub fn pin_calling_thread(&self) -> std::io::Result<()> {
        // SAFETY: a valid cpu_set_t for the calling thread.
        if unsafe { libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &self.0) }
            == 0
        {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }
}

impl std::fmt::Debug for CpuSet {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "CpuSet{:?}", self.cpus())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cpu_set_holds_its_cpus() {
        assert_eq!(CpuSet::of(&[0, 3, 5000]).cpus(), vec![0, 3]);
        assert!(CpuSet::of(&[]).cpus().is_empty());
    }

    #[test]
    fn pinning_a_thread_is_seen_by_the_thread_and_not_by_others() {
        let before = CpuSet::of_calling_thread().unwrap().cpus();
        let first = before[0];
        let inside = std::thread::spawn(move || {
            CpuSet::of(&[first]).pin_calling_thread().unwrap();
            CpuSet::of_calling_thread().unwrap().cpus()
        })
        .join()
        .unwrap();
        assert_eq!(inside, vec![first]);
        assert_eq!(CpuSet::of_calling_thread().unwrap().cpus(), before);
    }
}
