//! Discrete dynamical movement primitives (DMPs), as in methods.md "DMP".
//!
//! τż = α_z(β_z(g − y) − z) + f(x),  τẏ = z,  τẋ = −α_x x,  x(0) = 1,
//! f(x) = (Σᵢ wᵢΨᵢ(x) / Σᵢ(Ψᵢ(x) + ε)) · x · (g − y₀) (ε: [`BASIS_SUM_EPSILON`]),  Ψᵢ(x) = exp(−(x − cᵢ)²/(2σᵢ²)).
//!
//! One phase `x` and one time constant `τ` per primitive keep the joints
//! synchronised; weights are per joint. Integration is semi-implicit Euler
//! (z first, then y with the new z, then x), shared with [`crate::coupled`] so
//! that a coupled run with zero coupling error is bit-identical to
//! [`Dmp::rollout`].

use crate::{Joints, MAX_JOINTS};

/// Maximum number of basis functions per joint (fixed-size storage).
pub const MAX_BASIS: usize = 50;

/// Width factor of the basis functions: σᵢ = 0.55·(cᵢ₊₁ − cᵢ).
pub const WIDTH_FACTOR: f64 = 0.55;

/// Regulariser added to *each* Ψᵢ in the normalising sum of f(x):
/// f(x) = Σwᵢ Ψᵢ / Σ(Ψᵢ + ε) · x(g − y₀), ε = 1e-10, as in the authors' Matlab
/// example. It only matters late in the motion (x ≲ 0.01, when ΣΨ is of the
/// order of 1e-9) where it fades the forcing term out, so the DMP settles at g
/// (|y − g| ≈ 1e-5 after 2N samples of the Paper II demo) instead of lagging
/// by ≈ w_last·x(g − y₀)/(α_zβ_z) (5e-4 there). It also makes the division
/// safe for any x.
pub const BASIS_SUM_EPSILON: f64 = 1e-10;

/// Errors from building, fitting or modifying a DMP.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DmpError {
    /// The joint count is outside `1..=MAX_JOINTS`.
    #[error("joint count {0} is not in 1..={MAX_JOINTS}")]
    JointCount(usize),
    /// The basis count is outside `2..=MAX_BASIS`.
    #[error("basis count {0} is not in 2..={MAX_BASIS}")]
    BasisCount(usize),
    /// A parameter that must be finite and strictly positive is not.
    #[error("parameter '{name}' must be finite and > 0, got {value}")]
    NonPositive {
        /// Parameter name.
        name: &'static str,
        /// Offending value.
        value: f64,
    },
    /// A value (demonstration sample, goal, start, weight) is NaN or infinite.
    #[error("{what} is not finite")]
    NotFinite {
        /// Which value, e.g. `demo[12][3]` or `weights[2][5]`.
        what: String,
    },
    /// A slice has the wrong length.
    #[error("{what} has length {found}, expected {expected}")]
    Length {
        /// Which slice.
        what: &'static str,
        /// Length given.
        found: usize,
        /// Length required.
        expected: usize,
    },
    /// The demonstration has fewer than 3 samples (two finite differences).
    #[error("demonstration has {0} samples, at least 3 are needed")]
    TooShort(usize),
}

/// DMP constants. The basis centres and widths follow from `alpha_x` and
/// `n_basis` (methods.md): cᵢ = exp(−3α_x·i/(N_b − 1)), i = 0..N_b−1, and
/// 1/σᵢ² = 1/(0.55·(cᵢ₊₁ − cᵢ))², the last width repeated.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DmpParams {
    /// α_z (default 25).
    pub alpha_z: f64,
    /// β_z (default α_z/4 = 6.25, critical damping).
    pub beta_z: f64,
    /// α_x, canonical system decay (default 1).
    pub alpha_x: f64,
    /// Number of basis functions N_b (default 15).
    pub n_basis: usize,
}

impl Default for DmpParams {
    fn default() -> Self {
        Self {
            alpha_z: 25.0,
            beta_z: 6.25,
            alpha_x: 1.0,
            n_basis: 15,
        }
    }
}

