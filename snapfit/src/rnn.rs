//! The recurrent network of Paper III, written out for 7 units.
//!
//! h¹ = tanh(b + U x¹), hᵗ = tanh(b + W hᵗ⁻¹ + U xᵗ), o = c + V h^T,
//! ŷ = softmax(o); the window is a snap when ŷ₁ > 0.5. The hidden layer has
//! as many units as there are input channels (one per joint). Arrays are
//! fixed-size (7 × 7); a 6-joint model uses the top-left 6 × 6 block and
//! keeps the rest zero. The forward pass does not allocate.

use motion::rng::Rng;

/// Largest number of channels (joints) and hidden units.
pub const MAX_CH: usize = shared_types::MAX_JOINTS;

/// One sample of all channels, or one hidden state.
pub type Vector = [f64; MAX_CH];
/// A channels × channels weight matrix (row = output unit).
pub type Matrix = [[f64; MAX_CH]; MAX_CH];

/// The network's parameters U, W, b, V, c for `n` channels.
#[derive(Debug, Clone, PartialEq)]
pub struct Weights {
    /// Channels = hidden units in use (1..=7).
    pub n: usize,
    /// Input weights, n × n.
    pub u: Matrix,
    /// Recurrent weights, n × n.
    pub w: Matrix,
    /// Hidden bias, n.
    pub b: Vector,
    /// Output weights, 2 × n (row 0: "snap", row 1: "no snap").
    pub v: [Vector; 2],
    /// Output bias, 2.
    pub c: [f64; 2],
}

/// ŷ₁ = e^{o₁} / (e^{o₁} + e^{o₂}), computed without overflow.
pub fn snap_probability(o: [f64; 2]) -> f64 {
    1.0 / (1.0 + (o[1] - o[0]).exp())
}

impl Weights {
    /// All-zero parameters for `n` channels.
    pub fn zeros(n: usize) -> Self {
        assert!((1..=MAX_CH).contains(&n), "1..={MAX_CH} channels, not {n}");
        Self {
            n,
            u: [[0.0; MAX_CH]; MAX_CH],
            w: [[0.0; MAX_CH]; MAX_CH],
            b: [0.0; MAX_CH],
            v: [[0.0; MAX_CH]; 2],
            c: [0.0; 2],
        }
    }

    /// Random initial parameters (Glorot-uniform matrices, zero biases),
    /// the same for the same seed.
    pub fn random(n: usize, rng: &mut Rng) -> Self {
        let mut p = Self::zeros(n);
        let a = (6.0 / (2 * n) as f64).sqrt();
        let av = (6.0 / (n + 2) as f64).sqrt();
        for i in 0..n {
            for j in 0..n {
                p.u[i][j] = rng.range(-a, a);
                p.w[i][j] = rng.range(-a, a) * 0.5;
            }
        }
        for k in 0..2 {
            for j in 0..n {
                p.v[k][j] = rng.range(-av, av);
            }
        }
        p
    }

    /// Number of trainable parameters: 2n² + n + 2n + 2.
    pub fn len(&self) -> usize {
        2 * self.n * self.n + 3 * self.n + 2
    }

    /// Whether the network has no parameters (never: n ≥ 1).
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Every parameter in use, in a fixed order (U, W, b, V, c), mutably.
    pub fn for_each_mut(&mut self, mut f: impl FnMut(&mut f64)) {
        let n = self.n;
        for row in self.u.iter_mut().take(n) {
            row[..n].iter_mut().for_each(&mut f);
        }
        for row in self.w.iter_mut().take(n) {
            row[..n].iter_mut().for_each(&mut f);
        }
        self.b[..n].iter_mut().for_each(&mut f);
        for row in self.v.iter_mut() {
            row[..n].iter_mut().for_each(&mut f);
        }
        self.c.iter_mut().for_each(&mut f);
    }

    /// Whether every parameter is finite.
    pub fn is_finite(&self) -> bool {
        let mut ok = true;
        self.clone().for_each_mut(|x| ok &= x.is_finite());
        ok
    }

    /// One recurrence step: h ← tanh(b + W h + U x) (`first` omits W h).
    #[inline]
    fn step(&self, h: &Vector, x: &Vector, first: bool) -> Vector {
        let n = self.n;
        let mut out = [0.0; MAX_CH];
        for i in 0..n {
            let mut a = self.b[i];
            for j in 0..n {
                a += self.u[i][j] * x[j];
            }
            if !first {
                for j in 0..n {
                    a += self.w[i][j] * h[j];
                }
            }
            out[i] = a.tanh();
        }
        out
    }

    /// The output logits o = c + V h.
    #[inline]
    fn output(&self, h: &Vector) -> [f64; 2] {
        let mut o = self.c;
        for (k, ok) in o.iter_mut().enumerate() {
            for j in 0..self.n {
                *ok += self.v[k][j] * h[j];
            }
        }
        o
    }

