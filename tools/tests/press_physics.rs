//! The live arm's snap-fit parts (issue 9), in process: robot-io's core on
//! `config/scenarios/press.toml`, driven cycle by cycle by a simple press
//! (the tool down at 1.5 mm/s through the iiwa-like arm's `joint_velocity`,
//! tracked by the real controller core), with the classifier's detectors on
//! the published joint states. The torques of the live arm must look like
//! the training data: the shipped model detects every snap in its positive
//! window, and nothing else.

use std::path::Path;

use classifier::detector::Detector;
use classifier::torque_rate::TorqueRateDetector;
use controller::Tracker;
use nalgebra::Vector3;
use robot_io::core::RobotCore;
use runtime::config::CellConfig;
use shared_types::{CellMode, JointState, MotionReference, MotionStatus, SnapTruth};
use snapfit::kinematics::Arm;

fn press_config() -> CellConfig {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    CellConfig::load(&root.join("config/scenarios/press.toml")).unwrap_or_else(|e| panic!("{e}"))
}

/// Cycles a speed change takes (a linear ramp, as the synthetic press's stop).
const RAMP: f64 = 25.0;

/// What the press does next.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Phase {
    /// Down at 1.5 mm/s.
    Down,
    /// Stopping, then holding (since cycle).
    Stop(usize),
    /// Up at `up` until the part is released, then at `fast` back to the
    /// press height.
    Up,
    /// At the press height (since cycle).
    Wait(usize),
}

/// A press cycle by cycle: the tool's reference speed and the joint
/// reference it integrates, moved on by the part's ground truth.
struct Presser {
    arm: Arm,
    n: usize,
    dt: f64,
    q: [f64; 7],
    qd: [f64; 7],
    speed: f64,
    phase: Phase,
    start_z: f64,
    fast: f64,
    /// The speed up until the part is released (m/s).
    up: f64,
    contact: Option<usize>,
    snap: Option<usize>,
    released: bool,
}

impl Presser {
    fn new(cfg: &CellConfig, up: f64, fast: f64) -> Self {
        let n = cfg.robot.joints as usize;
        let arm = Arm::iiwa_like(n);
        let mut q = [0.0; 7];
        q[..n].copy_from_slice(&cfg.robot.initial_position);
        let start_z = arm.tool_position(&q).z;
        Self {
            arm,
            n,
            dt: cfg.dt(),
            q,
            qd: [0.0; 7],
            speed: 0.0,
            phase: Phase::Down,
            start_z,
            fast,
            up,
            contact: None,
            snap: None,
            released: false,
        }
    }

    /// What the part did at cycle `k`.
    fn truth(&mut self, k: usize, t: &SnapTruth) {
        match t.event {
            SnapTruth::CONTACT => self.contact = Some(k),
            SnapTruth::SNAP => self.snap = Some(k),
            _ => self.released = true,
        }
    }

    /// The reference answering `state` at cycle `k`.
    fn step(&mut self, k: usize, state: &JointState) -> MotionReference {
        // Down until 0.3 s after the snap (a touch: 2 s after contact),
        // stop and hold 0.2 s, up until released and back to the press
        // height, wait 0.2 s.
        self.phase = match self.phase {
            Phase::Down
                if self.snap.is_some_and(|s| k >= s + 75)
                    || self.contact.is_some_and(|c| k >= c + 500) =>
            {
                Phase::Stop(k)
            }
            Phase::Stop(s) if k >= s + 50 => Phase::Up,
            Phase::Up if self.released && self.tool_z() >= self.start_z => Phase::Wait(k),
            Phase::Wait(s) if k >= s + 50 => {
                (self.contact, self.snap, self.released) = (None, None, false);
                Phase::Down
            }
            p => p,
        };
        let target = match self.phase {
            Phase::Down => -0.0015,
            Phase::Stop(_) | Phase::Wait(_) => 0.0,
            Phase::Up if self.released => self.fast,
            Phase::Up => self.up,
        };
        let step = 0.0015_f64.max(self.fast) / RAMP;
        self.speed += (target - self.speed).clamp(-step, step);
        let qd = self
            .arm
            .joint_velocity(&self.q, &Vector3::new(0.0, 0.0, self.speed));
        let mut r = MotionReference::new(state.seq, self.n as u32);
        r.status = MotionStatus::Executing.code();
        for j in 0..self.n {
            r.ydd[j] = (qd[j] - self.qd[j]) / self.dt;
            self.q[j] += qd[j] * self.dt;
            r.y[j] = self.q[j];
            r.yd[j] = qd[j];
        }
        self.qd = qd;
        r
    }

