//! The exact fast path: the cone programme solved through its band structure.
//!
//! Notation (one joint shown; every joint shares the same matrices, so all
//! `dims` joints are solved together as `dims` right-hand sides):
//!
//! - `m` retained rows, the last two fixed by the end constraints:
//!   y^{m−1} = b := y_cr¹ and y^{m−2} = a := 2y_cr¹ − y_cr² (0-based rows).
//!   The free samples are x = y^0..y^{m−3} (`nf = m − 2` rows).
//! - Δ²y has `m − 2` rows; in the free samples it is D x + g with D the square
//!   unit upper-triangular band matrix (1, −2, 1) of size `nf` (so D is
//!   invertible) and g holding a and b in its last two rows.
//! - x* = −D⁻¹g is the straight line through a and b (Δ²y = 0), and with
//!   x = x* + δ, v = u − x* (u the free part of y_dr) and E = ‖a − y_dr^{m−2}‖² +
//!   ‖b − y_dr^{m−1}‖² (the fixed rows' part of the deviation, constant):
//!   ‖r₁‖² = ‖δ − v‖² + E and r₂ = Δ²y = Dδ.
//!
//! With both residuals nonzero the optimality condition of
//! ‖r₁‖ + λ‖r₂‖ is (δ − v)/‖r₁‖ + λDᵀr₂/‖r₂‖ = 0, which is the condition of the
//! squared problem ‖δ − v‖² + μ‖Dδ‖² at μ = λ‖r₁‖/‖r₂‖: δ(μ) = (I + μDᵀD)⁻¹v,
//! a pentadiagonal SPD system (one LDLᵀ for every joint). Along this family
//! h(μ) = μ‖r₂(μ)‖/‖r₁(μ)‖ is the reciprocal of minus the slope of the
//! (convex) Pareto front of (‖r₁‖, ‖r₂‖), so it is nondecreasing, from
//! h(0⁺) = 0 (E > 0) to h(∞) = ‖D⁻ᵀv‖/√(‖v‖² + E). The solver finds
//! h(μ) = λ by safeguarded Newton in s = ln μ; if λ ≥ h(∞) the optimum is the
//! straight line x* itself (the subgradient condition at r₂ = 0 holds).
//!
//! Each δ(μ) is computed by a banded QR (Givens rotations) of the stacked
//! least-squares matrix [I; √μD], not by a Cholesky/LDLᵀ of I + μDᵀD: forming
//! 1 + 6μ in floating point loses the identity's contribution to the smooth
//! modes, whose eigenvalue 1 + μσ² (σ² ≈ (π/2M)⁴ down to 6·10⁻¹² at M = 1000)
//! stays near 1 however large μ is; the LDLᵀ gave δ with relative errors of
//! 10⁻⁹ at μ = 10⁷ and 10⁻⁶ at μ = 10¹⁰ (measured as noise in h(μ)). The QR
//! keeps them at rounding level. R is upper triangular with two
//! superdiagonals; each new row is rotated into it in at most three steps,
//! so one factorisation is O(M), shared by all joints.

use crate::CorrectionError;

/// ln μ bounds of the search. At μ = e^70 (≈ 2.5·10³⁰) δ(μ) is below 10⁻¹⁸ of
/// ‖v‖ (the smallest eigenvalue of DᵀD at m = 10⁴ is ≈ 10⁻¹⁵), so the straight
/// line is reached to rounding; at μ = e^−50 (≈ 2·10⁻²²) x = u to rounding.
const S_MIN: f64 = -50.0;
const S_MAX: f64 = 70.0;
/// Largest Newton step in ln μ before the root is bracketed (a factor e⁴).
const STEP_MAX: f64 = 4.0;
/// Convergence: |ln h(μ) − ln λ| below this, or the bracket in ln μ this narrow.
const PHI_TOL: f64 = 1e-13;
const BRACKET_TOL: f64 = 1e-14;
/// Convergence: a Newton step in ln μ this small (h is then at its rounding
/// floor; x moves by at most STEP_TOL·‖μ dδ/dμ‖ ≤ STEP_TOL·‖v‖).
const STEP_TOL: f64 = 1e-10;
/// The fast path's own check of its banded solve: normwise backward error of
/// (I + μDᵀD)δ = v (a backward-stable LDLᵀ gives a small multiple of 1e-16).
const SOLVE_CHECK: f64 = 1e-12;
/// Default iteration cap (typically 5 to 15 are used).
pub const DEFAULT_MAX_ITERATIONS: u32 = 200;

