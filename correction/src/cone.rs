//! The reference solver: the second-order cone programme handed to clarabel,
//! and an exact polish of clarabel's answer.
//!
//! **Formulation.** The end constraints fix y_m's last two rows,
//! y^{M−1} = y_cr¹ and y^{M−2} = 2y_cr¹ − y_cr², so they are eliminated
//! rather than passed as a zero cone. With x* the straight line through those
//! two rows (Δ²x* = 0) on the free rows 0..M−3, y = x* + Rζ on the free rows,
//! v = (y_dr − x*) on them, E = the fixed rows' squared deviation and
//! R = √(‖v‖² + E) (the objective of the straight line, ≥ the optimum's
//! ‖y_dr − y_m‖ part), the programme divided by R is: variables
//! x = (ζ row-major, s, t₂), minimise s + t₂ subject to (clarabel's form
//! Ax + slack = b, slack ∈ K)
//! - SOC, 1 + nd (+1 if E > 0) rows: (1 + s, ζ − v/R, √E/R), i.e.
//!   ‖y_dr − y_m‖ ≤ R(1 + s);
//! - SOC, 1 + nd rows: (t₂, λΔ²ζ), i.e. λ‖Δ²y_m‖ ≤ Rt₂.
//!
//! The straight line is feasible with s = t₂ = 0, so the optimal value lies in
//! [−1, 0] and is near 0 close to the straight-line corner: clarabel's gap
//! tolerances then act on the part of the objective that changes, not on R.
//! b holds only 1, v/R and √E/R (all of order 1 or less), Δ²ζ has no offset
//! (Δ²x* = 0 exactly), and λ sits inside the second cone (with s + λt₂ the
//! two cones' duals differ by λ, up to 10⁵, and clarabel stalled).
//!
//! **Why a polish.** Near the straight-line corner (λ a fair fraction of
//! h(∞), see [`crate::straight_line_lambda`]) the objective is extremely flat
//! along the ray from x* through the optimum: along y = x* + t·δ the term
//! λ‖Δ²y‖ is linear in t, and ‖y_dr − y‖ bends only by
//! (‖δ‖² − (r̂₁·δ)²)/‖r₁‖ with δ almost parallel to r₁. Measured: moving y_m
//! by 8·10⁻⁶ (max abs) along that ray raises the objective 3.24 by 2·10⁻¹⁰,
//! i.e. 1e-6 agreement needs the objective to ~10⁻¹², below what the interior
//! point method reaches (it stalls with `AlmostSolved` at gaps of 10⁻¹¹..10⁻¹⁰
//! whatever its tolerances, regularisation and refinement settings). So
//! clarabel's y_m is refined by three exact steps, each accepted only if the
//! exact objective does not rise beyond its rounding (see [`Polish`]):
//! 1. the apex certificate: the straight line x* is optimal iff
//!    ‖D⁻ᵀv‖ ≤ λR (the subgradient condition at Δ²y = 0, D the free rows'
//!    Δ² matrix); then y_m = x* exactly;
//! 2. the exact minimum of the objective along the ray x* + tδ (closed form:
//!    a square root of a quadratic plus a linear term);
//! 3. Newton steps on the smooth optimality condition (both norms nonzero)
//!    with the exact Hessian, solved by a banded Cholesky of its
//!    block-diagonal part, Sherman–Morrison–Woodbury for its two rank-one
//!    terms and iterative refinement against the exact Hessian, with a
//!    backtracking line search on the exact objective; at the end the line
//!    x* itself is taken if its objective is lower.
//!
//! None of this uses the fast path's code (its μ search, its QR); the polish
//! starts from clarabel's point. A stalled clarabel solve
//! (`InsufficientProgress`) is accepted only if the polish certifies its
//! result: the apex certificate, or a last Newton step below [`RESCUE_STEP`].

use crate::CorrectionError;
use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