    fn tool_z(&self) -> f64 {
        self.arm.tool_position(&self.q).z
    }
}

/// A part as it went, and what the detectors said during it.
#[derive(Debug, Clone, Default)]
struct PartRun {
    snap_force: f64,
    bump: bool,
    /// The `seq` of the state at the snap's peak.
    peak: Option<u64>,
    /// Detections (state seqs, and whether the press was retracting)
    /// from the part's placement to its release.
    rnn: Vec<(u64, bool)>,
    rate: Vec<(u64, bool)>,
    /// The largest joint-torque change over the 8 samples to the peak (Nm).
    rise: f64,
}

struct Run {
    parts: Vec<PartRun>,
    n_pre: u64,
    n_post: u64,
    /// The largest distance of the arm's tool from the reference's (m).
    tool_error: f64,
}

/// Presses `parts` parts of `cfg`, retracting at `up` until released and
/// at `fast` then (m/s).
fn run(cfg: &CellConfig, parts: usize, up: f64, fast: f64) -> Run {
    let mut robot = RobotCore::from_config(cfg).unwrap();
    let mut tracker = Tracker::new(cfg).unwrap();
    let mut rnn = Detector::from_config(&cfg.classifier, 7, cfg.cell.rate_hz, None, 0).unwrap();
    let (n_pre, n_post) = match &rnn {
        Detector::Rnn(d) => (d.model().n_pre as u64, d.model().n_post as u64),
        Detector::TorqueRate(_) => panic!("press.toml runs the rnn"),
    };
    let mut rate = TorqueRateDetector::new(
        cfg.classifier.torque_rate_threshold,
        cfg.dt(),
        cfg.classifier.refractory_samples,
    );
    let kin = Arm::iiwa_like(7);
    let mut presser = Presser::new(cfg, up, fast);
    let mut history: Vec<JointState> = Vec::new();
    // Per state: whether the press was retracting (up, or back at the
    // press height waiting) when it was published.
    let mut retracting: Vec<bool> = Vec::new();
    let mut truth: Vec<SnapTruth> = Vec::new();
    let mut bumps = Vec::new();
    let (mut rnn_at, mut rate_at) = (Vec::new(), Vec::new());
    let mut tool_error: f64 = 0.0;
    let mut k = 0;
    while truth
        .iter()
        .filter(|t| t.event == SnapTruth::RELEASED)
        .count()
        < parts
    {
        let state = robot.begin_cycle(CellMode::Running);
        assert_eq!(state.seq as usize, history.len() + 1);
        history.push(state);
        retracting.push(matches!(presser.phase, Phase::Up | Phase::Wait(_)));
        if rnn.step(&state).decision == 1 {
            rnn_at.push(state.seq);
        }
        if rate.step(&state).decision == 1 {
            rate_at.push(state.seq);
        }
        let reference = presser.step(k, &state);
        let command = tracker.step(&reference, &state);
        robot.end_cycle(robot.outcome(&command), CellMode::Running);
        let st = robot.arm().station().unwrap();
        if bumps.len() <= st.index() as usize {
            bumps.push(st.bump().is_some());
        }
        while let Some(t) = robot.take_truth() {
            // The event's state comes later (a snap's peak a few states
            // later): checked below by its arm time.
            presser.truth(k, &t);

            truth.push(t);
        }
        let tool = kin.tool_position(robot.arm().true_q());
        tool_error = tool_error.max((tool - presser.arm.tool_position(&presser.q)).norm());
        k += 1;
        assert!(k < 20_000 * parts, "the presses never end");
    }
    assert_eq!(robot.truth_dropped(), 0);
    // The state carrying the last release's sample.
    history.push(robot.begin_cycle(CellMode::Running));
    retracting.push(true);
    // The state carrying the last release's sample.
    history.push(robot.begin_cycle(CellMode::Running));
    retracting.push(true);
    if let Ok(v) = std::env::var("PRESS_DUMP") {
        let c: usize = v.parse().unwrap();
        for s in c - 15..c + 5 {
            let a = history[s - 1].tau;
            let b = history[s - 2].tau;
            let qd = history[s - 1].qd;
            eprintln!(
                "{s}: dtau {:?} qd {:?}",
                (0..7)
                    .map(|j| format!("{:+.3}", a[j] - b[j]))
                    .collect::<Vec<_>>(),
                (0..7).map(|j| format!("{:+.5}", qd[j])).collect::<Vec<_>>()
            );
        }
    }
    let mut out = Vec::new();
    let mut from = 0;
    for t in &truth {
        // The event's state_seq is the state that carries its sample.
        let s = &history[t.state_seq as usize - 1];
        assert!((s.sim_time - t.sim_time).abs() < 1e-9, "{t:?} vs {s:?}");
        if out.len() <= t.part as usize {
            out.push(PartRun {
                snap_force: t.snap_force,
                bump: bumps[t.part as usize],
                ..PartRun::default()
            });
        }
        let p = out.last_mut().unwrap();
        match t.event {
            SnapTruth::SNAP => {
                p.peak = Some(t.state_seq);
                let at = |s: u64| history[s as usize - 1].tau;
                let (now, before) = (at(t.state_seq), at(t.state_seq - 8));
                p.rise = (0..7)
                    .map(|j| (now[j] - before[j]).abs())
                    .fold(0.0, f64::max);
            }
            SnapTruth::RELEASED => {
                let span = from..=t.state_seq;
                let pick = |at: &[u64]| -> Vec<(u64, bool)> {
                    at.iter()
                        .filter(|s| span.contains(s))
                        .map(|&s| (s, retracting[s as usize - 1]))
                        .collect()
                };
                p.rnn = pick(&rnn_at);
                p.rate = pick(&rate_at);
                from = t.state_seq + 1;
            }
            _ => {}
        }
    }
    Run {
        parts: out,
        n_pre,
        n_post,
        tool_error,
    }
}

