//! The account of a labelling session: counts, time and keys per press,
//! and the labels against the simulator's ground truth.

use std::time::Duration;

use serde::Serialize;

use super::Prepared;
use super::view::{self, Decided, How};

/// The session's account, printed on exit (and `--summary` as JSON).
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// The recording.
    pub recording: String,
    /// The labels file.
    pub labels_file: String,
    /// Presses shown.
    pub presses: usize,
    /// Presses with a label.
    pub labelled: usize,
    /// Labelled by hand in this session.
    pub by_hand: usize,
    /// Suggestions accepted.
    pub accepted: usize,
    /// Suggestions rejected (or overruled by a hand label).
    pub rejected: usize,
    /// Labels from the file, unchanged.
    pub loaded: usize,
    /// Presses without a label.
    pub left: usize,
    /// Presses the tool could not show, and why.
    pub left_out: Vec<String>,
    /// The model of the suggestions (None: off).
    pub model: Option<String>,
    /// Labels by hand before the first suggestion.
    pub suggest_after: usize,
    /// The habit offset applied to the suggestions (states).
    pub habit_offset: i64,
    /// The model's suggestions against the labels by hand: agreeing, of.
    pub model_agreement: (usize, usize),
    /// The session's length (s).
    pub session_s: f64,
    /// Presses decided in this session.
    pub decided_now: usize,
    /// Mean time per press decided in this session (s): shown without a
    /// label until decided.
    pub seconds_per_press: Option<f64>,
    /// Its median.
    pub seconds_per_press_median: Option<f64>,
    /// Mean of the presses labelled by hand.
    pub seconds_per_press_by_hand: Option<f64>,
    /// Mean of the presses whose suggestion was accepted.
    pub seconds_per_press_accepted: Option<f64>,
    /// Keys per press decided in this session (typed while it was shown
    /// without a label, the deciding key included).
    pub keys_per_press: Option<f64>,
    /// Of the presses labelled by hand.
    pub keys_per_press_by_hand: Option<f64>,
    /// Of the presses whose suggestion was accepted.
    pub keys_per_press_accepted: Option<f64>,
    /// Every key of the session.
    pub keys_total: u64,
    /// The labels against the simulator's ground truth (None: it has none).
    pub truth: Option<TruthCheck>,
}

/// The labels against the recording's ground truth.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TruthCheck {
    /// Labelled presses compared.
    pub compared: usize,
    /// Of those, agreeing: both no snap, or snaps within 2 states.
    pub agree: usize,
    /// Label − true peak of every snap both call a snap (states), sorted.
    pub snap_errors: Vec<i64>,
    /// Accepted suggestions compared, and agreeing.
    pub accepted: (usize, usize),
    /// Hand labels compared, and agreeing.
    pub by_hand: (usize, usize),
    /// The presses that disagree: "press N: label ..., truth ...".
    pub disagree: Vec<String>,
}

fn mean(v: &[f64]) -> Option<f64> {
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn median(v: &[f64]) -> Option<f64> {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => None,
        n if n % 2 == 1 => Some(v[n / 2]),
        n => Some((v[n / 2 - 1] + v[n / 2]) / 2.0),
    }
}

