//! Hot swap, make before break.
//!
//! A process whose config section has `swap` can be swapped onto a new
//! model while the cell runs: its successor starts beside the running
//! instance (generation + 1, handed the model) and takes over once it
//! reports ready and has processed `swap.ready_after_processed` inputs.
//! Then the old instance gets SIGTERM (SIGKILL after `retire_ms`) and is
//! reaped apart from the restart policy. A successor that dies, or is not
//! ready within `ready_timeout_ms`, is given up and the old instance runs
//! on. One swap at a time, only while the cell runs (or is in safe stop)
//! and the process runs; a swap under way at the shutdown is given up. A
//! classifier over a backend without torques (EGM) is not swapped: no model
//! would decide anything.

use runtime::config::Role;
use shared_types::{CellMode, FixedStr, SupervisedState, SwapOutcome, SwapStatus};

use super::proc::{Retiring, Successor};
use super::{Core, Slot, SwappedModel};
use crate::policy::ExitKind;

impl Core {
    /// The process a swap of `target` (a process name, or a role such as
    /// `classifier`) would replace, and the generation it would start; or
    /// why no swap can start now.
    pub fn swap_target(&self, target: &str) -> Result<(usize, u32), String> {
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
        let p = &self.procs[i];
        if p.cfg.swap.is_none() {
            let can: Vec<&str> = self
                .procs
                .iter()
                .filter(|p| p.cfg.swap.is_some())
                .map(|p| p.name.as_str())
                .collect();
            return Err(match can.as_slice() {
                [] => format!(
                    "'{target}' cannot be swapped; no process of this cell can (none has a `swap` section)"
                ),
                names => format!(
                    "'{target}' cannot be swapped; only the {} can (a process with a `swap` section)",
                    names.join(", the ")
                ),
            });
        }
        // A model decides on torques; a backend without them leaves it
        // nothing to decide on, and a swap that "took over" would say
        // nothing true.
        if let Some(backend) = self.no_torque
            && p.cfg.role == Role::Classifier
        {
            return Err(format!(
                "the {} has no torque input: robot.backend = \"{}\" measures no joint torques, so no model decides anything in this cell; no swap",
                p.name,
                backend.as_str()
            ));
        }
        if !matches!(self.mode, CellMode::Running | CellMode::SafeStop) {
            return Err(format!("the cell is {}; swap while it runs", self.mode));
        }
        if p.swapping() {
            return Err("a swap is in progress; wait until it is done".into());
        }
        if p.pid.is_none() || p.state != SupervisedState::Running {
            return Err(format!("the {} is {}; swap when it runs", p.name, p.state));
        }
        Ok((i, p.generation + 1))
    }

    /// Starts the successor of process `i` on `model`.
    pub(super) fn swap_begin(&mut self, i: usize, generation: u32, model: SwappedModel) {
        let name = self.procs[i].name.clone();
        self.procs[i].successor = Some(Successor {
            pid: None,
            model,
            generation,
            spawned_at: self.now,
            ready: false,
            detail: FixedStr::empty(),
            processed: 0,
        });
        self.last_swap = SwapStatus {
            generation,
            outcome: SwapOutcome::InProgress.code(),
            process: FixedStr::new(&name),
            reason: FixedStr::empty(),
        };
        self.spawn(Slot::Successor(i));
    }

    pub(super) fn successor_spawned(&mut self, i: usize, pid: i32) {
        let now = self.now;
        let name = self.procs[i].name.clone();
        let Some(s) = self.procs[i].successor.as_mut() else {
            // Given up before it was spawned (a shutdown): stop it.
            self.procs[i].retiring.push(Retiring {
                pid,
                since: now,
                killed: true,
            });
            self.signal(pid, libc::SIGKILL);
            return;
        };
        s.pid = Some(pid);
        s.spawned_at = now;
        let what = format!(
            "swap: generation {} started, pid {pid}, model '{}'",
            s.generation, s.model.path
        );
        self.log(&name, what);
    }

    pub(super) fn successor_spawn_failed(&mut self, i: usize, error: String) {
        if let Some(s) = self.procs[i].successor.take() {
            let why = format!("cannot start: {error}");
            self.swap_failed(i, s.generation, why);
        }
    }

    fn swap_failed(&mut self, i: usize, generation: u32, why: String) {
        let p = &self.procs[i];
        let (name, running) = (p.name.clone(), p.generation);
        self.log(
            &name,
            format!("swap: generation {generation} failed: {why}; generation {running} runs on"),
        );
        self.last_swap = SwapStatus {
            generation,
            outcome: SwapOutcome::Failed.code(),
            process: FixedStr::new(&name),
            reason: FixedStr::new(&why),
        };
    }