/// Per detector: snaps detected in the window, their delays from the peak,
/// missed snaps, and false alarms while pressing (down, stopping, holding)
/// and while retracting (up, and back at the press height).
#[derive(Debug, Default)]
struct Score {
    snaps: usize,
    detected: usize,
    delays: Vec<i64>,
    missed: usize,
    false_alarms: usize,
    retract_alarms: usize,
}

fn score(r: &Run, pick: fn(&PartRun) -> &Vec<(u64, bool)>) -> Score {
    let mut s = Score::default();
    for p in &r.parts {
        let mut hits = pick(p).clone();
        if let Some(peak) = p.peak {
            s.snaps += 1;
            let window = peak - r.n_pre..=peak + r.n_post + 1;
            match hits.iter().position(|d| window.contains(&d.0)) {
                Some(i) => {
                    s.detected += 1;
                    s.delays.push(hits[i].0 as i64 - peak as i64);
                    hits.remove(i);
                }
                None => s.missed += 1,
            }
        }
        s.false_alarms += hits.iter().filter(|h| !h.1).count();
        s.retract_alarms += hits.iter().filter(|h| h.1).count();
    }
    s
}

fn report(what: &str, r: &Run) -> (Score, Score) {
    let rnn = score(r, |p| &p.rnn);
    let rate = score(r, |p| &p.rate);
    let touches = r.parts.iter().filter(|p| p.peak.is_none()).count();
    let bumps = r.parts.iter().filter(|p| p.bump).count();
    let mut rises: Vec<f64> = r
        .parts
        .iter()
        .filter(|p| p.peak.is_some())
        .map(|p| p.rise)
        .collect();
    rises.sort_by(f64::total_cmp);
    println!(
        "{what}: {} parts ({touches} touches, {bumps} with a bump); median snap rise {:.2} Nm; tool off its reference by at most {:.2} um",
        r.parts.len(),
        rises.get(rises.len() / 2).copied().unwrap_or(0.0),
        r.tool_error * 1e6
    );
    for (name, s) in [("rnn", &rnn), ("torque-rate", &rate)] {
        println!(
            "  {name}: {}/{} snaps detected (delays from the peak {:?}), {} missed, {} false alarms pressing, {} retracting",
            s.detected, s.snaps, s.delays, s.missed, s.false_alarms, s.retract_alarms
        );
    }
    (rnn, rate)
}

