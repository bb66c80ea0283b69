//! The reference generator: hold a latched position, or a sinusoidal jog
//! about it.

use shared_types::{JointState, Joints, MAX_JOINTS, MotionReference, MotionStatus, RobotMode};

use motion::coupled::CouplingParams;
use runtime::config::{CellConfig, DmpMode, RobotSection};

use crate::sequencer::{Sequencer, Step};

/// What the generator produces.
#[derive(Debug, Clone)]
pub enum Mode {
    /// Hold the position latched when the arm began to follow.
    Hold,
    /// Move each joint by `amplitude · sin(2π t / period)` about the latch.
    Sine {
        /// Amplitude per joint.
        amplitude: Joints,
        /// Period (s).
        period: f64,
    },
    /// Run the task sequence, starting when the arm first follows.
    Tasks(Box<Sequencer>),
}

impl Mode {
    /// The mode `[dmp]` asks for: the `sine` jog, the task sequence of
    /// `steps` for mode `tasks` (see [`sequencer`]), or hold (also for mode
    /// `tasks` without steps). The live process, the simulator and the
    /// bench all start from this.
    pub fn from_config(cfg: &CellConfig, steps: Vec<Step>) -> Self {
        match cfg.dmp.mode {
            DmpMode::Sine => Mode::Sine {
                amplitude: RobotSection::per_joint(&cfg.dmp.sine_amplitude, cfg.robot.joints),
                period: cfg.dmp.sine_period_s,
            },
            DmpMode::Tasks if !steps.is_empty() => Mode::Tasks(Box::new(sequencer(cfg, steps))),
            DmpMode::Tasks | DmpMode::Hold => Mode::Hold,
        }
    }
}

/// The sequence of `steps` (at least one) with the config's coupling
/// ([`CouplingParams::from_config`]) at the config's rate, repeated when
/// `dmp.repeat`.
pub fn sequencer(cfg: &CellConfig, steps: Vec<Step>) -> Sequencer {
    Sequencer::new(steps, CouplingParams::from_config(&cfg.dmp), cfg.dt())
        .with_repeat(cfg.dmp.repeat)
}

/// The generator state.
#[derive(Debug, Clone)]
pub struct Generator {
    mode: Mode,
    latched: Option<Joints>,
    start_time: f64,
    faults: u32,
}

impl Generator {
    /// A generator in `mode`.
    pub fn new(mode: Mode) -> Self {
        Self {
            mode,
            latched: None,
            start_time: 0.0,
            faults: 0,
        }
    }

    /// The coupling error of the active primitive (zeros when none runs).
    pub fn coupling_error(&self) -> Joints {
        match &self.mode {
            Mode::Tasks(s) => s.coupling_error(),
            _ => [0.0; MAX_JOINTS],
        }
    }

    /// Queues `primitive`: after the running sequence, or as a new sequence
    /// (with `coupling`) when the generator was holding or jogging.
    pub fn run_primitive(
        &mut self,
        primitive: crate::sequencer::Primitive,
        coupling: motion::coupled::CouplingParams,
        dt: f64,
    ) {
        match &mut self.mode {
            Mode::Tasks(s) => s.enqueue(primitive),
            _ => {
                self.mode = Mode::Tasks(Box::new(Sequencer::new(
                    vec![primitive.into()],
                    coupling,
                    dt,
                )))
            }
        }
    }

    /// The active primitive (index, name) and how many there are.
    pub fn progress(&self) -> Option<(usize, &str, usize)> {
        match &self.mode {
            Mode::Tasks(s) => s.active().map(|(i, n)| (i, n, s.len())),
            _ => None,
        }
    }

    /// The task sequence's active step ([`Sequencer::task_step`]); `None`
    /// in the other modes and before the first state.
    pub fn task_step(&self) -> Option<shared_types::TaskStep> {
        match &self.mode {
            Mode::Tasks(s) => s.task_step(),
            _ => None,
        }
    }

    /// Whether a task sequence ran to its end.
    pub fn is_done(&self) -> bool {
        matches!(&self.mode, Mode::Tasks(s) if s.is_done())
    }

    /// A snap decision of the classifier, for a running press
    /// ([`Sequencer::observe_detection`]).
    pub fn observe_detection(&mut self, d: &shared_types::SnapDetection) {
        if let Mode::Tasks(s) = &mut self.mode {
            s.observe_detection(d);
        }
    }

    /// How the last press ended, once ([`Sequencer::take_press_result`]).
    pub fn take_press_result(&mut self) -> Option<shared_types::PressResult> {
        match &mut self.mode {
            Mode::Tasks(s) => s.take_press_result(),
            _ => None,
        }
    }

    /// Faults (rejected states) so far.
    pub fn faults(&self) -> u32 {
        self.faults
    }

