//! The receiving side's checks on the EGM link (the cell PC), pure and
//! allocation-free per datagram.
//!
//! Per datagram, in this order:
//! 1. [`Link::admit`]: a datagram from an address other than the configured
//!    peer is ignored and counted (`foreign`), before it is decoded.
//! 2. The caller decodes it; one that does not decode or has no
//!    `header.seqno` is [`Link::malformed`] (counted, dropped).
//! 3. [`Link::sequence`] judges its seqno against the newest applied one
//!    (u32 arithmetic that wraps): newer → [`Verdict::Apply`], with the
//!    skipped seqnos counted `lost`; the same → `duplicated`; older →
//!    `reordered`, never applied. A 64-seqno window of what was seen tells
//!    a late arrival (it was counted lost: it moves from `lost` to
//!    `reordered`) from a late duplicate (`duplicated`).
//!
//! And on every cycle, with or without a datagram: [`Link::poll`] reports
//! silence (no datagram applied for longer than the configured time) as a
//! fault, a function of `now` alone; each silent stretch is counted once.
//! The first datagram after a silence is applied whatever its seqno (a
//! restarted controller may count from anywhere) and counted `resyncs`.

use std::net::{IpAddr, SocketAddr};

/// Which sender the link accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerFilter {
    /// Any sender (nothing is counted foreign).
    Any,
    /// Any port of this address (a controller may send from any port).
    Ip(IpAddr),
    /// Exactly this address and port.
    Addr(SocketAddr),
}

impl PeerFilter {
    /// Whether `from` passes.
    pub fn accepts(&self, from: SocketAddr) -> bool {
        match *self {
            Self::Any => true,
            Self::Ip(ip) => from.ip() == ip,
            Self::Addr(a) => from == a,
        }
    }
}

/// The link's settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LinkConfig {
    /// The accepted sender.
    pub peer: PeerFilter,
    /// No datagram applied for longer than this (ns) is a silence fault.
    pub silence_timeout_ns: u64,
}

/// What the link counted since it was made (plain numbers, for reports).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Datagrams handed to [`Link::admit`].
    pub received: u64,
    /// Applied (newest, in order).
    pub applied: u64,
    /// From an unexpected address: ignored.
    pub foreign: u64,
    /// From the peer but not decodable (or without a seqno): dropped.
    pub malformed: u64,
    /// A seqno already seen: dropped.
    pub duplicated: u64,
    /// Older than the newest applied: never applied.
    pub reordered: u64,
    /// Seqnos skipped and not seen since (a late arrival within 64 seqnos
    /// is taken back out and counted `reordered`).
    pub lost: u64,
    /// Silent stretches (each counted once, when it began).
    pub silences: u64,
    /// Sequences restarted after a silence.
    pub resyncs: u64,
}

/// What to do with a datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The newest message: apply it.
    Apply {
        /// Seqnos skipped just before it.
        lost: u32,
        /// It starts a new sequence (the first, or the first after a silence).
        resync: bool,
    },
    /// From an unexpected address: ignored.
    Foreign,
    /// Not decodable: dropped.
    Malformed,
    /// Seen before: dropped.
    Duplicate,
    /// Older than the newest applied: not applied.
    Late,
}

/// Whether the peer is heard.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Health {
    /// A datagram was applied within the timeout.
    Ok,
    /// Nothing applied for `for_ns` (longer than the timeout).
    Silent {
        /// Time since the last applied datagram (or since [`Link::start`]).
        for_ns: u64,
    },
}

/// Seqnos behind the newest that the link remembers.
const WINDOW: u32 = 64;

/// The link state.
#[derive(Debug, Clone)]
pub struct Link {
    cfg: LinkConfig,
    newest: Option<u32>,
    /// Bit i: seqno `newest - i` was seen.
    seen: u64,
    last_applied_ns: u64,
    silent: bool,
    counters: LinkCounters,
}

impl Link {
    /// A link that has heard nothing; its silence timer starts at `now_ns`.
    pub fn new(cfg: LinkConfig, now_ns: u64) -> Self {
        Self {
            cfg,
            newest: None,
            seen: 0,
            last_applied_ns: now_ns,
            silent: false,
            counters: LinkCounters::default(),
        }
    }

    /// Restarts the silence timer at `now_ns` and the sequence (the next
    /// datagram is applied whatever its seqno); the counters stay.
    pub fn restart(&mut self, now_ns: u64) {
        self.newest = None;
        self.seen = 0;
        self.last_applied_ns = now_ns;
        self.silent = false;
    }

    /// The settings.
    pub fn config(&self) -> &LinkConfig {
        &self.cfg
    }

    /// The counters.
    pub fn counters(&self) -> LinkCounters {
        self.counters
    }

    /// The newest applied seqno.
    pub fn newest(&self) -> Option<u32> {
        self.newest
    }

    /// Counts a datagram from `from`; `false` (counted foreign) when the
    /// peer filter refuses it: ignore it, do not decode it.
    pub fn admit(&mut self, from: SocketAddr) -> bool {
        self.counters.received += 1;
        let ok = self.cfg.peer.accepts(from);
        if !ok {
            self.counters.foreign += 1;
        }
        ok
    }

