//! Synthetic, seeded correction cases shared by the tests and the benchmark.
#![allow(dead_code)]

use motion::rng::Rng;

/// A synthetic case: a deficient trajectory produced "by a DMP" (smooth), and
/// a corrective demonstration that retraces it from its end back to row
/// `junction` and then goes on along a corrected path, with a human-like hand
/// (an offset of a few mrad at the mark, smoothed tremor noise, varying speed).
pub struct Case {
    pub dims: usize,
    pub deficient: Vec<f64>,
    pub corrective: Vec<f64>,
    pub split: usize,
    /// The deficient row the operator came back to.
    pub junction: usize,
}

/// Rows the hand holds still at the end of y_cr (0.2 s).
pub const HOLD: usize = 50;

fn minjerk(s: f64) -> f64 {
    let s = s.clamp(0.0, 1.0);
    s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
}

/// Builds a case with `k` deficient rows, the operator's junction at
/// deficient row `junction`, `ycr_rows` rows of y_cr, noise σ `noise` (rad).
pub fn case(
    dims: usize,
    k: usize,
    junction: usize,
    ycr_rows: usize,
    noise: f64,
    seed: u64,
) -> Case {
    let mut rng = Rng::new(seed);
    let base: Vec<f64> = (0..dims).map(|_| rng.range(-1.0, 1.0)).collect();
    let amp: Vec<f64> = (0..dims).map(|_| rng.range(-0.8, 0.8)).collect();
    let wig: Vec<f64> = (0..dims).map(|_| rng.range(-0.1, 0.1)).collect();
    let freq: Vec<f64> = (0..dims).map(|_| rng.range(0.5, 1.5)).collect();
    let yd = |p: f64, j: usize| {
        base[j] + amp[j] * minjerk(p) + wig[j] * (std::f64::consts::PI * freq[j] * p).sin()
    };
    let mut deficient = Vec::with_capacity(k * dims);
    for r in 0..k {
        let p = r as f64 / (k - 1) as f64;
        for j in 0..dims {
            deficient.push(yd(p, j));
        }
    }
    // Hand: offset at the mark and tremor.
    let offset: Vec<f64> = (0..dims).map(|_| rng.range(-4e-3, 4e-3)).collect();
    let mut tremor = vec![0.0; dims];
    // AR(1) with pole 0.9: stationary σ = `noise`, correlated over ~40 ms.
    let gain = noise * (1.0f64 - 0.81).sqrt();
    let mut hand = |rng: &mut Rng, out: &mut Vec<f64>, y: &[f64]| {
        for j in 0..dims {
            tremor[j] = 0.9 * tremor[j] + gain * rng.normal();
            out.push(y[j] + tremor[j]);
        }
    };
    let mut corrective = Vec::new();
    // Retrace: from the end back to `junction`, at 1.2× the deficient speed,
    // the offset growing in.
    let back = k - 1 - junction;
    let back_rows = ((back as f64) / 1.2).ceil().max(1.0) as usize;
    let mut y = vec![0.0; dims];
    for r in 0..back_rows {
        let q = r as f64 / back_rows as f64;
        let row = (k - 1) as f64 - q * back as f64;
        for j in 0..dims {
            y[j] = yd(row / (k - 1) as f64, j) + offset[j] * q;
        }
        hand(&mut rng, &mut corrective, &y);
    }
    let split = back_rows;
    // Corrected path: from the junction (plus offset) to a new goal, leaving
    // along the deficient direction and bending away.
    let start: Vec<f64> = (0..dims)
        .map(|j| yd(junction as f64 / (k - 1) as f64, j) + offset[j])
        .collect();
    let dir: Vec<f64> = (0..dims)
        .map(|j| {
            let p = junction as f64 / (k - 1) as f64;
            (yd(p + 1.0 / (k - 1) as f64, j) - yd(p, j)) * (k - 1) as f64
        })
        .collect();
    let goal_shift: Vec<f64> = (0..dims).map(|_| rng.range(-0.15, 0.15)).collect();
    // The hand moves for all but the last HOLD rows, then holds still at the
    // goal before the operator stops the recording.
    let moving = ycr_rows.saturating_sub(HOLD).max(2);
    let dur = moving as f64;
    for r in 0..ycr_rows {
        let q = (r.min(moving - 1)) as f64 / (dur - 1.0);
        for j in 0..dims {
            // Initial velocity as the deficient path's (per row), fading, plus
            // a min-jerk move to the shifted goal.
            let lead = dir[j] / (k - 1) as f64 * dur * (q - q * q);
            y[j] = start[j] + lead + goal_shift[j] * minjerk(q);
        }
        hand(&mut rng, &mut corrective, &y);
    }
    Case {
        dims,
        deficient,
        corrective,
        split,
        junction,
    }
}
