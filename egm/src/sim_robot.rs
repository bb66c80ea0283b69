//! The simulated controller ([`controller`](crate::controller)) behind a
//! UDP socket, on its own 4 ms clock: `snapcell egm-robot`.
//!
//! The loop sleeps until the core's next deadline (absolute
//! CLOCK_MONOTONIC deadlines, `clock_nanosleep`, never spinning), reads
//! every answer that arrived meanwhile (a non-blocking socket: the newest
//! answer wins, as on a real controller), runs the core's due cycles and
//! sends what they produced to the sensor address. Answers from any other
//! address than the sensor's are not used (counted). A second socket, on
//! another port of the same address, sends the `foreign` fault's copies.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::time::Duration;

use runtime::clock::{monotonic_ns, sleep_until_ns};
use shared_types::MAX_JOINTS;

use crate::controller::{
    ConfigError, Control, Controller, ControllerConfig, Outgoing, ServoParams, Status, StopReason,
};
use crate::faults::FaultSchedule;
use crate::proto::MciStateType;

/// Options of `snapcell egm-robot`.
#[derive(Debug, Clone)]
pub struct Options {
    /// Where the sensor (the cell PC) listens.
    pub sensor: SocketAddr,
    /// The controller's own address (port 0: any free port).
    pub bind: SocketAddr,
    /// Where the `foreign` fault's copies come from (None: `bind`'s IP, any
    /// port; on loopback another address such as 127.0.0.2 plays another
    /// host, which a sensor filtering by IP must ignore).
    pub foreign_bind: Option<SocketAddr>,
    /// Joints (1..=7).
    pub joints: usize,
    /// Scheduled faults.
    pub faults: FaultSchedule,
    /// Seed (noise, fault probabilities).
    pub seed: u64,
    /// Stop after this long (None: until stopped).
    pub duration: Option<Duration>,
    /// EGM communication timeout.
    pub comm_timeout: Duration,
    /// The servo model.
    pub servo: ServoParams,
    /// Measurement noise (σ, degrees).
    pub noise_deg: f64,
    /// Start position (degrees).
    pub q0_deg: [f64; MAX_JOINTS],
    /// First seqno.
    pub seqno_start: u32,
    /// Print state changes to stderr.
    pub verbose: bool,
}

impl Options {
    /// Options for `sensor` with the defaults: bind 0.0.0.0:0, 7 joints,
    /// no faults, seed 1, no end, 1 s timeout, the default servo.
    pub fn new(sensor: SocketAddr) -> Self {
        Self {
            sensor,
            bind: "0.0.0.0:0".parse().expect("an address"),
            foreign_bind: None,
            joints: 7,
            faults: FaultSchedule::default(),
            seed: 1,
            duration: None,
            comm_timeout: Duration::from_secs(1),
            servo: ServoParams::default(),
            noise_deg: 0.0,
            q0_deg: [0.0; MAX_JOINTS],
            seqno_start: 0,
            verbose: false,
        }
    }
}

/// Why the simulated controller could not run.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A bad option.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A socket error, with what was being done.
    #[error("egm-robot: {what}: {source}")]
    Io {
        /// What was being done.
        what: String,
        /// The error.
        source: io::Error,
    },
}

/// The end of a run.
#[derive(Debug, Clone, Copy)]
pub struct Report {
    /// The controller's last state and counters.
    pub status: Status,
    /// Answers from an address other than the sensor's (not used).
    pub answers_from_elsewhere: u64,
    /// Sends that failed (no listener yet: ICMP port unreachable).
    pub send_errors: u64,
}

impl std::fmt::Display for Report {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let s = &self.status;
        let c = &s.counters;
        write!(
            f,
            "egm-robot: {} cycles, sent {}, answers {} (malformed {}, bad {}, ignored {}, from elsewhere {}), \
             dropped {}, duplicated {}, reordered {}, delayed {}, corrupted {}, foreign {}, \
             comm timeouts {}, motors off {}, held cycles {}, skipped cycles {}, send errors {}; EGM {}, motors {}",
            c.cycles,
            c.sent,
            c.answers,
            c.answers_malformed,
            c.answers_bad,
            c.answers_ignored,
            self.answers_from_elsewhere,
            c.dropped,
            c.duplicated,
            c.reordered,
            c.delayed,
            c.corrupted,
            c.foreign,
            c.comm_timeouts,
            c.motors_off,
            c.held_cycles,
            c.skipped_cycles,
            self.send_errors,
            mci_name(s.mci),
            if s.motors_on { "on" } else { "off" }
        )
    }
}

fn mci_name(m: MciStateType) -> &'static str {
    match m {
        MciStateType::MciUndefined => "undefined",
        MciStateType::MciError => "error",
        MciStateType::MciStopped => "stopped",
        MciStateType::MciRunning => "running",
    }
}

/// A bound simulated controller, ready to run.
pub struct SimRobot {
    socket: UdpSocket,
    foreign: UdpSocket,
    core: Controller,
    opts: Options,
    controls: Receiver<Control>,
    control_tx: Sender<Control>,
    stop: Arc<AtomicBool>,
}

fn io_err(what: impl Into<String>) -> impl FnOnce(io::Error) -> SimError {
    let what = what.into();
    move |source| SimError::Io { what, source }
}

