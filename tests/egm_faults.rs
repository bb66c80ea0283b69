//! The EGM link's faults in a running cell (issue 11): the simulated
//! controller (`snapcell egm-robot --faults`) drops, reorders, duplicates,
//! delays and corrupts its datagrams, sends a copy from another host,
//! switches its motors off and falls silent, while the cell runs
//! reach7.toml's reach over loopback EGM. Each fault has its defined
//! outcome: counted, never applied out of order, the path stopped and
//! resumed, a silence past `robot.egm.timeout_ms` a safe stop.

use std::time::Duration;

use shared_types::services::JOINT_STATE;
use shared_types::{JointState, RobotMode};
use snapcell_e2e::egm_robot::{REACH7_START_DEG, Robot, egm_config, free_udp_port};
use snapcell_e2e::*;

/// The faults, by the controller's message numbers (so that they do not
/// depend on when the cell came up): message #0 is the controller's first.
const FAULTS: &str = "drop@#50..#55, reorder@#75..#79, dup@#90, corrupt@#100, \
                      foreign@#110, delay=10ms@#120, motors-off@#300..#450, drop@#600..#725";
const GOAL: [f64; 7] = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];
const TIMEOUT_MS: f64 = 100.0;
const PERIOD_MS: f64 = 4.0;

/// A number the simulated controller printed: "..., NAME N, ...".
fn robot_count(out: &str, name: &str) -> u64 {
    let at = out
        .find(&format!("{name} "))
        .unwrap_or_else(|| panic!("'{name}' not in the controller's report: {out}"));
    out[at + name.len() + 1..]
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no number after '{name}' in {out}"))
}