/// clarabel's tolerances, tightened from its defaults (gap and feasibility
/// 1e-8, KKT ratio 1e-6); tighter ones only turn `Solved` into `AlmostSolved`
/// (clarabel's reduced accuracy) without moving y_m closer: the polish does
/// that.
pub const TOL_GAP: f64 = 1e-10;
/// See [`TOL_GAP`].
pub const TOL_FEAS: f64 = 1e-10;
/// See [`TOL_GAP`].
pub const TOL_KTRATIO: f64 = 1e-8;
/// Iteration cap.
pub const MAX_ITER: u32 = 200;
/// Relative slack of the apex certificate ‖D⁻ᵀv‖ ≤ λR(1 + slack): rounding
/// in the two sides (≈ 10⁻¹⁵ relative), not a tolerance on the answer. At
/// λ = h(∞)(1 − ε) the optimum is O(ε) away from the line, so calling it the
/// line for ε ≤ 10⁻¹² moves y_m by far less than 10⁻⁹.
pub const APEX_SLACK: f64 = 1e-12;
/// Largest last Newton step ([`Polish::Refined`]'s `last_step`, rad) with
/// which a stalled clarabel solve (`InsufficientProgress`) is still accepted
/// after the polish.
pub const RESCUE_STEP: f64 = 1e-9;
/// Most Newton steps of the polish (1 to 3 are used on the test sweeps; up to
/// this cap within 10⁻⁷ of h(∞), where the objective's curvature changes fastest).
pub const POLISH_MAX_NEWTON: u32 = 12;

/// What the polish did to clarabel's y_m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Polish {
    /// Not run ([`ConeSettings::polish`] off).
    Off,
    /// The apex certificate held: y_m is the straight line of the end
    /// constraints (Δ²y_m = 0).
    StraightLine,
    /// The ray minimum and `newton` Newton steps were applied.
    Refined {
        /// Newton steps accepted.
        newton: u32,
        /// max |Δy| of the last full Newton step computed: the estimated
        /// remaining distance to the optimum (∞ if none was computed).
        last_step: f64,
    },
}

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
    /// What the polish did.
    pub polish: Polish,
    /// max |Δy_m| the polish moved clarabel's answer by (0 when off).
    pub polish_change: f64,
}

/// Solves the cone programme with clarabel and polishes the answer; writes
/// y_m (M rows) into `out`. Same inputs as [`crate::FastSolver::solve`].
/// Status `Solved` is accepted, and `AlmostSolved` unless
/// [`ConeSettings::accept_almost_solved`] is off; anything else (infeasible,
/// iteration limit, numerical error, ...) is an error naming the status.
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
    /// feasibility 1e-4). On the test sweep that happens mostly at and near
    /// the straight-line corner, where the objective is flat (module
    /// docs); the polish then makes y_m exact. The report names the status.
    pub accept_almost_solved: bool,
    /// Polish clarabel's answer (default true; off only to measure clarabel
    /// alone).
    pub polish: bool,
}

impl Default for ConeSettings {
    fn default() -> Self {
        Self {
            tol_gap: TOL_GAP,
            tol_feas: TOL_FEAS,
            tol_ktratio: TOL_KTRATIO,
            max_iter: MAX_ITER,
            accept_almost_solved: true,
            polish: true,
        }
    }
}

/// The reduced problem's data: x* (free rows), v, E, R.
struct Reduced {
    nf: usize,
    line: Vec<f64>,
    v: Vec<f64>,
    e2: f64,
    r: f64,
}

