//! Motion in the live cell: the same numbers as the in-process simulator,
//! a 7-joint primitive to its goal, bad DMP files refused.

use std::time::Duration;

use shared_types::services::{JOINT_STATE, MOTION_REFERENCE};
use shared_types::{JointState, MotionReference, MotionStatus, RobotMode};
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);

/// Parses the simulator's CSV into (y_m, y_c) per cycle.
fn sim_rows(csv: &str) -> Vec<(f64, f64)> {
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    let (ym, yc) = (col("y_m"), col("y_c"));
    lines
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|v| v.parse().unwrap()).collect();
            (f[ym], f[yc])
        })
        .collect()
}

#[test]
fn live_cell_and_simulator_give_identical_sequences() {
    let scenario = repo_file("config/scenarios/paper2.toml");
    // The comparison needs a run without a missed cycle (a miss holds the
    // arm). A miss the canary does not explain fails at once; a run whose
    // every miss the canary saw the host cause (printed) is run again, at
    // most three times.
    let mut attempt = 0;
    let (cell, states, refs) = loop {
        attempt += 1;
        let inst = unique_instance("live-sim");
        // Subscribed before the cell starts: joining a running path costs it a connection set-up.
        let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
        let refs = Recorder::<MotionReference>::start(&inst, MOTION_REFERENCE);
        let mut cell = Cell::start_file(&inst, &scenario, Some("9s"));
        cell.wait_running(Duration::from_secs(20));
        // The recorders join within the first cycles of the run; the comparison
        // starts at the first running state they saw, which both runs share.
        assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
        let (states, refs) = (states.finish(), refs.finish());
        let report = cell.report();
        cell.assert_no_misses(&report);
        if report.misses == 0 {
            break (cell, states, refs);
        }
        assert!(
            attempt < 3,
            "{attempt} runs in a row had misses the host caused: no run to compare"
        );
        println!(
            "run {attempt}: {} miss(es), all excused by the host's stalls: running again",
            report.misses
        );
    };

    let out = cell.dir.path().join("sim.csv");
    let (code, _, err) = snapcell(
        &[
            "sim",
            "--config",
            scenario.to_str().unwrap(),
            "--steps",
            "2100",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let sim = sim_rows(&std::fs::read_to_string(&out).unwrap());
    assert_eq!(sim.len(), 2100);

    // Live cycle k of the run = the k-th state whose arm time is k·dt.
    let first_ref = refs.first().expect("references recorded").state_seq;
    let running: Vec<&JointState> = states
        .iter()
        .filter(|s| s.robot_mode() == Some(RobotMode::Running) && s.seq >= first_ref)
        .collect();
    let first = running.first().expect("running states recorded");
    let k0 = (first.sim_time / 0.004).round() as usize;
    assert!(k0 < 100, "the recorder joined {k0} cycles into the run");
    let mut compared = 0;
    for s in &running {
        let k = (s.sim_time / 0.004).round() as usize;
        if k >= sim.len() {
            break;
        }
        let r = refs
            .iter()
            .find(|r| r.state_seq == s.seq)
            .unwrap_or_else(|| panic!("no reference recorded for state {}", s.seq));
        assert_eq!(s.q[0], sim[k].0, "y_a (measured) at cycle {k}");
        assert_eq!(r.y[0], sim[k].1, "y_c at cycle {k}");
        compared += 1;
    }
    assert!(compared > 1900, "compared {compared} cycles");
    // and the run did what the paper shows: slowed down while held
    let max_ratio = refs
        .iter()
        .filter(|r| r.tau > 0.0)
        .map(|r| r.tau_a / r.tau)
        .fold(0.0, f64::max);
    assert!(max_ratio > 50.0, "tau_a/tau peaked at {max_ratio}");
}

#[test]
fn a_seven_joint_primitive_runs_live_to_its_goal() {
    let scenario = repo_file("config/scenarios/reach7.toml");
    let goal: [f64; 7] = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];
    let inst = unique_instance("reach7");
    // Subscribed before the cell starts: joining a running path costs it a connection set-up.
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let refs = Recorder::<MotionReference>::start(&inst, MOTION_REFERENCE);
    let mut cell = Cell::start_file(&inst, &scenario, Some("7s"));
    cell.wait_running(Duration::from_secs(20));
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let (states, refs) = (states.finish(), refs.finish());
    let report = cell.report();
    cell.assert_no_misses(&report);
    // the last state before the shutdown's safe stop
    let last = states
        .iter()
        .rev()
        .find(|s| s.robot_mode() == Some(RobotMode::Running))
        .unwrap();
    for j in 0..7 {
        assert!(
            (last.q[j] - goal[j]).abs() < 1e-3,
            "joint {j} ended at {} (goal {})",
            last.q[j],
            goal[j]
        );
    }
    assert!(
        refs.iter()
            .any(|r| r.motion_status() == Some(MotionStatus::Done)),
        "the task sequence reported its end"
    );
    // it really moved: joint 0 travelled 0.4 rad
    assert!(states.iter().any(|s| s.q[0] < 0.01) && last.q[0] > 0.399);
}

fn bad_dmp_is_refused(mutate: impl Fn(&mut serde_json::Value), field: &str) {
    let dir = tempfile::tempdir().unwrap();
    let mut doc: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo_file("config/dmp/reach7.json")).unwrap(),
    )
    .unwrap();
    mutate(&mut doc);
    let dmp = dir.path().join("bad.json");
    std::fs::write(
        &dmp,
        serde_json::to_string_pretty(&doc)
            .unwrap()
            .replace("\"__INF__\"", "1e999"),
    )
    .unwrap();
    expect_refused(&dmp, dir.path(), field);
}

