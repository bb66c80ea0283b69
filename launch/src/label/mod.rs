//! `snapcell label REC.mcap`: label the snaps of a recording's presses in
//! the terminal (issue 9, item 5; the thesis's open problem: labelling took
//! half a day per task).
//!
//! - **What is shown**: one press at a time, the joint torques of its
//!   episode (the states `dataset from-mcap` cuts: its `start_seq` to its
//!   `stop_seq` and `--tail` more; a loaded label's own states) with 25
//!   states of context either side, relative to the press's first state;
//!   a cursor; the label; the model's suggestion. The simulator's ground
//!   truth (`/snap_truth`) is never shown: the summary on exit says how the
//!   labels agree with it.
//! - **Suggestions** ([`view`]): after `--suggest-after` labels by hand
//!   (3; loaded ones count), the model runs over each press as the live
//!   classifier would and its first positive decision, moved to the torque
//!   peak near it (`snapfit::suggest`) and by the operator's habit (the
//!   median offset of their labels from the model's peaks), is suggested:
//!   `a` accepts, `r` rejects. The model: `--model FILE`, else the
//!   `[classifier] model` of `--config CELL` (default: the built-in default
//!   cell, which names none: no suggestions, and the screen says so).
//! - **The labels file** (`snapfit::labels`, default `NAME.labels.csv`
//!   beside the recording) is written atomically (a temporary file, synced,
//!   renamed) at every change, so quitting never loses a label and a killed
//!   session leaves the last whole file; an existing file is loaded and
//!   labelling goes on. If a write fails, the screen says so and `q` asks.
//! - **Time per press**: from showing a press to its label being decided,
//!   counted while it is shown without a label; printed on exit with the
//!   keys typed per press (and written with `--summary FILE.json`).

pub mod presses;
pub mod summary;
pub mod view;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use snapfit::labels::Label;
use snapfit::model::Model;

use crate::cli::LabelArgs;
use crate::config_cmd::Source;
use crate::recording::{Bad, Recorded, bad, read};
pub use presses::presses;
pub use summary::summary;
use view::{Action, Key, Suggester, View};

/// States of context shown either side of an episode (at least the model's
/// window before it, so that a decision about its first state has a whole
/// window).
pub const CONTEXT: u64 = 25;

/// Everything the session needs, read and checked before the terminal is
/// taken.
pub struct Prepared {
    /// The view, at time zero.
    pub view: View,
    /// The recording.
    pub rec: Recorded,
    /// The labels file.
    pub out: PathBuf,
    /// Presses that cannot be labelled, and why.
    pub left_out: Vec<String>,
    /// The model's file, if suggestions are on.
    pub model: Option<PathBuf>,
    /// Labels by hand before the first suggestion.
    pub suggest_after: usize,
}

/// The default labels file of a recording: `NAME.labels.csv` beside it
/// (`NAME.mcap` and `NAME.mcap.part` alike).
pub fn default_out(recording: &Path) -> PathBuf {
    let name = recording
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let base = name.strip_suffix(".part").unwrap_or(&name);
    let stem = base.strip_suffix(".mcap").unwrap_or(base);
    recording.with_file_name(format!("{stem}.labels.csv"))
}

/// The model of the suggestions: `--model`, else the config's `[classifier]
/// model`; `Ok(Err(why))` when there is none.
fn model(a: &LabelArgs) -> Result<Result<(Model, PathBuf), String>, Bad> {
    if a.no_suggest {
        return Ok(Err("--no-suggest".into()));
    }
    let path = match &a.model {
        Some(m) => m.clone(),
        None => {
            let source = Source::from_arg(a.config.clone());
            let cfg = source
                .load()
                .map_err(|e| Bad(format!("{}: {e}", source.name().display())))?;
            match cfg.classifier.model {
                Some(m) => m,
                None => {
                    return Ok(Err(format!(
                        "{} names no [classifier] model; give --model FILE or --config CELL",
                        source.name().display()
                    )));
                }
            }
        }
    };
    let m = Model::load(&path).map_err(|e| Bad(e.to_string()))?;
    Ok(Ok((m, path)))
}

