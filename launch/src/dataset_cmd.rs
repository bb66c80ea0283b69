//! `snapcell dataset from-mcap`: training presses cut from a recording
//! (issue 9, item 4).
//!
//! - **Episodes**: one per `/press_result` message (dmp publishes one when
//!   a press step ends), in press order: the joint states from its
//!   `start_seq` to its `stop_seq` and `--tail` states more (cut at the end
//!   of the recording), the torques `tau` of `/joint_state` (its `n_joints`
//!   channels). A labels row gives an episode its own `start_seq..=end_seq`.
//!   A press that began before the recording's first state is left out
//!   (said so); any state missing inside an episode is refused, naming the
//!   press and the seqs.
//! - **Labels**: with ground truth in the recording (`/snap_truth`, the
//!   simulated part's events), a press snapped at the `state_seq` of the
//!   SNAP event inside its episode, and did not snap where there is none.
//!   With `--labels FILE` ([`snapfit::labels`]), a labelled press takes the
//!   file's label; where both are, the file wins and the presses on which
//!   they disagree are counted. A press neither labels is refused.
//! - **Output**: [`snapfit::dataset::to_csv`], exactly what `snapcell train
//!   --data` reads, written through a temporary file (nothing is written on
//!   any error).

use std::collections::BTreeMap;
use std::path::Path;
use std::process::ExitCode;

use snapfit::dataset::Episode;
use snapfit::labels::Label;
use snapfit::rnn::MAX_CH;

use crate::cli::FromMcapArgs;
pub use crate::recording::{Bad, Recorded, read};
use crate::recording::{Bounds, bad};

/// Where the labels came from, and what was made.
#[derive(Debug, Default)]
pub struct Extracted {
    /// The episodes, in press order.
    pub episodes: Vec<Episode>,
    /// Presses left out, and why.
    pub left_out: Vec<String>,
    /// Episodes whose tail was cut at the end of the recording.
    pub tails_cut: usize,
    /// Labelled presses whose label differs from the ground truth: (press,
    /// label's snap_seq, truth's).
    pub disagree: Vec<(u32, Option<u64>, Option<u64>)>,
    /// Presses labelled by the file, and by the ground truth.
    pub from_labels: usize,
    /// ... by the ground truth.
    pub from_truth: usize,
}

/// The labels of a file, with the file's name for messages.
pub struct Labels<'a> {
    /// The file.
    pub file: &'a Path,
    /// Its rows.
    pub rows: &'a [Label],
}

fn seqs(r: Option<u64>) -> String {
    r.map_or_else(|| "no snap".into(), |s| format!("snap at {s}"))
}

