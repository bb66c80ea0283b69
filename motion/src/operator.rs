//! The built-in operator model: a scripted hand for lead-through in the
//! simulated arm (Paper I's demonstration, without a person).
//!
//! Given the path the arm just ran (the deficient one, joint positions at
//! 250 Hz, row-major), the hand
//! 1. takes the arm where it stands (the path's last row) and leads it back
//!    along that path to a chosen point (a fraction of the path's arc
//!    length in joint space), with a minimum-jerk profile over the arc
//!    length;
//! 2. pauses there for a moment (the operator presses the mark here: the
//!    corrective part starts at the turn);
//! 3. follows a corrected path from the turn to a target, straight in joint
//!    space (through any via points, in order), each segment with a
//!    minimum-jerk profile;
//! 4. holds still at the target for a moment.
//!
//! Speed is human-like: each segment's duration is chosen so that its
//! peak speed (the Euclidean norm of the joint velocity) is
//! [`OperatorParams::speed`] (minimum jerk peaks at 1.875 × the mean speed).
//! On top, small smooth noise: per joint a sum of [`NOISE_WAVES`] sines of
//! random frequency (0.2–1 Hz) and phase, RMS [`OperatorParams::noise`],
//! bounded by `noise · NOISE_PEAK`, faded in over the first
//! [`NOISE_FADE_S`] so that the hand starts exactly where the arm stands,
//! and faded out over the last [`NOISE_FADE_S`] of the corrected path (the
//! part is seated at the target: the hand ends, and holds, exactly there).
//! Everything is drawn from [`crate::rng::Rng`] with the given seed: the
//! same inputs give the same hand, bit for bit.
//!
//! Planning allocates (it returns the whole hand); robot-io runs it on a
//! thread off the 250 Hz path.

use crate::rng::Rng;

/// Sines per joint in the hand's noise.
pub const NOISE_WAVES: usize = 4;
/// The noise's bound over its RMS: each sine has amplitude √(2/K), so
/// |noise| ≤ K·√(2/K)·σ = √(2K)·σ.
pub const NOISE_PEAK: f64 = 2.828_427_124_746_190_3; // √8 for K = 4
/// The highest frequency of the noise's sines (Hz): its speed is at most
/// `noise · NOISE_PEAK · 2π · NOISE_MAX_HZ`.
pub const NOISE_MAX_HZ: f64 = 1.0;
/// The lowest frequency of the noise's sines (Hz).
pub const NOISE_MIN_HZ: f64 = 0.2;
/// The noise fades in over this long (s) from the hand's first row.
pub const NOISE_FADE_S: f64 = 0.5;

/// The most the noise adds to a joint's speed (rad/s) for an RMS of
/// `noise`: its sines' slopes plus the fade-in's
/// (`noise · NOISE_PEAK · (π · NOISE_MAX_HZ + 1.875 / NOISE_FADE_S)`).
pub fn noise_speed_bound(noise: f64) -> f64 {
    noise * NOISE_PEAK * (std::f64::consts::PI * NOISE_MAX_HZ + 1.875 / NOISE_FADE_S)
}

/// What the operator does.
#[derive(Debug, Clone, PartialEq)]
pub struct OperatorParams {
    /// Where the hand turns, as a fraction of the deficient path's arc
    /// length from its start (0: retrace all of it, 1: not at all).
    pub back_to: f64,
    /// Where the corrected path ends (one value per joint).
    pub target: Vec<f64>,
    /// Points the corrected path passes on the way, in order (one value
    /// per joint each).
    pub via: Vec<Vec<f64>>,
    /// Peak speed of each segment (rad/s; a person leads an arm at about
    /// 0.1–0.3 rad/s).
    pub speed: f64,
    /// The pause at the turn (s).
    pub pause_s: f64,
    /// How long the hand holds still at the target (s).
    pub settle_s: f64,
    /// RMS of the hand's smooth noise per joint (rad).
    pub noise: f64,
    /// Seed of the noise.
    pub seed: u64,
}

impl OperatorParams {
    /// The defaults for a target: turn at 60 % of the path, 0.2 rad/s,
    /// 0.4 s pause, 0.3 s settle, 1 mrad noise, seed 1.
    pub fn to_target(target: Vec<f64>) -> Self {
        Self {
            back_to: 0.6,
            target,
            via: Vec::new(),
            speed: 0.2,
            pause_s: 0.4,
            settle_s: 0.3,
            noise: 1e-3,
            seed: 1,
        }
    }
}

