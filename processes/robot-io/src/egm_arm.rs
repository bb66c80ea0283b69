//! The ABB EGM backend (`robot.backend = "egm"`, issue 11): robot-io's end
//! of Externally Guided Motion over UDP, behind the seam of
//! [`crate::backend`] (notes §35, §36).
//!
//! The robot's `EgmRobot` datagrams are the clock ([`ClockSource::Robot`]):
//! [`RobotBackend::read`] waits for the next one (no spinning) through
//! `egm::sensor::Endpoint`, which ignores other senders, drops malformed,
//! duplicated and older datagrams (counted, never applied out of order) and
//! maps the newest to radians. [`RobotBackend::write`] integrates the cell's
//! acceleration command into the position and speed reference EGM guides
//! by (`egm::mapping::Integrator`) and answers the sender at once, without
//! waiting. While the robot does not follow (motors off, EGM stopped) or
//! the cell stands, the answer is a hold of where the robot is: never a
//! jump. Silence for longer than `robot.egm.timeout_ms` is a fault.

use std::net::{IpAddr, SocketAddr};

use egm::link::{Health, LinkConfig, PeerFilter};
use egm::mapping::{AxisMap, ControllerMode, Integrator, SeventhAxis};
use egm::sensor::{Endpoint, EndpointConfig};
use runtime::config::{CellConfig, RobotSection};
use runtime::stats::Histogram;
use shared_types::{Joints, MAX_JOINTS, Percentiles};

use crate::backend::{
    BackendCounters, BackendError, BackendMode, ClockSource, Command, JointLimits, Read,
    RobotBackend,
};

/// Velocities are differences over gaps up to this (µs); longer gaps give 0.
const MAX_GAP_US: u64 = 20_000;

/// The longest trail of a following robot behind its reference, as time at
/// the reference's speed (s): the simulated controller's is 12 ms (2 cycles'
/// delay + a cycle), a real controller's a few tens of ms.
const MAX_TRAIL_S: f64 = 0.05;

/// Plus this much at any speed (rad or m).
const TRAIL_BAND: f64 = 0.01;

/// The EGM robot.
pub struct EgmArm {
    cfg: EndpointConfig,
    ep: Option<Endpoint>,
    limits: JointLimits,
    q: Joints,
    qd: Joints,
    tau: Joints,
    time: f64,
    mode: BackendMode,
    reference: Option<Integrator>,
    active: bool,
    /// Arrival → answer sent, per answer.
    answer_latency: Histogram,
    answer_errors: u64,
    silence_detected_after_max_ns: u64,
    /// The silence now is counted (once per silent stretch).
    silent: bool,
    /// Silences declared a fault.
    silences: u64,
    /// Applied messages superseded by a newer one of the same read.
    superseded: u64,
    /// A state came since the backend was activated: silence before the
    /// first one is a robot not started yet (not following), not a fault.
    connected: bool,
    /// The newest state is not answered yet: one answer per robot message
    /// (a cycle without one sends nothing).
    unanswered: bool,
}

