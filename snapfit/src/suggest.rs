//! Suggested labels for recorded presses: where a model calls a press's
//! snap, moved to the sample a label names (the snap transient's peak, see
//! [`crate::labels`]).
//!
//! The model runs over the press's torques as the live classifier does
//! ([`crate::detector::RnnDetector`]: one window ending at every sample,
//! past samples only) and its first positive decision is where it calls the
//! snap. That decision comes a few samples *before* the peak a label names
//! (the shipped model fires while the force is still falling: −4..−1
//! samples, notes §42), so the suggestion is the peak of the transient the
//! model saw, found by [`peak_in`]: where the steepest change of the joint
//! torques away from their level before it ends.

use crate::model::Model;
use crate::rnn::Vector;

/// How far (samples) a peak may lie after the steepest change that leads
/// to it: the drop of a snap lasts up to 9 samples and its ring can push
/// the peak a few beyond (`physics::Part::peak_index`).
pub const PEAK_WALK: usize = 15;

/// Samples averaged for the level before a transient.
const LEVEL_SAMPLES: usize = 4;

/// What a model suggests for one press.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Suggestion {
    /// The suggested peak (an index into the press's samples); `None`: the
    /// model does not call a snap in it.
    pub snap: Option<usize>,
    /// The sample whose window the model first decided positive.
    pub decided_at: Option<usize>,
    /// The highest ŷ₁ of the windows looked at.
    pub max_probability: f64,
}

/// The first sample in `from..=to` whose window (the model's T samples
/// ending at it) the model decides positive. `tau` holds contiguous
/// samples of `n` = the model's channels; windows that would begin before
/// `tau[0]` are not decided. Also the highest ŷ₁ seen.
pub fn first_positive(
    model: &Model,
    tau: &[Vector],
    from: usize,
    to: usize,
) -> (Option<usize>, f64) {
    let t = model.window();
    let mut max = 0.0_f64;
    if tau.len() < t {
        return (None, max);
    }
    for k in from.max(t - 1)..=to.min(tau.len() - 1) {
        let p = model.probability(tau[k + 1 - t..=k].iter().copied());
        max = max.max(p);
        if p > model.threshold {
            return (Some(k), max);
        }
    }
    (None, max)
}

