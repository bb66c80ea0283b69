//! The task sequence: primitives executed one after another with temporal
//! coupling to the measured state (Paper II).

use motion::coupled::{CoupledDmp, CouplingParams};
use motion::dmp::Dmp;
use shared_types::{JointState, MAX_JOINTS, MotionReference, MotionStatus};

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

/// Runs primitives one after another.
#[derive(Debug, Clone)]
pub struct Sequencer {
    primitives: Vec<Primitive>,
    coupling: CouplingParams,
    dt: f64,
    active: Option<(usize, CoupledDmp)>,
    done: bool,
    resume: bool,
    first: usize,
    /// The arm was led by hand since the sequence finished: the next
    /// queued primitive starts where the arm is, not at the old goal.
    from_arm: bool,
}

impl Sequencer {
    /// A sequence of `primitives` (at least one) with the coupling constants.
    pub fn new(primitives: Vec<Primitive>, coupling: CouplingParams, dt: f64) -> Self {
        assert!(!primitives.is_empty(), "a sequence needs a primitive");
        Self {
            primitives,
            coupling,
            dt,
            active: None,
            done: false,
            resume: false,
            first: 0,
            from_arm: false,
        }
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

    /// Starts the sequence at primitive `i` (the last one if `i` is past
    /// it; [`crate::resume::initial_mode`] holds instead) rather than the
    /// first: a restarted dmp carries on where its predecessor was. The
    /// primitive starts from where the arm is.
    pub fn resume_at(&mut self, i: usize) {
        self.first = i.min(self.primitives.len() - 1);
    }

    /// The index and name of the active primitive.
    pub fn active(&self) -> Option<(usize, &str)> {
        self.active
            .as_ref()
            .map(|(i, _)| (*i, self.primitives[*i].name.as_str()))
    }

    /// The coupling error e of the active primitive (zeros before the start).
    pub fn coupling_error(&self) -> [f64; MAX_JOINTS] {
        self.active
            .as_ref()
            .map_or([0.0; MAX_JOINTS], |(_, c)| *c.error())
    }

    /// Whether the last primitive has finished.
    pub fn is_done(&self) -> bool {
        self.done
    }

    fn start(&mut self, i: usize, from: &[f64; MAX_JOINTS]) {
        let mut dmp = self.primitives[i].dmp.clone();
        start_from(&mut dmp, from);
        self.active = Some((i, CoupledDmp::new(dmp, self.coupling)));
    }

    /// Queues a primitive after the last; a finished sequence continues
    /// with it at the next step, from where its reference stands.
    pub fn enqueue(&mut self, p: Primitive) {
        self.primitives.push(p);
        if self.done {
            self.done = false;
            self.resume = true;
        }
    }

    /// Number of primitives (run and queued).
    pub fn len(&self) -> usize {
        self.primitives.len()
    }

    /// Never true: a sequence has at least one primitive.
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Steps the sequence with a (valid) state whose arm follows commands;
    /// writes the reference into `r`.
    pub fn step(&mut self, state: &JointState, r: &mut MotionReference) {
        if self.active.is_none() {
            self.start(self.first, &state.q);
        }
        if self.resume {
            self.resume = false;
            if let Some((i, c)) = &self.active {
                let from = if self.from_arm { state.q } else { c.state().y };
                let next = *i + 1;
                self.from_arm = false;
                self.start(next, &from);
            }
        }
        let (i, cdmp) = self.active.as_mut().expect("started above");
        let reference = cdmp.step(&state.q, self.dt);
        let n = reference.n;
        r.y[..n].copy_from_slice(&reference.y_c[..n]);
        r.yd[..n].copy_from_slice(&reference.yd_c[..n]);
        r.ydd[..n].copy_from_slice(&reference.ydd_c[..n]);
        r.phase = reference.phase;
        r.tau_a = reference.tau_a;
        r.tau = cdmp.dmp().tau();
        r.primitive = *i as u32;
        let goal = cdmp.dmp().goal();
        let finished = reference.phase < DONE_PHASE
            && (0..n).all(|j| (reference.y_c[j] - goal[j]).abs() < DONE_DISTANCE);
        r.status = if self.done {
            MotionStatus::Done.code()
        } else {
            MotionStatus::Executing.code()
        };
        if finished && !self.done {
            let next = *i + 1;
            if next < self.primitives.len() {
                let from = cdmp.state().y;
                self.start(next, &from);
            } else {
                self.done = true;
            }
        }
    }
}