impl EgmArm {
    /// The EGM robot of a (validated) cell config's `[robot.egm]`.
    pub fn from_config(cfg: &CellConfig) -> Result<Self, String> {
        let r = &cfg.robot;
        let e = r
            .egm
            .as_ref()
            .ok_or("config key 'robot.egm': backend egm needs a [robot.egm] table")?;
        let ip: IpAddr = e.address.parse().map_err(|_| {
            format!(
                "config key 'robot.egm.address': '{}' is not an IP address",
                e.address
            )
        })?;
        let peer = match &e.controller {
            None => PeerFilter::Any,
            Some(c) => PeerFilter::Ip(c.parse().map_err(|_| {
                format!("config key 'robot.egm.controller': '{c}' is not an IP address")
            })?),
        };
        let n = r.joints;
        let axes = AxisMap::new(n as usize, SeventhAxis::Rotational)
            .map_err(|e| format!("config key 'robot.joints': {e}"))?;
        let silence_timeout_ns = u64::from(e.timeout_ms) * 1_000_000;
        let (position_min, position_max) = r.position_limits();
        Ok(Self {
            cfg: EndpointConfig {
                bind: SocketAddr::new(ip, e.port),
                link: LinkConfig {
                    peer,
                    silence_timeout_ns,
                },
                axes,
                max_gap_us: MAX_GAP_US,
            },
            ep: None,
            limits: JointLimits {
                n: n as usize,
                max_velocity: RobotSection::per_joint(&r.max_velocity, n),
                max_acceleration: RobotSection::per_joint(&r.max_acceleration, n),
                position_min,
                position_max,
            },
            q: [0.0; MAX_JOINTS],
            qd: [0.0; MAX_JOINTS],
            tau: [0.0; MAX_JOINTS],
            time: 0.0,
            mode: BackendMode::NotFollowing,
            reference: None,
            active: false,
            answer_latency: Histogram::new(),
            answer_errors: 0,
            silence_detected_after_max_ns: 0,
            silent: false,
            silences: 0,
            superseded: 0,
            connected: false,
            unanswered: false,
        })
    }

    /// Where it listens (after configure).
    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.ep.as_ref().and_then(|e| e.local_addr().ok())
    }
}

fn backend_mode(m: ControllerMode) -> BackendMode {
    match m {
        ControllerMode::Running => BackendMode::Ready,
        ControllerMode::MotorsOff => BackendMode::MotorsOff,
        ControllerMode::Idle | ControllerMode::Stopped | ControllerMode::Error => {
            BackendMode::NotFollowing
        }
    }
}

