//! The path's memory: locked, pre-faulted, and watched.
//!
//! - [`lock_all`]: `mlockall(MCL_CURRENT | MCL_FUTURE)`, tried only where it
//!   is granted (`CAP_IPC_LOCK`, or an unlimited or large `RLIMIT_MEMLOCK`:
//!   under a small limit `MCL_FUTURE` would make later mappings fail), and
//!   [`prefault_stack`], which touches the calling thread's stack so that a
//!   deep call in a cycle finds its pages there.
//! - [`CountingAlloc`]: a global allocator (the system's) that counts the
//!   allocations and frees of a thread while that thread's watch is armed
//!   ([`arm`]). The `snapcell` executable installs it; the SDK arms it on
//!   the 250 Hz thread once the start-up is over
//!   ([`crate::ProcessContext::processed`]) and reports the counts in every
//!   heartbeat ([`shared_types::MemoryWatch`]).
//! - [`thread_faults`]: a thread's minor and major page faults from
//!   `/proc/self/task/TID/stat`.
//!
//! Nothing here allocates or makes a system call once armed: the counters
//! are thread-local cells.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU32, Ordering};

/// How much of the calling thread's stack [`prefault_stack`] touches by
/// default (bytes).
pub const STACK_PREFAULT: usize = 256 * 1024;

/// The smallest `RLIMIT_MEMLOCK` under which [`lock_all`] locks without
/// `CAP_IPC_LOCK` (bytes; as `snapcell check --host` asks).
pub const MEMLOCK_ENOUGH: u64 = 512 * 1024 * 1024;

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    static FREES: Cell<u64> = const { Cell::new(0) };
    static BYTES: Cell<u64> = const { Cell::new(0) };
    static IN_IPC: Cell<u32> = const { Cell::new(0) };
    static IPC_ALLOCS: Cell<u64> = const { Cell::new(0) };
}

/// Runs `f`, a call into the IPC (iceoryx2), with its allocations counted
/// apart, as the IPC's own ([`AllocCounts::ipc_allocs`]): iceoryx2 0.10
/// allocates a reference count (48 bytes) for every sample it loans.
#[inline]
pub fn ipc<R>(f: impl FnOnce() -> R) -> R {
    let _ = IN_IPC.try_with(|d| d.set(d.get() + 1));
    let r = f();
    let _ = IN_IPC.try_with(|d| d.set(d.get() - 1));
    r
}

/// The system allocator, counting the calling thread's allocations and
/// frees while its watch is armed. Install it with
/// `#[global_allocator] static A: CountingAlloc = CountingAlloc;`.
#[derive(Debug, Default, Clone, Copy)]
pub struct CountingAlloc;

/// The environment variable that makes the first N allocations counted in
/// a process print their backtrace to stderr (a diagnostic: printing
/// allocates, with the watch paused).
pub const TRACE_ENV: &str = "SNAPCELL_ALLOC_TRACE";

/// Counted allocations left to print the backtrace of ([`TRACE_ENV`]).
static TRACE_LEFT: AtomicU32 = AtomicU32::new(0);

#[inline]
fn count_alloc(size: usize) {
    // `try_with`: a thread being torn down has no counters any more (these
    // cells have no destructor, so in practice it always succeeds).
    let _ = ARMED.try_with(|armed| {
        if armed.get() {
            if IN_IPC.with(Cell::get) > 0 {
                IPC_ALLOCS.with(|n| n.set(n.get() + 1));
                return;
            }
            ALLOCS.with(|n| n.set(n.get() + 1));
            BYTES.with(|n| n.set(n.get() + size as u64));
            if TRACE_LEFT.load(Ordering::Relaxed) > 0 {
                armed.set(false);
                TRACE_LEFT.fetch_sub(1, Ordering::Relaxed);
                let bt = std::backtrace::Backtrace::force_capture();
                eprintln!("allocation of {size} bytes on a watched thread:\n{bt}");
                armed.set(true);
            }
        }
    });
}

#[inline]
fn count_free() {
    let _ = ARMED.try_with(|armed| {
        if armed.get() && IN_IPC.with(Cell::get) == 0 {
            FREES.with(|n| n.set(n.get() + 1));
        }
    });
}