/// Which case of the optimum the fast path found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FastCase {
    /// Both residuals nonzero: the squared problem at μ with h(μ) = λ.
    Interior,
    /// λ ≥ h(∞) (or the root lies beyond μ = e⁷⁰): Δ²y_m = 0, y_m is the
    /// straight line fixed by the end constraints.
    StraightLine,
    /// E = 0 and λ ≤ h(0⁺) (or the root lies below μ = e⁻⁵⁰): y_m = y_dr.
    Unchanged,
}

/// What a fast solve did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FastInfo {
    /// Function evaluations (each one banded LDLᵀ and two solves).
    pub iterations: u32,
    /// The squared problem's weight μ at the optimum (`None` for the straight line).
    pub mu: Option<f64>,
    /// Which case.
    pub case: FastCase,
}

/// Preallocated workspace of the fast path. Solves of problems with at most
/// `max_m` retained rows and `dims` joints do not allocate; a larger problem
/// grows the buffers once.
#[derive(Debug, Clone)]
pub struct FastSolver {
    dims: usize,
    max_iterations: u32,
    /// v = u − x* (nf × dims, row-major).
    v: Vec<f64>,
    /// δ(μ).
    delta: Vec<f64>,
    /// dδ/dμ, then scratch.
    ddelta: Vec<f64>,
    /// DᵀDδ.
    t: Vec<f64>,
    /// Dδ (= Δ²y_m on the rows that hold a free sample).
    r2: Vec<f64>,
    /// R of the QR of [I; √μD]: diagonal and two superdiagonals (RᵀR = I + μDᵀD).
    ra: Vec<f64>,
    rb: Vec<f64>,
    rc: Vec<f64>,
}

impl FastSolver {
    /// A workspace for up to `max_m` retained rows of `dims` joints.
    pub fn with_capacity(max_m: usize, dims: usize) -> Self {
        let nf = max_m.saturating_sub(2);
        let len = nf * dims;
        Self {
            dims,
            max_iterations: DEFAULT_MAX_ITERATIONS,
            v: vec![0.0; len],
            delta: vec![0.0; len],
            ddelta: vec![0.0; len],
            t: vec![0.0; len],
            r2: vec![0.0; len],
            ra: vec![0.0; nf],
            rb: vec![0.0; nf],
            rc: vec![0.0; nf],
        }
    }

    /// Caps the number of function evaluations (default
    /// [`DEFAULT_MAX_ITERATIONS`]); a solve that has not converged by then
    /// fails its checks (used to exercise the clarabel fallback).
    pub fn with_max_iterations(mut self, n: u32) -> Self {
        self.max_iterations = n.max(1);
        self
    }

    fn reserve(&mut self, nf: usize, dims: usize) {
        let len = nf * dims;
        for b in [
            &mut self.v,
            &mut self.delta,
            &mut self.ddelta,
            &mut self.t,
            &mut self.r2,
        ] {
            if b.len() < len {
                b.resize(len, 0.0);
            }
        }
        for b in [&mut self.ra, &mut self.rb, &mut self.rc] {
            if b.len() < nf {
                b.resize(nf, 0.0);
            }
        }
        self.dims = dims;
    }