    /// Reads a window of (already normalised) inputs and returns the logits.
    /// Allocation-free.
    pub fn logits<'a>(&self, xs: impl IntoIterator<Item = &'a Vector>) -> [f64; 2] {
        let mut h = [0.0; MAX_CH];
        for (t, x) in xs.into_iter().enumerate() {
            h = self.step(&h, x, t == 0);
        }
        self.output(&h)
    }

    /// ŷ₁ for a window of normalised inputs.
    pub fn probability<'a>(&self, xs: impl IntoIterator<Item = &'a Vector>) -> f64 {
        snap_probability(self.logits(xs))
    }

    /// Forward pass that keeps every hidden state (`hs.len() == xs.len()`),
    /// for training.
    pub fn forward_trace(&self, xs: &[Vector], hs: &mut [Vector]) -> [f64; 2] {
        debug_assert_eq!(xs.len(), hs.len());
        let mut h = [0.0; MAX_CH];
        for (t, x) in xs.iter().enumerate() {
            h = self.step(&h, x, t == 0);
            hs[t] = h;
        }
        self.output(&h)
    }

    /// Adds to `grad` the gradient of `weight · (−log ŷ_label)` for one
    /// window (back-propagation through time) and returns that loss.
    /// `positive` selects the label ("snap" is class 0). `hs` is scratch
    /// space of the window's length.
    pub fn accumulate_gradient(
        &self,
        xs: &[Vector],
        positive: bool,
        weight: f64,
        hs: &mut [Vector],
        grad: &mut Weights,
    ) -> f64 {
        let n = self.n;
        let o = self.forward_trace(xs, hs);
        let p1 = snap_probability(o);
        let y = if positive { [1.0, 0.0] } else { [0.0, 1.0] };
        let yhat = [p1, 1.0 - p1];
        // −log ŷ_label, computed from the logits to stay finite.
        let d = if positive { o[1] - o[0] } else { o[0] - o[1] };
        let loss = weight * softplus(d);
        let dout = [weight * (yhat[0] - y[0]), weight * (yhat[1] - y[1])];
        let t_last = xs.len() - 1;
        let mut dh = [0.0; MAX_CH];
        for k in 0..2 {
            grad.c[k] += dout[k];
            for j in 0..n {
                grad.v[k][j] += dout[k] * hs[t_last][j];
                dh[j] += self.v[k][j] * dout[k];
            }
        }
        for t in (0..xs.len()).rev() {
            let mut da = [0.0; MAX_CH];
            for i in 0..n {
                da[i] = dh[i] * (1.0 - hs[t][i] * hs[t][i]);
                grad.b[i] += da[i];
                for j in 0..n {
                    grad.u[i][j] += da[i] * xs[t][j];
                }
            }
            let mut prev = [0.0; MAX_CH];
            if t > 0 {
                for i in 0..n {
                    for j in 0..n {
                        grad.w[i][j] += da[i] * hs[t - 1][j];
                        prev[j] += self.w[i][j] * da[i];
                    }
                }
            }
            dh = prev;
        }
        loss
    }
}

/// ln(1 + eˣ) without overflow.
fn softplus(x: f64) -> f64 {
    if x > 30.0 { x } else { x.exp().ln_1p() }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn window(rng: &mut Rng, t: usize) -> Vec<Vector> {
        (0..t)
            .map(|_| std::array::from_fn(|_| rng.normal()))
            .collect()
    }

    #[test]
    fn forward_pass_follows_the_equations_by_hand() {
        // One channel: h1 = tanh(b + u x1), h2 = tanh(b + w h1 + u x2).
        let mut p = Weights::zeros(1);
        p.u[0][0] = 0.5;
        p.w[0][0] = -0.3;
        p.b[0] = 0.1;
        p.v[0][0] = 2.0;
        p.v[1][0] = -1.0;
        p.c = [0.2, -0.1];
        let xs = [
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [-2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ];
        let h1 = (0.1f64 + 0.5).tanh();
        let h2 = (0.1 - 0.3 * h1 - 1.0f64).tanh();
        let o = [0.2 + 2.0 * h2, -0.1 - h2];
        let want = o[0].exp() / (o[0].exp() + o[1].exp());
        assert!((p.probability(&xs) - want).abs() < 1e-15);
        assert_eq!(p.logits(&xs), o);
    }

    #[test]
    fn gradient_matches_finite_differences() {
        let mut rng = Rng::new(7);
        let p = Weights::random(7, &mut rng);
        let xs = window(&mut rng, 6);
        let mut hs = vec![[0.0; MAX_CH]; xs.len()];
        for positive in [true, false] {
            let mut g = Weights::zeros(7);
            let weight = if positive { 20.0 } else { 1.0 };
            p.accumulate_gradient(&xs, positive, weight, &mut hs, &mut g);
            let mut analytic = Vec::new();
            g.clone().for_each_mut(|x| analytic.push(*x));
            assert_eq!(analytic.len(), p.len());
            let loss = |q: &Weights| {
                let mut hs = vec![[0.0; MAX_CH]; xs.len()];
                q.accumulate_gradient(&xs, positive, weight, &mut hs, &mut Weights::zeros(7))
            };
            for k in 0..p.len() {
                let eps = 1e-6;
                let mut plus = p.clone();
                let mut minus = p.clone();
                let mut i = 0;
                plus.for_each_mut(|x| {
                    if i == k {
                        *x += eps;
                    }
                    i += 1;
                });
                i = 0;
                minus.for_each_mut(|x| {
                    if i == k {
                        *x -= eps;
                    }
                    i += 1;
                });
                let numeric = (loss(&plus) - loss(&minus)) / (2.0 * eps);
                assert!(
                    (numeric - analytic[k]).abs() < 1e-6 * (1.0 + numeric.abs()),
                    "parameter {k}: numeric {numeric}, analytic {}",
                    analytic[k]
                );
            }
        }
    }

    #[test]
    fn six_channels_leave_the_seventh_unused() {
        let mut rng = Rng::new(3);
        let p = Weights::random(6, &mut rng);
        assert_eq!(p.len(), 2 * 36 + 18 + 2);
        let mut xs = window(&mut rng, 5);
        let before = p.probability(&xs);
        for x in &mut xs {
            x[6] = 1e6;
        }
        assert_eq!(p.probability(&xs), before);
    }

    #[test]
    fn extreme_logits_stay_finite() {
        assert_eq!(snap_probability([1000.0, -1000.0]), 1.0);
        assert_eq!(snap_probability([-1000.0, 1000.0]), 0.0);
        assert_eq!(softplus(1000.0), 1000.0);
    }
}
