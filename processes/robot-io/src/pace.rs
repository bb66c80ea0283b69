//! The pace of robot-io's cycle, by the backend's clock source (notes §36):
//! robot-io's own absolute-deadline timer for the simulated arm, the
//! robot's messages for a real one. Either way the cycle statistics
//! ([`CycleStatsCollector`]) judge wake-ups, overruns and skipped ticks the
//! same: against the timer's ticks, or against the messages' expected
//! arrival (the last one's plus a period).

use runtime::clock::{monotonic_ns, sleep_until_ns, spin_until_ns};

use crate::backend::{ClockSource, Read, RobotBackend};
use crate::core::RobotCore;
use crate::cycle_stats::CycleStatsCollector;

/// After a stall of the timer, late ticks are run back to back (so the
/// simulated time keeps up with the wall clock) up to this many; a longer
/// stall gives up the ticks beyond it (counted as skipped), so the arm never
/// sees a long burst of cycles.
pub const MAX_CATCH_UP: u64 = 5;

/// One step of the pace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tick {
    /// A cycle to run.
    Cycle {
        /// When it started (monotonic ns): the timer's wake-up, or the
        /// robot's message's arrival.
        wake_ns: u64,
        /// The backend has a new state; `false`: the robot's message did
        /// not come by the deadline (a miss while the path runs).
        fresh: bool,
        /// Timer ticks given up before this one (a stall too long to catch
        /// up on; an overrun, not a miss).
        skipped: u64,
        /// How late the cycle started (ns).
        late_ns: u64,
        /// The window the state was due in (monotonic ns): a timed-out
        /// read's miss is judged against the host's stalls in it.
        window: (u64, u64),
    },
    /// The wait was cut short by a signal: check the stop flag, then ask
    /// again.
    Interrupted,
}

/// robot-io's cycle pace.
#[derive(Debug, Clone)]
pub struct Pace {
    clock: ClockSource,
    period_ns: u64,
    busy: bool,
    due_ns: u64,
}

impl Pace {
    /// The pace of `clock` with `period_ns` cycles, the first due a period
    /// after `now_ns`; `busy`: the timer spins instead of sleeping (the
    /// config's `cell.busy_poll`; never by default).
    pub fn new(clock: ClockSource, period_ns: u64, busy: bool, now_ns: u64) -> Self {
        Self {
            clock,
            period_ns,
            busy,
            due_ns: now_ns + period_ns,
        }
    }

    /// When the next cycle is due (monotonic ns).
    pub fn due_ns(&self) -> u64 {
        self.due_ns
    }

    /// How long a robot clock waits past a message's expected arrival
    /// before the cycle goes without it: half a period (the next message
    /// then still comes in time for its own cycle).
    pub fn grace_ns(&self) -> u64 {
        self.period_ns / 2
    }

    /// Waits for the next cycle and reads the backend's state for it.
    pub fn next<B: RobotBackend>(
        &mut self,
        robot: &mut RobotCore<B>,
        stats: &mut CycleStatsCollector,
    ) -> Tick {
        match self.clock {
            ClockSource::Timer => self.next_timer(robot, stats),
            ClockSource::Robot => self.next_message(robot, stats),
        }
    }

    fn next_timer<B: RobotBackend>(
        &mut self,
        robot: &mut RobotCore<B>,
        stats: &mut CycleStatsCollector,
    ) -> Tick {
        if self.busy {
            spin_until_ns(self.due_ns);
        } else {
            sleep_until_ns(self.due_ns);
        }
        let wake = monotonic_ns();
        self.timer_tick(robot, stats, wake)
    }

