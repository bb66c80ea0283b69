//! The launcher's cell status as robot-io goes by it.
//!
//! The launcher publishes the cell status every few milliseconds. While it
//! keeps coming, robot-io follows the newest mode. When it has not come for
//! `cell.status_timeout_ms` (a stopped, hung or dead launcher), the cell's
//! mode is no longer known and robot-io takes it as a safe stop; once the
//! status comes again, its mode applies again. Before the first status the
//! cell is starting (the arm is held at rest either way).

use shared_types::CellMode;

/// What changed with this cycle's look at the status.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Change {
    /// Nothing.
    None,
    /// The status stopped coming: the last one is `age_ns` old.
    Lost {
        /// Age of the last status.
        age_ns: u64,
    },
    /// The status came again after a gap of `gap_ns`.
    Back {
        /// Time since the status before it.
        gap_ns: u64,
    },
}

/// The cell mode robot-io goes by, from the statuses it receives.
#[derive(Debug, Clone)]
pub struct StatusWatch {
    timeout_ns: u64,
    mode: CellMode,
    last_ns: Option<u64>,
    lost: bool,
    timeouts: u64,
}

impl StatusWatch {
    /// A watch that gives up on a status older than `timeout_ns`.
    pub fn new(timeout_ns: u64) -> Self {
        Self {
            timeout_ns,
            mode: CellMode::Starting,
            last_ns: None,
            lost: false,
            timeouts: 0,
        }
    }

    /// Takes this cycle's newest status (if one arrived) at `now_ns`;
    /// returns the cell mode to go by and what changed.
    pub fn update(&mut self, now_ns: u64, received: Option<CellMode>) -> (CellMode, Change) {
        let mut change = Change::None;
        if let Some(mode) = received {
            if self.lost {
                self.lost = false;
                change = Change::Back {
                    gap_ns: now_ns.saturating_sub(self.last_ns.unwrap_or(now_ns)),
                };
            }
            self.mode = mode;
            self.last_ns = Some(now_ns);
        } else if let Some(last) = self.last_ns {
            let age_ns = now_ns.saturating_sub(last);
            if !self.lost && age_ns > self.timeout_ns {
                self.lost = true;
                self.timeouts += 1;
                change = Change::Lost { age_ns };
            }
        }
        (self.mode(), change)
    }

    /// The cell mode to go by: the newest status's, a safe stop while the
    /// status is lost.
    pub fn mode(&self) -> CellMode {
        if self.lost {
            CellMode::SafeStop
        } else {
            self.mode
        }
    }

    /// Whether the status is lost now.
    pub fn lost(&self) -> bool {
        self.lost
    }

    /// Times the status was lost so far.
    pub fn timeouts(&self) -> u64 {
        self.timeouts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn starting_until_the_first_status_however_long_it_takes() {
        let mut w = StatusWatch::new(500 * MS);
        assert_eq!(w.update(0, None), (CellMode::Starting, Change::None));
        assert_eq!(
            w.update(10_000 * MS, None),
            (CellMode::Starting, Change::None)
        );
        assert_eq!(w.timeouts(), 0);
    }

    #[test]
    fn a_status_older_than_the_timeout_is_a_safe_stop_until_one_comes_again() {
        let mut w = StatusWatch::new(500 * MS);
        assert_eq!(
            w.update(0, Some(CellMode::Running)),
            (CellMode::Running, Change::None)
        );
        // Exactly the timeout old: still trusted.
        assert_eq!(w.update(500 * MS, None), (CellMode::Running, Change::None));
        assert_eq!(
            w.update(504 * MS, None),
            (CellMode::SafeStop, Change::Lost { age_ns: 504 * MS })
        );
        assert!(w.lost());
        // Lost once, not once per cycle.
        for t in 505..3000 {
            assert_eq!(w.update(t * MS, None), (CellMode::SafeStop, Change::None));
        }
        assert_eq!(w.timeouts(), 1);
        // The launcher is back: its mode applies again.
        assert_eq!(
            w.update(3000 * MS, Some(CellMode::Running)),
            (CellMode::Running, Change::Back { gap_ns: 3000 * MS })
        );
        assert!(!w.lost());
        assert_eq!(w.update(3004 * MS, None), (CellMode::Running, Change::None));
        // A second loss is counted again.
        w.update(3600 * MS, None);
        assert_eq!(w.timeouts(), 2);
    }

    #[test]
    fn statuses_that_keep_coming_are_followed() {
        let mut w = StatusWatch::new(50 * MS);
        let mut t = 0;
        for mode in [
            CellMode::Starting,
            CellMode::Running,
            CellMode::SafeStop,
            CellMode::Running,
            CellMode::ShuttingDown,
        ] {
            for _ in 0..100 {
                t += 10 * MS;
                assert_eq!(w.update(t, Some(mode)), (mode, Change::None));
                t += 4 * MS;
                assert_eq!(w.update(t, None), (mode, Change::None));
            }
        }
        assert_eq!(w.timeouts(), 0);
    }
}
