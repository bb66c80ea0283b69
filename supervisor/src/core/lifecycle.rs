//! Start-up, ordered shutdown and abort.
//!
//! - Start-up: the processes start one at a time in dependency order,
//!   each after the one before it reported ready. One that exits before it
//!   is ready, is not ready within `ready_timeout_ms`, cannot be spawned,
//!   or a stop asked for meanwhile, fails the start-up (the shell then
//!   aborts). At the end the cell starts in safe stop and runs once every
//!   critical process runs; a critical process that failed for good during
//!   the start-up fails it.
//! - Shutdown: the cell mode goes to shutting-down (robot-io brakes the
//!   arm), the launcher waits up to `rest_ms` for the arm to rest, gives up
//!   a swap under way and waits for replaced instances, then stops the
//!   processes in reverse start order: SIGTERM, SIGKILL after
//!   `shutdown_timeout_ms`. Nothing is restarted from the moment the
//!   shutdown begins. A second Ctrl-C ([`super::Event::Force`]) stops the
//!   waiting.
//! - Abort: SIGKILL to every instance, successors and replaced ones too;
//!   done when all are reaped or after `kill_wait_ms`.

use runtime::config::Role;
use shared_types::{CellMode, RobotMode, SupervisedState};

use super::proc::Retiring;
use super::{Core, Phase, Slot, StartFailure};

impl Core {
    pub(super) fn start_begin(&mut self) {
        if self.phase != Phase::Idle {
            return;
        }
        self.publish_status();
        if self.procs.is_empty() {
            self.start_done();
            return;
        }
        self.phase = Phase::Starting {
            index: 0,
            since: self.now,
        };
        self.spawn(Slot::Main(0));
    }

    pub(super) fn start_failed(&mut self, process: &str, reason: String) {
        if self.start_failure.is_none() {
            self.start_failure = Some(StartFailure {
                process: process.into(),
                reason,
            });
        }
        self.phase = Phase::Done;
    }

    pub(super) fn start_progress(&mut self) {
        let Phase::Starting { index, since } = self.phase else {
            return;
        };
        let p = &self.procs[index];
        let name = p.name.clone();
        if self.stop_asked.is_some() {
            self.start_failed(&name, "interrupted".into());
            return;
        }
        match p.state {
            SupervisedState::Running if index + 1 < self.procs.len() => {
                self.phase = Phase::Starting {
                    index: index + 1,
                    since: self.now,
                };
                self.spawn(Slot::Main(index + 1));
            }
            SupervisedState::Running => self.start_done(),
            SupervisedState::Starting if self.now.saturating_sub(since) <= self.timing.ready_ms => {
            }
            // Not spawned yet (the spawn is under way).
            SupervisedState::Pending => {}
            _ => {
                let reason = if p.state == SupervisedState::Refused {
                    format!("exited before it was ready: {}", p.down_reason)
                } else if p.last_exit.is_empty() {
                    format!("not ready within {} ms", self.timing.ready_ms)
                } else {
                    format!("exited before it was ready: {}", p.last_exit)
                };
                self.start_failed(&name, reason);
            }
        }
    }

    fn start_done(&mut self) {
        self.running_since = Some(self.now);
        if let Some(f) = self.fatal.clone() {
            self.start_failed("cell", f);
            return;
        }
        self.phase = Phase::Running;
        // A critical process that failed during the start-up is being
        // restarted: the cell starts in safe stop and runs once it is back.
        self.mode = CellMode::SafeStop;
        self.update_mode();
        if self.mode == CellMode::SafeStop {
            self.publish_status();
        }
    }

    pub(super) fn shutdown_begin(&mut self) {
        if matches!(
            self.phase,
            Phase::Resting { .. }
                | Phase::Retiring { .. }
                | Phase::Stopping { .. }
                | Phase::Aborting { .. }
                | Phase::Done
        ) {
            return;
        }
        self.set_mode(CellMode::ShuttingDown);
        for p in &mut self.procs {
            p.restart_at = None;
            if p.state == SupervisedState::Restarting {
                p.state = SupervisedState::Stopped;
            }
        }
        self.phase = Phase::Resting { since: self.now };
        self.shutdown_progress();
    }