// SAFETY: every call is forwarded to the system allocator unchanged; the
// counting touches only thread-local cells (no allocation, no lock).
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_alloc(layout.size());
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_alloc(layout.size());
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        count_free();
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        // A reallocation may move the block: it counts as an allocation.
        count_alloc(new_size);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// What the calling thread's watch counted since it was armed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct AllocCounts {
    /// Allocations (and reallocations) outside the IPC's calls.
    pub allocs: u64,
    /// Frees.
    pub frees: u64,
    /// Bytes asked for.
    pub bytes: u64,
    /// Allocations inside the IPC's calls ([`ipc`]), the IPC's own.
    pub ipc_allocs: u64,
}

/// Arms the calling thread's watch from zero and checks that the global
/// allocator counts: one allocation and one free made with the watch
/// armed must be counted. Returns whether they were (`false`: the
/// executable does not use [`CountingAlloc`], and the counts stay zero
/// whatever the thread does). The watch stays armed, counting from zero.
pub fn arm() -> bool {
    let trace = std::env::var(TRACE_ENV)
        .ok()
        .and_then(|v| v.trim().parse::<u32>().ok())
        .unwrap_or(0);
    reset();
    ARMED.with(|a| a.set(true));
    let probe = std::hint::black_box(Box::new(0x5eed_u64));
    drop(probe);
    let c = counts();
    reset();
    TRACE_LEFT.store(trace, Ordering::Relaxed);
    c.allocs == 1 && c.frees == 1
}

/// Stops counting on the calling thread (the counts stay).
pub fn disarm() {
    ARMED.with(|a| a.set(false));
}

/// Whether the calling thread's watch is armed.
pub fn armed() -> bool {
    ARMED.with(Cell::get)
}

/// The calling thread's counts since it was armed.
pub fn counts() -> AllocCounts {
    AllocCounts {
        allocs: ALLOCS.with(Cell::get),
        frees: FREES.with(Cell::get),
        bytes: BYTES.with(Cell::get),
        ipc_allocs: IPC_ALLOCS.with(Cell::get),
    }
}

fn reset() {
    ALLOCS.with(|n| n.set(0));
    FREES.with(|n| n.set(0));
    BYTES.with(|n| n.set(0));
    IPC_ALLOCS.with(|n| n.set(0));
}

/// The calling thread's id (as in `/proc/self/task/TID`).
pub fn gettid() -> u32 {
    // SAFETY: plain syscall without arguments.
    unsafe { libc::gettid() as u32 }
}

/// Minor and major page faults of thread `tid` of process `pid` (fields 10
/// and 12 of `/proc/PID/task/TID/stat`); `None` if it is gone.
pub fn faults_of(pid: u32, tid: u32) -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/task/{tid}/stat")).ok()?;
    parse_faults(&stat)
}

/// The calling thread's minor and major page faults
/// (`/proc/self/task/TID/stat`).
pub fn thread_faults() -> Option<(u64, u64)> {
    let stat = std::fs::read_to_string(format!("/proc/self/task/{}/stat", gettid())).ok()?;
    parse_faults(&stat)
}

/// Minor and major faults from a `stat` line (after the parenthesised
/// command name, which may hold spaces: field 3 is the state).
pub fn parse_faults(stat: &str) -> Option<(u64, u64)> {
    let rest = stat.get(stat.rfind(')')? + 2..)?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    // Field n (1-based) is f[n - 3]: minflt 10, majflt 12.
    Some((f.get(7)?.parse().ok()?, f.get(9)?.parse().ok()?))
}

/// Touches `bytes` of the calling thread's stack below the caller's frame,
/// one write per page, so that those pages are mapped (and, under
/// `mlockall`, locked) before the cycles need them.
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 16 * 1024;
    #[inline(never)]
    fn touch(left: usize) {
        let mut buf = [0u8; CHUNK];
        for i in (0..CHUNK).step_by(4096) {
            // SAFETY: an in-bounds write to a local array.
            unsafe { core::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
        }
        std::hint::black_box(&buf);
        if left > CHUNK {
            touch(left - CHUNK);
        }
    }
    touch(bytes);
}

