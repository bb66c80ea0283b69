//! A simulated ABB robot controller speaking EGM joint mode: the pure core,
//! with an explicit clock (the caller passes `now`; nothing here sleeps or
//! reads a clock).
//!
//! Every 4 ms of its own clock ([`Controller::tick`]) the controller steps
//! its servo model and sends an `EgmRobot` (header seqno/tm/DATA, feedback
//! joints and clock, planned joints, motor, EGM and RAPID state); the
//! answers it is handed ([`Controller::receive`]) set the target, the newest
//! answer wins.
//!
//! **Servo model** (per joint, in degrees, one step per cycle of Δt = 4 ms):
//! a fixed transport delay of `delay_cycles` cycles (the target used at
//! cycle k is the newest answer's target at cycle k − d), then a
//! first-order lag of time constant T towards it with the speed reference
//! as feed-forward, `q ← q + α (r + T v − q)`, α = 1 − e^(−Δt/T) (the exact
//! step of dq/dt = (r − q)/T + v for a target held over the cycle), its
//! change per cycle capped at `max_speed_deg_s` · Δt. For a step of the
//! target by S held from cycle j on, the error at cycle j + d + n is
//! S (1 − α)^n while the speed cap does not bind. Defaults: d = 2 (8 ms),
//! T = 20 ms, 250 deg/s.
//!
//! **EGM communication timeout**: while EGM runs, no valid answer for longer
//! than `comm_timeout_ns` (default 1 s, RAPID's `\CommTimeout` default)
//! ends the EGM motion with an error, as a real controller does: EGM state
//! ERROR, RAPID STOPPED (the unhandled communication error stops the
//! program), the arm held where it is; messages keep coming, so the PC sees
//! the state. It runs again only when told ([`Control::RestartEgm`] or a
//! `restart` fault: an operator restarting the program).
//!
//! **Motors off** ([`Control::Motors`] or a `motors-off` fault): the arm
//! stands still, EGM STOPPED, RAPID STOPPED; motors on again restarts both
//! (the simulation plays the operator), from the arm's position.
//!
//! Whenever the EGM motion (re)starts, the target is the arm's position
//! until a new answer arrives: never a jump to an old target.
//!
//! **Held** (a `hold` fault: a co-worker holds the arm): the servo does not
//! step, the arm stands whatever the target; motors stay on, EGM runs,
//! messages go out and answers set the target as usual (`planned` is the
//! target it would follow). After the window it follows the newest target
//! again through the same servo (from where it stood, speed-capped).
//!
//! **The motion's start** is the first used answer with a non-zero speed
//! reference (controller time of that answer's arrival): `motion+` fault
//! windows count from it ([`Window::contains_after`](crate::faults::Window::contains_after)).

use motion::rng::Rng;
use prost::Message;
use shared_types::MAX_JOINTS;

use crate::CYCLE_NS;
use crate::faults::{Fault, FaultKind, FaultSchedule};
use crate::mapping::ROBOT_JOINTS;
use crate::proto::{
    EgmClock, EgmHeader, EgmJoints, EgmMciState, EgmMotorState, EgmRapidCtrlExecState, EgmRobot,
    EgmSensor, MciStateType, MessageType, MotorStateType, RapidCtrlExecStateType,
};

/// Joint values in the controller's units (degrees; mm for a linear axis).
pub type Deg = [f64; MAX_JOINTS];

/// The longest transport delay the servo model takes (cycles).
pub const MAX_DELAY_CYCLES: usize = 32;

/// Servo model parameters (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ServoParams {
    /// Transport delay (cycles of 4 ms), 0..=32.
    pub delay_cycles: u32,
    /// Time constant of the lag (s), > 0.
    pub lag_s: f64,
    /// Speed cap (deg/s per joint), > 0.
    pub max_speed_deg_s: f64,
}

impl Default for ServoParams {
    fn default() -> Self {
        Self {
            delay_cycles: 2,
            lag_s: 0.020,
            max_speed_deg_s: 250.0,
        }
    }
}

impl ServoParams {
    /// α of the lag per 4 ms cycle.
    pub fn alpha(&self) -> f64 {
        1.0 - (-(CYCLE_NS as f64 * 1e-9) / self.lag_s).exp()
    }
}

/// The controller's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    /// Joints (1..=7): up to 6 robot joints, a 7th as external joint 1.
    pub n_joints: usize,
    /// Start position (degrees).
    pub q0_deg: Deg,
    /// The servo model.
    pub servo: ServoParams,
    /// EGM communication timeout (ns).
    pub comm_timeout_ns: u64,
    /// Measurement noise on the feedback (σ, degrees; 0: none).
    pub noise_deg: f64,
    /// Seed of the noise and of the faults' probabilities.
    pub seed: u64,
    /// The first message's seqno.
    pub seqno_start: u32,
    /// Wall clock at controller time 0 (µs since 1970), for `feedBack.time`.
    pub epoch_us: u64,
    /// Scheduled faults.
    pub faults: FaultSchedule,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            n_joints: 7,
            q0_deg: [0.0; MAX_JOINTS],
            servo: ServoParams::default(),
            comm_timeout_ns: 1_000_000_000,
            noise_deg: 0.0,
            seed: 1,
            seqno_start: 0,
            epoch_us: 1_700_000_000_000_000,
            faults: FaultSchedule::default(),
        }
    }
}

/// A bad controller setting.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("egm-robot: {0}")]
pub struct ConfigError(pub String);

