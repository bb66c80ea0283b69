//! Paper I's work flow live (issue 8): in a running 7-joint cell, through
//! `snapcell ctl` and `snapcell dmp`, with no restart of any process and
//! no missed cycle:
//!
//! run a DMP whose last part is wrong → lead the arm back along the faulty
//! path and on along the right one (the built-in operator model, `ctl demo
//! start --operator`, the mark at its turn) → the cell forms the corrected
//! DMP itself when the demonstration ends (robot-io's demo worker, from the
//! run before it and the demonstration from its mark; the launcher names
//! the DMP that ran as its parent) → take the arm home → run the corrected DMP → it ends within 2 mm of the target
//! (tool space, forward kinematics) and, in scenario B, clears the box.
//!
//! `SNAPCELL_PAPER1_ATTEMPTS=N` runs N seeded attempts of each scenario
//! (default 1; the paper made 50 of each).

use std::path::Path;
use std::time::{Duration, Instant};

use motion::paper1::{self, Scenario};
use shared_types::services::JOINT_STATE;
use shared_types::{CorrectionState, DemoState, JointState};
use snapcell_e2e::*;

fn ctl(inst: &str, words: &[&str]) -> (i32, String, String) {
    let mut all = vec!["ctl", "--instance", inst];
    all.extend_from_slice(words);
    snapcell(&all, None)
}

fn write_csv(path: &Path, rows: &[[f64; 7]]) {
    let mut text = String::from("q0,q1,q2,q3,q4,q5,q6\n");
    for r in rows {
        let cells: Vec<String> = r.iter().map(|v| format!("{v:?}")).collect();
        text.push_str(&cells.join(","));
        text.push('\n');
    }
    std::fs::write(path, text).unwrap();
}

fn dmp(lib: &str, words: &[&str]) -> String {
    let mut all = vec!["dmp"];
    all.extend_from_slice(words);
    all.extend_from_slice(&["--library", lib]);
    let (code, out, err) = snapcell(&all, None);
    assert_eq!(code, 0, "snapcell {all:?}: {out}{err}");
    out
}

