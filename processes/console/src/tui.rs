//! The terminal console (`snapcell console`): the processes of a running
//! cell, the 250 Hz path's statistics, the snap-fit detector's latest
//! decision, and a command line to the cell.
//!
//! [`View`] and [`View::on_key`] are pure (the tests drive them with
//! ratatui's test backend); [`run`] wires them to a terminal and the cell.

use std::time::{Duration, Instant};

use ratatui::Frame;
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Modifier, Style};
use ratatui::text::Line;
use ratatui::widgets::{Block, Borders, Paragraph, Row, Table};
use shared_types::services::{CELL_STATUS, CYCLE_STATS, SNAP_DETECTION};
use shared_types::{CellStatus, CycleStats, NO_TORQUE_INPUT, SnapDetection};

use crate::{CellView, Console};

/// What a key press asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Nothing to do outside the view.
    None,
    /// Leave the console.
    Quit,
    /// Send this command line to the cell.
    Send(String),
}

/// A key, as the console understands keys.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Key {
    /// A printable character.
    Char(char),
    /// Enter.
    Enter,
    /// Escape.
    Esc,
    /// Backspace.
    Backspace,
}

/// Everything the console shows.
#[derive(Debug, Clone, Default)]
pub struct View {
    /// The cell instance.
    pub instance: String,
    /// The launcher's newest status.
    pub status: Option<CellStatus>,
    /// robot-io's newest cycle statistics.
    pub stats: Option<CycleStats>,
    /// The classifier's newest decision.
    pub snap: Option<SnapDetection>,
    /// Snaps decided since the console started.
    pub snaps: u64,
    /// The command being typed (after `:`).
    pub input: Option<String>,
    /// The cell's answer to the last command: (accepted, message).
    pub answer: Option<(bool, String)>,
    /// When the launcher's status last arrived (None: never).
    pub status_age: Option<Duration>,
}

/// The help line at the bottom.
pub const HELP: &str = "q quit · : command (e.g. perturb stop 1) · p hold the arm 1 s · S stop the cell · d demo start · m mark · e end demo · r run the corrected DMP";

/// What `d` puts on the command line: the user types the name and the hand.
pub const DEMO_START_PROMPT: &str = "demo start ";

impl View {
    /// A view of `instance` before anything arrived.
    pub fn new(instance: &str) -> Self {
        Self {
            instance: instance.into(),
            ..Self::default()
        }
    }

    /// Handles a key.
    pub fn on_key(&mut self, key: Key) -> Action {
        if let Some(input) = &mut self.input {
            match key {
                Key::Char(c) => input.push(c),
                Key::Backspace => {
                    input.pop();
                }
                Key::Esc => self.input = None,
                Key::Enter => {
                    let line = input.trim().to_string();
                    self.input = None;
                    if !line.is_empty() {
                        return Action::Send(line);
                    }
                }
            }
            return Action::None;
        }
        match key {
            Key::Char('q') | Key::Esc => Action::Quit,
            Key::Char(':') => {
                self.input = Some(String::new());
                Action::None
            }
            Key::Char('p') => Action::Send("perturb stop 1".into()),
            Key::Char('S') => Action::Send("stop".into()),
            // Lead-through: `d` asks for the demonstration's name (and its
            // hand) on the command line; `m` marks, `e` ends it.
            Key::Char('d') => {
                self.input = Some(DEMO_START_PROMPT.into());
                Action::None
            }
            Key::Char('m') => Action::Send("demo mark".into()),
            Key::Char('e') => Action::Send("demo stop".into()),
            // The corrected DMP the cell formed from the last demonstration.
            Key::Char('r') => {
                let demo = self.status.as_ref().map(|s| &s.demo);
                match demo {
                    Some(d)
                        if d.correction_state() == Some(shared_types::CorrectionState::Formed) =>
                    {
                        Action::Send(format!("dmp run {}", d.dmp.as_str()))
                    }
                    _ => {
                        self.answer = Some((
                            false,
                            "no corrected DMP yet: it is formed when a demonstration with a mark ends (d, m, e)".into(),
                        ));
                        Action::None
                    }
                }
            }
            _ => Action::None,
        }
    }

