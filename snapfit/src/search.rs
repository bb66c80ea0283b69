//! The paper's search for the window (n_pre, n_post), its final training,
//! and the live evaluation over whole presses.

use serde::{Deserialize, Serialize};
use shared_types::JointState;

use crate::dataset::{Episode, windows};
use crate::detector::RnnDetector;
use crate::metrics::Confusion;
use crate::model::{MAX_SIDE, Model};
use crate::train::{TrainError, TrainOptions, evaluate, train};

/// How to search.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchOptions {
    /// Negatives per snap while searching (the paper: r = 20).
    pub r_search: usize,
    /// Negatives per snap for the final model (the paper: r = 100).
    pub r_final: usize,
    /// Largest n_pre = n_post tried (the paper: 30).
    pub max_side: usize,
    /// Training options of every model.
    pub train: TrainOptions,
}

impl Default for SearchOptions {
    fn default() -> Self {
        Self {
            r_search: 20,
            r_final: 100,
            max_side: MAX_SIDE,
            train: TrainOptions::default(),
        }
    }
}

/// One row of the paper's table.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// Samples before the peak.
    pub n_pre: usize,
    /// Samples after it.
    pub n_post: usize,
    /// Negatives per snap of the sets.
    pub r: usize,
    /// Result on the test set.
    pub test: Confusion,
}

/// What the search found.
#[derive(Debug, Clone)]
pub struct SearchResult {
    /// Every model tried, in order; the last is the final one.
    pub rows: Vec<Row>,
    /// The final model (chosen window, trained with `r_final`).
    pub model: Model,
}

/// Runs the paper's procedure: n_pre = n_post = 1, 2, … until F₁ = 1 on the
/// test set (or `max_side`, keeping the best); then lowers n_post while F₁
/// stays 1; then trains the final model on the chosen window with
/// `r_final` negatives per snap.
pub fn search(
    train_eps: &[Episode],
    test_eps: &[Episode],
    n: usize,
    opts: &SearchOptions,
) -> Result<SearchResult, TrainError> {
    let mut rows = Vec::new();
    let mut run =
        |n_pre: usize, n_post: usize, r: usize| -> Result<(Model, Confusion), TrainError> {
            let tr = windows(train_eps, n_pre, n_post, r);
            let te = windows(test_eps, n_pre, n_post, r);
            let model = train(&tr, n, n_pre, n_post, &opts.train)?.model;
            let test = evaluate(&model, &te);
            rows.push(Row {
                n_pre,
                n_post,
                r,
                test,
            });
            Ok((model, test))
        };
    let mut best = (0.0, 1);
    let mut side = None;
    for k in 1..=opts.max_side {
        let f1 = run(k, k, opts.r_search)?.1.f1();
        if f1 > best.0 {
            best = (f1, k);
        }
        if f1 == 1.0 {
            side = Some(k);
            break;
        }
    }
    let n_pre = side.unwrap_or(best.1);
    let mut n_post = n_pre;
    if side.is_some() {
        while n_post > 0 {
            if run(n_pre, n_post - 1, opts.r_search)?.1.f1() < 1.0 {
                break;
            }
            n_post -= 1;
        }
    }
    let (mut model, test) = run(n_pre, n_post, opts.r_final)?;
    model.provenance.test = test.row();
    Ok(SearchResult { rows, model })
}

/// How a model did over whole presses, classifying at every sample the
/// window that ends there (as live).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LiveResult {
    /// Presses that snapped.
    pub snaps: usize,
    /// Snaps whose first detection came with the transient in its window.
    pub detected: usize,
    /// First detections before any snap (or in a press that never snapped).
    pub false_positives: usize,
    /// Snaps never detected.
    pub missed: usize,
    /// First detection minus peak, in samples, per detected snap.
    pub delays: Vec<i64>,
}

/// Runs `model` over each press as a live classifier would and judges its
/// first detection: with the peak in its window (a detection, delayed by
/// `first − peak` samples) or before (a false positive).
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
            (Some(peak), Some(k)) if k + model.n_pre >= peak => {
                out.snaps += 1;
                out.detected += 1;
                out.delays.push(k as i64 - peak as i64);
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
