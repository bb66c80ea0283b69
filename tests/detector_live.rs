//! The snap-fit detector of Paper III in a live cell: `snapcell train`
//! writes a model, a cell runs it, and `snapcell swap` hot-swaps a new one
//! in while the cell runs, without costing the 250 Hz path a cycle.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Duration;

use shared_types::SnapDetection;
use shared_types::services::SNAP_DETECTION;
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);

/// A small model trained by `snapcell train` (a few seconds of CPU).
fn train_model(dir: &Path, name: &str, joints: usize, seed: u64) -> PathBuf {
    let out = dir.join(name);
    let (code, stdout, stderr) = snapcell(
        &[
            "train",
            "--out",
            out.to_str().unwrap(),
            "--window",
            "5,3",
            "--snaps",
            "20",
            "--touches",
            "4",
            "--epochs",
            "60",
            "--joints",
            &joints.to_string(),
            "--seed",
            &seed.to_string(),
        ],
        None,
    );
    assert_eq!(code, 0, "snapcell train: {stderr}");
    assert!(stdout.contains("n_pre n_post"), "{stdout}");
    out
}

fn rnn_config(model: &Path) -> String {
    config_with(&[(
        "detector = \"torque-rate\"",
        &format!("detector = \"rnn\"\nmodel = \"{}\"", model.display()),
    )])
}

#[test]
fn a_cell_runs_the_trained_rnn_on_every_state() {
    let dir = tempfile::tempdir().unwrap();
    let model = train_model(dir.path(), "snapfit.toml", 7, 1);
    let inst = unique_instance("rnn");
    let mut cell = Cell::start(&inst, &rnn_config(&model), Some("4s"));
    cell.wait_running(Duration::from_secs(20));
    let rec = Recorder::start(&inst, SNAP_DETECTION);
    std::thread::sleep(Duration::from_secs(1));
    let detail = cell.process("classifier").detail.as_str().to_string();
    assert!(
        detail.starts_with("detector=rnn T=9 n_post=3 generation=0 model=snapfit.toml"),
        "{detail}"
    );
    let status = cell.wait_exit(RUN);
    let dets: Vec<SnapDetection> = rec.finish();
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    cell.assert_no_misses(&r);
    assert!(dets.len() > 400, "{} decisions in about 2.5 s", dets.len());
    assert!(
        dets.iter()
            .all(|d| d.detector.as_str() == "rnn" && d.model_generation == 0)
    );
    assert!(dets.iter().all(|d| (0.0..=1.0).contains(&d.probability)));
    // One decision per state, in order, none skipped.
    let seqs: Vec<u64> = dets.iter().map(|d| d.state_seq).collect();
    assert!(
        seqs.windows(2).all(|w| w[1] == w[0] + 1),
        "a decision for every state"
    );
    // The window fills first (T = 9): afterwards every decision has a
    // probability from the network (never exactly 0 for a tanh network).
    assert!(dets[9..].iter().all(|d| d.probability > 0.0));
}

