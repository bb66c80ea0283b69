//! Recordings on command (`snapcell ctl record start NAME` / `record stop`),
//! listed by `snapcell status`, read back by an independent reader
//! (Foxglove's Python `mcap` package, `tests/read_mcap.py`); and `snapcell
//! dataset from-mcap` on a recording the logger's own writer made.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};

use shared_types::{JointState, PressResult, RecordingState, SnapTruth};
use snapcell_e2e::*;
fn ctl(inst: &str, words: &[&str]) -> (i32, String, String) {
    let mut args = vec!["ctl", "--instance", inst];
    args.extend_from_slice(words);
    snapcell(&args, None)
}

/// Waits (up to a minute: a loaded machine) until the cell's recording
/// `name` satisfies `f`; returns it.
fn wait_recording(
    cell: &Cell,
    name: &str,
    what: &str,
    f: impl Fn(&shared_types::Recording) -> bool,
) -> shared_types::Recording {
    let t = Instant::now();
    loop {
        if let Some(s) = cell.status()
            && let Some(r) = s.recordings.list().iter().find(|r| r.name.as_str() == name)
            && f(r)
        {
            return *r;
        }
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "recording '{name}': {what}; status: {:?}",
            cell.status().map(|s| s.recordings)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn recordings_start_and_stop_on_command_are_listed_and_never_overwrite() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let inst = unique_instance("record");
    let logger = format!(
        "[logger]\ndirectory = \"{}\"\nrecord = \"command\"\n",
        rec.display()
    );
    let config = config_with(&[
        ("mode = \"hold\"", "mode = \"sine\""),
        ("[logger]\n", logger.as_str()),
    ]);
    let mut cell = Cell::start(&inst, &config, Some("600s"));
    cell.wait_running(Duration::from_secs(60));
    // Nothing is recorded until asked.
    let status = cell.status().unwrap();
    assert_eq!(status.recordings.list().len(), 0);
    cell.wait_process("logger", Duration::from_secs(60), "idle", |p| {
        p.detail.as_str().starts_with("idle rx=")
    });
    assert!(
        !rec.exists() || std::fs::read_dir(&rec).unwrap().count() == 0,
        "nothing recorded before a start"
    );

    // Refusals: a stop without a recording, a bad name.
    let (code, _, err) = ctl(&inst, &["record", "stop"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no recording is under way; start one: record start [NAME]"),
        "{err}"
    );
    for (name, why) in [
        ("../up", "has '/'"),
        ("r1.mcap", "give the name without it"),
        (".hidden", "must begin with a letter or digit"),
    ] {
        let (code, _, err) = ctl(&inst, &["record", "start", name]);
        assert_eq!(code, 2, "{name}: {err}");
        assert!(err.contains(why), "{name}: {err}");
    }

    // Start r1; a second start while it runs is refused.
    let (code, out, err) = ctl(&inst, &["record", "start", "r1"]);
    assert_eq!(code, 0, "{err}");
    let final_file = rec.join("r1.mcap");
    assert!(
        out.contains(&format!("recording 'r1' to {}", final_file.display())),
        "{out}"
    );
    let (code, _, err) = ctl(&inst, &["record", "start", "r2"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("recording 'r1' is under way"), "{err}");
    let r = wait_recording(&cell, "r1", "2 s of states", |r| r.messages >= 2000);
    assert_eq!(r.recording_state(), Some(RecordingState::Recording));
    assert_eq!(
        r.file.as_str(),
        format!("{}.part", final_file.display()),
        "written under its temporary name"
    );
    assert!(!final_file.exists(), "nothing under the final name yet");

    // Stop: finished and renamed; listed done, with its counts.
    let (code, out, err) = ctl(&inst, &["record", "stop"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("recording 'r1' stops"), "{out}");
    let r = wait_recording(&cell, "r1", "done", |r| {
        r.recording_state() == Some(RecordingState::Done)
    });
    assert_eq!(r.file.as_str(), final_file.display().to_string());
    assert!(!rec.join("r1.mcap.part").exists());
    let len = std::fs::metadata(&final_file).unwrap().len();
    assert_eq!(r.bytes, len, "bytes: the file's");
    assert_eq!((r.parts, r.lost), (1, 0));
    assert!(r.reason.as_str().is_empty(), "{}", r.reason);

    // `snapcell status`, both forms, lists it.
    let (code, table, err) = snapcell(&["status", "--instance", &inst], None);
    assert_eq!(code, 0, "{err}");
    let line = format!(
        "recording r1: done, {} messages, {len} bytes, {}",
        r.messages,
        final_file.display()
    );
    assert!(table.contains(&line), "{line}\n{table}");
    let (code, json, err) = snapcell(&["status", "--instance", &inst, "--json"], None);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(&json).unwrap();
    let listed = &j["recordings"][0];
    assert_eq!(listed["name"], "r1");
    assert_eq!(listed["state"], "done");
    assert_eq!(listed["file"], final_file.display().to_string());
    assert_eq!(listed["messages"].as_u64(), Some(r.messages));
    assert_eq!(listed["bytes"].as_u64(), Some(len));
    assert_eq!(j["recordings_total"], 1);

    // The independent reader: every message the status counted, states
    // without a gap, the recording's name in its metadata, and the new
    // topics' schemas in the summary.
    let d = read_mcap(&final_file, false);
    assert_eq!(d["statistics"]["message_count"].as_u64(), Some(r.messages));
    assert_eq!(d["metadata"]["snapcell"]["recording"], "r1");
    assert_eq!(d["metadata"]["snapcell"]["instance"], inst.as_str());
    let states = d["messages"]["/joint_state"].as_array().unwrap();
    let seqs: Vec<u64> = states.iter().map(|m| m["seq"].as_u64().unwrap()).collect();
    assert!(seqs.len() >= 400, "{}", seqs.len());
    assert_eq!(
        seqs.last().unwrap() - seqs[0] + 1,
        seqs.len() as u64,
        "states {}..={} without a gap",
        seqs[0],
        seqs.last().unwrap()
    );
    assert_eq!(
        d["channels"]["/joint_state"]["schema"],
        "snapcell.JointState"
    );

    // The name exists now: refused, the file untouched.
    let (code, _, err) = ctl(&inst, &["record", "start", "r1"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("r1.mcap exists: a recording never replaces a file"),
        "{err}"
    );
    assert_eq!(std::fs::metadata(&final_file).unwrap().len(), len);

    // A second recording, whose logger is killed mid-way: marked failed,
    // its .part readable up to its last chunk.
    let (code, _, err) = ctl(&inst, &["record", "start", "r2"]);
    assert_eq!(code, 0, "{err}");
    let seen = wait_recording(&cell, "r2", "some states", |r| r.messages >= 500).messages;
    let logger_pid = cell.pid_of("logger");
    signal(logger_pid, libc::SIGKILL);
    let r2 = wait_recording(&cell, "r2", "failed", |r| {
        r.recording_state() == Some(RecordingState::Failed)
    });
    let part = rec.join("r2.mcap.part");
    assert!(
        r2.reason
            .as_str()
            .starts_with("the logger exited while recording (killed by signal 9")
            && r2.reason.as_str().contains(&part.display().to_string()),
        "{}",
        r2.reason
    );
    assert!(part.is_file() && !rec.join("r2.mcap").exists());
    let d = read_mcap(&part, true);
    let n: u64 = d["messages"]
        .as_object()
        .unwrap()
        .values()
        .map(|m| m.as_array().unwrap().len() as u64)
        .sum();
    assert!(
        n >= seen,
        "the .part holds every message checkpointed before the kill: {n} of {seen}"
    );
    // r1 stays done; the restarted logger takes a new recording.
    cell.wait_process("logger", Duration::from_secs(60), "restarted", |p| {
        p.pid as i32 != logger_pid
            && p.supervised_state() == Some(shared_types::SupervisedState::Running)
    });
    let (code, _, err) = ctl(&inst, &["record", "start", "r3"]);
    assert_eq!(code, 0, "{err}");
    wait_recording(&cell, "r3", "recording", |r| r.messages > 0);
    let s = cell.status().unwrap();
    let states: Vec<(String, String)> = s
        .recordings
        .list()
        .iter()
        .map(|r| (r.name.to_string(), r.state_name()))
        .collect();
    assert_eq!(
        states,
        [
            ("r1".to_string(), "done".to_string()),
            ("r2".to_string(), "failed".to_string()),
            ("r3".to_string(), "recording".to_string())
        ]
    );
    // The cell's stop finishes r3 too.
    let (code, _, err) = ctl(&inst, &["stop"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        cell.wait_exit(Duration::from_secs(60)).success(),
        "{}",
        cell.stderr()
    );
    assert!(rec.join("r3.mcap").is_file() && !rec.join("r3.mcap.part").exists());
    let d = read_mcap(&rec.join("r3.mcap"), false);
    assert!(d["statistics"]["message_count"].as_u64().unwrap() > 0);
}

#[test]
fn record_start_without_a_logger_directory_is_refused_naming_it() {
    let inst = unique_instance("norec");
    let config = config_with(&[]);
    let cell = Cell::start(&inst, &config, Some("600s"));
    cell.wait_running(Duration::from_secs(60));
    let (code, _, err) = ctl(&inst, &["record", "start", "r1"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("the cell config has no [logger] directory"),
        "{err}"
    );
    cell.wait_process("logger", Duration::from_secs(60), "counting", |p| {
        p.detail.as_str().starts_with("counting rx=")
    });
}

/// A recording as the logger writes it, of a simulated cell: states 1..=300
/// of 7 joints, presses 0 (states 50..=100, snapped at 90) and 1
/// (150..=200, no snap), and their ground truth.
fn crafted(dir: &Path) -> std::path::PathBuf {
    use logger::mcap_log::McapLog;
    let meta = BTreeMap::from([("rate_hz".to_string(), "250".to_string())]);
    let mut log = McapLog::create(dir, "presses", meta, 0).unwrap();
    for seq in 1..=300u64 {
        let mut s = JointState::zeroed(7);
        s.seq = seq;
        s.stamp_ns = 4_000_000 * seq;
        for j in 0..7 {
            s.tau[j] = (seq as f64 * 0.1 + j as f64).sin();
        }
        log.joint_state(&s).unwrap();
        let at = |state_seq: u64| 4_000_000 * state_seq + 1;
        if seq == 92 {
            let t = SnapTruth {
                event: SnapTruth::SNAP,
                state_seq: 90,
                snap_force: 12.0,
                stamp_ns: at(92),
                ..SnapTruth::default()
            };
            log.snap_truth(&t).unwrap();
        }
        for (index, start, stop, outcome) in [
            (0, 50, 100, PressResult::SNAP),
            (1, 150, 200, PressResult::TIMEOUT),
        ] {
            if seq == stop {
                let p = PressResult {
                    index,
                    outcome,
                    start_seq: start,
                    stop_seq: stop,
                    stamp_ns: at(stop),
                    ..PressResult::default()
                };
                log.press_result(&p).unwrap();
            }
        }
    }
    log.finish().unwrap()
}

#[test]
fn dataset_from_mcap_writes_what_train_reads_and_refuses_bad_input_writing_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let rec = crafted(dir.path());
    let out = dir.path().join("presses.csv");
    let rec_s = rec.to_str().unwrap();
    let out_s = out.to_str().unwrap();
    let (code, stdout, err) = snapcell(&["dataset", "from-mcap", rec_s, "--out", out_s], None);
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains(
            "2 presses, 1 snapped, 202 rows of 7 torques; labels: 2 from the ground truth"
        ),
        "{stdout}"
    );
    let eps = snapfit::dataset::from_csv(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(eps.len(), 2);
    assert_eq!((eps[0].tau.len(), eps[0].snap), (101, Some(40)));
    assert_eq!((eps[1].tau.len(), eps[1].snap), (101, None));
    assert_eq!(eps[0].tau[40][3], (90.0f64 * 0.1 + 3.0).sin());

    // Labels win over the truth; the disagreement is told.
    let labels = dir.path().join("labels.csv");
    std::fs::write(
        &labels,
        "# snapcell labels v1\npress,start_seq,end_seq,snap_seq\n0,50,150,88\n1,150,250,\n",
    )
    .unwrap();
    let (code, stdout, err) = snapcell(
        &[
            "dataset",
            "from-mcap",
            rec_s,
            "--labels",
            labels.to_str().unwrap(),
            "--out",
            out_s,
            "--tail",
            "20",
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        stdout.contains("1 of 2 labelled presses disagree with the ground truth (the labels win)")
            && stdout.contains("press 0: label snap at 88, truth snap at 90"),
        "{stdout}"
    );
    let eps = snapfit::dataset::from_csv(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(eps[0].snap, Some(38));

    // Bad input: exit 2, the file and row named, --out untouched.
    let before = std::fs::read(&out).unwrap();
    let bad_labels = dir.path().join("bad.csv");
    std::fs::write(
        &bad_labels,
        "# snapcell labels v1\npress,start_seq,end_seq,snap_seq\n0,50,150,88\n5,160,200,\n",
    )
    .unwrap();
    let not_mcap = dir.path().join("x.mcap");
    std::fs::write(&not_mcap, "hello").unwrap();
    let cut = dir.path().join("cut.mcap");
    let bytes = std::fs::read(&rec).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let bad_l = bad_labels.to_str().unwrap();
    let cases: [(Vec<&str>, String); 3] = [
        (
            vec![rec_s, "--labels", bad_l],
            format!(
                "{bad_l}: the row of press 5 (states 160..=200): the recording {rec_s} has no such press (its presses: 0, 1)"
            ),
        ),
        (
            vec![not_mcap.to_str().unwrap()],
            "x.mcap: not an MCAP file".to_string(),
        ),
        (
            vec![cut.to_str().unwrap()],
            "cut.mcap: damaged or truncated".to_string(),
        ),
    ];
    for (args, why) in cases {
        let mut a = vec!["dataset", "from-mcap"];
        a.extend(args);
        a.extend(["--out", out_s]);
        let (code, _, err) = snapcell(&a, None);
        assert_eq!(code, 2, "{a:?}: {err}");
        assert!(err.contains(&why), "{why}\n{err}");
        assert_eq!(std::fs::read(&out).unwrap(), before, "nothing written");
    }
    // Neither truth nor labels: a recording of states and presses only.
    let bare = {
        use logger::mcap_log::McapLog;
        let mut log = McapLog::create(&dir.path().join("b"), "bare", BTreeMap::new(), 0).unwrap();
        for seq in 1..=30 {
            let mut s = JointState::zeroed(7);
            s.seq = seq;
            log.joint_state(&s).unwrap();
        }
        let p = PressResult {
            start_seq: 5,
            stop_seq: 10,
            ..PressResult::default()
        };
        log.press_result(&p).unwrap();
        log.finish().unwrap()
    };
    let fresh = dir.path().join("fresh.csv");
    let (code, _, err) = snapcell(
        &[
            "dataset",
            "from-mcap",
            bare.to_str().unwrap(),
            "--out",
            fresh.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("no ground truth in the recording") && err.contains("no --labels file"),
        "{err}"
    );
    assert!(!fresh.exists());
}

/// A live cell running press steps (dmp publishes a `/press_result` as each
/// ends; there is no simulated part's truth in this cell), recorded on
/// command; `dataset from-mcap` cuts its presses with a labels file made
/// from the recording, and refuses without one.
#[test]
fn dataset_from_mcap_cuts_the_presses_of_a_live_recording() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let inst = unique_instance("presses");
    let logger = format!(
        "[logger]\ndirectory = \"{}\"\nrecord = \"command\"\n",
        rec.display()
    );
    let dmp = "[dmp]\nmode = \"tasks\"\nrepeat = true\n\n[[dmp.tasks]]\nname = \"press\"\nkind = \"press\"\ntimeout_s = 0.6\n\n[[dmp.tasks]]\nname = \"back\"\nkind = \"retract\"\n\n";
    let config = config_with(&[
        (
            "[dmp]\nmode = \"hold\"               # hold | sine (a jog test about the start position)\nsine_amplitude = [0.2]\nsine_period_s = 2.0\n\n",
            dmp,
        ),
        ("[logger]\n", logger.as_str()),
    ]);
    let cell = Cell::start(&inst, &config, Some("600s"));
    cell.wait_running(Duration::from_secs(60));
    let (code, _, err) = ctl(&inst, &["record", "start", "live"]);
    assert_eq!(code, 0, "{err}");
    // About 6 s: a few presses and retracts.
    wait_recording(&cell, "live", "6 s of the path", |r| r.messages >= 6000);
    let (code, _, err) = ctl(&inst, &["record", "stop"]);
    assert_eq!(code, 0, "{err}");
    wait_recording(&cell, "live", "done", |r| {
        r.recording_state() == Some(RecordingState::Done)
    });
    let file = rec.join("live.mcap");
    let d = read_mcap(&file, false);
    let seqs: Vec<u64> = d["messages"]["/joint_state"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m["seq"].as_u64().unwrap())
        .collect();
    let (first, last) = (seqs[0], *seqs.last().unwrap());
    let presses = d["messages"]["/press_result"].as_array().unwrap();
    assert!(!presses.is_empty(), "a press ended while recording");
    // The presses whole in the recording, labelled: the first as a snap
    // 20 states after its start, the rest without.
    let whole: Vec<(u64, u64, u64)> = presses
        .iter()
        .map(|p| {
            (
                p["index"].as_u64().unwrap(),
                p["start_seq"].as_u64().unwrap(),
                p["stop_seq"].as_u64().unwrap(),
            )
        })
        .filter(|&(_, a, _)| a >= first)
        .map(|(i, a, b)| (i, a, (b + 10).min(last)))
        .collect();
    assert!(!whole.is_empty(), "{presses:?} in states {first}..={last}");
    let mut labels = String::from("# snapcell labels v1\npress,start_seq,end_seq,snap_seq\n");
    for (k, (i, a, b)) in whole.iter().enumerate() {
        let snap = if k == 0 {
            (a + 20).to_string()
        } else {
            String::new()
        };
        labels.push_str(&format!("{i},{a},{b},{snap}\n"));
    }
    let labels_file = dir.path().join("labels.csv");
    std::fs::write(&labels_file, &labels).unwrap();
    let out = dir.path().join("presses.csv");
    let f = file.to_str().unwrap();
    let o = out.to_str().unwrap();
    // Without labels: no truth in this cell, refused.
    let (code, _, err) = snapcell(&["dataset", "from-mcap", f, "--out", o], None);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("no ground truth in the recording"), "{err}");
    assert!(!out.exists());
    // A press that began before the recording (no row) is left out.
    let (code, stdout, err) = snapcell(
        &[
            "dataset",
            "from-mcap",
            f,
            "--labels",
            labels_file.to_str().unwrap(),
            "--tail",
            "10",
            "--out",
            o,
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    println!("{stdout}");
    let left_out = presses.len() - whole.len();
    assert_eq!(
        stdout.matches("left out: press ").count(),
        left_out,
        "{stdout}"
    );
    assert!(
        stdout.contains(&format!(
            "labels: 0 from the ground truth, {} from",
            whole.len()
        )),
        "{stdout}"
    );
    let eps = snapfit::dataset::from_csv(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(eps.len(), whole.len(), "{stdout}");
    for (e, (_, a, b)) in eps.iter().zip(&whole) {
        assert_eq!(e.tau.len() as u64, b - a + 1);
        assert_eq!(e.n, 7);
    }
    assert_eq!(eps[0].snap, Some(20));
    assert!(eps[1..].iter().all(|e| e.snap.is_none()));
}
