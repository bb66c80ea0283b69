//! `correction`: correcting the last part of a DMP by demonstration (Paper I).
//!
//! Pure computation, no IPC, no global state, no printing: usable from any
//! thread of a running process.
//!
//! Inputs (methods.md, Paper I): the deficient trajectory y_d (K rows, what the
//! DMP produced), the whole corrective demonstration (N rows) and the row
//! `split` where the operator pressed "mark"; y_cr = corrective rows
//! `split..N`. Trajectories are row-major, `dims` values per row (1..=7), one
//! row per 4 ms sample.
//!
//! 1. M: the number of deficient rows kept, by [`nearest_sample`] (or
//!    [`Problem::retain_until`]); y_dr = y_d rows 0..M.
//! 2. y_m = argmin ‖y_dr − y_m‖₂ + λ‖Δ²y_m‖₂ subject to y_m^M = y_cr¹ and
//!    y_m^M − y_m^{M−1} = y_cr² − y_cr¹ (norms not squared, all joints
//!    together: a second-order cone programme), by the exact banded fast path
//!    ([`FastSolver`]) or clarabel ([`cone`]).
//! 3. merged = y_m followed by y_cr; [`fit_merged`] fits one new DMP to it.
//!
//! Rows in messages are 0-based (as in the CSV files, header excluded);
//! y_cr¹ is corrective row `split`, y_m^M is row M − 1 of y_m.

#![warn(missing_docs)]
// Row/joint loops index several parallel arrays by the same indices.
#![allow(clippy::needless_range_loop)]

pub mod cone;
pub mod fast;

pub use fast::{FastCase, FastInfo, FastSolver, straight_line_lambda};
use motion::MAX_JOINTS;
use motion::dmp::{Dmp, DmpError, DmpParams};
use std::time::Instant;

/// Smallest M (retained deficient rows): the end constraints fix y_m's last
/// two rows, so at least one row must be free for the smoothing to act on, and
/// Δ²y_m needs three rows to have a single entry.
pub const MIN_RETAINED: usize = 3;

/// Number of DMP basis functions [`fit_merged`] uses: motion's maximum, 50.
/// The default 15 follow the corrective part of a 2.5–5 s merged trajectory
/// within 2.4·10⁻² rad only (the DMP lags where the hand stops); 50 halve
/// that (see the crate's test `fitted_dmp_follows_the_corrective_part`).
pub const MERGED_BASIS: usize = motion::dmp::MAX_BASIS;

/// The λ the command line and the cell use unless told otherwise. With
/// 4 ms samples ‖Δ²y‖ is small (a smooth trajectory's second differences
/// are its acceleration times 16·10⁻⁶ s²), so λ = 1 smooths the junction
/// over a few tens of samples while y_m stays close to y_dr elsewhere (the
/// scenarios of `tools::paper1` succeed 50 of 50 with it).
pub const DEFAULT_LAMBDA: f64 = 1.0;

/// A correction problem. Trajectories are row-major: rows of `dims` values
/// (1..=7), one row per 4 ms sample.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// Columns per row (joints), 1..=[`MAX_JOINTS`].
    pub dims: usize,
    /// K rows: y_d.
    pub deficient: &'a [f64],
    /// N rows: the whole corrective demonstration.
    pub corrective: &'a [f64],
    /// Row of `corrective` where y_cr starts (the operator's mark), 0-based.
    pub split: usize,
    /// λ > 0, the weight of ‖Δ²y_m‖₂.
    pub lambda: f64,
    /// Overrides the automatic M (number of deficient rows kept), in
    /// [`MIN_RETAINED`]..=K.
    pub retain_until: Option<usize>,
}

/// Which solver [`correct`] uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Solver {
    /// The fast path; clarabel if the fast path fails its own checks
    /// ([`Report::fallback`] says why).
    #[default]
    Auto,
    /// The exact banded fast path only.
    Fast,
    /// clarabel only (the reference).
    Clarabel,
}

