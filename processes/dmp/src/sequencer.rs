//! The task sequence: steps executed one after another — primitives with
//! temporal coupling to the measured state (Paper II), and the assembly
//! task's presses and retracts (Paper III, [`crate::press`]).

use motion::coupled::{CoupledDmp, CouplingParams};
use motion::dmp::Dmp;
use shared_types::{
    FixedStr, JointState, Joints, MAX_JOINTS, MotionReference, MotionStatus, PressResult,
    RobotMode, SnapDetection, StepKind, TaskStep,
};

use crate::press::{Action, Detection, PressRun, PressSpec, RetractRun, RetractSpec};

/// A primitive of the sequence.
#[derive(Debug, Clone)]
pub struct Primitive {
    /// Name, for status and logs.
    pub name: String,
    /// The movement primitive.
    pub dmp: Dmp,
}

/// Phase below which a primitive counts as finished (x = e^{-t/τ}: 4.6 τ).
pub const DONE_PHASE: f64 = 0.01;
/// Distance to the goal (any joint) below which a primitive counts as finished.
pub const DONE_DISTANCE: f64 = 1e-3;
/// A primitive starts at its own y₀ when the arm is this close to it (so
/// the reference is exactly the demonstrated one); farther away it starts
/// where the arm is, so the reference never jumps.
pub const START_TOLERANCE: f64 = 1e-2;

/// Where a primitive started with the arm at `from` begins: at its own y₀
/// when every joint is within [`START_TOLERANCE`] of it, else at `from`
/// (moved there; the reference never jumps). Whether it was moved.
pub fn start_from(dmp: &mut motion::dmp::Dmp, from: &[f64; MAX_JOINTS]) -> bool {
    let n = dmp.n_joints();
    let far = (0..n).any(|j| (dmp.start()[j] - from[j]).abs() > START_TOLERANCE);
    if far {
        // Validated DMPs accept any finite start.
        let _ = dmp.set_start(&from[..n]);
    }
    far
}

/// A step of the task sequence.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // a handful per sequence; boxing buys nothing
pub enum Step {
    /// Run a movement primitive.
    Dmp(Primitive),
    /// Press the tool along a direction until an event.
    Press {
        /// Name, for status and logs.
        name: String,
        /// Parameters.
        spec: PressSpec,
    },
    /// Back to where the last press began.
    Retract {
        /// Name, for status and logs.
        name: String,
        /// Parameters.
        spec: RetractSpec,
    },
}

impl Step {
    /// The step's name.
    pub fn name(&self) -> &str {
        match self {
            Step::Dmp(p) => &p.name,
            Step::Press { name, .. } | Step::Retract { name, .. } => name,
        }
    }

    /// The step's kind.
    pub fn kind(&self) -> StepKind {
        match self {
            Step::Dmp(_) => StepKind::Dmp,
            Step::Press { .. } => StepKind::Press,
            Step::Retract { .. } => StepKind::Retract,
        }
    }

    /// The primitive of a `dmp` step.
    pub fn primitive(&self) -> Option<&Primitive> {
        match self {
            Step::Dmp(p) => Some(p),
            _ => None,
        }
    }
}

impl From<Primitive> for Step {
    fn from(p: Primitive) -> Self {
        Step::Dmp(p)
    }
}

/// What runs now.
#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one at a time; a box would allocate on the path at each step
enum Run {
    Dmp(CoupledDmp),
    Press(PressRun),
    Retract(RetractRun),
}

impl Run {
    /// Where the reference is.
    fn y(&self) -> Joints {
        match self {
            Run::Dmp(c) => c.state().y,
            Run::Press(p) => *p.y(),
            Run::Retract(r) => *r.y(),
        }
    }
}

/// Runs the steps of a task sequence one after another: primitives with
/// temporal coupling (Paper II), presses that end on a snap detection, a
/// timeout or a torque guard, and retracts.
#[derive(Debug, Clone)]
pub struct Sequencer {
    steps: Vec<Step>,
    coupling: CouplingParams,
    dt: f64,
    active: Option<(usize, Run)>,
    done: bool,
    /// A primitive was queued after the sequence ended: start it next.
    resume: Option<usize>,
    first: usize,
    /// The arm was led by hand since the sequence finished: the next
    /// queued primitive starts where the arm is, not at the old goal.
    from_arm: bool,
    repeat: bool,
    /// Where the last press began (the retract's goal).
    press_start: Option<Joints>,
    /// The highest model generation seen in a detection, and the newest
    /// positive decision of it not yet taken.
    generation: u32,
    detection: Option<Detection>,
    presses: u32,
    result: Option<PressResult>,
    /// Steps begun so far.
    started: u64,
}

