//! The logger's MCAP recordings, read back by an independent reader
//! (Foxglove's Python `mcap` package, `tests/read_mcap.py`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use shared_types::JointState;
use shared_types::services::JOINT_STATE;
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);

/// Runs the independent reader on `file`; its JSON summary.
fn read_mcap(file: &Path, lenient: bool) -> serde_json::Value {
    let mut cmd = std::process::Command::new("python3");
    cmd.arg(repo_file("tests/read_mcap.py"));
    if lenient {
        cmd.arg("--lenient");
    }
    let out = cmd.arg(file).output().expect("python3 runs");
    assert!(
        out.status.success(),
        "read_mcap.py {}: {}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the reader prints JSON")
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

fn recording_config(dir: &Path, extra: &[(&str, &str)]) -> String {
    let directory = format!("[logger]\ndirectory = \"{}\"\n", dir.display());
    let mut edits = vec![
        ("mode = \"hold\"", "mode = \"sine\""),
        ("[logger]\n", directory.as_str()),
    ];
    edits.extend_from_slice(extra);
    config_with(&edits)
}

/// The recorded joint states, each exactly as published: every state the
/// test saw on the wire within the recording's window is in it, bit for
/// bit, with no gap; log times are the states' own stamps on the wall clock.
fn assert_states_match(msgs: &[serde_json::Value], wire: &[JointState]) -> (u64, u64) {
    let seq = |m: &serde_json::Value| m["seq"].as_u64().unwrap();
    let (first, last) = (seq(&msgs[0]), seq(msgs.last().unwrap()));
    assert_eq!(
        last - first + 1,
        msgs.len() as u64,
        "states {first}..={last} recorded without a gap"
    );
    let f = |v: &serde_json::Value| -> Vec<f64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect()
    };
    let mut compared = 0;
    for m in msgs.windows(2) {
        let (a, b) = (&m[0], &m[1]);
        let dt_log = b["_log_time"].as_u64().unwrap() - a["_log_time"].as_u64().unwrap();
        let dt_stamp = b["stamp_ns"].as_u64().unwrap() - a["stamp_ns"].as_u64().unwrap();
        assert_eq!(dt_log, dt_stamp, "log time is the state's stamp");
    }
    for m in msgs {
        let Some(s) = wire.iter().find(|s| s.seq == seq(m)) else {
            continue;
        };
        let n = s.n_joints as usize;
        assert_eq!(m["stamp_ns"].as_u64().unwrap(), s.stamp_ns);
        assert_eq!(f(&m["q"]), s.q[..n].to_vec(), "q of state {}", s.seq);
        assert_eq!(f(&m["qd"]), s.qd[..n].to_vec());
        assert_eq!(f(&m["tau"]), s.tau[..n].to_vec());
        assert_eq!(
            m["mode"].as_str().unwrap(),
            s.robot_mode().unwrap().to_string()
        );
        compared += 1;
    }
    assert!(
        compared as usize + 2 >= msgs.len(),
        "the test saw the recorded states ({compared} of {})",
        msgs.len()
    );
    (first, last)
}

