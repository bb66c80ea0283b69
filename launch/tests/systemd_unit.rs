//! `deploy/snapcell.service`: the settings the cell needs, and
//! `systemd-analyze verify` finds nothing wrong with it (skipped, saying
//! why, where systemd-analyze is not installed).

use std::path::Path;
use std::process::Command;

fn unit_text() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/snapcell.service");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// The `[Service]` assignments of `key`, comments excluded.
fn values(text: &str, key: &str) -> Vec<String> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| l.split_once('='))
        .filter(|(k, _)| k.trim() == key)
        .map(|(_, v)| v.trim().to_string())
        .collect()
}

#[test]
fn the_unit_has_what_the_cell_needs() {
    let t = unit_text();
    let one = |k: &str| {
        let v = values(&t, k);
        assert_eq!(v.len(), 1, "{k}: {v:?}");
        v[0].clone()
    };
    assert_eq!(
        one("ExecStart"),
        "/usr/local/bin/snapcell up /etc/snapcell/cell.toml"
    );
    assert_eq!(one("KillSignal"), "SIGINT");
    assert_eq!(one("KillMode"), "mixed");
    assert_eq!(one("Restart"), "on-failure");
    assert_eq!(one("RestartPreventExitStatus"), "2");
    assert_eq!(one("StartLimitBurst"), "3");
    assert_eq!(one("StartLimitIntervalSec"), "300");
    assert_eq!(one("LimitRTPRIO"), "99");
    assert_eq!(one("LimitMEMLOCK"), "infinity");
    assert_eq!(one("RemoveIPC"), "no");
    assert_eq!(one("User"), "snapcell");
    assert_eq!(one("AmbientCapabilities"), "CAP_SYS_NICE CAP_IPC_LOCK");
    assert_eq!(one("CPUAffinity"), "0-1");
    // The arm's brake and the ordered stop take seconds, not the default 90 s nor 0.
    let stop: u32 = one("TimeoutStopSec").parse().unwrap();
    assert!((10..=90).contains(&stop), "TimeoutStopSec={stop}");
}

#[test]
fn systemd_analyze_verify_passes() {
    let Ok(version) = Command::new("systemd-analyze").arg("--version").output() else {
        eprintln!(
            "SKIPPED: systemd-analyze is not installed (it comes with systemd; `cargo xtask deps` does not install it); verify by hand as in docs/tuning.md"
        );
        return;
    };
    eprintln!(
        "{}",
        String::from_utf8_lossy(&version.stdout)
            .lines()
            .next()
            .unwrap_or("")
    );
    // verify checks that ExecStart's program exists: point it at the built one.
    let dir = tempfile::tempdir().unwrap();
    let unit = dir.path().join("snapcell.service");
    let text = unit_text().replace("/usr/local/bin/snapcell", env!("CARGO_BIN_EXE_snapcell"));
    std::fs::write(&unit, text).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&unit)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    // It warns about bad lines on stderr with exit status 0: a line naming
    // the unit is a failure too.
    let ours: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("snapcell.service"))
        .collect();
    assert!(
        out.status.success() && ours.is_empty(),
        "systemd-analyze verify: {}\n{stderr}",
        out.status
    );
}

#[test]
fn a_bad_line_is_seen() {
    // The check above would see a typo: systemd-analyze names the line.
    if Command::new("systemd-analyze")
        .arg("--version")
        .output()
        .is_err()
    {
        eprintln!("SKIPPED: systemd-analyze is not installed");
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let unit = dir.path().join("snapcell.service");
    let text = unit_text()
        .replace("/usr/local/bin/snapcell", env!("CARGO_BIN_EXE_snapcell"))
        .replace("KillSignal=SIGINT", "KillSignal=SIGFOO");
    std::fs::write(&unit, text).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&unit)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("snapcell.service") && stderr.contains("SIGFOO"),
        "{}: {stderr}",
        out.status
    );
}
