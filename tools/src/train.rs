//! `snapcell train`: trains a snap-fit detector (Paper III) on recorded or
//! synthetic presses and writes its model file.

use std::path::{Path, PathBuf};

use serde::Serialize;
use snapfit::dataset::{self, Episode, split_halves};
use snapfit::model::{MAX_SIDE, Model};
use snapfit::search::{LiveResult, Row, SearchOptions, live, search, train_final};
use snapfit::synth::{SynthConfig, dataset as synthetic};

/// What to train on and how.
#[derive(Debug, Clone)]
pub struct TrainArgs {
    /// Where the model goes.
    pub out: PathBuf,
    /// Recorded presses (CSV); synthetic ones when `None`.
    pub data: Option<PathBuf>,
    /// Synthetic presses: how they are drawn.
    pub synth: SynthConfig,
    /// A fixed window (n_pre, n_post); the paper's search when `None`.
    pub window: Option<(usize, usize)>,
    /// Epochs per model.
    pub epochs: usize,
    /// Seed of the initial weights.
    pub seed: u64,
    /// Sample rate of the presses (Hz); synthetic ones are at 250 Hz.
    pub rate_hz: u32,
    /// Write the presses trained on as CSV here.
    pub export: Option<PathBuf>,
}

/// What `snapcell train` found (also its JSON report).
#[derive(Debug, Clone, Serialize)]
pub struct TrainReport {
    /// Where the presses came from.
    pub data: String,
    /// Presses for training and for the test.
    pub train_presses: usize,
    /// Presses of the test half.
    pub test_presses: usize,
    /// Every model tried (the paper's table), the final one last.
    pub rows: Vec<Row>,
    /// The final window.
    pub n_pre: usize,
    /// The final window.
    pub n_post: usize,
    /// The final model run live over the test presses.
    pub live: LiveResult,
    /// The model file written.
    pub model: PathBuf,
}

/// Parses `N_PRE,N_POST`.
pub fn parse_window(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("--window '{s}': expected N_PRE,N_POST, e.g. 5,3"))?;
    let num = |v: &str, what: &str| {
        v.trim()
            .parse::<usize>()
            .ok()
            .filter(|&x| x <= MAX_SIDE)
            .ok_or_else(|| format!("--window '{s}': {what} must be 0..={MAX_SIDE}"))
    };
    let w = (num(a, "N_PRE")?, num(b, "N_POST")?);
    if w == (0, 0) {
        return Err(format!(
            "--window '{s}': a window of one sample shows no transient"
        ));
    }
    Ok(w)
}

/// Reads the presses of a CSV file (errors name the file, line, column).
pub fn read_presses(path: &Path) -> Result<Vec<Episode>, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("{}: cannot read: {e}", path.display()))?;
    let eps = dataset::from_csv(&text).map_err(|e| format!("{}: {e}", path.display()))?;
    let snaps = eps.iter().filter(|e| e.snap.is_some()).count();
    if snaps < 2 {
        return Err(format!(
            "{}: {snaps} labelled snap(s); training needs at least 2 (one per half)",
            path.display()
        ));
    }
    Ok(eps)
}

/// Trains and writes the model; `progress` hears each row as it is done.
pub fn run(args: &TrainArgs) -> Result<TrainReport, String> {
    if args.data.is_none() && args.rate_hz != 250 {
        return Err(format!(
            "--rate-hz {}: the synthetic presses are sampled at 250 Hz",
            args.rate_hz
        ));
    }
    if !(1..=2000).contains(&args.rate_hz) {
        return Err(format!("--rate-hz {}: expected 1..=2000", args.rate_hz));
    }
    let (eps, data) = match &args.data {
        Some(p) => (read_presses(p)?, p.display().to_string()),
        None => (
            synthetic(&args.synth),
            format!(
                "synthetic: {} snaps, {} touches, {} joints, seed {}",
                args.synth.snaps, args.synth.touches, args.synth.joints, args.synth.seed
            ),
        ),
    };
    if let Some(p) = &args.export {
        supervisor::report::write_atomic(p, dataset::to_csv(&eps).as_bytes())
            .map_err(|e| format!("{}: cannot write: {e}", p.display()))?;
    }
    let n = eps[0].n;
    let (train, test) = split_halves(&eps);
    let mut opts = SearchOptions::default();
    opts.train.epochs = args.epochs;
    opts.train.seed = args.seed;
    opts.train.rate_hz = args.rate_hz;
    let (mut model, rows): (Model, Vec<Row>) = match args.window {
        Some((n_pre, n_post)) => {
            let (m, te) =
                train_final(&train, &test, n, n_pre, n_post, &opts).map_err(|e| e.to_string())?;
            let row = Row {
                n_pre,
                n_post,
                r: (opts.r_final != dataset::ALL).then_some(opts.r_final),
                test: snapfit::train::evaluate(&m, &te),
                live: live(&m, &test),
            };
            (m, vec![row])
        }
        None => {
            let r = search(&train, &test, n, &opts).map_err(|e| e.to_string())?;
            (r.model, r.rows)
        }
    };
    model.provenance.created_by = format!("snapcell train {}", env!("CARGO_PKG_VERSION"));
    model.provenance.data = format!("{data}; {}", model.provenance.data);
    model.save(&args.out).map_err(|e| e.to_string())?;
    let live_result = rows.last().map(|r| r.live.clone()).unwrap_or_default();
    Ok(TrainReport {
        data,
        train_presses: train.len(),
        test_presses: test.len(),
        n_pre: model.n_pre,
        n_post: model.n_post,
        rows,
        live: live_result,
        model: args.out.clone(),
    })
}

/// The report as the paper's table, a row per model.
pub fn table(r: &TrainReport) -> String {
    let mut s = format!(
        "{} ({} presses to train, {} to test)\nn_pre n_post   r      TP    TN  FP  FN  F1    live: detected / false alarms / missed\n",
        r.data, r.train_presses, r.test_presses
    );
    for row in &r.rows {
        let c = &row.test;
        s.push_str(&format!(
            "{:5} {:6} {:>5} {:5} {:5} {:3} {:3}  {:.2}  {} / {} / {}\n",
            row.n_pre,
            row.n_post,
            row.r.map_or("all".to_string(), |r| r.to_string()),
            c.tp,
            c.tn,
            c.fp,
            c.fn_,
            c.f1(),
            row.live.detected,
            row.live.false_positives,
            row.live.missed
        ));
    }
    s.push_str(&format!(
        "model: {} (n_pre {}, n_post {}: detection within {} ms of the peak)\n",
        r.model.display(),
        r.n_pre,
        r.n_post,
        4 * r.n_post
    ));
    s
}
