//! The paper's search for the window (n_pre, n_post), its final training,
//! and the live evaluation over whole presses.

use serde::{Deserialize, Serialize};
use shared_types::JointState;

use crate::dataset::{Episode, LabeledWindow, windows};
use crate::detector::RnnDetector;
use crate::metrics::Confusion;
use crate::model::{MAX_SIDE, Model};
use crate::train::{TrainError, TrainOptions, evaluate, train};

/// How to search.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchOptions {
    /// Negatives per snap while searching (the paper: r = 20).
    pub r_search: usize,
    /// Negatives per snap for the final model (the paper: r = 100; here by
    /// default every window before the snap, [`crate::dataset::ALL`]).
    pub r_final: usize,
    /// Largest n_pre = n_post tried (the paper: 30).
    pub max_side: usize,
    /// Rounds of hard-negative mining for the final model: run it over the
    /// training presses as live, add every false alarm as a negative,
    /// train again (0 = the paper's procedure).
    pub mining_rounds: usize,
    /// Training options of every model.
    pub train: TrainOptions,
}

impl Default for SearchOptions {
    fn default() -> Self {
        Self {
            r_search: 20,
            r_final: crate::dataset::ALL,
            max_side: MAX_SIDE,
            mining_rounds: 3,
            train: TrainOptions::default(),
        }
    }
}

/// One row of the paper's table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Samples before the peak.
    pub n_pre: usize,
    /// Samples after it.
    pub n_post: usize,
    /// Negative windows per snap asked for (`None`: every one there is).
    pub r: Option<usize>,
    /// Result on the test set's windows (the paper's table).
    pub test: Confusion,
    /// The same model run live over the test presses (every sample).
    pub live: LiveResult,
}

impl Row {
    /// Perfect: F₁ = 1 on the test windows, and live over the test presses
    /// every snap detected without a false alarm.
    pub fn perfect(&self) -> bool {
        self.test.f1() == 1.0 && self.live.false_positives == 0 && self.live.missed == 0
    }
}

/// What the search found.
#[derive(Debug, Clone)]
pub struct SearchResult {
    /// Every model tried, in order; the last is the final one.
    pub rows: Vec<Row>,
    /// The final model (chosen window, trained with `r_final`).
    pub model: Model,
}

/// Runs the paper's procedure: n_pre = n_post = 1, 2, … until the model is
/// perfect on the test set (or `max_side`, keeping the best); then lowers
/// n_post while it stays perfect; then trains the final model on the chosen
/// window with `r_final` negatives per snap and hard-negative mining.
///
/// "Perfect" is the paper's F₁ = 1 on the test windows and, beyond the
/// paper, no false alarm and no missed snap when the model runs live over
/// the test presses: non-overlapping test windows see a transient at one
/// offset only, the live detector at every offset.
pub fn search(
    train_eps: &[Episode],
    test_eps: &[Episode],
    n: usize,
    opts: &SearchOptions,
) -> Result<SearchResult, TrainError> {
    let mut rows = Vec::new();
    let mut run = |n_pre: usize, n_post: usize, r: usize| -> Result<Row, TrainError> {
        let tr = windows(train_eps, n_pre, n_post, r);
        let te = windows(test_eps, n_pre, n_post, r);
        let model = train(&tr, n, n_pre, n_post, &opts.train)?.model;
        let row = Row {
            n_pre,
            n_post,
            r: (r != crate::dataset::ALL).then_some(r),
            test: evaluate(&model, &te),
            live: live(&model, test_eps),
        };
        rows.push(row.clone());
        Ok(row)
    };
    let mut best = (0.0, 1);
    let mut side = None;
    for k in 1..=opts.max_side {
        let row = run(k, k, opts.r_search)?;
        if row.test.f1() > best.0 {
            best = (row.test.f1(), k);
        }
        if row.perfect() {
            side = Some(k);
            break;
        }
    }
    let n_pre = side.unwrap_or(best.1);
    let mut n_post = n_pre;
    if side.is_some() {
        while n_post > 0 {
            if !run(n_pre, n_post - 1, opts.r_search)?.perfect() {
                break;
            }
            n_post -= 1;
        }
    }
    let (mut model, te) = train_final(train_eps, test_eps, n, n_pre, n_post, opts)?;
    let test = evaluate(&model, &te);
    rows.push(Row {
        n_pre,
        n_post,
        r: (opts.r_final != crate::dataset::ALL).then_some(opts.r_final),
        test,
        live: live(&model, test_eps),
    });
    model.provenance.test = test.row();
    Ok(SearchResult { rows, model })
}

