//! Exits, restarts, stalls, criticality and the cell mode.
//!
//! - An exit is recorded; during the shutdown (or an abort) it is final.
//!   Otherwise the process's restart policy decides ([`crate::policy`]):
//!   a restart after the back-off, or none (policy, or the budget of
//!   `max_restarts` within `restart_window_s` is spent).
//! - A critical process that exits puts the cell into safe stop; one that
//!   is not restarted ends the cell (`fatal`).
//! - No heartbeat for `stall_timeout_ms`: unresponsive (the cell goes to
//!   safe stop if it is critical); for twice as long and critical: killed,
//!   so that its restart policy can bring it back.
//! - Spawned and not ready within `ready_timeout_ms`: killed.
//! - The cell runs when every critical process runs, and is in safe stop
//!   while one is down.

use shared_types::{CellMode, SupervisedState};

use super::{Core, Phase, Slot};
use crate::policy::{Decision, ExitKind};

impl Core {
    pub(super) fn stopping(&self) -> bool {
        self.mode == CellMode::ShuttingDown
    }

    pub(super) fn exited(&mut self, pid: i32, exit: ExitKind, cpu_s: f64) {
        let Some(i) = self.procs.iter().position(|p| p.pids().any(|q| q == pid)) else {
            return;
        };
        if self.procs[i].pid != Some(pid) {
            self.swap_instance_exited(i, pid, exit, cpu_s);
            return;
        }
        let reason = exit.describe();
        let p = &mut self.procs[i];
        p.cpu_done_s += cpu_s;
        p.cpu_live_s = 0.0;
        p.pid = None;
        p.last_exit = reason.clone();
        p.exits.push(reason.clone());
        let name = p.name.clone();
        if self.stopping() {
            self.procs[i].state = SupervisedState::Stopped;
            self.log(&name, format!("stopped: {reason}"));
            return;
        }
        self.log(&name, format!("exited: {reason}"));
        let now = self.now;
        let p = &mut self.procs[i];
        let decision = p.tracker.on_exit(exit, now);
        let critical = p.cfg.critical;
        match decision {
            Decision::RestartAfter(ms) => {
                p.state = SupervisedState::Restarting;
                p.restart_at = Some(now + ms);
                self.log(&name, format!("restart in {ms} ms"));
            }
            Decision::NoRestart | Decision::BudgetExhausted => {
                p.state = SupervisedState::Failed;
                let why = if decision == Decision::NoRestart {
                    format!("not restarted (restart = {:?})", p.cfg.restart)
                } else {
                    format!(
                        "not restarted: {} restarts within {} s",
                        p.cfg.max_restarts, p.cfg.restart_window_s
                    )
                };
                self.log(&name, why.clone());
                if critical && self.fatal.is_none() {
                    self.fatal = Some(format!("critical process '{name}' failed: {reason}; {why}"));
                }
            }
        }
        if critical {
            self.set_mode(CellMode::SafeStop);
        }
        // After the decision is out (and the arm told of a safe stop).
        self.out.push(super::Action::RemoveStale(name));
    }

    /// Spawns the processes whose back-off has run out.
    pub(super) fn restart_due(&mut self) {
        if self.stopping() {
            return;
        }
        let now = self.now;
        for i in 0..self.procs.len() {
            let p = &mut self.procs[i];
            if p.state == SupervisedState::Restarting && p.restart_at.is_some_and(|t| t <= now) {
                p.restart_at = None;
                p.restarts += 1;
                self.spawn(Slot::Main(i));
            }
        }
    }

    pub(super) fn check_stalls(&mut self) {
        let now = self.now;
        let stall = self.timing.stall_ms;
        let ready = self.timing.ready_ms;
        for i in 0..self.procs.len() {
            let p = &mut self.procs[i];
            let age = |t: Option<u64>| t.map(|t| now.saturating_sub(t));
            let (what, kill) = match p.state {
                SupervisedState::Running if age(p.last_hb).is_some_and(|a| a > stall) => {
                    p.state = SupervisedState::Unresponsive;
                    p.unresponsive += 1;
                    (
                        Some(format!("unresponsive: no heartbeat for {stall} ms")),
                        false,
                    )
                }
                // A hung critical process is killed, so its restart policy
                // can bring it back.
                SupervisedState::Unresponsive
                    if p.cfg.critical
                        && !p.kill_sent
                        && p.pid.is_some()
                        && age(p.last_hb).is_some_and(|a| a > 2 * stall) =>
                {
                    (
                        Some(format!("no heartbeat for {} ms: killed", 2 * stall)),
                        true,
                    )
                }
                SupervisedState::Starting
                    if !p.kill_sent && age(p.spawned_at).is_some_and(|a| a > ready) =>
                {
                    (Some(format!("not ready within {ready} ms: killed")), true)
                }
                _ => (None, false),
            };
            if kill && let Some(pid) = p.pid {
                p.kill_sent = true;
                self.signal(pid, libc::SIGKILL);
            }
            if let Some(w) = what {
                let name = self.procs[i].name.clone();
                self.log(&name, w);
            }
        }
    }

    /// Running when every critical process runs; safe stop while one is down.
    pub(super) fn update_mode(&mut self) {
        if matches!(self.mode, CellMode::Starting | CellMode::ShuttingDown) {
            return;
        }
        // A critical process that stopped answering counts as down.
        let critical_ok = self
            .procs
            .iter()
            .filter(|p| p.cfg.critical)
            .all(|p| p.state == SupervisedState::Running);
        if critical_ok && self.mode == CellMode::SafeStop {
            self.set_mode(CellMode::Running);
        } else if !critical_ok && self.mode == CellMode::Running {
            self.set_mode(CellMode::SafeStop);
        }
    }

    /// Whether supervision should end: a stop was asked or the cell failed.
    pub fn should_stop(&self) -> bool {
        self.phase == Phase::Running && (self.stop_asked.is_some() || self.fatal.is_some())
    }
}