#[test]
fn every_topic_is_recorded_to_an_mcap_file_an_independent_reader_opens() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let inst = unique_instance("mcap");
    let wire = Recorder::<JointState>::start(&inst, JOINT_STATE);
    // Heartbeats every 2 s: the logger drains at its own pace (500 states
    // between heartbeats would overflow its 256-sample buffers).
    let slow_heartbeats = [
        ("heartbeat_ms = 100", "heartbeat_ms = 2000"),
        ("stall_timeout_ms = 1000", "stall_timeout_ms = 5000"),
    ];
    let config = recording_config(&rec, &slow_heartbeats);
    let mut cell = Cell::start(&inst, &config, Some("4s"));
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let wire = wire.finish();
    let report = cell.report();

    // One finished file, named for the instance; nothing half-written.
    let found = files(&rec);
    assert_eq!(found.len(), 1, "{found:?}");
    let name = found[0].file_name().unwrap().to_string_lossy().to_string();
    assert!(
        name.starts_with(&format!("{inst}-")) && name.ends_with(".mcap"),
        "{name}"
    );
    let d = read_mcap(&found[0], false);

    let meta = &d["metadata"]["snapcell"];
    assert_eq!(meta["instance"], inst.as_str());
    assert_eq!(meta["joints"], "7");
    assert!(
        meta["config_toml"]
            .as_str()
            .unwrap()
            .contains("rate_hz = 250")
    );
    for (topic, schema, key) in [
        ("/joint_state", "snapcell.JointState", "q"),
        ("/motion_reference", "snapcell.MotionReference", "ydd"),
        ("/joint_command", "snapcell.JointCommand", "qdd"),
        ("/snap_detection", "snapcell.SnapDetection", "probability"),
    ] {
        let ch = &d["channels"][topic];
        assert_eq!(ch["schema"], schema, "{topic}");
        assert_eq!(ch["schema_encoding"], "jsonschema");
        assert_eq!(ch["message_encoding"], "json");
        assert!(
            ch["schema_keys"]
                .as_array()
                .unwrap()
                .iter()
                .any(|k| k == key),
            "{topic}: {ch}"
        );
        // the summary's count is the number of messages read
        assert_eq!(
            d["statistics"]["channel_message_counts"][topic].as_u64(),
            Some(d["messages"][topic].as_array().unwrap().len() as u64)
        );
    }

    let states = d["messages"]["/joint_state"].as_array().unwrap();
    let (first, last) = assert_states_match(states, &wire);
    // The logger starts after robot-io and stops before it: all but the
    // first and last moments of the run (4 s = 1000 cycles).
    assert!(
        states.len() >= 800,
        "{} of {} cycles",
        states.len(),
        report.cycles
    );
    // Every state recorded while the cell ran was answered by a recorded
    // reference and command (while it starts, a state may go unanswered).
    let running: Vec<u64> = states
        .iter()
        .filter(|m| m["mode"] == "running")
        .map(|m| m["seq"].as_u64().unwrap())
        .filter(|&s| s > first && s < last)
        .collect();
    assert!(running.len() >= 750, "{} running states", running.len());
    for topic in ["/motion_reference", "/joint_command"] {
        let answered: std::collections::BTreeSet<u64> = d["messages"][topic]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m["state_seq"].as_u64().unwrap())
            .collect();
        let missing: Vec<&u64> = running.iter().filter(|s| !answered.contains(s)).collect();
        assert!(missing.is_empty(), "{topic}: no answer to {missing:?}");
    }
    let logger = report
        .processes
        .iter()
        .find(|p| p.name == "logger")
        .unwrap();
    assert_eq!(logger.faults, 0);
}

#[test]
fn a_killed_logger_leaves_a_readable_part_file_and_its_successor_records_on() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let inst = unique_instance("mcap-kill");
    let wire = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &recording_config(&rec, &[]), Some("5s"));
    cell.wait_running(Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(2000));
    signal(cell.pid_of("logger"), libc::SIGKILL);
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let wire = wire.finish();
    let report = cell.report();
    let logger = report
        .processes
        .iter()
        .find(|p| p.name == "logger")
        .unwrap();
    assert_eq!(logger.restarts, 1, "{:?}", report.events);
    cell.assert_no_misses(&report);

    let found = files(&rec);
    assert_eq!(found.len(), 2, "{found:?}");
    let part: Vec<&PathBuf> = found
        .iter()
        .filter(|p| p.to_string_lossy().ends_with(".mcap.part"))
        .collect();
    let done: Vec<&PathBuf> = found
        .iter()
        .filter(|p| p.to_string_lossy().ends_with(".mcap"))
        .collect();
    assert_eq!((part.len(), done.len()), (1, 1), "{found:?}");

    // The killed logger's file: every checkpointed chunk, readable without
    // a summary, the states exact and without a gap.
    let crashed = read_mcap(part[0], true);
    let before = crashed["messages"]["/joint_state"].as_array().unwrap();
    assert!(
        before.len() >= 250,
        "{} states before the kill",
        before.len()
    );
    let (_, last_before) = assert_states_match(before, &wire);
    let torn = &crashed["torn"];
    assert!(torn.is_null() || torn == "EndOfFile", "{torn}");
    // ... and the one of its successor, finished at the shutdown.
    let after = read_mcap(done[0], false);
    let states = after["messages"]["/joint_state"].as_array().unwrap();
    let (first_after, _) = assert_states_match(states, &wire);
    // Lost: what came after the last checkpoint (a tenth of a second), the
    // restart's back-off and start-up; not the seconds of an unclosed chunk.
    assert!(first_after > last_before);
    assert!(
        first_after - last_before < 200,
        "states {last_before}..{first_after} lost around the kill"
    );
    assert!(
        states.len() >= 250,
        "{} states after the restart",
        states.len()
    );
}
