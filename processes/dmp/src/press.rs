//! The Cartesian steps of a task sequence (Paper III's assembly task):
//! a press that moves the tool along a direction at a set speed until an
//! event ends it, and a retract that takes the arm back to where the press
//! began.
//!
//! Both compute their reference in joint space from the reference itself
//! (never from the noisy measurement), through the arm's damped
//! least-squares Jacobian ([`snapfit::kinematics::Arm`], the geometry the
//! simulated arm's contact physics uses). Pure and allocation-free: they
//! run in dmp's 250 Hz cycle.

use nalgebra::Vector3;
use shared_types::{JointState, Joints, MAX_JOINTS, PressResult};
use snapfit::kinematics::Arm;

/// Samples over which a press reaches its speed (smoothly, from rest).
pub const RAMP_SAMPLES: u32 = 25;
/// The shortest retract (s): a tiny distance still moves smoothly.
pub const MIN_RETRACT_S: f64 = 0.2;

/// What follows an event of a press step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// The following step (after the last: the first again when the
    /// sequence repeats, else the sequence ends).
    Next,
    /// The sequence ends: hold where the arm is.
    Stop,
    /// Go to the step with this index.
    Goto(usize),
}

/// A press step's parameters (from `[[dmp.tasks]]` with `kind = "press"`).
#[derive(Debug, Clone, PartialEq)]
pub struct PressSpec {
    /// Unit direction of the tool's motion in the arm's base frame.
    pub direction: [f64; 3],
    /// Tool speed (m/s).
    pub speed: f64,
    /// The longest press (s).
    pub timeout_s: f64,
    /// The largest change of any joint's torque since the press began (Nm).
    pub guard_nm: f64,
    /// Detections within this time from the press's start are not taken (s).
    pub blank_s: f64,
    /// After a snap.
    pub on_snap: Action,
    /// After the timeout, or when the press was cut short (the arm stopped
    /// following).
    pub on_timeout: Action,
    /// After the torque guard.
    pub on_guard: Action,
}

/// A retract step's parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct RetractSpec {
    /// Tool speed (m/s) of the way back.
    pub speed: f64,
}

/// A snap detection the press may take: the newest state of the classified
/// window and the model generation that decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Detection {
    /// `SnapDetection::state_seq`.
    pub state_seq: u64,
    /// `SnapDetection::model_generation`.
    pub generation: u32,
}

/// A press in progress.
#[derive(Debug, Clone)]
pub struct PressRun {
    arm: Arm,
    spec: PressSpec,
    n: usize,
    dt: f64,
    y: Joints,
    yd: Joints,
    start_y: Joints,
    start_seq: u64,
    tau0: Joints,
    /// Samples pressed (while the arm followed).
    k: u32,
    ended: bool,
}

/// How a press ended, with the action that follows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PressEnd {
    /// The result to publish (index, step and stamp left to the caller).
    pub result: PressResult,
    /// What follows.
    pub action: Action,
}

impl PressRun {
    /// A press starting at the reference `from`, at `state` (whose torques
    /// are the guard's zero).
    pub fn new(spec: PressSpec, n: usize, from: &Joints, state: &JointState, dt: f64) -> Self {
        Self {
            arm: Arm::iiwa_like(n),
            spec,
            n,
            dt,
            y: *from,
            yd: [0.0; MAX_JOINTS],
            start_y: *from,
            start_seq: state.seq,
            tau0: state.tau,
            k: 0,
            ended: false,
        }
    }

    /// The reference position.
    pub fn y(&self) -> &Joints {
        &self.y
    }

    /// Where the press began (the retract's goal).
    pub fn start(&self) -> &Joints {
        &self.start_y
    }

    /// Whether the press has ended (it then holds).
    pub fn ended(&self) -> bool {
        self.ended
    }

    /// Progress for the reference's phase: 1 at the start, 0 at the timeout.
    pub fn phase(&self) -> f64 {
        (1.0 - f64::from(self.k) * self.dt / self.spec.timeout_s).max(0.0)
    }

