//! The classic torque-rate threshold detector.

use shared_types::{JointState, Joints, SnapDetection};

/// Detects a snap when |τ_k − τ_{k−1}| / dt exceeds `threshold` on any joint.
#[derive(Debug, Clone)]
pub struct TorqueRateDetector {
    threshold: f64,
    dt: f64,
    refractory: u32,
    prev: Option<(u64, Joints)>,
    quiet_for: u32,
    detections: u64,
    rejected: u64,
}

impl TorqueRateDetector {
    /// A detector with a threshold in Nm/s, the sample time, and the number
    /// of samples after a detection during which no other fires.
    pub fn new(threshold: f64, dt: f64, refractory: u32) -> Self {
        Self {
            threshold,
            dt,
            refractory,
            prev: None,
            quiet_for: 0,
            detections: 0,
            rejected: 0,
        }
    }

    /// Positive decisions so far.
    pub fn detections(&self) -> u64 {
        self.detections
    }

    /// Samples rejected as invalid (non-finite) so far.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    /// Classifies the newest state. A gap in `seq` restarts the rate
    /// estimate instead of differencing across it; an invalid state is
    /// rejected (counted) and never decides.
    pub fn step(&mut self, s: &JointState) -> SnapDetection {
        let mut d = SnapDetection::undecided(s.seq, 0, self.detections, "torque-rate", 0.5);
        if !s.is_valid() {
            self.rejected += 1;
            self.prev = None;
            return d;
        }
        let n = s.n_joints as usize;
        if let Some((seq, prev)) = self.prev
            && s.seq == seq + 1
        {
            let rate = (0..n)
                .map(|j| ((s.tau[j] - prev[j]) / self.dt).abs())
                .fold(0.0, f64::max);
            // A smooth score: 0.5 at the threshold.
            d.probability = rate / (rate + self.threshold);
            if self.quiet_for > 0 {
                self.quiet_for -= 1;
            } else if rate > self.threshold {
                d.decision = 1;
                self.detections += 1;
                self.quiet_for = self.refractory;
            }
        }
        self.prev = Some((s.seq, s.tau));
        d.detections = self.detections;
        d
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64, tau0: f64) -> JointState {
        let mut s = JointState::zeroed(7);
        s.seq = seq;
        s.tau[0] = tau0;
        s
    }

    #[test]
    fn fires_on_a_fast_torque_change_once_per_refractory_window() {
        let mut d = TorqueRateDetector::new(50.0, 0.004, 10);
        assert_eq!(d.step(&state(1, 0.0)).decision, 0);
        assert_eq!(d.step(&state(2, 0.1)).decision, 0, "25 Nm/s is below 50");
        let hit = d.step(&state(3, 0.5)); // 100 Nm/s
        assert_eq!(hit.decision, 1);
        assert!((hit.probability - 100.0 / 150.0).abs() < 1e-12);
        assert_eq!(d.step(&state(4, 1.0)).decision, 0, "refractory");
        assert_eq!(d.detections(), 1);
    }

    #[test]
    fn gaps_and_nans_never_fire() {
        let mut d = TorqueRateDetector::new(50.0, 0.004, 0);
        d.step(&state(1, 0.0));
        assert_eq!(d.step(&state(5, 10.0)).decision, 0, "no rate across a gap");
        let mut bad = state(6, 0.0);
        bad.tau[3] = f64::NAN;
        assert_eq!(d.step(&bad).decision, 0);
        assert_eq!(d.rejected(), 1);
    }
}