#[test]
fn a_hot_swap_hands_over_without_a_gap_and_costs_the_path_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let model = train_model(dir.path(), "snapfit-v2.toml", 7, 2);
    let inst = unique_instance("swap");
    // The cell starts on the classic torque-rate detector (generation 0).
    let mut cell = Cell::start(
        &inst,
        &config_with(&[("mode = \"hold\"", "mode = \"sine\"")]),
        Some("8s"),
    );
    cell.wait_running(Duration::from_secs(20));
    let rec = Recorder::start(&inst, SNAP_DETECTION);
    std::thread::sleep(Duration::from_millis(1500));
    let old_pid = cell.pid_of("classifier");
    let (code, stdout, stderr) = snapcell(
        &["swap", "--instance", &inst, model.to_str().unwrap()],
        None,
    );
    assert_eq!(code, 0, "snapcell swap: {stdout}{stderr}");
    assert!(stdout.contains("(generation 1)"), "{stdout}");
    assert!(stdout.contains("generation 1 runs"), "{stdout}");
    // The old instance is gone, the new one is the classifier now.
    let p = cell.process("classifier");
    assert_ne!(p.pid as i32, old_pid);
    let t = std::time::Instant::now();
    while process_alive(old_pid) && t.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(!process_alive(old_pid), "the replaced classifier exited");
    assert!(
        p.detail
            .as_str()
            .contains("generation=1 model=snapfit-v2.toml"),
        "{:?}",
        p.detail
    );
    // A second swap onto a broken model is refused; generation 1 runs on.
    let bad = dir.path().join("broken.toml");
    let text = std::fs::read_to_string(&model)
        .unwrap()
        .replacen("b = [", "b = [nan, ", 1);
    std::fs::write(&bad, text).unwrap();
    let (code, _, stderr) = snapcell(&["swap", "--instance", &inst, bad.to_str().unwrap()], None);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("broken.toml") && stderr.contains("weights.b has 8 values"),
        "{stderr}"
    );
    // A 6-joint model does not fit a 7-joint arm.
    let six = train_model(dir.path(), "six.toml", 6, 3);
    let (code, _, stderr) = snapcell(&["swap", "--instance", &inst, six.to_str().unwrap()], None);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("channels = 6, but the cell has 7 joints"),
        "{stderr}"
    );
    let (code, _, stderr) = snapcell(
        &[
            "ctl",
            "--instance",
            &inst,
            "swap",
            "dmp",
            model.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 2);
    assert!(stderr.contains("only the classifier"), "{stderr}");

    let status = cell.wait_exit(RUN);
    let dets = rec.finish();
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    cell.assert_no_misses(&r);
    let c = r.processes.iter().find(|p| p.name == "classifier").unwrap();
    assert_eq!((c.generation, c.restarts), (1, 0));
    // 0 detection drops, as the cell counts them: the logger (reading every
    // detection of both generations) found no state without a decision,
    // the new generation lost no state, and no decision failed to leave.
    let logger = r.processes.iter().find(|p| p.name == "logger").unwrap();
    let det = logger
        .inputs
        .iter()
        .find(|i| i.topic == "snap_detection")
        .unwrap_or_else(|| panic!("logger inputs: {:?}", logger.inputs));
    assert!(det.accepted > 1000, "{det:?}");
    assert_eq!(det.dropped, 0, "{det:?}");
    // What the logger refused came from the two generations only: the
    // successor's first decisions before the launcher's status named it,
    // or the replaced one's last after it was retired.
    assert!(
        det.foreign == 0 || [old_pid as u32, p.pid].contains(&det.last_foreign_pid),
        "{det:?}: neither generation ({old_pid}, {})",
        p.pid
    );
    let states = c.inputs.iter().find(|i| i.topic == "joint_state").unwrap();
    assert_eq!(states.dropped, 0, "{states:?}");
    let out = c
        .outputs
        .iter()
        .find(|o| o.topic == "snap_detection")
        .unwrap();
    assert!(out.sent > 200 && out.failed == 0, "{out:?}");
    assert_eq!(c.model.as_deref(), Some(model.to_str().unwrap()));
    assert_eq!(c.last_exit, "exit status 0");
    let events: Vec<&str> = r.events.iter().map(|e| e.what.as_str()).collect();
    assert!(
        events
            .iter()
            .any(|e| e.starts_with("swap: generation 1 took over")),
        "{events:?}"
    );
    assert!(
        events
            .iter()
            .any(|e| e.contains("replaced instance") && e.ends_with("stopped: exit status 0")),
        "{events:?}"
    );
    // Generation 0 (torque-rate) decided until generation 1 (rnn) could:
    // every state from the first recorded to the last has a decision, and
    // the new generation's window was full before the old one stopped.
    let old: Vec<&SnapDetection> = dets.iter().filter(|d| d.model_generation == 0).collect();
    let new: Vec<&SnapDetection> = dets.iter().filter(|d| d.model_generation == 1).collect();
    assert!(old.iter().all(|d| d.detector.as_str() == "torque-rate"));
    assert!(new.iter().all(|d| d.detector.as_str() == "rnn"));
    assert!(
        old.len() > 200 && new.len() > 200,
        "{} then {}",
        old.len(),
        new.len()
    );
    let covered: BTreeSet<u64> = dets.iter().map(|d| d.state_seq).collect();
    let (first, last) = (*covered.first().unwrap(), *covered.last().unwrap());
    let missing: Vec<u64> = (first..=last).filter(|s| !covered.contains(s)).collect();
    assert!(missing.is_empty(), "states without a decision: {missing:?}");
    let old_last = old.iter().map(|d| d.state_seq).max().unwrap();
    let new_warm = new.iter().find(|d| d.probability > 0.0).unwrap().state_seq;
    assert!(
        new_warm <= old_last,
        "generation 1 decided (from state {new_warm}) before generation 0 stopped (state {old_last})"
    );
}