/// The hand the operator model plans.
#[derive(Debug, Clone, PartialEq)]
pub struct HandPlan {
    /// Joints per row.
    pub dims: usize,
    /// Hand positions, one row per sample (row-major, `dims` per row).
    pub rows: Vec<f64>,
    /// The row at which the corrected path starts (the end of the pause):
    /// where the operator presses the mark.
    pub turn_row: usize,
    /// The first row of the pause (the retrace has ended).
    pub retrace_end_row: usize,
    /// The same hand without noise (for checks and plots).
    pub clean: Vec<f64>,
}

impl HandPlan {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len() / self.dims.max(1)
    }

    /// Whether there are no rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f64] {
        &self.rows[i * self.dims..(i + 1) * self.dims]
    }
}

/// Why the operator model cannot plan.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OperatorError {
    /// The path has no rows, or its length is not a multiple of `dims`.
    #[error("the deficient path is empty or not whole rows ({values} values for {dims} joints)")]
    BadPath {
        /// Values given.
        values: usize,
        /// Joints.
        dims: usize,
    },
    /// A value is not finite or out of its range.
    #[error("operator {what} = {value} is out of range {range}")]
    OutOfRange {
        /// Which parameter.
        what: &'static str,
        /// Its value.
        value: f64,
        /// The range.
        range: &'static str,
    },
    /// A point has the wrong number of joints.
    #[error("operator {what} has {got} values, the arm has {dims} joints")]
    Dims {
        /// Which point.
        what: &'static str,
        /// Values given.
        got: usize,
        /// Joints.
        dims: usize,
    },
    /// The plan would be longer than allowed.
    #[error("the operator's hand would take {rows} rows, more than {max} (robot.demo_max_s)")]
    TooLong {
        /// Rows it needs.
        rows: usize,
        /// Rows allowed.
        max: usize,
    },
}

/// The minimum-jerk profile: 0 at 0, 1 at 1, zero velocity and
/// acceleration at both ends.
pub fn min_jerk(t: f64) -> f64 {
    let t = t.clamp(0.0, 1.0);
    t * t * t * (10.0 + t * (-15.0 + 6.0 * t))
}

