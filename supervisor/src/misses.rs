//! Deadline misses held against the host's stalls: a miss is put down to
//! the host only when the canary ([`crate::canary`]) saw a stall of at least
//! the excuse threshold in the miss's window. Every other miss — and every
//! miss robot-io counted but the launcher never received — is the cell's.

use serde::{Deserialize, Serialize};
use shared_types::PathMiss;

use crate::canary::Stall;

/// A stall as the report shows it (ms relative to the launcher's start).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StallReport {
    /// The CPU the canary ran on.
    pub cpu: u32,
    /// The canary went to sleep (ms).
    pub slept_ms: f64,
    /// The canary woke (ms).
    pub wake_ms: f64,
    /// How late it woke: the stall lasted at least this long (ms).
    pub late_ms: f64,
}

/// One miss in the report.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MissReport {
    /// The state whose command missed.
    pub state_seq: u64,
    /// When the state was published (ms).
    pub t_ms: f64,
    /// The stall that excuses it, if the canary saw one.
    pub excused_by: Option<StallReport>,
}

/// The judgement of a run's misses.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MissJudgement {
    /// Misses the canary's evidence puts down to the host.
    pub excused: u64,
    /// Misses nothing explains (the cell's): counted by robot-io minus excused.
    pub unexcused: u64,
    /// Misses robot-io counted that never reached the launcher (judged unexcused).
    pub unrecorded: u64,
    /// The recorded misses, oldest first (at most [`MAX_LISTED`]).
    pub list: Vec<MissReport>,
}

/// Misses listed one by one in a report.
pub const MAX_LISTED: usize = 200;

/// Whether `stall` excuses `miss`: it lasted at least `excuse_ns` and the
/// canary's sleep during which it happened overlaps the miss's window
/// (state published → deadline).
pub fn excuses(stall: &Stall, miss: &PathMiss, excuse_ns: u64) -> bool {
    stall.late_ns() >= excuse_ns
        && stall.slept_ns <= miss.deadline_ns
        && stall.wake_ns >= miss.state_tx_ns
}

/// Judges `counted` misses (robot-io's count) of which `recorded` reached
/// the launcher, against the canary's `stalls`; `t0_ns` is the launcher's
/// start on the monotonic clock (for the report's times).
pub fn judge(
    counted: u64,
    recorded: &[PathMiss],
    stalls: &[Stall],
    excuse_ns: u64,
    t0_ns: u64,
) -> MissJudgement {
    let ms = |ns: u64| (ns as f64 - t0_ns as f64) / 1e6;
    let mut j = MissJudgement::default();
    for m in recorded {
        let by = stalls
            .iter()
            .filter(|s| excuses(s, m, excuse_ns))
            .max_by_key(|s| s.late_ns());
        if by.is_some() {
            j.excused += 1;
        }
        if j.list.len() < MAX_LISTED {
            j.list.push(MissReport {
                state_seq: m.state_seq,
                t_ms: ms(m.state_tx_ns),
                excused_by: by.map(|s| StallReport {
                    cpu: s.cpu,
                    slept_ms: ms(s.slept_ns),
                    wake_ms: ms(s.wake_ns),
                    late_ms: s.late_ns() as f64 / 1e6,
                }),
            });
        }
    }
    let recorded_n = recorded.len() as u64;
    j.unrecorded = counted.saturating_sub(recorded_n);
    j.unexcused = counted.max(recorded_n) - j.excused;
    j
}

/// The share of `span_ns` covered by the sleeps of stalls at least
/// `excuse_ns` long (%): how much of the run a miss could have been excused
/// in by chance.
pub fn coverage_percent(stalls: &[Stall], excuse_ns: u64, span_ns: u64) -> f64 {
    let covered: u64 = stalls
        .iter()
        .filter(|s| s.late_ns() >= excuse_ns)
        .map(|s| s.wake_ns - s.slept_ns)
        .sum();
    100.0 * covered as f64 / span_ns.max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    fn miss(seq: u64, tx_ms: u64) -> PathMiss {
        PathMiss {
            state_seq: seq,
            state_tx_ns: tx_ms * MS,
            deadline_ns: tx_ms * MS + 2 * MS,
            count: seq,
        }
    }

    fn stall(slept_ms: f64, due_ms: f64, wake_ms: f64) -> Stall {
        let ns = |ms: f64| (ms * 1e6) as u64;
        Stall {
            cpu: 1,
            slept_ns: ns(slept_ms),
            due_ns: ns(due_ms),
            wake_ns: ns(wake_ms),
        }
    }

    #[test]
    fn a_long_stall_inside_the_window_excuses_a_miss() {
        // State at 100 ms, deadline 102 ms; the canary slept at 100.5,
        // was due at 101.5 and woke at 103.5: 2 ms late.
        let s = stall(100.5, 101.5, 103.5);
        assert!(excuses(&s, &miss(1, 100), 500_000));
        let j = judge(1, &[miss(1, 100)], &[s], 500_000, 0);
        assert_eq!((j.excused, j.unexcused, j.unrecorded), (1, 0, 0));
        let by = j.list[0].excused_by.unwrap();
        assert_eq!(by.late_ms, 2.0);
        assert_eq!(j.list[0].t_ms, 100.0);
    }

    #[test]
    fn a_stall_outside_the_window_or_too_short_does_not() {
        let m = miss(1, 100);
        // Before the state was published.
        assert!(!excuses(&stall(96.0, 97.0, 99.9), &m, 500_000));
        // After the deadline.
        assert!(!excuses(&stall(102.1, 103.1, 105.0), &m, 500_000));
        // In the window but short.
        assert!(!excuses(&stall(100.5, 101.5, 101.9), &m, 500_000));
        // Touching the window at either end counts.
        assert!(excuses(&stall(98.0, 99.0, 100.0), &m, 500_000));
        assert!(excuses(&stall(102.0, 103.0, 104.0), &m, 500_000));
        let j = judge(
            3,
            &[m, miss(2, 200)],
            &[stall(100.5, 101.5, 101.9)],
            500_000,
            0,
        );
        assert_eq!(j.excused, 0);
        assert_eq!(j.unexcused, 3, "two recorded and one unrecorded");
        assert_eq!(j.unrecorded, 1);
        assert_eq!(j.list.len(), 2);
    }

    #[test]
    fn each_miss_names_its_longest_stall() {
        let stalls = [stall(100.2, 101.2, 101.8), stall(101.0, 102.0, 104.0)];
        let j = judge(1, &[miss(1, 100)], &stalls, 500_000, 50 * MS);
        assert_eq!(j.list[0].excused_by.unwrap().late_ms, 2.0);
        assert_eq!(j.list[0].t_ms, 50.0, "relative to the launcher's start");
    }

    #[test]
    fn coverage_is_the_share_of_the_run_in_long_stalls() {
        let stalls = [stall(0.0, 1.0, 3.0), stall(10.0, 11.0, 11.1)];
        assert_eq!(coverage_percent(&stalls, 500_000, 100 * MS), 3.0);
    }
}