#[test]
fn the_live_arms_torques_look_like_the_training_data() {
    let cfg = press_config();
    // Retracting gently (0.5 mm/s) until the part is released.
    let r = run(&cfg, 30, 0.0005, 0.005);
    let (rnn, rate) = report("press.toml, retract at 0.5 mm/s", &r);
    assert_eq!(r.parts.len(), 30);
    let touches = r
        .parts
        .iter()
        .filter(|p| p.snap_force.is_infinite())
        .count();
    assert_eq!(rnn.snaps + touches, 30);
    assert!(
        rnn.snaps >= 20 && touches >= 3,
        "{} snaps, {touches} touches",
        rnn.snaps
    );
    assert!(r.parts.iter().filter(|p| p.bump).count() >= 5);
    // Every snap detected in its positive window, at most n_post + 1
    // samples after the peak, and nothing else.
    assert_eq!(rnn.detected, rnn.snaps, "{rnn:?}");
    assert!(
        rnn.delays
            .iter()
            .all(|&d| d >= -(r.n_pre as i64) && d <= r.n_post as i64 + 1),
        "{rnn:?}"
    );
    assert_eq!((rnn.false_alarms, rnn.retract_alarms), (0, 0), "{rnn:?}");
    // The snaps' torques are the paper's: about 1.5 Nm over 8 samples.
    let mut rises: Vec<f64> = r
        .parts
        .iter()
        .filter(|p| p.peak.is_some())
        .map(|p| p.rise)
        .collect();
    rises.sort_by(f64::total_cmp);
    let median = rises[rises.len() / 2];
    assert!((0.8..3.0).contains(&median), "median rise {median} Nm");
    // The torque-rate detector (50 Nm/s) on the same presses: it misses
    // snaps and fires on noise and bumps (the numbers in the notes).
    assert!(rate.missed > 0 && rate.false_alarms > 0, "{rate:?}");
    // A stiff position-controlled arm: the contact changes torques, not motion.
    assert!(r.tool_error < 1e-4, "{}", r.tool_error);
}

#[test]
fn a_fast_retract_from_a_seated_part_looks_like_a_snap_to_the_shipped_model() {
    // The synthetic presses never retract: unloading the seated part (three
    // times the stiffness) at 5 mm/s, with the friction turning over, is a
    // shoulder torque ramp of about 1 Nm within the window.
    let cfg = press_config();
    let r = run(&cfg, 12, 0.005, 0.005);
    let (rnn, _) = report("press.toml, retract at 5 mm/s", &r);
    assert_eq!(rnn.detected, rnn.snaps, "{rnn:?}");
    assert_eq!(rnn.false_alarms, 0, "pressing is clean: {rnn:?}");
    assert!(rnn.retract_alarms >= rnn.snaps / 2, "{rnn:?}");
}
