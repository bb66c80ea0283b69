//! What the classifier does with each state: decide with its detector when
//! the robot's torques are measured, and nothing when they are not.
//!
//! The backend says whether it measures torques (`robot.backend`,
//! [`runtime::config::Backend::measures_torque`]): over ABB EGM the base
//! schema has none and robot-io publishes zeros, on which a detector would
//! decide "no snap" forever. Without torque input the classifier still
//! takes every state (robot-io's publisher is read, the states count as
//! processed) but publishes no decision, and its status says
//! "no torque input" (notes §38).

use runtime::config::Backend;
use shared_types::{JointState, SnapDetection};

use crate::detector::Detector;

pub use shared_types::NO_TORQUE_INPUT;

/// The classifier's work on its input, without IPC (tested on its own).
#[derive(Debug, Clone)]
pub struct Classifier {
    detector: Detector,
    /// The backend whose torques are not measured (`None`: they are).
    no_torque: Option<Backend>,
    describe: String,
    states: u64,
}

impl Classifier {
    /// Runs `detector` on the states of `backend`; `describe` is the
    /// detector's line for the status (its kind, model, generation).
    pub fn new(detector: Detector, backend: Backend, describe: String) -> Self {
        Self {
            detector,
            no_torque: (!backend.measures_torque()).then_some(backend),
            describe,
            states: 0,
        }
    }

    /// Whether the classifier decides (its input has torques).
    pub fn decides(&self) -> bool {
        self.no_torque.is_none()
    }

    /// The state's decision, or `None` without torque input (the state is
    /// still counted).
    pub fn on_state(&mut self, s: &JointState) -> Option<SnapDetection> {
        self.states += 1;
        self.decides().then(|| self.detector.step(s))
    }

    /// States taken so far.
    pub fn states(&self) -> u64 {
        self.states
    }

    /// The line for the log, once at the start.
    pub fn start_line(&self) -> String {
        match self.no_torque {
            None => self.describe.clone(),
            Some(b) => format!(
                "{NO_TORQUE_INPUT}: robot.backend = \"{}\" measures no joint torques (JointState.tau is zero), so no snap-fit decision is made or published; {}",
                b.as_str(),
                self.describe
            ),
        }
    }

    /// The heartbeat's detail (at most 160 bytes are shown).
    pub fn detail(&self) -> String {
        match self.no_torque {
            None => format!(
                "{} detections={} rejected={}",
                self.describe,
                self.detector.detections(),
                self.detector.rejected()
            ),
            Some(b) => format!(
                "{NO_TORQUE_INPUT} (backend {}): no decisions; states={} {}",
                b.as_str(),
                self.states,
                self.describe
            ),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::torque_rate::TorqueRateDetector;

    fn detector() -> Detector {
        Detector::TorqueRate(TorqueRateDetector::new(50.0, 0.004, 10))
    }

    /// 40 states, a torque step of 0.5 Nm on joint 0 at state 20 (125 Nm/s).
    fn states() -> Vec<JointState> {
        (1..=40)
            .map(|seq| {
                let mut s = JointState::zeroed(7);
                s.seq = seq;
                s.tau[0] = if seq >= 20 { 0.5 } else { 0.0 };
                s
            })
            .collect()
    }

    #[test]
    fn with_torques_it_decides_as_its_detector_does() {
        let mut c = Classifier::new(detector(), Backend::Sim, "detector=torque-rate".into());
        let mut alone = detector();
        assert!(c.decides());
        let mut snaps = 0;
        for s in states() {
            let d = c.on_state(&s).expect("a decision for every state");
            assert_eq!(d, alone.step(&s), "state {}", s.seq);
            snaps += u64::from(d.decision);
        }
        assert_eq!(snaps, 1, "one snap: the step at state 20");
        assert_eq!(c.states(), 40);
        assert_eq!(c.detail(), "detector=torque-rate detections=1 rejected=0");
        assert_eq!(c.start_line(), "detector=torque-rate");
    }

    #[test]
    fn without_torques_it_decides_nothing_and_says_so() {
        let mut c = Classifier::new(detector(), Backend::Egm, "detector=torque-rate".into());
        assert!(!c.decides());
        for s in states() {
            assert_eq!(c.on_state(&s), None, "state {}", s.seq);
        }
        assert_eq!(c.states(), 40, "every state is taken and counted");
        let detail = c.detail();
        assert_eq!(
            detail,
            "no torque input (backend egm): no decisions; states=40 detector=torque-rate"
        );
        assert!(detail.starts_with(NO_TORQUE_INPUT));
        let line = c.start_line();
        assert!(
            line.starts_with("no torque input: robot.backend = \"egm\" measures no joint torques"),
            "{line}"
        );
        // The longest detail (an rnn model's name) still fits the heartbeat.
        let rnn = "detector=rnn T=8 n_post=3 generation=4294967295 model=snapfit-2026-12-22.toml";
        let mut c = Classifier::new(detector(), Backend::Egm, rnn.into());
        for s in states() {
            c.on_state(&s);
        }
        assert!(c.detail().len() <= 160, "{} bytes", c.detail().len());
    }
}