#[test]
fn bad_models_and_presses_are_refused_naming_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let model = train_model(dir.path(), "m.toml", 7, 1);
    // A cell whose model file is broken does not start: exit 2, file and
    // field named, nothing started.
    let text = std::fs::read_to_string(&model).unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(&bad, text.replace("n_post = 3", "n_post = 40")).unwrap();
    let cfg = dir.path().join("cell.toml");
    std::fs::write(&cfg, rnn_config(&bad)).unwrap();
    let inst = unique_instance("badmodel");
    let (code, _, stderr) = snapcell(
        &[
            "up",
            cfg.to_str().unwrap(),
            "--headless",
            "--instance",
            &inst,
            "--duration",
            "1s",
        ],
        None,
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("classifier.model")
            && stderr.contains("bad.toml")
            && stderr.contains("n_post = 40"),
        "{stderr}"
    );
    let (code, _, stderr) = snapcell(&["check", cfg.to_str().unwrap()], None);
    assert_eq!(code, 2);
    assert!(stderr.contains("n_post = 40"), "{stderr}");
    // The shipped RNN cell and its model check out.
    let shipped = repo_file("config/scenarios/rnn.toml");
    let (code, stdout, stderr) = snapcell(&["check", shipped.to_str().unwrap()], None);
    assert_eq!(code, 0, "{stderr}");
    assert!(stdout.contains(": ok;"), "{stdout}");
    // rnn without a model file.
    std::fs::write(
        &cfg,
        config_with(&[("detector = \"torque-rate\"", "detector = \"rnn\"")]),
    )
    .unwrap();
    let (code, _, stderr) = snapcell(&["check", cfg.to_str().unwrap()], None);
    assert_eq!(code, 2);
    assert!(stderr.contains("classifier.model"), "{stderr}");

    // Presses: a CSV the engineer labelled by hand, with a typo.
    let csv = dir.path().join("presses.csv");
    let (code, _, stderr) = snapcell(
        &[
            "train",
            "--out",
            dir.path().join("x.toml").to_str().unwrap(),
            "--snaps",
            "4",
            "--touches",
            "0",
            "--epochs",
            "1",
            "--window",
            "1,1",
            "--export",
            csv.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "{stderr}");
    let text = std::fs::read_to_string(&csv).unwrap();
    let line5 = text.lines().nth(4).unwrap().to_string();
    let mut fields: Vec<&str> = line5.split(',').collect();
    fields[2] = "1.2.3";
    let broken = text.replacen(&line5, &fields.join(","), 1);
    std::fs::write(&csv, broken).unwrap();
    let out = dir.path().join("never.toml");
    let (code, _, stderr) = snapcell(
        &[
            "train",
            "--data",
            csv.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("presses.csv: line 5, column tau0: '1.2.3' is not a number"),
        "{stderr}"
    );
    assert!(!out.exists(), "no model written");
    let (code, _, stderr) = snapcell(
        &["train", "--out", out.to_str().unwrap(), "--window", "5"],
        None,
    );
    assert_eq!(code, 2);
    assert!(stderr.contains("N_PRE,N_POST"), "{stderr}");
    // A 250 Hz model in a 500 Hz cell: its window would span half the time.
    let fast = rnn_config(&model)
        .replace("rate_hz = 250", "rate_hz = 500")
        .replace("command_budget_us = 2000", "command_budget_us = 1000")
        .replace("overrun_threshold_us = 1000", "overrun_threshold_us = 500");
    std::fs::write(&cfg, fast).unwrap();
    let (code, _, stderr) = snapcell(&["check", cfg.to_str().unwrap()], None);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("rate_hz = 250, but the cell runs at 500 Hz"),
        "{stderr}"
    );
}

