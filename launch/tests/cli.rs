//! The `snapcell` command line: config checking and usage errors.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_snapcell");
const CONFIG: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/cell.toml");

#[test]
fn check_accepts_the_shipped_config_and_prints_the_start_order() {
    let out = Command::new(BIN).args(["check", CONFIG]).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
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
fn a_six_joint_config_is_accepted() {
    let text = std::fs::read_to_string(CONFIG)
        .unwrap()
        .replace("joints = 7", "joints = 6")
        .replace(
            "initial_position = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7]",
            "initial_position = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3]",
        );
    let dir = std::env::temp_dir().join(format!("snapcell-6j-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("six.toml");
    std::fs::write(&path, text).unwrap();
    let out = Command::new(BIN).arg("check").arg(&path).output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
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
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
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