impl Sequencer {
    /// A sequence of `steps` (at least one) with the coupling constants.
    pub fn new(steps: Vec<Step>, coupling: CouplingParams, dt: f64) -> Self {
        assert!(!steps.is_empty(), "a sequence needs a step");
        Self {
            steps,
            coupling,
            dt,
            active: None,
            done: false,
            resume: None,
            first: 0,
            from_arm: false,
            repeat: false,
            press_start: None,
            generation: 0,
            detection: None,
            presses: 0,
            result: None,
            started: 0,
        }
    }

    /// After the last step, start again at the first (`dmp.repeat`).
    pub fn with_repeat(mut self, repeat: bool) -> Self {
        self.repeat = repeat;
        self
    }

    /// The arm was moved by hand (lead-through): a primitive queued after
    /// the finished sequence starts from where the arm then is.
    pub fn moved_by_hand(&mut self) {
        self.from_arm = true;
    }

    /// Whether the arm was moved by hand since the sequence finished.
    pub fn was_moved_by_hand(&self) -> bool {
        self.from_arm
    }

    /// Starts the sequence at step `i` (the last one if `i` is past it;
    /// [`crate::resume::initial_mode`] holds instead) rather than the
    /// first: a restarted dmp carries on where its predecessor was. The
    /// step starts from where the arm is.
    pub fn resume_at(&mut self, i: usize) {
        self.first = i.min(self.steps.len() - 1);
    }

    /// The index and name of the active step.
    pub fn active(&self) -> Option<(usize, &str)> {
        self.active
            .as_ref()
            .map(|(i, _)| (*i, self.steps[*i].name()))
    }

    /// The active step as dmp publishes it on `task_step` (`seq` and
    /// `stamp_ns` left to the publisher); `None` before the first state.
    /// Allocation-free: it is built on the 250 Hz thread.
    pub fn task_step(&self) -> Option<TaskStep> {
        let (i, _) = self.active.as_ref()?;
        let step = &self.steps[*i];
        Some(TaskStep {
            started: self.started,
            index: *i as u32,
            count: self.steps.len() as u32,
            kind: step.kind().code(),
            done: u32::from(self.done),
            presses: self.presses,
            name: FixedStr::new(step.name()),
            ..TaskStep::default()
        })
    }

    /// The coupling error e of the active primitive (zeros before the
    /// start and in a press or retract).
    pub fn coupling_error(&self) -> [f64; MAX_JOINTS] {
        match &self.active {
            Some((_, Run::Dmp(c))) => *c.error(),
            _ => [0.0; MAX_JOINTS],
        }
    }

    /// Whether the sequence has ended (the last step finished without
    /// `repeat`, or an event's action was `stop`).
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// A snap decision of the classifier. Only the highest model
    /// generation seen counts (during a hot swap the old and the new model
    /// both decide for a while); its newest positive decision is kept
    /// until a press takes it or a newer state's press starts after it.
    pub fn observe_detection(&mut self, d: &SnapDetection) {
        if d.model_generation > self.generation {
            self.generation = d.model_generation;
            self.detection = None;
        }
        if d.model_generation == self.generation && d.decision == 1 {
            self.detection = Some(Detection {
                state_seq: d.state_seq,
                generation: d.model_generation,
            });
        }
    }

    /// How the last press ended, once (the caller publishes it).
    pub fn take_press_result(&mut self) -> Option<PressResult> {
        self.result.take()
    }

    /// Presses run so far.
    pub fn presses(&self) -> u32 {
        self.presses
    }

    fn start(&mut self, i: usize, from: &Joints, state: &JointState) {
        let n = (state.n_joints as usize).min(MAX_JOINTS);
        let run = match &self.steps[i] {
            Step::Dmp(p) => {
                let mut dmp = p.dmp.clone();
                start_from(&mut dmp, from);
                Run::Dmp(CoupledDmp::new(dmp, self.coupling))
            }
            Step::Press { spec, .. } => {
                self.press_start = Some(*from);
                // A decision about a state before the press is not its snap.
                if self.detection.is_some_and(|d| d.state_seq < state.seq) {
                    self.detection = None;
                }
                Run::Press(PressRun::new(spec.clone(), n, from, state, self.dt))
            }
            Step::Retract { spec, .. } => {
                let to = self.press_start.unwrap_or(*from);
                Run::Retract(RetractRun::new(spec, n, from, &to, self.dt))
            }
        };
        self.active = Some((i, run));
        self.started += 1;
    }

    /// The step after `i` for `action`, or `None`: the sequence ends.
    fn after(&self, i: usize, action: Action) -> Option<usize> {
        match action {
            Action::Next if i + 1 < self.steps.len() => Some(i + 1),
            Action::Next if self.repeat => Some(0),
            Action::Next | Action::Stop => None,
            Action::Goto(j) => Some(j.min(self.steps.len() - 1)),
        }
    }