/// Cuts the episodes of `rec` (see the module's documentation); `path`
/// names the recording in messages.
pub fn extract(
    rec: &Recorded,
    path: &Path,
    labels: Option<&Labels<'_>>,
    tail: u64,
) -> Result<Extracted, Bad> {
    if !rec.truth && labels.is_none() {
        return Err(bad(
            path,
            "no ground truth in the recording (no /snap_truth message: not a simulated part's) and no --labels file: give the presses' labels with --labels FILE (# snapcell labels v1)",
        ));
    }
    if rec.presses.is_empty() {
        return Err(bad(
            path,
            "no /press_result message: no press step ended while it recorded",
        ));
    }
    let Some(&(first, ref tau0)) = rec.states.first() else {
        return Err(bad(path, "no /joint_state message"));
    };
    let last = rec.states.last().map_or(first, |s| s.0);
    let n = tau0.len();
    if !(1..=MAX_CH).contains(&n) {
        return Err(bad(
            path,
            format!("/joint_state seq {first}: {n} torques, 1..={MAX_CH} supported"),
        ));
    }
    let by_press: BTreeMap<u32, &Label> = labels
        .map(|l| l.rows.iter().map(|r| (r.press, r)).collect())
        .unwrap_or_default();
    if let Some(l) = labels {
        let known: Vec<u32> = rec.presses.iter().map(|p| p.index).collect();
        if let Some(r) = l.rows.iter().find(|r| !known.contains(&r.press)) {
            return Err(Bad(format!(
                "{}: the row of press {} (states {}..={}): the recording {} has no such press (its presses: {})",
                l.file.display(),
                r.press,
                r.start_seq,
                r.end_seq,
                path.display(),
                list(&known)
            )));
        }
    }
    let mut out = Extracted::default();
    for p in &rec.presses {
        let label = by_press.get(&p.index).copied();
        let name = |l: Option<&Label>| match (l, labels) {
            (Some(_), Some(f)) => format!("press {} (the row in {})", p.index, f.file.display()),
            _ => format!("press {}", p.index),
        };
        let (a, b) = match label {
            Some(l) => {
                let (a, b) = (l.start_seq, l.end_seq);
                if a < first {
                    return Err(bad(
                        path,
                        format!(
                            "{}: its states {a}..={b} begin before the recording's first state {first}",
                            name(label)
                        ),
                    ));
                }
                if b > last {
                    return Err(bad(
                        path,
                        format!(
                            "{}: its states {a}..={b} reach past the recording's last state {last}",
                            name(label)
                        ),
                    ));
                }
                (a, b)
            }
            None => match rec.bounds(p, tail) {
                Bounds::Inside {
                    start,
                    end,
                    tail_cut,
                } => {
                    out.tails_cut += usize::from(tail_cut);
                    (start, end)
                }
                Bounds::BeforeRecording => {
                    out.left_out.push(format!(
                        "press {} began at state {}, before the recording's first state {first}",
                        p.index, p.start_seq
                    ));
                    continue;
                }
                Bounds::PastEnd => {
                    return Err(bad(
                        path,
                        format!(
                            "{}: its states {}..={} reach past the recording's last state {last}",
                            name(label),
                            p.start_seq,
                            p.stop_seq.saturating_add(tail)
                        ),
                    ));
                }
            },
        };
        let got = rec.span(a, b).map_err(|(from, to)| {
            bad(
                path,
                format!(
                    "{}: /joint_state seqs {from}..={to} are missing inside its episode {a}..={b} (a gap: the logger lost them)",
                    name(label)
                ),
            )
        })?;
        let want = got.len();
        let mut tau = Vec::with_capacity(want);
        for (seq, t) in got {
            if t.len() != n {
                return Err(bad(
                    path,
                    format!(
                        "/joint_state seq {seq}: {} torques, the first state has {n}",
                        t.len()
                    ),
                ));
            }
            let mut v = [0.0; MAX_CH];
            v[..n].copy_from_slice(t);
            tau.push(v);
        }
        let truth = if let Some(inside) = rec.truth_in(a, b) {
            if inside.len() > 1 {
                return Err(bad(
                    path,
                    format!(
                        "press {}: the ground truth has {} snaps inside its states {a}..={b} (at {}); one press snaps once",
                        p.index,
                        inside.len(),
                        list(&inside)
                    ),
                ));
            }
            Some(inside.first().copied())
        } else {
            None
        };
        let snap = match (label, truth) {
            (Some(l), t) => {
                out.from_labels += 1;
                if let Some(t) = t
                    && t != l.snap_seq
                {
                    out.disagree.push((p.index, l.snap_seq, t));
                }
                l.snap_seq
            }
            (None, Some(t)) => {
                out.from_truth += 1;
                t
            }
            (None, None) => {
                return Err(Bad(format!(
                    "{}: press {} (states {a}..={b}) has no row, and the recording {} has no ground truth: label every press",
                    labels.map_or_else(String::new, |l| l.file.display().to_string()),
                    p.index,
                    path.display()
                )));
            }
        };
        out.episodes.push(Episode {
            n,
            tau,
            snap: snap.map(|s| (s - a) as usize),
            kind: format!("press {} ({})", p.index, p.outcome),
        });
    }
    if out.episodes.is_empty() {
        return Err(bad(
            path,
            format!(
                "no press is whole in the recording: {}",
                out.left_out.join("; ")
            ),
        ));
    }
    Ok(out)
}

fn list<T: std::fmt::Display>(v: &[T]) -> String {
    let mut s: Vec<String> = v.iter().take(10).map(ToString::to_string).collect();
    if v.len() > 10 {
        s.push(format!("... {} in all", v.len()));
    }
    s.join(", ")
}