/// What a correction did (serialised as the `--json` report).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Report {
    /// M, the number of deficient rows kept (y_dr = y_d rows 0..M).
    pub retained_until: usize,
    /// λ.
    pub lambda: f64,
    /// "fast" or "clarabel": the solver whose y_m this is.
    pub solver: String,
    /// Wall time of the solve in ms (for Auto with a fallback: both attempts).
    pub solve_ms: f64,
    /// ‖y_dr − y_m‖₂ (all joints together).
    pub deviation: f64,
    /// ‖Δ²y_m‖₂.
    pub second_difference: f64,
    /// deviation + λ·second_difference.
    pub objective: f64,
    /// max_j |y_m^M − y_cr¹|.
    pub end_point_residual: f64,
    /// max_j |(y_m^M − y_m^{M−1}) − (y_cr² − y_cr¹)|.
    pub end_direction_residual: f64,
    /// Why Auto fell back to clarabel, if it did.
    pub fallback: Option<String>,
    /// Solver iterations (fast path: function evaluations; clarabel:
    /// interior-point iterations).
    pub iterations: u32,
    /// The fast path's case: "interior" (both norms nonzero), "straight line"
    /// (λ so large that Δ²y_m = 0) or "unchanged" (y_m = y_dr); `None` for clarabel.
    pub case: Option<String>,
    /// clarabel's final status ("Solved" or "AlmostSolved") when clarabel
    /// produced y_m; `None` for the fast path.
    pub solver_status: Option<String>,
    /// What the exact polish of clarabel's answer did ("straight line": the
    /// apex certificate held; "refined, N Newton steps"; see [`cone`]);
    /// `None` for the fast path.
    pub polish: Option<String>,
    /// max |Δy_m| by which the polish moved clarabel's own answer; `None`
    /// for the fast path.
    pub polish_change: Option<f64>,
    /// The fast path's equivalent weight μ of the squared problem
    /// ‖y_dr − y‖² + μ‖Δ²y‖² (`None` for the straight line and clarabel).
    pub mu: Option<f64>,
}

/// The result of [`correct`].
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// The report.
    pub report: Report,
    /// y_m, M rows.
    pub smoothed: Vec<f64>,
    /// y_m then y_cr (M + N − split rows). y_cr's first row equals y_m's last
    /// (the end-point constraint), so the junction sample appears twice, as
    /// in the thesis ("y_cr was appended on y_m").
    pub merged: Vec<f64>,
}

