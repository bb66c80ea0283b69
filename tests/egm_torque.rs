//! A cell over ABB EGM has no torque input (issue 11, item 4): the base
//! EGM schema carries no joint torques, robot-io publishes zeros, and the
//! classifier says "no torque input" instead of deciding on them. It
//! publishes no snap-fit decision, it is not a fault, and a model swap is
//! refused with the reason (notes §38).

use std::time::Duration;

use shared_types::services::{JOINT_STATE, SNAP_DETECTION};
use shared_types::{JointState, NO_TORQUE_INPUT, SnapDetection, SupervisedState};
use snapcell_e2e::egm_robot::{REACH7_START_DEG, Robot, egm_config, free_udp_port};
use snapcell_e2e::*;

#[test]
fn over_egm_the_classifier_says_no_torque_input_and_decides_nothing() {
    let port = free_udp_port();
    let inst = unique_instance("egmtau");
    let _robot = Robot::start(port, REACH7_START_DEG, &[]);
    let snaps = Recorder::<SnapDetection>::start(&inst, SNAP_DETECTION);
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &egm_config(port), Some("6s"));
    cell.wait_running(Duration::from_secs(20));

    // The classifier's heartbeat says it, and it takes the states (1 s).
    let p = cell.wait_process(
        "classifier",
        Duration::from_secs(5),
        "says no torque input after 250 states",
        |p| p.detail.as_str().starts_with(NO_TORQUE_INPUT) && p.processed >= 250,
    );
    println!("classifier: {}", p.detail.as_str());
    assert!(
        p.detail
            .as_str()
            .starts_with("no torque input (backend egm): no decisions; states="),
        "{:?}",
        p.detail
    );
    assert_eq!(p.supervised_state(), Some(SupervisedState::Running));
    assert_eq!((p.faults, p.restarts), (0, 0), "no torque is not a fault");

    // `snapcell status` shows it on the classifier's line.
    let (code, out, err) = snapcell(&["status", "--instance", &inst], None);
    assert_eq!(code, 0, "{out}{err}");
    let line = out
        .lines()
        .find(|l| l.contains("classifier"))
        .unwrap_or_else(|| panic!("no classifier line in:\n{out}"));
    assert!(
        line.contains("no torque input (backend egm)"),
        "snapcell status: {line}"
    );

    // A model swap is refused before any file is read (this one need not
    // exist): no model would decide anything; the classifier runs on.
    let pid = cell.pid_of("classifier");
    let (code, out, err) = snapcell(
        &["swap", "--instance", &inst, "/nonexistent/snapfit-v2.toml"],
        None,
    );
    assert_eq!(code, 2, "{out}{err}");
    assert!(
        err.contains(
            "the cell refused the swap: the classifier has no torque input: robot.backend = \"egm\" measures no joint torques"
        ),
        "{err}"
    );
    assert_eq!(cell.pid_of("classifier"), pid, "the same classifier runs");

    assert!(
        cell.wait_exit(Duration::from_secs(60)).success(),
        "{}",
        cell.stderr()
    );
    let snaps = snaps.finish();
    let states = states.finish();
    let report = cell.report();
    let c = report
        .processes
        .iter()
        .find(|p| p.name == "classifier")
        .expect("the classifier in the report");
    println!(
        "{} cycles, {} misses, {} states recorded, {} decisions; classifier processed {}, faults {}, restarts {}: {}",
        report.cycles,
        report.misses,
        states.len(),
        snaps.len(),
        c.processed,
        c.faults,
        c.restarts,
        c.detail
    );
    cell.assert_no_misses(&report);
    assert!(states.len() > 1000, "{} states over EGM", states.len());
    assert!(
        states.iter().all(|s| s.tau.iter().all(|&t| t == 0.0)),
        "EGM's base schema has no torques: robot-io publishes zeros"
    );
    // Not one decision was published, over the whole run.
    assert!(
        snaps.is_empty(),
        "{} decisions, first {:?}",
        snaps.len(),
        snaps.first()
    );
    // The classifier took every state and counted it as processed.
    assert!(
        c.processed * 10 >= states.len() as u64 * 9,
        "processed {} of {} states",
        c.processed,
        states.len()
    );
    assert_eq!((c.faults, c.restarts), (0, 0));
    assert!(c.detail.starts_with(NO_TORQUE_INPUT), "{}", c.detail);
    // Said once in the log, not per state (the swap's refusal is logged
    // apart, in other words).
    let log = cell.stderr();
    let said = log
        .matches("no torque input: robot.backend = \"egm\" measures no joint torques (JointState.tau is zero)")
        .count();
    assert_eq!(said, 1, "said {said} times:\n{log}");
}