impl ControllerConfig {
    /// Checks every setting, naming the bad one.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |s: String| Err(ConfigError(s));
        if !(1..=MAX_JOINTS).contains(&self.n_joints) {
            return bad(format!(
                "joints {} is outside 1..={MAX_JOINTS}",
                self.n_joints
            ));
        }
        if self.servo.delay_cycles as usize > MAX_DELAY_CYCLES {
            return bad(format!(
                "servo delay {} cycles is over {MAX_DELAY_CYCLES}",
                self.servo.delay_cycles
            ));
        }
        if !(self.servo.lag_s.is_finite() && self.servo.lag_s > 0.0) {
            return bad(format!("servo lag {} s must be > 0", self.servo.lag_s));
        }
        if !(self.servo.max_speed_deg_s.is_finite() && self.servo.max_speed_deg_s > 0.0) {
            return bad(format!(
                "servo speed cap {} deg/s must be > 0",
                self.servo.max_speed_deg_s
            ));
        }
        if self.comm_timeout_ns == 0 {
            return bad("EGM communication timeout must be > 0".into());
        }
        if !(self.noise_deg.is_finite() && self.noise_deg >= 0.0) {
            return bad(format!("noise {} deg must be >= 0", self.noise_deg));
        }
        if let Some(i) = (0..self.n_joints).find(|&i| !self.q0_deg[i].is_finite()) {
            return bad(format!("start position of joint {i} is not finite"));
        }
        Ok(())
    }
}

/// A command to the running controller (the control API).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Control {
    /// Motors on (`true`) or off.
    Motors(bool),
    /// Adds a fault to the schedule.
    Inject(Fault),
    /// Removes every scheduled fault.
    ClearFaults,
    /// Restarts a stopped or failed EGM motion.
    RestartEgm,
}

/// Why the EGM motion is not running.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// It runs.
    None,
    /// The communication timeout ended it (EGM ERROR).
    CommTimeout,
    /// Motors off (EGM STOPPED).
    MotorsOff,
}

/// What the controller counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ControllerCounters {
    /// Cycles run.
    pub cycles: u64,
    /// Datagrams handed out to send (copies and foreign ones included).
    pub sent: u64,
    /// Messages not sent (drop).
    pub dropped: u64,
    /// Extra copies sent (duplicate).
    pub duplicated: u64,
    /// Messages swapped with the next (reorder).
    pub reordered: u64,
    /// Messages sent late (delay).
    pub delayed: u64,
    /// Messages damaged (corrupt).
    pub corrupted: u64,
    /// Copies sent from the second socket (foreign).
    pub foreign: u64,
    /// Answers used.
    pub answers: u64,
    /// Answers that did not decode.
    pub answers_malformed: u64,
    /// Answers without enough joints (or non-finite ones): not used.
    pub answers_bad: u64,
    /// Answers ignored (deaf).
    pub answers_ignored: u64,
    /// EGM communication timeouts.
    pub comm_timeouts: u64,
    /// Motors-off transitions.
    pub motors_off: u64,
    /// Cycles skipped after a long stall of the caller.
    pub skipped_cycles: u64,
    /// Cycles the arm was held (hold).
    pub held_cycles: u64,
}

/// A datagram to send now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outgoing {
    /// The bytes.
    pub bytes: Vec<u8>,
    /// Send it from the second ("foreign") socket.
    pub foreign: bool,
}

/// The controller's state for reports and tests.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// Cycles run.
    pub cycle: u64,
    /// Controller time of the last cycle (ns).
    pub t_ns: u64,
    /// Motors on.
    pub motors_on: bool,
    /// EGM state.
    pub mci: MciStateType,
    /// RAPID state.
    pub rapid: RapidCtrlExecStateType,
    /// Why EGM is not running.
    pub stop_reason: StopReason,
    /// The arm's true position (degrees).
    pub q_deg: Deg,
    /// The newest answer's target (degrees).
    pub target_deg: Deg,
    /// The arm is held now (hold).
    pub held: bool,
    /// When the motion started (ns of controller time; see the module
    /// documentation), None before.
    pub motion_start_ns: Option<u64>,
    /// Counters.
    pub counters: ControllerCounters,
}

/// Cycles the caller may fall behind before the controller skips ahead.
const MAX_CATCH_UP: u64 = 25;

#[derive(Debug, Clone)]
struct Pending {
    due_ns: u64,
    order: u64,
    out: Outgoing,
}

/// The simulated controller.
#[derive(Debug, Clone)]
pub struct Controller {
    cfg: ControllerConfig,
    k: u64,
    t_ns: u64,
    q: Deg,
    target: Deg,
    speed: Deg,
    /// Ring of the last targets (and speed refs) for the transport delay.
    line: [(Deg, Deg); MAX_DELAY_CYCLES + 1],
    motors_cmd: bool,
    motors_on: bool,
    mci: MciStateType,
    rapid: RapidCtrlExecStateType,
    stop_reason: StopReason,
    last_answer_ns: u64,
    arm_held: bool,
    motion_start_ns: Option<u64>,
    rng: Rng,
    fault_rng: Rng,
    restart_fired: Vec<bool>,
    held: Option<Outgoing>,
    pending: Vec<Pending>,
    order: u64,
    msg: EgmRobot,
    rx: EgmSensor,
    counters: ControllerCounters,
}

