//! Log output that never blocks the process that logs.
//!
//! A process's log lines go to its stderr, which is whatever the launcher
//! was given: a terminal, a pipe into `less` or journald. When nobody reads
//! it, a write blocks; a process that logs from its 250 Hz loop would stop
//! with it. Here each formatted line is copied into a bounded in-memory
//! queue ([`QUEUE_BYTES`]) and a writer thread of its own, at normal
//! priority and off the path's scheduling, does the blocking write. When
//! the queue is full the line is dropped and counted ([`dropped`]); the
//! count rides on every heartbeat (`Heartbeat::log_dropped`) to the
//! launcher's status and report.
//!
//! The logging side takes a mutex only to append to a buffer whose capacity
//! was reserved up front (no allocation, no system call); the writer swaps
//! the whole buffer out under the same mutex and writes it without it. So a
//! line costs a copy and, at most, the wait for another thread's copy.

use std::io::Write;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Condvar, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// The queue's size (bytes): what it holds while the output does not take
/// any (about 500 lines of a process's log).
pub const QUEUE_BYTES: usize = 64 * 1024;

/// How long [`flush`] waits at exit, by default, for the queue to drain.
pub const EXIT_FLUSH: Duration = Duration::from_millis(300);

/// How often a line tries for the queue's lock before it is dropped.
pub const LOCK_SPINS: u32 = 1000;

static OUTPUT: OnceLock<&'static LogQueue> = OnceLock::new();
static DROPPED: AtomicU64 = AtomicU64::new(0);

/// A bounded queue of whole lines in front of a blocking output.
#[derive(Debug)]
pub struct LogQueue {
    state: Mutex<State>,
    /// Signalled when lines are queued (the writer waits on it) and when a
    /// batch has been written (a flush waits on it).
    changed: Condvar,
    capacity: usize,
    dropped: AtomicU64,
}

#[derive(Debug)]
struct State {
    /// Lines waiting to be written.
    queued: Vec<u8>,
    /// Bytes taken by the writer and not yet written.
    in_flight: usize,
}

impl LogQueue {
    /// An empty queue of `capacity` bytes (reserved now).
    pub fn new(capacity: usize) -> Self {
        Self {
            state: Mutex::new(State {
                queued: Vec::with_capacity(capacity),
                in_flight: 0,
            }),
            changed: Condvar::new(),
            capacity,
            dropped: AtomicU64::new(0),
        }
    }

    /// Queues `line` whole, or drops it (counted) when it does not fit.
    /// Never blocks on the output and never allocates. Returns whether it
    /// was queued.
    pub fn push(&self, line: &[u8]) -> bool {
        let Some(mut s) = self.try_lock() else {
            return self.drop_line();
        };
        if s.queued.len() + line.len() > self.capacity {
            drop(s);
            return self.drop_line();
        }
        let was_empty = s.queued.is_empty();
        s.queued.extend_from_slice(line);
        drop(s);
        if was_empty {
            // The writer waits only for an empty queue to fill.
            self.changed.notify_all();
        }
        true
    }

    fn drop_line(&self) -> bool {
        self.dropped.fetch_add(1, Ordering::Relaxed);
        DROPPED.fetch_add(1, Ordering::Relaxed);
        false
    }

    /// The lock, if it comes free within a short spin ([`LOCK_SPINS`]): it
    /// is held only for a copy or a swap, but its holder may be a thread
    /// of lower priority that was preempted, and a path thread must not
    /// wait for it.
    fn try_lock(&self) -> Option<std::sync::MutexGuard<'_, State>> {
        for _ in 0..LOCK_SPINS {
            match self.state.try_lock() {
                Ok(s) => return Some(s),
                Err(std::sync::TryLockError::Poisoned(p)) => return Some(p.into_inner()),
                Err(std::sync::TryLockError::WouldBlock) => std::hint::spin_loop(),
            }
        }
        None
    }

    /// Lines dropped so far because the queue was full.
    pub fn dropped(&self) -> u64 {
        self.dropped.load(Ordering::Relaxed)
    }

    /// Bytes queued or being written.
    pub fn pending(&self) -> usize {
        let s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        s.queued.len() + s.in_flight
    }

    /// Waits until what was queued has been written, for at most `timeout`;
    /// whether it was.
    pub fn flush(&self, timeout: Duration) -> bool {
        let end = Instant::now() + timeout;
        let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner());
        while s.queued.len() + s.in_flight > 0 {
            let now = Instant::now();
            if now >= end {
                return false;
            }
            s = self
                .changed
                .wait_timeout(s, end - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        true
    }

    /// The writer's loop: takes everything queued, writes it to `out`
    /// (blocking as long as `out` does), for ever. A write error drops what
    /// could not be written.
    pub fn drain_into(&self, mut out: impl Write) -> ! {
        let mut batch: Vec<u8> = Vec::with_capacity(self.capacity);
        loop {
            {
                let mut s = self.state.lock().unwrap_or_else(|p| p.into_inner());
                s.in_flight = 0;
                self.changed.notify_all();
                while s.queued.is_empty() {
                    s = self.changed.wait(s).unwrap_or_else(|p| p.into_inner());
                }
                // The producers' buffer keeps its reserved capacity: the two
                // buffers change places.
                std::mem::swap(&mut s.queued, &mut batch);
                s.in_flight = batch.len();
            }
            for piece in pieces(&batch) {
                let _ = out.write_all(piece);
            }
            let _ = out.flush();
            batch.clear();
        }
    }
}