#[test]
fn training_on_exported_presses_gives_the_same_model_as_on_the_simulator() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.toml");
    let b = dir.path().join("b.toml");
    let csv = dir.path().join("presses.csv");
    let common = [
        "--window",
        "4,2",
        "--snaps",
        "10",
        "--touches",
        "2",
        "--epochs",
        "30",
    ];
    let mut args = vec![
        "train",
        "--out",
        a.to_str().unwrap(),
        "--export",
        csv.to_str().unwrap(),
    ];
    args.extend(common);
    let (code, _, stderr) = snapcell(&args, None);
    assert_eq!(code, 0, "{stderr}");
    let mut args = vec![
        "train",
        "--out",
        b.to_str().unwrap(),
        "--data",
        csv.to_str().unwrap(),
    ];
    args.extend(common);
    let (code, _, stderr) = snapcell(&args, None);
    assert_eq!(code, 0, "{stderr}");
    let weights = |p: &Path| {
        let t = std::fs::read_to_string(p).unwrap();
        // Everything but the provenance (which names the data source).
        t[..t.find("[provenance]").unwrap_or(t.len())].to_string()
    };
    assert_eq!(
        weights(&a),
        weights(&b),
        "the CSV holds the presses exactly"
    );
}

#[test]
fn a_successor_that_dies_leaves_the_old_generation_running() {
    use std::os::unix::fs::PermissionsExt;
    let dir = tempfile::tempdir().unwrap();
    let model = train_model(dir.path(), "m.toml", 7, 4);
    // A classifier that refuses to start as a swapped-in generation.
    let script = dir.path().join("picky-classifier.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\nif [ -n \"$SNAPCELL_HANDOVER_FD\" ]; then echo 'no swaps here' >&2; exit 3; fi\nexec '{}' \"$@\"\n",
            bin("snapcell-classifier").display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    let cfg = config_with(&[(
        "role = \"classifier\"",
        &format!("role = \"classifier\"\nbinary = \"{}\"", script.display()),
    )]);
    let inst = unique_instance("badswap");
    let mut cell = Cell::start(&inst, &cfg, Some("5s"));
    cell.wait_running(Duration::from_secs(20));
    let old_pid = cell.pid_of("classifier");
    let (code, stdout, stderr) = snapcell(
        &["swap", "--instance", &inst, model.to_str().unwrap()],
        None,
    );
    assert_eq!(code, 1, "{stdout}{stderr}");
    assert!(stdout.contains("(generation 1)"), "{stdout}");
    assert!(
        stderr.contains(
            "the swap failed: generation 1 failed: exited before it was ready: exit status 3"
        ),
        "{stderr}"
    );
    // The old generation never stopped; a new swap may be asked for again.
    assert_eq!(cell.pid_of("classifier"), old_pid);
    assert!(process_alive(old_pid));
    let (code, stdout, _) = snapcell(&["ctl", "--instance", &inst, "status"], None);
    assert_eq!(code, 0);
    assert!(
        stdout.contains("last swap: generation 1 failed"),
        "{stdout}"
    );
    let status = cell.wait_exit(RUN);
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    cell.assert_no_misses(&r);
    let c = r.processes.iter().find(|p| p.name == "classifier").unwrap();
    assert_eq!((c.generation, c.restarts, c.model.as_deref()), (0, 0, None));
}

#[test]
fn a_restarted_classifier_runs_the_swapped_in_model_even_if_its_file_is_gone() {
    let dir = tempfile::tempdir().unwrap();
    let model = train_model(dir.path(), "v2.toml", 7, 5);
    let inst = unique_instance("reswap");
    let mut cell = Cell::start(&inst, DEFAULT_CONFIG, Some("6s"));
    cell.wait_running(Duration::from_secs(20));
    let (code, stdout, stderr) = snapcell(
        &["swap", "--instance", &inst, model.to_str().unwrap()],
        None,
    );
    assert_eq!(code, 0, "{stdout}{stderr}");
    // The file goes away (or is edited); then the classifier dies.
    std::fs::remove_file(&model).unwrap();
    let pid = cell.pid_of("classifier");
    signal(pid, libc::SIGKILL);
    let p = cell.wait_process(
        "classifier",
        Duration::from_secs(10),
        "restarted on generation 1",
        |p| {
            p.pid as i32 != pid
                && p.restarts == 1
                && p.detail.as_str().contains("generation=1 model=v2.toml")
        },
    );
    assert!(
        p.detail.as_str().starts_with("detector=rnn"),
        "{:?}",
        p.detail
    );
    let status = cell.wait_exit(RUN);
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    cell.assert_no_misses(&r);
    let c = r.processes.iter().find(|p| p.name == "classifier").unwrap();
    assert_eq!((c.generation, c.restarts), (1, 1));
}