    pub(super) fn shutdown_progress(&mut self) {
        loop {
            let now = self.now;
            match self.phase {
                Phase::Resting { since } => {
                    let robot = self.procs.iter().find(|p| p.cfg.role == Role::RobotIo);
                    let robot_alive = robot.is_some_and(|p| p.alive());
                    let at_rest =
                        matches!(self.robot_mode, Some(RobotMode::Stopped | RobotMode::Idle));
                    if robot_alive
                        && !at_rest
                        && !self.forced
                        && now.saturating_sub(since) < self.timing.rest_ms
                    {
                        return;
                    }
                    if let Some(r) = robot.filter(|p| p.alive()) {
                        let name = r.name.clone();
                        let m = self.robot_mode.map_or("unknown".into(), |m| m.to_string());
                        self.log(&name, format!("arm {m} before shutdown"));
                    }
                    // A swap in progress is given up; replaced instances are waited for.
                    self.advance_swaps();
                    self.phase = Phase::Retiring { since: now };
                }
                Phase::Retiring { since } => {
                    let waiting = self.procs.iter().any(|p| !p.retiring.is_empty());
                    let limit = self.timing.retire_ms + self.timing.kill_wait_ms;
                    if waiting && !self.forced && now.saturating_sub(since) < limit {
                        return;
                    }
                    self.stop_from(self.procs.len());
                }
                Phase::Stopping {
                    index,
                    since,
                    killed,
                } => {
                    if !self.procs[index].alive() {
                        self.stop_from(index);
                        continue;
                    }
                    match killed {
                        None if self.forced
                            || now.saturating_sub(since) >= self.timing.shutdown_ms =>
                        {
                            let pid = self.procs[index].pid.expect("alive");
                            self.signal(pid, libc::SIGKILL);
                            let name = self.procs[index].name.clone();
                            self.log(&name, "did not stop in time: SIGKILL");
                            self.phase = Phase::Stopping {
                                index,
                                since,
                                killed: Some(now),
                            };
                            return;
                        }
                        Some(k) if now.saturating_sub(k) >= self.timing.kill_wait_ms => {
                            self.stop_from(index);
                        }
                        _ => return,
                    }
                }
                _ => return,
            }
        }
    }

    /// Moves on to the next process below `index` that runs, sending it
    /// SIGTERM; processes that do not run are marked stopped.
    fn stop_from(&mut self, index: usize) {
        let mut i = index;
        while i > 0 {
            i -= 1;
            let p = &mut self.procs[i];
            match p.pid {
                Some(pid) => {
                    self.phase = Phase::Stopping {
                        index: i,
                        since: self.now,
                        killed: None,
                    };
                    self.signal(pid, libc::SIGTERM);
                    return;
                }
                None => {
                    // Down for a reason: the report keeps it.
                    if !matches!(p.state, SupervisedState::Failed | SupervisedState::Refused) {
                        p.state = SupervisedState::Stopped;
                    }
                }
            }
        }
        self.phase = Phase::Done;
    }

    pub(super) fn abort(&mut self) {
        // Exits are recorded from now on, never restarted.
        self.mode = CellMode::ShuttingDown;
        let now = self.now;
        for p in &mut self.procs {
            p.restart_at = None;
            // A successor dies too, and is reaped like a replaced instance.
            if let Some(pid) = p.successor.take().and_then(|s| s.pid) {
                p.retiring.push(Retiring {
                    pid,
                    since: now,
                    killed: true,
                });
            }
        }
        for pid in self.live_pids() {
            self.signal(pid, libc::SIGKILL);
        }
        self.phase = Phase::Aborting { since: now };
        self.abort_progress(now);
    }

    pub(super) fn abort_progress(&mut self, since: u64) {
        if self.live_pids().is_empty() || self.now.saturating_sub(since) >= self.timing.kill_wait_ms
        {
            self.phase = Phase::Done;
        }
    }
}
