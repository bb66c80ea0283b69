//! The logger's MCAP recordings, read back by an independent reader
//! (Foxglove's Python `mcap` package, `tests/read_mcap.py`).

use std::path::{Path, PathBuf};
use std::time::Duration;

use shared_types::JointState;
use shared_types::services::JOINT_STATE;
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);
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

/// The four per-topic counts `KEY=a/b/c/d` of the logger's status line
/// (state/reference/command/detection).
fn counts(detail: &str, key: &str) -> [u64; 4] {
    let field = detail
        .split_whitespace()
        .find_map(|f| f.strip_prefix(&format!("{key}=")))
        .unwrap_or_else(|| panic!("no '{key}=' in '{detail}'"));
    let v: Vec<u64> = field.split('/').map(|x| x.parse().unwrap()).collect();
    assert_eq!(v.len(), 4, "{detail}");
    [v[0], v[1], v[2], v[3]]
}

fn logger_report(report: &supervisor::report::RunReport) -> &supervisor::report::ProcessReport {
    report
        .processes
        .iter()
        .find(|p| p.name == "logger")
        .expect("a logger")
}

/// No gap in the states the logger received (its subscriber's buffer never
/// overflowed). The answers' gaps (`state_seq` of references, commands,
/// detections) may also be states nobody answered — one per miss at most.
fn assert_no_drops(detail: &str, report: &supervisor::report::RunReport) {
    let drop = counts(detail, "drop");
    assert_eq!(drop[0], 0, "states dropped: {detail}");
    let misses = report.misses_judged.excused + report.misses_judged.unexcused;
    for (i, d) in drop.iter().enumerate().skip(1) {
        assert!(
            *d <= misses,
            "topic {i}: {d} dropped, {misses} misses: {detail}"
        );
    }
}

fn seqs(msgs: &[serde_json::Value]) -> Vec<u64> {
    msgs.iter().map(|m| m["seq"].as_u64().unwrap()).collect()
}

/// Each sync of the recording takes a second (injected): the writer
/// thread waits, the drain thread does not. With the sync on the drain
/// thread (as before; tried by sleeping there) this test fails: the
/// heartbeats come 1.1 s apart against a 1 s stall timeout and the logger
/// is reported unresponsive. 300 ms syncs (the example) stay
/// within both the stall timeout and the 256-sample buffers, so they could
/// not tell the two designs apart.
#[test]
fn a_slow_sync_costs_no_sample_and_never_makes_the_logger_look_hung() {
    const DELAY_MS: u64 = 1000;
    const RUN_S: u64 = 6;
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let inst = unique_instance("mcap-slow");
    let wire = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let config = recording_config(&rec, &[]);
    let delay = DELAY_MS.to_string();
    let mut cell = Cell::start_with_env(
        &inst,
        &config,
        Some(&format!("{RUN_S}s")),
        &[("SNAPCELL_LOGGER_SYNC_DELAY_MS", delay.as_str())],
    );
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let wire = wire.finish();
    let report = cell.report();
    cell.assert_no_misses(&report);
    let logger = logger_report(&report);
    println!("logger: {}", logger.detail);
    assert_eq!(logger.unresponsive, 0, "{:?}", report.events);
    assert_eq!(
        (logger.restarts, logger.faults),
        (0, 0),
        "{:?}",
        report.events
    );
    // Nothing dropped at the subscribers, at the writer's channel, or lost.
    assert_no_drops(&logger.detail, &report);
    for key in ["busy", "lost"] {
        assert_eq!(
            counts(&logger.detail, key),
            [0; 4],
            "{key}: {}",
            logger.detail
        );
    }
    let rx = counts(&logger.detail, "rx");

    let found = files(&rec);
    assert_eq!(found.len(), 1, "{found:?}");
    let d = read_mcap(&found[0], false);
    let states = d["messages"]["/joint_state"].as_array().unwrap();
    let (first, last) = assert_states_match(states, &wire);
    // Every state the logger received is in the file, and it received
    // every state from the start of the run until it stopped.
    assert_eq!(states.len() as u64, rx[0], "{}", logger.detail);
    for (i, topic) in mcap_topics().iter().enumerate() {
        let n = d["messages"][topic].as_array().map_or(0, Vec::len) as u64;
        assert_eq!(n, rx[i], "{topic}: {}", logger.detail);
    }
    println!(
        "states {first}..={last} recorded; robot-io: {} cycles ({} running); chunks {}",
        report.cycles, report.running_cycles, d["statistics"]["chunk_count"]
    );
    // The logger starts after robot-io (whose idle states before it
    // subscribed are not recorded) and stops before it; the run itself is
    // all there: every state robot-io counted as a running cycle, but for
    // at most the last drain's worth (25 states at 250 Hz; robot-io counts
    // the state that starts the run apart, so one more may be recorded).
    let running = states.iter().filter(|m| m["mode"] == "running").count() as u64;
    assert!(
        running.abs_diff(report.running_cycles) <= 25,
        "{running} running states recorded, robot-io ran {} cycles",
        report.running_cycles
    );
    assert!(last <= report.cycles);
    // The delay did act: one chunk per checkpoint, and a checkpoint per
    // sync, so at most one per second of the run (and the last).
    let chunks = d["statistics"]["chunk_count"].as_u64().unwrap();
    assert!(
        chunks <= RUN_S * 1000 / DELAY_MS + 3,
        "{chunks} chunks: the syncs were not slow"
    );
}

