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
    let inst = unique_instance("live-sim");
    let mut cell = Cell::start_file(&inst, &scenario, Some("9s"));
    cell.wait_running(Duration::from_secs(20));
    // The recorders join within the first cycles of the run; the comparison
    // starts at the first running state they saw, which both runs share.
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let refs = Recorder::<MotionReference>::start(&inst, MOTION_REFERENCE);
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let (states, refs) = (states.finish(), refs.finish());
    let report = cell.report();
    assert_eq!(
        report.misses, 0,
        "the comparison needs a run without a missed cycle"
    );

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
    let mut cell = Cell::start_file(&inst, &scenario, Some("7s"));
    cell.wait_running(Duration::from_secs(20));
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let refs = Recorder::<MotionReference>::start(&inst, MOTION_REFERENCE);
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let (states, refs) = (states.finish(), refs.finish());
    let report = cell.report();
    assert_eq!(report.misses, 0);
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
        .replace("../dmp/reach7.json", dmp.to_str().unwrap())
        .replace("binary = \"snapcell-", "binary = \"snapcell-");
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
