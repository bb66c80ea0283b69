//! The cell PC's per-datagram work without the socket, for benches and
//! allocation tests: decode an `EgmRobot` into a recycled message, judge it,
//! map it, and encode the `EgmSensor` answer.

use std::net::SocketAddr;

use shared_types::Joints;

use crate::link::{Link, LinkConfig, PeerFilter, Verdict};
use crate::mapping::{AxisMap, Feedback, SensorEncoder, StateMapper};
use crate::proto::{EgmRobot, decode_reusing};

/// One robot's receive → answer path, reusing all its storage.
pub struct CodecPath {
    link: Link,
    mapper: StateMapper,
    encoder: SensorEncoder,
    msg: EgmRobot,
    from: SocketAddr,
}

impl CodecPath {
    /// A path for `axes`, accepting datagrams from `from`.
    pub fn new(axes: AxisMap, from: SocketAddr) -> Self {
        Self {
            link: Link::new(
                LinkConfig {
                    peer: PeerFilter::Addr(from),
                    silence_timeout_ns: u64::MAX,
                },
                0,
            ),
            mapper: StateMapper::new(axes, 1_000_000),
            encoder: SensorEncoder::new(axes, 0),
            msg: EgmRobot::default(),
            from,
        }
    }

    /// Judges, decodes and maps one `EgmRobot` datagram at `now_ns`; the
    /// state when it is applied.
    pub fn receive(&mut self, now_ns: u64, bytes: &[u8]) -> Option<Feedback> {
        if !self.link.admit(self.from) {
            return None;
        }
        let Some(seqno) = decode_reusing(&mut self.msg, bytes)
            .ok()
            .and_then(|_| self.msg.header.as_ref().and_then(|h| h.seqno))
        else {
            self.link.malformed();
            return None;
        };
        match self.link.sequence(now_ns, seqno) {
            Verdict::Apply { .. } => self.mapper.map(&self.msg).ok(),
            _ => None,
        }
    }

    /// Encodes the answer (position and optional speed reference).
    pub fn answer(&mut self, tm_ms: u32, q: &Joints, qd: Option<&Joints>) -> &[u8] {
        self.encoder.encode(tm_ms, q, qd).unwrap_or(&[])
    }

    /// The link.
    pub fn link(&self) -> &Link {
        &self.link
    }
}