fn mcap_topics() -> [&'static str; 4] {
    [
        "/joint_state",
        "/motion_reference",
        "/joint_command",
        "/snap_detection",
    ]
}

/// A tmpfs of `size` mounted at a fresh folder, unmounted when dropped
/// (whatever the test's outcome).
struct Tmpfs {
    dir: PathBuf,
    _parent: tempfile::TempDir,
}

impl Tmpfs {
    fn mount(size: &str) -> Result<Self, String> {
        let parent = tempfile::tempdir().map_err(|e| e.to_string())?;
        let dir = parent.path().join("disk");
        std::fs::create_dir(&dir).map_err(|e| e.to_string())?;
        let out = std::process::Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&dir)
            .output()
            .map_err(|e| format!("cannot run mount: {e}"))?;
        if !out.status.success() {
            return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
        }
        Ok(Self {
            dir,
            _parent: parent,
        })
    }

    fn free_bytes(&self) -> u64 {
        use std::os::unix::ffi::OsStrExt;
        let c = std::ffi::CString::new(self.dir.as_os_str().as_bytes()).unwrap();
        // SAFETY: a zeroed statvfs is a valid out-parameter.
        let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
        assert_eq!(unsafe { libc::statvfs(c.as_ptr(), &mut st) }, 0);
        st.f_bavail as u64 * st.f_frsize as u64
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let ok = std::process::Command::new("umount")
            .arg(&self.dir)
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            // Busy (a process still holds a file): detach it now, the
            // kernel frees it when the last user is gone.
            let _ = std::process::Command::new("umount")
                .arg("-l")
                .arg(&self.dir)
                .status();
        }
    }
}

fn status_json(inst: &str) -> serde_json::Value {
    let (code, out, err) = snapcell(&["status", "--json", "--instance", inst], None);
    assert_eq!(code, 0, "status --json: {err}");
    serde_json::from_str(&out).expect("status --json prints JSON")
}

