//! The console's traces: the joint torques and the detector's ŷ₁ over the
//! last seconds, decimated for drawing. Pure (no IPC, no terminal): the
//! console feeds it what it drained and asks for the points to draw.
//!
//! The 250 Hz stream is kept in buckets of [`BUCKET`] states, each with
//! every joint's minimum, maximum and sum: a chart draws a bucket as a
//! stroke from its minimum to its maximum, so a snap's few-sample
//! transient is never lost to the decimation, and a 5 s window is about
//! 300 strokes, the resolution of a 160-column terminal's braille.

use std::collections::VecDeque;

use shared_types::{JointState, MAX_JOINTS, SnapDetection};

/// States per bucket (at 250 Hz, 16 ms).
pub const BUCKET: u64 = 4;

/// The window the charts show by default (s).
pub const DEFAULT_WINDOW_S: f64 = 5.0;

/// The sample period assumed until two states tell it (s).
const DEFAULT_DT: f64 = 0.004;

#[derive(Debug, Clone, Copy)]
struct TorqueBucket {
    id: u64,
    n: u32,
    min: [f64; MAX_JOINTS],
    max: [f64; MAX_JOINTS],
    sum: [f64; MAX_JOINTS],
}

#[derive(Debug, Clone, Copy)]
struct ProbBucket {
    id: u64,
    max: f64,
    /// The newest positive decision in the bucket (its state), if any.
    positive: Option<u64>,
}

/// The traces of the last [`Traces::window_s`] seconds.
#[derive(Debug, Clone)]
pub struct Traces {
    window_s: f64,
    dt: f64,
    joints: usize,
    newest: Option<(u64, f64)>,
    torques: VecDeque<TorqueBucket>,
    probs: VecDeque<ProbBucket>,
    threshold: f64,
    /// Decisions of older generations than the newest seen are not drawn
    /// (two classifiers decide during a hot swap).
    generation: u32,
}

impl Default for Traces {
    fn default() -> Self {
        Self::new(DEFAULT_WINDOW_S)
    }
}

/// One chart's points: one series per joint (or one for ŷ₁), x in seconds
/// before the newest state (≤ 0), and the y range that holds them.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The points of each series, oldest first.
    pub points: Vec<Vec<(f64, f64)>>,
    /// The lowest and highest y drawn (a margin added, never empty).
    pub y_bounds: [f64; 2],
}

impl Traces {
    /// Empty traces over a window of `window_s` seconds.
    pub fn new(window_s: f64) -> Self {
        let buckets = (window_s / DEFAULT_DT / BUCKET as f64).ceil() as usize + 2;
        Self {
            window_s,
            dt: DEFAULT_DT,
            joints: 0,
            newest: None,
            torques: VecDeque::with_capacity(buckets),
            probs: VecDeque::with_capacity(buckets),
            threshold: 0.0,
            generation: 0,
        }
    }

    /// The window (s).
    pub fn window_s(&self) -> f64 {
        self.window_s
    }

    /// The sample period the states showed (s).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Joints in the newest state.
    pub fn joints(&self) -> usize {
        self.joints
    }

    /// The `seq` of the newest state.
    pub fn newest_seq(&self) -> Option<u64> {
        self.newest.map(|(s, _)| s)
    }

    /// The newest decision threshold a detection gave (0: none given).
    pub fn threshold(&self) -> f64 {
        self.threshold
    }

    /// States the window spans.
    fn window_states(&self) -> u64 {
        (self.window_s / self.dt).round().max(1.0) as u64
    }

    /// Takes a joint state (in `seq` order; an older one than the newest
    /// is dropped, and a number far below it — a new cell — starts over).
    pub fn push_state(&mut self, s: &JointState) {
        if let Some((seq, time)) = self.newest {
            if s.seq + self.window_states() < seq {
                self.clear();
            } else if s.seq <= seq {
                return;
            } else {
                let dt = (s.sim_time - time) / (s.seq - seq) as f64;
                if dt.is_finite() && dt > 0.0 {
                    self.dt = dt;
                }
            }
        }
        self.newest = Some((s.seq, s.sim_time));
        self.joints = (s.n_joints as usize).min(MAX_JOINTS);
        let id = s.seq / BUCKET;
        match self.torques.back_mut() {
            Some(b) if b.id == id => {
                for j in 0..self.joints {
                    let t = s.tau[j];
                    b.min[j] = b.min[j].min(t);
                    b.max[j] = b.max[j].max(t);
                    b.sum[j] += t;
                }
                b.n += 1;
            }
            _ => self.torques.push_back(TorqueBucket {
                id,
                n: 1,
                min: s.tau,
                max: s.tau,
                sum: s.tau,
            }),
        }
        self.trim();
    }

