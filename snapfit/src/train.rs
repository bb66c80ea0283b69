//! Training by Adam on the weighted cross-entropy of Paper III:
//! L = −(1/D) Σ_d Σ_a y_a log ŷ_a · w_rᵀ y, w_r = [r 1]ᵀ, r = negatives /
//! positives. Minibatches in a seeded order, so the same data and seed give
//! the same model bit for bit.

use motion::rng::Rng;

use crate::dataset::{LabeledWindow, fit_normalizer};
use crate::metrics::Confusion;
use crate::model::{InputMode, MAX_WINDOW, Model, Provenance};
use crate::rnn::{MAX_CH, Vector, Weights};

/// Largest global norm of a minibatch gradient.
const CLIP: f64 = 1.0;

/// How to train.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainOptions {
    /// Passes over the whole training set.
    pub epochs: usize,
    /// Windows per step of Adam.
    pub batch: usize,
    /// Adam's initial step size α (decays linearly to α/10).
    pub learning_rate: f64,
    /// Seed of the initial weights.
    pub seed: u64,
    /// Input transform to fit.
    pub input: InputMode,
    /// Sample rate of the torques (Hz), written into the model.
    pub rate_hz: u32,
}

impl Default for TrainOptions {
    fn default() -> Self {
        Self {
            epochs: 250,
            batch: 64,
            learning_rate: 0.005,
            seed: 1,
            input: InputMode::WindowRelative,
            rate_hz: 250,
        }
    }
}

/// A trained model and how its loss went.
#[derive(Debug, Clone)]
pub struct Trained {
    /// The model.
    pub model: Model,
    /// The mean loss L over each epoch.
    pub losses: Vec<f64>,
}

/// Why a training set cannot be trained on.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrainError {
    /// No positive or no negative window.
    #[error(
        "the training set has {positives} positive and {negatives} negative windows; both are needed"
    )]
    OneClass {
        /// Positive windows.
        positives: usize,
        /// Negative windows.
        negatives: usize,
    },
    /// Windows of another length than n_pre + 1 + n_post.
    #[error("window {index} has {len} samples, expected {expected}")]
    Length {
        /// Index of the window.
        index: usize,
        /// Its length.
        len: usize,
        /// T.
        expected: usize,
    },
    /// A non-finite torque.
    #[error("window {index} holds a non-finite torque")]
    NotFinite {
        /// Index of the window.
        index: usize,
    },
    /// The loss diverged.
    #[error("the loss diverged at epoch {epoch}; lower the learning rate")]
    Diverged {
        /// The epoch.
        epoch: usize,
    },
}

/// Trains a model with windows of `n_pre + 1 + n_post` samples of `n`
/// channels.
pub fn train(
    set: &[LabeledWindow],
    n: usize,
    n_pre: usize,
    n_post: usize,
    opts: &TrainOptions,
) -> Result<Trained, TrainError> {
    let t = n_pre + 1 + n_post;
    assert!(t <= MAX_WINDOW);
    for (index, w) in set.iter().enumerate() {
        if w.raw.len() != t {
            return Err(TrainError::Length {
                index,
                len: w.raw.len(),
                expected: t,
            });
        }
        if w.raw.iter().any(|x| x[..n].iter().any(|v| !v.is_finite())) {
            return Err(TrainError::NotFinite { index });
        }
    }
    let positives = set.iter().filter(|w| w.positive).count();
    let negatives = set.len() - positives;
    if positives == 0 || negatives == 0 {
        return Err(TrainError::OneClass {
            positives,
            negatives,
        });
    }
    let r = negatives as f64 / positives as f64;
    let input = fit_normalizer(opts.input, n, set);
    let xs: Vec<(Vec<Vector>, bool)> = set
        .iter()
        .map(|w| {
            let mut x = vec![[0.0; MAX_CH]; t];
            input.apply(n, w.raw.iter().copied(), &mut x);
            (x, w.positive)
        })
        .collect();

    let mut rng = Rng::new(opts.seed);
    let mut weights = Weights::random(n, &mut rng);
    let mut adam = Adam::new(weights.len());
    let mut hs = vec![[0.0; MAX_CH]; t];
    let mut grad_flat = Vec::with_capacity(weights.len());
    let mut losses = Vec::with_capacity(opts.epochs);
    // The step size decays linearly to a tenth over the epochs.
    let lr_at =
        |epoch: usize| opts.learning_rate * (1.0 - 0.9 * epoch as f64 / opts.epochs.max(1) as f64);
    let mut order: Vec<usize> = (0..xs.len()).collect();
    let batch = opts.batch.max(1);
    for epoch in 0..opts.epochs {
        // Fisher–Yates with the training seed's stream.
        for i in (1..order.len()).rev() {
            order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
        }
        let mut loss = 0.0;
        for chunk in order.chunks(batch) {
            let mut grad = Weights::zeros(n);
            for &i in chunk {
                let (x, positive) = &xs[i];
                let weight = if *positive { r } else { 1.0 };
                loss += weights.accumulate_gradient(x, *positive, weight, &mut hs, &mut grad);
            }
            grad_flat.clear();
            let scale = chunk.len() as f64;
            grad.for_each_mut(|g| grad_flat.push(*g / scale));
            // Gradients through time can explode on long windows: clip the
            // global norm.
            let norm = grad_flat.iter().map(|g| g * g).sum::<f64>().sqrt();
            if norm > CLIP {
                grad_flat.iter_mut().for_each(|g| *g *= CLIP / norm);
            }
            adam.step(&mut weights, &grad_flat, lr_at(epoch));
        }
        // The mean loss over the epoch (taken during it).
        loss /= xs.len() as f64;
        if !loss.is_finite() {
            return Err(TrainError::Diverged { epoch });
        }
        losses.push(loss);
    }
    if !weights.is_finite() {
        return Err(TrainError::Diverged { epoch: opts.epochs });
    }
    Ok(Trained {
        model: Model {
            n_pre,
            n_post,
            threshold: 0.5,
            rate_hz: opts.rate_hz,
            input,
            weights,
            provenance: Provenance {
                seed: opts.seed,
                r,
                epochs: opts.epochs,
                ..Provenance::default()
            },
        },
        losses,
    })
}

