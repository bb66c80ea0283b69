//! The limit rows of `snapcell bench`: what this machine's kernel can do
//! for the 250 Hz path at best, measured with the path's scheduling.
//!
//! - [`timer_wake`]: a bare timer loop, as robot-io's clock sleeps
//!   (`clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)` at the path's
//!   period): how late each wake-up is (what `cyclictest` measures).
//! - [`event_wake`]: a cross-process wake-up without iceoryx2's sample
//!   path: two processes play ping-pong over an `AF_UNIX` datagram socket
//!   pair, the kernel primitive under iceoryx2's event on Linux
//!   (`iceoryx2-cal`'s recommended IPC event is
//!   `UnixDatagramShmCountingBitSet`: a one-byte datagram wakes the
//!   listener, the event ids travel in a bit set in shared memory). The
//!   receiver blocks in `ppoll` on the socket, as the cell's cycle loop
//!   does, then reads the datagram, which carries the sender's stamp
//!   (16 bytes: sequence number and CLOCK_MONOTONIC stamp).
//!
//! [`event_wake`] spawns the pong side as `current_exe() bench-wake-pong
//! --fd N` (which must call [`pong_main`]), which inherits the calling
//! thread's scheduling (SCHED_FIFO, CPU affinity), as the raw hop's does.

use core::time::Duration;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use runtime::clock::{monotonic_ns, sleep_until_ns};
use runtime::stats::Histogram;
use serde::Serialize;

use supervisor::report::PercentilesUs;

/// The hidden subcommand that runs [`pong_main`].
pub const PONG_SUBCOMMAND: &str = "bench-wake-pong";
/// The sequence number that tells the pong side to exit.
pub const STOP_SEQ: u64 = u64::MAX;
/// The pong side exits after this long without a ping.
pub const PONG_SILENCE: Duration = Duration::from_secs(10);
/// What the limit's event wake-up goes over, for the report.
pub const EVENT_PRIMITIVE: &str =
    "AF_UNIX datagram socket pair (the primitive of iceoryx2's IPC event), receiver in ppoll";

/// The bare timer loop: `samples` wake-ups `period` apart on absolute
/// deadlines; records how late each one is.
pub fn timer_wake(period: Duration, samples: usize) -> Histogram {
    let period = period.as_nanos() as u64;
    let mut h = Histogram::new();
    let mut due = monotonic_ns() + period;
    for _ in 0..samples {
        sleep_until_ns(due);
        h.record(monotonic_ns().saturating_sub(due));
        due += period;
        let now = monotonic_ns();
        if due <= now {
            due = now + period; // behind a whole period: no burst
        }
    }
    h
}

/// How to run [`event_wake`].
#[derive(Debug, Clone, PartialEq)]
pub struct EventWakeOptions {
    /// Recorded round trips.
    pub samples: usize,
    /// Unrecorded round trips first.
    pub warmup: usize,
    /// Time between the starts of two round trips.
    pub pace: Duration,
    /// How long a round trip may take before the run fails.
    pub echo_timeout: Duration,
    /// The pong's executable; `None`: `std::env::current_exe()`.
    pub pong_exe: Option<PathBuf>,
    /// Arguments before [`pong_args`] (e.g. for a test binary).
    pub pong_args_prefix: Vec<String>,
}

impl Default for EventWakeOptions {
    fn default() -> Self {
        Self {
            samples: 2_500,
            warmup: 50,
            pace: Duration::from_millis(4),
            echo_timeout: Duration::from_secs(1),
            pong_exe: None,
            pong_args_prefix: Vec::new(),
        }
    }
}

/// What [`event_wake`] found (µs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EventWakeResult {
    /// Ping's send stamp → pong's receive time, one way.
    pub one_way: PercentilesUs,
    /// Ping's send → ping's receive of the echo.
    pub round_trip: PercentilesUs,
}

/// The arguments (after the executable) that run the pong side on `fd`.
pub fn pong_args(fd: RawFd) -> Vec<String> {
    vec![PONG_SUBCOMMAND.into(), "--fd".into(), fd.to_string()]
}

