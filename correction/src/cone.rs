//! The reference solver: the second-order cone programme handed to clarabel.
//!
//! Variables x = (z row-major, t₁, t₂), n = M·dims + 2, with y_m = y_dr + σz
//! (σ below). Minimise t₁ + t₂ subject to (clarabel's form Ax + s = b,
//! s ∈ K, in this order of cones):
//! - zero cone, 2·dims rows: y_m^M = y_cr¹ and y_m^M − y_m^{M−1} = y_cr² − y_cr¹;
//! - second-order cone, 1 + M·dims rows: (t₁, −z), i.e. ‖y_dr − y_m‖ ≤ σt₁;
//! - second-order cone, 1 + (M−2)·dims rows: (t₂, λΔ²z + λΔ²y_dr/σ), i.e.
//!   λ‖Δ²y_m‖ ≤ σt₂.
//!
//! This is the paper's programme in the variables y_m, t₁, t₂, the objective
//! divided by σ, with two changes of scale that clarabel needs:
//! - the offset y_dr and the scale σ: clarabel's feasibility tolerance is
//!   relative to ‖b‖, and with y_m itself as the variable b holds y_dr
//!   (‖b‖ ≈ √(M·dims) rad), so errors of 10⁻⁶ in y_m passed as converged.
//!   σ = ‖y_line − y_dr‖, y_line the straight line of the end constraints
//!   (feasible with Δ² = 0, so the optimum has t₁ ≤ 1);
//! - λ moved into the second cone: with t₁ + λt₂ the two cones' dual
//!   variables differ by the factor λ (up to 10⁵), and clarabel stopped with
//!   `InsufficientProgress` or `AlmostSolved` for λ ≥ 10³ at M = 1000.
//!
//! A is assembled column by column straight into CSC form.

use crate::CorrectionError;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// clarabel's tolerances, tightened from its defaults (gap and feasibility
/// 1e-8, KKT ratio 1e-6) so that y_m agrees with the fast path to 1e-6 (max
/// abs): at the defaults it differed by up to 8·10⁻⁶ (M = 1006, 7 joints),
/// at 1e-10 by at most 3.2·10⁻⁷ over λ = 0.1..10⁵; at 1e-11 clarabel often
/// stops with `AlmostSolved` (its reduced accuracy), which is refused.
pub const TOL_GAP: f64 = 1e-10;
/// See [`TOL_GAP`].
pub const TOL_FEAS: f64 = 1e-10;
/// See [`TOL_GAP`].
pub const TOL_KTRATIO: f64 = 1e-8;
/// Iteration cap.
pub const MAX_ITER: u32 = 200;

/// What the clarabel solve did.
#[derive(Debug, Clone, PartialEq)]
pub struct ClarabelInfo {
    /// Interior-point iterations.
    pub iterations: u32,
    /// clarabel's final status.
    pub status: String,
    /// Its final relative duality gap.
    pub gap: f64,
    /// Its final primal/dual residual (the larger).
    pub residual: f64,
}

/// Solves the cone programme with clarabel; writes y_m (M rows) into `out`.
/// Same inputs as [`crate::FastSolver::solve`]. Status `Solved` is accepted,
/// and `AlmostSolved` unless [`ConeSettings::accept_almost_solved`] is off;
/// anything else (infeasible, iteration limit, numerical error, ...) is an
/// error naming the status.
pub fn solve(
    dims: usize,
    ydr: &[f64],
    c1: &[f64],
    c2: &[f64],
    lambda: f64,
    out: &mut [f64],
) -> Result<ClarabelInfo, CorrectionError> {
    solve_with(dims, ydr, c1, c2, lambda, out, &ConeSettings::default())
}

/// clarabel settings that [`solve_with`] takes (the rest are clarabel's defaults).
#[derive(Debug, Clone, PartialEq)]
pub struct ConeSettings {
    /// tol_gap_abs and tol_gap_rel.
    pub tol_gap: f64,
    /// tol_feas.
    pub tol_feas: f64,
    /// tol_ktratio.
    pub tol_ktratio: f64,
    /// max_iter.
    pub max_iter: u32,
    /// Accept `AlmostSolved` (default true): clarabel stalled before the
    /// tightened tolerances but within its reduced ones (relative gap 5e-5,
    /// feasibility 1e-4). Measured on the test sweep, that happens at and near
    /// the straight-line corner (λ from 0.3·h(∞) up), with relative gaps of
    /// 1e-14 to 3e-9 and y_m within 10⁻⁴ of the fast path (10⁻⁹ at the
    /// corner itself, λ ≥ h(∞)). The report names the status.
    pub accept_almost_solved: bool,
}

impl Default for ConeSettings {
    fn default() -> Self {
        Self {
            tol_gap: TOL_GAP,
            tol_feas: TOL_FEAS,
            tol_ktratio: TOL_KTRATIO,
            max_iter: MAX_ITER,
            accept_almost_solved: true,
        }
    }
}