    /// Solves min ‖y_dr − y‖₂ + λ‖Δ²y‖₂ subject to y^M = `c1` and
    /// y^M − y^{M−1} = `c2` − `c1`, writing y (M rows of `dims`) into `out`.
    ///
    /// `ydr` holds M ≥ 3 rows; `c1`, `c2` are y_cr¹ and y_cr² (`dims` values);
    /// the inputs are taken as validated (finite, λ > 0) by the caller.
    pub fn solve(
        &mut self,
        dims: usize,
        ydr: &[f64],
        c1: &[f64],
        c2: &[f64],
        lambda: f64,
        out: &mut [f64],
    ) -> Result<FastInfo, CorrectionError> {
        let m = ydr.len() / dims;
        debug_assert!(m >= 3 && out.len() == ydr.len());
        let nf = m - 2;
        let nd = nf * dims;
        self.reserve(nf, dims);

        // Fixed rows, the straight line x*, v = u − x*, E.
        let mut e2 = 0.0;
        for j in 0..dims {
            let b = c1[j];
            let step = c2[j] - c1[j];
            let a = b - step;
            out[(m - 1) * dims + j] = b;
            out[(m - 2) * dims + j] = a;
            let ea = a - ydr[(m - 2) * dims + j];
            let eb = b - ydr[(m - 1) * dims + j];
            e2 += ea * ea + eb * eb;
            for i in 0..nf {
                let xs = b - (m - 1 - i) as f64 * step;
                out[i * dims + j] = xs;
                self.v[i * dims + j] = ydr[i * dims + j] - xs;
            }
        }
        let v2: f64 = self.v[..nd].iter().map(|x| x * x).sum();
        if v2 == 0.0 {
            // y_dr's free part is already the straight line: r₂ = 0 and r₁ is
            // as small as it can be (only the fixed rows' part E remains).
            return Ok(FastInfo {
                iterations: 0,
                mu: None,
                case: if e2 == 0.0 {
                    FastCase::Unchanged
                } else {
                    FastCase::StraightLine
                },
            });
        }

        // h(∞) = ‖D⁻ᵀv‖ / √(‖v‖² + E); D⁻ᵀ by forward substitution of
        // (Dᵀz)_k = z_k − 2z_{k−1} + z_{k−2}.
        let z = &mut self.t;
        for k in 0..nf {
            for j in 0..dims {
                let mut s = self.v[k * dims + j];
                if k >= 1 {
                    s += 2.0 * z[(k - 1) * dims + j];
                }
                if k >= 2 {
                    s -= z[(k - 2) * dims + j];
                }
                z[k * dims + j] = s;
            }
        }
        let z2: f64 = z[..nd].iter().map(|x| x * x).sum();
        let h_inf = (z2 / (v2 + e2)).sqrt();
        if lambda >= h_inf {
            return Ok(FastInfo {
                iterations: 0,
                mu: None,
                case: FastCase::StraightLine,
            });
        }

        // Root of φ(s) = ln h(e^s) − ln λ, nondecreasing in s.
        let ln_lambda = lambda.ln();
        let dv2: f64 = {
            apply_d(&self.v[..nd], &mut self.r2[..nd], nf, dims);
            self.r2[..nd].iter().map(|x| x * x).sum()
        };
        // Small-μ asymptote h ≈ μ‖Dv‖/√E (exact as μ → 0 when E > 0).
        let mut s = if e2 > 0.0 && dv2 > 0.0 {
            ln_lambda + 0.5 * (e2.ln() - dv2.ln())
        } else {
            ln_lambda
        }
        .clamp(S_MIN, S_MAX);
        let (mut lo, mut hi) = (S_MIN, S_MAX);
        let (mut have_lo, mut have_hi) = (false, false);
        let mut iterations = 0;
        let mut case = FastCase::Interior;
        loop {
            if iterations >= self.max_iterations {
                return Err(CorrectionError::FastPath(format!(
                    "no convergence in {iterations} iterations (ln mu in [{lo:.6}, {hi:.6}])"
                )));
            }
            iterations += 1;
            let mu = s.exp();
            let (phi, dphi) = self.evaluate(nf, dims, mu, e2, ln_lambda);
            if !(phi.is_finite() && dphi.is_finite()) {
                return Err(CorrectionError::FastPath(format!(
                    "non-finite h(mu) at mu = {mu:e}"
                )));
            }
            if phi.abs() <= PHI_TOL {
                break;
            }
            if phi < 0.0 {
                lo = s;
                have_lo = true;
                if s >= S_MAX {
                    case = FastCase::StraightLine;
                    break;
                }
            } else {
                hi = s;
                have_hi = true;
                if s <= S_MIN {
                    case = FastCase::Unchanged;
                    break;
                }
            }
            if have_lo && have_hi && hi - lo <= BRACKET_TOL * (1.0 + s.abs()) {
                break;
            }
            let newton = if dphi > 0.0 { s - phi / dphi } else { f64::NAN };
            if (newton - s).abs() <= STEP_TOL {
                break;
            }
            let next = if newton.is_finite() && newton > lo && newton < hi {
                if have_lo && have_hi {
                    newton
                } else {
                    newton.clamp(s - STEP_MAX, s + STEP_MAX)
                }
            } else if have_lo && have_hi {
                0.5 * (lo + hi)
            } else if phi < 0.0 {
                (s + STEP_MAX).min(S_MAX)
            } else {
                (s - STEP_MAX).max(S_MIN)
            };
            s = next;
        }
        let mu = s.exp();

        // Own check: normwise backward error of the banded solve at the final
        // μ, ‖δ + μDᵀDδ − v‖ / (‖I + μDᵀD‖‖δ‖ + ‖v‖) with ‖DᵀD‖ ≤ 16 (t = DᵀDδ
        // was left by `evaluate`).
        let mut res2 = 0.0;
        let mut delta2 = 0.0;
        for k in 0..nd {
            let r = self.delta[k] + mu * self.t[k] - self.v[k];
            res2 += r * r;
            delta2 += self.delta[k] * self.delta[k];
        }
        let backward = res2.sqrt() / ((1.0 + 16.0 * mu) * delta2.sqrt() + v2.sqrt());
        // NaN fails too.
        if backward.is_nan() || backward > SOLVE_CHECK {
            return Err(CorrectionError::FastPath(format!(
                "banded solve backward error {backward:e} at mu = {mu:e} exceeds {SOLVE_CHECK:e}"
            )));
        }
        for k in 0..nd {
            out[k] += self.delta[k];
        }
        if let Some(bad) = out.iter().position(|x| !x.is_finite()) {
            return Err(CorrectionError::FastPath(format!(
                "non-finite result at row {}, column {}",
                bad / dims,
                bad % dims
            )));
        }
        Ok(FastInfo {
            iterations,
            mu: (case != FastCase::StraightLine).then_some(mu),
            case,
        })
    }