impl Controller {
    /// A controller at rest at its start position, motors on, EGM running,
    /// its clock at 0; the first cycle runs at time 0.
    pub fn new(cfg: ControllerConfig) -> Result<Self, ConfigError> {
        cfg.validate()?;
        let q = cfg.q0_deg;
        let zero = [0.0; MAX_JOINTS];
        Ok(Self {
            k: 0,
            t_ns: 0,
            q,
            target: q,
            speed: zero,
            line: [(q, zero); MAX_DELAY_CYCLES + 1],
            motors_cmd: true,
            motors_on: true,
            mci: MciStateType::MciRunning,
            rapid: RapidCtrlExecStateType::RapidRunning,
            stop_reason: StopReason::None,
            last_answer_ns: 0,
            arm_held: false,
            motion_start_ns: None,
            rng: Rng::new(cfg.seed),
            fault_rng: Rng::new(cfg.seed ^ 0x5EED_FA17),
            restart_fired: vec![false; cfg.faults.faults.len()],
            held: None,
            pending: Vec::new(),
            order: 0,
            msg: EgmRobot::default(),
            rx: EgmSensor::default(),
            counters: ControllerCounters::default(),
            cfg,
        })
    }

    /// The settings.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The state now.
    pub fn status(&self) -> Status {
        Status {
            cycle: self.k,
            t_ns: self.t_ns,
            motors_on: self.motors_on,
            mci: self.mci,
            rapid: self.rapid,
            stop_reason: self.stop_reason,
            q_deg: self.q,
            target_deg: self.target,
            held: self.arm_held,
            motion_start_ns: self.motion_start_ns,
            counters: self.counters,
        }
    }

    /// When [`tick`](Self::tick) has work next (the next cycle or a delayed
    /// datagram), ns of controller time.
    pub fn next_deadline_ns(&self) -> u64 {
        let next_cycle = self.k * CYCLE_NS;
        self.pending
            .iter()
            .map(|p| p.due_ns)
            .min()
            .map_or(next_cycle, |d| d.min(next_cycle))
    }

    /// Applies a control command at `now_ns`.
    pub fn control(&mut self, now_ns: u64, c: Control) {
        match c {
            Control::Motors(on) => self.motors_cmd = on,
            Control::Inject(f) => {
                self.cfg.faults.faults.push(f);
                self.restart_fired.push(false);
            }
            Control::ClearFaults => {
                self.cfg.faults.faults.clear();
                self.restart_fired.clear();
            }
            Control::RestartEgm => self.restart_egm(now_ns),
        }
    }

    fn active(&mut self, t_ns: u64, k: u64, pred: impl Fn(&FaultKind) -> bool) -> Option<Fault> {
        let mut hit = None;
        for f in &self.cfg.faults.faults {
            if pred(&f.kind) && f.window.contains_after(t_ns, k, self.motion_start_ns) {
                let p = f.probability;
                if p >= 1.0 || self.fault_rng.uniform() < p {
                    hit = Some(*f);
                }
            }
        }
        hit
    }

    fn restart_egm(&mut self, now_ns: u64) {
        if self.motors_on && self.mci != MciStateType::MciRunning {
            self.mci = MciStateType::MciRunning;
            self.rapid = RapidCtrlExecStateType::RapidRunning;
            self.stop_reason = StopReason::None;
            self.last_answer_ns = now_ns;
            self.target = self.q;
            self.speed = [0.0; MAX_JOINTS];
            self.line = [(self.q, [0.0; MAX_JOINTS]); MAX_DELAY_CYCLES + 1];
        }
    }

    /// Hands the controller an answer that arrived at `now_ns`.
    pub fn receive(&mut self, now_ns: u64, bytes: &[u8]) {
        if self
            .active(now_ns, self.k, |k| *k == FaultKind::Deaf)
            .is_some()
        {
            self.counters.answers_ignored += 1;
            return;
        }
        if crate::proto::decode_reusing(&mut self.rx, bytes).is_err() {
            self.counters.answers_malformed += 1;
            return;
        }
        let n = self.cfg.n_joints;
        let nr = n.min(ROBOT_JOINTS);
        let ne = n - nr;
        let planned = self.rx.planned.as_ref();
        let j = planned
            .and_then(|p| p.joints.as_ref())
            .map_or(&[][..], |j| &j.joints[..]);
        let e = planned
            .and_then(|p| p.external_joints.as_ref())
            .map_or(&[][..], |j| &j.joints[..]);
        if j.len() < nr || e.len() < ne || j.iter().chain(e).any(|v| !v.is_finite()) {
            self.counters.answers_bad += 1;
            return;
        }
        let sr = self.rx.speed_ref.as_ref();
        let sj = sr
            .and_then(|s| s.joints.as_ref())
            .map_or(&[][..], |j| &j.joints[..]);
        let se = sr
            .and_then(|s| s.external_joints.as_ref())
            .map_or(&[][..], |j| &j.joints[..]);
        let speed_ok =
            sj.len() >= nr && se.len() >= ne && sj.iter().chain(se).all(|v| v.is_finite());
        self.counters.answers += 1;
        self.last_answer_ns = now_ns;
        if self.mci != MciStateType::MciRunning {
            return; // a stopped EGM motion takes no targets
        }
        for i in 0..n {
            self.target[i] = if i < nr { j[i] } else { e[i - nr] };
            self.speed[i] = match (speed_ok, i < nr) {
                (false, _) => 0.0,
                (true, true) => sj[i],
                (true, false) => se[i - nr],
            };
        }
        if self.motion_start_ns.is_none() && self.speed[..n].iter().any(|v| *v != 0.0) {
            self.motion_start_ns = Some(now_ns);
        }
    }