    /// One cycle: checks the events (a detection, the guard, the timeout,
    /// the arm not following), then moves the reference on; writes y, ẏ,
    /// ÿ. Returns how the press ended, in the cycle it ends.
    pub fn step(
        &mut self,
        state: &JointState,
        following: bool,
        detection: Option<Detection>,
        y: &mut Joints,
        yd: &mut Joints,
        ydd: &mut Joints,
    ) -> Option<PressEnd> {
        let n = self.n;
        if self.ended {
            y[..n].copy_from_slice(&self.y[..n]);
            return None;
        }
        let blank = (self.spec.blank_s / self.dt).round() as u64;
        // (outcome, what follows, guard joint, guard torque)
        let event = if !following {
            // A safe stop (or a hand) took the arm: the press cannot go on
            // where it was; the reference is where the arm is.
            self.y = state.q;
            Some((PressResult::ABORTED, self.spec.on_timeout, 0, 0.0))
        } else if detection.is_some_and(|d| d.state_seq >= self.start_seq + blank) {
            Some((PressResult::SNAP, self.spec.on_snap, 0, 0.0))
        } else if let Some((j, dtau)) = self.guard(state) {
            Some((PressResult::GUARD, self.spec.on_guard, j as u32, dtau))
        } else if f64::from(self.k) * self.dt >= self.spec.timeout_s {
            Some((PressResult::TIMEOUT, self.spec.on_timeout, 0, 0.0))
        } else {
            None
        };
        if let Some((outcome, action, guard_joint, guard_torque)) = event {
            // The press stops here: the reference stands still.
            self.ended = true;
            self.yd = [0.0; MAX_JOINTS];
            y[..n].copy_from_slice(&self.y[..n]);
            let mut result = PressResult {
                outcome,
                start_seq: self.start_seq,
                stop_seq: state.seq,
                stop_time: state.sim_time,
                guard_joint,
                guard_torque,
                ..PressResult::default()
            };
            if let Some(d) = detection.filter(|_| outcome == PressResult::SNAP) {
                result.detection_seq = d.state_seq;
                result.generation = d.generation;
            }
            return Some(PressEnd { result, action });
        }
        // Smoothstep to speed over RAMP_SAMPLES, then constant.
        let s = (f64::from(self.k + 1) / f64::from(RAMP_SAMPLES)).min(1.0);
        let ramp = s * s * (3.0 - 2.0 * s);
        let [dx, dy, dz] = self.spec.direction;
        let v = Vector3::new(dx, dy, dz) * (self.spec.speed * ramp);
        let qd = self.arm.joint_velocity(&self.y, &v);
        for j in 0..n {
            ydd[j] = (qd[j] - self.yd[j]) / self.dt;
            yd[j] = qd[j];
            self.yd[j] = qd[j];
            self.y[j] += qd[j] * self.dt;
        }
        y[..n].copy_from_slice(&self.y[..n]);
        self.k += 1;
        None
    }

    /// The first joint whose measured torque changed by more than the
    /// guard since the press began, and by how much.
    fn guard(&self, state: &JointState) -> Option<(usize, f64)> {
        (0..self.n)
            .map(|j| (j, state.tau[j] - self.tau0[j]))
            .find(|(_, d)| d.abs() > self.spec.guard_nm)
    }
}

/// A retract in progress: a minimum-jerk joint move from where the
/// reference is to where the press began.
#[derive(Debug, Clone)]
pub struct RetractRun {
    n: usize,
    dt: f64,
    speed: f64,
    arm: Arm,
    from: Joints,
    to: Joints,
    duration: f64,
    t: f64,
    y: Joints,
}

impl RetractRun {
    /// A retract from `from` to `to` at `spec`'s tool speed.
    pub fn new(spec: &RetractSpec, n: usize, from: &Joints, to: &Joints, dt: f64) -> Self {
        let mut r = Self {
            n,
            dt,
            speed: spec.speed,
            arm: Arm::iiwa_like(n),
            from: *from,
            to: *to,
            duration: MIN_RETRACT_S,
            t: 0.0,
            y: *from,
        };
        r.plan(from);
        r
    }

    fn plan(&mut self, from: &Joints) {
        self.from = *from;
        self.y = *from;
        self.t = 0.0;
        let way = (self.arm.tool_position(&self.to) - self.arm.tool_position(from)).norm();
        self.duration = (way / self.speed).max(MIN_RETRACT_S);
    }

    /// The reference position.
    pub fn y(&self) -> &Joints {
        &self.y
    }

    /// Whether the arm's reference has arrived.
    pub fn done(&self) -> bool {
        self.t >= self.duration
    }