impl DmpParams {
    /// Checks that the constants are finite, positive and `n_basis` fits.
    pub fn validate(&self) -> Result<(), DmpError> {
        for (name, value) in [
            ("alpha_z", self.alpha_z),
            ("beta_z", self.beta_z),
            ("alpha_x", self.alpha_x),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Err(DmpError::NonPositive { name, value });
            }
        }
        if !(2..=MAX_BASIS).contains(&self.n_basis) {
            return Err(DmpError::BasisCount(self.n_basis));
        }
        Ok(())
    }

    /// Basis centres cᵢ and inverse variances 1/σᵢ² (first `n_basis` entries).
    pub fn basis(&self) -> ([f64; MAX_BASIS], [f64; MAX_BASIS]) {
        let nb = self.n_basis.clamp(2, MAX_BASIS);
        let mut c = [0.0; MAX_BASIS];
        let mut inv_var = [0.0; MAX_BASIS];
        for (i, ci) in c.iter_mut().enumerate().take(nb) {
            *ci = (-3.0 * self.alpha_x * i as f64 / (nb - 1) as f64).exp();
        }
        for i in 0..nb - 1 {
            let s = WIDTH_FACTOR * (c[i + 1] - c[i]);
            inv_var[i] = 1.0 / (s * s);
        }
        inv_var[nb - 1] = inv_var[nb - 2];
        (c, inv_var)
    }
}

/// Integration state of one primitive: phase and per-joint z and y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DmpState {
    /// Phase x (starts at 1, decays to 0).
    pub x: f64,
    /// Scaled velocity z = τẏ per joint.
    pub z: Joints,
    /// Position y per joint.
    pub y: Joints,
}

/// One sample of a DMP trajectory.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct DmpSample {
    /// Position.
    pub y: Joints,
    /// Velocity.
    pub yd: Joints,
    /// Acceleration.
    pub ydd: Joints,
    /// Phase.
    pub x: f64,
}

/// A multi-joint discrete DMP: time constant, goal, start, weights, constants.
///
/// Fixed-size storage (no heap), so it can be cloned into real-time code.
#[derive(Debug, Clone, PartialEq)]
pub struct Dmp {
    n: usize,
    tau: f64,
    g: Joints,
    y0: Joints,
    w: [[f64; MAX_BASIS]; MAX_JOINTS],
    params: DmpParams,
    c: [f64; MAX_BASIS],
    inv_var: [f64; MAX_BASIS],
}

fn check_finite(what: impl FnOnce() -> String, v: f64) -> Result<(), DmpError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(DmpError::NotFinite { what: what() })
    }
}

fn check_joints(n: usize) -> Result<(), DmpError> {
    if (1..=MAX_JOINTS).contains(&n) {
        Ok(())
    } else {
        Err(DmpError::JointCount(n))
    }
}

impl Dmp {
    /// Builds a DMP from its parts. `y0` and `g` have `n` entries, `weights`
    /// has `n` rows of `params.n_basis` weights. Everything must be finite and
    /// `tau > 0`.
    pub fn new(
        params: DmpParams,
        tau: f64,
        y0: &[f64],
        g: &[f64],
        weights: &[&[f64]],
    ) -> Result<Self, DmpError> {
        params.validate()?;
        let n = y0.len();
        check_joints(n)?;
        if g.len() != n {
            return Err(DmpError::Length {
                what: "g",
                found: g.len(),
                expected: n,
            });
        }
        if weights.len() != n {
            return Err(DmpError::Length {
                what: "weights",
                found: weights.len(),
                expected: n,
            });
        }
        if !(tau.is_finite() && tau > 0.0) {
            return Err(DmpError::NonPositive {
                name: "tau",
                value: tau,
            });
        }
        let (c, inv_var) = params.basis();
        let mut d = Self {
            n,
            tau,
            g: [0.0; MAX_JOINTS],
            y0: [0.0; MAX_JOINTS],
            w: [[0.0; MAX_BASIS]; MAX_JOINTS],
            params,
            c,
            inv_var,
        };
        for j in 0..n {
            check_finite(|| format!("y0[{j}]"), y0[j])?;
            check_finite(|| format!("g[{j}]"), g[j])?;
            d.y0[j] = y0[j];
            d.g[j] = g[j];
            if weights[j].len() != params.n_basis {
                return Err(DmpError::Length {
                    what: "weights row",
                    found: weights[j].len(),
                    expected: params.n_basis,
                });
            }
            for (i, &wi) in weights[j].iter().enumerate() {
                check_finite(|| format!("weights[{j}][{i}]"), wi)?;
                d.w[j][i] = wi;
            }
        }
        Ok(d)
    }

