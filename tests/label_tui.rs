//! The labelling tool (issue 9, item 5) in a real terminal (tmux) on a real
//! recording: a press cell of a new task (no detector yet: every press ends
//! by its torque guard, 70–160 states after a snap) records its presses;
//! `snapcell label` is driven
//! by a scripted operator who labels the first three presses by hand and
//! then accepts every suggestion of the shipped model blindly; the written
//! labels are checked against the simulator's ground truth, and `dataset
//! from-mcap --labels` and `train` read them. The same recording labelled
//! with suggestions off gives the other half of the comparison in
//! docs/benchmarks.md (time and keys per press).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use snapcell_e2e::tmux::Tmux;
use snapcell_e2e::*;

const SCENARIO: &str = "config/scenarios/press.toml";

/// Labels by hand before the suggestions.
const HAND: usize = 3;

/// How long the cell presses: about ten presses (the parts' draws are
/// seeded: snaps and touches mixed from the first three on).
const PRESSING: &str = "36s";

/// The press scenario without its classifier (a new task, before any
/// model: the presses end by the guard), recording its whole run into
/// `rec`.
fn config(rec: &Path) -> String {
    let mut text = std::fs::read_to_string(repo_file(SCENARIO)).unwrap();
    let model = repo_file("config/models/snapfit.toml");
    text = text.replace(
        "\"../models/snapfit.toml\"",
        &format!("\"{}\"", model.display()),
    );
    let classifier = "[processes.classifier]\nrole = \"classifier\"\n";
    assert!(text.contains(classifier) && text.contains("[logger]\n"));
    text = text.replacen(classifier, &format!("{classifier}enabled = false\n"), 1);
    text.replacen(
        "[logger]\n",
        &format!("[logger]\ndirectory = \"{}\"\n", rec.display()),
        1,
    )
}

/// The recording's presses and the true peak of each (None: no snap), as
/// Python's mcap reader sees them: the SNAP event inside the press's
/// default episode (`start_seq ..= stop_seq + 50`).
fn truth(mcap: &Path) -> BTreeMap<u64, Option<u64>> {
    let v = read_mcap(mcap, false);
    let msgs = &v["messages"];
    let snaps: Vec<u64> = msgs["/snap_truth"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["event"] == "snap")
        .map(|t| t["state_seq"].as_u64().unwrap())
        .collect();
    msgs["/press_result"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let (a, b) = (
                p["start_seq"].as_u64().unwrap(),
                p["stop_seq"].as_u64().unwrap() + 50,
            );
            let peak = snaps.iter().copied().find(|s| (a..=b).contains(s));
            (p["index"].as_u64().unwrap(), peak)
        })
        .collect()
}