    /// Progress for the reference's phase: 1 at the start, 0 at the goal.
    pub fn phase(&self) -> f64 {
        (1.0 - self.t / self.duration).max(0.0)
    }

    /// One cycle; writes y, ẏ, ÿ. While the arm does not follow, the move
    /// starts again from where the arm is (so the reference never jumps).
    pub fn step(
        &mut self,
        state: &JointState,
        following: bool,
        y: &mut Joints,
        yd: &mut Joints,
        ydd: &mut Joints,
    ) {
        let n = self.n;
        if !following {
            self.plan(&state.q);
            y[..n].copy_from_slice(&state.q[..n]);
            return;
        }
        self.t = (self.t + self.dt).min(self.duration);
        let tau = self.t / self.duration;
        let (s, sd, sdd) = min_jerk(tau);
        for j in 0..n {
            let d = self.to[j] - self.from[j];
            self.y[j] = self.from[j] + d * s;
            yd[j] = d * sd / self.duration;
            ydd[j] = d * sdd / (self.duration * self.duration);
        }
        y[..n].copy_from_slice(&self.y[..n]);
    }
}

/// The minimum-jerk profile s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ and its first two
/// derivatives in τ.
fn min_jerk(tau: f64) -> (f64, f64, f64) {
    let t = tau.clamp(0.0, 1.0);
    let (t2, t3) = (t * t, t * t * t);
    (
        10.0 * t3 - 15.0 * t3 * t + 6.0 * t3 * t2,
        30.0 * t2 - 60.0 * t3 + 30.0 * t2 * t2,
        60.0 * t - 180.0 * t2 + 120.0 * t3,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::RobotMode;

    const POSE: Joints = [0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0];
    const DT: f64 = 0.004;

    fn spec() -> PressSpec {
        PressSpec {
            direction: [0.0, 0.0, -1.0],
            speed: 0.0015,
            timeout_s: 2.0,
            guard_nm: 5.0,
            blank_s: 0.1,
            on_snap: Action::Next,
            on_timeout: Action::Goto(0),
            on_guard: Action::Stop,
        }
    }

    fn state(seq: u64, q: &Joints) -> JointState {
        let mut s = JointState::zeroed(7);
        s.seq = seq;
        s.q = *q;
        s.sim_time = seq as f64 * DT;
        s.mode = RobotMode::Running.code();
        s
    }

    /// Steps a press with the arm exactly on its reference.
    fn run(
        p: &mut PressRun,
        from: u64,
        to: u64,
        tau: impl Fn(u64) -> f64,
        det: Option<Detection>,
    ) -> Option<(u64, PressEnd)> {
        let (mut y, mut yd, mut ydd) = ([0.0; 7], [0.0; 7], [0.0; 7]);
        for seq in from..to {
            let mut s = state(seq, p.y());
            s.tau[3] = tau(seq);
            if let Some(e) = p.step(&s, true, det, &mut y, &mut yd, &mut ydd) {
                return Some((seq, e));
            }
        }
        None
    }

    #[test]
    fn the_tool_moves_down_at_the_press_speed() {
        let arm = Arm::iiwa_like(7);
        let s0 = state(1, &POSE);
        let mut p = PressRun::new(spec(), 7, &POSE, &s0, DT);
        assert!(run(&mut p, 1, 251, |_| 0.0, None).is_none());
        let moved = arm.tool_position(p.y()) - arm.tool_position(&POSE);
        // 250 samples, the first 25 on the smoothstep ramp.
        let ramp: f64 = (1..=25)
            .map(|k| {
                let s = k as f64 / 25.0;
                s * s * (3.0 - 2.0 * s)
            })
            .sum();
        let expect = 0.0015 * DT * (225.0 + ramp);
        assert!((moved.z + expect).abs() < 2e-6, "{moved:?}");
        assert!(moved.x.abs() < 1e-6 && moved.y.abs() < 1e-6);
    }

    #[test]
    fn a_detection_ends_the_press_after_the_blanking_time() {
        let s0 = state(100, &POSE);
        let mut p = PressRun::new(spec(), 7, &POSE, &s0, DT);
        // Inside the first 0.1 s (25 samples) a detection is not taken.
        let early = Detection {
            state_seq: 110,
            generation: 2,
        };
        assert!(run(&mut p, 100, 120, |_| 0.0, Some(early)).is_none());
        let d = Detection {
            state_seq: 130,
            generation: 2,
        };
        let (seq, e) = run(&mut p, 120, 200, |_| 0.0, Some(d)).unwrap();
        assert_eq!(seq, 120, "the first state after it arrives");
        assert_eq!(e.result.outcome, PressResult::SNAP);
        assert_eq!(e.result.detection_seq, 130);
        assert_eq!(e.result.generation, 2);
        assert_eq!((e.result.start_seq, e.result.stop_seq), (100, 120));
        assert_eq!(e.action, Action::Next);
        assert!(p.ended());
        // An ended press holds.
        let y = *p.y();
        assert!(run(&mut p, 121, 130, |_| 0.0, None).is_none());
        assert_eq!(p.y(), &y);
    }

    #[test]
    fn the_guard_and_the_timeout_end_a_press() {
        let s0 = state(1, &POSE);
        let mut p = PressRun::new(spec(), 7, &POSE, &s0, DT);
        let (seq, e) = run(&mut p, 1, 600, |k| 0.1 * k as f64, None).unwrap();
        assert_eq!(seq, 51, "5.1 Nm > 5 Nm");
        assert_eq!(e.result.outcome, PressResult::GUARD);
        assert_eq!(e.result.guard_joint, 3);
        assert!((e.result.guard_torque - 5.1).abs() < 1e-9);
        assert_eq!(e.action, Action::Stop);
        let mut p = PressRun::new(spec(), 7, &POSE, &s0, DT);
        let (seq, e) = run(&mut p, 1, 1000, |_| 0.0, None).unwrap();
        assert_eq!(seq, 501, "2 s = 500 samples pressed");
        assert_eq!(e.result.outcome, PressResult::TIMEOUT);
        assert_eq!(e.action, Action::Goto(0));
    }

    #[test]
    fn a_press_the_arm_stops_following_is_aborted_at_the_arm() {
        let s0 = state(1, &POSE);
        let mut p = PressRun::new(spec(), 7, &POSE, &s0, DT);
        run(&mut p, 1, 50, |_| 0.0, None);
        let mut s = state(50, &POSE);
        s.mode = RobotMode::Stopped.code();
        let (mut y, mut yd, mut ydd) = ([0.0; 7], [0.0; 7], [0.0; 7]);
        let e = p.step(&s, false, None, &mut y, &mut yd, &mut ydd).unwrap();
        assert_eq!(e.result.outcome, PressResult::ABORTED);
        assert_eq!(y, POSE, "the reference is where the arm is");
    }

    #[test]
    fn a_retract_goes_back_smoothly_and_restarts_from_the_arm_after_a_stop() {
        let arm = Arm::iiwa_like(7);
        let s0 = state(1, &POSE);
        let mut p = PressRun::new(spec(), 7, &POSE, &s0, DT);
        run(&mut p, 1, 400, |_| 0.0, None);
        let low = *p.y();
        let way = (arm.tool_position(&low) - arm.tool_position(&POSE)).norm();
        assert!(way > 1e-3);
        let mut r = RetractRun::new(&RetractSpec { speed: 0.01 }, 7, &low, &POSE, DT);
        assert!((r.duration - MIN_RETRACT_S.max(way / 0.01)).abs() < 1e-12);
        let (mut y, mut yd, mut ydd) = ([0.0; 7], [0.0; 7], [0.0; 7]);
        let mut steps = 0;
        let mut last = low;
        while !r.done() {
            r.step(&state(0, r.y()), true, &mut y, &mut yd, &mut ydd);
            let jump = (0..7).map(|j| (y[j] - last[j]).abs()).fold(0.0, f64::max);
            assert!(jump < 1e-3, "smooth: {jump}");
            last = y;
            steps += 1;
        }
        assert_eq!(steps, (r.duration / DT).ceil() as usize);
        for j in 0..7 {
            assert!((y[j] - POSE[j]).abs() < 1e-12 && yd[j].abs() < 1e-9);
        }
        // Not following: the reference is the arm, and the move replans.
        let mut r = RetractRun::new(&RetractSpec { speed: 0.01 }, 7, &low, &POSE, DT);
        r.step(&state(0, &low), true, &mut y, &mut yd, &mut ydd);
        let mut arm_q = low;
        arm_q[1] += 1e-3;
        r.step(&state(0, &arm_q), false, &mut y, &mut yd, &mut ydd);
        assert_eq!(y, arm_q);
        assert_eq!(r.phase(), 1.0);
    }
}
