//! Exits, restarts, stalls, criticality and the cell mode.
//!
//! - An exit is recorded; during the shutdown (or an abort) it is final.
//!   Otherwise the process's restart policy decides ([`crate::policy`]):
//!   a restart after the back-off, or none (policy, or the budget of
//!   `max_restarts` within `restart_window_s` is spent).
//! - An exit with status 2 (the process refused its input: a config, DMP
//!   or model file) is not restarted blindly: the process is `refused`,
//!   its own error (its exit note) is the status detail, and it stays
//!   down until an operator fixes the input and asks `ctl restart NAME`.
//!   A refused critical process holds the cell in safe stop meanwhile.
//! - A critical process that exits puts the cell into safe stop; one that
//!   is not restarted (policy, spent budget) ends the cell (`fatal`: safe
//!   stop, ordered shutdown, `snapcell up` exits 3). A best-effort one
//!   stays down (`failed`, why in the status) and the cell runs on;
//!   `ctl restart NAME` tries again with a fresh budget.
//! - No heartbeat for `stall_timeout_ms`: unresponsive (the cell goes to
//!   safe stop if it is critical); for `hung_timeout_ms` (twice the stall
//!   timeout unless set), critical or not: killed, so that its restart
//!   policy can bring it back.
//! - Spawned (started or restarted) and not ready within
//!   `ready_timeout_ms`: killed; the exit counts against the budget.
//! - The cell runs when every critical process runs, and is in safe stop
//!   while one is down.

use shared_types::{CellMode, SupervisedState};

use super::{Core, Phase, Slot};
use crate::policy::{Decision, ExitKind};

impl Core {
    pub(super) fn stopping(&self) -> bool {
        self.mode == CellMode::ShuttingDown
    }

    /// Whether process `i` is the one the start-up waits for.
    fn starting(&self, i: usize) -> bool {
        matches!(self.phase, Phase::Starting { index, .. } if index == i)
    }

    pub(super) fn exited(&mut self, pid: i32, exit: ExitKind, cpu_s: f64, said: &str) {
        let Some(i) = self.procs.iter().position(|p| p.pids().any(|q| q == pid)) else {
            return;
        };
        if self.procs[i].pid != Some(pid) {
            self.swap_instance_exited(i, pid, exit, cpu_s, said);
            return;
        }
        let p = &mut self.procs[i];
        let mut reason = exit.describe();
        if let (ExitKind::Signal(libc::SIGKILL), Some(why)) = (exit, p.killed_for.take()) {
            reason = format!("{reason}: {why}");
        }
        // What it said on its way out (its error: the SDK leaves it).
        let words = (!said.is_empty()).then(|| said.to_string());
        p.cpu_done_s += cpu_s;
        p.cpu_live_s = 0.0;
        p.pid = None;
        p.last_exit = reason.clone();
        p.exits.push(reason.clone());
        let name = p.name.clone();
        if p.cfg.role == runtime::config::Role::Logger {
            self.logger_exited(&reason);
        }
        if self.stopping() {
            self.procs[i].state = SupervisedState::Stopped;
            self.log(&name, format!("stopped: {reason}"));
            return;
        }
        match &words {
            Some(w) => self.log(&name, format!("exited: {reason}: {w}")),
            None => self.log(&name, format!("exited: {reason}")),
        }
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
            Decision::Refused => {
                // Not restarted blindly: the same input would be refused
                // again. The cell carries on (in safe stop while a critical
                // process is down) until an operator fixes the input and
                // asks for the restart.
                p.state = SupervisedState::Refused;
                p.down_reason = match &words {
                    Some(w) => format!("refused its input: {w}"),
                    None => "refused its input (exit status 2)".into(),
                };
                if !self.starting(i) {
                    self.log(
                        &name,
                        format!(
                            "not restarted: it refused its input; fix it, then `snapcell ctl restart {name}`"
                        ),
                    );
                }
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
                p.down_reason = match &words {
                    Some(w) => format!("{why}: {w}"),
                    None => format!("{why}; last exit: {reason}"),
                };
                if critical || self.starting(i) {
                    self.log(&name, why.clone());
                } else {
                    self.log(
                        &name,
                        format!(
                            "{why}; the cell runs on (`snapcell ctl restart {name}` tries again)"
                        ),
                    );
                }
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

    /// `ctl restart NAME`: the process (a name or a role) that is down
    /// (refused its input, or failed for good while the cell goes on) is
    /// started again, with a fresh restart budget.
    pub(super) fn restart_asked(&mut self, target: &str) -> Result<String, String> {
        let i = self
            .procs
            .iter()
            .position(|p| p.name == target)
            .or_else(|| {
                self.procs
                    .iter()
                    .position(|p| p.cfg.role.as_str() == target)
            })
            .ok_or_else(|| format!("this cell has no process or role '{target}'"))?;
        if self.phase != Phase::Running || self.stopping() {
            return Err(format!("the cell is {}; restart while it runs", self.mode));
        }
        if let Some(f) = &self.fatal {
            return Err(format!("the cell is ending: {f}"));
        }
        let p = &mut self.procs[i];
        let name = p.name.clone();
        if p.swapping() {
            return Err(format!(
                "a swap of '{name}' is under way; wait until it is done"
            ));
        }
        if !matches!(p.state, SupervisedState::Refused | SupervisedState::Failed) {
            return Err(format!(
                "'{name}' is {}; restart starts a process that is down (refused or failed)",
                p.state
            ));
        }
        p.tracker.reset();
        p.state = SupervisedState::Restarting;
        p.restart_at = Some(self.now);
        p.down_reason.clear();
        self.log(&name, "restart asked for by an operator");
        Ok(format!("restarting '{name}'"))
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
        let hung = self.timing.hung_ms;
        let ready = self.timing.ready_ms;
        let stopping = self.stopping();
        for i in 0..self.procs.len() {
            let p = &mut self.procs[i];
            let age = |t: Option<u64>| t.map(|t| now.saturating_sub(t));
            // Once the shutdown began, it stops (and kills) in its order.
            let unkilled = p.killed_for.is_none() && p.pid.is_some() && !stopping;
            let (what, kill) = match p.state {
                SupervisedState::Running if age(p.last_hb).is_some_and(|a| a > stall) => {
                    p.state = SupervisedState::Unresponsive;
                    p.unresponsive += 1;
                    (format!("unresponsive: no heartbeat for {stall} ms"), None)
                }
                // A hung process, critical or not, is killed, so that its
                // restart policy can bring it back.
                SupervisedState::Unresponsive
                    if unkilled && age(p.last_hb).is_some_and(|a| a > hung) =>
                {
                    let why = format!("no heartbeat for {hung} ms");
                    (format!("{why}: killed"), Some(why))
                }
                // A start or restart that never reports ready.
                SupervisedState::Starting
                    if unkilled && age(p.spawned_at).is_some_and(|a| a > ready) =>
                {
                    let why = format!("not ready within {ready} ms");
                    (format!("{why}: killed"), Some(why))
                }
                _ => continue,
            };
            if let (Some(why), Some(pid)) = (kill, p.pid) {
                p.killed_for = Some(why);
                self.signal(pid, libc::SIGKILL);
            }
            let name = self.procs[i].name.clone();
            self.log(&name, what);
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