#[test]
fn each_link_fault_has_its_outcome_in_a_running_cell() {
    let port = free_udp_port();
    let inst = unique_instance("egmf");
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    // The cell first, then the robot, as on a cell PC: robot-io waits for
    // the controller (not following, no fault) until its first message.
    let mut cell = Cell::start(&inst, &egm_config(port), Some("14s"));
    cell.wait_running(Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(300));
    let robot = Robot::start(
        port,
        REACH7_START_DEG,
        &["--foreign-bind", "127.0.0.2:0", "--faults", FAULTS],
    );
    assert!(
        cell.wait_exit(Duration::from_secs(60)).success(),
        "{}",
        cell.stderr()
    );
    let (robot_out, robot_err) = robot.finish();
    let states = states.finish();
    let report = cell.report();
    let link = report
        .robot_link
        .clone()
        .expect("the EGM backend's link report");
    println!("{link:?}\ncontroller: {robot_out}{robot_err}");
    let log = cell.stderr();

    // What the controller did is what it was told.
    assert_eq!(robot_count(&robot_out, "dropped"), 5 + 125);
    assert_eq!(robot_count(&robot_out, "reordered"), 2);
    assert_eq!(robot_count(&robot_out, "delayed"), 1);
    assert_eq!(robot_count(&robot_out, "duplicated"), 1);
    assert_eq!(robot_count(&robot_out, "corrupted"), 1);
    assert_eq!(robot_count(&robot_out, "foreign"), 1);

    // Counted by the cell: the 5 dropped and the corrupted one never came
    // intact (lost); the two swapped pairs' late halves and the delayed
    // one came after newer ones (reordered, not applied); the copy, the
    // corrupted datagram and the other host's one. The 125 dropped in a
    // row are a silence (the sequence restarts after it), not losses.
    assert_eq!(link.lost, 6, "{link:?}");
    assert_eq!(link.reordered, 3, "{link:?}");
    assert_eq!(link.duplicated, 1, "{link:?}");
    assert_eq!(link.malformed, 1, "{link:?}");
    assert_eq!(link.foreign, 1, "{link:?}");
    assert_eq!(link.silences, 1, "{link:?}");
    // Every applied message answered once, none twice (but those a newer
    // one superseded in the same read, after a stall of the host).
    let applied = link.received - link.reordered - link.duplicated - link.malformed - link.foreign;
    assert_eq!(
        link.answers + link.answer_errors + link.superseded,
        applied,
        "{link:?}"
    );

    // Never applied out of order: the robot's clock in the published
    // states only goes forward, and so do their numbers.
    for w in states.windows(2) {
        assert!(w[1].seq > w[0].seq, "state {} after {}", w[1].seq, w[0].seq);
        assert!(
            w[1].sim_time > w[0].sim_time,
            "robot time {} after {} (state {})",
            w[1].sim_time,
            w[0].sim_time,
            w[1].seq
        );
    }

    // Motors off: the path stops (the states say the arm is stopped, and
    // it does not move), then runs again.
    let gaps: Vec<(usize, f64)> = states
        .windows(2)
        .enumerate()
        .map(|(i, w)| (i + 1, w[1].sim_time - w[0].sim_time))
        .filter(|(_, dt)| *dt > 0.2)
        .collect();
    assert_eq!(gaps.len(), 1, "one silence in the states: {gaps:?}");
    let (after_silence, silence_s) = gaps[0];
    assert!((silence_s - 0.504).abs() < 0.01, "silence {silence_s} s");
    let before = &states[..after_silence];
    // (The cell stands stopped until the robot's first messages: the
    // motors-off stop is the stopped stretch after the path first ran.)
    let first_run = before
        .iter()
        .position(|s| s.robot_mode() == Some(RobotMode::Running))
        .expect("the path ran before the silence");
    let stopped: Vec<&JointState> = before[first_run..]
        .iter()
        .skip_while(|s| s.robot_mode() != Some(RobotMode::Stopped))
        .take_while(|s| s.robot_mode() == Some(RobotMode::Stopped))
        .collect();
    assert!(
        (140..=150).contains(&stopped.len()),
        "motors off for 150 messages: {} states stopped",
        stopped.len()
    );
    for s in &stopped[1..] {
        for j in 0..7 {
            assert!(
                (s.q[j] - stopped[0].q[j]).abs() < 1e-9,
                "joint {j} moved with the motors off"
            );
        }
    }
    let last_stopped = stopped.last().unwrap().seq;
    assert!(
        before
            .iter()
            .any(|s| s.seq > last_stopped && s.robot_mode() == Some(RobotMode::Running)),
        "the path ran again after the motors came on"
    );
    assert!(log.contains("ready -> motors-off"), "{log}");
    assert!(
        log.contains("motors-off -> ready: the path runs again"),
        "{log}"
    );

    // The silence: declared a fault within the configured time (plus the
    // cycle it is noticed in and its grace), a safe stop; the first states
    // after it are not running, then the backend recovers and the reach
    // goes on.
    let late = report.canary.as_ref().map_or(0.0, |c| c.max_late_ms);
    let bound = TIMEOUT_MS + PERIOD_MS + PERIOD_MS / 2.0 + late;
    assert!(
        link.silence_detected_after_max_ms >= TIMEOUT_MS
            && link.silence_detected_after_max_ms <= bound,
        "silence declared after {} ms (timeout {TIMEOUT_MS} ms, bound {bound} ms with the host's {late} ms)",
        link.silence_detected_after_max_ms
    );
    assert!(
        log.contains("ready -> fault: the path stops (safe stop)"),
        "{log}"
    );
    assert!(log.contains("recovered from its error"), "{log}");
    assert_ne!(
        states[after_silence].robot_mode(),
        Some(RobotMode::Running),
        "the first state after the silence is a safe stop's"
    );
    assert!(report.safe_stops >= 2, "motors off and the silence");

    // Through it all the cell went on: the reach ends at its goal, and the
    // path missed no deadline the host did not cause.
    cell.assert_no_misses(&report);
    let last = states.last().expect("states");
    for j in 0..7 {
        assert!(
            (last.q[j] - GOAL[j]).abs() < 2e-3,
            "joint {j} ended at {} (goal {})",
            last.q[j],
            GOAL[j]
        );
    }
    assert!(link.answer_latency_us.count > 2000);
}