    /// Draws the whole screen.
    pub fn render(&self, f: &mut Frame) {
        let [head, procs, path, snap, cmd, help] = Layout::vertical([
            Constraint::Length(1),
            Constraint::Min(4),
            Constraint::Length(3),
            Constraint::Length(4),
            Constraint::Length(3),
            Constraint::Length(1),
        ])
        .areas(f.area());

        let mode = self.status.as_ref().map_or_else(
            || "waiting for the launcher".to_string(),
            |s| CellView::from(s).mode,
        );
        let stale = match self.status_age {
            Some(a) if a > Duration::from_secs(2) => {
                format!(" (no status for {:.0} s)", a.as_secs_f64())
            }
            _ => String::new(),
        };
        f.render_widget(
            Paragraph::new(format!(
                "snapcell · instance {} · cell {mode}{stale}",
                self.instance
            ))
            .style(Style::default().add_modifier(Modifier::BOLD)),
            head,
        );

        let rows: Vec<Row> = self
            .status
            .as_ref()
            .map(|s| {
                CellView::from(s)
                    .processes
                    .into_iter()
                    .map(|p| {
                        Row::new(vec![
                            format!("{}{}", p.name, if p.critical { "*" } else { "" }),
                            p.pid.to_string(),
                            p.state,
                            p.restarts.to_string(),
                            p.heartbeat_age_ms.map_or("-".into(), |a| a.to_string()),
                            p.detail,
                        ])
                    })
                    .collect()
            })
            .unwrap_or_default();
        let table = Table::new(
            rows,
            [
                Constraint::Length(12),
                Constraint::Length(8),
                Constraint::Length(13),
                Constraint::Length(8),
                Constraint::Length(6),
                Constraint::Min(20),
            ],
        )
        .header(
            Row::new(["PROCESS", "PID", "STATE", "RESTARTS", "HB ms", "DETAIL"])
                .style(Style::default().add_modifier(Modifier::BOLD)),
        )
        .block(
            Block::default()
                .borders(Borders::ALL)
                .title(" processes (* critical) "),
        );
        f.render_widget(table, procs);

        let path_line = match &self.stats {
            Some(s) => format!(
                "cycles {} · misses {} · overruns {} (max {:.2} ms) · state→command p50 {:.0} µs p99 {:.0} µs max {:.0} µs",
                s.cycles,
                s.misses,
                s.overruns,
                s.overrun_max_ns as f64 / 1e6,
                s.state_to_command.p50_ns as f64 / 1e3,
                s.state_to_command.p99_ns as f64 / 1e3,
                s.state_to_command.max_ns as f64 / 1e3,
            ),
            None => "no cycle statistics yet".into(),
        };
        f.render_widget(
            Paragraph::new(path_line).block(
                Block::default()
                    .borders(Borders::ALL)
                    .title(" 250 Hz path "),
            ),
            path,
        );

        let demo = self
            .status
            .as_ref()
            .map(|s| crate::DemoView::from(&s.demo))
            .filter(|d| d.state != "none");
        // A classifier without torque input (a robot over EGM) publishes
        // no decisions: its status says why, and the box says it instead.
        let no_torque = self.status.as_ref().and_then(|s| {
            s.processes()
                .iter()
                .find(|p| p.detail.as_str().starts_with(NO_TORQUE_INPUT))
                .map(|p| format!("{}: {}", p.name.as_str(), p.detail.as_str()))
        });
        let snap_line = match (&self.snap, no_torque) {
            (_, Some(line)) => line,
            (Some(d), None) => format!(
                "{} generation {} · p(snap) {:.3} · {} · {} snaps decided (since the console started: {})",
                d.detector.as_str(),
                d.model_generation,
                d.probability,
                if d.decision == 1 { "SNAP" } else { "no snap" },
                d.detections,
                self.snaps
            ),
            (None, None) => "no decision yet".into(),
        };
        // The lead-through line shares the detector's box once there is one.
        let snap_line = match demo {
            Some(d) => format!("{snap_line}\n{}", d.line()),
            None => snap_line,
        };
        f.render_widget(
            Paragraph::new(snap_line).block(
                Block::default()
                    .borders(Borders::ALL)
                    .title(" snap-fit detector "),
            ),
            snap,
        );

        let cmd_line = match (&self.input, &self.answer) {
            (Some(i), _) => Line::from(format!(":{i}▏")),
            (None, Some((true, m))) => Line::from(format!("ok: {m}")),
            (None, Some((false, m))) => Line::from(format!("refused: {m}")),
            (None, None) => Line::from("press : to send a command to the cell"),
        };
        f.render_widget(
            Paragraph::new(cmd_line)
                .block(Block::default().borders(Borders::ALL).title(" command ")),
            cmd,
        );
        f.render_widget(Paragraph::new(HELP), help);
    }
}