    /// Takes a decision of the classifier (any order: a bucket already
    /// kept is updated; one older than the window is dropped).
    pub fn push_detection(&mut self, d: &SnapDetection) {
        if d.model_generation < self.generation {
            return;
        }
        if d.model_generation > self.generation {
            self.generation = d.model_generation;
        }
        self.threshold = d.threshold;
        let id = d.state_seq / BUCKET;
        let positive = (d.decision == 1).then_some(d.state_seq);
        let p = if d.probability.is_finite() {
            d.probability
        } else {
            0.0
        };
        if let Some(b) = self.probs.iter_mut().rev().find(|b| b.id == id) {
            b.max = b.max.max(p);
            b.positive = positive.or(b.positive);
        } else if self.probs.back().is_none_or(|b| b.id < id) {
            self.probs.push_back(ProbBucket {
                id,
                max: p,
                positive,
            });
        } else {
            // Older than the newest bucket and not kept: between kept ones
            // (a swap's second classifier), inserted in order.
            let at = self.probs.partition_point(|b| b.id < id);
            if at > 0 {
                self.probs.insert(
                    at,
                    ProbBucket {
                        id,
                        max: p,
                        positive,
                    },
                );
            }
        }
        self.trim();
    }

    fn clear(&mut self) {
        self.torques.clear();
        self.probs.clear();
        self.newest = None;
        self.generation = 0;
    }

    /// Drops the buckets that left the window.
    fn trim(&mut self) {
        let Some(newest) = self.newest_seq() else {
            return;
        };
        let first = newest.saturating_sub(self.window_states()) / BUCKET;
        while self.torques.front().is_some_and(|b| b.id < first) {
            self.torques.pop_front();
        }
        while self.probs.front().is_some_and(|b| b.id < first) {
            self.probs.pop_front();
        }
    }

    /// Seconds before the newest state of bucket `id`'s first state.
    fn x(&self, id: u64) -> f64 {
        let newest = self.newest_seq().unwrap_or(0);
        -((newest as f64 - (id * BUCKET) as f64) * self.dt).max(0.0)
    }

    /// Each joint's mean over the window.
    pub fn means(&self) -> [f64; MAX_JOINTS] {
        let mut sum = [0.0; MAX_JOINTS];
        let mut n = 0u64;
        for b in &self.torques {
            for j in 0..self.joints {
                sum[j] += b.sum[j];
            }
            n += u64::from(b.n);
        }
        if n > 0 {
            for s in &mut sum[..self.joints] {
                *s /= n as f64;
            }
        }
        sum
    }

    /// Each joint's newest bucket's last mean (what the legend shows).
    pub fn latest(&self) -> Option<[f64; MAX_JOINTS]> {
        self.torques.back().map(|b| {
            let mut m = [0.0; MAX_JOINTS];
            for j in 0..self.joints {
                m[j] = b.sum[j] / f64::from(b.n.max(1));
            }
            m
        })
    }

    /// The torque series: per joint, each bucket as its minimum then its
    /// maximum (a vertical stroke). `centred` subtracts each joint's mean
    /// over the window, so that joints whose gravity loads differ by tens
    /// of Nm share one axis and a 1 Nm snap still shows.
    pub fn torque_series(&self, centred: bool) -> Series {
        let off = if centred {
            self.means()
        } else {
            [0.0; MAX_JOINTS]
        };
        let mut lo = f64::INFINITY;
        let mut hi = f64::NEG_INFINITY;
        let points = (0..self.joints)
            .map(|j| {
                let mut p = Vec::with_capacity(2 * self.torques.len());
                for b in &self.torques {
                    let x = self.x(b.id);
                    let (a, z) = (b.min[j] - off[j], b.max[j] - off[j]);
                    lo = lo.min(a);
                    hi = hi.max(z);
                    p.push((x, a));
                    p.push((x, z));
                }
                p
            })
            .collect();
        Series {
            points,
            y_bounds: padded(lo, hi, 0.5),
        }
    }

    /// The ŷ₁ series (each bucket's highest probability) and the
    /// positive decisions as points at their probability; y is 0..1.
    pub fn probability_series(&self) -> (Series, Vec<(f64, f64)>) {
        let line = self
            .probs
            .iter()
            .map(|b| (self.x(b.id), b.max))
            .collect::<Vec<_>>();
        let positives = self
            .probs
            .iter()
            .filter(|b| b.positive.is_some())
            .map(|b| (self.x(b.id), b.max))
            .collect();
        (
            Series {
                points: vec![line],
                y_bounds: [0.0, 1.0],
            },
            positives,
        )
    }

    /// Buckets kept (for tests and the decimation's bound).
    pub fn buckets(&self) -> (usize, usize) {
        (self.torques.len(), self.probs.len())
    }
}

