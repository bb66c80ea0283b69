//! Commands from clients (`snapcell ctl`), as the core decides them.
//!
//! The shell parses the line and reads the files it names (a DMP file, a
//! model) — effects — and hands the core a [`Request`]. The core checks
//! what depends on the cell's state, sends commands to the processes, and
//! answers; every command but `status` is logged.

use shared_types::{CommandKind, CommandResponse, FixedStr};

use super::{Action, Core, PendingSend, SwappedModel};

/// The most DMP files `dmp run` keeps queued or running at a time (a
/// restarted dmp is handed them; finished ones are dropped).
pub const MAX_QUEUED: usize = 32;

/// A client's command, with the files it names already read and checked.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// Report the processes.
    Status,
    /// Safe stop, then ordered shutdown.
    Stop,
    /// Perturb the simulated arm (robot-io carries it out).
    Perturb {
        /// Stop or move.
        kind: CommandKind,
        /// Duration (s).
        seconds: f64,
        /// Imposed velocity (move).
        velocity: f64,
        /// Joints (empty: all).
        joints: Vec<u32>,
    },
    /// Queue the primitive of a checked DMP file (its absolute path).
    DmpRun {
        /// The file.
        file: String,
    },
    /// Hot-swap process (or role) `target` onto a checked model.
    Swap {
        /// Process name or role.
        target: String,
        /// The model.
        model: SwappedModel,
    },
    /// Start process (or role) `target` again: it is down (refused its
    /// input, or failed for good while the cell runs on).
    Restart {
        /// Process name or role.
        target: String,
    },
    /// Start a lead-through demonstration (its name free in the library,
    /// its hand file checked).
    DemoStart {
        /// Its name.
        name: String,
        /// Its arguments, for robot-io.
        text: String,
        /// What the hand is (for the answer).
        hand: String,
    },
    /// The mark of the running demonstration.
    DemoMark,
    /// End the running demonstration.
    DemoStop,
    /// Start a recording (its name checked: a file name free in
    /// `logger.directory`).
    RecordStart {
        /// Its name.
        name: String,
        /// Its file once finished (absolute).
        file: String,
    },
    /// Finish the running recording.
    RecordStop,
    /// Refused before it reached the core (bad syntax, a bad file).
    Refused(String),
}

impl Core {
    /// A perturbation's joints must exist on this arm, and a push's
    /// velocity lie within the velocity limit of every joint it pushes.
    fn perturb_check(
        &self,
        kind: CommandKind,
        velocity: f64,
        joints: &[u32],
    ) -> Result<(), String> {
        if let Some(j) = joints.iter().find(|&&j| j >= self.joints) {
            return Err(format!(
                "joint {j} is out of range 0..={} (the arm has {} joints)",
                self.joints - 1,
                self.joints
            ));
        }
        if kind != CommandKind::PerturbMove {
            return Ok(());
        }
        let all: Vec<u32> = (0..self.joints).collect();
        let pushed = if joints.is_empty() { &all[..] } else { joints };
        let vmax = pushed
            .iter()
            .map(|&j| self.max_velocity[j as usize])
            .fold(f64::INFINITY, f64::min);
        if velocity.is_finite() && velocity.abs() <= vmax {
            Ok(())
        } else {
            let v = crate::commands::show(vmax);
            Err(format!(
                "velocity {} rad/s is out of range [-{v}, {v}] rad/s (robot.max_velocity of the pushed joints)",
                crate::commands::show(velocity)
            ))
        }
    }

