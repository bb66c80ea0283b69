//! The shipped configs parse, and the bad configs of the end-to-end table
//! (`tests/runtime_core.rs`) are refused by the config itself with the keys
//! that table expects.

use std::path::{Path, PathBuf};

use cell_config::{CellConfig, DmpMode, Role};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn default_text() -> String {
    std::fs::read_to_string(root().join("config/cell.toml")).unwrap()
}

#[test]
fn every_shipped_config_parses_and_round_trips() {
    let mut files = vec![root().join("config/cell.toml")];
    for e in std::fs::read_dir(root().join("config/scenarios")).unwrap() {
        files.push(e.unwrap().path());
    }
    assert!(files.len() >= 4, "{files:?}");
    for f in &files {
        let c = CellConfig::load(f).unwrap_or_else(|e| panic!("{e}"));
        let again = CellConfig::parse(&c.to_toml(), "again").unwrap();
        assert_eq!(again, c, "{}", f.display());
    }
    let c = CellConfig::load(&root().join("config/cell.toml")).unwrap();
    for role in Role::BUILT_IN {
        let (name, p) = c.process_with_role(role).unwrap();
        assert_eq!(name, role.as_str());
        assert!(
            p.binary.is_none(),
            "the shipped cell runs the built-in programs"
        );
    }
    let reach = CellConfig::load(&root().join("config/scenarios/reach7.toml")).unwrap();
    assert_eq!(reach.dmp.mode, DmpMode::Tasks);
}

#[test]
fn a_custom_process_with_a_binary_and_no_role_parses() {
    let text = format!(
        "{}\n[processes.torque-monitor]\nbinary = \"x/torque_monitor\"\ndepends_on = [\"robot-io\"]\n",
        default_text()
    );
    let c = CellConfig::parse(&text, "t.toml").unwrap();
    assert_eq!(c.processes["torque-monitor"].role, Role::Custom);
}

#[test]
fn the_end_to_end_table_of_bad_configs_names_the_same_keys() {
    let base = default_text();
    let e = CellConfig::parse("[cell\nrate_hz = 250", "malformed.toml").unwrap_err();
    assert!(e.to_string().contains("malformed.toml"), "{e}");
    // (fragment, replacement, what the message names); the unknown binary
    // of that table is the launcher's to find, not the config's.
    for (old, new, names) in [
        (
            "hold_cycles = 5",
            "hold_cycles = 5\nhold_cylces = 4",
            "cell.hold_cylces",
        ),
        ("rate_hz = 250", "rate_hz = 0", "cell.rate_hz"),
        (
            "command_budget_us = 2000",
            "command_budget_us = 5000",
            "cell.command_budget_us",
        ),
        ("joints = 7", "joints = 9", "robot.joints"),
        (
            "restart = \"on-failure\"",
            "restart = \"sometimes\"",
            "processes.classifier.restart",
        ),
        (
            "depends_on = [\"controller\", \"dmp\"]",
            "depends_on = [\"controller\", \"dmp\", \"logger\"]",
            "dependency cycle",
        ),
        ("busy_poll = false", "busy_poll = true", "cell.busy_poll"),
        (
            "mode = \"hold\"",
            "mode = \"hold\"\nalpha_e = 500.0",
            "dmp.alpha_e",
        ),
        (
            "backoff_ms = 50",
            "backoff_ms = 0",
            "processes.controller.backoff_ms",
        ),
        (
            "position_min = [-2.9, -2.9, -2.9, -2.9,",
            "position_min = [-2.9, -2.9, -2.9, -1.0,",
            "robot.initial_position[3]",
        ),
        (
            "position_max = [2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9]",
            "position_max = [2.9, 2.9]",
            "robot.position_max",
        ),
    ] {
        assert!(base.contains(old), "{old}");
        let text = base.replacen(old, new, 1);
        let e = CellConfig::parse(&text, "bad.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bad.toml") && e.contains(names), "{names}: {e}");
    }
}