fn logger_view(status: &serde_json::Value) -> &serde_json::Value {
    status["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "logger")
        .expect("a logger")
}

#[test]
fn a_full_disk_is_reported_the_cell_runs_on_and_recording_resumes_in_a_new_part() {
    // Declared before the cell: dropped after it, when the processes that
    // write to it are gone.
    let disk = match Tmpfs::mount("2m") {
        Ok(d) => d,
        Err(why) => {
            println!("skipped: cannot mount a tmpfs ({why}); this test needs root");
            return;
        }
    };
    // Leaves the recording ~256 KiB: full within seconds.
    let filler = disk.dir.join("filler");
    let room = 256 * 1024;
    std::fs::write(&filler, vec![7u8; (disk.free_bytes() - room) as usize]).unwrap();
    let rec = disk.dir.join("rec");
    let inst = unique_instance("mcap-full");
    let wire = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &recording_config(&rec, &[]), None);
    cell.wait_running(Duration::from_secs(20));

    // The disk fills: the logger says so and runs on, so does the cell.
    let p = cell.wait_process(
        "logger",
        Duration::from_secs(40),
        "disk full reported",
        |p| p.detail.as_str().starts_with("disk-full"),
    );
    println!("full: {}", p.detail.as_str());
    let s = status_json(&inst);
    assert_eq!(s["mode"], "running", "{s}");
    let view = logger_view(&s);
    assert_eq!(view["state"], "running", "{view}");
    assert!(
        view["detail"]
            .as_str()
            .unwrap()
            .starts_with("disk-full part=1"),
        "{view}"
    );
    assert!(view["faults"].as_u64().unwrap() >= 1, "{view}");
    // While it is full, what arrives is counted as lost.
    let lost_then = counts(p.detail.as_str(), "lost");
    std::thread::sleep(Duration::from_millis(1500));
    let p = cell.process("logger");
    assert!(
        p.detail.as_str().starts_with("disk-full"),
        "{}",
        p.detail.as_str()
    );
    let lost_now = counts(p.detail.as_str(), "lost");
    assert!(
        lost_now[0] >= lost_then[0] + 250,
        "{lost_then:?} -> {lost_now:?}"
    );

    // The first part: closed at its last checkpoint with a valid end.
    let found = files(&rec);
    assert_eq!(found.len(), 1, "{found:?}");
    let part1 = found[0].clone();
    assert!(part1.to_string_lossy().ends_with(".mcap"), "{found:?}");
    let d1 = read_mcap(&part1, false);
    assert!(d1["torn"].is_null());
    let states1 = d1["messages"]["/joint_state"].as_array().unwrap().clone();
    assert_eq!(
        d1["statistics"]["channel_message_counts"]["/joint_state"].as_u64(),
        Some(states1.len() as u64)
    );
    assert!(
        states1.len() > 100,
        "{} states before the disk was full",
        states1.len()
    );

    // Space again: recording resumes in part 2 within a probe or two.
    std::fs::remove_file(&filler).unwrap();
    let p = cell.wait_process("logger", Duration::from_secs(10), "recording again", |p| {
        p.detail.as_str().starts_with("recording part=2")
    });
    println!("resumed: {}", p.detail.as_str());
    std::thread::sleep(Duration::from_millis(2000));
    let (code, _, err) = snapcell(&["ctl", "--instance", &inst, "stop"], None);
    assert_eq!(code, 0, "ctl stop: {err}");
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let wire = wire.finish();
    for l in cell.stderr().lines().filter(|l| {
        ["disk full", "closed at", "space again", "recording:"]
            .iter()
            .any(|k| l.contains(k))
    }) {
        println!("log: {l}");
    }
    let report = cell.report();
    cell.assert_no_misses(&report);
    let logger = logger_report(&report);
    println!("logger: {}", logger.detail);
    assert_eq!(logger.restarts, 0, "{:?}", report.events);
    let events: Vec<String> = report
        .events
        .iter()
        .filter(|e| e.process == "logger")
        .map(|e| e.what.clone())
        .collect();
    assert!(
        events
            .iter()
            .any(|e| e.starts_with("running in a fault: disk-full")),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|e| e.starts_with("fault cleared: recording part=2")),
        "{events:?}"
    );
    assert!(logger.detail.contains(" full=1"), "{}", logger.detail);
    assert_no_drops(&logger.detail, &report);
    assert_eq!(counts(&logger.detail, "busy"), [0; 4], "{}", logger.detail);
    let lost = counts(&logger.detail, "lost");

    let found = files(&rec);
    assert_eq!(found.len(), 2, "{found:?}");
    let part2 = found
        .iter()
        .find(|f| f.to_string_lossy().ends_with("-part2.mcap"))
        .unwrap_or_else(|| panic!("no part2 in {found:?}"));
    assert_eq!(
        part2.file_name().unwrap().to_string_lossy(),
        format!(
            "{}-part2.mcap",
            part1.file_stem().unwrap().to_string_lossy()
        )
    );
    let d2 = read_mcap(part2, false);
    let states2 = d2["messages"]["/joint_state"].as_array().unwrap();
    assert!(
        states2.len() > 250,
        "{} states after space returned",
        states2.len()
    );
    let (_, last1) = assert_states_match(&states1, &wire);
    let (first2, _) = assert_states_match(states2, &wire);
    // The states between the parts are exactly the ones counted as lost.
    assert_eq!(first2 - last1 - 1, lost[0], "{}", logger.detail);
    assert_eq!(
        states1.len() as u64 + states2.len() as u64 + lost[0],
        counts(&logger.detail, "rx")[0],
        "every state received is recorded or counted lost"
    );
    let all: Vec<u64> = seqs(&states1).into_iter().chain(seqs(states2)).collect();
    assert!(all.windows(2).all(|w| w[0] < w[1]), "in order");
}