    /// Solves for δ(μ) (banded QR) and dδ/dμ, and returns φ = ln h − ln λ
    /// and dφ/d(ln μ). Leaves δ in `delta`, DᵀDδ in `t`, Dδ in `r2`.
    fn evaluate(&mut self, nf: usize, dims: usize, mu: f64, e2: f64, ln_lambda: f64) -> (f64, f64) {
        let nd = nf * dims;
        self.qr_solve(nf, dims, mu);
        apply_d(&self.delta[..nd], &mut self.r2[..nd], nf, dims);
        apply_dt(&self.r2[..nd], &mut self.t[..nd], nf, dims);
        // dδ/dμ = −(RᵀR)⁻¹DᵀDδ.
        for k in 0..nd {
            self.ddelta[k] = -self.t[k];
        }
        self.solve_rtr(nf, dims);
        let mut b = 0.0; // B = ‖Dδ‖²
        let mut a = e2; // A = ‖δ − v‖² + E
        let mut tp = 0.0; // t·δ' = (dB/dμ)/2, since B = δᵀDᵀDδ
        let direct = mu >= 1.0;
        for k in 0..nd {
            b += self.r2[k] * self.r2[k];
            tp += self.t[k] * self.ddelta[k];
            // δ − v = −μDᵀDδ: for small μ that form avoids the cancellation.
            let r1 = if direct {
                self.delta[k] - self.v[k]
            } else {
                -mu * self.t[k]
            };
            a += r1 * r1;
        }
        // (dA/dμ)/2 = (δ − v)·δ' = −μ t·δ'.
        let ap = -mu * tp;
        let phi = mu.ln() + 0.5 * b.ln() - 0.5 * a.ln() - ln_lambda;
        let dphi = 1.0 + mu * (tp / b - ap / a);
        (phi, dphi)
    }

