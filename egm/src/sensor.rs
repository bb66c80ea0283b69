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
    /// When the kernel received it (CLOCK_REALTIME, ns; `SO_TIMESTAMPNS`),
    /// 0 where the kernel gave no stamp.
    pub kernel_rx_rt_ns: u64,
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
    last_kernel_rx_rt_ns: u64,
    answers: u64,
    send_errors: u64,
}

impl Endpoint {
    /// Binds the socket; the link's silence timer starts now.
    pub fn bind(cfg: EndpointConfig) -> io::Result<Self> {
        Self::from_socket(UdpSocket::bind(cfg.bind)?, cfg)
    }

    /// An endpoint on a socket bound already (`cfg.bind` is not used);
    /// the link's silence timer starts now. The kernel is asked to stamp
    /// each datagram's arrival (`SO_TIMESTAMPNS`), so that the answer
    /// latency counts from the arrival, not from the read.
    pub fn from_socket(socket: UdpSocket, cfg: EndpointConfig) -> io::Result<Self> {
        socket.set_nonblocking(true)?;
        let on: libc::c_int = 1;
        // SAFETY: a valid socket and a c_int option value of the right size.
        let r = unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_TIMESTAMPNS,
                (&on as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if r != 0 {
            return Err(io::Error::last_os_error());
        }
        Ok(Self {
            socket,
            link: Link::new(cfg.link, runtime::clock::monotonic_ns()),
            mapper: StateMapper::new(cfg.axes, cfg.max_gap_us),
            encoder: SensorEncoder::new(cfg.axes, 0),
            msg: EgmRobot::default(),
            buf: Box::new([0; MAX_DATAGRAM]),
            reply_to: None,
            last_rx_ns: 0,
            last_kernel_rx_rt_ns: 0,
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
            match recv_stamped(&self.socket, &mut self.buf[..]) {
                Ok((n, from, kernel_rt)) => {
                    let rx_ns = runtime::clock::monotonic_ns();
                    if let Some(mut r) = self.judge(rx_ns, kernel_rt, n, from) {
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

    fn judge(
        &mut self,
        rx_ns: u64,
        kernel_rx_rt_ns: u64,
        n: usize,
        from: SocketAddr,
    ) -> Option<Received> {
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
                self.last_kernel_rx_rt_ns = kernel_rx_rt_ns;
                Some(Received {
                    feedback,
                    rx_ns,
                    kernel_rx_rt_ns,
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
    /// that datagram's arrival, the kernel's stamp where it gave one, else
    /// its read, to the send). `Ok(None)` before any `EgmRobot` was applied
    /// (there is no one to answer), or when the socket did not take it.
    pub fn answer(&mut self, q: &Joints, qd: Option<&Joints>) -> io::Result<Option<u64>> {
        let Some(to) = self.reply_to else {
            return Ok(None);
        };
        let tm = (runtime::clock::monotonic_ns() / 1_000_000) as u32;
        let bytes = self
            .encoder
            .encode(tm, q, qd)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        // The stamp just before the send: the send itself is the kernel's.
        let latency = if self.last_kernel_rx_rt_ns != 0 {
            realtime_ns().saturating_sub(self.last_kernel_rx_rt_ns)
        } else {
            runtime::clock::monotonic_ns().saturating_sub(self.last_rx_ns)
        };
        match self.socket.send_to(bytes, to) {
            Ok(_) => {
                self.answers += 1;
                Ok(Some(latency))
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

/// CLOCK_REALTIME now (ns): the clock of the kernel's receive stamps.
fn realtime_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec.
    unsafe { libc::clock_gettime(libc::CLOCK_REALTIME, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// One datagram with its sender and the kernel's receive stamp
/// (CLOCK_REALTIME ns, 0 if none came): `recvmsg` with `SO_TIMESTAMPNS`'s
/// control message. No allocation: the control buffer is on the stack.
fn recv_stamped(socket: &UdpSocket, buf: &mut [u8]) -> io::Result<(usize, SocketAddr, u64)> {
    // SAFETY: zeroed sockaddr_storage and msghdr are valid initial values.
    let mut addr: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
    let mut iov = libc::iovec {
        iov_base: buf.as_mut_ptr().cast(),
        iov_len: buf.len(),
    };
    // room for one timespec control message (and some to spare)
    let mut control = [0u64; 16];
    let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
    msg.msg_name = (&mut addr as *mut libc::sockaddr_storage).cast();
    msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
    msg.msg_iov = &mut iov;
    msg.msg_iovlen = 1;
    msg.msg_control = control.as_mut_ptr().cast();
    msg.msg_controllen = std::mem::size_of_val(&control) as _;
    // SAFETY: msg points at live buffers of the sizes given.
    let n = unsafe { libc::recvmsg(socket.as_raw_fd(), &mut msg, 0) };
    if n < 0 {
        return Err(io::Error::last_os_error());
    }
    let mut stamp = 0u64;
    // SAFETY: the CMSG macros walk the control buffer the kernel filled,
    // within msg_controllen.
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(&msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts: libc::timespec = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast());
                stamp = ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64;
            }
            c = libc::CMSG_NXTHDR(&msg, c);
        }
    }
    let from = sockaddr_to_std(&addr)
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidData, "datagram from no IP address"))?;
    Ok((n as usize, from, stamp))
}

fn sockaddr_to_std(a: &libc::sockaddr_storage) -> Option<SocketAddr> {
    use std::net::{Ipv4Addr, Ipv6Addr, SocketAddrV4, SocketAddrV6};
    match a.ss_family as libc::c_int {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in.
            let v4: &libc::sockaddr_in = unsafe { &*(a as *const _ as *const libc::sockaddr_in) };
            Some(SocketAddr::V4(SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(v4.sin_addr.s_addr)),
                u16::from_be(v4.sin_port),
            )))
        }
        libc::AF_INET6 => {
            // SAFETY: the family says the storage holds a sockaddr_in6.
            let v6: &libc::sockaddr_in6 = unsafe { &*(a as *const _ as *const libc::sockaddr_in6) };
            Some(SocketAddr::V6(SocketAddrV6::new(
                Ipv6Addr::from(v6.sin6_addr.s6_addr),
                u16::from_be(v6.sin6_port),
                v6.sin6_flowinfo, // as std keeps it
                v6.sin6_scope_id,
            )))
        }
        _ => None,
    }
}