impl SimRobot {
    /// Checks the options and binds both sockets.
    pub fn bind(opts: Options) -> Result<Self, SimError> {
        let epoch_us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_micros() as u64);
        let core = Controller::new(ControllerConfig {
            n_joints: opts.joints,
            q0_deg: opts.q0_deg,
            servo: opts.servo,
            comm_timeout_ns: opts.comm_timeout.as_nanos() as u64,
            noise_deg: opts.noise_deg,
            seed: opts.seed,
            seqno_start: opts.seqno_start,
            epoch_us,
            faults: opts.faults.clone(),
        })?;
        let socket = UdpSocket::bind(opts.bind).map_err(io_err(format!("bind {}", opts.bind)))?;
        let fb = opts.foreign_bind.unwrap_or_else(|| {
            let mut fb = opts.bind;
            fb.set_port(0);
            fb
        });
        let foreign = UdpSocket::bind(fb).map_err(io_err(format!("bind {fb} (foreign sender)")))?;
        socket
            .set_nonblocking(true)
            .map_err(io_err("set the socket non-blocking"))?;
        let (control_tx, controls) = channel();
        Ok(Self {
            socket,
            foreign,
            core,
            opts,
            controls,
            control_tx,
            stop: Arc::new(AtomicBool::new(false)),
        })
    }

    /// The address the `EgmRobot`s come from.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The address the `foreign` fault's copies come from.
    pub fn foreign_addr(&self) -> io::Result<SocketAddr> {
        self.foreign.local_addr()
    }

    /// A handle for the control API while it runs (applied at the next cycle).
    pub fn controls(&self) -> Sender<Control> {
        self.control_tx.clone()
    }

    /// Set it to end the run (within a cycle).
    pub fn stopper(&self) -> Arc<AtomicBool> {
        self.stop.clone()
    }

    /// Runs until the duration is over or the stopper is set.
    pub fn run(mut self) -> Result<Report, SimError> {
        let start = monotonic_ns();
        let end = self
            .opts
            .duration
            .map(|d| start.saturating_add(d.as_nanos() as u64));
        let mut out: Vec<Outgoing> = Vec::with_capacity(8);
        let mut buf = vec![0u8; crate::sensor::MAX_DATAGRAM];
        let mut from_elsewhere = 0u64;
        let mut send_errors = 0u64;
        let mut last = (self.core.status().mci, self.core.status().motors_on);
        let mut last_held = false;
        let mut last_motion = None;
        loop {
            let deadline = start + self.core.next_deadline_ns();
            if self.stop.load(Ordering::Relaxed) || end.is_some_and(|e| deadline >= e) {
                break;
            }
            sleep_until_ns(deadline);
            let now = monotonic_ns().saturating_sub(start);
            while let Ok(c) = self.controls.try_recv() {
                self.core.control(now, c);
            }
            loop {
                match self.socket.recv_from(&mut buf) {
                    Ok((n, from)) if from == self.opts.sensor => self.core.receive(now, &buf[..n]),
                    Ok(_) => from_elsewhere += 1,
                    Err(e) if e.kind() == io::ErrorKind::WouldBlock => break,
                    Err(e)
                        if matches!(
                            e.kind(),
                            io::ErrorKind::ConnectionRefused | io::ErrorKind::Interrupted
                        ) => {}
                    Err(e) => return Err(io_err("receive")(e)),
                }
            }
            self.core.tick(now, &mut out);
            for o in out.drain(..) {
                let sock = if o.foreign {
                    &self.foreign
                } else {
                    &self.socket
                };
                match sock.send_to(&o.bytes, self.opts.sensor) {
                    Ok(_) => {}
                    Err(e)
                        if matches!(
                            e.kind(),
                            io::ErrorKind::ConnectionRefused | io::ErrorKind::WouldBlock
                        ) =>
                    {
                        send_errors += 1
                    }
                    Err(e) => return Err(io_err(format!("send to {}", self.opts.sensor))(e)),
                }
            }
            let s = self.core.status();
            if self.opts.verbose && (s.mci, s.motors_on) != last {
                let why = match s.stop_reason {
                    StopReason::CommTimeout => {
                        " (EGM communication timeout: no answer for longer than the timeout)"
                    }
                    StopReason::MotorsOff => " (motors off)",
                    StopReason::None => "",
                };
                eprintln!(
                    "egm-robot: {:.3} s: EGM {}, motors {}{why}",
                    s.t_ns as f64 * 1e-9,
                    mci_name(s.mci),
                    if s.motors_on { "on" } else { "off" }
                );
            }
            last = (s.mci, s.motors_on);
            if self.opts.verbose
                && s.motion_start_ns != last_motion
                && let Some(m) = s.motion_start_ns
            {
                eprintln!(
                    "egm-robot: {:.3} s: the motion started (the first answer with a speed reference)",
                    m as f64 * 1e-9
                );
            }
            last_motion = s.motion_start_ns;
            if self.opts.verbose && s.held != last_held {
                eprintln!(
                    "egm-robot: {:.3} s: {}",
                    s.t_ns as f64 * 1e-9,
                    if s.held {
                        "the arm is held (hold): it does not move"
                    } else {
                        "the arm is released: it follows again"
                    }
                );
            }
            last_held = s.held;
        }
        Ok(Report {
            status: self.core.status(),
            answers_from_elsewhere: from_elsewhere,
            send_errors,
        })
    }
}

/// Binds and runs a simulated controller with `options`.
pub fn run(options: Options) -> Result<Report, SimError> {
    SimRobot::bind(options)?.run()
}
