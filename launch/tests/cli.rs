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
