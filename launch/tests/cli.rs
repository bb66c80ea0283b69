//! The `snapcell` command line: config checking, usage errors, the
//! built-in default cell and the built-in processes.

use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_snapcell");
const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/cell.toml");

/// Exit status 0, or the command's stderr in the failure.
fn assert_succeeded(out: &Output) {
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn check_accepts_the_shipped_config_and_prints_the_start_order() {
    let out = Command::new(BIN).args(["check", CONFIG]).output().unwrap();
    assert_succeeded(&out);
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("controller -> dmp -> robot-io -> classifier -> logger"),
        "{s}"
    );
}

#[test]
fn usage_errors_exit_2() {
    let out = Command::new(BIN)
        .args(["up", "--duration", "ten"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("'ten' is not a duration"));
    let out = Command::new(BIN).args(["fly"]).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let out = Command::new(BIN)
        .args(["status", "--instance", "No Spaces"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn ctl_takes_negative_numbers_and_refuses_a_line_longer_than_a_request() {
    // No cell of this instance runs: a parsed command fails to connect
    // (exit 1), where a usage error would be exit 2.
    let out = Command::new(BIN)
        .args([
            "ctl",
            "--instance",
            "t-no-such-cell",
            "perturb",
            "move",
            "-0.5",
            "1",
            "3",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(!err.contains("unexpected argument"), "{err}");
    let long = "f".repeat(300);
    let out = Command::new(BIN)
        .args(["ctl", "--instance", "t-no-such-cell", "restart", &long])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("the command is 308 bytes long, out of range 1..=256 bytes"),
        "{err}"
    );
}

#[test]
fn a_six_joint_config_is_accepted() {
    let text = std::fs::read_to_string(CONFIG)
        .unwrap()
        .replace("joints = 7", "joints = 6")
        .replace(
            "initial_position = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7]",
            "initial_position = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3]",
        )
        .replace(
            "[-2.9, -2.9, -2.9, -2.9, -2.9, -2.9, -2.9]",
            "[-2.9, -2.9, -2.9, -2.9, -2.9, -2.9]",
        )
        .replace(
            "[2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9]",
            "[2.9, 2.9, 2.9, 2.9, 2.9, 2.9]",
        );
    let dir = std::env::temp_dir().join(format!("snapcell-6j-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("six.toml");
    std::fs::write(&path, text).unwrap();
    let out = Command::new(BIN).arg("check").arg(&path).output().unwrap();
    assert_succeeded(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("6 joints"));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn sim_paper2_writes_csv_json_and_the_figure() {
    let dir = std::env::temp_dir().join(format!("snapcell-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (csv, json, svg) = (dir.join("run.csv"), dir.join("s.json"), dir.join("run.svg"));
    let out = Command::new(BIN)
        .args([
            "sim",
            "paper2",
            "--controller",
            "twodof",
            "--perturbation",
            "stop",
            "--noise",
        ])
        .arg("--out")
        .arg(&csv)
        .arg("--json")
        .arg(&json)
        .arg("--plot")
        .arg(&svg)
        .output()
        .unwrap();
    assert_succeeded(&out);
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        "t,y_a,y_c,y_u,ydd_r,ydd_c,ydd_u,e,tau_a,y_m"
    );
    assert_eq!(lines.count(), 2100);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(s["diverged"], false);
    assert!(s["peak_abs_ydd_r"].as_f64().unwrap() <= 20.0);
    assert!(s["final_abs_error"].as_f64().unwrap() <= 5e-3);
    assert!(s["max_tau_ratio"].as_f64().unwrap() > 50.0);
    assert!(std::fs::read_to_string(&svg).unwrap().starts_with("<svg"));

    let out = Command::new(BIN)
        .args([
            "sim",
            "paper2",
            "--controller",
            "baseline",
            "--noise",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&out.stdout).contains("DIVERGED"));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(s["diverged"], true);

    for bad in [
        vec!["sim", "paper3"],
        vec!["sim", "paper2", "--controller", "pid"],
        vec!["sim", "paper2", "--perturbation", "shake"],
        vec!["sim"],
    ] {
        let out = Command::new(BIN).args(&bad).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
    }
    let _ = std::fs::remove_dir_all(dir);
}

/// The built-in default cell: `snapcell config default` prints it, byte
/// for byte the shipped config/cell.toml.
#[test]
fn config_default_is_the_shipped_config() {
    let out = Command::new(BIN)
        .args(["config", "default"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(0));
    assert_eq!(out.stdout, std::fs::read(CONFIG).unwrap());
}

#[test]
fn check_without_a_config_checks_the_built_in_default_from_any_folder() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(BIN)
        .arg("check")
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert_succeeded(&out);
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("built-in default cell") && s.contains("controller -> dmp -> robot-io"),
        "{s}"
    );
}

#[test]
fn the_process_subcommand_knows_the_roles_and_hands_the_rest_to_the_program() {
    let out = Command::new(BIN)
        .args(["process", "bogus"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid value 'bogus'"));
    // The program parses its own arguments, hyphens and all.
    for role in ["robot-io", "dmp", "controller", "classifier", "logger"] {
        let out = Command::new(BIN)
            .args(["process", role, "--frobnicate"])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{role}: {err}");
        assert!(
            err.contains(&format!("{role}: error: unknown option '--frobnicate'")),
            "{err}"
        );
        let out = Command::new(BIN)
            .args(["process", role, "--config", "/nonexistent/cell.toml"])
            .env_remove("SNAPCELL_CONFIG_TOML")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{role}: {err}");
        assert!(err.contains("/nonexistent/cell.toml"), "{err}");
    }
}

/// Runs `exe up --duration 3s --report r.json` in `dir` with a PATH
/// without the build's folders and no $SNAPCELL_BIN_DIR: the cell must
/// start its processes from the one executable alone.
fn up_alone(exe: &std::path::Path, dir: &std::path::Path, tag: &str) {
    let instance = format!("cli-{tag}-{}", std::process::id());
    let out = Command::new(exe)
        .args([
            "up",
            "--duration",
            "3s",
            "--report",
            "r.json",
            "--instance",
            &instance,
        ])
        .current_dir(dir)
        .env("PATH", "/usr/local/bin:/usr/bin:/bin")
        .env_remove("SNAPCELL_BIN_DIR")
        .env_remove("SNAPCELL_CONFIG_TOML")
        .output()
        .unwrap();
    assert_succeeded(&out);
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("r.json")).unwrap()).unwrap();
    assert_eq!(report["ok"], true, "{report}");
    assert!(report["cycles"].as_u64().unwrap() > 0, "{report}");
}

#[test]
fn up_without_a_config_runs_the_built_in_default_cell_from_any_folder() {
    let dir = tempfile::tempdir().unwrap();
    up_alone(std::path::Path::new(BIN), dir.path(), "builtin");
}

/// What `cargo install --path launch` gives: the `snapcell` executable
/// alone, in a folder of its own.
#[test]
fn the_snapcell_executable_alone_runs_the_default_cell() {
    let dir = tempfile::tempdir().unwrap();
    let exe = dir.path().join("snapcell");
    std::fs::copy(BIN, &exe).unwrap();
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    up_alone(&exe, dir.path(), "alone");
}