    pub(super) fn request(&mut self, line: &str, request: Request) {
        let result = match request {
            Request::Status => Ok(match self.last_swap_text() {
                Some(w) => format!("ok; last swap: {w}"),
                None => "ok".into(),
            }),
            Request::Stop => {
                self.ask_stop("ctl stop".into());
                Ok("stopping: safe stop, then ordered shutdown".into())
            }
            Request::Perturb {
                kind,
                seconds,
                velocity,
                joints,
            } => match self.perturb_check(kind, velocity, &joints) {
                Err(e) => Err(e),
                Ok(()) => {
                    let ok = if kind == CommandKind::PerturbMove {
                        format!("pushing the arm at {velocity} for {seconds} s")
                    } else {
                        format!("holding the arm for {seconds} s")
                    };
                    let mask = joints.iter().fold(0u32, |m, j| m | (1 << j));
                    self.send(
                        line,
                        kind,
                        mask,
                        [seconds, velocity, 0.0, 0.0],
                        String::new(),
                        ok,
                        "robot-io did not take the command",
                        None,
                    );
                    return;
                }
            },
            Request::DmpRun { .. } if self.demo_active => Err(format!(
                "the arm is in lead-through (demonstration '{}'): end it first (demo stop)",
                self.demo.name
            )),
            Request::DemoStart { name, text, hand } => match self.demo_start_check() {
                Err(e) => Err(e),
                Ok(()) => {
                    let ok = format!(
                        "demonstration '{name}' started: the arm is released to the hand ({hand}); `demo mark` marks the separation point, `demo stop` ends it (a scripted hand ends by itself at its last row)"
                    );
                    self.send(
                        line,
                        CommandKind::DemoStart,
                        0,
                        [0.0; 4],
                        text,
                        ok,
                        "robot-io did not take the command",
                        None,
                    );
                    return;
                }
            },
            Request::DemoMark | Request::DemoStop if !self.demo_active => Err(self.no_demo()),
            Request::DemoMark => {
                let ok = format!(
                    "mark sent to demonstration '{}': at the row robot-io records when it takes it (the last mark wins; `snapcell status` shows it)",
                    self.demo.name
                );
                self.send(
                    line,
                    CommandKind::DemoMark,
                    0,
                    [0.0; 4],
                    String::new(),
                    ok,
                    "robot-io did not take the command",
                    None,
                );
                return;
            }
            Request::DemoStop => {
                let ok = format!(
                    "demonstration '{}' ends: robot-io hands it to its writer for the DMP library (`snapcell status` shows where it was stored)",
                    self.demo.name
                );
                self.send(
                    line,
                    CommandKind::DemoStop,
                    0,
                    [0.0; 4],
                    String::new(),
                    ok,
                    "robot-io did not take the command",
                    None,
                );
                return;
            }
            Request::DmpRun { .. } if self.queued.len() >= MAX_QUEUED => Err(format!(
                "the dmp queue is full: {} primitives queued or running (at most {MAX_QUEUED}); queue more once one has finished",
                self.queued.len()
            )),
            Request::DmpRun { file } => {
                let ok = format!("queued the primitive of '{file}'");
                self.send(
                    line,
                    CommandKind::DmpRun,
                    0,
                    [0.0; 4],
                    file.clone(),
                    ok,
                    "dmp did not take the command",
                    Some(file),
                );
                return;
            }
            Request::Swap { target, model } => match self.swap_target(&target) {
                Ok((i, generation)) => {
                    let what = format!(
                        "swapping the {} to '{}' (generation {generation}); it takes over when ready",
                        self.procs[i].name, model.path
                    );
                    self.swap_begin(i, generation, model);
                    self.answer(line, Ok(what), generation);
                    return;
                }
                Err(e) => Err(e),
            },
            Request::Restart { target } => self.restart_asked(&target),
            Request::RecordStart { name, file } => match self.record_start_check() {
                Err(e) => Err(e),
                Ok(()) => {
                    let ok = format!(
                        "recording '{name}' to {file} (written as {file}.part until `record stop`; `snapcell status` lists it)"
                    );
                    self.send(
                        line,
                        CommandKind::RecordStart,
                        0,
                        [0.0; 4],
                        name,
                        ok,
                        "the logger did not take the command",
                        None,
                    );
                    return;
                }
            },
            Request::RecordStop => match (&self.record_active, self.logger_check()) {
                (None, _) => Err(self.no_recording()),
                (Some(_), Err(e)) => Err(e),
                (Some(name), Ok(())) => {
                    let ok = format!(
                        "recording '{name}' stops: the logger finishes its file and renames it to .mcap (`snapcell status` shows it done)"
                    );
                    self.send(
                        line,
                        CommandKind::RecordStop,
                        0,
                        [0.0; 4],
                        String::new(),
                        ok,
                        "the logger did not take the command",
                        None,
                    );
                    return;
                }
            },
            Request::Refused(why) => Err(why),
        };
        self.answer(line, result, 0);
    }

