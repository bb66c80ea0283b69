//! Live detection: at every joint state, classify the window that ends at
//! that state (past samples only), as the paper's real-time application did.

use shared_types::{JointState, SnapDetection};

use crate::model::{MAX_WINDOW, Model};
use crate::rnn::{MAX_CH, Vector};

/// A model run over a stream of joint states. Allocation-free per step.
#[derive(Debug, Clone)]
pub struct RnnDetector {
    model: Model,
    generation: u32,
    refractory: u32,
    ring: [Vector; MAX_WINDOW],
    head: usize,
    len: usize,
    last_seq: Option<u64>,
    quiet_for: u32,
    detections: u64,
    rejected: u64,
}

impl RnnDetector {
    /// A detector running `model` (of swap generation `generation`); after a
    /// detection, the next `refractory` samples never decide "snap".
    pub fn new(model: Model, generation: u32, refractory: u32) -> Self {
        Self {
            model,
            generation,
            refractory,
            ring: [[0.0; MAX_CH]; MAX_WINDOW],
            head: 0,
            len: 0,
            last_seq: None,
            quiet_for: 0,
            detections: 0,
            rejected: 0,
        }
    }

    /// The model.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Positive decisions so far.
    pub fn detections(&self) -> u64 {
        self.detections
    }

    /// States rejected as invalid so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Forgets the window (a new episode starts).
    pub fn reset(&mut self) {
        self.len = 0;
        self.last_seq = None;
        self.quiet_for = 0;
    }

    /// Adds one sample of raw torques and returns ŷ₁ of the window ending
    /// at it, or `None` while fewer than T contiguous samples are known.
    pub fn push(&mut self, tau: &Vector) -> Option<f64> {
        self.ring[self.head] = *tau;
        self.head = (self.head + 1) % MAX_WINDOW;
        self.len = (self.len + 1).min(MAX_WINDOW);
        let t = self.model.window();
        if self.len < t {
            return None;
        }
        let start = (self.head + MAX_WINDOW - t) % MAX_WINDOW;
        let ring = &self.ring;
        Some(
            self.model
                .probability((0..t).map(|k| ring[(start + k) % MAX_WINDOW])),
        )
    }

    /// Classifies the newest state. A gap in `seq` starts the window again
    /// (a window is always contiguous); an invalid state (NaN, wrong joint
    /// count) is rejected, counted, never decides, and starts it again too.
    pub fn step(&mut self, s: &JointState) -> SnapDetection {
        let mut d = SnapDetection::undecided(
            s.seq,
            self.generation,
            self.detections,
            "rnn",
            self.model.threshold,
        );
        if !s.is_valid() || s.n_joints as usize != self.model.channels() {
            self.rejected += 1;
            self.len = 0;
            self.last_seq = None;
            return d;
        }
        if self.last_seq.is_some_and(|q| s.seq != q + 1) {
            // A new window, but the refractory time after a detection runs on.
            self.len = 0;
        }
        self.last_seq = Some(s.seq);
        if let Some(p) = self.push(&s.tau) {
            d.probability = p;
            if self.quiet_for > 0 {
                self.quiet_for -= 1;
            } else if p > self.model.threshold {
                d.decision = 1;
                self.detections += 1;
                self.quiet_for = self.refractory;
            }
        }
        d.detections = self.detections;
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{InputMode, Normalizer, Provenance};
    use crate::rnn::Weights;

    /// A hand-made model: "snap" when joint 0 rose by more than 1 Nm across
    /// the window.
    fn step_model() -> Model {
        let mut w = Weights::zeros(7);
        w.u[0][0] = 1.0;
        w.v[0][0] = 40.0;
        w.c = [-20.0, 0.0];
        Model {
            n_pre: 2,
            n_post: 1,
            threshold: 0.5,
            rate_hz: 250,
            input: Normalizer {
                mode: InputMode::WindowRelative,
                offset: [0.0; MAX_CH],
                scale: [1.0; MAX_CH],
            },
            weights: w,
            provenance: Provenance::default(),
        }
    }

    fn state(seq: u64, tau0: f64) -> JointState {
        let mut s = JointState::zeroed(7);
        s.seq = seq;
        s.tau[0] = 5.0 + tau0;
        s
    }

    #[test]
    fn decides_on_the_window_ending_at_each_state() {
        let mut d = RnnDetector::new(step_model(), 3, 10);
        let taus = [0.0, 0.0, 0.0, 0.0, 2.0, 2.0, 2.0, 2.0, 2.0];
        let out: Vec<SnapDetection> = taus
            .iter()
            .enumerate()
            .map(|(k, &t)| d.step(&state(k as u64, t)))
            .collect();
        // T = 4: the first three states give no window.
        assert!(out[..3].iter().all(|o| o.probability == 0.0));
        assert_eq!(out[3].decision, 0);
        let first = out.iter().position(|o| o.decision == 1).unwrap();
        assert_eq!(first, 4, "the window [1..=4] holds the rise");
        assert_eq!(
            out.iter().filter(|o| o.decision == 1).count(),
            1,
            "refractory"
        );
        assert!(out.iter().all(|o| o.model_generation == 3));
        assert_eq!(out[4].detector.as_str(), "rnn");
        assert_eq!(d.detections(), 1);
    }

    #[test]
    fn a_gap_or_a_nan_starts_the_window_again() {
        let mut d = RnnDetector::new(step_model(), 0, 0);
        for k in 0..4 {
            d.step(&state(k, 0.0));
        }
        // The rise arrives after a gap: no window spans the gap.
        for k in 10..13 {
            assert_eq!(d.step(&state(k, 2.0)).probability, 0.0, "seq {k}");
        }
        let mut bad = state(13, 2.0);
        bad.tau[2] = f64::NAN;
        assert_eq!(d.step(&bad).decision, 0);
        assert_eq!(d.rejected(), 1);
        let six = JointState::zeroed(6);
        d.step(&six);
        assert_eq!(d.rejected(), 2, "a 6-joint state for a 7-channel model");
        assert_eq!(d.detections(), 0);
    }
}