/// The model's decisions on labelled windows.
pub fn evaluate(model: &Model, set: &[LabeledWindow]) -> Confusion {
    let mut c = Confusion::default();
    for w in set {
        let p = model.probability(w.raw.iter().copied());
        c.add(w.positive, p > model.threshold);
    }
    c
}

/// Adam (Kingma & Ba) with the usual β₁ = 0.9, β₂ = 0.999, ε = 1e-8.
#[derive(Debug, Clone)]
struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
    t: i32,
}

impl Adam {
    fn new(len: usize) -> Self {
        Self {
            m: vec![0.0; len],
            v: vec![0.0; len],
            t: 0,
        }
    }

    fn step(&mut self, p: &mut Weights, grad: &[f64], lr: f64) {
        const B1: f64 = 0.9;
        const B2: f64 = 0.999;
        self.t += 1;
        let c1 = 1.0 - B1.powi(self.t);
        let c2 = 1.0 - B2.powi(self.t);
        let mut k = 0;
        let (m, v) = (&mut self.m, &mut self.v);
        p.for_each_mut(|x| {
            let g = grad[k];
            m[k] = B1 * m[k] + (1.0 - B1) * g;
            v[k] = B2 * v[k] + (1.0 - B2) * g * g;
            *x -= lr * (m[k] / c1) / ((v[k] / c2).sqrt() + 1e-8);
            k += 1;
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Windows where a positive holds a step on channel 2 after sample 2.
    fn toy(seed: u64, pos: usize, neg: usize) -> Vec<LabeledWindow> {
        let mut rng = Rng::new(seed);
        (0..pos + neg)
            .map(|i| {
                let positive = i < pos;
                let raw = (0..5)
                    .map(|k| {
                        let mut x: Vector = std::array::from_fn(|_| 3.0 + 0.05 * rng.normal());
                        if positive && k > 2 {
                            x[2] += 1.0;
                        }
                        x
                    })
                    .collect();
                LabeledWindow {
                    raw,
                    positive,
                    episode: i,
                    start: 0,
                }
            })
            .collect()
    }

    #[test]
    fn learns_a_step_and_generalises() {
        let set = toy(1, 10, 200);
        let t = train(&set, 7, 2, 2, &TrainOptions::default()).unwrap();
        assert!(
            t.losses.last().unwrap() < &(0.1 * t.losses[0]),
            "{:?}",
            &t.losses[..3]
        );
        assert_eq!(t.model.provenance.r, 20.0);
        let test = evaluate(&t.model, &toy(2, 25, 500));
        assert_eq!(test.f1(), 1.0, "{}", test.row());
    }

    #[test]
    fn the_same_seed_gives_the_same_model() {
        let set = toy(3, 5, 50);
        let opts = TrainOptions {
            epochs: 50,
            ..TrainOptions::default()
        };
        let a = train(&set, 7, 2, 2, &opts).unwrap().model;
        let b = train(&set, 7, 2, 2, &opts).unwrap().model;
        assert_eq!(a, b);
        let c = train(&set, 7, 2, 2, &TrainOptions { seed: 9, ..opts })
            .unwrap()
            .model;
        assert_ne!(a.weights, c.weights);
    }

    #[test]
    fn bad_sets_are_refused() {
        let set = toy(4, 0, 10);
        assert_eq!(
            train(&set, 7, 2, 2, &TrainOptions::default()).unwrap_err(),
            TrainError::OneClass {
                positives: 0,
                negatives: 10
            }
        );
        let mut set = toy(4, 2, 10);
        assert!(matches!(
            train(&set, 7, 1, 1, &TrainOptions::default()),
            Err(TrainError::Length {
                index: 0,
                len: 5,
                expected: 3
            })
        ));
        set[3].raw[1][4] = f64::NAN;
        assert_eq!(
            train(&set, 7, 2, 2, &TrainOptions::default()).unwrap_err(),
            TrainError::NotFinite { index: 3 }
        );
    }
}