/// Runs the console on the terminal until `q` (or the cell is gone and the
/// user quits). Errors: no terminal, or no such cell.
pub fn run(instance: &str) -> Result<(), String> {
    use ratatui::crossterm::event::{self, Event, KeyCode, KeyEventKind};

    // A display yields to the cell: nice 10 (allowed without privilege).
    // SAFETY: plain syscall on this process.
    unsafe { libc::setpriority(libc::PRIO_PROCESS, 0, 10) };
    let console = Console::connect(instance).map_err(|e| e.to_string())?;
    // Fail before taking over the terminal when no cell runs.
    console.call("status").map_err(|e| e.to_string())?;
    let node = runtime::CellNode::new(instance, &format!("tui-{}", std::process::id()))
        .map_err(|e| e.to_string())?;
    let status = node.subscriber(CELL_STATUS).map_err(|e| e.to_string())?;
    let stats = node.subscriber(CYCLE_STATS).map_err(|e| e.to_string())?;
    let snaps = node
        .subscriber_with_buffer(SNAP_DETECTION, 64)
        .map_err(|e| e.to_string())?;

    let mut terminal = ratatui::try_init().map_err(|e| format!("no terminal: {e}"))?;
    let mut view = View::new(instance);
    let mut last_status = None::<Instant>;
    let result = loop {
        if let Some(s) = status.latest() {
            view.status = Some(s);
            last_status = Some(Instant::now());
        }
        view.status_age = last_status.map(|t| t.elapsed());
        if let Some(s) = stats.latest() {
            view.stats = Some(s);
        }
        snaps.for_each(|d| {
            // The newest generation's decisions (two run during a swap).
            if view
                .snap
                .is_none_or(|s| d.model_generation >= s.model_generation)
            {
                view.snaps += u64::from(d.decision);
                view.snap = Some(*d);
            }
        });
        if let Err(e) = terminal.draw(|f| view.render(f)) {
            break Err(format!("cannot draw: {e}"));
        }
        match event::poll(Duration::from_millis(100)) {
            Ok(true) => {}
            Ok(false) => continue,
            Err(e) => break Err(format!("terminal: {e}")),
        }
        let key = match event::read() {
            Ok(Event::Key(k)) if k.kind == KeyEventKind::Press => match k.code {
                KeyCode::Char(c) => Key::Char(c),
                KeyCode::Enter => Key::Enter,
                KeyCode::Esc => Key::Esc,
                KeyCode::Backspace => Key::Backspace,
                _ => continue,
            },
            Ok(_) => continue,
            Err(e) => break Err(format!("terminal: {e}")),
        };
        match view.on_key(key) {
            Action::None => {}
            Action::Quit => break Ok(()),
            Action::Send(line) => {
                view.answer = Some(match console.call(&line) {
                    Ok(r) => (r.ok != 0, r.message.as_str().to_string()),
                    Err(e) => (false, e.to_string()),
                });
            }
        }
    };
    ratatui::restore();
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;
    use shared_types::{CellMode, FixedStr, ProcessStatus};

    fn screen(view: &View) -> String {
        let mut t = Terminal::new(TestBackend::new(150, 24)).unwrap();
        t.draw(|f| view.render(f)).unwrap();
        let buf = t.backend().buffer().clone();
        (0..buf.area.height)
            .map(|y| {
                (0..buf.area.width)
                    .map(|x| buf[(x, y)].symbol().to_string())
                    .collect::<String>()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    #[test]
    fn shows_processes_path_and_detector() {
        let mut v = View::new("lab");
        assert!(screen(&v).contains("waiting for the launcher"));
        let mut s = CellStatus {
            mode: CellMode::Running.code(),
            n_processes: 1,
            ..CellStatus::default()
        };
        s.processes[0] = ProcessStatus {
            name: FixedStr::new("robot-io"),
            pid: 4242,
            critical: 1,
            detail: FixedStr::new("mode=running cycles=9"),
            ..s.processes[0]
        };
        v.status = Some(s);
        v.stats = Some(CycleStats {
            cycles: 2500,
            misses: 0,
            ..CycleStats::default()
        });
        v.snap = Some(SnapDetection {
            probability: 0.25,
            model_generation: 2,
            detector: FixedStr::new("rnn"),
            ..SnapDetection::default()
        });
        let text = screen(&v);
        assert!(text.contains("instance lab · cell running"), "{text}");
        assert!(
            text.contains("robot-io*") && text.contains("4242"),
            "{text}"
        );
        assert!(text.contains("mode=running cycles=9"), "{text}");
        assert!(text.contains("cycles 2500 · misses 0"), "{text}");
        assert!(
            text.contains("rnn generation 2 · p(snap) 0.250 · no snap"),
            "{text}"
        );
        assert!(!text.contains("rows"), "no demonstration yet: {text}");
        let mut s = v.status.unwrap();
        s.demo.state = shared_types::DemoState::Recording.code();
        s.demo.name = FixedStr::new("d1");
        s.demo.rows = 412;
        s.demo.mark_row = 200;
        v.status = Some(s);
        let text = screen(&v);
        assert!(
            text.contains("demo d1: recording, 412 rows, mark at row 200"),
            "{text}"
        );
    }

    #[test]
    fn a_classifier_without_torque_input_is_shown_instead_of_a_decision() {
        let mut v = View::new("egm");
        let mut s = CellStatus {
            mode: CellMode::Running.code(),
            n_processes: 1,
            ..CellStatus::default()
        };
        let detail =
            "no torque input (backend egm): no decisions; states=2500 detector=torque-rate";
        s.processes[0] = ProcessStatus {
            name: FixedStr::new("classifier"),
            pid: 4343,
            detail: FixedStr::new(detail),
            ..s.processes[0]
        };
        v.status = Some(s);
        let text = screen(&v);
        assert!(
            text.contains(&format!("classifier: {detail}")),
            "the detector's box says it: {text}"
        );
        assert!(!text.contains("no decision yet"), "{text}");
        // With torques, the box shows the newest decision as before.
        s.processes[0].detail = FixedStr::new("detector=torque-rate detections=0 rejected=0");
        v.status = Some(s);
        v.snap = Some(SnapDetection {
            probability: 0.5,
            detector: FixedStr::new("torque-rate"),
            ..SnapDetection::default()
        });
        let text = screen(&v);
        assert!(
            text.contains("torque-rate generation 0 · p(snap) 0.500 · no snap"),
            "{text}"
        );
        assert!(!text.contains(NO_TORQUE_INPUT), "{text}");
    }

    #[test]
    fn keys_make_commands() {
        let mut v = View::new("lab");
        assert_eq!(
            v.on_key(Key::Char('p')),
            Action::Send("perturb stop 1".into())
        );
        assert_eq!(
            v.on_key(Key::Char('s')),
            Action::None,
            "lower-case s never stops the cell"
        );
        assert_eq!(v.on_key(Key::Char('S')), Action::Send("stop".into()));
        assert_eq!(v.on_key(Key::Char(':')), Action::None);
        for c in "statuz".chars() {
            v.on_key(Key::Char(c));
        }
        v.on_key(Key::Backspace);
        v.on_key(Key::Char('s'));
        assert!(screen(&v).contains(":status"));
        assert_eq!(
            v.on_key(Key::Char('q')),
            Action::None,
            "q is typed, not quit, in the command line"
        );
        v.on_key(Key::Backspace);
        assert_eq!(v.on_key(Key::Enter), Action::Send("status".into()));
        // Lead-through: d asks for the name and hand, m marks, e ends.
        assert_eq!(v.on_key(Key::Char('d')), Action::None);
        assert_eq!(v.input.as_deref(), Some("demo start "));
        for c in "d1 --hand h.csv".chars() {
            v.on_key(Key::Char(c));
        }
        assert_eq!(
            v.on_key(Key::Enter),
            Action::Send("demo start d1 --hand h.csv".into())
        );
        assert_eq!(v.on_key(Key::Char('m')), Action::Send("demo mark".into()));
        assert_eq!(v.on_key(Key::Char('e')), Action::Send("demo stop".into()));
        // `r` runs the corrected DMP once the cell formed one.
        assert_eq!(v.on_key(Key::Char('r')), Action::None);
        assert!(
            matches!(&v.answer, Some((false, m)) if m.contains("no corrected DMP yet")),
            "{:?}",
            v.answer
        );
        let mut s = shared_types::CellStatus::default();
        s.demo.correction_state = shared_types::CorrectionState::Formed.code();
        s.demo.dmp = FixedStr::new("d1-dmp");
        v.status = Some(s);
        assert_eq!(
            v.on_key(Key::Char('r')),
            Action::Send("dmp run d1-dmp".into())
        );
        assert_eq!(v.on_key(Key::Char(':')), Action::None);
        assert_eq!(
            v.on_key(Key::Esc),
            Action::None,
            "Esc leaves the command line"
        );
        assert_eq!(v.on_key(Key::Char('q')), Action::Quit);
        v.answer = Some((false, "unknown command 'fly'".into()));
        assert!(screen(&v).contains("refused: unknown command 'fly'"));
    }
}