/// Every way a correction can fail. Rows and columns are 0-based.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CorrectionError {
    /// `dims` is outside 1..=7.
    #[error("dims is {0}: a trajectory must have 1..={MAX_JOINTS} columns")]
    Dims(usize),
    /// A trajectory's length is not a multiple of `dims`.
    #[error("{input}: {len} values is not a whole number of rows of {dims} columns")]
    Length {
        /// "deficient", "corrective" or "merged".
        input: &'static str,
        /// Number of values.
        len: usize,
        /// Columns per row.
        dims: usize,
    },
    /// A trajectory has no rows.
    #[error("{input} trajectory is empty (0 rows)")]
    Empty {
        /// "deficient" or "corrective".
        input: &'static str,
    },
    /// A value is NaN or infinite.
    #[error("{input}: row {row}, column {column} is not finite ({value})")]
    NotFinite {
        /// "deficient", "corrective" or "merged".
        input: &'static str,
        /// Row (0-based).
        row: usize,
        /// Column (0-based).
        column: usize,
        /// The value.
        value: f64,
    },
    /// y_d has fewer than [`MIN_RETAINED`] rows.
    #[error(
        "deficient trajectory has {rows} row(s), at least {min} are needed: M ≥ {min} because the end constraints fix the last two retained rows and at least one must be free to smooth"
    )]
    DeficientTooShort {
        /// K.
        rows: usize,
        /// [`MIN_RETAINED`].
        min: usize,
    },
    /// The nearest-sample rule chose M < [`MIN_RETAINED`].
    #[error(
        "the deficient row nearest to y_cr¹ (corrective row {split}) is row {nearest_row}, which keeps M = {m} row(s); at least {min} are needed (the end constraints fix the last two retained rows and at least one must be free); mark later in the corrective demonstration or give retain_until"
    )]
    RetainedTooShort {
        /// The M the rule gave.
        m: usize,
        /// Its row (M − 1).
        nearest_row: usize,
        /// The split row.
        split: usize,
        /// [`MIN_RETAINED`].
        min: usize,
    },
    /// `split` is not a row of the corrective demonstration.
    #[error("split row {split} is out of range: the corrective demonstration has {rows} rows (0..={last})", last = .rows.saturating_sub(1))]
    SplitOutOfRange {
        /// The split row.
        split: usize,
        /// N.
        rows: usize,
    },
    /// y_cr has fewer than 2 rows.
    #[error(
        "y_cr (corrective rows {split}..{end}) has {rows} row, at least 2 are needed: the end direction is y_cr² − y_cr¹", end = .split + .rows
    )]
    CorrectiveTooShort {
        /// The split row.
        split: usize,
        /// Rows of y_cr.
        rows: usize,
    },
    /// λ is not finite and positive.
    #[error("lambda must be finite and > 0, got {0}")]
    Lambda(f64),
    /// `retain_until` is outside MIN_RETAINED..=K.
    #[error(
        "retain_until {m} is out of range: it must be in {min}..={rows} (the deficient trajectory has {rows} rows)"
    )]
    RetainUntilOutOfRange {
        /// The value given.
        m: usize,
        /// K.
        rows: usize,
        /// [`MIN_RETAINED`].
        min: usize,
    },
    /// clarabel ended with a status other than `Solved` (infeasible, numerical
    /// error, iteration limit, ...).
    #[error(
        "clarabel did not solve the cone programme: status {status} after {iterations} iterations (relative gap {gap:.1e}, residual {residual:.1e})"
    )]
    Clarabel {
        /// clarabel's status.
        status: String,
        /// Its iterations.
        iterations: u32,
        /// Its last relative duality gap.
        gap: f64,
        /// Its last primal/dual residual (the larger).
        residual: f64,
    },
    /// clarabel refused the problem data or settings.
    #[error("clarabel setup failed: {0}")]
    ClarabelSetup(String),
    /// The fast path failed its own checks.
    #[error("fast path failed: {0}")]
    FastPath(String),
    /// Fitting the DMP to the merged trajectory failed.
    #[error("fitting the DMP to the merged trajectory: {0}")]
    Fit(#[from] DmpError),
}

/// The nearest-sample rule: returns M, the number of deficient rows kept.
///
/// M = k* + 1 where k* is the 0-based row of `deficient` (row-major, `dims`
/// columns) with the smallest Euclidean distance to `point` (`dims` values,
/// y_cr¹) over all joints; on a tie the earliest row wins. Thesis notation:
/// M = argmin_{k=1..K} d(y_d^k, y_cr¹) with 1-based k, so the same number.
/// Returns 0 for an empty `deficient`. Rows with a NaN distance never win.
pub fn nearest_sample(dims: usize, deficient: &[f64], point: &[f64]) -> usize {
    let point = &point[..dims];
    let mut best = f64::INFINITY;
    let mut best_m = 0;
    for (k, row) in deficient.chunks_exact(dims).enumerate() {
        let d2: f64 = row.iter().zip(point).map(|(a, b)| (a - b) * (a - b)).sum();
        if d2 < best || (best_m == 0 && !d2.is_nan()) {
            best = d2;
            best_m = k + 1;
        }
    }
    best_m
}

/// The checked inputs: M and y_cr.
struct Checked<'a> {
    m: usize,
    ycr: &'a [f64],
}

fn check_rows(input: &'static str, v: &[f64], dims: usize) -> Result<usize, CorrectionError> {
    if !v.len().is_multiple_of(dims) {
        return Err(CorrectionError::Length {
            input,
            len: v.len(),
            dims,
        });
    }
    if let Some(k) = v.iter().position(|x| !x.is_finite()) {
        return Err(CorrectionError::NotFinite {
            input,
            row: k / dims,
            column: k % dims,
            value: v[k],
        });
    }
    Ok(v.len() / dims)
}