/// A pipe write of at most this many bytes is atomic (POSIX `PIPE_BUF` on
/// Linux): the lines of processes sharing a pipe do not interleave.
pub const ATOMIC_WRITE: usize = 4096;

/// `batch` cut into writes of whole lines of at most [`ATOMIC_WRITE`]
/// bytes (a longer line alone is cut at that size).
fn pieces(batch: &[u8]) -> impl Iterator<Item = &[u8]> {
    let mut rest = batch;
    std::iter::from_fn(move || {
        if rest.is_empty() {
            return None;
        }
        let window = &rest[..rest.len().min(ATOMIC_WRITE)];
        let end = if window.len() < ATOMIC_WRITE {
            window.len()
        } else {
            window
                .iter()
                .rposition(|&b| b == b'\n')
                .map_or(window.len(), |i| i + 1)
        };
        let (piece, tail) = rest.split_at(end);
        rest = tail;
        Some(piece)
    })
}

/// A `tracing_subscriber` writer: each formatted event (one line) goes to
/// the queue. Formatting happens in the logging thread as before; only the
/// output is deferred.
#[derive(Debug, Clone, Copy)]
pub struct QueueWriter {
    queue: &'static LogQueue,
}

impl Write for QueueWriter {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        // A dropped line is still "written": the event must not fail.
        self.queue.push(buf);
        Ok(buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for QueueWriter {
    type Writer = QueueWriter;

    fn make_writer(&'a self) -> Self::Writer {
        *self
    }
}

/// Puts the queue in front of this process's stderr (once; later calls
/// return the same writer) and starts its writer thread. The thread writes
/// to a duplicate of descriptor 2 taken now.
pub fn install() -> QueueWriter {
    let queue = *OUTPUT.get_or_init(|| {
        let queue: &'static LogQueue = Box::leak(Box::new(LogQueue::new(QUEUE_BYTES)));
        // SAFETY: dup of a descriptor this process owns; the result is
        // owned by the writer thread alone.
        let fd = unsafe { libc::dup(std::io::stderr().as_raw_fd()) };
        if fd >= 0 {
            // SAFETY: `fd` was just returned by dup and is owned by nobody else.
            let out = std::fs::File::from(unsafe { OwnedFd::from_raw_fd(fd) });
            let started = std::thread::Builder::new()
                .name("log-writer".into())
                .spawn(move || {
                    leave_the_path();
                    queue.drain_into(out)
                });
            if started.is_err() {
                // No thread: nothing would ever drain; lines are dropped (counted).
                let mut s = queue.state.lock().unwrap_or_else(|p| p.into_inner());
                s.queued = Vec::new();
            }
        }
        queue
    });
    QueueWriter { queue }
}

/// The writer thread inherits the process's scheduling (SCHED_FIFO and the
/// path's CPU for robot-io, dmp and the controller); it gives both up, so a
/// slow output costs the path nothing. Any thread of a path process that
/// works off the path calls it first (robot-io's demo worker, too).
pub fn leave_the_path() {
    // SAFETY: plain calls on this thread with valid arguments; failure
    // leaves the inherited settings, which is harmless.
    unsafe {
        let param = libc::sched_param { sched_priority: 0 };
        libc::pthread_setschedparam(libc::pthread_self(), libc::SCHED_OTHER, &param);
        let n = libc::sysconf(libc::_SC_NPROCESSORS_ONLN).max(1) as usize;
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for cpu in 0..n.min(libc::CPU_SETSIZE as usize) {
            libc::CPU_SET(cpu, &mut set);
        }
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
        libc::setpriority(
            libc::PRIO_PROCESS,
            libc::syscall(libc::SYS_gettid) as libc::id_t,
            10,
        );
    }
}

/// Queues one line (a newline is added) for this process's stderr, or
/// writes it directly when no queue is installed (a tool run by hand).
pub fn write_line(line: &str) {
    match OUTPUT.get() {
        Some(q) => {
            let mut buf = [0u8; 1024];
            let n = line.len().min(buf.len() - 1);
            buf[..n].copy_from_slice(&line.as_bytes()[..n]);
            buf[n] = b'\n';
            q.push(&buf[..=n]);
        }
        None => eprintln!("{line}"),
    }
}

/// Log lines this process dropped because its output did not take them.
pub fn dropped() -> u64 {
    DROPPED.load(Ordering::Relaxed)
}

/// Waits up to `timeout` for the queued lines to be written (at exit);
/// whether they were. Without a queue there is nothing to wait for.
pub fn flush(timeout: Duration) -> bool {
    OUTPUT.get().is_none_or(|q| q.flush(timeout))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::AtomicBool;

    /// An output that blocks until released, then collects.
    #[derive(Clone)]
    struct Gate {
        open: Arc<AtomicBool>,
        got: Arc<Mutex<Vec<u8>>>,
    }

    impl Write for Gate {
        fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
            while !self.open.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(1));
            }
            self.got.lock().unwrap().extend_from_slice(buf);
            Ok(buf.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_blocked_output_drops_whole_lines_and_counts_them_then_drains() {
        let q: &'static LogQueue = Box::leak(Box::new(LogQueue::new(100)));
        let gate = Gate {
            open: Arc::new(AtomicBool::new(false)),
            got: Arc::new(Mutex::new(Vec::new())),
        };
        let out = gate.clone();
        std::thread::spawn(move || q.drain_into(out));
        // The first line is taken by the writer, which then blocks on the
        // output; the queue then holds 100 bytes: 10 lines of 10.
        assert!(q.push(b"line-0000\n"));
        while q.state.lock().unwrap().in_flight == 0 {
            std::thread::sleep(Duration::from_millis(1));
        }
        let t = Instant::now();
        let mut queued = 0;
        for i in 1..=50 {
            if q.push(format!("line-{i:04}\n").as_bytes()) {
                queued += 1;
            }
        }
        assert!(
            t.elapsed() < Duration::from_secs(1),
            "pushing never waits for the output"
        );
        assert_eq!(queued, 10);
        assert_eq!(q.dropped(), 40);
        // A line that does not fit whole is dropped whole.
        assert!(!q.push(b"x"));
        assert_eq!(q.dropped(), 41);
        assert!(!q.flush(Duration::from_millis(20)), "blocked: not flushed");
        gate.open.store(true, Ordering::SeqCst);
        assert!(q.flush(Duration::from_secs(5)));
        assert_eq!(q.pending(), 0);
        let got = String::from_utf8(gate.got.lock().unwrap().clone()).unwrap();
        let lines: Vec<&str> = got.lines().collect();
        assert_eq!(lines.len(), 11);
        assert_eq!(lines[0], "line-0000");
        assert_eq!(lines[10], "line-0010");
        // Room again: lines are taken.
        assert!(q.push(b"after\n"));
        assert!(q.flush(Duration::from_secs(5)));
        assert!(gate.got.lock().unwrap().ends_with(b"after\n"));
        assert_eq!(q.dropped(), 41);
    }

    #[test]
    fn batches_are_written_in_whole_lines_within_an_atomic_pipe_write() {
        let line = [b'a'; 99];
        let mut batch = Vec::new();
        for _ in 0..100 {
            batch.extend_from_slice(&line);
            batch.push(b'\n');
        }
        let ps: Vec<&[u8]> = pieces(&batch).collect();
        assert_eq!(ps.iter().map(|p| p.len()).sum::<usize>(), batch.len());
        for p in &ps {
            assert!(p.len() <= ATOMIC_WRITE && p.ends_with(b"\n") && p.len() % 100 == 0);
        }
        assert_eq!(ps.len(), 3, "40 + 40 + 20 lines");
        let long = vec![b'x'; 5000];
        let ps: Vec<usize> = pieces(&long).map(|p| p.len()).collect();
        assert_eq!(ps, [4096, 904]);
    }

    #[test]
    fn the_writer_goes_through_tracing() {
        use tracing_subscriber::fmt::MakeWriter;
        let q: &'static LogQueue = Box::leak(Box::new(LogQueue::new(QUEUE_BYTES)));
        let w = QueueWriter { queue: q };
        let mut a = w.make_writer();
        assert_eq!(a.write(b"hello\n").unwrap(), 6);
        assert_eq!(q.pending(), 6);
    }
}