fn expect_refused(dmp: &std::path::Path, dir: &std::path::Path, field: &str) {
    let scenario = std::fs::read_to_string(repo_file("config/scenarios/reach7.toml"))
        .unwrap()
        .replace("../dmp/reach7.json", dmp.to_str().unwrap());
    let cfg = dir.join("cell.toml");
    std::fs::write(&cfg, scenario).unwrap();
    let inst = unique_instance("baddmp");
    let (code, _, err) = snapcell(
        &[
            "up",
            cfg.to_str().unwrap(),
            "--instance",
            &inst,
            "--duration",
            "3s",
        ],
        None,
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains(dmp.to_str().unwrap()), "names the file: {err}");
    assert!(err.contains(field), "names '{field}': {err}");
    assert!(
        runtime::cleanup::remove_stale(&inst).alive.is_empty(),
        "nothing started"
    );
    // the simulator refuses it the same way
    let (code, _, err) = snapcell(
        &["sim", "--config", cfg.to_str().unwrap(), "--steps", "10"],
        None,
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains(field), "{err}");
}

#[test]
fn bad_dmp_files_are_refused_naming_file_and_field() {
    bad_dmp_is_refused(|d| d["schema_version"] = 99.into(), "schema_version");
    bad_dmp_is_refused(|d| d["weights"][2][5] = "__INF__".into(), "weights[2][5]");
    bad_dmp_is_refused(
        |d| d["weights"][0][1] = serde_json::Value::Null,
        "weights[0][1]",
    );
    bad_dmp_is_refused(
        |d| {
            d["joints"] = 6.into();
        },
        "joints",
    );
    // truncated
    let dir = tempfile::tempdir().unwrap();
    let text = std::fs::read_to_string(repo_file("config/dmp/reach7.json")).unwrap();
    let dmp = dir.path().join("truncated.json");
    std::fs::write(&dmp, &text[..text.len() / 2]).unwrap();
    expect_refused(&dmp, dir.path(), "truncated.json");
}

