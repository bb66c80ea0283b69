//! Output that nobody reads (issue 10, item 6): `snapcell up` with its
//! stdout and stderr in a pipe that is never read, and robot-io logging a
//! line every cycle. Every process's log goes through a bounded queue and a
//! writer thread (`runtime::log_output`), so the full pipe blocks only
//! those threads: the cell keeps its cycles, and the lines that found no
//! room are dropped and counted, per process, in the status and the report.

use std::io::Read;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use runtime::clock::monotonic_ns;
use shared_types::services::JOINT_STATE;
use shared_types::{CellMode, JointState, RobotMode, SupervisedState};
use snapcell_e2e::*;
use supervisor::report::RunReport;

/// How long the cell runs with the pipe unread.
const BLOCKED: Duration = Duration::from_secs(10);

/// The launcher, killed and cleaned up after if the test fails.
struct Launcher {
    child: Child,
    instance: String,
}

impl Drop for Launcher {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
        runtime::cleanup::remove_stale(&self.instance);
    }
}

/// Bytes waiting in the pipe.
fn unread(fd: &OwnedFd) -> usize {
    let mut n: libc::c_int = 0;
    // SAFETY: FIONREAD on a pipe descriptor we own writes one int.
    unsafe { libc::ioctl(fd.as_raw_fd(), libc::FIONREAD, &mut n) };
    n.max(0) as usize
}