/// Runs library entry `name` and waits until dmp says it is done and the
/// arm has come to rest (0.3 s more).
fn run_and_wait(cell: &Cell, name: &str) {
    let (code, _, err) = ctl(&cell.instance, &["dmp", "run", name]);
    assert_eq!(code, 0, "dmp run {name}: {err}");
    let t = Instant::now();
    let done = format!("'{name}' done");
    while !cell.process("dmp").detail.as_str().contains(&done) {
        assert!(
            t.elapsed() < Duration::from_secs(90),
            "{name} never finished in {:?}: {}; robot-io: {}",
            t.elapsed(),
            cell.process("dmp").detail,
            cell.process("robot-io").detail
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
}

/// The path the arm took: the recorded states from the first that moved
/// (as robot-io keeps its last run).
fn path_of(states: &[JointState]) -> Vec<[f64; 7]> {
    let q = |s: &JointState| -> [f64; 7] { std::array::from_fn(|j| s.q[j]) };
    let first = states
        .windows(2)
        .position(|w| (0..7).any(|j| (w[1].q[j] - w[0].q[j]).abs() > 1e-9))
        .unwrap_or(0);
    states[first..].iter().map(q).collect()
}

fn fmt(v: &[f64], decimals: usize) -> String {
    let s: Vec<String> = v.iter().map(|x| format!("{x:.decimals$}")).collect();
    s.join(",")
}

/// Where the arm is: the newest state.
fn arm_position(inst: &str) -> [f64; 7] {
    let rec = Recorder::start(inst, JOINT_STATE);
    std::thread::sleep(Duration::from_millis(150));
    let states = rec.finish();
    let s = states.last().expect("a state");
    std::array::from_fn(|j| s.q[j])
}

/// Takes the arm to the start pose with a homing DMP `name` (a 3 s
/// minimum-jerk line in joint space), unless it is there.
fn go_home(cell: &Cell, lib: &str, dir: &Path, name: &str) {
    let here = arm_position(&cell.instance);
    if (0..7).all(|j| (here[j] - paper1::START[j]).abs() < 1e-3) {
        return;
    }
    let line = tools::paper1::homing_line(&here, &paper1::START, 3.0);
    let csv = dir.join(format!("{name}.csv"));
    write_csv(&csv, &line);
    dmp(
        lib,
        &["fit", "--demo", csv.to_str().unwrap(), "--name", name],
    );
    run_and_wait(cell, name);
}

/// One attempt; true if the corrected run did the task.
fn attempt(cell: &Cell, lib: &str, dir: &Path, scenario: Scenario, seed: u64) -> bool {
    let inst = cell.instance.clone();
    let a = paper1::attempt(scenario, seed).unwrap();
    let tag = format!("{}{seed}", scenario.as_str());
    // Every attempt starts at the start pose (the last one ended at its target).
    go_home(cell, lib, dir, &format!("start-{tag}"));
    // The deficient DMP, and its run.
    let taught = dir.join(format!("taught-{tag}.csv"));
    write_csv(&taught, &a.deficient_demo);
    let parent = format!("place-{tag}");
    dmp(
        lib,
        &["fit", "--demo", taught.to_str().unwrap(), "--name", &parent],
    );
    let rec = Recorder::start(&inst, JOINT_STATE);
    std::thread::sleep(Duration::from_millis(200));
    run_and_wait(cell, &parent);
    let run = path_of(&rec.finish());
    let before = paper1::judge(&a, &run);
    assert!(
        !before.success,
        "{tag}: the deficient run did the task: {before:?}"
    );
    // The operator: back along the run, on through the corrective waypoints.
    let flat: Vec<f64> = run.iter().flatten().copied().collect();
    let op = tools::paper1::operator_for(&a, &flat, seed).unwrap();
    let demo = format!("fix-{tag}");
    let target = fmt(&op.target, 5);
    let vias: Vec<String> = op.via.iter().map(|v| fmt(v, 3)).collect();
    let back = format!("{:.3}", op.back_to);
    let speed = format!("{}", op.speed);
    let seed_s = seed.to_string();
    let mut words = vec![
        "demo",
        "start",
        &demo,
        "--operator",
        "--target",
        &target,
        "--back-to",
        &back,
        "--speed",
        &speed,
        "--seed",
        &seed_s,
    ];
    for v in &vias {
        words.extend_from_slice(&["--via", v]);
    }
    let (code, _, err) = ctl(&inst, &words);
    assert_eq!(code, 0, "{tag}: demo start: {err}");
    // The cell forms the corrected DMP itself when the demonstration ends:
    // the run it followed is the deficient trajectory, the demonstration
    // from its mark the corrective part.
    let t = Instant::now();
    let d = loop {
        let d = cell.status().expect("status").demo;
        match d.demo_state() {
            Some(DemoState::Stored) if d.name.as_str() == demo => break d,
            Some(DemoState::Failed) => panic!("{tag}: the demonstration failed: {d:?}"),
            _ => {}
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "{tag}: never stored: {d:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let corrected = format!("{demo}-dmp");
    assert_eq!(
        (d.correction_state(), d.dmp.as_str()),
        (Some(CorrectionState::Formed), corrected.as_str()),
        "{tag}: {}",
        d.correction
    );
    // The library holds what it came from, and forms the same correction
    // again from it (the run kept as its own entry).
    let again = dir.join(format!("again-{tag}.json"));
    dmp(
        lib,
        &[
            "correct",
            "--deficient",
            &format!("{demo}-run"),
            "--corrective",
            &demo,
            "--out",
            dir.join(format!("merged-{tag}.csv")).to_str().unwrap(),
            "--json",
            again.to_str().unwrap(),
        ],
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&again).unwrap()).unwrap();
    assert_eq!(
        r["retained_until"].as_i64(),
        Some(d.retained_until),
        "{tag}: {r}"
    );
    // Home, then the corrected DMP.
    go_home(cell, lib, dir, &format!("home-{tag}"));
    let rec = Recorder::start(&inst, JOINT_STATE);
    std::thread::sleep(Duration::from_millis(200));
    run_and_wait(cell, &corrected);
    let rows = path_of(&rec.finish());
    let after = paper1::judge(&a, &rows);
    println!(
        "scenario {} seed {seed}: deficient ends {:.1} mm off (clearance {:.1} mm); corrected ends {:.2} mm off, clearance {:.1} mm: {}",
        scenario.as_str(),
        1e3 * before.end_error,
        1e3 * before.clearance,
        1e3 * after.end_error,
        1e3 * after.clearance,
        if after.success { "success" } else { "FAILED" }
    );
    // The library's history of the corrected DMP.
    let show = dmp(lib, &["show", &corrected, "--json"]);
    let v: serde_json::Value = serde_json::from_str(&show).unwrap();
    let text = v.to_string();
    assert!(text.contains(&format!("\"{parent}\"")), "parent: {text}");
    for from in [format!("{demo}-run"), demo.clone()] {
        assert!(text.contains(&format!("\"{from}\"")), "{from}: {text}");
    }
    after.success
}

#[test]
fn the_work_flow_live_corrects_a_placement_that_misses_and_a_path_that_would_collide() {
    let attempts: u64 = std::env::var("SNAPCELL_PAPER1_ATTEMPTS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let lib = tempfile::tempdir().unwrap();
    let work = tempfile::tempdir().unwrap();
    let lib_s = lib.path().to_str().unwrap().to_string();
    let inst = unique_instance("paper1");
    let config = std::fs::read_to_string(repo_file("config/scenarios/paper1.toml")).unwrap();
    let mut cell = Cell::start_with_env(&inst, &config, None, &[("SNAPCELL_LIBRARY", &lib_s)]);
    cell.wait_running(Duration::from_secs(20));
    let mut ok = [0u64; 2];
    for seed in 0..attempts {
        let only = std::env::var("SNAPCELL_PAPER1_SCENARIO").ok();
        for (i, scenario) in [Scenario::A, Scenario::B].into_iter().enumerate() {
            if only.as_deref().is_some_and(|o| o != scenario.as_str()) {
                ok[i] += 1;
                continue;
            }
            if attempt(&cell, &lib_s, work.path(), scenario, seed) {
                ok[i] += 1;
            }
        }
    }
    println!(
        "live: scenario A {}/{attempts}, scenario B {}/{attempts}",
        ok[0], ok[1]
    );
    let (code, _, err) = ctl(&inst, &["stop"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        cell.wait_exit(Duration::from_secs(60)).success(),
        "{}",
        cell.stderr()
    );
    let r = cell.report();
    cell.assert_no_misses(&r);
    for p in &r.processes {
        assert_eq!(p.restarts, 0, "{} restarted:\n{}", p.name, cell.stderr());
    }
    assert_eq!(ok, [attempts, attempts], "successful attempts of A and B");
}