#[test]
fn a_coworker_holds_and_pushes_the_arm_from_the_console_and_it_recovers() {
    let scenario = repo_file("config/scenarios/reach7.toml");
    let inst = unique_instance("perturb");
    // Subscribed before the cell starts: joining a running path costs it a connection set-up.
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let refs = Recorder::<MotionReference>::start(&inst, MOTION_REFERENCE);
    let mut cell = Cell::start_file(&inst, &scenario, Some("9s"));
    cell.wait_running(Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(800));
    let (code, out, err) = snapcell(
        &["ctl", "--instance", &inst, "perturb", "stop", "1.0"],
        None,
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("holding the arm for 1 s"), "{out}");
    std::thread::sleep(Duration::from_millis(1500));
    let (code, _, err) = snapcell(
        &[
            "ctl",
            "--instance",
            &inst,
            "perturb",
            "move",
            "0.1",
            "0.5",
            "0",
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = snapcell(
        &["ctl", "--instance", &inst, "perturb", "stop", "1", "9"],
        None,
    );
    assert_eq!(code, 2);
    assert!(err.contains("joint 9 is out of range 0..=6"), "{err}");
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let (states, refs) = (states.finish(), refs.finish());
    cell.assert_no_misses(&cell.report());
    // held: every joint still for about a second while the arm was running
    let held = states
        .iter()
        .filter(|s| {
            s.robot_mode() == Some(RobotMode::Running) && s.qd[..7].iter().all(|v| *v == 0.0)
        })
        .count();
    assert!((240..=260).contains(&held), "{held} cycles held");
    // pushed: joint 0 at exactly 0.1 rad/s for 0.5 s
    let pushed = states
        .iter()
        .filter(|s| (s.qd[0] - 0.1).abs() < 1e-12)
        .count();
    assert!((120..=130).contains(&pushed), "{pushed} cycles pushed");
    // the primitive slowed down while held (temporal coupling): tau_a/tau
    // grows with the distance the arm falls behind, ~40 for this reach ...
    let ratio = refs
        .iter()
        .filter(|r| r.tau > 0.0)
        .map(|r| r.tau_a / r.tau)
        .fold(0.0, f64::max);
    assert!(ratio > 20.0, "tau_a/tau peaked at {ratio}");
    // ... and still ended at its goal
    let last = states
        .iter()
        .rev()
        .find(|s| s.robot_mode() == Some(RobotMode::Running))
        .unwrap();
    let goal: [f64; 7] = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];
    for j in 0..7 {
        assert!(
            (last.q[j] - goal[j]).abs() < 1e-3,
            "joint {j} ended at {}",
            last.q[j]
        );
    }
}

#[test]
fn a_running_cell_refuses_a_bad_dmp_file_and_keeps_its_primitive() {
    let scenario = repo_file("config/scenarios/reach7.toml");
    let dir = tempfile::tempdir().unwrap();
    // the way back: the reach with start and goal swapped
    let mut doc: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo_file("config/dmp/reach7.json")).unwrap(),
    )
    .unwrap();
    let (start, goal) = (doc["start"].clone(), doc["goal"].clone());
    doc["start"] = goal;
    doc["goal"] = start;
    doc["name"] = "back".into();
    let back = dir.path().join("back.json");
    std::fs::write(&back, serde_json::to_string(&doc).unwrap()).unwrap();
    doc["weights"][3][0] = serde_json::Value::Null;
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, serde_json::to_string(&doc).unwrap()).unwrap();

    let inst = unique_instance("dmprun");
    // Subscribed before the cell starts: joining a running path costs it a connection set-up.
    let refs = Recorder::<MotionReference>::start(&inst, MOTION_REFERENCE);
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start_file(&inst, &scenario, Some("13s"));
    cell.wait_running(Duration::from_secs(20));
    std::thread::sleep(Duration::from_secs(2));
    let (code, _, err) = snapcell(
        &[
            "ctl",
            "--instance",
            &inst,
            "dmp",
            "run",
            bad.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains(bad.to_str().unwrap()) && err.contains("weights[3][0]"),
        "{err}"
    );
    std::thread::sleep(Duration::from_secs(4));
    let (code, out, err) = snapcell(
        &[
            "ctl",
            "--instance",
            &inst,
            "dmp",
            "run",
            back.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("queued"), "{out}");
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let (refs, states) = (refs.finish(), states.finish());
    cell.assert_no_misses(&cell.report());
    // the bad file changed nothing: primitive 0 ran to its end, then the way back
    let first_back = refs
        .iter()
        .position(|r| r.primitive == 1)
        .expect("the way back ran");
    assert!(refs[..first_back].iter().all(|r| r.primitive == 0));
    assert!(refs[first_back - 1].motion_status() == Some(MotionStatus::Done));
    let last = states
        .iter()
        .rev()
        .find(|s| s.robot_mode() == Some(RobotMode::Running))
        .unwrap();
    let start: [f64; 7] = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7];
    for j in 0..7 {
        assert!(
            (last.q[j] - start[j]).abs() < 1e-3,
            "joint {j} ended at {}",
            last.q[j]
        );
    }
    assert!(
        cell.report()
            .events
            .iter()
            .any(|e| e.what.contains("refused") && e.what.contains("weights[3][0]"))
    );
}

