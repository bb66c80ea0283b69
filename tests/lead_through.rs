//! Lead-through in a running cell (issue 8, item 1): `ctl demo start`
//! releases the arm to a scripted hand, `ctl demo mark` marks the
//! separation point, `ctl demo stop` ends the recording, and the stored
//! demonstration holds the measured joint positions of every cycle. The
//! path never misses a cycle, and dmp and the controller stay up.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use shared_types::services::JOINT_STATE;
use shared_types::{DemoState, DemoStatus, JointState, RobotMode};
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);
/// The default cell's start pose.
const Q0: [f64; 7] = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7];

fn ctl(inst: &str, words: &[&str]) -> (i32, String, String) {
    let mut all = vec!["ctl", "--instance", inst];
    all.extend_from_slice(words);
    snapcell(&all, None)
}

/// A hand of `rows` rows from the start pose: joints 0 and 3 move by
/// `amp` rad with a minimum-jerk profile over the first 80 %, then hold;
/// with a `mark` column at `mark` if given.
fn hand_file(
    dir: &Path,
    name: &str,
    rows: usize,
    amp: f64,
    mark: Option<usize>,
) -> (PathBuf, Vec<f64>) {
    let mut text = String::from("q0,q1,q2,q3,q4,q5,q6");
    if mark.is_some() {
        text.push_str(",mark");
    }
    text.push('\n');
    let mut values = Vec::new();
    let moving = rows * 4 / 5;
    for k in 0..rows {
        let t = (k as f64 / moving as f64).min(1.0);
        let s = t * t * t * (10.0 - 15.0 * t + 6.0 * t * t);
        let mut q = Q0;
        q[0] += amp * s;
        q[3] -= 0.5 * amp * s;
        let cells: Vec<String> = q.iter().map(|v| format!("{v:?}")).collect();
        text.push_str(&cells.join(","));
        if let Some(m) = mark {
            text.push_str(if k == m { ",1" } else { ",0" });
        }
        text.push('\n');
        values.extend_from_slice(&q);
    }
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    (path, values)
}

fn demo(cell: &Cell) -> DemoStatus {
    cell.status().expect("status").demo
}