/// `[lo, hi]` widened by 10 % (and to at least `min_span`), or
/// `[-min_span/2, min_span/2]` when there is nothing.
fn padded(lo: f64, hi: f64, min_span: f64) -> [f64; 2] {
    if !(lo.is_finite() && hi.is_finite()) {
        return [-min_span / 2.0, min_span / 2.0];
    }
    let mid = (lo + hi) / 2.0;
    let half = ((hi - lo) * 1.1).max(min_span) / 2.0;
    [mid - half, mid + half]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64, tau: f64) -> JointState {
        let mut s = JointState::zeroed(7);
        s.seq = seq;
        s.sim_time = (seq - 1) as f64 * 0.004;
        for j in 0..7 {
            s.tau[j] = tau + 10.0 * j as f64;
        }
        s
    }

    fn detection(seq: u64, p: f64, decision: u32, generation: u32) -> SnapDetection {
        SnapDetection {
            state_seq: seq,
            probability: p,
            threshold: 0.5,
            decision,
            model_generation: generation,
            ..SnapDetection::default()
        }
    }

    #[test]
    fn the_window_is_decimated_to_buckets_and_a_one_sample_spike_survives() {
        let mut t = Traces::new(5.0);
        // 20 s of states, a one-sample spike of 2 Nm 1 s before the end.
        for seq in 1..=5000 {
            t.push_state(&state(seq, if seq == 4750 { 2.0 } else { 0.0 }));
        }
        assert!((t.dt() - 0.004).abs() < 1e-12);
        assert_eq!(t.newest_seq(), Some(5000));
        // 5 s = 1250 states = 313 buckets (one partly), not 5000 states.
        let (torques, _) = t.buckets();
        assert!((313..=314).contains(&torques), "{torques} buckets");
        let s = t.torque_series(false);
        assert_eq!(s.points.len(), 7);
        assert_eq!(s.points[0].len(), 2 * torques);
        // Oldest first, within the window, the newest at 0.
        let xs: Vec<f64> = s.points[0].iter().map(|p| p.0).collect();
        assert!(xs.windows(2).all(|w| w[0] <= w[1]));
        assert!(xs[0] >= -5.0 - 0.02 && xs[xs.len() - 1] <= 0.0, "{xs:?}");
        let peak = s.points[0]
            .iter()
            .copied()
            .fold((0.0, f64::MIN), |a, p| if p.1 > a.1 { p } else { a });
        assert_eq!(peak.1, 2.0, "the spike is a bucket's maximum");
        assert!((peak.0 - (-1.0)).abs() < 0.02, "at -1 s: {peak:?}");
        // Joint 6 sits at 60 Nm: absolute, the axis holds 0..62.
        assert!(
            s.y_bounds[0] < 0.0 && s.y_bounds[1] > 62.0,
            "{:?}",
            s.y_bounds
        );
        // Centred, every joint hovers about 0 and the spike stands out.
        let c = t.torque_series(true);
        assert!(
            c.y_bounds[1] < 3.0 && c.y_bounds[0] > -1.0,
            "{:?}",
            c.y_bounds
        );
        assert_eq!(t.latest().unwrap()[6], 60.0);
    }

    #[test]
    fn probabilities_keep_each_bucket_s_peak_the_newest_generation_and_the_threshold() {
        let mut t = Traces::new(5.0);
        for seq in 1..=1000 {
            t.push_state(&state(seq, 0.0));
            let p = if seq == 801 { 0.9 } else { 0.1 };
            t.push_detection(&detection(seq, p, u32::from(seq == 801), 1));
        }
        // A late decision of an older generation is not drawn.
        t.push_detection(&detection(998, 0.99, 1, 0));
        let (s, positives) = t.probability_series();
        assert_eq!(s.y_bounds, [0.0, 1.0]);
        assert!(s.points[0].iter().all(|p| p.1 == 0.1 || p.1 == 0.9));
        assert_eq!(positives.len(), 1);
        assert!((positives[0].0 - (800.0 - 1000.0) * 0.004).abs() < 1e-9);
        assert_eq!(t.threshold(), 0.5);
        // Out of order within the window: merged into its bucket.
        t.push_detection(&detection(900, 0.7, 0, 1));
        let (s, _) = t.probability_series();
        assert!(s.points[0].iter().any(|p| p.1 == 0.7));
        // States older than the window leave it; a new cell (seq from 1
        // again) starts the traces over.
        for seq in 1001..=3000 {
            t.push_state(&state(seq, 0.0));
        }
        t.push_detection(&detection(2999, 0.2, 0, 1));
        assert_eq!(t.buckets().1, 1, "only the new decision is in the window");
        t.push_state(&state(1, 0.0));
        assert_eq!(t.newest_seq(), Some(1));
        assert_eq!(t.buckets(), (1, 0));
    }

    #[test]
    fn nothing_to_draw_still_has_an_axis() {
        let t = Traces::default();
        let s = t.torque_series(true);
        assert!(s.points.is_empty());
        assert_eq!(s.y_bounds, [-0.25, 0.25]);
        assert_eq!(t.probability_series().1, []);
    }
}