/// The labels of an existing file (none when it does not exist).
fn load_labels(out: &Path) -> Result<Vec<Label>, Bad> {
    if out.is_dir() {
        return Err(bad(out, "is a directory, not a labels file"));
    }
    match std::fs::read_to_string(out) {
        Ok(text) => snapfit::labels::from_csv(&text).map_err(|e| bad(out, e)),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(bad(out, format!("cannot read: {e}"))),
    }
}

/// Fails now, not at the first label, if the labels file cannot be
/// written: its folder must exist and take a new file.
fn check_writable(out: &Path) -> Result<(), Bad> {
    let dir = out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let probe = dir.join(format!(
        ".{}.probe-{}",
        out.file_name().unwrap_or_default().to_string_lossy(),
        std::process::id()
    ));
    std::fs::File::create(&probe)
        .map_err(|e| bad(out, format!("cannot write the labels file there: {e}")))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Reads and checks everything (the recording, its presses, the labels
/// file, the model) before a terminal is taken.
pub fn prepare(a: &LabelArgs) -> Result<Prepared, Bad> {
    let rec = read(&a.recording)?;
    let out = a
        .labels
        .clone()
        .unwrap_or_else(|| default_out(&a.recording));
    let loaded = load_labels(&out)?;
    let model = model(a)?;
    let window = model.as_ref().map_or(0, |(m, _)| m.window() as u64);
    let (presses, left_out) = presses(
        &rec,
        &a.recording,
        u64::from(a.tail),
        CONTEXT.max(window.saturating_sub(1)),
        &loaded,
        &out,
    )?;
    let n = rec.states[0].1.len();
    let (suggester, no_suggestions, model_path) = match model {
        Ok((m, path)) => {
            if m.channels() != n {
                return Err(bad(
                    &path,
                    format!(
                        "a model of {} channels, but the recording's joint states have {n} torques",
                        m.channels()
                    ),
                ));
            }
            if let Some(hz) = rec.rate_hz.filter(|&hz| hz != m.rate_hz) {
                return Err(bad(
                    &path,
                    format!(
                        "a model of {} Hz, but the recording's cell ran at {hz} Hz: its windows would span other times",
                        m.rate_hz
                    ),
                ));
            }
            let name = path.display().to_string();
            (
                Some(Suggester {
                    model: m,
                    name,
                    after: a.suggest_after,
                }),
                String::new(),
                Some(path),
            )
        }
        Err(why) => (None, why, None),
    };
    check_writable(&out)?;
    let mut view = View::new(presses, n, &loaded, suggester, Duration::ZERO);
    view.recording = a.recording.display().to_string();
    view.out = out.display().to_string();
    view.no_suggestions = no_suggestions;
    Ok(Prepared {
        view,
        rec,
        out,
        left_out,
        model: model_path,
        suggest_after: a.suggest_after,
    })
}

/// Writes the view's labels atomically; the view shows a failure.
fn save(view: &mut View, out: &Path) {
    let text = snapfit::labels::to_csv(&view.labels());
    view.save_error = supervisor::report::write_atomic(out, text.as_bytes())
        .err()
        .map(|e| format!("cannot write {}: {e}", out.display()));
    view.written |= view.save_error.is_none();
}

fn key_of(k: ratatui::crossterm::event::KeyEvent) -> Option<Key> {
    use ratatui::crossterm::event::{KeyCode, KeyModifiers};
    let shift = k.modifiers.contains(KeyModifiers::SHIFT);
    Some(match k.code {
        KeyCode::Char('c') if k.modifiers.contains(KeyModifiers::CONTROL) => Key::Esc,
        KeyCode::Left if shift => Key::FastLeft,
        KeyCode::Right if shift => Key::FastRight,
        KeyCode::Left => Key::Left,
        KeyCode::Right => Key::Right,
        KeyCode::PageUp => Key::FastLeft,
        KeyCode::PageDown => Key::FastRight,
        KeyCode::Home => Key::Home,
        KeyCode::End => Key::End,
        KeyCode::Up => Key::Up,
        KeyCode::Down => Key::Down,
        KeyCode::Tab => Key::Tab,
        KeyCode::BackTab => Key::BackTab,
        KeyCode::Enter => Key::Enter,
        KeyCode::Esc => Key::Esc,
        KeyCode::Delete | KeyCode::Backspace => Key::Delete,
        KeyCode::Char(c) => Key::Char(c),
        _ => return None,
    })
}

/// Runs the view on the terminal until it quits; the session's length.
fn session(view: &mut View, out: &Path) -> Result<Duration, String> {
    use ratatui::crossterm::event::{self, Event, KeyEventKind};
    let mut terminal = ratatui::try_init().map_err(|e| format!("no terminal: {e}"))?;
    let t0 = Instant::now();
    let result = loop {
        if let Err(e) = terminal.draw(|f| view.render(f)) {
            break Err(format!("cannot draw: {e}"));
        }
        let key = match event::read() {
            Ok(Event::Key(k)) if k.kind == KeyEventKind::Press => match key_of(k) {
                Some(k) => k,
                None => continue,
            },
            Ok(_) => continue,
            Err(e) => break Err(format!("terminal: {e}")),
        };
        match view.on_key(key, t0.elapsed()) {
            Action::None => {}
            Action::Save => save(view, out),
            Action::Quit => break Ok(t0.elapsed()),
        }
    };
    ratatui::restore();
    result
}

/// `snapcell label`.
pub fn run(a: &LabelArgs) -> ExitCode {
    let mut p = match prepare(a) {
        Ok(p) => p,
        Err(Bad(m)) => return crate::usage(&m),
    };
    if !(std::io::stdin().is_terminal() && std::io::stdout().is_terminal()) {
        eprintln!("snapcell label: error: not a terminal: the labelling tool needs one");
        return ExitCode::FAILURE;
    }
    let out = p.out.clone();
    let result = session(&mut p.view, &out);
    let length = match result {
        Ok(d) => d,
        Err(e) => {
            eprintln!("snapcell label: error: {e}");
            return ExitCode::FAILURE;
        }
    };
    let s = summary(&p, length);
    println!("{}", s.text());
    if let Some(f) = &a.summary {
        let json = serde_json::to_string_pretty(&s).expect("a summary serialises");
        if let Err(e) = supervisor::report::write_atomic(f, json.as_bytes()) {
            eprintln!("snapcell label: error: {}: cannot write: {e}", f.display());
            return ExitCode::FAILURE;
        }
    }
    if let Some(e) = &p.view.save_error {
        eprintln!("snapcell label: error: the last labels were not saved: {e}");
        return ExitCode::FAILURE;
    }
    ExitCode::SUCCESS
}

#[cfg(test)]
mod tests {
    use super::*;
    use logger::mcap_log::McapLog;
    use shared_types::{JointState, PressResult, SnapTruth};
    use std::collections::BTreeMap;

    const N: usize = 7;

    /// Torques of state `seq`: joint j is `seq / 100 + j`, with a step of
    /// 2 Nm on joint 1 at states 130..=134 (a "snap" peaking at 134).
    fn state(seq: u64) -> JointState {
        let mut s = JointState::zeroed(N as u32);
        s.seq = seq;
        s.stamp_ns = 1_000_000 * seq;
        for j in 0..N {
            s.tau[j] = seq as f64 / 100.0 + j as f64;
        }
        if (130..=134).contains(&seq) {
            s.tau[1] -= 0.4 * (seq - 129) as f64;
        }
        if seq > 134 {
            s.tau[1] -= 1.5;
        }
        s
    }

    fn press(index: u32, start_seq: u64, stop_seq: u64, outcome: u32) -> PressResult {
        PressResult {
            index,
            outcome,
            start_seq,
            stop_seq,
            stamp_ns: 1_000_000 * stop_seq + 1,
            ..PressResult::default()
        }
    }

    /// States `states` (less `skip`); press 0 (states 5..=20, before a
    /// recording from 10), press 1 (100..=136, truth: snap at 134), press 2
    /// (200..=240, no snap), press 3 (300..=340, a gap at 320 when skipped).
    fn record(dir: &Path, states: std::ops::RangeInclusive<u64>, skip: &[u64]) -> PathBuf {
        let mut log = McapLog::create(dir, "rec", BTreeMap::new(), 0).unwrap();
        for seq in states {
            if !skip.contains(&seq) {
                log.joint_state(&state(seq)).unwrap();
            }
            let ends = [(20, 0, 5), (136, 1, 100), (240, 2, 200), (340, 3, 300)];
            if let Some(&(_, i, start)) = ends.iter().find(|e| e.0 == seq) {
                log.press_result(&press(i, start, seq, PressResult::SNAP))
                    .unwrap();
            }
            if seq == 136 {
                let t = SnapTruth {
                    event: SnapTruth::SNAP,
                    state_seq: 134,
                    snap_force: 3.0,
                    stamp_ns: 1_000_000 * seq + 2,
                    ..SnapTruth::default()
                };
                log.snap_truth(&t).unwrap();
            }
        }
        log.finish().unwrap()
    }

    fn args(rec: &Path) -> LabelArgs {
        LabelArgs {
            recording: rec.to_path_buf(),
            labels: None,
            model: None,
            config: None,
            suggest_after: 3,
            no_suggest: false,
            tail: 10,
            summary: None,
        }
    }

    fn shipped() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/models/snapfit.toml")
    }

    #[test]
    fn presses_are_the_datasets_episodes_with_context_and_the_rest_said_why() {
        let dir = tempfile::tempdir().unwrap();
        let path = record(dir.path(), 10..=400, &[320]);
        let rec = read(&path).unwrap();
        let (ps, left) = presses(&rec, &path, 10, CONTEXT, &[], Path::new("l.csv")).unwrap();
        assert_eq!(ps.len(), 2);
        let p = &ps[0];
        assert_eq!(
            (p.index, p.start, p.end, p.stop, p.first, p.last()),
            (1, 100, 146, 136, 75, 171)
        );
        assert_eq!(p.tau[0][..2], [0.75, 1.75]);
        assert_eq!((ps[1].index, ps[1].start, ps[1].end), (2, 200, 250));
        assert_eq!(
            left,
            [
                "press 0 began at state 5, before the recording's first state 10",
                "press 3: /joint_state seqs 320..=320 are missing inside its episode 300..=350 (a gap: the logger lost them)"
            ]
        );
        // A loaded row keeps its own states; the context stops at a gap.
        let row = Label {
            press: 3,
            start_seq: 325,
            end_seq: 360,
            snap_seq: None,
        };
        let (ps, _) = presses(&rec, &path, 10, CONTEXT, &[row], Path::new("l.csv")).unwrap();
        let p = ps.iter().find(|p| p.index == 3).unwrap();
        assert_eq!((p.start, p.end, p.first), (325, 360, 321));
        // Rows the recording cannot hold are refused, naming the file.
        let bad = |row: Label| {
            presses(&rec, &path, 10, CONTEXT, &[row], Path::new("l.csv"))
                .unwrap_err()
                .0
        };
        let m = bad(Label { press: 9, ..row });
        assert!(
            m.starts_with("l.csv: the row of press 9 (states 325..=360): the recording ")
                && m.ends_with("has no such press (its presses: 0, 1, 2, 3)"),
            "{m}"
        );
        let m = bad(Label {
            start_seq: 300,
            ..row
        });
        assert!(
            m.starts_with("l.csv: press 3: /joint_state seqs 320..=320 are missing"),
            "{m}"
        );
        let m = bad(Label {
            end_seq: 900,
            ..row
        });
        assert_eq!(
            m,
            "l.csv: the row of press 3: its states 325..=900 are not inside the recording's 10..=400"
        );
    }

    #[test]
    fn bad_inputs_are_refused_naming_the_file_before_the_terminal() {
        let dir = tempfile::tempdir().unwrap();
        let path = record(dir.path(), 10..=400, &[]);
        let err = |a: &LabelArgs| prepare(a).err().expect("refused").0;
        // Not an MCAP.
        let csv = dir.path().join("x.csv");
        std::fs::write(&csv, "# snapcell labels v1\n").unwrap();
        let m = err(&args(&csv));
        assert!(
            m.ends_with("x.csv: not an MCAP file (it does not begin with the MCAP magic)"),
            "{m}"
        );
        // No presses.
        let mut log = McapLog::create(&dir.path().join("e"), "none", BTreeMap::new(), 0).unwrap();
        for seq in 1..=50 {
            log.joint_state(&state(seq)).unwrap();
        }
        let empty = log.finish().unwrap();
        let m = err(&args(&empty));
        assert!(
            m.ends_with(
                "none.mcap: no /press_result message: no press step ended while it recorded"
            ),
            "{m}"
        );
        // A bad model file names the file and the field.
        let model = dir.path().join("m.toml");
        let text = std::fs::read_to_string(shipped()).unwrap();
        std::fs::write(&model, text.replace("n_pre = 5", "n_pre = 99")).unwrap();
        let m = err(&LabelArgs {
            model: Some(model.clone()),
            ..args(&path)
        });
        assert!(m.contains("m.toml") && m.contains("n_pre"), "{m}");
        // A labels file that does not read: its line.
        let labels = dir.path().join("l.csv");
        std::fs::write(&labels, "# snapcell labels v1\npress,start,end,snap\n").unwrap();
        let m = err(&LabelArgs {
            labels: Some(labels.clone()),
            ..args(&path)
        });
        assert!(
            m.contains("l.csv: line 2: header 'press,start,end,snap'"),
            "{m}"
        );
        // A labels file that cannot be written.
        let m = err(&LabelArgs {
            labels: Some(dir.path().join("no/such/dir/l.csv")),
            ..args(&path)
        });
        assert!(
            m.contains("l.csv: cannot write the labels file there:"),
            "{m}"
        );
        let m = err(&LabelArgs {
            labels: Some(dir.path().to_path_buf()),
            ..args(&path)
        });
        assert!(m.ends_with("is a directory, not a labels file"), "{m}");
        // A config naming no model: no suggestions, and why.
        let p = prepare(&args(&path)).unwrap();
        assert!(p.model.is_none());
        assert!(
            p.view
                .no_suggestions
                .contains("names no [classifier] model; give --model FILE or --config CELL"),
            "{}",
            p.view.no_suggestions
        );
        assert_eq!(p.out, dir.path().join("rec.labels.csv"));
        assert!(!p.out.exists(), "nothing written before a label");
        // A recording of a 100 Hz cell for the 250 Hz shipped model.
        let meta = BTreeMap::from([("rate_hz".to_string(), "100".to_string())]);
        let mut log = McapLog::create(&dir.path().join("h"), "slow", meta, 0).unwrap();
        for seq in 1..=100 {
            log.joint_state(&state(seq)).unwrap();
        }
        log.press_result(&press(0, 20, 40, PressResult::GUARD))
            .unwrap();
        let slow = log.finish().unwrap();
        assert_eq!(read(&slow).unwrap().rate_hz, Some(100));
        let m = err(&LabelArgs {
            model: Some(shipped()),
            ..args(&slow)
        });
        assert!(
            m.ends_with("a model of 250 Hz, but the recording's cell ran at 100 Hz: its windows would span other times"),
            "{m}"
        );
        // A 3-joint recording for the 7-channel shipped model.
        let mut log = McapLog::create(&dir.path().join("3"), "three", BTreeMap::new(), 0).unwrap();
        for seq in 1..=100 {
            let mut s = JointState::zeroed(3);
            s.seq = seq;
            log.joint_state(&s).unwrap();
        }
        log.press_result(&press(0, 20, 40, PressResult::GUARD))
            .unwrap();
        let three = log.finish().unwrap();
        let m = err(&LabelArgs {
            model: Some(shipped()),
            ..args(&three)
        });
        assert!(
            m.ends_with("a model of 7 channels, but the recording's joint states have 3 torques"),
            "{m}"
        );
    }

    #[test]
    fn the_default_labels_file_is_beside_the_recording() {
        assert_eq!(
            default_out(Path::new("rec/a.mcap")),
            Path::new("rec/a.labels.csv")
        );
        assert_eq!(
            default_out(Path::new("a.mcap.part")),
            Path::new("a.labels.csv")
        );
        assert_eq!(
            default_out(Path::new("/x/b.bin")),
            Path::new("/x/b.bin.labels.csv")
        );
    }

    /// Labels the tool writes feed `dataset from-mcap --labels`, and the
    /// summary compares them with the ground truth.
    #[test]
    fn the_labels_written_feed_the_dataset_and_are_checked_against_the_truth() {
        let dir = tempfile::tempdir().unwrap();
        let path = record(dir.path(), 10..=400, &[]);
        let mut p = prepare(&LabelArgs {
            model: Some(shipped()),
            ..args(&path)
        })
        .unwrap();
        let t = Duration::from_secs;
        // Press 1: the cursor starts at its stop (136); p finds the step's
        // end (134); Space marks it. Press 2: no snap.
        assert_eq!(p.view.on_key(Key::Char('p'), t(1)), Action::None);
        assert_eq!(p.view.on_key(Key::Char(' '), t(3)), Action::Save);
        save(&mut p.view, &p.out.clone());
        assert_eq!(p.view.on_key(Key::Char('n'), t(4)), Action::Save);
        save(&mut p.view, &p.out.clone());
        assert!(p.view.written && p.view.save_error.is_none());
        let text = std::fs::read_to_string(&p.out).unwrap();
        assert_eq!(
            text,
            "# snapcell labels v1\npress,start_seq,end_seq,snap_seq\n1,100,146,134\n2,200,250,\n"
        );
        // dataset from-mcap reads them: press 1's snap at 134.
        let rows = snapfit::labels::from_csv(&text).unwrap();
        let rec = read(&path).unwrap();
        let l = crate::dataset_cmd::Labels {
            file: &p.out,
            rows: &rows,
        };
        let x = crate::dataset_cmd::extract(&rec, &path, Some(&l), 10).unwrap();
        assert_eq!(
            (x.from_labels, x.from_truth),
            (2, 1),
            "press 3 by the truth"
        );
        assert_eq!(x.episodes[0].snap, Some(34));
        assert!(x.disagree.is_empty());
        let s = summary(&p, t(5));
        assert_eq!((s.labelled, s.by_hand, s.accepted, s.left), (2, 2, 0, 1));
        assert_eq!(s.seconds_per_press, Some(2.0), "3 s and 1 s");
        assert_eq!(s.keys_per_press, Some(1.5));
        let truth = s.truth.as_ref().unwrap();
        assert_eq!((truth.compared, truth.agree), (2, 2));
        assert_eq!(truth.snap_errors, [0]);
        assert!(
            s.text()
                .contains("against the simulator's ground truth: 2 of 2 labels agree")
        );
        // Labelling goes on from the file: both presses loaded, press 3 shown.
        let again = prepare(&args(&path)).unwrap();
        assert_eq!(again.view.counts().loaded, 2);
        assert_eq!(again.view.presses()[again.view.current].index, 3);
        assert_eq!(again.view.labels(), rows);
    }
}