fn socket_pair() -> Result<(OwnedFd, OwnedFd), String> {
    let mut sv = [0; 2];
    // SAFETY: a valid two-int array for the kernel to fill.
    if unsafe {
        libc::socketpair(
            libc::AF_UNIX,
            libc::SOCK_DGRAM | libc::SOCK_CLOEXEC,
            0,
            sv.as_mut_ptr(),
        )
    } != 0
    {
        return Err(format!(
            "event wake: socketpair: {}",
            std::io::Error::last_os_error()
        ));
    }
    // SAFETY: two fresh descriptors owned by nobody else.
    Ok(unsafe { (OwnedFd::from_raw_fd(sv[0]), OwnedFd::from_raw_fd(sv[1])) })
}

fn send2(fd: RawFd, a: u64, b: u64) -> Result<(), String> {
    let mut buf = [0u8; 16];
    buf[..8].copy_from_slice(&a.to_ne_bytes());
    buf[8..].copy_from_slice(&b.to_ne_bytes());
    // SAFETY: a valid buffer of 16 bytes.
    let n = unsafe { libc::send(fd, buf.as_ptr().cast(), 16, libc::MSG_DONTWAIT) };
    if n == 16 {
        Ok(())
    } else {
        Err(format!(
            "event wake: send: {}",
            std::io::Error::last_os_error()
        ))
    }
}

/// Waits up to `timeout_ns` for a datagram (`ppoll`), then reads it:
/// `Ok(None)` on the timeout.
fn recv2(fd: RawFd, timeout_ns: u64) -> Result<Option<(u64, u64)>, String> {
    let mut pfd = libc::pollfd {
        fd,
        events: libc::POLLIN,
        revents: 0,
    };
    let ts = libc::timespec {
        tv_sec: (timeout_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (timeout_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: one valid pollfd, a valid timespec, no signal mask.
        let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            if e.kind() == std::io::ErrorKind::Interrupted {
                continue;
            }
            return Err(format!("event wake: ppoll: {e}"));
        }
        if r == 0 {
            return Ok(None);
        }
        let mut buf = [0u8; 16];
        // SAFETY: a valid buffer of 16 bytes.
        let n = unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), 16, libc::MSG_DONTWAIT) };
        if n == 16 {
            let a = u64::from_ne_bytes(buf[..8].try_into().expect("8 bytes"));
            let b = u64::from_ne_bytes(buf[8..].try_into().expect("8 bytes"));
            return Ok(Some((a, b)));
        }
        if n < 0 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::WouldBlock {
            continue;
        }
        return Err(format!(
            "event wake: recv gave {n} bytes: {}",
            std::io::Error::last_os_error()
        ));
    }
}

/// The pong side: answers every datagram on `fd` with its sequence number
/// and its receive time, until [`STOP_SEQ`] (`Ok`) or [`PONG_SILENCE`]
/// without one (`Err`).
pub fn pong_main(fd: RawFd) -> Result<(), String> {
    loop {
        let Some((seq, _)) = recv2(fd, PONG_SILENCE.as_nanos() as u64)? else {
            return Err(format!(
                "event wake pong: no ping for {} s",
                PONG_SILENCE.as_secs()
            ));
        };
        let rx = monotonic_ns();
        if seq == STOP_SEQ {
            return Ok(());
        }
        send2(fd, seq, rx)?;
    }
}

/// The ping side over `fd` against a pong side that is running.
fn run_ping(opts: &EventWakeOptions, fd: RawFd) -> Result<EventWakeResult, String> {
    if opts.samples == 0 {
        return Err("event wake: at least one sample is needed".into());
    }
    let mut one_way = Histogram::new();
    let mut round = Histogram::new();
    let pace = opts.pace.as_nanos() as u64;
    let timeout = opts.echo_timeout.as_nanos() as u64;
    let mut next = monotonic_ns();
    for i in 0..(opts.warmup + opts.samples) as u64 {
        next += pace;
        let now = monotonic_ns();
        if next > now {
            sleep_until_ns(next);
        } else {
            next = now;
        }
        let tx = monotonic_ns();
        send2(fd, i, tx)?;
        let Some((seq, pong_rx)) = recv2(fd, timeout)? else {
            return Err(format!(
                "event wake: no echo of round trip {i} within {} ms",
                opts.echo_timeout.as_millis()
            ));
        };
        let rx = monotonic_ns();
        if seq != i {
            return Err(format!("event wake: echo {seq} for ping {i}"));
        }
        if i >= opts.warmup as u64 {
            one_way.record(pong_rx.saturating_sub(tx));
            round.record(rx - tx);
        }
    }
    send2(fd, STOP_SEQ, 0)?;
    Ok(EventWakeResult {
        one_way: one_way.percentiles().into(),
        round_trip: round.percentiles().into(),
    })
}