fn dist(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

/// Steps of a minimum-jerk move of `distance` at peak speed `speed`.
fn steps_for(distance: f64, speed: f64, dt: f64) -> usize {
    if distance <= 0.0 {
        0
    } else {
        (1.875 * distance / speed / dt).ceil().max(1.0) as usize
    }
}

/// Plans the hand: `path` is the deficient path (`dims` values per row, its
/// last row where the arm stands), `dt` the sample time, `max_rows` the
/// most rows the hand may have.
pub fn plan(
    path: &[f64],
    dims: usize,
    p: &OperatorParams,
    dt: f64,
    max_rows: usize,
) -> Result<HandPlan, OperatorError> {
    if dims == 0 || path.is_empty() || !path.len().is_multiple_of(dims) {
        return Err(OperatorError::BadPath {
            values: path.len(),
            dims,
        });
    }
    let range = |what, value: f64, ok: bool, range| {
        if value.is_finite() && ok {
            Ok(())
        } else {
            Err(OperatorError::OutOfRange { what, value, range })
        }
    };
    range(
        "back_to",
        p.back_to,
        (0.0..=1.0).contains(&p.back_to),
        "[0, 1]",
    )?;
    range(
        "speed",
        p.speed,
        p.speed > 0.0 && p.speed <= 2.0,
        "(0, 2] rad/s",
    )?;
    range(
        "pause_s",
        p.pause_s,
        (0.0..=60.0).contains(&p.pause_s),
        "[0, 60] s",
    )?;
    range(
        "settle_s",
        p.settle_s,
        (0.0..=60.0).contains(&p.settle_s),
        "[0, 60] s",
    )?;
    range(
        "noise",
        p.noise,
        (0.0..=0.05).contains(&p.noise),
        "[0, 0.05] rad",
    )?;
    let check_point = |what, v: &[f64]| {
        if v.len() != dims {
            return Err(OperatorError::Dims {
                what,
                got: v.len(),
                dims,
            });
        }
        for x in v {
            range(what, *x, true, "finite")?;
        }
        Ok(())
    };
    check_point("target", &p.target)?;
    for v in &p.via {
        check_point("via", v)?;
    }
    for x in path {
        range("path value", *x, true, "finite")?;
    }

    let rows_in = path.len() / dims;
    let row = |i: usize| &path[i * dims..(i + 1) * dims];
    // Cumulative arc length of the deficient path.
    let mut s = Vec::with_capacity(rows_in);
    s.push(0.0);
    for i in 1..rows_in {
        let d = dist(row(i - 1), row(i));
        s.push(s[i - 1] + d);
    }
    let length = s[rows_in - 1];
    let s_turn = p.back_to * length;
    // The position on the path at arc length `at`.
    let at_length = |at: f64, hint: &mut usize| -> Vec<f64> {
        // `at` only decreases during the retrace: walk the hint down.
        while *hint > 0 && s[*hint] > at {
            *hint -= 1;
        }
        let i = *hint;
        if i + 1 >= rows_in {
            return row(rows_in - 1).to_vec();
        }
        let span = s[i + 1] - s[i];
        let f = if span > 0.0 {
            ((at - s[i]) / span).clamp(0.0, 1.0)
        } else {
            0.0
        };
        row(i)
            .iter()
            .zip(row(i + 1))
            .map(|(a, b)| a + f * (b - a))
            .collect()
    };

    let mut clean: Vec<f64> = Vec::new();
    // 1. Retrace from the end back to the turn.
    let back = length - s_turn;
    let n_back = steps_for(back, p.speed, dt);
    let mut hint = rows_in - 1;
    clean.extend_from_slice(row(rows_in - 1));
    for k in 1..=n_back {
        let at = length - back * min_jerk(k as f64 / n_back as f64);
        let q = at_length(at, &mut hint);
        clean.extend_from_slice(&q);
    }
    let retrace_end_row = clean.len() / dims - 1;
    let turn: Vec<f64> = clean[retrace_end_row * dims..].to_vec();
    // 2. Pause.
    let n_pause = (p.pause_s / dt).round() as usize;
    for _ in 0..n_pause {
        clean.extend_from_slice(&turn);
    }
    let turn_row = clean.len() / dims - 1;
    // 3. The corrected path: segments through the via points to the target.
    let mut from = turn.clone();
    let mut points = p.via.clone();
    points.push(p.target.clone());
    for to in &points {
        let n = steps_for(dist(&from, to), p.speed, dt);
        for k in 1..=n {
            let f = min_jerk(k as f64 / n as f64);
            clean.extend(from.iter().zip(to).map(|(a, b)| a + f * (b - a)));
        }
        from = to.clone();
    }
    // 4. Settle.
    let n_settle = (p.settle_s / dt).round() as usize;
    for _ in 0..n_settle {
        clean.extend_from_slice(&from);
    }
    let total = clean.len() / dims;
    if total > max_rows {
        return Err(OperatorError::TooLong {
            rows: total,
            max: max_rows,
        });
    }

    // The smooth noise, seeded.
    let mut rng = Rng::new(p.seed);
    let amp = (2.0 / NOISE_WAVES as f64).sqrt() * p.noise;
    let waves: Vec<[(f64, f64); NOISE_WAVES]> = (0..dims)
        .map(|_| {
            std::array::from_fn(|_| {
                let f = rng.range(NOISE_MIN_HZ, NOISE_MAX_HZ);
                let phase = rng.range(0.0, std::f64::consts::TAU);
                (std::f64::consts::TAU * f, phase)
            })
        })
        .collect();
    let mut rows = clean.clone();
    // The part is seated at the target: the noise fades out again over the
    // end of the corrected path, and the hand holds exactly there.
    let t_end = (total - 1 - n_settle) as f64 * dt;
    for k in 0..total {
        let t = k as f64 * dt;
        let fade = min_jerk(t / NOISE_FADE_S) * min_jerk((t_end - t) / NOISE_FADE_S);
        for (j, w) in waves.iter().enumerate() {
            // Each sine relative to its value at t = 0, so the noise starts
            // at exactly zero; the fade keeps its slope zero there too.
            let n: f64 = w
                .iter()
                .map(|(om, ph)| ((om * t + ph).sin() - ph.sin()) * 0.5)
                .sum();
            rows[k * dims + j] += fade * amp * n;
        }
    }
    Ok(HandPlan {
        dims,
        rows,
        turn_row,
        retrace_end_row,
        clean,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.004;

    /// A deficient path: a minimum-jerk move from `a` to `b`, sampled
    /// finely (so that a point on it is near a sample).
    fn path(a: &[f64], b: &[f64]) -> Vec<f64> {
        let n = 5000;
        (0..=n)
            .flat_map(|k| {
                let f = min_jerk(k as f64 / n as f64);
                a.iter()
                    .zip(b)
                    .map(move |(x, y)| x + f * (y - x))
                    .collect::<Vec<_>>()
            })
            .collect()
    }

    fn params(target: &[f64]) -> OperatorParams {
        OperatorParams {
            seed: 7,
            ..OperatorParams::to_target(target.to_vec())
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_hand_and_another_seed_another_noise() {
        for dims in [1, 2, 7] {
            let a: Vec<f64> = (0..dims).map(|j| 0.1 * j as f64).collect();
            let b: Vec<f64> = (0..dims).map(|j| 0.5 - 0.05 * j as f64).collect();
            let t: Vec<f64> = b.iter().map(|x| x + 0.1).collect();
            let d = path(&a, &b);
            let p = params(&t);
            let h1 = plan(&d, dims, &p, DT, 100_000).unwrap();
            let h2 = plan(&d, dims, &p, DT, 100_000).unwrap();
            assert_eq!(h1, h2, "{dims} joints");
            let h3 = plan(&d, dims, &OperatorParams { seed: 8, ..p }, DT, 100_000).unwrap();
            assert_eq!(h1.clean, h3.clean);
            assert_ne!(h1.rows, h3.rows);
        }
    }

    #[test]
    fn retraces_the_path_to_the_turn_then_follows_the_corrected_one_to_the_target() {
        let dims = 7;
        let a = [0.0, -0.2, 0.1, -1.0, 0.0, 0.8, 0.2];
        let b = [0.4, -0.1, -0.2, -1.4, 0.3, 1.0, 0.6];
        let target = [0.45, -0.05, -0.25, -1.35, 0.3, 1.1, 0.65];
        let d = path(&a, &b);
        let h = plan(&d, dims, &params(&target), DT, 100_000).unwrap();
        // Starts exactly where the arm stands (the path's end), noise and all.
        assert_eq!(h.row(0), &d[d.len() - dims..]);
        // Every row of the retrace lies on the deficient path (within the
        // noise bound), and its arc position only goes back.
        let bound = 1e-3 * NOISE_PEAK;
        let nearest = |q: &[f64]| {
            (0..d.len() / dims)
                .map(|i| (i, dist(q, &d[i * dims..(i + 1) * dims])))
                .min_by(|x, y| x.1.total_cmp(&y.1))
                .unwrap()
        };
        let mut last_i = usize::MAX;
        for r in 0..=h.retrace_end_row {
            let (i, e) = nearest(&h.clean[r * dims..(r + 1) * dims]);
            assert!(e < 1e-3, "clean row {r} is {e} rad off the path");
            assert!(i <= last_i || i - last_i <= 1, "row {r}: went forward");
            last_i = i;
            let (_, e) = nearest(h.row(r));
            assert!(e <= bound * (dims as f64).sqrt() + 1e-3, "row {r}: {e}");
        }
        // It turns at 60 % of the arc length; the minimum-jerk path's arc
        // from a to b is a straight line, so at 60 % of the way.
        let turn = &h.clean[h.turn_row * dims..(h.turn_row + 1) * dims];
        for j in 0..dims {
            let want = a[j] + 0.6 * (b[j] - a[j]);
            assert!((turn[j] - want).abs() < 1e-9, "joint {j}");
        }
        assert!(h.turn_row - h.retrace_end_row == 100, "a 0.4 s pause");
        // Then on to the target, and it ends there: the noise has faded
        // out (the part is seated) and the hand holds still through the
        // settle, while halfway along the corrected path it is there.
        let last = h.len() - 1;
        let settle = (0.3 / DT).round() as usize;
        for j in 0..dims {
            assert!((h.clean[last * dims + j] - target[j]).abs() < 1e-12);
            for r in last - settle..=last {
                assert!((h.row(r)[j] - target[j]).abs() < 1e-12, "row {r} joint {j}");
            }
            assert!((h.row(last)[j] - target[j]).abs() <= bound + 1e-12);
        }
        let mid = (h.turn_row + last - settle) / 2;
        let off: f64 = (0..dims)
            .map(|j| (h.row(mid)[j] - h.clean[mid * dims + j]).abs())
            .sum();
        assert!(off > 0.0, "the hand is noisy along the way");
        // After the turn, the clean hand lies on the straight line turn → target.
        for r in h.turn_row..=last {
            let q = &h.clean[r * dims..(r + 1) * dims];
            let f = dist(q, turn) / dist(&target, turn);
            for j in 0..dims {
                let on = turn[j] + f * (target[j] - turn[j]);
                assert!((q[j] - on).abs() < 1e-9);
            }
        }
    }

    #[test]
    fn speed_and_noise_stay_within_their_bounds() {
        let dims = 3;
        let a = [0.0, 0.0, 0.0];
        let b = [0.6, -0.4, 0.3];
        let d = path(&a, &b);
        for (speed, seed) in [(0.1, 1), (0.2, 2), (0.3, 3)] {
            let p = OperatorParams {
                speed,
                seed,
                via: vec![vec![0.5, -0.1, 0.5]],
                ..OperatorParams::to_target(vec![0.7, -0.3, 0.2])
            };
            let h = plan(&d, dims, &p, DT, 100_000).unwrap();
            let noise_speed = noise_speed_bound(p.noise);
            let (mut peak, mut peak_clean) = (0.0f64, 0.0f64);
            let (mut max_noise, mut sq) = (0.0f64, 0.0);
            for r in 1..h.len() {
                let v = dist(h.row(r), h.row(r - 1)) / DT;
                let vc = dist(
                    &h.clean[r * dims..(r + 1) * dims],
                    &h.clean[(r - 1) * dims..r * dims],
                ) / DT;
                peak = peak.max(v);
                peak_clean = peak_clean.max(vc);
                for j in 0..dims {
                    let e = h.rows[r * dims + j] - h.clean[r * dims + j];
                    max_noise = max_noise.max(e.abs());
                    sq += e * e;
                }
            }
            // The clean hand peaks at the speed asked for (the minimum-jerk
            // peak, sampled), never above it.
            assert!(peak_clean <= speed * (1.0 + 1e-6), "{peak_clean} > {speed}");
            assert!(peak_clean > 0.97 * speed, "{peak_clean} << {speed}");
            // With noise: at most the noise's own speed bound more.
            assert!(
                peak <= speed + noise_speed * (dims as f64).sqrt(),
                "{peak} rad/s"
            );
            // The noise: bounded by its peak, about 1 mrad RMS after the fade-in.
            assert!(max_noise <= 1e-3 * NOISE_PEAK, "{max_noise}");
            let rms = (sq / (h.len() * dims) as f64).sqrt();
            assert!((3e-4..1.5e-3).contains(&rms), "noise RMS {rms}");
            assert!(max_noise > 5e-4, "there is noise: {max_noise}");
        }
    }

    #[test]
    fn bad_parameters_are_named() {
        let d = path(&[0.0], &[1.0]);
        let e = plan(&d, 1, &OperatorParams::to_target(vec![0.0, 1.0]), DT, 1000).unwrap_err();
        assert_eq!(
            e.to_string(),
            "operator target has 2 values, the arm has 1 joints"
        );
        let p = OperatorParams {
            speed: 0.0,
            ..OperatorParams::to_target(vec![0.5])
        };
        assert_eq!(
            plan(&d, 1, &p, DT, 1000).unwrap_err().to_string(),
            "operator speed = 0 is out of range (0, 2] rad/s"
        );
        let e = plan(&d, 1, &OperatorParams::to_target(vec![0.5]), DT, 100).unwrap_err();
        assert!(matches!(e, OperatorError::TooLong { max: 100, .. }), "{e}");
        assert!(plan(&[], 1, &OperatorParams::to_target(vec![0.5]), DT, 100).is_err());
    }
}