/// Trains the final model on a chosen window: `r_final` negatives per
/// snap, then `mining_rounds` rounds of hard-negative mining over the
/// training presses. Returns it with the test windows it is judged on.
pub fn train_final(
    train_eps: &[Episode],
    test_eps: &[Episode],
    n: usize,
    n_pre: usize,
    n_post: usize,
    opts: &SearchOptions,
) -> Result<(Model, Vec<LabeledWindow>), TrainError> {
    let mut set = windows(train_eps, n_pre, n_post, opts.r_final);
    let te = windows(test_eps, n_pre, n_post, opts.r_final);
    let mut model = train(&set, n, n_pre, n_post, &opts.train)?.model;
    let mut mined = 0;
    for _ in 0..opts.mining_rounds {
        let hard = false_alarms(&model, train_eps);
        if hard.is_empty() {
            break;
        }
        mined += hard.len();
        set.extend(hard);
        model = train(&set, n, n_pre, n_post, &opts.train)?.model;
    }
    model.provenance.data = format!(
        "{} training presses, {} windows ({mined} mined hard negatives)",
        train_eps.len(),
        set.len()
    );
    model.provenance.test = evaluate(&model, &te).row();
    Ok((model, te))
}

/// Every window of the presses (one ending at each sample, as live) that
/// `model` calls a snap although it ends before the snap's positive window
/// starts, or lies in a press that never snaps: the hard negatives.
pub fn false_alarms(model: &Model, episodes: &[Episode]) -> Vec<LabeledWindow> {
    let t = model.window();
    let mut out = Vec::new();
    for (e, ep) in episodes.iter().enumerate() {
        let quiet_until = ep
            .snap
            .map_or(ep.tau.len(), |peak| peak.saturating_sub(model.n_pre));
        for end in t..=quiet_until {
            let raw = &ep.tau[end - t..end];
            if model.probability(raw.iter().copied()) > model.threshold {
                out.push(LabeledWindow {
                    raw: raw.to_vec(),
                    positive: false,
                    episode: e,
                    start: end - t,
                });
            }
        }
    }
    out
}

/// How a model did over whole presses, classifying at every sample the
/// window that ends there (as live).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LiveResult {
    /// Presses that snapped.
    pub snaps: usize,
    /// Snaps whose first detection's window overlapped the snap's positive
    /// window.
    pub detected: usize,
    /// First detections before any snap (or in a press that never snapped).
    pub false_positives: usize,
    /// Snaps never detected, or first detected only after that.
    pub missed: usize,
    /// First detection minus peak, in samples, per detected snap.
    pub delays: Vec<i64>,
}

/// Runs `model` over each press as a live classifier would and judges its
/// first detection: a window overlapping the snap's positive window is a
/// detection (delayed by `first − peak` samples; negative when the window
/// caught the drop before its end), an earlier one a false alarm, a later
/// one a miss.
pub fn live(model: &Model, episodes: &[Episode]) -> LiveResult {
    let mut out = LiveResult::default();
    for e in episodes {
        let mut det = RnnDetector::new(model.clone(), 0, 0);
        let first = e.tau.iter().enumerate().find_map(|(k, tau)| {
            let mut s = JointState::zeroed(e.n as u32);
            s.seq = k as u64;
            s.tau = *tau;
            (det.step(&s).decision == 1).then_some(k)
        });
        match (e.snap, first) {
            // The window ending at k overlaps the snap's positive window.
            (Some(peak), Some(k))
                if k + model.n_pre >= peak && k < peak + model.n_post + model.window() =>
            {
                out.snaps += 1;
                out.detected += 1;
                out.delays.push(k as i64 - peak as i64);
            }
            (Some(peak), Some(k)) if k > peak => {
                // First detected long after the snap: as good as missed.
                out.snaps += 1;
                out.missed += 1;
            }
            (Some(_), Some(_)) => {
                out.snaps += 1;
                out.false_positives += 1;
            }
            (Some(_), None) => {
                out.snaps += 1;
                out.missed += 1;
            }
            (None, Some(_)) => out.false_positives += 1,
            (None, None) => {}
        }
    }
    out
}