/// Part files a few seconds long: each finished with its summary, and
/// together every sample of the run, in order.
#[test]
fn small_parts_are_each_readable_and_together_hold_every_sample_in_order() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let inst = unique_instance("mcap-parts");
    let wire = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let config = recording_config(&rec, &[("part_max_s = 600", "part_max_s = 1")]);
    let mut cell = Cell::start(&inst, &config, Some("5s"));
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let wire = wire.finish();
    let report = cell.report();
    cell.assert_no_misses(&report);
    let logger = logger_report(&report);
    println!("logger: {}", logger.detail);
    assert_eq!(logger.faults, 0, "{:?}", report.events);
    assert_no_drops(&logger.detail, &report);
    for key in ["busy", "lost"] {
        assert_eq!(
            counts(&logger.detail, key),
            [0; 4],
            "{key}: {}",
            logger.detail
        );
    }
    let rx = counts(&logger.detail, "rx");

    let mut found = files(&rec);
    let n = found.len();
    assert!(n >= 4, "{found:?}");
    // By part number: NAME.mcap, NAME-part2.mcap, ...
    let part_no = |p: &PathBuf| {
        let name = p.file_stem().unwrap().to_string_lossy().to_string();
        name.rsplit_once("-part")
            .and_then(|(_, k)| k.parse::<u32>().ok())
            .unwrap_or(1)
    };
    found.sort_by_key(part_no);
    assert_eq!(
        found.iter().map(part_no).collect::<Vec<u32>>(),
        (1..=n as u32).collect::<Vec<u32>>()
    );
    let mut totals = [0u64; 4];
    let mut all: Vec<serde_json::Value> = Vec::new();
    let mut answered: Vec<u64> = Vec::new();
    for f in &found {
        assert!(f.to_string_lossy().ends_with(".mcap"), "{f:?} finished");
        let d = read_mcap(f, false);
        assert_eq!(d["metadata"]["snapcell"]["instance"], inst.as_str());
        for (i, topic) in mcap_topics().iter().enumerate() {
            let msgs = d["messages"][topic].as_array().cloned().unwrap_or_default();
            assert_eq!(
                d["statistics"]["channel_message_counts"][topic]
                    .as_u64()
                    .unwrap_or(0),
                msgs.len() as u64,
                "{f:?} {topic}"
            );
            totals[i] += msgs.len() as u64;
        }
        all.extend(
            d["messages"]["/joint_state"]
                .as_array()
                .unwrap()
                .iter()
                .cloned(),
        );
        answered.extend(
            d["messages"]["/joint_command"]
                .as_array()
                .unwrap()
                .iter()
                .map(|m| m["state_seq"].as_u64().unwrap()),
        );
    }
    // Together: every sample the logger received, the states without a gap
    // across the part boundaries, each topic in order.
    assert_eq!(totals, rx, "{}", logger.detail);
    assert_states_match(&all, &wire);
    assert!(
        answered.windows(2).all(|w| w[0] < w[1]),
        "commands in order"
    );
    assert!(all.len() >= 1000, "{} states", all.len());
}

