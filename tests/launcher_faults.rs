//! A stopped and a dead launcher: robot-io brings the arm to rest on its
//! own (issue 10, item 4).

use std::time::{Duration, Instant};

use runtime::clock::monotonic_ns;
use shared_types::services::{CELL_STATUS, JOINT_STATE};
use shared_types::{CellStatus, JointState, RobotMode};
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);
/// The arm's acceleration limit in the shipped config (rad/s²).
const AMAX: f64 = 10.0;
const DT: f64 = 0.004;
const MS: u64 = 1_000_000;

fn mode(s: &JointState) -> RobotMode {
    s.robot_mode().expect("a valid robot mode")
}

fn moving(s: &JointState) -> bool {
    s.qd.iter().any(|v| v.abs() > 0.05)
}

fn at_rest(s: &JointState) -> bool {
    s.qd.iter().all(|v| v.abs() < 1e-6)
}

fn modes(states: &[JointState]) -> Vec<(u64, RobotMode)> {
    states.iter().map(|s| (s.seq, mode(s))).collect()
}

#[test]
fn a_stopped_launcher_safe_stops_the_arm_within_the_status_timeout_and_the_cell_recovers() {
    let inst = unique_instance("stop-launch");
    // The sine jog moves the arm; the launcher is stopped for 3 s. The
    // best-effort processes play no part here (and start slowly on a busy
    // host): the path runs alone.
    let timeout_ms = 300;
    let config = config_with(&[
        ("mode = \"hold\"", "mode = \"sine\""),
        ("status_timeout_ms = 500", "status_timeout_ms = 300"),
        (
            "[processes.classifier]\n",
            "[processes.classifier]\nenabled = false\n",
        ),
        (
            "[processes.logger]\n",
            "[processes.logger]\nenabled = false\n",
        ),
    ]);
    let rec = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let status_rec = Recorder::<CellStatus>::start(&inst, CELL_STATUS);
    let mut cell = Cell::start(&inst, &config, Some("9s"));
    cell.wait_running(Duration::from_secs(20));
    // 1.25 s into the 2 s sine the arm moves at 70 % of its top speed.
    std::thread::sleep(Duration::from_millis(1250));
    let stopped_at = monotonic_ns();
    signal(cell.launcher_pid(), libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(3));
    let continued_at = monotonic_ns();
    signal(cell.launcher_pid(), libc::SIGCONT);
    let status = cell.wait_exit(RUN);
    let states = rec.finish();
    let statuses = status_rec.finish();
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    assert!(r.ok, "{}", r.ended_by);
    // The launcher's last status before it stopped, and its first after.
    let last_status = statuses
        .iter()
        .rfind(|s| s.stamp_ns < continued_at)
        .expect("statuses before the stop")
        .stamp_ns;
    let next_status = statuses
        .iter()
        .find(|s| s.stamp_ns > last_status)
        .expect("statuses after SIGCONT")
        .stamp_ns;
    assert!(
        next_status - last_status > 2900 * MS,
        "no status for the 3 s the launcher was stopped: {} ms",
        (next_status - last_status) / MS
    );

    // Never over the acceleration limit, never a jump, over the whole run.
    assert_smooth(&states, 7, AMAX, DT);
    let before: Vec<&JointState> = states.iter().filter(|s| s.stamp_ns < stopped_at).collect();
    let last = before.last().expect("states before the stop");
    assert_eq!(mode(last), RobotMode::Running);
    assert!(moving(last), "the arm moved when the launcher stopped");

    // The safe stop began once the last status was the timeout old: not
    // before, and within a few cycles after (robot-io reads the status at
    // its next cycle, and a state shows the mode the cycle before decided).
    let during: Vec<JointState> = states
        .iter()
        .filter(|s| (last_status..continued_at).contains(&s.stamp_ns))
        .copied()
        .collect();
    let stop = during
        .iter()
        .position(|s| mode(s) == RobotMode::SafeStopping)
        .unwrap_or_else(|| {
            panic!(
                "no safe stop while the launcher was stopped: {:?}",
                modes(&during)
            )
        });
    let after_ms = (during[stop].stamp_ns - last_status) / MS;
    assert!(
        (timeout_ms..=timeout_ms + 50).contains(&after_ms),
        "the safe stop began {after_ms} ms after the last status (status timeout {timeout_ms} ms; SIGSTOP {} ms after it)",
        stopped_at.saturating_sub(last_status) / MS
    );
    assert!(
        during[..stop].iter().all(|s| mode(s) == RobotMode::Running),
        "followed the commands until the timeout: {:?}",
        modes(&during[..stop])
    );
    // At rest within what the limit allows (0.4·π rad/s at 10 rad/s²: 32
    // cycles), and at rest until the launcher came back.
    let rest = during[stop..]
        .iter()
        .position(|s| mode(s) == RobotMode::Stopped)
        .expect("the arm came to rest while the launcher was stopped");
    assert!(rest <= 40, "{rest} cycles to rest");
    for s in &during[stop + rest..] {
        assert_eq!(mode(s), RobotMode::Stopped, "seq {}", s.seq);
        assert!(at_rest(s), "seq {}: {:?}", s.seq, s.qd);
    }
    assert!(
        during.len() > 700,
        "robot-io kept its clock: {} states in 3 s",
        during.len()
    );

    // The launcher is back: the cell runs and the arm moves again.
    let back: Vec<&JointState> = states
        .iter()
        .filter(|s| s.stamp_ns > continued_at)
        .collect();
    let resumed = back
        .iter()
        .position(|s| mode(s) == RobotMode::Running)
        .expect("robot-io followed the commands again after SIGCONT");
    assert!(
        back[resumed..].iter().any(|s| moving(s)),
        "the arm moved again"
    );
    assert!(r.processes.iter().all(|p| p.restarts == 0));
    // The status was lost once, and robot-io said so.
    let log = cell.stderr();
    let said = |what: &str| log.lines().filter(|l| l.contains(what)).count();
    assert_eq!(
        said("no cell status from the launcher for"),
        1,
        "robot-io said once why it stopped:\n{log}"
    );
    assert_eq!(said("cell status from the launcher again after"), 1);
    // Safe stops: this one, the shutdown's, and any other only after a run
    // of missing commands longer than the hold (a host's stall of the path).
    let hold_cycles = 5;
    assert!(r.safe_stops >= 2);
    assert!(
        (r.safe_stops - 2) * (hold_cycles + 1) <= r.misses + r.rejected,
        "{} safe stops with {} misses: {:?}",
        r.safe_stops,
        r.misses,
        r.events
    );
}