    /// Fits a DMP to a demonstration by locally weighted regression, exactly
    /// as methods.md: `demo` is row-major (`samples × n_joints`), sampled at
    /// `dt`. g = last sample, y₀ = first, τ = N·dt/3, ẏ = [diff(y), 0]/dt,
    /// ÿ = [diff(ẏ), 0]/dt, f_target = τ²ÿ − α_z(β_z(g − y) − τẏ), the phase is
    /// integrated along the demo by Euler (x₀ = 1, x_{k+1} = x_k − α_x x_k dt/τ),
    /// s = x(g − y₀), wᵢ = sᵀΓᵢf_target / sᵀΓᵢs. A joint with g = y₀ gets zero
    /// weights (its forcing term is identically zero).
    pub fn fit(
        demo: &[f64],
        n_joints: usize,
        dt: f64,
        params: DmpParams,
    ) -> Result<Self, DmpError> {
        params.validate()?;
        check_joints(n_joints)?;
        if !(dt.is_finite() && dt > 0.0) {
            return Err(DmpError::NonPositive {
                name: "dt",
                value: dt,
            });
        }
        if !demo.len().is_multiple_of(n_joints) {
            return Err(DmpError::Length {
                what: "demo (not a multiple of n_joints)",
                found: demo.len(),
                expected: demo.len() / n_joints * n_joints,
            });
        }
        let p = demo.len() / n_joints;
        if p < 3 {
            return Err(DmpError::TooShort(p));
        }
        for (k, v) in demo.iter().enumerate() {
            check_finite(|| format!("demo[{}][{}]", k / n_joints, k % n_joints), *v)?;
        }
        let n = n_joints;
        let nb = params.n_basis;
        let tau = p as f64 * dt / 3.0;
        let (c, inv_var) = params.basis();
        let at = |k: usize, j: usize| demo[k * n + j];
        let mut y0 = [0.0; MAX_JOINTS];
        let mut g = [0.0; MAX_JOINTS];
        for j in 0..n {
            y0[j] = at(0, j);
            g[j] = at(p - 1, j);
        }
        // Accumulators: num[j][i] = Σ_k x_k ψ_ik f_k, den[i] = Σ_k x_k² ψ_ik
        // (the common factor (g − y₀) is applied at the end).
        let mut num = [[0.0; MAX_BASIS]; MAX_JOINTS];
        let mut den = [0.0; MAX_BASIS];
        let mut psi = [0.0; MAX_BASIS];
        let mut x = 1.0;
        let inv_dt = 1.0 / dt;
        let vel = |k: usize, j: usize| {
            if k + 1 < p {
                (at(k + 1, j) - at(k, j)) * inv_dt
            } else {
                0.0
            }
        };
        for k in 0..p {
            for i in 0..nb {
                let d = x - c[i];
                psi[i] = (-0.5 * d * d * inv_var[i]).exp();
                den[i] += x * x * psi[i];
            }
            for j in 0..n {
                let yd = vel(k, j);
                let ydd = if k + 1 < p {
                    (vel(k + 1, j) - yd) * inv_dt
                } else {
                    0.0
                };
                let f = tau * tau * ydd
                    - params.alpha_z * (params.beta_z * (g[j] - at(k, j)) - tau * yd);
                let xf = x * f;
                for i in 0..nb {
                    num[j][i] += xf * psi[i];
                }
            }
            x -= params.alpha_x * x / tau * dt;
        }
        let mut w = [[0.0; MAX_BASIS]; MAX_JOINTS];
        for j in 0..n {
            let amp = g[j] - y0[j];
            for i in 0..nb {
                // wᵢ = Σ s ψ f / Σ s² ψ with s = x·amp.
                let d = den[i] * amp * amp;
                w[j][i] = if d > 0.0 { num[j][i] * amp / d } else { 0.0 };
            }
        }
        let rows: [&[f64]; MAX_JOINTS] = std::array::from_fn(|j| &w[j][..nb]);
        Self::new(params, tau, &y0[..n], &g[..n], &rows[..n])
    }

    /// Like [`Dmp::fit`] for fixed-width rows, e.g. `&[[f64; 7]]`, with the
    /// default parameters.
    pub fn fit_rows<const N: usize>(demo: &[[f64; N]], dt: f64) -> Result<Self, DmpError> {
        Self::fit(demo.as_flattened(), N, dt, DmpParams::default())
    }

    /// Number of joints.
    pub fn n_joints(&self) -> usize {
        self.n
    }
    /// Nominal time constant τ.
    pub fn tau(&self) -> f64 {
        self.tau
    }
    /// Goal (first `n` entries meaningful).
    pub fn goal(&self) -> &Joints {
        &self.g
    }
    /// Start y₀ (first `n` entries meaningful).
    pub fn start(&self) -> &Joints {
        &self.y0
    }
    /// Constants.
    pub fn params(&self) -> &DmpParams {
        &self.params
    }
    /// Weights of joint `j` (`n_basis` entries).
    pub fn weights(&self, j: usize) -> &[f64] {
        &self.w[j][..self.params.n_basis]
    }