    /// The timer woke at `wake_ns` (split from the sleep for the tests).
    fn timer_tick<B: RobotBackend>(
        &mut self,
        robot: &mut RobotCore<B>,
        stats: &mut CycleStatsCollector,
        wake_ns: u64,
    ) -> Tick {
        if wake_ns < self.due_ns {
            return Tick::Interrupted; // a signal: check the stop flag, sleep again
        }
        let window = (self.due_ns, self.due_ns + self.period_ns);
        let behind = stats.on_wake(self.due_ns, wake_ns);
        let mut skipped = 0;
        if behind > MAX_CATCH_UP {
            skipped = behind - MAX_CATCH_UP;
            stats.on_skipped(skipped);
            self.due_ns += self.period_ns * skipped;
        }
        let late_ns = wake_ns.saturating_sub(self.due_ns);
        self.due_ns += self.period_ns;
        // A timer backend's read returns at once (the simulated arm's is a
        // no-op).
        let fresh = matches!(robot.read(self.due_ns), Read::State { .. });
        Tick::Cycle {
            wake_ns,
            fresh,
            skipped,
            late_ns,
            window,
        }
    }

    fn next_message<B: RobotBackend>(
        &mut self,
        robot: &mut RobotCore<B>,
        stats: &mut CycleStatsCollector,
    ) -> Tick {
        let due = self.due_ns;
        let deadline = due + self.grace_ns();
        match robot.read(deadline) {
            Read::State { rx_ns } => {
                let rx = if rx_ns == 0 { monotonic_ns() } else { rx_ns };
                stats.on_wake(due, rx);
                // The robot sets the pace: the next message is due a period
                // after this one came (its clock, not ours).
                self.due_ns = rx + self.period_ns;
                Tick::Cycle {
                    wake_ns: rx,
                    fresh: true,
                    skipped: 0,
                    late_ns: rx.saturating_sub(due),
                    window: (due, deadline),
                }
            }
            Read::Timeout => {
                // Late only if the robot was following: before its first
                // message, in a silence declared a fault, it is not.
                stats.on_read_timeout(robot.arm().mode().is_ready());
                self.due_ns = due + self.period_ns;
                Tick::Cycle {
                    wake_ns: monotonic_ns(),
                    fresh: false,
                    skipped: 0,
                    late_ns: deadline - due,
                    window: (due, deadline),
                }
            }
            Read::Interrupted => Tick::Interrupted,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use runtime::CellConfig;
    use shared_types::CellMode;

    fn robot() -> RobotCore {
        let text = "[cell]\n[robot]\njoints = 1\nmax_velocity = [1.0]\nmax_acceleration = [10.0]\n[processes.a]\nbinary = \"a\"\n";
        RobotCore::from_config(&CellConfig::parse(text, "t.toml").unwrap()).unwrap()
    }

    #[test]
    fn the_timer_runs_late_ticks_back_to_back_and_gives_up_those_beyond_the_catch_up() {
        let p = 4_000_000;
        let mut r = robot();
        let mut stats = CycleStatsCollector::new(p, 1_000_000);
        let mut pace = Pace::new(ClockSource::Timer, p, false, 0);
        // Woken early (a signal): no cycle, the tick still due.
        assert_eq!(
            pace.timer_tick(&mut r, &mut stats, p - 1),
            Tick::Interrupted
        );
        assert_eq!(pace.due_ns(), p);
        // On time.
        let Tick::Cycle { fresh, skipped, .. } = pace.timer_tick(&mut r, &mut stats, p) else {
            panic!()
        };
        assert!(fresh, "the simulated arm's read never times out");
        assert_eq!(skipped, 0);
        // A 30 ms stall: 7 ticks behind, 5 caught up, 2 given up.
        let Tick::Cycle {
            skipped, late_ns, ..
        } = pace.timer_tick(&mut r, &mut stats, 2 * p + 30_000_000)
        else {
            panic!()
        };
        assert_eq!(skipped, 2);
        assert_eq!(late_ns, 30_000_000 - 2 * p);
        r.begin_cycle(CellMode::Running);
        let s = stats.snapshot(0, 0);
        assert_eq!((s.cycles, s.overruns, s.skipped_ticks), (2, 1, 2));
        assert_eq!(pace.due_ns(), 2 * p + 2 * p + p);
    }
}