/// The number after `key` on the screen (`key` ends where it starts).
fn number_after(screen: &str, key: &str) -> u64 {
    let i = screen
        .find(key)
        .unwrap_or_else(|| panic!("no '{key}' on the screen:\n{screen}"));
    screen[i + key.len()..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect::<String>()
        .parse()
        .unwrap_or_else(|_| panic!("no number after '{key}':\n{screen}"))
}

/// A labelling session in tmux: `hand` presses labelled by hand (the cursor
/// moved onto the true peak by tens with Shift+← / Shift+→ and the rest
/// with ← / →, then Space; n for no snap), every later one by accepting
/// its suggestion (a). Returns the labels file and the summary JSON.
fn session(
    tag: &str,
    dir: &Path,
    mcap: &Path,
    truth: &BTreeMap<u64, Option<u64>>,
    extra: &[&str],
    hand: usize,
) -> (PathBuf, serde_json::Value) {
    let labels = dir.join(format!("{tag}.labels.csv"));
    let summary = dir.join(format!("{tag}.summary.json"));
    let program = format!(
        "{} label {} --labels {} --summary {} {}",
        bin("snapcell").display(),
        mcap.display(),
        labels.display(),
        summary.display(),
        extra.join(" ")
    );
    let tmux = Tmux::new(&unique_instance(tag), &program);
    let s = tmux.wait_for(&["snapcell label", "press 1 of ", "left "]);
    let n = number_after(&s, "press 1 of ") as usize;
    assert!(
        !s.to_lowercase().contains("truth"),
        "the truth is never shown:\n{s}"
    );
    for done in 0..n {
        let s = tmux.wait_for(&[&format!("left {} of {n}", n - done)]);
        let index = number_after(&s, "(index ");
        let cursor = number_after(&s, "cursor ");
        let want = truth[&index];
        if done < hand {
            let mut keys: Vec<&str> = Vec::new();
            if let Some(t) = want {
                let (fast, step) = if t < cursor {
                    ("S-Left", "Left")
                } else {
                    ("S-Right", "Right")
                };
                let d = cursor.abs_diff(t) as usize;
                keys.extend(std::iter::repeat_n(fast, d / 10));
                keys.extend(std::iter::repeat_n(step, d % 10));
                keys.push("Space");
            } else {
                keys.push("n");
            }
            tmux.keys(&keys);
        } else {
            assert!(
                s.contains("suggested: "),
                "press {index}: no suggestion:\n{s}"
            );
            tmux.keys(&["a"]);
        }
    }
    tmux.wait_for(&[&format!("left 0 of {n}"), "presses labelled: q quits"]);
    tmux.keys(&["q"]);
    let t = Instant::now();
    while tmux.alive() && t.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(!tmux.alive(), "q quit the labelling tool");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    (labels, json)
}

#[test]
fn an_operator_labels_a_live_recording_with_the_models_suggestions_in_a_terminal() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let inst = unique_instance("label");
    let mut cell = Cell::start(&inst, &config(&rec), Some(PRESSING));
    cell.wait_running(Duration::from_secs(20));
    let status = cell.wait_exit(Duration::from_secs(120));
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let mcap = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|x| x == "mcap"))
        .expect("the run's recording");
    let truth = truth(&mcap);
    let snaps = truth.values().filter(|t| t.is_some()).count();
    println!("{} presses recorded, {snaps} snapped", truth.len());
    assert!(
        truth.len() >= 6 && snaps >= 3 && snaps < truth.len(),
        "{truth:?}"
    );

    // With suggestions: three by hand, then the shipped model's, accepted.
    let model = repo_file("config/models/snapfit.toml");
    let model_arg = format!("--model {}", model.display());
    let (labels, on) = session("on", dir.path(), &mcap, &truth, &[&model_arg], HAND);
    println!("suggestions on: {on:#}");
    let rows = snapfit::labels::from_csv(&std::fs::read_to_string(&labels).unwrap()).unwrap();
    assert_eq!(rows.len(), truth.len(), "every press labelled");
    let n = rows.len() as u64;
    assert_eq!(on["by_hand"], HAND as u64);
    assert_eq!(on["accepted"], n - HAND as u64);
    assert_eq!(on["left"], 0);
    for (k, r) in rows.iter().enumerate() {
        let t = truth[&u64::from(r.press)];
        match (r.snap_seq, t) {
            // By hand: on the true peak; accepted: within two states of it.
            (Some(l), Some(t)) if k < HAND => assert_eq!(l, t, "press {}", r.press),
            (Some(l), Some(t)) => assert!(l.abs_diff(t) <= 2, "press {}: {l} vs {t}", r.press),
            (None, None) => {}
            (l, t) => panic!("press {}: label {l:?}, truth {t:?}", r.press),
        }
    }
    let check = &on["truth"];
    assert_eq!(
        (check["compared"].as_u64(), check["agree"].as_u64()),
        (Some(n), Some(n))
    );
    assert!(on["seconds_per_press"].as_f64().unwrap() > 0.0);

    // The labels feed dataset from-mcap, and train reads what it writes.
    let csv = dir.path().join("presses.csv");
    let (code, out, err) = snapcell(
        &[
            "dataset",
            "from-mcap",
            mcap.to_str().unwrap(),
            "--labels",
            labels.to_str().unwrap(),
            "--out",
            csv.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "dataset from-mcap: {out}{err}");
    assert!(
        out.contains(&format!(
            "labels: 0 from the ground truth, {n} from {}",
            labels.display()
        )),
        "{out}"
    );
    println!("{out}");
    let trained = dir.path().join("from-labels.toml");
    let (code, out, err) = snapcell(
        &[
            "train",
            "--data",
            csv.to_str().unwrap(),
            "--out",
            trained.to_str().unwrap(),
            "--window",
            "5,3",
            "--epochs",
            "40",
        ],
        None,
    );
    assert_eq!(code, 0, "train: {out}{err}");
    assert!(snapfit::model::Model::load(&trained).is_ok());

    // Without suggestions: every press by hand, for the comparison.
    let (labels_off, off) = session(
        "off",
        dir.path(),
        &mcap,
        &truth,
        &["--no-suggest"],
        usize::MAX,
    );
    println!("suggestions off: {off:#}");
    assert_eq!(off["by_hand"], n);
    assert_eq!(off["truth"]["agree"], n);
    let off_rows =
        snapfit::labels::from_csv(&std::fs::read_to_string(&labels_off).unwrap()).unwrap();
    assert_eq!(off_rows.len(), rows.len());
    assert!(
        on["keys_per_press"].as_f64().unwrap() < off["keys_per_press"].as_f64().unwrap(),
        "suggestions save keys"
    );
}