fn reduce(dims: usize, ydr: &[f64], c1: &[f64], c2: &[f64], out: &mut [f64]) -> Reduced {
    let m = ydr.len() / dims;
    let nf = m - 2;
    let nd = nf * dims;
    let mut line = vec![0.0; nd];
    let mut v = vec![0.0; nd];
    let mut e2 = 0.0;
    for j in 0..dims {
        let b = c1[j];
        let step = c2[j] - c1[j];
        let a = b - step;
        out[(m - 1) * dims + j] = b;
        out[(m - 2) * dims + j] = a;
        e2 += (a - ydr[(m - 2) * dims + j]).powi(2) + (b - ydr[(m - 1) * dims + j]).powi(2);
        for i in 0..nf {
            let xs = b - (m - 1 - i) as f64 * step;
            line[i * dims + j] = xs;
            v[i * dims + j] = ydr[i * dims + j] - xs;
        }
    }
    let v2: f64 = v.iter().map(|x| x * x).sum();
    Reduced {
        nf,
        line,
        v,
        e2,
        r: (v2 + e2).sqrt(),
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
    let red = reduce(dims, ydr, c1, c2, out);
    let nf = red.nf;
    let nd = nf * dims;
    // R = 0: y_dr is the line already (E = 0 too); scale 1 keeps b finite.
    let r = if red.r > 0.0 { red.r } else { 1.0 };
    let has_e = red.e2 > 0.0;
    let n1 = 1 + nd + usize::from(has_e);
    let r2base = n1;
    let rows = n1 + 1 + nd;
    let n = nd + 2;

    // A column by column (CSC): ζ_{i,j} enters SOC₁ row 1 + i·dims + j with
    // −1 and SOC₂ rows of (Δ²)_{p,i} for p = i−2, i−1, i with −λ·(1, −2, 1).
    let mut colptr = Vec::with_capacity(n + 1);
    let mut rowval = Vec::with_capacity(4 * nd + 2);
    let mut nzval = Vec::with_capacity(4 * nd + 2);
    for i in 0..nf {
        for j in 0..dims {
            colptr.push(rowval.len());
            rowval.push(1 + i * dims + j);
            nzval.push(-1.0);
            for (back, coef) in [(2usize, 1.0), (1, -2.0), (0, 1.0)] {
                if i >= back {
                    rowval.push(r2base + 1 + (i - back) * dims + j);
                    nzval.push(-coef * lambda);
                }
            }
        }
    }
    colptr.push(rowval.len());
    rowval.push(0);
    nzval.push(-1.0);
    colptr.push(rowval.len());
    rowval.push(r2base);
    nzval.push(-1.0);
    colptr.push(rowval.len());
    let a = CscMatrix::new(rows, n, colptr, rowval, nzval);
    let mut b = vec![0.0; rows];
    b[0] = 1.0;
    for k in 0..nd {
        b[1 + k] = -red.v[k] / r;
    }
    if has_e {
        b[1 + nd] = red.e2.sqrt() / r;
    }
    let mut q = vec![0.0; n];
    q[nd] = 1.0;
    q[nd + 1] = 1.0;
    let p = CscMatrix::zeros((n, n));
    let cones = [
        SupportedConeT::SecondOrderConeT(n1),
        SupportedConeT::SecondOrderConeT(1 + nd),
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
    // InsufficientProgress: clarabel stalled (measured at the corner with
    // λ ≈ 10⁵); its iterate is still taken if the polish certifies the result.
    let rescuable = cs.polish && sol.status == SolverStatus::InsufficientProgress;
    let refuse = || CorrectionError::Clarabel {
        status: format!("{:?}", sol.status),
        iterations: sol.iterations,
        gap,
        residual,
    };
    if !accepted && !rescuable {
        return Err(refuse());
    }
    // δ = y − x* on the free rows.
    let mut delta: Vec<f64> = sol.x[..nd].iter().map(|z| r * z).collect();
    let (polish, polish_change) = if cs.polish {
        let raw = delta.clone();
        let p = polish_delta(dims, &red, lambda, &mut delta);
        let change = raw
            .iter()
            .zip(&delta)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let certified = match p {
            Polish::StraightLine => true,
            Polish::Refined { last_step, .. } => last_step <= RESCUE_STEP,
            Polish::Off => false,
        };
        if !accepted && !certified {
            return Err(refuse());
        }
        (p, change)
    } else {
        (Polish::Off, 0.0)
    };
    for k in 0..nd {
        out[k] = red.line[k] + delta[k];
    }
    if let Some(bad) = out.iter().position(|x| !x.is_finite()) {
        return Err(CorrectionError::Clarabel {
            status: format!(
                "{:?} with a non-finite y_m at row {}, column {}",
                sol.status,
                bad / dims,
                bad % dims
            ),
            iterations: sol.iterations,
            gap,
            residual,
        });
    }
    Ok(ClarabelInfo {
        iterations: sol.iterations,
        status: format!("{:?}", sol.status),
        gap,
        residual,
        polish,
        polish_change,
    })
}

/// Kahan-compensated sum (the polish compares objectives that differ in
/// their 12th digit).
fn ksum(it: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for x in it {
        let y = x - c;
        let t = s + y;
        c = (t - s) - y;
        s = t;
    }
    s
}

/// out = D x per joint: (Dx)_i = x_i − 2x_{i+1} + x_{i+2}, x_k = 0 for k ≥ nf
/// (Δ² of x* + x minus Δ² of x*, the fixed rows' part being in x*).
fn d_apply(x: &[f64], out: &mut [f64], nf: usize, dims: usize) {
    for i in 0..nf {
        for j in 0..dims {
            let at = |k: usize| if k < nf { x[k * dims + j] } else { 0.0 };
            out[i * dims + j] = at(i) - 2.0 * at(i + 1) + at(i + 2);
        }
    }
}

/// out = Dᵀ z per joint: (Dᵀz)_k = z_k − 2z_{k−1} + z_{k−2}.
fn dt_apply(z: &[f64], out: &mut [f64], nf: usize, dims: usize) {
    for k in 0..nf {
        for j in 0..dims {
            let at = |i: usize| z[i * dims + j];
            let mut s = at(k);
            if k >= 1 {
                s -= 2.0 * at(k - 1);
            }
            if k >= 2 {
                s += at(k - 2);
            }
            out[k * dims + j] = s;
        }
    }
}

/// The exact objective ‖y_dr − y‖ + λ‖Δ²y‖ at y = x* + δ, and its parts.
fn objective(
    red: &Reduced,
    lambda: f64,
    delta: &[f64],
    dims: usize,
    scratch: &mut [f64],
) -> (f64, f64, f64) {
    let r1 = (ksum(delta.iter().zip(&red.v).map(|(d, v)| (d - v) * (d - v))) + red.e2).sqrt();
    d_apply(delta, scratch, red.nf, dims);
    let r2 = ksum(scratch.iter().map(|x| x * x)).sqrt();
    (r1 + lambda * r2, r1, r2)
}

/// The polish (module docs): apex certificate, ray minimum, Newton steps.
fn polish_delta(dims: usize, red: &Reduced, lambda: f64, delta: &mut [f64]) -> Polish {
    let nf = red.nf;
    let nd = nf * dims;
    // 1. Apex certificate: ‖D⁻ᵀv‖ ≤ λR, D⁻ᵀ by forward substitution of
    // (Dᵀz)_k = z_k − 2z_{k−1} + z_{k−2}.
    let mut z = vec![0.0; nd];
    for k in 0..nf {
        for j in 0..dims {
            let mut s = red.v[k * dims + j];
            if k >= 1 {
                s += 2.0 * z[(k - 1) * dims + j];
            }
            if k >= 2 {
                s -= z[(k - 2) * dims + j];
            }
            z[k * dims + j] = s;
        }
    }
    let dinv_v = ksum(z.iter().map(|x| x * x)).sqrt();
    if dinv_v <= lambda * red.r * (1.0 + APEX_SLACK) {
        delta.fill(0.0);
        return Polish::StraightLine;
    }
    let mut scratch = vec![0.0; nd];
    let (mut f, _, _) = objective(red, lambda, delta, dims, &mut scratch);

    // 2. Ray: F(t) = √(at² − 2bt + c) + λtd, minimum where
    // (at − b)/√q = −λd, i.e. at − b = −λd·√((ac − b²)/(a − λ²d²)).
    let a = ksum(delta.iter().map(|x| x * x));
    let b = ksum(delta.iter().zip(&red.v).map(|(x, v)| x * v));
    let c = red.r * red.r;
    d_apply(delta, &mut scratch, nf, dims);
    let d = ksum(scratch.iter().map(|x| x * x)).sqrt();
    if a > 0.0 && a > (lambda * d).powi(2) {
        let u = -lambda * d * ((a * c - b * b).max(0.0) / (a - (lambda * d).powi(2))).sqrt();
        let t = (b + u) / a;
        if t.is_finite() && t > 0.0 {
            let trial: Vec<f64> = delta.iter().map(|x| t * x).collect();
            let (ft, _, _) = objective(red, lambda, &trial, dims, &mut scratch);
            if ft <= f {
                delta.copy_from_slice(&trial);
                f = ft;
            }
        }
    }

    // 3. Newton on g = e₁/r₁ + λDᵀe₂/r₂ = 0 (e₁ = δ − v, e₂ = Dδ), with
    // H = A₀ − uuᵀ − wwᵀ, A₀ = I/r₁ + (λ/r₂)DᵀD, u = e₁/r₁^{3/2},
    // w = √(λ/r₂)·Dᵀe₂/r₂.
    let mut newton = 0;
    let mut last_step = f64::INFINITY;
    let mut e2v = vec![0.0; nd];
    let mut g = vec![0.0; nd];
    let mut u = vec![0.0; nd];
    let mut w = vec![0.0; nd];
    let mut step = vec![0.0; nd];
    let mut trial = vec![0.0; nd];
    let mut chol = BandChol::new(nf);
    for _ in 0..POLISH_MAX_NEWTON {
        let r1 = (ksum(delta.iter().zip(&red.v).map(|(d, v)| (d - v) * (d - v))) + red.e2).sqrt();
        d_apply(delta, &mut e2v, nf, dims);
        let r2 = ksum(e2v.iter().map(|x| x * x)).sqrt();
        if !(r1 > 0.0 && r2 > 0.0) {
            break;
        }
        dt_apply(&e2v, &mut w, nf, dims);
        let beta = lambda / r2;
        for k in 0..nd {
            let e1 = delta[k] - red.v[k];
            g[k] = e1 / r1 + beta * w[k];
            u[k] = e1 / r1.powf(1.5);
            w[k] *= beta.sqrt() / r2;
        }
        // A₀ = (1/r₁)(I + λr₁/r₂ DᵀD).
        chol.factor(lambda * r1 / r2);
        let solve_a0 = |chol: &BandChol, x: &mut [f64]| {
            chol.solve(x, dims);
            for xi in x.iter_mut() {
                *xi *= r1;
            }
        };
        let mut au = u.clone();
        solve_a0(&chol, &mut au);
        let mut aw = w.clone();
        solve_a0(&chol, &mut aw);
        let dot = |x: &[f64], y: &[f64]| ksum(x.iter().zip(y).map(|(a, b)| a * b));
        // Capacitance C = I − UᵀA₀⁻¹U (2×2).
        let (c11, c12, c22) = (1.0 - dot(&u, &au), -dot(&u, &aw), 1.0 - dot(&w, &aw));
        let det = c11 * c22 - c12 * c12;
        if !(det.is_finite() && det != 0.0) {
            break;
        }
        // x ← H̃⁻¹ x (Woodbury), H̃ the factored approximation of H.
        let apply_inv = |x: &mut [f64]| {
            solve_a0(&chol, x);
            let (p1, p2) = (dot(&u, x), dot(&w, x));
            let s1 = (c22 * p1 - c12 * p2) / det;
            let s2 = (c11 * p2 - c12 * p1) / det;
            for k in 0..nd {
                x[k] += au[k] * s1 + aw[k] * s2;
            }
        };
        // H x exactly.
        let mut hx = vec![0.0; nd];
        let mut dx = vec![0.0; nd];
        let apply_h = |x: &[f64], hx: &mut [f64], dx: &mut [f64]| {
            d_apply(x, dx, nf, dims);
            dt_apply(dx, hx, nf, dims);
            let (pu, pw) = (dot(&u, x), dot(&w, x));
            for k in 0..nd {
                hx[k] = x[k] / r1 + beta * hx[k] - u[k] * pu - w[k] * pw;
            }
        };
        // HΔ = −g by iterative refinement.
        for k in 0..nd {
            step[k] = -g[k];
        }
        apply_inv(&mut step);
        let mut res = vec![0.0; nd];
        for _ in 0..6 {
            apply_h(&step, &mut hx, &mut dx);
            for k in 0..nd {
                res[k] = -g[k] - hx[k];
            }
            apply_inv(&mut res);
            let corr = res.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for k in 0..nd {
                step[k] += res[k];
            }
            let size = step.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            if corr <= 1e-3 * size {
                break;
            }
        }
        let size = step.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        last_step = size;
        if !size.is_finite() || size <= 1e-15 * (1.0 + red.r) {
            break;
        }
        // Backtracking on the exact objective; where the objective is flat to
        // its rounding (near the corner a step of 10⁻⁶ changes it by less
        // than 10⁻¹⁶ relative) the full Newton step is taken if it does not
        // raise the objective beyond that rounding.
        let ymax = red
            .line
            .iter()
            .zip(delta.iter())
            .fold(0.0f64, |a, (x, d)| a.max((x + d).abs()));
        let noise = 1e-15 * f + lambda * 4.0 * f64::EPSILON * ymax * (nd as f64).sqrt();
        let mut t = 1.0;
        let mut taken = false;
        for _ in 0..30 {
            for k in 0..nd {
                trial[k] = delta[k] + t * step[k];
            }
            let (ft, _, _) = objective(red, lambda, &trial, dims, &mut scratch);
            if ft <= f || (t == 1.0 && ft <= f + noise) {
                delta.copy_from_slice(&trial);
                f = ft;
                taken = true;
                break;
            }
            t *= 0.5;
        }
        if !taken {
            break;
        }
        newton += 1;
        if t * size <= 1e-13 * (1.0 + red.r) {
            break;
        }
    }
    // The line is feasible too: near the apex (λ within rounding of h(∞))
    // Newton cannot reach Δ²y = 0 exactly, so take the line if it is lower.
    let zero = vec![0.0; nd];
    let (f_line, _, _) = objective(red, lambda, &zero, dims, &mut scratch);
    if f_line <= f {
        delta.fill(0.0);
        return Polish::StraightLine;
    }
    Polish::Refined { newton, last_step }
}

/// Banded Cholesky LLᵀ of T = I + βDᵀD (pentadiagonal, size nf), the same
/// matrix for every joint.
struct BandChol {
    nf: usize,
    l0: Vec<f64>,
    l1: Vec<f64>,
    l2: Vec<f64>,
}

impl BandChol {
    fn new(nf: usize) -> Self {
        Self {
            nf,
            l0: vec![0.0; nf],
            l1: vec![0.0; nf],
            l2: vec![0.0; nf],
        }
    }

    fn factor(&mut self, beta: f64) {
        let nf = self.nf;
        // T's diagonal t0[k], and (k, k−1), (k, k−2) entries t1[k], t2[k],
        // accumulated from D's rows (1, −2, 1) at columns i, i+1, i+2 < nf.
        let mut t0 = vec![1.0; nf];
        let mut t1 = vec![0.0; nf];
        let mut t2 = vec![0.0; nf];
        let coef = [1.0, -2.0, 1.0];
        for i in 0..nf {
            for a in 0..3 {
                let ka = i + a;
                if ka >= nf {
                    continue;
                }
                t0[ka] += beta * coef[a] * coef[a];
                for bb in 0..a {
                    let v = beta * coef[a] * coef[bb];
                    if a - bb == 1 {
                        t1[ka] += v;
                    } else {
                        t2[ka] += v;
                    }
                }
            }
        }
        for k in 0..nf {
            self.l2[k] = if k >= 2 { t2[k] / self.l0[k - 2] } else { 0.0 };
            self.l1[k] = if k >= 1 {
                let prev = if k >= 2 {
                    self.l2[k] * self.l1[k - 1]
                } else {
                    0.0
                };
                (t1[k] - prev) / self.l0[k - 1]
            } else {
                0.0
            };
            self.l0[k] = (t0[k] - self.l1[k] * self.l1[k] - self.l2[k] * self.l2[k]).sqrt();
        }
    }

    /// x ← T⁻¹x for `dims` interleaved right-hand sides.
    fn solve(&self, x: &mut [f64], dims: usize) {
        let nf = self.nf;
        for k in 0..nf {
            for j in 0..dims {
                let mut s = x[k * dims + j];
                if k >= 1 {
                    s -= self.l1[k] * x[(k - 1) * dims + j];
                }
                if k >= 2 {
                    s -= self.l2[k] * x[(k - 2) * dims + j];
                }
                x[k * dims + j] = s / self.l0[k];
            }
        }
        for k in (0..nf).rev() {
            for j in 0..dims {
                let mut s = x[k * dims + j];
                if k + 1 < nf {
                    s -= self.l1[k + 1] * x[(k + 1) * dims + j];
                }
                if k + 2 < nf {
                    s -= self.l2[k + 2] * x[(k + 2) * dims + j];
                }
                x[k * dims + j] = s / self.l0[k];
            }
        }
    }
}