    /// Counts an admitted datagram that did not decode (or had no seqno).
    pub fn malformed(&mut self) -> Verdict {
        self.counters.malformed += 1;
        Verdict::Malformed
    }

    /// Judges an admitted, decoded datagram's seqno at `now_ns`.
    pub fn sequence(&mut self, now_ns: u64, seqno: u32) -> Verdict {
        let Some(newest) = self.newest.filter(|_| !self.silent) else {
            let resync = self.newest.is_some() || self.counters.applied > 0;
            if resync {
                self.counters.resyncs += 1;
            }
            return self.apply(now_ns, seqno, 1, 0, resync);
        };
        let ahead = seqno.wrapping_sub(newest);
        if ahead == 0 {
            self.counters.duplicated += 1;
            return Verdict::Duplicate;
        }
        if ahead < 1 << 31 {
            let gap = ahead - 1;
            self.counters.lost += u64::from(gap);
            let seen = if ahead >= WINDOW {
                0
            } else {
                self.seen << ahead
            };
            return self.apply(now_ns, seqno, seen | 1, gap, false);
        }
        let back = newest.wrapping_sub(seqno);
        if back < WINDOW {
            let bit = 1u64 << back;
            if self.seen & bit != 0 {
                self.counters.duplicated += 1;
                return Verdict::Duplicate;
            }
            self.seen |= bit;
            self.counters.lost = self.counters.lost.saturating_sub(1);
        }
        self.counters.reordered += 1;
        Verdict::Late
    }

    fn apply(&mut self, now_ns: u64, seqno: u32, seen: u64, lost: u32, resync: bool) -> Verdict {
        self.newest = Some(seqno);
        self.seen = seen;
        self.last_applied_ns = now_ns;
        self.silent = false;
        self.counters.applied += 1;
        Verdict::Apply { lost, resync }
    }