/// [`solve`] with explicit settings.
#[allow(clippy::too_many_arguments)]
pub fn solve_with(
    dims: usize,
    ydr: &[f64],
    c1: &[f64],
    c2: &[f64],
    lambda: f64,
    out: &mut [f64],
    cs: &ConeSettings,
) -> Result<ClarabelInfo, CorrectionError> {
    let m = ydr.len() / dims;
    let ny = m * dims;
    let n = ny + 2;
    let (it1, it2) = (ny, ny + 1);
    let n_zero = 2 * dims;
    let r_soc1 = n_zero; // row of t₁
    let r_soc2 = r_soc1 + 1 + ny; // row of t₂
    let rows = r_soc2 + 1 + (m - 2) * dims;

    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::with_capacity(5 * ny + 2 * dims + 2);
    let mut nzval = Vec::with_capacity(5 * ny + 2 * dims + 2);
    for i in 0..m {
        for j in 0..dims {
            colptr.push(rowval.len());
            if i == m - 1 {
                rowval.push(j);
                nzval.push(1.0);
                rowval.push(dims + j);
                nzval.push(1.0);
            } else if i == m - 2 {
                rowval.push(dims + j);
                nzval.push(-1.0);
            }
            rowval.push(r_soc1 + 1 + i * dims + j);
            nzval.push(1.0); // s = −z
            // Δ² rows i' = i−2, i−1, i (coefficients 1, −2, 1), A = −Δ².
            for (back, coef) in [(2usize, 1.0), (1, -2.0), (0, 1.0)] {
                if i >= back && i - back + 2 < m {
                    let ip = i - back;
                    rowval.push(r_soc2 + 1 + ip * dims + j);
                    nzval.push(-coef * lambda);
                }
            }
        }
    }
    colptr.push(rowval.len());
    rowval.push(r_soc1);
    nzval.push(-1.0);
    colptr.push(rowval.len());
    rowval.push(r_soc2);
    nzval.push(-1.0);
    colptr.push(rowval.len());
    let a = CscMatrix::new(rows, n, colptr, rowval, nzval);

    // Offset and scale: y_m = y_dr + σz with σ = ‖y_line − y_dr‖ (y_line the
    // straight line of the end constraints, feasible with Δ² = 0, so the
    // optimum has t₁ ≤ σ): b is then of order 1 and its small entries matter.
    let mut sigma2 = 0.0;
    for i in 0..m {
        for j in 0..dims {
            let line = c1[j] - (m - 1 - i) as f64 * (c2[j] - c1[j]);
            sigma2 += (line - ydr[i * dims + j]).powi(2);
        }
    }
    let sigma = if sigma2 > 0.0 { sigma2.sqrt() } else { 1.0 };
    let mut b = vec![0.0; rows];
    for j in 0..dims {
        let last = ydr[(m - 1) * dims + j];
        let prev = ydr[(m - 2) * dims + j];
        b[j] = (c1[j] - last) / sigma;
        b[dims + j] = ((c2[j] - c1[j]) - (last - prev)) / sigma;
    }
    // SOC₁ rows: s = −z (b = 0). SOC₂ rows: s = Δ²z + Δ²y_dr/σ, so b = Δ²y_dr/σ
    // and A = −Δ² as assembled.
    for ip in 0..m - 2 {
        for j in 0..dims {
            let dd = ydr[ip * dims + j] - 2.0 * ydr[(ip + 1) * dims + j] + ydr[(ip + 2) * dims + j];
            b[r_soc2 + 1 + ip * dims + j] = lambda * dd / sigma;
        }
    }
    let mut q = vec![0.0; n];
    q[it1] = 1.0;
    q[it2] = 1.0;
    let p = CscMatrix::zeros((n, n));
    let cones = [
        SupportedConeT::ZeroConeT(n_zero),
        SupportedConeT::SecondOrderConeT(1 + ny),
        SupportedConeT::SecondOrderConeT(1 + (m - 2) * dims),
    ];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(cs.max_iter)
        .tol_gap_abs(cs.tol_gap)
        .tol_gap_rel(cs.tol_gap)
        .tol_feas(cs.tol_feas)
        .tol_ktratio(cs.tol_ktratio)
        .build()
        .map_err(|e| CorrectionError::ClarabelSetup(e.to_string()))?;
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
        .map_err(|e| CorrectionError::ClarabelSetup(e.to_string()))?;
    solver.solve();
    let sol = &solver.solution;
    let (gap, residual) = (
        solver.info.gap_rel,
        solver.info.res_primal.max(solver.info.res_dual),
    );
    let accepted = sol.status == SolverStatus::Solved
        || (cs.accept_almost_solved && sol.status == SolverStatus::AlmostSolved);
    if !accepted {
        return Err(CorrectionError::Clarabel {
            status: format!("{:?}", sol.status),
            iterations: sol.iterations,
            gap,
            residual,
        });
    }
    for k in 0..ny {
        out[k] = ydr[k] + sigma * sol.x[k];
    }
    Ok(ClarabelInfo {
        iterations: sol.iterations,
        status: format!("{:?}", sol.status),
        gap,
        residual,
    })
}