    /// Whether a demonstration may start now: the cell runs, none is under
    /// way or being stored, and the dmp is not running a primitive (a
    /// demonstration starts from rest).
    fn demo_start_check(&self) -> Result<(), String> {
        use shared_types::{DemoState, MotionStatus};
        if self.mode != shared_types::CellMode::Running {
            return Err(format!(
                "the cell is {}: a demonstration needs a running cell",
                self.mode
            ));
        }
        if self.demo_active {
            return Err(format!(
                "demonstration '{}' is under way ({}, {} rows): end it first (demo stop)",
                self.demo.name,
                self.demo.demo_state().map_or("starting", |s| s.as_str()),
                self.demo.rows
            ));
        }
        if self.demo.demo_state() == Some(DemoState::Storing) {
            return Err(format!(
                "demonstration '{}' is still being stored; try again in a moment",
                self.demo.name
            ));
        }
        if self.motion_status == Some(MotionStatus::Executing) {
            return Err(
                "the dmp is running a primitive: a demonstration starts with the arm at rest (wait until it is done)"
                    .into(),
            );
        }
        Ok(())
    }

    /// The refusal of a mark or stop without a demonstration.
    fn no_demo(&self) -> String {
        use shared_types::DemoState;
        let last = match self.demo.demo_state() {
            Some(s @ (DemoState::Stored | DemoState::Failed)) => format!(
                " (the last one, '{}', {s}: {})",
                self.demo.name, self.demo.result
            ),
            Some(DemoState::Storing) => {
                format!(" (the last one, '{}', is being stored)", self.demo.name)
            }
            _ => String::new(),
        };
        format!(
            "no demonstration is under way{last}; start one: demo start NAME --hand FILE.csv | --operator --target Q0,.."
        )
    }

    /// Whether the cell's logger runs and so can take a record command.
    fn logger_check(&self) -> Result<(), String> {
        use runtime::config::Role;
        use shared_types::SupervisedState;
        let Some(p) = self.procs.iter().find(|p| p.cfg.role == Role::Logger) else {
            return Err("the cell has no logger process: nothing can record".into());
        };
        if p.state != SupervisedState::Running {
            return Err(format!(
                "the logger '{}' is {}: a recording needs it running",
                p.name, p.state
            ));
        }
        Ok(())
    }

    /// Whether a recording may start now: the logger runs and none is
    /// under way.
    fn record_start_check(&self) -> Result<(), String> {
        self.logger_check()?;
        if let Some(name) = &self.record_active {
            let more = self
                .recordings
                .list()
                .iter()
                .find(|r| r.name.as_str() == name)
                .map(|r| format!(" ({}, {} messages, {})", r.file, r.messages, r.state_name()))
                .unwrap_or_default();
            return Err(format!(
                "recording '{name}' is under way{more}: stop it first (record stop)"
            ));
        }
        Ok(())
    }

    /// The refusal of a stop without a recording.
    fn no_recording(&self) -> String {
        let last = match self.recordings.list().last() {
            Some(r) => format!(
                " (the last one, '{}', {}: {}{})",
                r.name,
                r.state_name(),
                r.file,
                if r.reason.as_str().is_empty() {
                    String::new()
                } else {
                    format!("; {}", r.reason)
                }
            ),
            None => String::new(),
        };
        format!("no recording is under way{last}; start one: record start [NAME]")
    }