    /// Whether the peer is heard at `now_ns`: silent once nothing was
    /// applied for longer than the timeout (counted once per silent stretch).
    pub fn poll(&mut self, now_ns: u64) -> Health {
        let for_ns = now_ns.saturating_sub(self.last_applied_ns);
        if for_ns > self.cfg.silence_timeout_ns {
            if !self.silent {
                self.silent = true;
                self.counters.silences += 1;
            }
            Health::Silent { for_ns }
        } else {
            Health::Ok
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn peer() -> SocketAddr {
        "127.0.0.1:6511".parse().unwrap()
    }

    fn link() -> Link {
        Link::new(
            LinkConfig {
                peer: PeerFilter::Addr(peer()),
                silence_timeout_ns: 50 * MS,
            },
            0,
        )
    }

    /// Admits from the peer and sequences `seqno` at `t` ms.
    fn feed(l: &mut Link, t: u64, seqno: u32) -> Verdict {
        assert!(l.admit(peer()));
        l.sequence(t * MS, seqno)
    }

    #[test]
    fn in_order_datagrams_are_applied() {
        let mut l = link();
        for s in 0..10 {
            assert_eq!(
                feed(&mut l, u64::from(s) * 4, s),
                Verdict::Apply {
                    lost: 0,
                    resync: false
                }
            );
        }
        let c = l.counters();
        assert_eq!((c.received, c.applied, c.lost, c.reordered), (10, 10, 0, 0));
        assert_eq!(l.newest(), Some(9));
    }

    #[test]
    fn a_foreign_sender_is_ignored_and_counted() {
        let mut l = link();
        let other: SocketAddr = "127.0.0.1:6999".parse().unwrap();
        assert!(!l.admit(other));
        assert!(!l.admit("10.0.0.5:6511".parse().unwrap()));
        let c = l.counters();
        assert_eq!((c.received, c.foreign, c.applied), (2, 2, 0));
        // an Ip filter takes any port of that address, Any takes all
        assert!(PeerFilter::Ip(peer().ip()).accepts(other));
        assert!(!PeerFilter::Ip(peer().ip()).accepts("127.0.0.2:6511".parse().unwrap()));
        assert!(PeerFilter::Any.accepts(other));
    }

    #[test]
    fn malformed_datagrams_are_counted_and_change_nothing() {
        let mut l = link();
        feed(&mut l, 0, 5);
        assert!(l.admit(peer()));
        assert_eq!(l.malformed(), Verdict::Malformed);
        assert_eq!(
            feed(&mut l, 8, 6),
            Verdict::Apply {
                lost: 0,
                resync: false
            }
        );
        let c = l.counters();
        assert_eq!((c.malformed, c.applied, c.lost), (1, 2, 0));
    }

    #[test]
    fn duplicates_are_counted_and_dropped() {
        let mut l = link();
        feed(&mut l, 0, 1);
        assert_eq!(feed(&mut l, 1, 1), Verdict::Duplicate);
        feed(&mut l, 4, 2);
        feed(&mut l, 8, 3);
        // a late duplicate of an older one, inside the window
        assert_eq!(feed(&mut l, 9, 2), Verdict::Duplicate);
        let c = l.counters();
        assert_eq!((c.duplicated, c.applied, c.reordered, c.lost), (2, 3, 0, 0));
        assert_eq!(l.newest(), Some(3));
    }

    #[test]
    fn gaps_count_lost_and_a_late_arrival_is_reordered_never_applied() {
        let mut l = link();
        feed(&mut l, 0, 10);
        assert_eq!(
            feed(&mut l, 4, 14),
            Verdict::Apply {
                lost: 3,
                resync: false
            }
        );
        assert_eq!(l.counters().lost, 3);
        // 12 arrives late: reordered, not applied, no longer lost
        assert_eq!(feed(&mut l, 5, 12), Verdict::Late);
        assert_eq!(l.newest(), Some(14));
        let c = l.counters();
        assert_eq!((c.lost, c.reordered, c.applied), (2, 1, 2));
        // and again: now it is a duplicate
        assert_eq!(feed(&mut l, 6, 12), Verdict::Duplicate);
        // far behind the window: reordered, lost unchanged
        feed(&mut l, 8, 200);
        let lost = l.counters().lost;
        assert_eq!(lost, 2 + 185);
        assert_eq!(feed(&mut l, 9, 100), Verdict::Late);
        assert_eq!(l.counters().lost, lost);
        assert_eq!(l.counters().reordered, 2);
    }

    #[test]
    fn a_swapped_pair_is_one_reordered_and_nothing_lost() {
        let mut l = link();
        feed(&mut l, 0, 1);
        feed(&mut l, 4, 3); // 2 and 3 swapped on the way
        assert_eq!(feed(&mut l, 5, 2), Verdict::Late);
        feed(&mut l, 8, 4);
        let c = l.counters();
        assert_eq!((c.lost, c.reordered, c.applied), (0, 1, 3));
    }

    #[test]
    fn seqno_wraps_as_a_u32() {
        let mut l = link();
        feed(&mut l, 0, u32::MAX - 1);
        assert_eq!(
            feed(&mut l, 4, u32::MAX),
            Verdict::Apply {
                lost: 0,
                resync: false
            }
        );
        assert_eq!(
            feed(&mut l, 8, 0),
            Verdict::Apply {
                lost: 0,
                resync: false
            }
        );
        assert_eq!(
            feed(&mut l, 12, 2),
            Verdict::Apply {
                lost: 1,
                resync: false
            }
        );
        // u32::MAX is older than 2 across the wrap
        assert_eq!(feed(&mut l, 13, u32::MAX), Verdict::Duplicate);
        assert_eq!(feed(&mut l, 14, 1), Verdict::Late);
        let c = l.counters();
        assert_eq!((c.applied, c.lost, c.reordered, c.duplicated), (4, 0, 1, 1));
    }

    #[test]
    fn silence_is_a_fault_of_now_counted_once_and_resyncs() {
        let mut l = link();
        assert_eq!(l.poll(50 * MS), Health::Ok); // the timer started at 0
        assert_eq!(l.poll(51 * MS), Health::Silent { for_ns: 51 * MS });
        feed(&mut l, 60, 7);
        assert_eq!(l.poll(100 * MS), Health::Ok);
        assert_eq!(
            l.poll(110 * MS + 1),
            Health::Silent {
                for_ns: 50 * MS + 1
            }
        );
        assert_eq!(l.poll(200 * MS), Health::Silent { for_ns: 140 * MS });
        assert_eq!(l.counters().silences, 2);
        // after a silence the next datagram starts a new sequence, whatever
        // its seqno: a controller that counts from 0 again is followed, not
        // judged late for ever
        assert_eq!(
            feed(&mut l, 201, 7),
            Verdict::Apply {
                lost: 0,
                resync: true
            }
        );
        assert_eq!(l.counters().resyncs, 1);
        assert_eq!(l.poll(202 * MS), Health::Ok);
        assert_eq!(
            feed(&mut l, 205, 8),
            Verdict::Apply {
                lost: 0,
                resync: false
            }
        );
        let mut l2 = link();
        feed(&mut l2, 0, 1000);
        l2.poll(100 * MS);
        assert_eq!(
            feed(&mut l2, 101, 0),
            Verdict::Apply {
                lost: 0,
                resync: true
            }
        );
        assert_eq!(l2.counters().lost, 0);
        // restart(): a fresh sequence and timer, counters kept
        l2.restart(200 * MS);
        assert_eq!(l2.poll(250 * MS), Health::Ok);
        assert_eq!(l2.counters().applied, 2);
    }

    #[test]
    fn only_applied_datagrams_keep_the_link_alive() {
        let mut l = link();
        feed(&mut l, 0, 5);
        for t in (4..100).step_by(4) {
            assert_ne!(
                feed(&mut l, t, 5),
                Verdict::Apply {
                    lost: 0,
                    resync: false
                }
            );
        }
        assert!(matches!(l.poll(100 * MS), Health::Silent { .. }));
    }
}