#[test]
fn a_pipe_nobody_reads_costs_no_cycles_and_the_dropped_lines_are_reported() {
    let inst = unique_instance("blocked");
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("cell.toml");
    std::fs::write(&cfg, DEFAULT_CONFIG).unwrap();
    let report = dir.path().join("report.json");

    let mut fds = [0; 2];
    // SAFETY: pipe writes two descriptors into the array.
    assert_eq!(unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC) }, 0);
    // SAFETY: both were just created and are owned here alone.
    let (read_end, write_end) =
        unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) };
    // Subscribed before the cell starts: joining a running path costs it a connection set-up.
    let rec = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let child = Command::new(bin("snapcell"))
        .arg("up")
        .arg(&cfg)
        .args(["--headless", "--instance", &inst, "--report"])
        .arg(&report)
        .env("SNAPCELL_BIN_DIR", bin_dir())
        .env("SNAPCELL_LOG", "info,robot_io=trace")
        .stdin(Stdio::null())
        .stdout(Stdio::from(write_end.try_clone().unwrap()))
        .stderr(Stdio::from(write_end))
        .spawn()
        .expect("spawn snapcell up");
    // The test keeps only the read end, and does not read it yet.
    let mut launcher = Launcher {
        child,
        instance: inst.clone(),
    };

    let status = || {
        console::Console::connect(&inst)
            .ok()?
            .call("status")
            .ok()
            .map(|r| r.cell)
    };
    let t = Instant::now();
    loop {
        if let Some(s) = status()
            && s.cell_mode() == Some(CellMode::Running)
            && s.processes()
                .iter()
                .all(|p| p.supervised_state() == Some(SupervisedState::Running))
        {
            break;
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "the cell did not start"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let blocked_from = monotonic_ns();
    std::thread::sleep(BLOCKED);
    let blocked_until = monotonic_ns();

    // The pipe is full (64 KiB on Linux) and the cell still answers.
    let waiting = unread(&read_end);
    assert!(
        waiting >= 60_000,
        "the pipe holds {waiting} bytes: not full"
    );
    let s = status().expect("the launcher answers while its output is blocked");
    assert_eq!(s.cell_mode(), Some(CellMode::Running));
    let robot = s
        .processes()
        .iter()
        .find(|p| p.name.as_str() == "robot-io")
        .copied()
        .expect("robot-io");
    assert!(robot.log_dropped > 0, "robot-io reports its dropped lines");
    let (code, json, err) = snapcell(&["status", "--json", "--instance", &inst], None);
    assert_eq!(code, 0, "{err}");
    let view: serde_json::Value = serde_json::from_str(&json).unwrap();
    let dropped = view["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "robot-io")
        .and_then(|p| p["log_dropped"].as_u64())
        .expect("status --json has robot-io's log_dropped");
    assert!(dropped >= robot.log_dropped, "{json}");
    assert!(view["launcher_log_dropped"].is_u64(), "{json}");

    // Drain the pipe (to its end: every writer gone), then stop the cell.
    let mut reader = std::fs::File::from(read_end);
    let drain = std::thread::spawn(move || {
        let mut all = Vec::new();
        let _ = reader.read_to_end(&mut all);
        all
    });
    let (code, _, err) = snapcell(&["ctl", "--instance", &inst, "stop"], None);
    assert_eq!(code, 0, "{err}");
    let t = Instant::now();
    let exit = loop {
        if let Some(e) = launcher.child.try_wait().unwrap() {
            break e;
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "the launcher did not exit"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(exit.success(), "{exit}");
    let out = String::from_utf8_lossy(&drain.join().unwrap()).into_owned();
    let states = rec.finish();

    // >= 99 % of the cycles of the blocked window happened (a state each,
    // 4 ms apart), and in >= 99 % of them the arm followed the path's
    // commands: dmp and the controller did not stall either.
    let window: Vec<&JointState> = states
        .iter()
        .filter(|s| (blocked_from..blocked_until).contains(&s.stamp_ns))
        .collect();
    let expected = (blocked_until - blocked_from) as f64 / 4e6;
    let following = window
        .iter()
        .filter(|s| s.robot_mode() == Some(RobotMode::Running))
        .count();
    println!(
        "{} states of {expected:.0} expected while the output was blocked, {following} following commands",
        window.len()
    );
    assert!(
        window.len() as f64 >= 0.99 * expected,
        "{} states of {expected:.0} expected",
        window.len()
    );
    assert!(
        following as f64 >= 0.99 * expected,
        "{following} states following commands of {expected:.0}"
    );

    let r: RunReport = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert!(r.ok, "{}", r.ended_by);
    println!(
        "report: {} running cycles in {:.2} s, {} misses, {} overruns (max {:.2} ms); robot-io dropped {} lines, the launcher {}",
        r.running_cycles,
        r.duration_s,
        r.misses,
        r.overruns.count,
        r.overruns.max_ms,
        r.processes
            .iter()
            .find(|p| p.name == "robot-io")
            .map_or(0, |p| p.log_dropped),
        r.launcher_log_dropped
    );
    assert!(
        r.duration_s >= BLOCKED.as_secs_f64(),
        "ran {} s",
        r.duration_s
    );
    assert!(
        r.running_cycles as f64 >= 0.99 * r.duration_s * f64::from(r.rate_hz) - 250.0,
        "{} running cycles in {} s (the ordered shutdown's second not counted)",
        r.running_cycles,
        r.duration_s
    );
    assert!(
        r.misses as f64 <= 0.01 * r.running_cycles as f64,
        "{} misses in {} running cycles",
        r.misses,
        r.running_cycles
    );
    // The drops are in the report, per process.
    let robot = r
        .processes
        .iter()
        .find(|p| p.name == "robot-io")
        .expect("robot-io in the report");
    assert!(robot.log_dropped > 0, "{:?}", r.processes);
    assert!(robot.log_dropped >= dropped, "the count only grows");
    // What was queued when the pipe was drained came out as whole lines:
    // robot-io's per-cycle lines, and the launcher's summary at the end.
    assert!(
        out.contains("state sent, mode running"),
        "no per-cycle line in the output"
    );
    assert!(
        out.lines()
            .any(|l| l.starts_with(&format!("cell '{inst}' stopped"))),
        "the launcher's summary: {:?}",
        out.lines().rev().take(3).collect::<Vec<_>>()
    );
}
