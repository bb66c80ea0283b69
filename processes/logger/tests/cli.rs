//! The logger binary refuses bad usage with exit status 2 and a message.

use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_snapcell-logger");

#[test]
fn unknown_option_is_a_usage_error() {
    let out = Command::new(BIN).arg("--frobnicate").output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown option '--frobnicate'"));
}

#[test]
fn a_missing_config_names_the_file() {
    let out = Command::new(BIN)
        .args(["--config", "/nonexistent/cell.toml"])
        .env_remove("SNAPCELL_CONFIG_TOML")
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("/nonexistent/cell.toml") && err.contains("cannot read"),
        "{err}"
    );
}