    /// Goes on after step `i` ended with `action`, from the reference `from`.
    fn advance(&mut self, i: usize, action: Action, from: &Joints, state: &JointState) {
        match self.after(i, action) {
            Some(j) => self.start(j, from, state),
            None => self.done = true,
        }
    }

    /// Queues a primitive after the last; a finished sequence continues
    /// with it at the next step, from where its reference stands.
    pub fn enqueue(&mut self, p: Primitive) {
        self.steps.push(Step::Dmp(p));
        if self.done {
            self.done = false;
            self.resume = Some(self.steps.len() - 1);
        }
    }

    /// Number of steps (run and queued).
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// Never true: a sequence has at least one step.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Steps the sequence with a (valid) state; writes the reference into
    /// `r`. A primitive keeps stepping whatever the arm does (the temporal
    /// coupling slows it); a press ends when the arm stops following, and
    /// a retract waits for it.
    pub fn step(&mut self, state: &JointState, r: &mut MotionReference) {
        if self.active.is_none() {
            self.start(self.first, &state.q, state);
        }
        if let Some(next) = self.resume.take()
            && let Some((_, run)) = &self.active
        {
            let from = if self.from_arm { state.q } else { run.y() };
            self.from_arm = false;
            self.start(next, &from, state);
        }
        let following = matches!(
            state.robot_mode(),
            Some(RobotMode::Running | RobotMode::Holding)
        );
        let detection = self.detection;
        let (i, run) = self.active.as_mut().expect("started above");
        let i = *i;
        r.primitive = i as u32;
        r.status = if self.done {
            MotionStatus::Done.code()
        } else {
            MotionStatus::Executing.code()
        };
        match run {
            Run::Dmp(cdmp) => {
                let reference = cdmp.step(&state.q, self.dt);
                let n = reference.n;
                r.y[..n].copy_from_slice(&reference.y_c[..n]);
                r.yd[..n].copy_from_slice(&reference.yd_c[..n]);
                r.ydd[..n].copy_from_slice(&reference.ydd_c[..n]);
                r.phase = reference.phase;
                r.tau_a = reference.tau_a;
                r.tau = cdmp.dmp().tau();
                let goal = cdmp.dmp().goal();
                let finished = reference.phase < DONE_PHASE
                    && (0..n).all(|j| (reference.y_c[j] - goal[j]).abs() < DONE_DISTANCE);
                if finished && !self.done {
                    let from = cdmp.state().y;
                    self.advance(i, Action::Next, &from, state);
                }
            }
            Run::Press(press) => {
                r.tau = 1.0;
                r.tau_a = 1.0;
                let end = press.step(state, following, detection, &mut r.y, &mut r.yd, &mut r.ydd);
                r.phase = press.phase();
                if let Some(end) = end {
                    let from = *press.y();
                    if end.result.outcome == shared_types::PressResult::SNAP {
                        self.detection = None;
                    }
                    self.result = Some(shared_types::PressResult {
                        index: self.presses,
                        step: i as u32,
                        ..end.result
                    });
                    self.presses += 1;
                    if !self.done {
                        self.advance(i, end.action, &from, state);
                    }
                }
            }
            Run::Retract(retract) => {
                r.tau = 1.0;
                r.tau_a = 1.0;
                retract.step(state, following, &mut r.y, &mut r.yd, &mut r.ydd);
                r.phase = retract.phase();
                if retract.done() && !self.done {
                    let from = *retract.y();
                    self.advance(i, Action::Next, &from, state);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::press::{PressSpec, RetractSpec};

    const POSE: Joints = [0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0];

    fn press(on_snap: Action, on_timeout: Action) -> Step {
        Step::Press {
            name: "press".into(),
            spec: PressSpec {
                direction: [0.0, 0.0, -1.0],
                speed: 0.0015,
                timeout_s: 1.0,
                guard_nm: 5.0,
                blank_s: 0.0,
                on_snap,
                on_timeout,
                on_guard: Action::Next,
            },
        }
    }

    fn retract() -> Step {
        Step::Retract {
            name: "retract".into(),
            spec: RetractSpec { speed: 0.01 },
        }
    }

    fn seq(steps: Vec<Step>, repeat: bool) -> Sequencer {
        Sequencer::new(steps, CouplingParams::default(), 0.004).with_repeat(repeat)
    }

    fn state(seq: u64, q: &Joints) -> JointState {
        let mut s = JointState::zeroed(7);
        s.seq = seq;
        s.q = *q;
        s.sim_time = seq as f64 * 0.004;
        s.mode = RobotMode::Running.code();
        s
    }

    fn detection(state_seq: u64, generation: u32, decision: u32) -> SnapDetection {
        SnapDetection {
            state_seq,
            model_generation: generation,
            decision,
            ..SnapDetection::default()
        }
    }

    /// Steps `s` from `from` to `to` with the arm on its reference;
    /// returns the press results and the step index per state.
    fn drive(
        s: &mut Sequencer,
        from: u64,
        to: u64,
        mut before: impl FnMut(&mut Sequencer, u64),
    ) -> (Vec<PressResult>, Vec<u32>) {
        let mut q = POSE;
        let (mut results, mut steps) = (Vec::new(), Vec::new());
        for k in from..to {
            before(s, k);
            let mut r = MotionReference::new(k, 7);
            s.step(&state(k, &q), &mut r);
            q = r.y;
            steps.push(r.primitive);
            results.extend(s.take_press_result());
        }
        (results, steps)
    }

    #[test]
    fn press_retract_repeats_and_takes_only_the_newest_generation() {
        let mut s = seq(vec![press(Action::Next, Action::Next), retract()], true);
        let (results, steps) = drive(&mut s, 1, 900, |s, k| match k {
            // An old model's positive after the swap is not taken.
            100 => s.observe_detection(&detection(99, 2, 0)),
            120 => s.observe_detection(&detection(119, 1, 1)),
            150 => s.observe_detection(&detection(149, 2, 1)),
            _ => {}
        });
        assert_eq!(results[0].outcome, PressResult::SNAP);
        assert_eq!(results[0].detection_seq, 149);
        assert_eq!(results[0].generation, 2);
        assert_eq!((results[0].start_seq, results[0].stop_seq), (1, 150));
        // Then the retract (back to the pose the press began at), then the
        // press again, which runs to its timeout (1 s).
        let first_retract = steps.iter().position(|&i| i == 1).unwrap();
        assert_eq!(first_retract, 150, "the state after the stop");
        assert_eq!(results[1].outcome, PressResult::TIMEOUT);
        assert_eq!(results[1].index, 1);
        // The retract of 0.2 mm takes its shortest time, 0.2 s = 50 states;
        // the press starts in the state the retract arrives.
        assert_eq!(results[1].start_seq - results[0].stop_seq, 50);
        assert!(!s.is_done());
    }

    #[test]
    fn events_go_where_the_press_says_and_stop_ends_the_sequence() {
        let mut s = seq(
            vec![
                press(Action::Stop, Action::Goto(2)),
                retract(),
                press(Action::Stop, Action::Stop),
            ],
            false,
        );
        let (results, steps) = drive(&mut s, 1, 700, |s, k| {
            if k == 400 {
                s.observe_detection(&detection(399, 1, 1));
            }
        });
        // Press 0 times out at 1 s and goes to step 2 (not the retract),
        // which ends on the snap with `stop`.
        assert_eq!(results.len(), 2);
        assert_eq!(results[0].outcome, PressResult::TIMEOUT);
        assert_eq!(results[1].step, 2);
        assert_eq!(results[1].outcome, PressResult::SNAP);
        assert!(!steps.contains(&1), "the retract never ran");
        assert!(s.is_done());
    }

    #[test]
    fn the_task_step_names_the_active_step_its_kind_and_the_presses() {
        let mut s = seq(vec![press(Action::Next, Action::Next), retract()], true);
        assert_eq!(s.task_step(), None, "nothing before the first state");
        let mut seen: Vec<TaskStep> = Vec::new();
        drive(&mut s, 1, 400, |s, k| {
            if k == 150 {
                s.observe_detection(&detection(149, 1, 1));
            }
            if let Some(t) = s.task_step()
                && !seen.last().is_some_and(|l| l.same_step(&t))
            {
                seen.push(t);
            }
        });
        // Press 1 (snap at 150), the retract (50 states), press 2 (running).
        let brief: Vec<_> = seen
            .iter()
            .map(|t| {
                (
                    t.started,
                    t.index,
                    t.step_kind(),
                    t.name.as_str().to_string(),
                    t.presses,
                )
            })
            .collect();
        assert_eq!(
            brief,
            [
                (1, 0, Some(StepKind::Press), "press".to_string(), 0),
                (2, 1, Some(StepKind::Retract), "retract".to_string(), 1),
                (3, 0, Some(StepKind::Press), "press".to_string(), 1),
            ]
        );
        assert!(seen.iter().all(|t| t.count == 2 && t.done == 0));
        // A sequence that ends says so, on the step it ended on.
        let mut s = seq(vec![press(Action::Stop, Action::Stop)], false);
        drive(&mut s, 1, 300, |_, _| {});
        let t = s.task_step().unwrap();
        assert_eq!((t.index, t.done, t.presses), (0, 1, 1));
    }

    #[test]
    fn a_decision_before_the_press_began_is_not_its_snap() {
        let mut s = seq(vec![press(Action::Next, Action::Next)], false);
        s.observe_detection(&detection(5, 1, 1));
        let (results, _) = drive(&mut s, 10, 400, |_, _| {});
        assert_eq!(results[0].outcome, PressResult::TIMEOUT);
    }
}