/// The gaps in a run of sequence numbers: how many are missing between
/// consecutive ones.
fn missing(seqs: &[u64]) -> u64 {
    seqs.windows(2).map(|w| w[1].saturating_sub(w[0] + 1)).sum()
}

/// Issue 10, item 8: a logger stopped for 2 s (500 states at 250 Hz) loses
/// what its 256-sample buffers could not hold; it says how many per topic
/// (states and each kind of answer), and the recording's gaps are exactly
/// that many.
#[test]
fn a_stopped_logger_reports_the_states_its_buffer_could_not_hold_and_the_recording_agrees() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let inst = unique_instance("mcap-stop");
    // A stopped logger is not killed as hung within the 2 s.
    let config = recording_config(
        &rec,
        &[("# hung_timeout_ms = 2000", "hung_timeout_ms = 6000")],
    );
    let mut cell = Cell::start(&inst, &config, Some("7s"));
    cell.wait_running(Duration::from_secs(20));
    std::thread::sleep(Duration::from_secs(2));
    let logger = cell.pid_of("logger");
    signal(logger, libc::SIGSTOP);
    std::thread::sleep(Duration::from_secs(2));
    signal(logger, libc::SIGCONT);
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let report = cell.report();
    cell.assert_no_misses(&report);
    let lr = logger_report(&report);
    assert_eq!(
        lr.restarts, 0,
        "the stopped logger was restarted: {:?}",
        report.events
    );
    // Every topic the logger reads: the states by their own numbers, the
    // answers (references, commands, detections) by the state they answer.
    let detail_drops = counts(&lr.detail, "drop");
    for (t, topic) in mcap_topics().iter().enumerate() {
        let name = topic.trim_start_matches('/');
        let input = lr
            .inputs
            .iter()
            .find(|i| i.topic == name)
            .unwrap_or_else(|| panic!("the logger reports no {name} counts: {:?}", lr.inputs));
        println!("logger: {name} {input:?}");
        // 2 s of states less the 256 its buffer held (less what it had
        // drained of the last 100 ms before the stop, and the timing of the
        // signals).
        assert!(
            (200..=300).contains(&input.dropped),
            "{name}: {} dropped in a 2 s stop with a 256-sample buffer",
            input.dropped
        );
        assert_eq!((input.foreign, input.receive_errors), (0, 0), "{name}");
        // The logger's own account agrees.
        assert_eq!(detail_drops[t], input.dropped, "{name}: {}", lr.detail);
        // The recording's gaps are those drops: every other sample is there.
        let key = if t == 0 { "seq" } else { "state_seq" };
        let mut numbers = Vec::new();
        for f in files(&rec) {
            let d = read_mcap(&f, false);
            numbers.extend(
                d["messages"][*topic]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|m| m[key].as_u64().unwrap()),
            );
        }
        numbers.sort_unstable();
        numbers.dedup();
        assert_eq!(
            missing(&numbers),
            input.dropped,
            "{name}: the recording misses {}, the logger reported {} dropped",
            missing(&numbers),
            input.dropped
        );
    }
    // Nothing failed to leave its publisher meanwhile.
    for p in &report.processes {
        for o in &p.outputs {
            assert_eq!(o.failed, 0, "{}: {o:?}", p.name);
        }
    }
    let robot_io = report
        .processes
        .iter()
        .find(|p| p.name == "robot-io")
        .unwrap();
    let states_sent = robot_io
        .outputs
        .iter()
        .find(|o| o.topic == "joint_state")
        .unwrap_or_else(|| panic!("robot-io reports no joint_state output: {robot_io:?}"));
    assert!(states_sent.sent > 1000, "{states_sent:?}");
}