    /// The reference answering `state`. The latch is (re)taken whenever the
    /// arm is not following commands, so the reference always starts where
    /// the arm is: a resume after a safe stop never jumps.
    pub fn step(&mut self, state: &JointState) -> MotionReference {
        let n = state.n_joints as usize;
        let mut r = MotionReference::new(state.seq, state.n_joints);
        r.faults = self.faults;
        if !state.is_valid() {
            self.faults += 1;
            r.faults = self.faults;
            r.status = MotionStatus::Fault.code();
            if let Some(l) = self.latched {
                r.y = l;
            }
            return r;
        }
        let following = matches!(
            state.robot_mode(),
            Some(RobotMode::Running | RobotMode::Holding)
        );
        if state.robot_mode() == Some(RobotMode::LeadThrough) {
            // The arm is the operator's hand's: hold where it is (so the
            // controller asks nothing of it), and afterwards hold where the
            // hand left it; a finished sequence does not pull it back to
            // its goal, and the next queued primitive starts there.
            if let Mode::Tasks(seq) = &mut self.mode {
                seq.moved_by_hand();
            }
            self.latched = Some(state.q);
            self.start_time = state.sim_time;
            r.y[..n].copy_from_slice(&state.q[..n]);
            return r;
        }
        if let Mode::Tasks(seq) = &mut self.mode {
            // Once started, the sequence keeps stepping whatever the arm
            // does: a held or stopped arm slows the primitive down through
            // the temporal coupling, and it continues when the arm follows.
            // A finished one the hand moved the arm away from holds where
            // the hand left it.
            let left_by_hand = seq.is_done() && seq.was_moved_by_hand();
            if (following || seq.active().is_some()) && !left_by_hand {
                seq.step(state, &mut r);
                self.latched = Some(r.y);
                return r;
            }
        }
        if !following || self.latched.is_none() {
            self.latched = Some(state.q);
            self.start_time = state.sim_time;
        }
        let base = self.latched.unwrap_or(state.q);
        r.y[..n].copy_from_slice(&base[..n]);
        if let Mode::Sine { amplitude, period } = &self.mode {
            let w = 2.0 * core::f64::consts::PI / period;
            // The state's time is the start of the cycle the command acts on.
            let t = state.sim_time - self.start_time;
            let (s, c) = (w * t).sin_cos();
            for j in 0..n {
                r.y[j] += amplitude[j] * s;
                r.yd[j] = amplitude[j] * w * c;
                r.ydd[j] = -amplitude[j] * w * w * s;
            }
            r.status = MotionStatus::Executing.code();
        }
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64, q0: f64, mode: RobotMode) -> JointState {
        let mut s = JointState::zeroed(2);
        s.seq = seq;
        s.q[0] = q0;
        s.mode = mode.code();
        s.sim_time = (seq - 1) as f64 * 0.004;
        s
    }

    #[test]
    fn holds_the_latched_position_and_relatches_after_a_stop() {
        let mut g = Generator::new(Mode::Hold);
        let r = g.step(&state(1, 0.5, RobotMode::Idle));
        assert_eq!(r.y[0], 0.5);
        assert_eq!(r.state_seq, 1);
        let r = g.step(&state(2, 0.7, RobotMode::Running));
        assert_eq!(r.y[0], 0.5, "latched while following");
        let r = g.step(&state(3, 0.9, RobotMode::Stopped));
        assert_eq!(r.y[0], 0.9, "relatched where the arm stopped");
    }

    #[test]
    fn in_lead_through_the_reference_follows_the_arm_and_holds_where_the_hand_left_it() {
        let mut g = Generator::new(Mode::Hold);
        g.step(&state(1, 0.5, RobotMode::Running));
        for (k, q) in [0.52, 0.56, 0.6].into_iter().enumerate() {
            let r = g.step(&state(2 + k as u64, q, RobotMode::LeadThrough));
            assert_eq!(r.y[0], q, "the reference is where the hand has the arm");
            assert_eq!(r.motion_status(), Some(MotionStatus::Holding));
        }
        let r = g.step(&state(9, 0.61, RobotMode::Running));
        assert_eq!(r.y[0], 0.6, "held where the hand left it");
    }

    #[test]
    fn sine_starts_at_the_latch_with_analytic_derivatives() {
        let mut amp = [0.0; MAX_JOINTS];
        amp[1] = 0.1;
        let mut g = Generator::new(Mode::Sine {
            amplitude: amp,
            period: 2.0,
        });
        let r = g.step(&state(1, 0.0, RobotMode::Idle));
        assert_eq!(r.y[1], 0.0);
        assert!((r.yd[1] - 0.1 * core::f64::consts::PI).abs() < 1e-12);
        let r = g.step(&state(126, 0.0, RobotMode::Running)); // t = 0.5 s: quarter period
        assert!((r.y[1] - 0.1).abs() < 1e-12);
        assert!(r.yd[1].abs() < 1e-12);
    }

    #[test]
    fn non_finite_state_is_a_counted_fault_and_holds() {
        let mut g = Generator::new(Mode::Hold);
        g.step(&state(1, 0.5, RobotMode::Idle));
        let mut bad = state(2, 0.5, RobotMode::Running);
        bad.qd[1] = f64::NAN;
        let r = g.step(&bad);
        assert_eq!(r.motion_status(), Some(MotionStatus::Fault));
        assert_eq!(r.y[0], 0.5);
        assert!(r.y.iter().all(|v| v.is_finite()));
        assert_eq!(g.faults(), 1);
    }
}