    /// Runs every cycle due by `now_ns` and appends the datagrams due to
    /// `out`, in the order to send them.
    pub fn tick(&mut self, now_ns: u64, out: &mut Vec<Outgoing>) {
        let due_cycles = (now_ns / CYCLE_NS + 1).saturating_sub(self.k);
        if due_cycles > MAX_CATCH_UP {
            let skip = due_cycles - 1;
            self.counters.skipped_cycles += skip;
            self.k += skip;
        }
        while self.k * CYCLE_NS <= now_ns {
            self.cycle();
        }
        // release the delayed datagrams that are due, oldest first
        self.pending.sort_by_key(|p| (p.due_ns, p.order));
        let n_due = self
            .pending
            .iter()
            .take_while(|p| p.due_ns <= now_ns)
            .count();
        out.extend(self.pending.drain(..n_due).map(|p| p.out));
    }

    fn cycle(&mut self) {
        let k = self.k;
        let t = k * CYCLE_NS;
        self.t_ns = t;
        self.k += 1;
        self.counters.cycles += 1;
        // restart events (once, at their window's first cycle)
        for i in 0..self.cfg.faults.faults.len() {
            let f = self.cfg.faults.faults[i];
            if f.kind == FaultKind::Restart
                && f.window.contains_after(t, k, self.motion_start_ns)
                && !self.restart_fired[i]
            {
                self.restart_fired[i] = true;
                self.restart_egm(t);
            }
        }
        // motors
        let motors = self.motors_cmd && self.active(t, k, |k| *k == FaultKind::MotorsOff).is_none();
        if motors != self.motors_on {
            self.motors_on = motors;
            if !motors {
                self.counters.motors_off += 1;
                if self.mci == MciStateType::MciRunning {
                    self.mci = MciStateType::MciStopped;
                    self.rapid = RapidCtrlExecStateType::RapidStopped;
                    self.stop_reason = StopReason::MotorsOff;
                }
            } else if self.stop_reason == StopReason::MotorsOff {
                self.mci = MciStateType::MciStopped; // so that restart applies
                self.restart_egm(t);
            }
        }
        // the EGM communication timeout
        if self.mci == MciStateType::MciRunning
            && t.saturating_sub(self.last_answer_ns) > self.cfg.comm_timeout_ns
        {
            self.mci = MciStateType::MciError;
            self.rapid = RapidCtrlExecStateType::RapidStopped;
            self.stop_reason = StopReason::CommTimeout;
            self.counters.comm_timeouts += 1;
        }
        // the servo
        let n = self.cfg.n_joints;
        let d = self.cfg.servo.delay_cycles as usize;
        let slot = (k as usize) % (MAX_DELAY_CYCLES + 1);
        let running = self.motors_on && self.mci == MciStateType::MciRunning;
        if running {
            self.line[slot] = (self.target, self.speed);
        } else {
            self.line[slot] = (self.q, [0.0; MAX_JOINTS]);
        }
        let (r, v) = self.line[(slot + MAX_DELAY_CYCLES + 1 - d) % (MAX_DELAY_CYCLES + 1)];
        self.arm_held = running && self.active(t, k, |k| *k == FaultKind::Hold).is_some();
        if self.arm_held {
            self.counters.held_cycles += 1;
        } else if running {
            let alpha = self.cfg.servo.alpha();
            let lag = self.cfg.servo.lag_s;
            let cap = self.cfg.servo.max_speed_deg_s * CYCLE_NS as f64 * 1e-9;
            for i in 0..n {
                let step = alpha * (r[i] + lag * v[i] - self.q[i]);
                self.q[i] += step.clamp(-cap, cap);
            }
        }
        self.build_message(k, t, &r);
        let bytes = self.msg.encode_to_vec();
        self.send(t, k, bytes);
    }

    fn build_message(&mut self, k: u64, t: u64, planned: &Deg) {
        let n = self.cfg.n_joints;
        let nr = n.min(ROBOT_JOINTS);
        let mut measured = self.q;
        if self.cfg.noise_deg > 0.0 {
            for m in measured[..n].iter_mut() {
                *m += self.cfg.noise_deg * self.rng.normal();
            }
        }
        let wall_us = self.cfg.epoch_us + t / 1000;
        let fill = |dst: &mut Option<EgmJoints>, src: &[f64]| {
            let j = dst.get_or_insert_with(Default::default);
            j.joints.clear();
            j.joints.extend_from_slice(src);
        };
        let m = &mut self.msg;
        m.header = Some(EgmHeader {
            seqno: Some(self.cfg.seqno_start.wrapping_add(k as u32)),
            tm: Some((t / 1_000_000) as u32),
            mtype: Some(MessageType::MsgtypeData as i32),
        });
        let fb = m.feed_back.get_or_insert_with(Default::default);
        fill(&mut fb.joints, &measured[..nr]);
        if n > nr {
            fill(&mut fb.external_joints, &measured[nr..n]);
        }
        fb.time = Some(EgmClock {
            sec: wall_us / 1_000_000,
            usec: wall_us % 1_000_000,
        });
        let pl = m.planned.get_or_insert_with(Default::default);
        fill(&mut pl.joints, &planned[..nr]);
        if n > nr {
            fill(&mut pl.external_joints, &planned[nr..n]);
        }
        pl.time = fb.time.clone();
        m.motor_state = Some(EgmMotorState {
            state: if self.motors_on {
                MotorStateType::MotorsOn
            } else {
                MotorStateType::MotorsOff
            } as i32,
        });
        m.mci_state = Some(EgmMciState {
            state: self.mci as i32,
        });
        m.rapid_exec_state = Some(EgmRapidCtrlExecState {
            state: self.rapid as i32,
        });
        m.mci_convergence_met = Some((0..n).all(|i| (planned[i] - self.q[i]).abs() < 0.1));
    }