fn wait_demo(cell: &Cell, what: &str, until: impl Fn(&DemoStatus) -> bool) -> DemoStatus {
    let t = Instant::now();
    loop {
        let d = demo(cell);
        if until(&d) {
            return d;
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "the demonstration never {what}: {d:?}\n{}",
            cell.stderr()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The states recorded as the demonstration's rows: row k is state
/// `first_seq + k`, every one of them recorded, in lead-through.
fn rows_of<'a>(states: &'a [JointState], d: &DemoStatus) -> Vec<&'a JointState> {
    let first = states
        .iter()
        .position(|s| s.seq == d.first_seq)
        .unwrap_or_else(|| panic!("state {} (row 0) was not recorded", d.first_seq));
    let rows = &states[first..first + d.rows as usize];
    for (k, s) in rows.iter().enumerate() {
        assert_eq!(s.seq, d.first_seq + k as u64, "the recorder lost a state");
        assert_eq!(s.robot_mode(), Some(RobotMode::LeadThrough), "row {k}");
    }
    rows.iter().collect()
}

fn stored(library: &Path, name: &str) -> motion::library::Demonstration {
    motion::library::Library::open(library)
        .unwrap()
        .demonstration(name)
        .unwrap_or_else(|e| panic!("'{name}' is not in the library: {e}"))
}

fn finish(mut cell: Cell) {
    let (code, _, err) = ctl(&cell.instance, &["stop"]);
    assert_eq!(code, 0, "{err}");
    let status = cell.wait_exit(RUN);
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    cell.assert_no_misses(&r);
    for p in &r.processes {
        assert_eq!(p.restarts, 0, "{} restarted:\n{}", p.name, cell.stderr());
    }
}

#[test]
fn a_demonstration_by_hand_is_every_cycle_measured_with_the_mark_where_it_was_pressed() {
    let lib = tempfile::tempdir().unwrap();
    let files = tempfile::tempdir().unwrap();
    // 6 s of hand; the test ends it after about 2 s with `demo stop`.
    let (hand, hand_rows) = hand_file(files.path(), "hand.csv", 1500, 0.3, None);
    let inst = unique_instance("lead");
    let cell = Cell::start_with_env(
        &inst,
        DEFAULT_CONFIG,
        None,
        &[("SNAPCELL_LIBRARY", lib.path().to_str().unwrap())],
    );
    cell.wait_running(Duration::from_secs(20));
    let rec = Recorder::start(&inst, JOINT_STATE);
    std::thread::sleep(Duration::from_millis(300));

    let (code, out, err) = ctl(
        &inst,
        &["demo", "start", "d1", "--hand", hand.to_str().unwrap()],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("demonstration 'd1' started"), "{out}");
    let d = wait_demo(&cell, "recorded", |d| d.rows > 200);
    assert_eq!(d.name.as_str(), "d1");
    assert_eq!(d.demo_state(), Some(DemoState::Recording));
    // The mark: the row of the cycle in which robot-io took it, between
    // the rows seen just before and just after it was sent.
    let before = demo(&cell).rows;
    let (code, out, err) = ctl(&inst, &["demo", "mark"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("mark sent to demonstration 'd1'"), "{out}");
    let after = wait_demo(&cell, "took the mark", |d| d.mark_row >= 0);
    let mark = after.mark_row as u64;
    assert!(
        (before..=after.rows).contains(&mark),
        "mark at row {mark}, rows {before} before the command, {} after",
        after.rows
    );
    std::thread::sleep(Duration::from_millis(800));
    let (code, out, err) = ctl(&inst, &["demo", "stop"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("demonstration 'd1' ends"), "{out}");
    let d = wait_demo(&cell, "was stored", |d| {
        d.demo_state() == Some(DemoState::Stored)
    });
    assert_eq!(d.mark_row as u64, mark, "one mark");
    assert_eq!(
        d.limited_cycles, 0,
        "a smooth hand is never held at the limits"
    );
    assert!(d.result.as_str().contains("d1"), "stored in {d:?}");
    std::thread::sleep(Duration::from_millis(500));
    let states = rec.finish();

    // The stored demonstration is the measured position of every cycle.
    let s = stored(lib.path(), "d1");
    assert_eq!(s.dims, 7);
    assert_eq!(s.mark_row, Some(mark as usize));
    assert_eq!(s.n_rows() as u64, d.rows);
    assert!((400..1500).contains(&s.n_rows()), "{} rows", s.n_rows());
    let rows = rows_of(&states, &d);
    for (k, st) in rows.iter().enumerate() {
        assert_eq!(&s.rows[k * 7..(k + 1) * 7], &st.q[..], "row {k}");
        // The arm followed the hand (ideal measurement: exactly).
        for j in 0..7 {
            let e = (st.q[j] - hand_rows[k * 7 + j]).abs();
            assert!(e < 1e-9, "row {k}, joint {j}: {e} rad from the hand");
        }
    }
    // The states before it: the arm released, still, before the hand came.
    let first = states.iter().position(|x| x.seq == d.first_seq).unwrap();
    assert!(
        states[..first]
            .iter()
            .any(|x| x.robot_mode() == Some(RobotMode::Running))
    );
    // After it: the controller has the arm again, held where the hand left it.
    let last = rows.last().unwrap().q;
    let back: Vec<&JointState> = states
        .iter()
        .filter(|x| x.seq > d.first_seq + d.rows)
        .collect();
    assert!(back.len() > 50, "{} states after the recording", back.len());
    for x in &back {
        assert_eq!(x.robot_mode(), Some(RobotMode::Running), "seq {}", x.seq);
    }
    let end = back.last().unwrap();
    for j in 0..7 {
        assert!(
            (end.q[j] - last[j]).abs() < 2e-3,
            "joint {j}: {} vs {}",
            end.q[j],
            last[j]
        );
    }
    assert_smooth(&states, 7, 10.0, 0.004);
    // A mark or stop now (none under way) is refused, naming the last one.
    let (code, _, err) = ctl(&inst, &["demo", "stop"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("no demonstration is under way (the last one, 'd1', stored"),
        "{err}"
    );
    finish(cell);
}

#[test]
fn a_scripted_hand_marks_and_ends_by_itself_and_bad_demos_are_refused_with_the_cell_unaffected() {
    let lib = tempfile::tempdir().unwrap();
    let files = tempfile::tempdir().unwrap();
    let (hand, hand_rows) = hand_file(files.path(), "hand.csv", 500, 0.2, Some(300));
    let inst = unique_instance("leadbad");
    let cell = Cell::start_with_env(
        &inst,
        DEFAULT_CONFIG,
        None,
        &[("SNAPCELL_LIBRARY", lib.path().to_str().unwrap())],
    );
    cell.wait_running(Duration::from_secs(20));
    let h = hand.to_str().unwrap();

    // Nothing under way: mark and stop are refused.
    for c in ["mark", "stop"] {
        let (code, _, err) = ctl(&inst, &["demo", c]);
        assert_eq!(code, 2, "demo {c}");
        assert!(
            err.contains("no demonstration is under way; start one"),
            "{err}"
        );
    }
    // Bad hand files: named by row and column (the rows count from 0,
    // the header excluded); the cell is unaffected.
    let bad = |name: &str, text: &str, why: &str| {
        let p = files.path().join(name);
        std::fs::write(&p, text).unwrap();
        let (code, _, err) = ctl(
            &inst,
            &["demo", "start", "x", "--hand", p.to_str().unwrap()],
        );
        assert_eq!(code, 2, "{name}");
        assert!(err.contains(why), "{name}: {err}");
        assert_eq!(demo(&cell).demo_state(), Some(DemoState::None), "{name}");
    };
    let header = "q0,q1,q2,q3,q4,q5,q6\n";
    let row = "0,-0.5,0,-1.8,0,1.3,0.7\n";
    bad(
        "nan.csv",
        &format!("{header}{row}{row}0,-0.5,0,-1.8,nan,1.3,0.7\n"),
        "row 2 (line 4), column 4 ('q4')",
    );
    bad(
        "limit.csv",
        &format!("{header}{row}0,-0.5,0,-1.8,0,3.5,0.7\n"),
        "row 1, column 5 ('q5'): 3.5 rad is outside the joint's position limits [-2.9, 2.9]",
    );
    bad(
        "cols.csv",
        "q0,q1\n0,0\n",
        "2 joint columns (q0,q1), the arm has 7 joints",
    );
    bad("empty.csv", header, "no data rows after the header");
    let (code, _, err) = ctl(
        &inst,
        &["demo", "start", "x", "--hand", "/nonexistent/h.csv"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("hand file /nonexistent/h.csv"), "{err}");
    let (code, _, err) = ctl(
        &inst,
        &["demo", "start", "x", "--hand", h, "--mark-at", "500"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("--mark-at 500 is out of range"), "{err}");
    let (code, _, err) = ctl(&inst, &["demo", "start", "a/b", "--hand", h]);
    assert_eq!(code, 2);
    assert!(err.contains("not allowed"), "{err}");

    // The scripted hand presses the mark at row 300 and ends at its last row.
    let rec = Recorder::start(&inst, JOINT_STATE);
    std::thread::sleep(Duration::from_millis(300));
    let (code, _, err) = ctl(&inst, &["demo", "start", "d2", "--hand", h]);
    assert_eq!(code, 0, "{err}");
    // A second start while it runs is refused.
    let (code, _, err) = ctl(&inst, &["demo", "start", "d3", "--hand", h]);
    assert_eq!(code, 2);
    assert!(err.contains("demonstration 'd2' is under way"), "{err}");
    let d = wait_demo(&cell, "was stored", |d| {
        d.demo_state() == Some(DemoState::Stored)
    });
    std::thread::sleep(Duration::from_millis(300));
    let states = rec.finish();
    assert_eq!((d.rows, d.mark_row), (500, 300), "{d:?}");
    let s = stored(lib.path(), "d2");
    assert_eq!((s.n_rows(), s.mark_row), (500, Some(300)));
    for (k, st) in rows_of(&states, &d).iter().enumerate() {
        assert_eq!(&s.rows[k * 7..(k + 1) * 7], &st.q[..], "row {k}");
        for j in 0..7 {
            assert!((st.q[j] - hand_rows[k * 7 + j]).abs() < 1e-9, "row {k}");
        }
    }
    // The name is taken now.
    let (code, _, err) = ctl(&inst, &["demo", "start", "d2", "--hand", h]);
    assert_eq!(code, 2);
    assert!(err.contains("already has an entry 'd2'"), "{err}");
    // A hand that does not start where the arm stands is refused by robot-io.
    let far = files.path().join("far.csv");
    std::fs::write(&far, format!("{header}0.3,-0.5,0,-1.8,0,1.3,0.7\n")).unwrap();
    let (code, _, err) = ctl(
        &inst,
        &["demo", "start", "d4", "--hand", far.to_str().unwrap()],
    );
    assert_eq!(code, 0, "{err}");
    let d = wait_demo(&cell, "failed", |d| {
        d.demo_state() == Some(DemoState::Failed)
    });
    assert!(
        d.result
            .as_str()
            .contains("the hand's row 0, joint 0: 0.3 rad"),
        "{d:?}"
    );
    assert!(
        !motion::library::Library::open(lib.path())
            .unwrap()
            .contains("d4")
    );
    finish(cell);
}

#[test]
fn the_operator_model_retraces_the_run_and_leads_the_arm_to_the_target() {
    let lib = tempfile::tempdir().unwrap();
    let inst = unique_instance("leadop");
    let cell = Cell::start_with_env(
        &inst,
        DEFAULT_CONFIG,
        None,
        &[("SNAPCELL_LIBRARY", lib.path().to_str().unwrap())],
    );
    cell.wait_running(Duration::from_secs(20));
    let rec = Recorder::start(&inst, JOINT_STATE);
    // The deficient run: the reach.
    let reach = repo_file("config/dmp/reach7.json");
    let (code, _, err) = ctl(&inst, &["dmp", "run", reach.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let target = [0.45, -0.2, -0.3, -1.4, 0.3, 1.0, 0.95];
    let t: Vec<String> = target.iter().map(|v| v.to_string()).collect();
    let t = t.join(",");
    let args = [
        "demo",
        "start",
        "op1",
        "--operator",
        "--target",
        &t,
        "--speed",
        "0.3",
        "--seed",
        "5",
    ];
    // Started once the run has ended (the arm rests): before that the dmp
    // or robot-io refuses.
    let started = Instant::now();
    loop {
        let taken = demo(&cell).commands_taken;
        let (code, _, err) = ctl(&inst, &args);
        if code == 0 {
            let d = wait_demo(&cell, "began", |d| {
                d.commands_taken > taken && d.demo_state() != Some(DemoState::Preparing)
            });
            if d.demo_state() != Some(DemoState::Failed) {
                break;
            }
            let why = d.result.as_str();
            assert!(
                why.contains("still running its path") || why.contains("has not run a path"),
                "{d:?}"
            );
        } else {
            assert!(err.contains("the dmp is running a primitive"), "{err}");
        }
        assert!(started.elapsed() < Duration::from_secs(20), "never started");
        std::thread::sleep(Duration::from_millis(200));
    }
    let d = wait_demo(&cell, "was stored", |d| {
        d.demo_state() == Some(DemoState::Stored)
    });
    std::thread::sleep(Duration::from_millis(300));
    let states = rec.finish();
    let s = stored(lib.path(), "op1");
    assert_eq!(s.n_rows() as u64, d.rows);
    let rows = rows_of(&states, &d);
    for (k, st) in rows.iter().enumerate() {
        assert_eq!(&s.rows[k * 7..(k + 1) * 7], &st.q[..], "row {k}");
    }
    // It starts at the reach's goal and ends at the target (within the
    // noise's bound), with the mark at its turn.
    let goal = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];
    let bound = 1e-3 * motion::operator::NOISE_PEAK + 1e-6;
    let last = s.n_rows() - 1;
    for j in 0..7 {
        assert!(
            (s.rows[j] - goal[j]).abs() < 2e-3,
            "row 0 joint {j}: {}",
            s.rows[j]
        );
        let e = (s.rows[last * 7 + j] - target[j]).abs();
        assert!(e <= bound, "last row joint {j}: {e} rad from the target");
    }
    let m = s.mark_row.expect("the operator marks its turn");
    // The turn lies on the reach at 60 % of its length: joint 0 went from
    // 0 to 0.4 along a straight line in joint space.
    let turn0 = s.rows[m * 7];
    assert!((turn0 - 0.24).abs() < 0.01, "turn at joint 0 = {turn0}");
    // Human-like speed: at most 0.3 rad/s plus the noise's share.
    let vmax = 0.3 + motion::operator::noise_speed_bound(1e-3) * 7f64.sqrt() + 0.01;
    for k in 1..s.n_rows() {
        let v: f64 = (0..7)
            .map(|j| (s.rows[k * 7 + j] - s.rows[(k - 1) * 7 + j]).powi(2))
            .sum::<f64>()
            .sqrt()
            / 0.004;
        assert!(v <= vmax, "row {k}: {v} rad/s");
    }
    assert_eq!(d.limited_cycles, 0);
    finish(cell);
}