impl RobotBackend for EgmArm {
    fn name(&self) -> &'static str {
        "egm"
    }

    fn clock(&self) -> ClockSource {
        ClockSource::Robot
    }

    fn measures_torque(&self) -> bool {
        false
    }

    fn on_configure(&mut self) -> Result<(), BackendError> {
        if self.ep.is_some() {
            // Configured again after an error: the socket stays bound (the
            // robot goes on sending to this port); activation restarts
            // the link.
            return Ok(());
        }
        let ep = Endpoint::bind(self.cfg).map_err(|e| {
            BackendError(format!(
                "config key 'robot.egm': cannot listen for EGM on {}: {e}",
                self.cfg.bind
            ))
        })?;
        self.ep = Some(ep);
        Ok(())
    }

    fn on_activate(&mut self) -> Result<(), BackendError> {
        if let Some(ep) = self.ep.as_mut() {
            ep.restart(runtime::clock::monotonic_ns());
        }
        // (`connected` stays: the socket is kept across a recovery, and a
        // robot that falls silent again right after one is a fault again.)
        self.active = true;
        Ok(())
    }

    fn on_deactivate(&mut self) -> Result<(), BackendError> {
        self.active = false;
        if let Some(r) = self.reference.as_mut() {
            r.hold();
        }
        Ok(())
    }

    fn on_error(&mut self) {
        if let Some(r) = self.reference.as_mut() {
            r.hold();
        }
    }

    fn read(&mut self, deadline_ns: u64) -> Read {
        let Some(ep) = self.ep.as_mut() else {
            return Read::Timeout;
        };
        match ep.wait_state(deadline_ns) {
            Ok(Some(r)) => {
                let f = &r.feedback;
                self.q = f.q;
                self.qd = f.qd;
                self.time = f.time_us as f64 * 1e-6;
                self.mode = backend_mode(f.status.mode);
                self.silent = false;
                self.connected = true;
                self.superseded += u64::from(r.superseded);
                self.unanswered = true;
                // The reference starts where the robot is: on the first
                // message, after a silence, and whenever the robot does not
                // follow (it may have been moved or stopped by itself).
                if r.resync || self.reference.is_none() || !self.mode.is_ready() {
                    self.reference = Some(Integrator::at_rest(f.q, self.limits.n));
                }
                Read::State { rx_ns: r.rx_ns }
            }
            Ok(None) => {
                if let Health::Silent { for_ns } = ep.health(runtime::clock::monotonic_ns())
                    && self.connected
                    && !self.silent
                {
                    // A robot that spoke and went silent: a fault (the
                    // lifecycle's error, a safe stop), once per silence.
                    self.mode = BackendMode::Fault;
                    self.silent = true;
                    self.silences += 1;
                    self.silence_detected_after_max_ns =
                        self.silence_detected_after_max_ns.max(for_ns);
                    tracing::error!(
                        "EGM: no message from the robot for {:.1} ms (robot.egm.timeout_ms = {}): safe stop",
                        for_ns as f64 / 1e6,
                        self.cfg.link.silence_timeout_ns / 1_000_000
                    );
                }
                Read::Timeout
            }
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => Read::Interrupted,
            Err(e) => {
                tracing::error!("EGM socket: {e}");
                self.mode = BackendMode::Fault;
                Read::Timeout
            }
        }
    }

    fn write(&mut self, cmd: &Command) {
        let (Some(ep), Some(r)) = (self.ep.as_mut(), self.reference.as_mut()) else {
            return; // nothing received yet: no one to answer
        };
        if cmd.stand || !self.active || !self.mode.is_ready() {
            r.hold();
        } else {
            // A robot that reports it follows but does not move where it
            // is told (held by a co-worker, blocked): the reference stays
            // within a following robot's trail of where the robot is, so
            // that the cell's commands do not wind it up and the release
            // is not a dash after it (notes §37).
            for j in 0..self.limits.n {
                let trail = r.q[j] - self.q[j];
                let band = r.qd[j].abs() * MAX_TRAIL_S + TRAIL_BAND;
                if trail.abs() > band {
                    r.q[j] = self.q[j] + band.copysign(trail);
                    r.qd[j] = self.qd[j];
                }
            }
            r.step(&cmd.qdd, cmd.dt);
        }
        if !std::mem::take(&mut self.unanswered) {
            // No message this cycle (late, lost, silent): nothing to
            // answer; the robot keeps the last answer, a hold or the
            // reference it was given.
            return;
        }
        match ep.answer(&r.q, Some(&r.qd)) {
            Ok(Some(ns)) => self.answer_latency.record(ns),
            Ok(None) => self.answer_errors += 1,
            Err(e) => {
                self.answer_errors += 1;
                tracing::warn!("EGM answer not sent: {e}");
            }
        }
    }

    fn mode(&self) -> BackendMode {
        self.mode
    }

    fn counters(&self) -> BackendCounters {
        let c = self.ep.as_ref().map(|e| e.counters()).unwrap_or_default();
        let (answers, _) = self.ep.as_ref().map(|e| e.answers()).unwrap_or_default();
        BackendCounters {
            silences: self.silences,
            superseded: self.superseded,
            silence_detected_after_max_ns: self.silence_detected_after_max_ns,
            answers,
            answer_errors: self.answer_errors,
            received: c.received,
            lost: c.lost,
            reordered: c.reordered,
            duplicated: c.duplicated,
            malformed: c.malformed,
            foreign: c.foreign,
        }
    }

    fn answer_latency(&self) -> Percentiles {
        self.answer_latency.percentiles()
    }

    fn limits(&self) -> &JointLimits {
        &self.limits
    }

    fn q(&self) -> Joints {
        self.q
    }

    fn qd(&self) -> Joints {
        self.qd
    }

    fn tau(&self) -> &Joints {
        &self.tau
    }

    fn time(&self) -> f64 {
        self.time
    }

    fn true_q(&self) -> &Joints {
        &self.q
    }

    fn true_qd(&self) -> &Joints {
        &self.qd
    }
}