fn check<'a>(p: &Problem<'a>) -> Result<Checked<'a>, CorrectionError> {
    let d = p.dims;
    if !(1..=MAX_JOINTS).contains(&d) {
        return Err(CorrectionError::Dims(d));
    }
    let k = check_rows("deficient", p.deficient, d)?;
    let n = check_rows("corrective", p.corrective, d)?;
    if k == 0 {
        return Err(CorrectionError::Empty { input: "deficient" });
    }
    if n == 0 {
        return Err(CorrectionError::Empty {
            input: "corrective",
        });
    }
    if k < MIN_RETAINED {
        return Err(CorrectionError::DeficientTooShort {
            rows: k,
            min: MIN_RETAINED,
        });
    }
    if p.split >= n {
        return Err(CorrectionError::SplitOutOfRange {
            split: p.split,
            rows: n,
        });
    }
    if n - p.split < 2 {
        return Err(CorrectionError::CorrectiveTooShort {
            split: p.split,
            rows: n - p.split,
        });
    }
    if !(p.lambda.is_finite() && p.lambda > 0.0) {
        return Err(CorrectionError::Lambda(p.lambda));
    }
    let ycr = &p.corrective[p.split * d..];
    let m = match p.retain_until {
        Some(m) => {
            if !(MIN_RETAINED..=k).contains(&m) {
                return Err(CorrectionError::RetainUntilOutOfRange {
                    m,
                    rows: k,
                    min: MIN_RETAINED,
                });
            }
            m
        }
        None => {
            let m = nearest_sample(d, p.deficient, &ycr[..d]);
            if m < MIN_RETAINED {
                return Err(CorrectionError::RetainedTooShort {
                    m,
                    nearest_row: m - 1,
                    split: p.split,
                    min: MIN_RETAINED,
                });
            }
            m
        }
    };
    Ok(Checked { m, ycr })
}

/// Corrects with a fresh workspace; see [`correct_with`].
pub fn correct(p: &Problem, solver: Solver) -> Result<Outcome, CorrectionError> {
    let mut fast = FastSolver::with_capacity(0, p.dims.clamp(1, MAX_JOINTS));
    correct_with(p, solver, &mut fast)
}

/// Checks the problem, chooses M, solves the cone programme with `solver`
/// (the fast path in the workspace `fast`), and forms y_m and the merged
/// trajectory. Every bad input is an error naming the input, row and column.
pub fn correct_with(
    p: &Problem,
    solver: Solver,
    fast: &mut FastSolver,
) -> Result<Outcome, CorrectionError> {
    let c = check(p)?;
    let d = p.dims;
    let m = c.m;
    let ydr = &p.deficient[..m * d];
    let (c1, c2) = (&c.ycr[..d], &c.ycr[d..2 * d]);
    let mut y = vec![0.0; m * d];
    let start = Instant::now();
    let mut fallback = None;
    let mut polish = None;
    let mut clarabel = |y: &mut [f64]| {
        cone::solve(d, ydr, c1, c2, p.lambda, y).map(|i| {
            polish = Some((
                match i.polish {
                    cone::Polish::Off => "off".to_string(),
                    cone::Polish::StraightLine => "straight line".to_string(),
                    cone::Polish::Refined { newton, last_step } => {
                        format!("refined, {newton} Newton steps, last {last_step:.1e}")
                    }
                },
                i.polish_change,
            ));
            ("clarabel", i.iterations, None, None, Some(i.status))
        })
    };
    let (name, iterations, case, mu, solver_status) = match solver {
        Solver::Clarabel => clarabel(&mut y)?,
        Solver::Fast => {
            let info = fast.solve(d, ydr, c1, c2, p.lambda, &mut y)?;
            ("fast", info.iterations, Some(info.case), info.mu, None)
        }
        Solver::Auto => match fast.solve(d, ydr, c1, c2, p.lambda, &mut y) {
            Ok(info) => ("fast", info.iterations, Some(info.case), info.mu, None),
            Err(e) => {
                fallback = Some(e.to_string());
                clarabel(&mut y)?
            }
        },
    };
    let solve_ms = start.elapsed().as_secs_f64() * 1e3;

    let deviation = ydr
        .iter()
        .zip(&y)
        .map(|(a, b)| (a - b) * (a - b))
        .sum::<f64>()
        .sqrt();
    let second_difference = second_difference_norm(&y, d);
    let mut end_point_residual: f64 = 0.0;
    let mut end_direction_residual: f64 = 0.0;
    for j in 0..d {
        let last = y[(m - 1) * d + j];
        let prev = y[(m - 2) * d + j];
        end_point_residual = end_point_residual.max((last - c1[j]).abs());
        end_direction_residual =
            end_direction_residual.max(((last - prev) - (c2[j] - c1[j])).abs());
    }
    let mut merged = Vec::with_capacity(y.len() + c.ycr.len());
    merged.extend_from_slice(&y);
    merged.extend_from_slice(c.ycr);
    Ok(Outcome {
        report: Report {
            retained_until: m,
            lambda: p.lambda,
            solver: name.to_string(),
            solve_ms,
            deviation,
            second_difference,
            objective: deviation + p.lambda * second_difference,
            end_point_residual,
            end_direction_residual,
            fallback,
            iterations,
            case: case.map(|c| {
                match c {
                    FastCase::Interior => "interior",
                    FastCase::StraightLine => "straight line",
                    FastCase::Unchanged => "unchanged",
                }
                .to_string()
            }),
            solver_status,
            polish_change: polish.as_ref().map(|p| p.1),
            polish: polish.map(|p| p.0),
            mu,
        },
        smoothed: y,
        merged,
    })
}