/// Measures the cross-process event wake-up: spawns the pong process
/// (killed and reaped on every path), runs the ping side.
pub fn event_wake(opts: &EventWakeOptions) -> Result<EventWakeResult, String> {
    let (ping, pong) = socket_pair()?;
    let exe = match &opts.pong_exe {
        Some(p) => p.clone(),
        None => std::env::current_exe()
            .map_err(|e| format!("event wake: cannot find the running executable: {e}"))?,
    };
    let child_fd = pong.as_raw_fd();
    let mut cmd = Command::new(&exe);
    cmd.args(&opts.pong_args_prefix)
        .args(pong_args(child_fd))
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    // SAFETY: fcntl and prctl are async-signal-safe; nothing else runs
    // between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            // The pong's end survives the exec; the pong dies with this thread.
            libc::fcntl(child_fd, libc::F_SETFD, 0);
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            Ok(())
        });
    }
    let mut child = cmd
        .spawn()
        .map_err(|e| format!("event wake: cannot start '{}': {e}", exe.display()))?;
    drop(pong);
    let result = run_ping(opts, ping.as_raw_fd());
    // The stop datagram makes it exit; a pong that did not is killed.
    let deadline = monotonic_ns() + 2_000_000_000;
    loop {
        match child.try_wait() {
            Ok(Some(_)) => break,
            Ok(None) if monotonic_ns() < deadline && result.is_ok() => {
                std::thread::sleep(Duration::from_millis(5));
            }
            _ => {
                let _ = child.kill();
                let _ = child.wait();
                break;
            }
        }
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_timer_loop_records_every_wake_up() {
        let h = timer_wake(Duration::from_micros(500), 100);
        let p = PercentilesUs::from(h.percentiles());
        assert_eq!(p.count, 100);
        assert!(p.p50 <= p.p99 && p.p99 <= p.max, "{p:?}");
    }

    #[test]
    fn a_pong_thread_answers_every_ping() {
        let (ping, pong) = socket_pair().unwrap();
        let t = std::thread::spawn(move || pong_main(pong.as_raw_fd()));
        let opts = EventWakeOptions {
            samples: 200,
            warmup: 10,
            pace: Duration::from_micros(200),
            ..EventWakeOptions::default()
        };
        let r = run_ping(&opts, ping.as_raw_fd()).unwrap();
        t.join()
            .unwrap()
            .expect("the pong stops on the stop datagram");
        assert_eq!((r.one_way.count, r.round_trip.count), (200, 200));
        assert!(r.one_way.p50 <= r.round_trip.p50, "{r:?}");
        assert!(r.one_way.max <= r.round_trip.max, "{r:?}");
    }

    /// The pong side in a process of its own (the test binary runs this
    /// ignored test, which reads `--fd` after `--`).
    #[test]
    #[ignore = "the pong process of `a_pong_process_answers`"]
    fn pong_process_entry() {
        let args: Vec<String> = std::env::args().collect();
        let Some(i) = args.iter().position(|a| a == "--fd") else {
            return;
        };
        pong_main(args[i + 1].parse().unwrap()).expect("pong process");
    }

    #[test]
    fn a_pong_process_answers() {
        let opts = EventWakeOptions {
            samples: 100,
            warmup: 10,
            pace: Duration::from_micros(500),
            pong_exe: Some(std::env::current_exe().unwrap()),
            pong_args_prefix: [
                "--ignored",
                "--exact",
                "--quiet",
                "limit::tests::pong_process_entry",
                "--",
            ]
            .map(String::from)
            .to_vec(),
            ..EventWakeOptions::default()
        };
        let r = event_wake(&opts).expect("ping-pong with a process");
        assert_eq!(r.one_way.count, 100);
    }

    #[test]
    fn a_pong_that_is_not_there_is_an_error() {
        let opts = EventWakeOptions {
            samples: 1,
            pong_exe: Some("true".into()),
            echo_timeout: Duration::from_millis(200),
            ..EventWakeOptions::default()
        };
        let e = event_wake(&opts).expect_err("no pong");
        assert!(e.contains("no echo") || e.contains("send"), "{e}");
    }
}