/// The account of a session of `view` over `rec`, `session` long.
pub fn summary(p: &Prepared, session: Duration) -> Summary {
    let v = &p.view;
    let c = v.counts();
    let (mut secs, mut hand_s, mut acc_s) = (Vec::new(), Vec::new(), Vec::new());
    let (mut keys, mut hand_k, mut acc_k) = (Vec::new(), Vec::new(), Vec::new());
    for (i, d) in v.decided().iter().enumerate() {
        let Some(d) = d else { continue };
        if !v.decided_now(i) {
            continue;
        }
        let s = v.spent(i).as_secs_f64();
        let k = f64::from(v.keys(i));
        secs.push(s);
        keys.push(k);
        match d.how {
            How::Hand => {
                hand_s.push(s);
                hand_k.push(k);
            }
            How::Accepted => {
                acc_s.push(s);
                acc_k.push(k);
            }
            How::Loaded => {}
        }
    }
    let truth = p.rec.truth.then(|| {
        let mut t = TruthCheck::default();
        for (press, d) in v.presses().iter().zip(v.decided()) {
            let Some(Decided { snap, how }) = *d else {
                continue;
            };
            let truth = p
                .rec
                .truth_in(press.start, press.end)
                .and_then(|s| s.first().copied());
            let ok = view::agree(snap, truth);
            t.compared += 1;
            t.agree += usize::from(ok);
            if let (Some(l), Some(s)) = (snap, truth) {
                t.snap_errors.push(l as i64 - s as i64);
            }
            let slot = match how {
                How::Accepted => Some(&mut t.accepted),
                How::Hand => Some(&mut t.by_hand),
                How::Loaded => None,
            };
            if let Some(slot) = slot {
                slot.0 += 1;
                slot.1 += usize::from(ok);
            }
            if !ok {
                let say = |s: Option<u64>| s.map_or("no snap".into(), |s| format!("snap at {s}"));
                t.disagree.push(format!(
                    "press {}: label {}, truth {}",
                    press.index,
                    say(snap),
                    say(truth)
                ));
            }
        }
        t.snap_errors.sort_unstable();
        t
    });
    let keys_total = u64::from(v.review_keys())
        + (0..v.presses().len())
            .map(|i| u64::from(v.keys(i)))
            .sum::<u64>();
    Summary {
        recording: v.recording.clone(),
        labels_file: p.out.display().to_string(),
        presses: v.presses().len(),
        labelled: v.presses().len() - c.left,
        by_hand: c.by_hand,
        accepted: c.accepted,
        rejected: c.rejected,
        loaded: c.loaded,
        left: c.left,
        left_out: p.left_out.clone(),
        model: p.model.as_ref().map(|m| m.display().to_string()),
        suggest_after: p.suggest_after,
        habit_offset: v.offset(),
        model_agreement: v.model_agreement(),
        session_s: session.as_secs_f64(),
        decided_now: secs.len(),
        seconds_per_press: mean(&secs),
        seconds_per_press_median: median(&secs),
        seconds_per_press_by_hand: mean(&hand_s),
        seconds_per_press_accepted: mean(&acc_s),
        keys_per_press: mean(&keys),
        keys_per_press_by_hand: mean(&hand_k),
        keys_per_press_accepted: mean(&acc_k),
        keys_total,
        truth,
    }
}

impl Summary {
    /// The summary for a person.
    pub fn text(&self) -> String {
        let f = |x: Option<f64>| x.map_or("-".into(), |x| format!("{x:.2}"));
        let mut s = format!(
            "{}: {} of {} presses labelled ({} by hand, {} suggestions accepted, {} rejected, {} loaded), {} left",
            self.labels_file,
            self.labelled,
            self.presses,
            self.by_hand,
            self.accepted,
            self.rejected,
            self.loaded,
            self.left
        );
        s.push_str(&format!(
            "\ntime per press: mean {} s, median {} s (by hand {} s, accepted suggestions {} s) over {} presses decided in {:.1} s; keys per press {} (by hand {}, accepted {})",
            f(self.seconds_per_press),
            f(self.seconds_per_press_median),
            f(self.seconds_per_press_by_hand),
            f(self.seconds_per_press_accepted),
            self.decided_now,
            self.session_s,
            f(self.keys_per_press),
            f(self.keys_per_press_by_hand),
            f(self.keys_per_press_accepted),
        ));
        match &self.model {
            Some(m) => s.push_str(&format!(
                "\nsuggestions: {m}, after {} labels by hand; the model agrees with {} of {} labels by hand; habit offset {:+}",
                self.suggest_after, self.model_agreement.0, self.model_agreement.1, self.habit_offset
            )),
            None => s.push_str("\nsuggestions: off"),
        }
        if let Some(t) = &self.truth {
            s.push_str(&format!(
                "\nagainst the simulator's ground truth: {} of {} labels agree (no snap both, or snaps within 2 states); accepted suggestions {} of {}, by hand {} of {}; label − true peak of the snaps: {}",
                t.agree,
                t.compared,
                t.accepted.1,
                t.accepted.0,
                t.by_hand.1,
                t.by_hand.0,
                span(&t.snap_errors)
            ));
            for d in t.disagree.iter().take(10) {
                s.push_str(&format!("\n  {d}"));
            }
        }
        for why in &self.left_out {
            s.push_str(&format!("\nleft out: {why}"));
        }
        s
    }
}

fn span(v: &[i64]) -> String {
    match (v.first(), v.last()) {
        (Some(a), Some(b)) => format!("{a}..={b} over {}", v.len()),
        _ => "none".into(),
    }
}