/// Reads the recording and the labels, extracts the episodes and writes
/// them; what was done, for the user.
pub fn from_mcap(a: &FromMcapArgs) -> Result<String, Bad> {
    let rec = read(&a.recording)?;
    let rows = match &a.labels {
        Some(f) => {
            let text =
                std::fs::read_to_string(f).map_err(|e| bad(f, format!("cannot read: {e}")))?;
            Some(snapfit::labels::from_csv(&text).map_err(|e| bad(f, e))?)
        }
        None => None,
    };
    let labels = match (&a.labels, &rows) {
        (Some(file), Some(rows)) => Some(Labels { file, rows }),
        _ => None,
    };
    let x = extract(&rec, &a.recording, labels.as_ref(), u64::from(a.tail))?;
    let csv = snapfit::dataset::to_csv(&x.episodes);
    supervisor::report::write_atomic(&a.out, csv.as_bytes())
        .map_err(|e| Bad(format!("{}: cannot write: {e}", a.out.display())))?;
    let snaps = x.episodes.iter().filter(|e| e.snap.is_some()).count();
    let rows: usize = x.episodes.iter().map(|e| e.tau.len()).sum();
    let mut s = format!(
        "{}: {} presses, {snaps} snapped, {rows} rows of {} torques; labels: {} from the ground truth, {} from {}",
        a.out.display(),
        x.episodes.len(),
        x.episodes[0].n,
        x.from_truth,
        x.from_labels,
        a.labels
            .as_ref()
            .map_or_else(|| "no labels file".into(), |f| f.display().to_string()),
    );
    if rec.truth && labels.is_some() {
        s.push_str(&format!(
            "\n{} of {} labelled presses disagree with the ground truth (the labels win)",
            x.disagree.len(),
            x.from_labels
        ));
        for (press, l, t) in x.disagree.iter().take(10) {
            s.push_str(&format!(
                "\n  press {press}: label {}, truth {}",
                seqs(*l),
                seqs(*t)
            ));
        }
    }
    if x.tails_cut > 0 {
        s.push_str(&format!(
            "\n{} episode(s) end at the recording's last state (less than --tail {} after the stop)",
            x.tails_cut, a.tail
        ));
    }
    for why in &x.left_out {
        s.push_str(&format!("\nleft out: {why}"));
    }
    if rec.torn {
        s.push_str(&format!(
            "\n{} ends torn (a killed logger's): read up to its last whole chunk",
            a.recording.display()
        ));
    }
    Ok(s)
}