#[test]
fn a_restarted_dmp_carries_on_with_its_primitive() {
    const HOME: [f64; 7] = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7];
    let dir = tempfile::tempdir().unwrap();
    // reach7 at τ = 0.5 s: a primitive is done after about 2.3 s.
    let mut doc: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo_file("config/dmp/reach7.json")).unwrap(),
    )
    .unwrap();
    doc["tau"] = 0.5.into();
    let fast = dir.path().join("fast.json");
    std::fs::write(&fast, doc.to_string()).unwrap();
    let f = fast.display();
    let scenario = std::fs::read_to_string(repo_file("config/scenarios/reach7.toml"))
        .unwrap()
        .replace(
            "tasks = [{ name = \"reach\", file = \"../dmp/reach7.json\" }]",
            &format!(
                "tasks = [{{ name = \"there\", file = \"{f}\" }}, {{ name = \"back\", file = \"{f}\", goal = {HOME:?} }}]"
            ),
        );
    assert!(scenario.contains("\"back\""));
    let cfg = dir.path().join("cell.toml");
    std::fs::write(&cfg, scenario).unwrap();

    let inst = unique_instance("dmp-resume");
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let refs = Recorder::<MotionReference>::start(&inst, MOTION_REFERENCE);
    let mut cell = Cell::start_file(&inst, &cfg, None);
    cell.wait_running(Duration::from_secs(20));
    // Kill dmp a little into the second primitive.
    cell.wait_process("dmp", Duration::from_secs(6), "reached primitive 2", |p| {
        p.detail.as_str().starts_with("primitive 2/2")
    });
    std::thread::sleep(Duration::from_millis(300));
    signal(cell.pid_of("dmp"), libc::SIGKILL);
    // The new dmp runs "back" to its end; then the test stops the cell.
    cell.wait_process(
        "dmp",
        Duration::from_secs(30),
        "finished primitive 2",
        |p| p.restarts == 1 && p.detail.as_str() == "primitive 2/2 'back' done",
    );
    std::thread::sleep(Duration::from_millis(200));
    signal(cell.launcher_pid(), libc::SIGTERM);
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let (states, refs) = (states.finish(), refs.finish());
    let r = cell.report();

    let dmp = r.processes.iter().find(|p| p.name == "dmp").unwrap();
    assert_eq!(dmp.restarts, 1, "{:?}", r.events);
    assert!(
        r.events
            .iter()
            .any(|e| e.process == "dmp" && e.what == "resuming at primitive 2"),
        "{:?}",
        r.events
    );
    // Once the second primitive ran, the first never came back (while
    // the arm was stopped the new dmp held it: no primitive then).
    let second = refs.iter().position(|r| r.primitive == 1).unwrap();
    let moving = |r: &&MotionReference| {
        matches!(
            r.motion_status(),
            Some(MotionStatus::Executing | MotionStatus::Done)
        )
    };
    let back: Vec<u32> = refs[second..]
        .iter()
        .filter(moving)
        .map(|r| r.primitive)
        .collect();
    assert!(
        back.iter().all(|&p| p == 1),
        "{} references of the first primitive after the second began",
        back.iter().filter(|&&p| p == 0).count()
    );
    let held = refs[second..].iter().position(|r| !moving(&r)).unwrap();
    assert!(held > 0, "the new dmp held the stopped arm");
    // Its primitive starts where the arm stood: the first reference after
    // the hold is within a step of the measured position, no jump.
    let resumed = refs[second + held..].iter().find(moving).unwrap();
    let at = states
        .iter()
        .find(|s| s.seq == resumed.state_seq)
        .expect("the state it answers");
    for j in 0..7 {
        assert!(
            (resumed.y[j] - at.q[j]).abs() < 1e-3,
            "joint {j}: reference {} with the arm at {}",
            resumed.y[j],
            at.q[j]
        );
    }
    assert_eq!(
        refs.last().unwrap().motion_status(),
        Some(MotionStatus::Done)
    );
    // Safe stop while dmp was down, then the rest of the way home.
    assert!(
        states
            .iter()
            .any(|s| s.robot_mode() == Some(RobotMode::Stopped))
    );
    let last = states
        .iter()
        .rev()
        .find(|s| s.robot_mode() == Some(RobotMode::Running))
        .unwrap();
    for (j, home) in HOME.iter().enumerate() {
        assert!(
            (last.q[j] - home).abs() < 1e-3,
            "joint {j} ended at {} (home {home})",
            last.q[j]
        );
    }
    assert_smooth(&states, 7, 10.0, 0.004);
}