    fn push(&mut self, due_ns: u64, out: Outgoing) {
        self.order += 1;
        self.pending.push(Pending {
            due_ns,
            order: self.order,
            out,
        });
    }

    fn send(&mut self, t: u64, k: u64, mut bytes: Vec<u8>) {
        if self.active(t, k, |k| *k == FaultKind::Drop).is_some() {
            self.counters.dropped += 1;
            // a held message still goes out after the next one that is sent
            return;
        }
        if self.active(t, k, |k| *k == FaultKind::Corrupt).is_some() {
            bytes[0] = 0x0F; // field 1, wire type 7: no decoder takes it
            self.counters.corrupted += 1;
        }
        let mut due = t;
        if let Some(Fault {
            kind: FaultKind::Delay(d),
            ..
        }) = self.active(t, k, |k| matches!(k, FaultKind::Delay(_)))
        {
            due = t + d;
            self.counters.delayed += 1;
        }
        let copies = match self.active(t, k, |k| matches!(k, FaultKind::Duplicate(_))) {
            Some(Fault {
                kind: FaultKind::Duplicate(c),
                ..
            }) => c,
            _ => 0,
        };
        let foreign = self.active(t, k, |k| *k == FaultKind::Foreign).is_some();
        let reorder =
            self.held.is_none() && self.active(t, k, |k| *k == FaultKind::Reorder).is_some();
        let msg = Outgoing {
            bytes,
            foreign: false,
        };
        if foreign {
            self.counters.foreign += 1;
            self.counters.sent += 1;
            let copy = Outgoing {
                bytes: msg.bytes.clone(),
                foreign: true,
            };
            self.push(due, copy);
        }
        for _ in 0..copies {
            self.counters.duplicated += 1;
            self.counters.sent += 1;
            self.push(due, msg.clone());
        }
        if reorder {
            self.counters.reordered += 1;
            self.held = Some(msg);
            return;
        }
        self.counters.sent += 1;
        self.push(due, msg);
        if let Some(h) = self.held.take() {
            self.counters.sent += 1;
            self.push(due, h);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faults::Window;
    use crate::mapping::{AxisMap, SensorEncoder, SeventhAxis};

    const MS: u64 = 1_000_000;

    fn decode(o: &Outgoing) -> EgmRobot {
        EgmRobot::decode(o.bytes.as_slice()).unwrap()
    }
    fn seqno(o: &Outgoing) -> u32 {
        decode(o).header.unwrap().seqno.unwrap()
    }
    fn fb(o: &Outgoing) -> Vec<f64> {
        let r = decode(o);
        let f = r.feed_back.unwrap();
        let mut v = f.joints.unwrap().joints;
        v.extend(f.external_joints.map(|e| e.joints).unwrap_or_default());
        v
    }

    /// Answers every cycle with `target` (degrees → the encoder's radians).
    fn answer(c: &mut Controller, now: u64, enc: &mut SensorEncoder, target_deg: &Deg) {
        let q = target_deg.map(f64::to_radians);
        let b = enc.encode((now / MS) as u32, &q, None).unwrap().to_vec();
        c.receive(now, &b);
    }

    fn setup(faults: &str, n: usize) -> (Controller, SensorEncoder) {
        let cfg = ControllerConfig {
            n_joints: n,
            faults: FaultSchedule::parse(faults).unwrap(),
            ..Default::default()
        };
        let enc = SensorEncoder::new(AxisMap::new(n, SeventhAxis::Rotational).unwrap(), 0);
        (Controller::new(cfg).unwrap(), enc)
    }

    #[test]
    fn sends_one_egm_robot_per_4ms_with_seqno_tm_and_states() {
        let (mut c, _) = setup("", 7);
        let mut out = Vec::new();
        c.tick(0, &mut out);
        assert_eq!(out.len(), 1);
        c.tick(3 * MS, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(c.next_deadline_ns(), 4 * MS);
        c.tick(40 * MS, &mut out);
        assert_eq!(out.len(), 11);
        for (i, o) in out.iter().enumerate() {
            let r = decode(o);
            let h = r.header.unwrap();
            assert_eq!(h.seqno, Some(i as u32));
            assert_eq!(h.tm, Some(4 * i as u32));
            assert_eq!(h.mtype, Some(MessageType::MsgtypeData as i32));
            assert_eq!(
                r.motor_state.unwrap().state,
                MotorStateType::MotorsOn as i32
            );
            assert_eq!(r.mci_state.unwrap().state, MciStateType::MciRunning as i32);
            let f = r.feed_back.unwrap();
            assert_eq!(f.joints.unwrap().joints.len(), 6);
            assert_eq!(f.external_joints.unwrap().joints.len(), 1);
            let clk = f.time.unwrap();
            assert_eq!(
                clk.sec * 1_000_000 + clk.usec,
                1_700_000_000_000_000 + 4000 * i as u64
            );
        }
    }

    #[test]
    fn the_servo_follows_a_step_with_delay_and_lag_exactly() {
        let (mut c, mut enc) = setup("", 2);
        let p = c.config().servo;
        let alpha = p.alpha();
        let mut out = Vec::new();
        let mut target = [0.0; MAX_JOINTS];
        target[0] = 5.0; // α·5 = 0.91 deg per cycle: under the 1 deg cap
        target[1] = -2.0;
        // the answer to message 0 arrives before cycle 1: the step enters at cycle 1
        c.tick(0, &mut out);
        answer(&mut c, MS, &mut enc, &target);
        for k in 1..60u64 {
            c.tick(k * 4 * MS, &mut out);
            answer(&mut c, k * 4 * MS + MS, &mut enc, &target);
        }
        // message k reports q after cycle k; the step acts from cycle 1 + d
        let d = u64::from(p.delay_cycles);
        assert_eq!(out.len(), 60);
        for (k, o) in out.iter().enumerate() {
            let n = (k as u64).saturating_sub(d); // lag steps done by cycle k
            let left = (1.0 - alpha).powi(n as i32);
            let q = fb(o);
            assert!((q[0] - 5.0 * (1.0 - left)).abs() < 1e-9, "k {k}: {}", q[0]);
            assert!((q[1] + 2.0 * (1.0 - left)).abs() < 1e-9, "k {k}: {}", q[1]);
            if k as u64 <= d {
                assert_eq!(q[0], 0.0, "k {k}: the transport delay holds");
            }
            // planned: the target the servo follows now
            let pl = decode(o).planned.unwrap().joints.unwrap().joints;
            assert_eq!(pl[0], if k as u64 > d { 5.0 } else { 0.0 }, "k {k}");
        }
    }

    #[test]
    fn the_speed_cap_bounds_each_step() {
        let (mut c, mut enc) = setup("", 1);
        let mut out = Vec::new();
        let mut target = [0.0; MAX_JOINTS];
        target[0] = 90.0;
        for k in 0..20u64 {
            c.tick(k * 4 * MS, &mut out);
            answer(&mut c, k * 4 * MS + MS, &mut enc, &target);
        }
        let cap = 250.0 * 0.004;
        let qs: Vec<f64> = out.iter().map(|o| fb(o)[0]).collect();
        for w in qs.windows(2) {
            assert!(w[1] - w[0] <= cap + 1e-12);
        }
        assert!((qs[19] - 17.0 * cap).abs() < 1e-9, "{}", qs[19]); // capped since cycle 3
    }

    #[test]
    fn silence_from_the_pc_ends_egm_with_a_timeout_and_holds_the_arm() {
        let (mut c, mut enc) = setup("", 1);
        let mut out = Vec::new();
        let mut target = [0.0; MAX_JOINTS];
        target[0] = 1.0;
        for k in 0..50u64 {
            c.tick(k * 4 * MS, &mut out);
            answer(&mut c, k * 4 * MS + MS, &mut enc, &target);
        }
        let last_answer = 49 * 4 * MS + MS;
        target[0] = 50.0; // never sent
        out.clear();
        let mut k = 50;
        while k * 4 * MS <= last_answer + 1000 * MS {
            c.tick(k * 4 * MS, &mut out);
            k += 1;
        }
        assert_eq!(c.status().mci, MciStateType::MciRunning);
        c.tick(k * 4 * MS, &mut out);
        let s = c.status();
        assert_eq!(s.mci, MciStateType::MciError);
        assert_eq!(s.rapid, RapidCtrlExecStateType::RapidStopped);
        assert_eq!(s.stop_reason, StopReason::CommTimeout);
        assert_eq!(s.counters.comm_timeouts, 1);
        let r = decode(out.last().unwrap());
        assert_eq!(r.mci_state.unwrap().state, MciStateType::MciError as i32);
        // the arm stays; answers now do not move it
        let q = s.q_deg[0];
        for j in k + 1..k + 30 {
            answer(&mut c, j * 4 * MS - MS, &mut enc, &target);
            c.tick(j * 4 * MS, &mut out);
        }
        assert_eq!(c.status().q_deg[0], q);
        assert_eq!(c.status().mci, MciStateType::MciError);
        // restart: from the arm's position, then it follows again
        c.control((k + 30) * 4 * MS, Control::RestartEgm);
        assert_eq!(c.status().mci, MciStateType::MciRunning);
        assert_eq!(c.status().target_deg[0], q);
        for j in k + 30..k + 200 {
            c.tick(j * 4 * MS, &mut out);
            answer(&mut c, j * 4 * MS + MS, &mut enc, &target);
        }
        assert!((c.status().q_deg[0] - 50.0).abs() < 1e-3);
    }

    #[test]
    fn motors_off_stops_egm_and_motors_on_resumes_from_where_it_stood() {
        let (mut c, mut enc) = setup("motors-off@100ms..200ms", 1);
        let mut out = Vec::new();
        let mut target = [0.0; MAX_JOINTS];
        target[0] = 20.0;
        let mut states = Vec::new();
        for k in 0..100u64 {
            c.tick(k * 4 * MS, &mut out);
            answer(&mut c, k * 4 * MS + MS, &mut enc, &target);
            states.push(c.status());
        }
        let at = |ms: u64| states[(ms / 4) as usize];
        assert!(at(96).motors_on && at(96).mci == MciStateType::MciRunning);
        let off = at(100);
        assert!(!off.motors_on);
        assert_eq!(off.mci, MciStateType::MciStopped);
        assert_eq!(off.rapid, RapidCtrlExecStateType::RapidStopped);
        assert_eq!(at(196).q_deg, off.q_deg, "the arm stands on its brakes");
        let on = at(200);
        assert!(on.motors_on && on.mci == MciStateType::MciRunning);
        assert_eq!(on.q_deg, off.q_deg, "no jump at motors on");
        assert!((at(396).q_deg[0] - 20.0).abs() < 0.01);
        assert_eq!(on.counters.motors_off, 1);
        // the control API does the same
        c.control(400 * MS, Control::Motors(false));
        c.tick(400 * MS, &mut out);
        assert!(!c.status().motors_on);
        let r = decode(out.last().unwrap());
        assert_eq!(
            r.motor_state.unwrap().state,
            MotorStateType::MotorsOff as i32
        );
        c.control(404 * MS, Control::Motors(true));
        c.tick(404 * MS, &mut out);
        assert_eq!(c.status().mci, MciStateType::MciRunning);
    }

    #[test]
    fn hold_keeps_the_arm_still_from_the_motion_start_and_then_it_follows_again() {
        // The motion starts with the first answer with a speed reference:
        // answers at rest (speed 0) until 100 ms, then a ramp at 10 deg/s.
        let (mut c, mut enc) = setup("hold@motion+200ms..300ms", 1);
        let mut out = Vec::new();
        let mut states = Vec::new();
        for k in 0..200u64 {
            let t = k * 4 * MS;
            c.tick(t, &mut out);
            states.push(c.status());
            let now = t + MS;
            let (q, v): (f64, f64) = if now < 100 * MS {
                (0.0, 0.0)
            } else {
                ((now - 100 * MS) as f64 * 1e-9 * 10.0, 10.0)
            };
            let mut qr = [0.0; MAX_JOINTS];
            let mut vr = [0.0; MAX_JOINTS];
            qr[0] = q.to_radians();
            vr[0] = v.to_radians();
            let b = enc
                .encode((now / MS) as u32, &qr, Some(&vr))
                .unwrap()
                .to_vec();
            c.receive(now, &b);
        }
        let at = |ms: u64| states[(ms / 4) as usize];
        // the first answer with speed arrived at 101 ms (answer to cycle 25)
        assert_eq!(c.status().motion_start_ns, Some(101 * MS));
        assert!(at(100).motion_start_ns.is_none());
        // held from 301 ms on: the first cycle at or after 301 ms is 304 ms
        assert!(!at(300).held && at(300).q_deg[0] > at(296).q_deg[0]);
        for ms in (304..400).step_by(4) {
            let s = at(ms);
            assert!(s.held, "{ms} ms");
            assert_eq!(s.q_deg[0], at(300).q_deg[0], "{ms} ms: the arm stands");
            assert!(s.motors_on && s.mci == MciStateType::MciRunning);
        }
        assert!(
            at(396).target_deg[0] > at(304).target_deg[0] + 0.8,
            "the answers go on"
        );
        // released at 404 ms: it moves again, and catches up with the ramp
        let after = at(404);
        assert!(!after.held && after.q_deg[0] > at(400).q_deg[0]);
        let late = at(796);
        assert!(
            (late.q_deg[0] - late.target_deg[0]).abs() < 0.2,
            "{} vs {}",
            late.q_deg[0],
            late.target_deg[0]
        );
        assert_eq!(late.counters.held_cycles, 25);
        let r = decode(out.last().unwrap());
        assert_eq!(r.mci_state.unwrap().state, MciStateType::MciRunning as i32);
    }

    #[test]
    fn hold_in_controller_time_holds_without_any_motion() {
        let (mut c, mut enc) = setup("hold@0s..1s", 1);
        let mut out = Vec::new();
        let mut target = [0.0; MAX_JOINTS];
        target[0] = 10.0;
        for k in 0..300u64 {
            c.tick(k * 4 * MS, &mut out);
            if k == 249 {
                assert_eq!(c.status().q_deg[0], 0.0, "held for 1 s");
            }
            answer(&mut c, k * 4 * MS + MS, &mut enc, &target);
        }
        assert!(c.status().q_deg[0] > 9.0, "{}", c.status().q_deg[0]);
        assert_eq!(c.status().counters.held_cycles, 250);
        assert_eq!(c.status().motion_start_ns, None, "position answers alone");
    }

    fn seqnos(faults: &str, until_ms: u64) -> (Vec<(u32, bool)>, Controller) {
        let (mut c, mut enc) = setup(faults, 1);
        let mut out = Vec::new();
        let mut got = Vec::new();
        for t in 0..=until_ms {
            c.tick(t * MS, &mut out);
            for o in out.drain(..) {
                let s = EgmRobot::decode(o.bytes.as_slice())
                    .ok()
                    .and_then(|r| r.header)
                    .and_then(|h| h.seqno)
                    .unwrap_or(u32::MAX);
                got.push((s, o.foreign));
            }
            if t % 4 == 1 {
                answer(&mut c, t * MS, &mut enc, &[0.0; MAX_JOINTS]);
            }
        }
        (got, c)
    }

    #[test]
    fn each_datagram_fault_changes_what_goes_out() {
        let plain = |v: &[(u32, bool)]| v.iter().map(|x| x.0).collect::<Vec<_>>();
        let (g, c) = seqnos("drop@#2+2", 24);
        assert_eq!(plain(&g), vec![0, 1, 4, 5, 6]);
        assert_eq!(c.status().counters.dropped, 2);
        let (g, c) = seqnos("dup=2@#1", 12);
        assert_eq!(plain(&g), vec![0, 1, 1, 1, 2, 3]);
        assert_eq!(c.status().counters.duplicated, 2);
        let (g, c) = seqnos("reorder@#1..#5", 24);
        assert_eq!(plain(&g), vec![0, 2, 1, 4, 3, 5, 6]);
        assert_eq!(c.status().counters.reordered, 2);
        let (g, c) = seqnos("corrupt@#2", 12);
        assert_eq!(plain(&g), vec![0, 1, u32::MAX, 3]);
        assert_eq!(c.status().counters.corrupted, 1);
        let (g, _) = seqnos("delay=10ms@#1", 20);
        assert_eq!(plain(&g), vec![0, 2, 3, 1, 4, 5]);
        let (g, c) = seqnos("foreign@#1", 8);
        assert_eq!(g, vec![(0, false), (1, true), (1, false), (2, false)]);
        assert_eq!(c.status().counters.foreign, 1);
        // by time: 8 ms ≤ t < 16 ms is messages 2 and 3
        let (g, _) = seqnos("drop@8ms..16ms", 20);
        assert_eq!(plain(&g), vec![0, 1, 4, 5]);
    }

    #[test]
    fn probabilistic_faults_are_deterministic_for_a_seed() {
        let (a, ca) = seqnos("drop~0.3@#0..#200", 800);
        let (b, _) = seqnos("drop~0.3@#0..#200", 800);
        assert_eq!(a, b);
        let dropped = ca.status().counters.dropped;
        assert!((35..=85).contains(&dropped), "{dropped} of 200 at p = 0.3");
    }

    #[test]
    fn deaf_makes_the_timeout_and_restart_clears_it() {
        let cfg = ControllerConfig {
            n_joints: 1,
            comm_timeout_ns: 100 * MS,
            faults: FaultSchedule::parse("deaf@100ms..400ms, restart@500ms").unwrap(),
            ..Default::default()
        };
        let mut c = Controller::new(cfg).unwrap();
        let mut enc = SensorEncoder::new(AxisMap::new(1, SeventhAxis::Rotational).unwrap(), 0);
        let mut out = Vec::new();
        let mut mci = Vec::new();
        for k in 0..150u64 {
            c.tick(k * 4 * MS, &mut out);
            answer(&mut c, k * 4 * MS + MS, &mut enc, &[0.0; MAX_JOINTS]);
            mci.push(c.status().mci);
        }
        assert_eq!(mci[(196 / 4) as usize], MciStateType::MciRunning);
        assert_eq!(mci[(208 / 4) as usize], MciStateType::MciError);
        assert_eq!(mci[(496 / 4) as usize], MciStateType::MciError);
        assert_eq!(mci[(500 / 4) as usize], MciStateType::MciRunning);
        assert_eq!(c.status().counters.comm_timeouts, 1);
        assert!(c.status().counters.answers_ignored >= 74);
    }

    #[test]
    fn bad_answers_are_counted_and_not_used() {
        let (mut c, _) = setup("", 7);
        c.receive(0, &[0x0F, 0x00]);
        let mut enc6 = SensorEncoder::new(AxisMap::new(6, SeventhAxis::Rotational).unwrap(), 0);
        let b = enc6.encode(0, &[1.0; MAX_JOINTS], None).unwrap().to_vec();
        c.receive(0, &b); // 6 joints for a 7-joint arm
        let s = c.status();
        assert_eq!(
            (s.counters.answers_malformed, s.counters.answers_bad),
            (1, 1)
        );
        assert_eq!(s.target_deg, [0.0; MAX_JOINTS]);
        let cfg = ControllerConfig {
            n_joints: 8,
            ..Default::default()
        };
        assert!(
            Controller::new(cfg)
                .unwrap_err()
                .to_string()
                .contains("joints 8")
        );
    }

    #[test]
    fn the_control_api_injects_and_clears_faults() {
        let (mut c, _) = setup("", 1);
        let mut out = Vec::new();
        c.tick(0, &mut out);
        c.control(
            0,
            Control::Inject(Fault {
                kind: FaultKind::Drop,
                window: Window::Count { from: 1, until: 3 },
                probability: 1.0,
            }),
        );
        c.tick(8 * MS, &mut out);
        assert_eq!(out.len(), 1);
        c.control(8 * MS, Control::ClearFaults);
        c.tick(12 * MS, &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!(seqno(&out[1]), 3);
    }

    #[test]
    fn measurement_noise_is_seeded_and_only_on_the_feedback() {
        let run = |seed: u64| {
            let cfg = ControllerConfig {
                n_joints: 2,
                noise_deg: 0.5,
                seed,
                ..Default::default()
            };
            let mut c = Controller::new(cfg).unwrap();
            let mut out = Vec::new();
            for k in 0..2000 {
                c.tick(k * CYCLE_NS, &mut out);
            }
            (out, c.status().q_deg)
        };
        let (a, qa) = run(7);
        let (b, _) = run(7);
        let (other, _) = run(8);
        assert_eq!(a, b, "same seed, same datagrams");
        assert_ne!(a, other);
        assert_eq!(qa, [0.0; MAX_JOINTS], "the true position has no noise");
        let v: Vec<f64> = a.iter().map(|o| fb(o)[0]).collect();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let sd = (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
        assert!(
            mean.abs() < 0.05 && (sd - 0.5).abs() < 0.05,
            "mean {mean}, sd {sd}"
        );
        let pl = decode(&a[5]).planned.unwrap().joints.unwrap().joints;
        assert_eq!(pl, vec![0.0, 0.0], "the planned position has none");
    }

    #[test]
    fn a_long_stall_of_the_caller_skips_cycles() {
        let (mut c, _) = setup("", 1);
        let mut out = Vec::new();
        c.tick(0, &mut out);
        c.tick(1000 * MS, &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!(seqno(&out[1]), 250);
        assert_eq!(c.status().counters.skipped_cycles, 249);
    }
}
