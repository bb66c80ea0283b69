//! The cell PC's side of EGM on a UDP socket: receive each `EgmRobot`,
//! judge it ([`link`](crate::link)), map it ([`mapping`](crate::mapping)),
//! and answer the sender with an `EgmSensor`.
//!
//! One [`Endpoint`] per robot. Per cycle:
//! 1. [`Endpoint::wait_state`] blocks (`ppoll`, no spinning) until a
//!    datagram is applied or the deadline passes; every datagram on the way
//!    is judged and counted. A foreign sender's datagram is not decoded.
//! 2. The caller runs its cycle on the [`Received`] state.
//! 3. [`Endpoint::answer`] sends the position (and optional speed)
//!    reference to the address the applied `EgmRobot` came from, and
//!    returns the answer latency (datagram arrival → send).
//!
//! After the socket is bound nothing here allocates per datagram (the
//! decode reuses one message, the answer one buffer) except prost's error
//! value for a malformed datagram.

use std::io;
use std::net::{SocketAddr, UdpSocket};
use std::os::fd::AsRawFd;

use shared_types::Joints;

use crate::link::{Health, Link, LinkConfig, LinkCounters, Verdict};
use crate::mapping::{AxisMap, Feedback, SensorEncoder, StateMapper};
use crate::proto::{EgmRobot, decode_reusing};

/// The largest datagram read (an `EgmRobot` of the base schema is ~300 bytes).
pub const MAX_DATAGRAM: usize = 4096;

/// The endpoint's settings.
#[derive(Debug, Clone, Copy)]
pub struct EndpointConfig {
    /// Where to receive (the port configured on the controller, e.g. 6510).
    pub bind: SocketAddr,
    /// Link checks: the accepted sender and the silence timeout.
    pub link: LinkConfig,
    /// Joint count and the 7th axis' unit.
    pub axes: AxisMap,
    /// Velocities are differences over gaps up to this (µs).
    pub max_gap_us: u64,
}

/// An applied `EgmRobot`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Received {
    /// The state in the cell's units.
    pub feedback: Feedback,
    /// When the datagram was read (CLOCK_MONOTONIC, ns).
    pub rx_ns: u64,
    /// Seqnos lost just before it.
    pub lost: u32,
    /// It restarted the sequence (the first, or the first after a silence).
    pub resync: bool,
    /// Applied datagrams of the same [`Endpoint::drain`] that this newer one
    /// superseded (they queued while the caller was busy; each was mapped,
    /// none is answered).
    pub superseded: u32,
}

/// The cell PC's EGM endpoint.
pub struct Endpoint {
    socket: UdpSocket,
    link: Link,
    mapper: StateMapper,
    encoder: SensorEncoder,
    msg: EgmRobot,
    buf: Box<[u8; MAX_DATAGRAM]>,
    reply_to: Option<SocketAddr>,
    last_rx_ns: u64,
    answers: u64,
    send_errors: u64,
}

impl Endpoint {
    /// Binds the socket; the link's silence timer starts now.
    pub fn bind(cfg: EndpointConfig) -> io::Result<Self> {
        Self::from_socket(UdpSocket::bind(cfg.bind)?, cfg)
    }

    /// An endpoint on a socket bound already (`cfg.bind` is not used);
    /// the link's silence timer starts now.
    pub fn from_socket(socket: UdpSocket, cfg: EndpointConfig) -> io::Result<Self> {
        socket.set_nonblocking(true)?;
        Ok(Self {
            socket,
            link: Link::new(cfg.link, runtime::clock::monotonic_ns()),
            mapper: StateMapper::new(cfg.axes, cfg.max_gap_us),
            encoder: SensorEncoder::new(cfg.axes, 0),
            msg: EgmRobot::default(),
            buf: Box::new([0; MAX_DATAGRAM]),
            reply_to: None,
            last_rx_ns: 0,
            answers: 0,
            send_errors: 0,
        })
    }

    /// The bound address.
    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// The link counters.
    pub fn counters(&self) -> LinkCounters {
        self.link.counters()
    }

    /// Answers sent, and sends that failed.
    pub fn answers(&self) -> (u64, u64) {
        (self.answers, self.send_errors)
    }

    /// Silence check at `now_ns` (see [`Link::poll`]).
    pub fn health(&mut self, now_ns: u64) -> Health {
        self.link.poll(now_ns)
    }

