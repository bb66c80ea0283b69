//! The DMP library from the command line and in a running cell (issue 8,
//! items 3–6): `snapcell dmp fit | rollout | list | show | rm | from-run`
//! with their exit statuses and messages, `ctl dmp run NAME` live, and a
//! DMP formed from a recorded, perturbed run.

use std::path::{Path, PathBuf};
use std::time::Duration;

use shared_types::services::{JOINT_STATE, MOTION_REFERENCE};
use shared_types::{JointState, MotionReference, RobotMode};
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);

/// The default cell's start pose and the reach's goal (tools::fixtures).
const START: [f64; 7] = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7];
const GOAL: [f64; 7] = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];

/// `snapcell dmp ARGS --library LIB`: (status, stdout, stderr).
fn dmp(lib: &Path, args: &[&str]) -> (i32, String, String) {
    let mut all = vec!["dmp"];
    all.extend_from_slice(args);
    all.extend_from_slice(&["--library", lib.to_str().unwrap()]);
    snapcell(&all, None)
}

/// A minimum-jerk trajectory CSV from `a` to `b`: `moving` rows, then
/// `held` rows at `b`.
fn min_jerk_csv(path: &Path, a: &[f64], b: &[f64], moving: usize, held: usize) {
    let names: Vec<String> = (0..a.len()).map(|j| format!("q{j}")).collect();
    let mut text = names.join(",") + "\n";
    for k in 0..moving + held {
        let s = k.min(moving - 1) as f64 / (moving - 1) as f64;
        let blend = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        let row: Vec<String> = (0..a.len())
            .map(|j| format!("{:?}", a[j] + blend * (b[j] - a[j])))
            .collect();
        text += &(row.join(",") + "\n");
    }
    std::fs::write(path, text).unwrap();
}

fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<f64>>) {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    (header, rows)
}