    /// δ = argmin ‖δ − v‖² + μ‖Dδ‖² by Givens QR of [I; √μD] row by row, in
    /// column order (rows √μD_k then I_k for k = 0..nf), so every new row
    /// meets at most three rows of R already filled and R stays banded.
    /// The rotated right-hand side is accumulated in `delta`, then R is
    /// back-substituted in place.
    fn qr_solve(&mut self, nf: usize, dims: usize, mu: f64) {
        let nd = nf * dims;
        let sq = mu.sqrt();
        let (ra, rb, rc) = (&mut self.ra[..nf], &mut self.rb[..nf], &mut self.rc[..nf]);
        let qb = &mut self.delta[..nd];
        ra.fill(0.0);
        rb.fill(0.0);
        rc.fill(0.0);
        qb.fill(0.0);
        let mut rhs = [0.0; motion::MAX_JOINTS];
        for k in 0..nf {
            for row in 0..2 {
                // The new row's entries at columns col, col+1, col+2.
                let mut w = if row == 0 {
                    rhs[..dims].fill(0.0);
                    [sq, -2.0 * sq, sq]
                } else {
                    rhs[..dims].copy_from_slice(&self.v[k * dims..(k + 1) * dims]);
                    [1.0, 0.0, 0.0]
                };
                let mut col = k;
                while col < nf {
                    if w[0] != 0.0 {
                        if ra[col] == 0.0 {
                            // An empty row of R takes the rest of the new row.
                            ra[col] = w[0];
                            rb[col] = if col + 1 < nf { w[1] } else { 0.0 };
                            rc[col] = if col + 2 < nf { w[2] } else { 0.0 };
                            qb[col * dims..(col + 1) * dims].copy_from_slice(&rhs[..dims]);
                            break;
                        }
                        let r = (ra[col] * ra[col] + w[0] * w[0]).sqrt();
                        let (c, s) = (ra[col] / r, w[0] / r);
                        ra[col] = r;
                        let (b0, c0) = (rb[col], rc[col]);
                        let w1 = if col + 1 < nf { w[1] } else { 0.0 };
                        let w2 = if col + 2 < nf { w[2] } else { 0.0 };
                        rb[col] = c * b0 + s * w1;
                        rc[col] = c * c0 + s * w2;
                        w = [-s * b0 + c * w1, -s * c0 + c * w2, 0.0];
                        for j in 0..dims {
                            let q = qb[col * dims + j];
                            qb[col * dims + j] = c * q + s * rhs[j];
                            rhs[j] = -s * q + c * rhs[j];
                        }
                    } else {
                        w = [w[1], w[2], 0.0];
                    }
                    col += 1;
                }
            }
        }
        back_substitute(ra, rb, rc, qb, nf, dims);
    }

    /// ddelta ← (RᵀR)⁻¹ ddelta.
    fn solve_rtr(&mut self, nf: usize, dims: usize) {
        let (ra, rb, rc) = (&self.ra[..nf], &self.rb[..nf], &self.rc[..nf]);
        let y = &mut self.ddelta[..nf * dims];
        // Rᵀ is lower triangular: (Rᵀy)_k = rc[k−2]y_{k−2} + rb[k−1]y_{k−1} + ra[k]y_k.
        for k in 0..nf {
            for j in 0..dims {
                let mut s = y[k * dims + j];
                if k >= 1 {
                    s -= rb[k - 1] * y[(k - 1) * dims + j];
                }
                if k >= 2 {
                    s -= rc[k - 2] * y[(k - 2) * dims + j];
                }
                y[k * dims + j] = s / ra[k];
            }
        }
        back_substitute(ra, rb, rc, y, nf, dims);
    }
}

/// Solves R x = b in place (R upper triangular, two superdiagonals).
fn back_substitute(ra: &[f64], rb: &[f64], rc: &[f64], b: &mut [f64], nf: usize, dims: usize) {
    for k in (0..nf).rev() {
        for j in 0..dims {
            let mut s = b[k * dims + j];
            if k + 1 < nf {
                s -= rb[k] * b[(k + 1) * dims + j];
            }
            if k + 2 < nf {
                s -= rc[k] * b[(k + 2) * dims + j];
            }
            b[k * dims + j] = s / ra[k];
        }
    }
}