    /// Restarts the link's sequence and silence timer and the velocity
    /// estimate (on activation).
    pub fn restart(&mut self, now_ns: u64) {
        self.link.restart(now_ns);
        self.mapper.reset();
    }

    /// Handles the datagrams waiting now, without blocking; the newest
    /// applied one, if any (older applied ones of the same batch are
    /// superseded: each was still mapped, in order).
    pub fn drain(&mut self) -> io::Result<Option<Received>> {
        let mut newest: Option<Received> = None;
        loop {
            match self.socket.recv_from(&mut self.buf[..]) {
                Ok((n, from)) => {
                    let rx_ns = runtime::clock::monotonic_ns();
                    if let Some(mut r) = self.judge(rx_ns, n, from) {
                        r.superseded = newest.map_or(0, |o| o.superseded + 1);
                        newest = Some(r);
                    }
                }
                Err(e) if e.kind() == io::ErrorKind::WouldBlock => return Ok(newest),
                // an ICMP error of an earlier answer (no listener): not ours to stop on
                Err(e) if e.kind() == io::ErrorKind::ConnectionRefused => {}
                Err(e) if e.kind() == io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
    }

    /// Waits until a datagram is applied or `deadline_ns` (CLOCK_MONOTONIC)
    /// passes; `None` at the deadline.
    pub fn wait_state(&mut self, deadline_ns: u64) -> io::Result<Option<Received>> {
        loop {
            if let Some(r) = self.drain()? {
                return Ok(Some(r));
            }
            let now = runtime::clock::monotonic_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            let left = deadline_ns - now;
            let ts = libc::timespec {
                tv_sec: (left / 1_000_000_000) as libc::time_t,
                tv_nsec: (left % 1_000_000_000) as libc::c_long,
            };
            let mut pfd = libc::pollfd {
                fd: self.socket.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd, a valid timespec, no signal mask.
            let r = unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
            if r < 0 {
                let e = io::Error::last_os_error();
                if e.kind() != io::ErrorKind::Interrupted {
                    return Err(e);
                }
            }
        }
    }

    fn judge(&mut self, rx_ns: u64, n: usize, from: SocketAddr) -> Option<Received> {
        if !self.link.admit(from) {
            return None;
        }
        let bytes = &self.buf[..n];
        let seqno = match decode_reusing(&mut self.msg, bytes) {
            Ok(()) => self.msg.header.as_ref().and_then(|h| h.seqno),
            Err(_) => None,
        };
        let Some(seqno) = seqno else {
            self.link.malformed();
            return None;
        };
        // structurally unusable (too few joints, non-finite): malformed too
        if self.mapper.check(&self.msg).is_err() {
            self.link.malformed();
            return None;
        }
        match self.link.sequence(rx_ns, seqno) {
            Verdict::Apply { lost, resync } => {
                if resync {
                    self.mapper.reset();
                }
                let feedback = self.mapper.map(&self.msg).ok()?;
                self.reply_to = Some(from);
                self.last_rx_ns = rx_ns;
                Some(Received {
                    feedback,
                    rx_ns,
                    lost,
                    resync,
                    superseded: 0,
                })
            }
            _ => None,
        }
    }

    /// Answers the sender of the newest applied `EgmRobot` with the target
    /// `q` (rad / m) and optional speed `qd`; the answer latency (ns from
    /// that datagram's arrival to the send). `Ok(None)` before any
    /// `EgmRobot` was applied (there is no one to answer).
    pub fn answer(&mut self, q: &Joints, qd: Option<&Joints>) -> io::Result<Option<u64>> {
        let Some(to) = self.reply_to else {
            return Ok(None);
        };
        let tm = (runtime::clock::monotonic_ns() / 1_000_000) as u32;
        let bytes = self
            .encoder
            .encode(tm, q, qd)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        match self.socket.send_to(bytes, to) {
            Ok(_) => {
                self.answers += 1;
                Ok(Some(
                    runtime::clock::monotonic_ns().saturating_sub(self.last_rx_ns),
                ))
            }
            Err(e)
                if matches!(
                    e.kind(),
                    io::ErrorKind::ConnectionRefused | io::ErrorKind::WouldBlock
                ) =>
            {
                self.send_errors += 1;
                Ok(None)
            }
            Err(e) => Err(e),
        }
    }
}