    /// A successor or a replaced instance of process `i` exited.
    pub(super) fn swap_instance_exited(
        &mut self,
        i: usize,
        pid: i32,
        exit: ExitKind,
        cpu_s: f64,
        said: &str,
    ) {
        self.procs[i].cpu_done_s += cpu_s;
        if self.procs[i]
            .successor
            .as_ref()
            .is_some_and(|s| s.pid == Some(pid))
        {
            let s = self.procs[i].successor.take().expect("checked");
            let mut why = format!("exited before it was ready: {}", exit.describe());
            if !said.is_empty() {
                why = format!("{why}: {said}");
            }
            self.swap_failed(i, s.generation, why);
            return;
        }
        self.procs[i].retiring.retain(|r| r.pid != pid);
        let name = self.procs[i].name.clone();
        self.log(
            &name,
            format!(
                "swap: replaced instance pid {pid} stopped: {}",
                exit.describe()
            ),
        );
    }

    /// Hands over to ready successors, gives up on late ones (or all of
    /// them during the shutdown), and kills replaced instances that linger.
    pub(super) fn advance_swaps(&mut self) {
        let now = self.now;
        let stopping = self.stopping();
        for i in 0..self.procs.len() {
            if let Some(s) = self.procs[i].successor.take() {
                let late = now.saturating_sub(s.spawned_at) > self.timing.ready_ms;
                let why = if stopping {
                    Some("the cell is shutting down".to_string())
                } else if !s.ready && late {
                    Some(format!("not ready within {} ms", self.timing.ready_ms))
                } else {
                    None
                };
                match why {
                    Some(why) => {
                        if let Some(pid) = s.pid {
                            // Killed, and reaped with the replaced ones.
                            self.signal(pid, libc::SIGKILL);
                            self.procs[i].retiring.push(Retiring {
                                pid,
                                since: now,
                                killed: true,
                            });
                        }
                        self.swap_failed(i, s.generation, why);
                    }
                    None if s.ready && s.pid.is_some() => self.take_over(i, s),
                    None => self.procs[i].successor = Some(s),
                }
            }
            let retire_ms = self.timing.retire_ms;
            let mut kill = Vec::new();
            for r in &mut self.procs[i].retiring {
                if !r.killed && now.saturating_sub(r.since) > retire_ms {
                    r.killed = true;
                    kill.push(r.pid);
                }
            }
            for pid in kill {
                self.signal(pid, libc::SIGKILL);
            }
        }
    }

    fn take_over(&mut self, i: usize, s: Successor) {
        let now = self.now;
        let pid = s.pid.expect("a ready successor was spawned");
        let old = self.procs[i].pid.take();
        if let Some(old) = old {
            self.signal(old, libc::SIGTERM);
            self.procs[i].retiring.push(Retiring {
                pid: old,
                since: now,
                killed: false,
            });
        }
        let p = &mut self.procs[i];
        // The old instance's CPU time is counted when it is reaped.
        p.cpu_live_s = 0.0;
        let from = p.generation;
        p.pid = Some(pid);
        p.generation = s.generation;
        p.model = Some(s.model.clone());
        p.state = SupervisedState::Running;
        p.restart_at = None;
        p.spawned_at = Some(s.spawned_at);
        p.last_hb = Some(now);
        p.killed_for = None;
        p.down_reason.clear();
        p.detail = s.detail;
        p.processed = s.processed;
        let name = p.name.clone();
        let ms = now.saturating_sub(s.spawned_at);
        self.log(
            &name,
            format!(
                "swap: generation {} took over after {ms} ms (model '{}'); generation {from} stopping",
                s.generation, s.model.path
            ),
        );
        self.last_swap = SwapStatus {
            generation: s.generation,
            outcome: SwapOutcome::TookOver.code(),
            process: FixedStr::new(&name),
            reason: FixedStr::empty(),
        };
    }

    /// How the last swap ended, as the `status` answer says it.
    pub(super) fn last_swap_text(&self) -> Option<String> {
        let s = &self.last_swap;
        match s.swap_outcome()? {
            SwapOutcome::None => None,
            SwapOutcome::InProgress => Some(format!("generation {} in progress", s.generation)),
            SwapOutcome::TookOver => Some(format!("generation {} took over", s.generation)),
            SwapOutcome::Failed => Some(format!(
                "generation {} failed: {}",
                s.generation,
                s.reason.as_str()
            )),
        }
    }
}