fn entries(lib: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(lib)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn the_cli_fits_lists_shows_rolls_out_and_removes() {
    let dir = tempfile::tempdir().unwrap();
    let lib = dir.path().join("lib");
    let demo = dir.path().join("demo.csv");
    min_jerk_csv(&demo, &START, &GOAL, 750, 50);
    let (code, out, err) = dmp(
        &lib,
        &[
            "fit",
            "--demo",
            demo.to_str().unwrap(),
            "--name",
            "reach",
            "--description",
            "the reach",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("stored 'reach'") && out.contains("7 joints"),
        "{out}"
    );
    assert_eq!(
        std::fs::metadata(&lib).unwrap().permissions().mode() & 0o777,
        0o700
    );
    // The rollout: as many rows as the demonstration, ending at its goal,
    // close to it all along.
    let traj = dir.path().join("traj.csv");
    let (code, _, err) = dmp(&lib, &["rollout", "reach", "--out", traj.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let (header, rows) = read_csv(&traj);
    assert_eq!(header, ["q0", "q1", "q2", "q3", "q4", "q5", "q6"]);
    assert_eq!(rows.len(), 800);
    let (_, demo_rows) = read_csv(&demo);
    let mut worst = 0.0f64;
    for (r, d) in rows.iter().zip(&demo_rows) {
        for j in 0..7 {
            worst = worst.max((r[j] - d[j]).abs());
        }
    }
    println!("rollout vs demonstration: max |dq| = {worst:.2e} rad");
    assert!(worst < 0.02, "{worst}");
    for j in 0..7 {
        assert!(
            (rows[799][j] - GOAL[j]).abs() < 1e-3,
            "joint {j}: {}",
            rows[799][j]
        );
    }
    // A second DMP with the first as parent is shown with its history.
    let (code, _, err) = dmp(
        &lib,
        &[
            "fit",
            "--demo",
            demo.to_str().unwrap(),
            "--name",
            "reach-b",
            "--basis",
            "30",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let (code, out, _) = dmp(&lib, &["list"]);
    assert_eq!(code, 0);
    assert!(
        out.contains("reach ") && out.contains("reach-b") && out.contains("the reach"),
        "{out}"
    );
    let (code, out, _) = dmp(&lib, &["list", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 2);
    assert_eq!(v[0]["name"], "reach");
    assert_eq!(v[0]["kind"], "dmp");
    assert_eq!(v[0]["dims"], 7);
    let (code, out, _) = dmp(&lib, &["show", "reach-b", "--json"]);
    assert_eq!(code, 0);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["dmp"]["params"]["n_basis"], 30);
    assert_eq!(v["dmp"]["schema_version"], 2);
    let (code, out, _) = dmp(&lib, &["show", "reach"]);
    assert_eq!(code, 0);
    assert!(
        out.contains("goal        [0.4000, -0.2000, -0.3000, -1.4000, 0.2500, 1.0000, 0.9000]"),
        "{out}"
    );
    assert!(out.contains("description the reach"), "{out}");
    // rm, then it is gone.
    let (code, out, _) = dmp(&lib, &["rm", "reach-b"]);
    assert_eq!(code, 0);
    assert!(out.contains("removed 'reach-b'"), "{out}");
    assert_eq!(entries(&lib), ["reach"]);
    let (code, _, err) = dmp(&lib, &["show", "reach-b"]);
    assert_eq!(code, 2);
    assert!(err.contains("no library entry 'reach-b'"), "{err}");
    // SNAPCELL_LIBRARY is the library when --library is not given.
    let (code, out, err) = snapcell_env(
        &["dmp", "list"],
        None,
        &[("SNAPCELL_LIBRARY", lib.as_os_str())],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("reach"), "{out}");
    // ... and a config's library.dir after it.
    let cfg = dir.path().join("cell.toml");
    std::fs::write(
        &cfg,
        config_with(&[(
            "[library]\n",
            &format!("[library]\ndir = \"{}\"\n", lib.display()),
        )]),
    )
    .unwrap();
    let (code, out, err) = snapcell_env(
        &["dmp", "list", "--config", cfg.to_str().unwrap()],
        None,
        &[("SNAPCELL_LIBRARY", std::ffi::OsStr::new(""))],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("reach"), "{out}");
}

use std::os::unix::fs::PermissionsExt;

#[test]
fn every_bad_input_is_exit_2_naming_file_row_and_column_and_nothing_is_stored() {
    let dir = tempfile::tempdir().unwrap();
    let lib = dir.path().join("lib");
    let good = dir.path().join("good.csv");
    min_jerk_csv(&good, &[0.0, 1.0], &[0.5, 0.0], 100, 10);
    assert_eq!(
        dmp(
            &lib,
            &["fit", "--demo", good.to_str().unwrap(), "--name", "kept"]
        )
        .0,
        0
    );
    let kept = std::fs::read(lib.join("kept/dmp.json")).unwrap();

    let f = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let cases: Vec<(PathBuf, &str)> = vec![
        (f("empty.csv", ""), "empty.csv: empty file"),
        (
            f("header.csv", "q0,q1\n"),
            "header.csv: no data rows after the header",
        ),
        (
            f("short.csv", "q0\n1\n2\n"),
            "short.csv: row 2: 2 rows, at least 3 are needed to fit a DMP",
        ),
        (
            f("inf.csv", "q0,q1\n1,2\n3,4\n5,inf\n"),
            "inf.csv: row 2 (line 4), column 1 ('q1'): not finite: 'inf'",
        ),
        (
            f("nan.csv", "q0,q1\n1,2\nNaN,4\n5,6\n"),
            "nan.csv: row 1 (line 3), column 0 ('q0'): not finite: 'NaN'",
        ),
        (
            f("text.csv", "q0,q1\n1,2\n3,abc\n5,6\n"),
            "text.csv: row 1 (line 3), column 1 ('q1'): not a number: 'abc'",
        ),
        (
            f("ragged.csv", "q0,q1\n1,2\n3\n5,6\n"),
            "ragged.csv: row 1 (line 3): 1 values, the header has 2 columns",
        ),
        (
            f(
                "wide.csv",
                "a,b,c,d,e,f,g,h\n1,2,3,4,5,6,7,8\n1,2,3,4,5,6,7,8\n1,2,3,4,5,6,7,8\n",
            ),
            "wide.csv: header (line 1): 8 columns, at most 7 are supported",
        ),
        (
            f("dup.csv", "q0,q0\n1,2\n1,2\n1,2\n"),
            "dup.csv: header (line 1), column 1 ('q0'): duplicate column name (also column 0)",
        ),
        (
            f("noname.csv", "q0,\n1,2\n1,2\n1,2\n"),
            "noname.csv: header (line 1), column 1: empty column name",
        ),
        (dir.path().join("missing.csv"), "missing.csv: cannot read"),
    ];
    for (i, (path, expected)) in cases.iter().enumerate() {
        let name = format!("new-{i}");
        let (code, out, err) = dmp(
            &lib,
            &["fit", "--demo", path.to_str().unwrap(), "--name", &name],
        );
        assert_eq!(code, 2, "{}: {out}{err}", path.display());
        assert!(
            err.contains(expected),
            "{}: expected '{expected}' in: {err}",
            path.display()
        );
        assert!(
            err.contains(&path.display().to_string()),
            "the file's full path: {err}"
        );
    }
    // A name that exists: refused, the old entry byte for byte as it was.
    let (code, _, err) = dmp(
        &lib,
        &["fit", "--demo", good.to_str().unwrap(), "--name", "kept"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("library entry 'kept' exists"), "{err}");
    assert_eq!(std::fs::read(lib.join("kept/dmp.json")).unwrap(), kept);
    // Bad names.
    for (name, why) in [
        ("a/b", "'/'"),
        (".x", "starts with '.'"),
        ("x.json", "ends in '.json'"),
    ] {
        let (code, _, err) = dmp(
            &lib,
            &["fit", "--demo", good.to_str().unwrap(), "--name", name],
        );
        assert_eq!(code, 2, "{name}");
        assert!(err.contains(why), "{name}: {err}");
    }
    // Usage errors (clap): exit 2 too.
    let (code, _, err) = dmp(
        &lib,
        &[
            "fit",
            "--demo",
            good.to_str().unwrap(),
            "--name",
            "b1",
            "--basis",
            "1",
        ],
    );
    assert_eq!(code, 2);
    assert!(err.contains("--basis"), "{err}");
    assert_eq!(dmp(&lib, &["fit", "--name", "x"]).0, 2);
    // Entries that are not there, or not DMPs.
    for args in [
        &["rollout", "nope", "--out", "/tmp/never.csv"][..],
        &["show", "nope"],
        &["rm", "nope"],
        &["fit", "--demo", "nope", "--name", "x"],
    ] {
        let (code, _, err) = dmp(&lib, args);
        assert_eq!(code, 2, "{args:?}");
        assert!(err.contains("'nope'"), "{args:?}: {err}");
    }
    assert!(!Path::new("/tmp/never.csv").exists());
    // from-run: a CSV that is no run, a gap in time, a bad value.
    let run = f(
        "run.csv",
        "t,y_a\n0.004,0\n0.008,0.1\n0.016,0.2\n0.02,0.3\n",
    );
    let (code, _, err) = dmp(&lib, &["from-run", run.to_str().unwrap(), "--name", "r"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("row 2 (line 4), column 't'") && err.contains("one row per 4 ms"),
        "{err}"
    );
    let run = f("run2.csv", "t,y_a\n0.004,0\n0.008,x\n");
    let (code, _, err) = dmp(&lib, &["from-run", run.to_str().unwrap(), "--name", "r"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("row 1 (line 3), column 1 ('y_a'): not a number: 'x'"),
        "{err}"
    );
    let (code, _, err) = dmp(&lib, &["from-run", good.to_str().unwrap(), "--name", "r"]);
    assert_eq!(code, 2);
    assert!(err.contains("no column 'y_a'"), "{err}");
    let (code, _, err) = dmp(
        &lib,
        &[
            "from-run",
            good.to_str().unwrap(),
            "--name",
            "r",
            "--parent",
            "nope",
        ],
    );
    assert_eq!(code, 2);
    assert!(err.contains("no library entry 'nope'"), "{err}");
    // A bad --config is exit 2 naming it.
    let cfg = f("bad.toml", "[library]\ndir = \"\"\n");
    let (code, _, err) = snapcell(&["dmp", "list", "--config", cfg.to_str().unwrap()], None);
    assert_eq!(code, 2);
    assert!(err.contains("bad.toml"), "{err}");
    // Nothing was stored by any of it.
    assert_eq!(entries(&lib), ["kept"]);
}

#[test]
fn a_sim_run_becomes_a_dmp_that_follows_the_path_the_arm_took() {
    let dir = tempfile::tempdir().unwrap();
    let lib = dir.path().join("lib");
    let run = dir.path().join("run.csv");
    // Paper II's scenario with a co-worker holding the arm for a second.
    let (code, _, err) = snapcell(
        &[
            "sim",
            "paper2",
            "--perturbation",
            "stop",
            "--out",
            run.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = dmp(
        &lib,
        &[
            "from-run",
            run.to_str().unwrap(),
            "--name",
            "taken",
            "--basis",
            "50",
        ],
    );
    assert_eq!(code, 0, "{err}");
    println!("{out}");
    let traj = dir.path().join("traj.csv");
    assert_eq!(
        dmp(&lib, &["rollout", "taken", "--out", traj.to_str().unwrap()]).0,
        0
    );
    let (header, sim) = read_csv(&run);
    let ya = header.iter().position(|h| h == "y_a").unwrap();
    let (_, roll) = read_csv(&traj);
    assert_eq!(roll.len(), sim.len(), "one row per recorded sample");
    let errs: Vec<f64> = roll
        .iter()
        .zip(&sim)
        .map(|(r, s)| (r[0] - s[ya]).abs())
        .collect();
    let worst = errs.iter().copied().fold(0.0f64, f64::max);
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / errs.len() as f64).sqrt();
    let travel = sim.iter().map(|s| s[ya]).fold(f64::MIN, f64::max)
        - sim.iter().map(|s| s[ya]).fold(f64::MAX, f64::min);
    println!(
        "sim run: |rollout - y_a| max {worst:.2e}, rms {rms:.2e} over a travel of {travel:.3}"
    );
    // Measured with 50 basis functions: max 3.9e-2 (at the fast rise,
    // 1.8 s), rms 1.3e-2, over a travel of 0.885.
    assert!(worst < 0.05 * travel, "{worst} vs travel {travel}");
    assert!(rms < 0.02 * travel, "{rms} vs travel {travel}");
    let (_, out, _) = dmp(&lib, &["show", "taken", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert!(
        v["dmp"]["description"]
            .as_str()
            .unwrap()
            .contains("sim CSV"),
        "{out}"
    );
}

/// The library of a cell test: 'reach' (the default cell's reach, fitted by
/// `snapcell dmp fit`), 'back' (the way back) and a demonstration.
fn cell_library(dir: &Path) -> PathBuf {
    let lib = dir.join("lib");
    let there = dir.join("there.csv");
    min_jerk_csv(&there, &START, &GOAL, 750, 50);
    let back = dir.join("back.csv");
    min_jerk_csv(&back, &GOAL, &START, 750, 50);
    for (csv, name) in [(&there, "reach"), (&back, "back")] {
        let (code, _, err) = dmp(
            &lib,
            &[
                "fit",
                "--demo",
                csv.to_str().unwrap(),
                "--name",
                name,
                "--basis",
                "30",
            ],
        );
        assert_eq!(code, 0, "{err}");
    }
    // A demonstration entry, as lead-through stores them.
    std::fs::create_dir(lib.join("demo-1")).unwrap();
    std::fs::copy(&there, lib.join("demo-1/demonstration.csv")).unwrap();
    std::fs::write(
        lib.join("demo-1/demonstration.json"),
        r#"{"schema_version":1,"name":"demo-1","dims":7,"rows":800,"mark_row":null,"created_at":"2026-01-01T00:00:00Z","source":"test"}"#,
    )
    .unwrap();
    lib
}

/// The 7-joint reach scenario with `[dmp]` and extra sections replaced.
fn reach_config(dmp_section: &str, extra: &str) -> String {
    let text = std::fs::read_to_string(repo_file("config/scenarios/reach7.toml")).unwrap();
    let text = text.replace(
        "[dmp]\nmode = \"tasks\"\ntasks = [{ name = \"reach\", file = \"../dmp/reach7.json\" }]\n",
        &format!("{dmp_section}\n"),
    );
    assert!(
        text.contains(dmp_section),
        "the scenario's [dmp] section changed"
    );
    format!("{text}\n{extra}\n")
}

#[test]
fn ctl_dmp_run_runs_a_library_entry_by_name_in_a_running_cell() {
    let dir = tempfile::tempdir().unwrap();
    let lib = cell_library(dir.path());
    let config = reach_config(
        "[dmp]\nmode = \"hold\"",
        &format!("[library]\ndir = \"{}\"", lib.display()),
    );
    let inst = unique_instance("libctl");
    let refs = Recorder::<MotionReference>::start(&inst, MOTION_REFERENCE);
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &config, Some("14s"));
    cell.wait_running(Duration::from_secs(20));
    let ctl = |what: &str| snapcell(&["ctl", "--instance", &inst, "dmp", "run", what], None);
    // Refused, the arm holding on: no such entry, a demonstration, a bad name.
    let (code, _, err) = ctl("nope");
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no library entry 'nope' in ") && err.contains(lib.to_str().unwrap()),
        "{err}"
    );
    let (code, _, err) = ctl("demo-1");
    assert_eq!(code, 2);
    assert!(
        err.contains("'demo-1'") && err.contains("is a demonstration, not a dmp"),
        "{err}"
    );
    let (code, _, err) = ctl("no:name");
    assert_eq!(code, 2);
    assert!(err.contains("library entry name 'no:name'"), "{err}");
    // The reach by name, then the way back.
    let (code, out, err) = ctl("reach");
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("queued") && out.contains("reach/dmp.json"),
        "{out}"
    );
    let (code, out, err) = ctl("back");
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("queued"), "{out}");
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let (refs, states) = (refs.finish(), states.finish());
    cell.assert_no_misses(&cell.report());
    // It went to the goal and back.
    let running: Vec<&JointState> = states
        .iter()
        .filter(|s| s.robot_mode() == Some(RobotMode::Running))
        .collect();
    let near = |s: &JointState, p: &[f64; 7]| (0..7).all(|j| (s.q[j] - p[j]).abs() < 2e-3);
    let at_goal = running
        .iter()
        .position(|s| near(s, &GOAL))
        .expect("reached the goal");
    let last = running.last().unwrap();
    assert!(near(last, &START), "ended at {:?}", &last.q);
    assert!(at_goal > 0);
    assert!(refs.iter().any(|r| r.primitive == 1), "two primitives ran");
}

#[test]
fn a_recorded_perturbed_run_becomes_a_dmp_with_its_parent() {
    let dir = tempfile::tempdir().unwrap();
    let lib = cell_library(dir.path());
    let rec = dir.path().join("rec");
    // The reach from the library as the cell's task; a co-worker pushes
    // joint 2 for half a second while it runs; the logger records.
    let config = reach_config(
        &format!(
            "[dmp]\nmode = \"tasks\"\ntasks = [{{ name = \"reach\", file = \"{}\" }}]",
            lib.join("reach/dmp.json").display()
        ),
        &format!(
            "[[robot.perturbations]]\nkind = \"move\"\nt0 = 1.0\nt1 = 1.5\nvelocity = [0.3]\njoints = [2]\n\n[logger]\ndirectory = \"{}\"",
            rec.display()
        ),
    );
    let inst = unique_instance("fromrun");
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &config, Some("7s"));
    cell.wait_running(Duration::from_secs(20));
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let states = states.finish();
    cell.assert_no_misses(&cell.report());
    let files: Vec<PathBuf> = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let mcap = &files[0];
    assert!(mcap.to_string_lossy().ends_with(".mcap"), "{mcap:?}");

    let (code, stored, err) = dmp(
        &lib,
        &[
            "from-run",
            mcap.to_str().unwrap(),
            "--name",
            "taken",
            "--basis",
            "50",
        ],
    );
    assert_eq!(code, 0, "{err}");
    println!("{stored}");
    assert!(stored.contains("parent reach"), "{stored}");
    // Its history: parent 'reach', where it came from.
    let (_, out, _) = dmp(&lib, &["show", "taken", "--json"]);
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(v["dmp"]["parent"], "reach");
    assert_eq!(v["lineage"][0]["name"], "reach");
    assert_eq!(v["lineage"][0]["state"], "present");
    let desc = v["dmp"]["description"].as_str().unwrap();
    assert!(
        desc.contains("MCAP recording") && desc.contains(&inst),
        "{desc}"
    );

    // The rollout follows the path the arm took (the states on the wire,
    // read independently of the recording).
    let traj = dir.path().join("taken.csv");
    assert_eq!(
        dmp(&lib, &["rollout", "taken", "--out", traj.to_str().unwrap()]).0,
        0
    );
    let (_, roll) = read_csv(&traj);
    // The recording's first state, from the span from-run reports
    // ("... from N rows (T0..T1 s) ..."), by the arm's time.
    let t0: f64 = stored
        .split(" rows (")
        .nth(1)
        .and_then(|r| r.split("..").next())
        .and_then(|t| t.parse().ok())
        .expect("the span in the output");
    // Each state on the wire against the rollout row of its time (a test's
    // subscriber, like the logger, may lose a state on a loaded machine).
    let mut matched = 0usize;
    let mut worst = 0.0f64;
    let mut sq = 0.0f64;
    let mut pushed = 0.0f64;
    let nominal = read_csv(&dir.path().join("there.csv")).1;
    for s in states
        .iter()
        .filter(|s| s.robot_mode() == Some(RobotMode::Running))
    {
        let k = ((s.sim_time - t0) / 0.004).round();
        if k < 0.0 || k as usize >= roll.len() {
            continue;
        }
        let r = &roll[k as usize];
        matched += 1;
        for j in 0..7 {
            worst = worst.max((r[j] - s.q[j]).abs());
            sq += (r[j] - s.q[j]).powi(2);
        }
        // How far the push took the arm off the nominal path (the distance
        // in joints 0 and 2 to the nearest point of the reach).
        pushed = pushed.max(
            nominal
                .iter()
                .map(|n| (s.q[2] - n[2]).abs() + (s.q[0] - n[0]).abs())
                .fold(f64::MAX, f64::min),
        );
    }
    println!(
        "{matched} states on the wire matched to the {} rows of the rollout",
        roll.len()
    );
    assert!(
        matched * 100 >= roll.len() * 95,
        "{matched} of {}",
        roll.len()
    );
    let rms = (sq / (7 * matched) as f64).sqrt();
    println!(
        "recorded run: |rollout - q| max {worst:.2e} rad, rms {rms:.2e} rad; the push took the arm up to {pushed:.3} rad off the nominal path"
    );
    assert!(pushed > 0.05, "the perturbation changed the path: {pushed}");
    // Measured: max 1.9e-2 rad, rms 1.6e-3 rad (the same in each run of this test so far).
    assert!(worst < 0.025, "{worst}");
    assert!(rms < 5e-3, "{rms}");
    // The original is untouched, and removing it leaves the child saying so.
    assert_eq!(dmp(&lib, &["rm", "reach"]).0, 0);
    let (_, out, _) = dmp(&lib, &["show", "taken"]);
    assert!(out.contains("reach: the parent is gone"), "{out}");
}