/// `snapcell dataset from-mcap`.
pub fn run(a: &FromMcapArgs) -> ExitCode {
    match from_mcap(a) {
        Ok(s) => {
            println!("{s}");
            ExitCode::SUCCESS
        }
        Err(Bad(m)) => crate::usage(&m),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use logger::mcap_log::McapLog;
    use shared_types::{JointState, PressResult, SnapTruth};
    use std::path::PathBuf;

    /// Torques of state `seq`: joint j is `seq + j / 10`.
    fn state(seq: u64) -> JointState {
        let mut s = JointState::zeroed(3);
        s.seq = seq;
        s.stamp_ns = 1_000_000 * seq;
        for j in 0..3 {
            s.tau[j] = seq as f64 + j as f64 / 10.0;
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

    fn snap(state_seq: u64) -> SnapTruth {
        SnapTruth {
            event: SnapTruth::SNAP,
            state_seq,
            snap_force: 10.0,
            stamp_ns: 1_000_000 * state_seq + 2,
            ..SnapTruth::default()
        }
    }

    /// A recording of states `states` (less `skip`), presses 0 (states
    /// 20..=40) and 1 (60..=80), and with `truth` the simulator's events:
    /// press 0 snaps at 35, press 1 only touches.
    fn record(
        dir: &Path,
        states: std::ops::RangeInclusive<u64>,
        skip: &[u64],
        truth: bool,
    ) -> PathBuf {
        let mut log = McapLog::create(dir, "rec", BTreeMap::new(), 0).unwrap();
        for seq in states {
            if skip.contains(&seq) {
                continue;
            }
            log.joint_state(&state(seq)).unwrap();
            if truth && seq == 21 {
                let touch = SnapTruth {
                    event: SnapTruth::CONTACT,
                    state_seq: 21,
                    ..snap(21)
                };
                log.snap_truth(&touch).unwrap();
            }
            if truth && seq == 37 {
                log.snap_truth(&snap(35)).unwrap();
            }
            if seq == 40 {
                log.press_result(&press(0, 20, 40, PressResult::SNAP))
                    .unwrap();
            }
            if seq == 80 {
                log.press_result(&press(1, 60, 80, PressResult::TIMEOUT))
                    .unwrap();
            }
        }
        log.finish().unwrap()
    }

    fn label(press: u32, start_seq: u64, end_seq: u64, snap_seq: Option<u64>) -> Label {
        Label {
            press,
            start_seq,
            end_seq,
            snap_seq,
        }
    }

    #[test]
    fn presses_are_cut_and_labelled_from_the_ground_truth_and_read_back_by_snapfit() {
        let dir = tempfile::tempdir().unwrap();
        let path = record(dir.path(), 1..=200, &[], true);
        let rec = read(&path).unwrap();
        assert_eq!((rec.states.len(), rec.presses.len()), (200, 2));
        assert_eq!(rec.snaps, [35]);
        let x = extract(&rec, &path, None, 10).unwrap();
        assert_eq!((x.from_truth, x.from_labels, x.tails_cut), (2, 0, 0));
        let e = &x.episodes;
        // Press 0: states 20..=50 (stop 40 + tail 10), snap at 35.
        assert_eq!((e[0].n, e[0].tau.len(), e[0].snap), (3, 31, Some(15)));
        assert_eq!(e[0].tau[0][..3], [20.0, 20.1, 20.2]);
        assert_eq!(e[0].tau[15][0], 35.0, "the label is the truth's peak state");
        assert_eq!(e[0].kind, "press 0 (snap)");
        assert_eq!((e[1].tau.len(), e[1].snap), (31, None));
        assert_eq!(e[1].tau[0][0], 60.0);
        // What snapcell train reads: the same presses.
        let back = snapfit::dataset::from_csv(&snapfit::dataset::to_csv(e)).unwrap();
        assert_eq!(back.len(), 2);
        for (b, x) in back.iter().zip(e) {
            assert_eq!((b.n, &b.tau, b.snap), (x.n, &x.tau, x.snap));
        }
    }

    #[test]
    fn a_labels_file_labels_a_recording_without_truth_and_wins_over_the_truth() {
        let dir = tempfile::tempdir().unwrap();
        let file = Path::new("labels.csv");
        // No truth: the labels, with their own episode bounds.
        let path = record(dir.path(), 1..=200, &[], false);
        let rec = read(&path).unwrap();
        assert!(!rec.truth);
        let rows = [label(0, 18, 45, Some(33)), label(1, 60, 90, None)];
        let l = Labels { file, rows: &rows };
        let x = extract(&rec, &path, Some(&l), 10).unwrap();
        assert_eq!((x.from_labels, x.from_truth), (2, 0));
        assert!(x.disagree.is_empty());
        assert_eq!(
            (x.episodes[0].tau.len(), x.episodes[0].snap),
            (28, Some(15))
        );
        assert_eq!(x.episodes[0].tau[15][0], 33.0);
        assert_eq!((x.episodes[1].tau.len(), x.episodes[1].snap), (31, None));
        // An unlabelled press without truth is refused, naming it.
        let l = Labels {
            file,
            rows: &rows[..1],
        };
        let Bad(m) = extract(&rec, &path, Some(&l), 10).unwrap_err();
        assert!(
            m.starts_with("labels.csv: press 1 (states 60..=90) has no row, and the recording")
                && m.ends_with("has no ground truth: label every press"),
            "{m}"
        );
        // With truth too: the labels win, and the disagreements are counted
        // (press 0 at 33 against 35; press 1 agrees: no snap).
        let tpath = record(&dir.path().join("t"), 1..=200, &[], true);
        let rec = read(&tpath).unwrap();
        let l = Labels { file, rows: &rows };
        let x = extract(&rec, &tpath, Some(&l), 10).unwrap();
        assert_eq!(x.disagree, [(0, Some(33), Some(35))]);
        assert_eq!(
            x.episodes[0].snap,
            Some(15),
            "the label's 33, not the truth's 35"
        );
        // A labelled press and one from the truth.
        let l = Labels {
            file,
            rows: &rows[1..],
        };
        let x = extract(&rec, &tpath, Some(&l), 10).unwrap();
        assert_eq!((x.from_labels, x.from_truth), (1, 1));
        assert_eq!(x.episodes[0].snap, Some(15));
    }

    #[test]
    fn bad_rows_gaps_and_missing_labels_are_refused_naming_file_and_seq() {
        let dir = tempfile::tempdir().unwrap();
        let file = Path::new("labels.csv");
        let path = record(dir.path(), 1..=200, &[], false);
        let rec = read(&path).unwrap();
        let err = |rows: &[Label]| {
            let l = Labels { file, rows };
            extract(&rec, &path, Some(&l), 10).unwrap_err().0
        };
        let m = err(&[label(0, 18, 45, None), label(7, 100, 120, None)]);
        assert!(
            m.starts_with("labels.csv: the row of press 7 (states 100..=120): the recording ")
                && m.ends_with("has no such press (its presses: 0, 1)"),
            "{m}"
        );
        let m = err(&[label(0, 150, 250, None), label(1, 60, 80, None)]);
        assert!(
            m.contains("press 0 (the row in labels.csv): its states 150..=250 reach past the recording's last state 200"),
            "{m}"
        );
        // Neither truth nor labels.
        let Bad(m) = extract(&rec, &path, None, 10).unwrap_err();
        assert!(
            m.contains("no ground truth in the recording") && m.contains("and no --labels file"),
            "{m}"
        );
        // A gap in the states inside an episode (the logger lost 30..=32).
        let gap = record(&dir.path().join("g"), 1..=200, &[30, 31, 32], true);
        let rec = read(&gap).unwrap();
        let Bad(m) = extract(&rec, &gap, None, 10).unwrap_err();
        assert!(
            m.ends_with("press 0: /joint_state seqs 30..=32 are missing inside its episode 20..=50 (a gap: the logger lost them)"),
            "{m}"
        );
        // A gap outside every episode is fine.
        let ok = record(&dir.path().join("o"), 1..=200, &[5, 150], true);
        assert_eq!(
            extract(&read(&ok).unwrap(), &ok, None, 10)
                .unwrap()
                .episodes
                .len(),
            2
        );
    }

    #[test]
    fn the_recordings_ends_a_press_before_it_and_a_tail_after_it() {
        let dir = tempfile::tempdir().unwrap();
        // Recording from state 25 (press 0 began at 20) to 85 (press 1's
        // tail would reach 90).
        let path = record(dir.path(), 25..=85, &[], true);
        let rec = read(&path).unwrap();
        let x = extract(&rec, &path, None, 10).unwrap();
        assert_eq!(x.episodes.len(), 1);
        assert_eq!(
            x.left_out,
            ["press 0 began at state 20, before the recording's first state 25"]
        );
        assert_eq!((x.tails_cut, x.episodes[0].tau.len()), (1, 26));
        assert_eq!(x.episodes[0].kind, "press 1 (timeout)");
    }

    #[test]
    fn not_an_mcap_a_truncated_one_and_states_out_of_order_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("presses.csv");
        std::fs::write(&csv, "# snapcell presses v1\n").unwrap();
        let Bad(m) = read(&csv).unwrap_err();
        assert!(
            m.ends_with("presses.csv: not an MCAP file (it does not begin with the MCAP magic)"),
            "{m}"
        );
        // A finished recording cut short: refused; as a .part it is read.
        let path = record(dir.path(), 1..=200, &[], true);
        let bytes = std::fs::read(&path).unwrap();
        for cut in [bytes.len() - 30, bytes.len() / 2] {
            let short = dir.path().join("short.mcap");
            std::fs::write(&short, &bytes[..cut]).unwrap();
            let Bad(m) = read(&short).unwrap_err();
            assert!(
                m.contains("short.mcap: ") && m.contains("truncated"),
                "{cut}: {m}"
            );
        }
        // States out of order.
        let mut log = McapLog::create(&dir.path().join("x"), "rec", BTreeMap::new(), 0).unwrap();
        for seq in [1, 2, 4, 3] {
            log.joint_state(&state(seq)).unwrap();
        }
        let odd = log.finish().unwrap();
        let Bad(m) = read(&odd).unwrap_err();
        assert!(
            m.ends_with("/joint_state seq 3 after seq 4: the states are out of order"),
            "{m}"
        );
    }

    #[test]
    fn a_killed_loggers_part_file_is_read_up_to_its_last_chunk() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = McapLog::create(dir.path(), "live", BTreeMap::new(), 0).unwrap();
        for seq in 1..=100 {
            log.joint_state(&state(seq)).unwrap();
            if seq == 40 {
                log.press_result(&press(0, 20, 40, PressResult::SNAP))
                    .unwrap();
                log.snap_truth(&snap(35)).unwrap();
            }
            if seq % 25 == 0 {
                log.checkpoint().unwrap();
            }
        }
        // Killed: no finish; the .part holds the checkpointed chunks.
        let part = log.part_path().to_path_buf();
        std::mem::forget(log);
        let rec = read(&part).unwrap();
        assert_eq!(rec.states.len(), 100);
        let x = extract(&rec, &part, None, 50).unwrap();
        assert_eq!(
            (x.episodes[0].tau.len(), x.episodes[0].snap),
            (71, Some(15))
        );
    }
}
