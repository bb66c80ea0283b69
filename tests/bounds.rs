//! Bounds (issue 10, item 10): a `ctl` argument out of range is refused
//! naming it, its value and the range; a co-worker pushing a joint towards
//! its position limit is stopped at the limit by the arm, within its
//! acceleration limit, and the cell carries on.

use std::time::Duration;

use shared_types::services::JOINT_STATE;
use shared_types::{JointState, RobotMode};
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);
/// The arm's acceleration limit in the shipped config (rad/s²).
const AMAX: f64 = 10.0;
const DT: f64 = 0.004;
/// Joint 3 starts at -1.8 rad; its lower limit is moved up to -2.2 rad.
const JOINT: usize = 3;
const START: f64 = -1.8;
const LIMIT: f64 = -2.2;

fn ctl(inst: &str, args: &[&str]) -> (i32, String, String) {
    let mut all = vec!["ctl", "--instance", inst];
    all.extend_from_slice(args);
    snapcell(&all, None)
}

#[test]
fn out_of_range_commands_are_refused_and_a_push_stops_at_the_position_limit() {
    let inst = unique_instance("bounds");
    let config = config_with(&[
        (
            "position_min = [-2.9, -2.9, -2.9, -2.9, -2.9, -2.9, -2.9]",
            "position_min = [-2.9, -2.9, -2.9, -2.2, -2.9, -2.9, -2.9]",
        ),
        (
            "[processes.classifier]\n",
            "[processes.classifier]\nenabled = false\n",
        ),
    ]);
    let (min, max) = {
        let c = runtime::config::CellConfig::parse(&config, "bounds.toml").expect("valid config");
        c.robot.position_limits()
    };
    assert_eq!(min[JOINT], LIMIT);
    // Subscribed before the cell starts: joining a running path costs it a connection set-up.
    let rec = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &config, Some("7s"));
    cell.wait_running(Duration::from_secs(20));

    // Out of range: refused (exit 2), naming the argument, value and range;
    // nothing reaches the arm.
    for (args, message) in [
        (
            &["perturb", "move", "1e30", "1", "3"][..],
            "velocity 1e30 rad/s is out of range [-2, 2] rad/s (robot.max_velocity of the pushed joints)",
        ),
        (
            &["perturb", "move", "-2.5", "1"][..],
            "velocity -2.5 rad/s is out of range [-2, 2] rad/s",
        ),
        (
            &["perturb", "stop", "700"][..],
            "duration 700 s is out of range (0, 600] s",
        ),
        (
            &["perturb", "move", "0.1", "0"][..],
            "duration 0 s is out of range (0, 600] s",
        ),
        (
            &["perturb", "stop", "1", "12"][..],
            "joint 12 is out of range 0..=6",
        ),
    ] {
        let (code, out, err) = ctl(&inst, args);
        assert_eq!(code, 2, "{args:?} was taken: {out}");
        assert!(err.contains(message), "{args:?}: {err}");
    }

    // A push at 1.5 rad/s towards the limit for 2 s would take joint 3 to
    // -4.8 rad; the arm brakes and stops it at -2.2.
    std::thread::sleep(Duration::from_millis(500));
    let (code, out, err) = ctl(&inst, &["perturb", "move", "-1.5", "2", "3"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("pushing the arm at -1.5 for 2 s"), "{out}");
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let states = rec.finish();
    let r = cell.report();
    assert!(r.ok, "{}", r.ended_by);
    cell.assert_no_misses(&r);

    // Every recorded state lies within every joint's limits (the shipped
    // config measures without noise).
    assert!(states.len() > 1000, "{} states", states.len());
    for s in &states {
        for j in 0..7 {
            assert!(
                (min[j]..=max[j]).contains(&s.q[j]),
                "seq {}: joint {j} at {} outside [{}, {}]",
                s.seq,
                s.q[j],
                min[j],
                max[j]
            );
        }
    }
    // Joint 3 reached the limit and rested there while pushed: from 0.4 rad
    // away at 1.5 rad/s that is ~0.3 s of the 2 s push.
    let at_limit = states
        .iter()
        .filter(|s| (s.q[JOINT] - LIMIT).abs() < 1e-9 && s.qd[JOINT] == 0.0)
        .count();
    assert!(
        (350..=450).contains(&at_limit),
        "{at_limit} states at rest at the limit"
    );
    // Moving towards it, the joint slowed within the acceleration limit
    // (the push itself sets the speed at its start).
    let mut braked = 0;
    for w in states.windows(2) {
        if w[1].seq == w[0].seq + 1 && w[0].qd[JOINT] < -0.01 && w[1].qd[JOINT] < 0.0 {
            let a = (w[1].qd[JOINT] - w[0].qd[JOINT]) / DT;
            assert!(
                a.abs() <= AMAX * (1.0 + 1e-9),
                "seq {}: joint {JOINT} changed speed at {a} rad/s²",
                w[1].seq
            );
            if a > 0.0 {
                braked += 1;
            }
        }
    }
    // 1.5 rad/s at 10 rad/s²: 0.15 s = ~37 cycles of braking.
    assert!((30..=45).contains(&braked), "{braked} cycles braking");

    // The cell stayed defined: no command refused, no safe stop but the
    // shutdown's, following commands throughout the run, and joint 3 back
    // at its start pose before the end.
    assert_eq!(r.rejected, 0, "{:?}", r.events);
    assert_eq!(r.safe_stops, 1, "{:?}", r.events);
    let running: Vec<&JointState> = states
        .iter()
        .filter(|s| s.robot_mode() == Some(RobotMode::Running))
        .collect();
    let last = running.last().expect("running states");
    assert!(
        (last.q[JOINT] - START).abs() < 0.02,
        "joint {JOINT} at {} at the end, started at {START}",
        last.q[JOINT]
    );
    let first = states
        .iter()
        .position(|s| s.robot_mode() == Some(RobotMode::Running))
        .unwrap();
    let stop = states.iter().position(|s| s.seq == last.seq).unwrap();
    assert!(
        states[first..=stop].iter().all(|s| matches!(
            s.robot_mode(),
            Some(RobotMode::Running | RobotMode::Holding)
        )),
        "the arm followed commands from start to shutdown"
    );
}