    /// The logger's newest status: its entries replace the launcher's of
    /// the same name, new ones are added.
    pub(super) fn recordings_said(&mut self, r: &shared_types::RecordingStatus) {
        for e in r.list() {
            match self.recordings.get_mut(e.name.as_str()) {
                // A dead logger's recording stays failed (a sample it sent
                // before it died may still arrive).
                Some(_) if e.is_active() && self.died_in.iter().any(|n| n == e.name.as_str()) => {}
                Some(mine) => *mine = *e,
                None => self.recordings.push(*e),
            }
        }
        if r.commands_taken >= self.record_sent {
            self.record_active = r.active().map(|a| a.name.to_string());
        }
    }

    /// The logger exited: a recording it was writing ends failed, its
    /// `.part` file readable up to its last checkpoint; a new logger
    /// counts its commands from 0.
    pub(super) fn logger_exited(&mut self, reason: &str) {
        let n = self.recordings.n as usize;
        let mut failed = Vec::new();
        for e in &mut self.recordings.recordings[..n.min(shared_types::MAX_RECORDINGS)] {
            if e.is_active() || e.recording_state() == Some(shared_types::RecordingState::Stopping)
            {
                e.state = shared_types::RecordingState::Failed.code();
                e.reason = FixedStr::new(&format!(
                    "the logger exited while recording ({reason}): {} holds it up to its last checkpoint (at most 100 ms before)",
                    e.file
                ));
                failed.push(e.name.to_string());
            }
        }
        for name in failed {
            self.log(
                "cell",
                format!("recording '{name}' failed: the logger exited while writing it"),
            );
            self.died_in.push(name);
        }
        self.record_sent = 0;
        self.record_active = None;
    }

    #[allow(clippy::too_many_arguments)]
    fn send(
        &mut self,
        line: &str,
        kind: CommandKind,
        joints: u32,
        args: [f64; 4],
        text: String,
        ok: String,
        not_taken: &str,
        queue: Option<String>,
    ) {
        self.pending = Some(PendingSend {
            line: line.into(),
            ok,
            not_taken: not_taken.into(),
            queue,
            kind,
            record: (kind == CommandKind::RecordStart).then(|| text.clone()),
        });
        self.out.push(Action::SendCommand {
            kind,
            joints,
            args,
            text,
        });
    }

    pub(super) fn command_sent(&mut self, taken: bool) {
        let Some(p) = self.pending.take() else {
            return;
        };
        let result = if taken {
            if let Some(f) = p.queue {
                self.queued.push(f);
            }
            match p.kind {
                CommandKind::RecordStart => {
                    self.record_sent += 1;
                    self.record_active = p.record;
                }
                CommandKind::RecordStop => {
                    self.record_sent += 1;
                    self.record_active = None;
                }
                CommandKind::DemoStart => {
                    self.demo_sent += 1;
                    self.demo_active = true;
                }
                CommandKind::DemoStop => {
                    self.demo_sent += 1;
                    self.demo_active = false;
                }
                CommandKind::DemoMark => self.demo_sent += 1,
                _ => {}
            }
            Ok(p.ok)
        } else {
            Err(p.not_taken)
        };
        self.answer(&p.line, result, 0);
    }

    fn answer(&mut self, line: &str, result: Result<String, String>, generation: u32) {
        let (ok, message) = match result {
            Ok(m) => (true, m),
            Err(m) => (false, m),
        };
        if line.split_whitespace().next() != Some("status") {
            let what = format!(
                "command '{line}': {}{message}",
                if ok { "" } else { "refused: " }
            );
            self.log("cell", what);
        }
        let cell = self.status();
        self.out.push(Action::Answer(Box::new(CommandResponse {
            ok: u32::from(ok),
            generation,
            message: FixedStr::new(&message),
            cell,
        })));
    }
}