#[test]
fn kill_9_of_the_launcher_mid_motion_brakes_the_arm_to_rest_then_nothing_remains() {
    let inst = unique_instance("kill-moving");
    let config = config_with(&[("mode = \"hold\"", "mode = \"sine\"")]);
    let rec = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &config, None);
    let s = cell.wait_running(Duration::from_secs(20));
    let pids: Vec<i32> = s.processes().iter().map(|p| p.pid as i32).collect();
    assert_eq!(pids.len(), 5);
    std::thread::sleep(Duration::from_millis(1250));
    let mut launcher = cell.forget_launcher().unwrap();
    let killed_at = monotonic_ns();
    signal(launcher.id() as i32, libc::SIGKILL);
    let _ = launcher.wait();
    let t = Instant::now();
    while pids.iter().any(|p| process_alive(*p)) {
        let alive: Vec<&i32> = pids.iter().filter(|p| process_alive(**p)).collect();
        assert!(
            t.elapsed() < Duration::from_secs(2),
            "processes {alive:?} outlived the launcher by 2 s"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let states = rec.finish();
    assert!(
        runtime::cleanup::remove_stale(&inst).alive.is_empty(),
        "no live node of the instance remains"
    );

    assert_smooth(&states, 7, AMAX, DT);
    let at_kill = states
        .iter()
        .rposition(|s| s.stamp_ns < killed_at)
        .expect("states before the kill");
    assert_eq!(mode(&states[at_kill]), RobotMode::Running);
    assert!(
        moving(&states[at_kill]),
        "the arm moved when the launcher died"
    );
    // After the kill robot-io braked (cell shutting down, the commands
    // gone with dmp and the controller) until the arm rested, then exited:
    // the last state it published is at rest.
    let after = &states[at_kill + 1..];
    let last = after
        .last()
        .expect("robot-io published states after the kill");
    assert_eq!(
        mode(last),
        RobotMode::Stopped,
        "{:?}",
        modes(&after[after.len().saturating_sub(5)..])
    );
    assert!(at_rest(last), "{:?}", last.qd);
    // It stopped within what the limit allows (0.4·π rad/s at 10 rad/s²:
    // 32 cycles) and took no longer than its exit bound (50 + 10).
    let first_stop = after
        .iter()
        .position(|s| mode(s) == RobotMode::SafeStopping)
        .expect("a safe stop after the kill");
    assert!(
        after[..first_stop]
            .iter()
            .all(|s| matches!(mode(s), RobotMode::Running | RobotMode::Holding)),
        "{:?}",
        modes(&after[..first_stop])
    );
    assert!(after.len() <= first_stop + 60, "{:?}", modes(after));
    assert!(
        cell.stderr()
            .contains("asked to stop while the arm moves: braking it to rest"),
        "robot-io braked on its parent-death signal:\n{}",
        cell.stderr()
    );
}