/// The torque peak of the transient whose steepest part lies in
/// `lo..=hi`: with d(k) the distance (Euclidean, first `n` joints) of
/// sample k's torques from their level before `lo` (the mean of the
/// [`LEVEL_SAMPLES`] samples before it), the sample k in `lo..=hi` where d
/// grows fastest, then on while d still grows (at most [`PEAK_WALK`]
/// samples): where the drop and the first swing of its ring end. Not the
/// farthest sample of a wider range: after a live press stops on its snap
/// the torques drift farther than the snap took them (the controller
/// settling, the friction turning). Clamped to `tau`.
pub fn peak_in(tau: &[Vector], n: usize, lo: usize, hi: usize) -> usize {
    if tau.is_empty() {
        return 0;
    }
    let hi = hi.min(tau.len() - 1);
    let lo = lo.min(hi);
    let (la, lb) = if lo >= LEVEL_SAMPLES {
        (lo - LEVEL_SAMPLES, lo)
    } else {
        (0, lo.max(1))
    };
    let mut level = [0.0; crate::rnn::MAX_CH];
    for s in &tau[la..lb] {
        for j in 0..n {
            level[j] += s[j] / (lb - la) as f64;
        }
    }
    let dist = |k: usize| -> f64 {
        (0..n)
            .map(|j| (tau[k][j] - level[j]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let rise = |k: usize| if k == 0 { 0.0 } else { dist(k) - dist(k - 1) };
    let steepest = (lo..=hi)
        .max_by(|&a, &b| rise(a).total_cmp(&rise(b)).then(b.cmp(&a)))
        .unwrap_or(lo);
    let mut k = steepest;
    while k + 1 < tau.len() && k < steepest + PEAK_WALK && dist(k + 1) > dist(k) {
        k += 1;
    }
    k
}

/// [`peak_in`] of `at − radius ..= at + radius`: the peak of the transient
/// around sample `at` (the cursor's `p` in `snapcell label`).
pub fn peak_near(tau: &[Vector], n: usize, at: usize, radius: usize) -> usize {
    peak_in(tau, n, at.saturating_sub(radius), at + radius)
}

/// The suggestion for a press: the model's first positive decision about a
/// sample k in `from..=to` (see [`first_positive`]), moved to the peak of
/// the transient whose steepest part lies in its window or the model's
/// n_post after it ([`peak_in`] of `k − T + 1 ..= k + n_post`), then by
/// `offset` samples (an operator's own habit, learnt from their labels;
/// 0 for none), clamped to `from..=to` and to `tau`.
pub fn suggest(model: &Model, tau: &[Vector], from: usize, to: usize, offset: i64) -> Suggestion {
    let (decided_at, max_probability) = first_positive(model, tau, from, to);
    let snap = decided_at.map(|k| {
        let lo = (k + 1).saturating_sub(model.window());
        let peak = peak_in(tau, model.channels(), lo, k + model.n_post) as i64 + offset;
        let hi = to.min(tau.len().saturating_sub(1)) as i64;
        peak.clamp(from as i64, hi.max(from as i64)) as usize
    });
    Suggestion {
        snap,
        decided_at,
        max_probability,
    }
}

/// The offset between an operator's labels and the peaks [`peak_in`]
/// finds: the median of `label − peak` over `pairs` (label, the peak found
/// near it), rounded toward zero, within ±`limit`; 0 without pairs.
pub fn habit_offset(pairs: &[(i64, i64)], limit: i64) -> i64 {
    if pairs.is_empty() {
        return 0;
    }
    let mut d: Vec<i64> = pairs.iter().map(|(l, p)| l - p).collect();
    d.sort_unstable();
    let m = d.len() / 2;
    let median = if d.len() % 2 == 1 {
        d[m]
    } else {
        // Of the two middle ones, the one nearer zero.
        if d[m - 1].abs() <= d[m].abs() {
            d[m - 1]
        } else {
            d[m]
        }
    };
    median.clamp(-limit, limit)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::{SynthConfig, dataset};

    fn shipped() -> Model {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/models/snapfit.toml");
        Model::load(&path).unwrap()
    }

    #[test]
    fn the_peak_ends_the_steepest_rise_not_a_later_drift() {
        // Joint 0 rises by 2 over samples 10..=14 (steepest at 12),
        // overshoots at 15, rings back to 1.5 and then drifts farther
        // (a live press stopping: 1.5 + 0.2 per sample from 20); joint 1
        // is flat.
        let mut tau = vec![[0.0; 7]; 40];
        for (k, s) in tau.iter_mut().enumerate() {
            s[0] = match k {
                0..10 => 0.0,
                10..15 => [0.2, 0.8, 1.6, 1.9, 2.0][k - 10],
                15 => 2.2,
                16..20 => 1.5,
                _ => 1.5 + 0.2 * (k - 19) as f64,
            };
            s[1] = 3.0;
        }
        assert_eq!(peak_in(&tau, 2, 6, 14), 15);
        assert_eq!(peak_near(&tau, 2, 12, 6), 15);
        assert_eq!(peak_in(&tau, 2, 11, 13), 15, "from the steepest rise on");
        // A flat signal: the first sample of the range (no rise to follow).
        assert_eq!(peak_in(&[[1.0; 7]; 10], 7, 3, 7), 3);
        // Clamped to the samples.
        assert_eq!(peak_in(&tau, 2, 100, 200), 39);
        assert_eq!(peak_near(&[], 2, 3, 3), 0);
    }

    #[test]
    fn the_operators_habit_is_the_median_offset_within_its_limit() {
        assert_eq!(habit_offset(&[], 3), 0);
        assert_eq!(habit_offset(&[(10, 12), (20, 22), (30, 30)], 3), -2);
        assert_eq!(
            habit_offset(&[(10, 9), (20, 18)], 3),
            1,
            "the middle one nearer 0"
        );
        assert_eq!(habit_offset(&[(10, 0), (20, 0), (30, 0)], 3), 3);
    }

    /// The shipped model's suggestions on synthetic presses it never saw
    /// (seed 99: the shipped model was trained on seed 1): every snap
    /// suggested within 2 samples of the true peak, no touch suggested.
    #[test]
    fn the_shipped_models_suggestions_land_on_the_true_peaks() {
        let m = shipped();
        let eps = dataset(&SynthConfig {
            seed: 99,
            snaps: 40,
            touches: 10,
            ..SynthConfig::default()
        });
        let mut errors = Vec::new();
        let mut raw = Vec::new();
        for e in &eps {
            let s = suggest(&m, &e.tau, 0, e.tau.len() - 1, 0);
            match (e.snap, s.snap) {
                (Some(t), Some(p)) => {
                    errors.push(p as i64 - t as i64);
                    raw.push(s.decided_at.unwrap() as i64 - t as i64);
                }
                (None, None) => {}
                (t, p) => panic!("{}: truth {t:?}, suggested {p:?}", e.kind),
            }
        }
        errors.sort_unstable();
        raw.sort_unstable();
        println!("suggested − true peak {errors:?}; decision − true peak {raw:?}");
        assert_eq!(errors.len(), 40);
        assert!(errors.iter().all(|e| e.abs() <= 1), "{errors:?}");
        assert!(raw.iter().all(|d| (-4..=-1).contains(d)), "{raw:?}");
    }
}
