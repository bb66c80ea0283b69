//! The cell over ABB EGM (issue 11): robot-io's `egm` backend against the
//! simulated EGM controller (`snapcell egm-robot`) on loopback UDP. The
//! robot's messages are the clock; the 7-joint reach of reach7.toml runs
//! to its goal through the controller's servo model.

use std::time::Duration;

use shared_types::services::JOINT_STATE;
use shared_types::{JointState, RobotMode};
use snapcell_e2e::egm_robot::{REACH7_START_DEG, Robot, egm_config, free_udp_port};
use snapcell_e2e::*;

#[test]
fn the_seven_joint_reach_runs_to_its_goal_over_egm() {
    let goal: [f64; 7] = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];
    let port = free_udp_port();
    let inst = unique_instance("egm");
    let _robot = Robot::start(port, REACH7_START_DEG, &[]);
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &egm_config(port), Some("8s"));
    cell.wait_running(Duration::from_secs(20));
    assert!(
        cell.wait_exit(Duration::from_secs(60)).success(),
        "{}",
        cell.stderr()
    );
    let states = states.finish();
    let report = cell.report();
    println!(
        "{} cycles, {} misses; robot-io: {}",
        report.cycles,
        report.misses,
        report
            .processes
            .iter()
            .find(|p| p.name == "robot-io")
            .map(|p| p.detail.clone())
            .unwrap_or_default()
    );
    cell.assert_no_misses(&report);
    let last = states
        .iter()
        .rev()
        .find(|s| s.robot_mode() == Some(RobotMode::Running))
        .expect("a running state");
    for j in 0..7 {
        assert!(
            (last.q[j] - goal[j]).abs() < 2e-3,
            "joint {j} ended at {} (goal {})",
            last.q[j],
            goal[j]
        );
    }
    // It moved, measured through the controller: joint 0 travelled 0.4 rad.
    assert!(states.iter().any(|s| s.q[0].abs() < 0.01));
}