/// ‖Δ²y‖₂ over all rows and joints of a row-major trajectory.
pub fn second_difference_norm(y: &[f64], dims: usize) -> f64 {
    let rows = y.len() / dims;
    let mut s = 0.0;
    for i in 0..rows.saturating_sub(2) {
        for j in 0..dims {
            let v = y[i * dims + j] - 2.0 * y[(i + 1) * dims + j] + y[(i + 2) * dims + j];
            s += v * v;
        }
    }
    s.sqrt()
}

/// Fits one new DMP to the whole merged trajectory (motion's [`Dmp::fit`],
/// default constants with [`MERGED_BASIS`] basis functions), sampled at `dt`.
pub fn fit_merged(merged: &[f64], dims: usize, dt: f64) -> Result<Dmp, CorrectionError> {
    let params = DmpParams {
        n_basis: MERGED_BASIS,
        ..DmpParams::default()
    };
    fit_merged_with(merged, dims, dt, params)
}

/// [`fit_merged`] with explicit DMP constants.
pub fn fit_merged_with(
    merged: &[f64],
    dims: usize,
    dt: f64,
    params: DmpParams,
) -> Result<Dmp, CorrectionError> {
    if !(1..=MAX_JOINTS).contains(&dims) {
        return Err(CorrectionError::Dims(dims));
    }
    check_rows("merged", merged, dims)?;
    Ok(Dmp::fit(merged, dims, dt, params)?)
}

/// Where a corrected DMP came from, for its library entry.
#[derive(Debug, Clone)]
pub struct History {
    /// What it is, for people.
    pub description: String,
    /// RFC 3339 creation time.
    pub created_at: String,
    /// The DMP whose run was corrected.
    pub parent: Option<String>,
    /// The library entries it was formed from: the deficient run (if it is
    /// an entry), then the corrective demonstration.
    pub demonstrations: Vec<String>,
}

/// The DMP file of a corrected DMP `name`: the fitted DMP with its history
/// (parent, demonstrations, λ and M from the correction's report). The one
/// way `snapcell dmp correct` and the running cell write it.
pub fn corrected_file(
    dmp: &Dmp,
    report: &Report,
    name: &str,
    history: History,
) -> motion::file::DmpFile {
    let mut file = motion::file::DmpFile::from_dmp(
        dmp,
        name,
        history.description,
        history.created_at,
        history.parent,
    );
    file.demonstrations = history.demonstrations;
    file.lambda = Some(report.lambda);
    file.retained_until = Some(report.retained_until);
    file
}