/// Why memory would not be locked here, or `None` if it may be:
/// `CAP_IPC_LOCK`, or `RLIMIT_MEMLOCK` unlimited or at least
/// [`MEMLOCK_ENOUGH`].
pub fn lock_refusal() -> Option<String> {
    if has_cap_ipc_lock() {
        return None;
    }
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: a valid rlimit to fill.
    if unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lim) } != 0 {
        return Some(format!(
            "RLIMIT_MEMLOCK unreadable: {}",
            std::io::Error::last_os_error()
        ));
    }
    if lim.rlim_cur == libc::RLIM_INFINITY || lim.rlim_cur >= MEMLOCK_ENOUGH {
        return None;
    }
    Some(format!(
        "not tried: RLIMIT_MEMLOCK is {} KiB and there is no CAP_IPC_LOCK (locking future \
         mappings under a small limit would make them fail); see docs/tuning.md",
        lim.rlim_cur / 1024
    ))
}

/// The capability's bit in `CapEff` (linux/capability.h).
const CAP_IPC_LOCK: u32 = 14;

fn has_cap_ipc_lock() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("CapEff:"))
                .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
        })
        .is_some_and(|caps| caps & (1 << CAP_IPC_LOCK) != 0)
}

/// Locks the process's memory, current and future, where granted
/// ([`lock_refusal`]); `Err` says why not.
pub fn lock_all() -> Result<(), String> {
    if let Some(why) = lock_refusal() {
        return Err(why);
    }
    // SAFETY: plain syscall with constant flags.
    if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // This test binary's allocator counts, as the `snapcell` executable's does.
    #[global_allocator]
    static A: CountingAlloc = CountingAlloc;

    #[test]
    fn an_allocation_with_the_watch_armed_is_counted_and_only_then() {
        std::thread::spawn(|| {
            assert!(!armed());
            let before = std::hint::black_box(Box::new(1u32));
            assert_eq!(counts(), AllocCounts::default(), "not armed: not counted");
            assert!(arm(), "the probe allocation is counted");
            assert_eq!(counts(), AllocCounts::default(), "armed from zero");
            let v: Vec<u64> = std::hint::black_box(Vec::with_capacity(4));
            assert_eq!(counts().allocs, 1);
            assert_eq!(counts().bytes, 32);
            drop(v);
            drop(before);
            assert_eq!(counts().frees, 2);
            let mut s = String::with_capacity(1);
            s.push_str("grows");
            assert_eq!(counts().allocs, 3, "the string and its reallocation");
            disarm();
            drop(s);
            let _ = Box::new(2u8);
            assert_eq!(counts().allocs, 3, "disarmed: not counted");
            assert_eq!(counts().frees, 2);
            assert!(arm());
            let inside = ipc(|| std::hint::black_box(Box::new(3u16)));
            drop(inside);
            let c = counts();
            assert_eq!((c.allocs, c.ipc_allocs, c.frees), (0, 1, 1), "{c:?}");
            disarm();
        })
        .join()
        .unwrap();
    }

    #[test]
    fn another_thread_s_allocations_are_not_counted() {
        let go = std::sync::Arc::new(std::sync::Barrier::new(2));
        let other = {
            let go = go.clone();
            std::thread::spawn(move || {
                go.wait();
                let _ = std::hint::black_box(vec![0u8; 100_000]);
                go.wait();
            })
        };
        assert!(arm());
        go.wait();
        go.wait();
        assert_eq!(counts(), AllocCounts::default(), "the other thread's");
        let _ = std::hint::black_box(vec![0u8; 100]);
        assert_eq!((counts().allocs, counts().bytes), (1, 100));
        disarm();
        other.join().unwrap();
    }

    #[test]
    fn faults_are_read_from_a_stat_line_with_spaces_in_the_name() {
        let line = "1234 (a b) c) S 1 1234 1234 0 -1 4194560 517 0 3 0 10 5 0 0 20 0 1 0 100 0 0";
        assert_eq!(parse_faults(line), Some((517, 3)));
        assert_eq!(parse_faults("garbage"), None);
        assert!(thread_faults().is_some(), "the own thread's stat is read");
    }

    #[test]
    fn a_prefaulted_stack_does_not_fault_when_used_again() {
        std::thread::spawn(|| {
            let (start, _) = thread_faults().unwrap();
            prefault_stack(STACK_PREFAULT);
            let (before, _) = thread_faults().unwrap();
            prefault_stack(STACK_PREFAULT);
            let (after, _) = thread_faults().unwrap();
            // Reading /proc faults a little itself (its buffers); the first
            // pass maps 64 fresh pages of stack, the second none.
            assert!(after - before < 16, "{start} -> {before} -> {after}");
            assert!(
                before - start > after - before,
                "{start} -> {before} -> {after}"
            );
        })
        .join()
        .unwrap();
    }
}