/// out = D x (nf × dims): (Dx)_i = x_i − 2x_{i+1} + x_{i+2}, x_j = 0 for j ≥ nf.
fn apply_d(x: &[f64], out: &mut [f64], nf: usize, dims: usize) {
    for i in 0..nf {
        for j in 0..dims {
            let mut s = x[i * dims + j];
            if i + 1 < nf {
                s -= 2.0 * x[(i + 1) * dims + j];
            }
            if i + 2 < nf {
                s += x[(i + 2) * dims + j];
            }
            out[i * dims + j] = s;
        }
    }
}

/// out = Dᵀ z: (Dᵀz)_k = z_k − 2z_{k−1} + z_{k−2}, z_j = 0 for j < 0.
fn apply_dt(z: &[f64], out: &mut [f64], nf: usize, dims: usize) {
    for k in 0..nf {
        for j in 0..dims {
            let mut s = z[k * dims + j];
            if k >= 1 {
                s -= 2.0 * z[(k - 1) * dims + j];
            }
            if k >= 2 {
                s += z[(k - 2) * dims + j];
            }
            out[k * dims + j] = s;
        }
    }
}

/// h(∞) = ‖D⁻ᵀv‖/√(‖v‖² + E): the λ at and above which the optimum is the
/// straight line of the end constraints (Δ²y_m = 0). Same inputs as
/// [`FastSolver::solve`]; 0 when y_dr's free part is already that line.
pub fn straight_line_lambda(dims: usize, ydr: &[f64], c1: &[f64], c2: &[f64]) -> f64 {
    let m = ydr.len() / dims;
    let nf = m.saturating_sub(2);
    let mut e2 = 0.0;
    let mut v2 = 0.0;
    let mut z2 = 0.0;
    for j in 0..dims {
        let b = c1[j];
        let step = c2[j] - c1[j];
        let ea = b - step - ydr[(m - 2) * dims + j];
        let eb = b - ydr[(m - 1) * dims + j];
        e2 += ea * ea + eb * eb;
        let (mut z1, mut z0) = (0.0, 0.0); // z_{k−2}, z_{k−1}
        for i in 0..nf {
            let v = ydr[i * dims + j] - (b - (m - 1 - i) as f64 * step);
            v2 += v * v;
            let z = v + 2.0 * z0 - z1;
            z2 += z * z;
            z1 = z0;
            z0 = z;
        }
    }
    if v2 == 0.0 {
        0.0
    } else {
        (z2 / (v2 + e2)).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// QR's R satisfies RᵀR = I + μDᵀD (checked by solving the normal
    /// equations of a known δ), for several μ including very large ones.
    #[test]
    fn banded_qr_solves_the_regularised_system() {
        let nf = 9;
        for mu in [1e-6, 0.3, 1.0, 1e4, 1e8, 1e12] {
            let mut s = FastSolver::with_capacity(nf + 2, 1);
            let x: Vec<f64> = (0..nf).map(|k| ((k * 7) % 5) as f64 - 1.5).collect();
            let mut dx = vec![0.0; nf];
            let mut gx = vec![0.0; nf];
            apply_d(&x, &mut dx, nf, 1);
            apply_dt(&dx, &mut gx, nf, 1);
            // v = (I + μDᵀD)x, so δ(μ) = x.
            for k in 0..nf {
                s.v[k] = x[k] + mu * gx[k];
            }
            s.qr_solve(nf, 1, mu);
            for k in 0..nf {
                let tol = 1e-9;
                assert!(
                    (s.delta[k] - x[k]).abs() <= tol,
                    "mu {mu} k {k}: {} vs {}",
                    s.delta[k],
                    x[k]
                );
            }
            // And (RᵀR)⁻¹ through solve_rtr gives the same.
            s.ddelta[..nf].copy_from_slice(&s.v[..nf]);
            s.solve_rtr(nf, 1);
            for k in 0..nf {
                assert!((s.ddelta[k] - x[k]).abs() <= 1e-6, "mu {mu} k {k}");
            }
        }
    }
}