    /// Changes the time scale: the trajectory keeps its shape and lasts
    /// `tau / old_tau` times as long.
    pub fn set_tau(&mut self, tau: f64) -> Result<(), DmpError> {
        if !(tau.is_finite() && tau > 0.0) {
            return Err(DmpError::NonPositive {
                name: "tau",
                value: tau,
            });
        }
        self.tau = tau;
        Ok(())
    }

    /// Changes the goal; the forcing term scales with (g − y₀).
    pub fn set_goal(&mut self, g: &[f64]) -> Result<(), DmpError> {
        if g.len() != self.n {
            return Err(DmpError::Length {
                what: "g",
                found: g.len(),
                expected: self.n,
            });
        }
        for (j, v) in g.iter().enumerate() {
            check_finite(|| format!("g[{j}]"), *v)?;
        }
        self.g[..self.n].copy_from_slice(g);
        Ok(())
    }

    /// Changes the start y₀ (the state of a new execution starts there).
    pub fn set_start(&mut self, y0: &[f64]) -> Result<(), DmpError> {
        if y0.len() != self.n {
            return Err(DmpError::Length {
                what: "y0",
                found: y0.len(),
                expected: self.n,
            });
        }
        for (j, v) in y0.iter().enumerate() {
            check_finite(|| format!("y0[{j}]"), *v)?;
        }
        self.y0[..self.n].copy_from_slice(y0);
        Ok(())
    }

    /// Forcing term f_j(x) of every joint, written into `out`.
    #[inline]
    pub fn forcing(&self, x: f64, out: &mut Joints) {
        let nb = self.params.n_basis;
        let mut psi = [0.0; MAX_BASIS];
        let mut sum = 0.0;
        for i in 0..nb {
            let d = x - self.c[i];
            psi[i] = (-0.5 * d * d * self.inv_var[i]).exp();
            sum += psi[i] + BASIS_SUM_EPSILON;
        }
        let scale = x / sum;
        for j in 0..self.n {
            let mut acc = 0.0;
            for i in 0..nb {
                acc += self.w[j][i] * psi[i];
            }
            out[j] = acc * scale * (self.g[j] - self.y0[j]);
        }
    }

    /// The state at the start of an execution: x = 1, z = 0, y = y₀.
    pub fn initial_state(&self) -> DmpState {
        DmpState {
            x: 1.0,
            z: [0.0; MAX_JOINTS],
            y: self.y0,
        }
    }

    /// Advances `st` by one semi-implicit Euler step of length `dt` with the
    /// (possibly adapted) time parameter `tau_a`, its derivative `tau_a_dot`
    /// and an additive coupling term `ct` in the ż equation. Returns the
    /// velocity ẏ = z/τ_a and acceleration ÿ = (żτ_a − zτ̇_a)/τ_a² *at the
    /// state before the step*, the state itself being read from `st` first.
    #[inline]
    pub fn advance(
        &self,
        st: &mut DmpState,
        tau_a: f64,
        tau_a_dot: f64,
        ct: &Joints,
        dt: f64,
    ) -> (Joints, Joints) {
        let mut f = [0.0; MAX_JOINTS];
        self.forcing(st.x, &mut f);
        let p = &self.params;
        let mut yd = [0.0; MAX_JOINTS];
        let mut ydd = [0.0; MAX_JOINTS];
        let inv_tau = 1.0 / tau_a;
        for j in 0..self.n {
            let z = st.z[j];
            let zd = (p.alpha_z * (p.beta_z * (self.g[j] - st.y[j]) - z) + f[j] + ct[j]) * inv_tau;
            yd[j] = z * inv_tau;
            ydd[j] = (zd * tau_a - z * tau_a_dot) * inv_tau * inv_tau;
            let z_new = z + zd * dt;
            st.z[j] = z_new;
            st.y[j] += z_new * inv_tau * dt;
        }
        st.x -= p.alpha_x * st.x * inv_tau * dt;
        (yd, ydd)
    }

    /// Uncoupled rollout from the start: `steps` samples at `dt`; sample k is
    /// the state at time k·dt (sample 0 is y₀ at rest).
    pub fn rollout(&self, steps: usize, dt: f64) -> Vec<DmpSample> {
        let mut st = self.initial_state();
        let zero = [0.0; MAX_JOINTS];
        let mut out = Vec::with_capacity(steps);
        for _ in 0..steps {
            let y = st.y;
            let x = st.x;
            let (yd, ydd) = self.advance(&mut st, self.tau, 0.0, &zero, dt);
            out.push(DmpSample { y, yd, ydd, x });
        }
        out
    }
}
