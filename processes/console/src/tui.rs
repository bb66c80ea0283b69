//! The terminal console (`snapcell console`): the processes of a running
//! cell, the 250 Hz path's statistics, charts of the joint torques and the
//! snap-fit detector's ŷ₁ over the last seconds, the task step and how the
//! last press ended, the recording, and a command line to the cell.
//!
//! [`View`] and [`View::on_key`] are pure (the tests drive them with
//! ratatui's test backend); [`run`] wires them to a terminal and the cell.

use std::time::{Duration, Instant};

use ratatui::Frame;
use ratatui::layout::{Constraint, Layout, Rect};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{
    Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph, Row, Table, Wrap,
};
use shared_types::services::{
    CELL_STATUS, CYCLE_STATS, JOINT_STATE, PRESS_RESULT, SNAP_DETECTION, SNAP_TRUTH, TASK_STEP,
};
use shared_types::{CellStatus, CycleStats, NO_TORQUE_INPUT, SnapDetection, TaskStep};

use crate::panels::{self, Presses};
use crate::plots::Traces;
use crate::{CellView, Console};

/// The key that starts a recording, or stops the one under way.
pub const RECORD_KEY: char = 'R';

/// States the console buffers per drain: at 250 Hz a second (the most the
/// topic allows), so a console held up for less than that loses nothing;
/// beyond it the oldest are overwritten (never waited for) and counted.
pub const STATE_BUFFER: usize = 256;

/// The colours of joints 1..7 in the torque chart.
const JOINT_COLOURS: [Color; 7] = [
    Color::LightRed,
    Color::LightGreen,
    Color::LightYellow,
    Color::LightBlue,
    Color::LightMagenta,
    Color::LightCyan,
    Color::White,
];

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
    /// The torques and ŷ₁ of the last seconds.
    pub traces: Traces,
    /// dmp's current task step (None: none published).
    pub task: Option<TaskStep>,
    /// How the last press ended.
    pub presses: Presses,
    /// The torque chart shows each joint minus its mean over the window
    /// (`z` toggles absolute torques).
    pub centred: bool,
    /// States the console lost because it fell behind (its buffer full).
    pub lost_states: u64,
    /// Decisions it lost the same way.
    pub lost_decisions: u64,
}

/// The help line at the bottom.
pub const HELP: &str = "q quit · : command · p hold the arm 1 s · S stop the cell · d demo start · m mark · e end demo · r run the corrected DMP · R record · z torque view";

/// What `d` puts on the command line: the user types the name and the hand.
pub const DEMO_START_PROMPT: &str = "demo start ";

impl View {
    /// A view of `instance` before anything arrived.
    pub fn new(instance: &str) -> Self {
        Self {
            instance: instance.into(),
            centred: true,
            ..Self::default()
        }
    }

    /// Takes a decision of the classifier: the newest generation's (two
    /// decide during a swap) is the one shown, and every one is charted.
    pub fn on_detection(&mut self, d: &SnapDetection) {
        if self
            .snap
            .is_none_or(|s| d.model_generation >= s.model_generation)
        {
            self.snaps += u64::from(d.decision);
            self.snap = Some(*d);
        }
        self.traces.push_detection(d);
    }

    /// What the record key asks for: stop the recording under way, or
    /// start one (named by the cell: `INSTANCE-TIME`).
    fn record_toggle(&self) -> Action {
        let active = self
            .status
            .as_ref()
            .is_some_and(|s| s.recordings.active().is_some());
        Action::Send(
            if active {
                "record stop"
            } else {
                "record start"
            }
            .into(),
        )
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
            Key::Char(RECORD_KEY) => self.record_toggle(),
            Key::Char('z') => {
                self.centred = !self.centred;
                Action::None
            }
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

    /// The detector's line: its newest decision, or why there is none.
    fn detector_line(&self) -> String {
        // A classifier without torque input (a robot over EGM) publishes
        // no decisions: its status says why, and the box says it instead.
        let no_torque = self.status.as_ref().and_then(|s| {
            s.processes()
                .iter()
                .find(|p| p.detail.as_str().starts_with(NO_TORQUE_INPUT))
                .map(|p| format!("{}: {}", p.name.as_str(), p.detail.as_str()))
        });
        match (&self.snap, no_torque) {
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
        }
    }

    /// The lines of the task, detector and recording panel.
    fn panel_lines(&self) -> Vec<String> {
        let mut lines = vec![self.detector_line()];
        if let Some(d) = self
            .status
            .as_ref()
            .map(|s| crate::DemoView::from(&s.demo))
            .filter(|d| d.state != "none")
        {
            lines.push(d.line());
        }
        lines.push(panels::step_line(self.task.as_ref()));
        lines.push(self.presses.line(self.traces.dt()));
        lines.push(panels::recording_line(self.status.as_ref(), RECORD_KEY));
        if self.lost_states + self.lost_decisions > 0 {
            lines.push(format!(
                "the console fell behind: it lost {} states and {} decisions (the cell did not wait for it)",
                self.lost_states, self.lost_decisions
            ));
        }
        lines
    }

    /// Draws the whole screen.
    pub fn render(&self, f: &mut Frame) {
        let n_procs = self.status.as_ref().map_or(0, |s| s.processes().len());
        let mut panel = self.panel_lines();
        let plan = Plan::new(f.area(), n_procs, &panel);
        if let Some(why) = &plan.hidden {
            panel.push(why.clone());
        }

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
            plan.head,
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
        f.render_widget(table, plan.procs);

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
            plan.path,
        );

        if let Some(area) = plan.torques {
            self.render_torques(f, area);
        }
        if let Some(area) = plan.probability {
            self.render_probability(f, area);
        }
        f.render_widget(
            Paragraph::new(panel.join("\n"))
                .wrap(Wrap { trim: false })
                .block(
                    Block::default()
                        .borders(Borders::ALL)
                        .title(" snap-fit detector · task · recording "),
                ),
            plan.panel,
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
            plan.cmd,
        );
        f.render_widget(Paragraph::new(HELP).wrap(Wrap { trim: true }), plan.help);
    }

    /// The seven joint torques over the window, one colour each.
    fn render_torques(&self, f: &mut Frame, area: Rect) {
        let w = self.traces.window_s();
        let series = self.traces.torque_series(self.centred);
        let mut title = vec![Span::raw(if self.centred {
            format!(" joint torques (Nm), each minus its mean over {w:.0} s (z: absolute) · now:")
        } else {
            format!(" joint torques (Nm) over {w:.0} s (z: centred) · now:")
        })];
        match self.traces.latest() {
            Some(now) => {
                for (j, t) in now.iter().take(self.traces.joints()).enumerate() {
                    title.push(Span::styled(
                        format!(" τ{} {t:.2}", j + 1),
                        Style::default().fg(JOINT_COLOURS[j % JOINT_COLOURS.len()]),
                    ));
                }
            }
            None => title.push(Span::raw(" no states yet")),
        }
        title.push(Span::raw(" "));
        let datasets = series
            .points
            .iter()
            .enumerate()
            .map(|(j, p)| {
                Dataset::default()
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(Style::default().fg(JOINT_COLOURS[j % JOINT_COLOURS.len()]))
                    .data(p)
            })
            .collect();
        let [lo, hi] = series.y_bounds;
        let chart = Chart::new(datasets)
            .block(
                Block::default()
                    .borders(Borders::ALL)
                    .title(Line::from(title)),
            )
            .x_axis(time_axis(w))
            .y_axis(Axis::default().bounds(series.y_bounds).labels([
                format!("{lo:.2}"),
                format!("{:.2}", (lo + hi) / 2.0),
                format!("{hi:.2}"),
            ]));
        f.render_widget(chart, area);
    }

    /// ŷ₁ over the window, the threshold, and the positive decisions.
    fn render_probability(&self, f: &mut Frame, area: Rect) {
        let w = self.traces.window_s();
        let (series, positives) = self.traces.probability_series();
        let thr = self.traces.threshold();
        let threshold = [(-w, thr), (0.0, thr)];
        let mut datasets = vec![
            Dataset::default()
                .marker(Marker::Braille)
                .graph_type(GraphType::Line)
                .style(Style::default().fg(Color::LightYellow))
                .data(&series.points[0]),
        ];
        if thr > 0.0 {
            datasets.push(
                Dataset::default()
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(Style::default().fg(Color::Red))
                    .data(&threshold),
            );
        }
        datasets.push(
            Dataset::default()
                .marker(Marker::Dot)
                .graph_type(GraphType::Scatter)
                .style(
                    Style::default()
                        .fg(Color::LightRed)
                        .add_modifier(Modifier::BOLD),
                )
                .data(&positives),
        );
        let generation = self.snap.map_or_else(String::new, |d| {
            format!(", generation {}", d.model_generation)
        });
        let title = if thr > 0.0 {
            format!(" ŷ₁ = p(snap){generation} · threshold {thr:.2} (red) · • decided snap ")
        } else {
            format!(" ŷ₁ = p(snap){generation} · • decided snap ")
        };
        let mut labels = vec!["0".to_string()];
        if thr > 0.0 {
            labels.push(format!("{thr:.2}"));
        }
        labels.push("1".into());
        let chart = Chart::new(datasets)
            .block(Block::default().borders(Borders::ALL).title(title))
            .x_axis(time_axis(w))
            .y_axis(Axis::default().bounds([0.0, 1.0]).labels(labels));
        f.render_widget(chart, area);
    }
}

/// The x axis of both charts: seconds before now.
fn time_axis(w: f64) -> Axis<'static> {
    Axis::default().bounds([-w, 0.0]).labels([
        format!("-{w:.0} s"),
        format!("-{:.1} s", w / 2.0),
        "now".to_string(),
    ])
}

/// The torque chart needs at least this many rows to be read.
const TORQUE_MIN_ROWS: u16 = 8;
/// ŷ₁'s chart likewise.
const PROBABILITY_MIN_ROWS: u16 = 6;
/// From this width on ŷ₁'s chart and the panel share a row.
const SIDE_BY_SIDE_COLUMNS: u16 = 120;

/// Where each part of the screen goes. The charts take what the text
/// leaves, and are left out (saying so) where they would be unreadable.
#[derive(Debug, Clone, PartialEq)]
struct Plan {
    head: Rect,
    procs: Rect,
    path: Rect,
    torques: Option<Rect>,
    probability: Option<Rect>,
    panel: Rect,
    cmd: Rect,
    help: Rect,
    /// Why the charts are not drawn.
    hidden: Option<String>,
}

/// Rows `lines` take when wrapped into `width` columns (inside a border).
fn wrapped_rows(lines: &[String], width: u16) -> u16 {
    let inner = usize::from(width.saturating_sub(2)).max(1);
    lines
        .iter()
        .map(|l| l.chars().count().div_ceil(inner).max(1) as u16)
        .sum()
}

impl Plan {
    fn new(area: Rect, n_procs: usize, panel: &[String]) -> Self {
        let (w, h) = (area.width, area.height);
        let help_rows = if HELP.chars().count() > usize::from(w) {
            2
        } else {
            1
        };
        let fixed = 1 + 3 + 3 + help_rows;
        let procs = (n_procs as u16 + 3).clamp(4, 12);
        let wide = w >= SIDE_BY_SIDE_COLUMNS;
        let panel_w = if wide { w / 2 } else { w };
        let panel_h = wrapped_rows(panel, panel_w) + 2;
        let below_torques = if wide {
            panel_h.max(PROBABILITY_MIN_ROWS)
        } else {
            panel_h + PROBABILITY_MIN_ROWS
        };
        let needed = fixed + procs + TORQUE_MIN_ROWS + below_torques;
        if h < needed {
            let panel_h = panel_h + 1;
            let [head, procs, path, panel, cmd, help] = Layout::vertical([
                Constraint::Length(1),
                Constraint::Min(4),
                Constraint::Length(3),
                Constraint::Length(panel_h),
                Constraint::Length(3),
                Constraint::Length(help_rows),
            ])
            .areas(area);
            return Plan {
                head,
                procs,
                path,
                torques: None,
                probability: None,
                panel,
                cmd,
                help,
                hidden: Some(format!(
                    "charts hidden: the terminal is {w}×{h}; they need {needed} lines (160×40 shows them)"
                )),
            };
        }
        let charts = h - fixed - procs;
        let [head, procs, path, charts_area, cmd, help] = Layout::vertical([
            Constraint::Length(1),
            Constraint::Length(procs),
            Constraint::Length(3),
            Constraint::Length(charts),
            Constraint::Length(3),
            Constraint::Length(help_rows),
        ])
        .areas(area);
        let (torques, probability, panel) = if wide {
            let bottom = below_torques.max(charts * 2 / 5);
            let [t, b] = Layout::vertical([
                Constraint::Length(charts - bottom),
                Constraint::Length(bottom),
            ])
            .areas(charts_area);
            let [p, panel] =
                Layout::horizontal([Constraint::Length(w - panel_w), Constraint::Length(panel_w)])
                    .areas(b);
            (t, p, panel)
        } else {
            let prob = PROBABILITY_MIN_ROWS.max((charts - panel_h) * 2 / 5);
            let [t, p, panel] = Layout::vertical([
                Constraint::Length(charts - panel_h - prob),
                Constraint::Length(prob),
                Constraint::Length(panel_h),
            ])
            .areas(charts_area);
            (t, p, panel)
        };
        Plan {
            head,
            procs,
            path,
            torques: Some(torques),
            probability: Some(probability),
            panel,
            cmd,
            help,
            hidden: None,
        }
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
    // The 250 Hz topics without a listener (robot-io and the classifier
    // have no one more to wake) and with a second's buffer: the console
    // drains them at its own pace, and what it cannot hold is overwritten
    // in its buffer, counted by the gaps, and said on the screen.
    let states = node
        .subscriber_polled(JOINT_STATE, STATE_BUFFER)
        .map_err(|e| e.to_string())?
        .count_gaps(|s| s.seq);
    let snaps = node
        .subscriber_polled(SNAP_DETECTION, STATE_BUFFER)
        .map_err(|e| e.to_string())?
        .count_gaps(|d| d.state_seq);
    // Rare events: the topics' own buffers.
    let press_results = node.subscriber(PRESS_RESULT).map_err(|e| e.to_string())?;
    let truths = node.subscriber(SNAP_TRUTH).map_err(|e| e.to_string())?;
    let task_steps = node.subscriber(TASK_STEP).map_err(|e| e.to_string())?;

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
        states.for_each(|s| view.traces.push_state(s));
        snaps.for_each(|d| view.on_detection(d));
        // Truth before results: a press's snap is published before it ends.
        truths.for_each(|t| view.presses.on_truth(t));
        press_results.for_each(|r| view.presses.on_result(r));
        if let Some(t) = task_steps.latest() {
            view.task = Some(t);
        }
        view.lost_states = states.counters().dropped();
        view.lost_decisions = snaps.counters().dropped();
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
        text(&draw(view, 150, 24))
    }

    fn draw(view: &View, w: u16, h: u16) -> ratatui::buffer::Buffer {
        let mut t = Terminal::new(TestBackend::new(w, h)).unwrap();
        t.draw(|f| view.render(f)).unwrap();
        t.backend().buffer().clone()
    }

    fn text(buf: &ratatui::buffer::Buffer) -> String {
        (0..buf.area.height)
            .map(|y| {
                (0..buf.area.width)
                    .map(|x| buf[(x, y)].symbol().to_string())
                    .collect::<String>()
            })
            .collect::<Vec<_>>()
            .join("\n")
    }

    /// The row of the screen that holds `what` (its first).
    fn row_of(buf: &ratatui::buffer::Buffer, what: &str) -> u16 {
        let t = text(buf);
        t.lines()
            .position(|l| l.contains(what))
            .unwrap_or_else(|| panic!("no '{what}' on the screen:\n{t}")) as u16
    }

    /// Braille cells (a chart's line) in rows `rows` and columns `cols`,
    /// by colour.
    fn braille(
        buf: &ratatui::buffer::Buffer,
        rows: std::ops::Range<u16>,
        cols: std::ops::Range<u16>,
    ) -> std::collections::HashMap<Color, usize> {
        let mut by = std::collections::HashMap::new();
        for y in rows {
            for x in cols.clone() {
                let c = &buf[(x, y)];
                if c.symbol()
                    .chars()
                    .next()
                    .is_some_and(|ch| ('\u{2801}'..='\u{28ff}').contains(&ch))
                {
                    *by.entry(c.fg).or_insert(0) += 1;
                }
            }
        }
        by
    }

    /// A cell of five processes, running, recording `rec` if given.
    fn running_status(rec: Option<shared_types::RecordingState>) -> CellStatus {
        let mut s = CellStatus {
            mode: CellMode::Running.code(),
            n_processes: 5,
            ..CellStatus::default()
        };
        for (i, name) in ["controller", "dmp", "robot-io", "classifier", "logger"]
            .iter()
            .enumerate()
        {
            s.processes[i] = ProcessStatus {
                name: FixedStr::new(name),
                pid: 100 + i as u32,
                ..s.processes[i]
            };
        }
        if let Some(state) = rec {
            s.recordings.push(shared_types::Recording {
                name: FixedStr::new("press-1"),
                file: FixedStr::new("/rec/press-1.mcap.part"),
                state: state.code(),
                messages: 5000,
                bytes: 123_456,
                ..shared_types::Recording::default()
            });
        }
        s
    }

    /// A press cell's view: 8 s of states (joint j at 10·j Nm, a 1.5 Nm
    /// snap transient on joint 2 half a second ago), the classifier's
    /// ŷ₁ (0.9 and a decision at the snap), press 18 just ended on it,
    /// the retract running, recording.
    fn press_view() -> View {
        let mut v = View::new("press");
        v.status = Some(running_status(Some(
            shared_types::RecordingState::Recording,
        )));
        for seq in 1..=2000u64 {
            let mut s = shared_types::JointState::zeroed(7);
            s.seq = seq;
            s.sim_time = (seq - 1) as f64 * 0.004;
            // Each joint its own slow wave, so that no line hides another.
            for j in 0..7 {
                let phase = std::f64::consts::TAU * s.sim_time / 2.0 + j as f64;
                s.tau[j] = 10.0 * j as f64 + 0.1 * (j + 1) as f64 * phase.sin();
            }
            if (1872..1878).contains(&seq) {
                s.tau[1] += 1.5;
            }
            v.traces.push_state(&s);
            v.on_detection(&SnapDetection {
                state_seq: seq,
                probability: if seq == 1878 { 0.93 } else { 0.02 },
                threshold: 0.5,
                decision: u32::from(seq == 1878),
                model_generation: 1,
                detections: 54,
                detector: FixedStr::new("rnn"),
                ..SnapDetection::default()
            });
        }
        v.presses.on_truth(&shared_types::SnapTruth {
            event: shared_types::SnapTruth::SNAP,
            state_seq: 1876,
            ..shared_types::SnapTruth::default()
        });
        v.presses.on_result(&shared_types::PressResult {
            index: 17,
            outcome: shared_types::PressResult::SNAP,
            start_seq: 1000,
            stop_seq: 1879,
            detection_seq: 1878,
            generation: 1,
            ..shared_types::PressResult::default()
        });
        v.task = Some(TaskStep {
            index: 1,
            count: 2,
            kind: shared_types::StepKind::Retract.code(),
            presses: 18,
            name: FixedStr::new("retract"),
            ..TaskStep::default()
        });
        v
    }

    #[test]
    fn the_charts_draw_the_seven_torques_and_y1_with_its_threshold() {
        let v = press_view();
        let buf = draw(&v, 160, 40);
        let t = text(&buf);
        assert!(!t.contains("charts hidden"), "{t}");
        // The torque chart: its title with each joint's value now, and a
        // braille line in each joint's colour.
        let top = row_of(&buf, "joint torques (Nm), each minus its mean over 5 s");
        assert!(t.contains(" τ1 ") && t.contains(" τ7 59."), "{t}");
        let y1 = row_of(&buf, "ŷ₁ = p(snap), generation 1 · threshold 0.50");
        assert!(y1 > top + TORQUE_MIN_ROWS, "{t}");
        let lines = braille(&buf, top + 1..y1, 0..160);
        for c in JOINT_COLOURS {
            assert!(
                lines.get(&c).copied().unwrap_or(0) > 20,
                "{c:?}: {lines:?}
{t}"
            );
        }
        // ŷ₁'s chart (left half): its line, the threshold in red across
        // the whole window, and the decision as a dot.
        let bottom = row_of(&buf, " command ");
        let p = braille(&buf, y1 + 1..bottom, 0..80);
        assert!(
            p.get(&Color::LightYellow).copied().unwrap_or(0) > 20,
            "{p:?}
{t}"
        );
        assert!(
            p.get(&Color::Red).copied().unwrap_or(0) > 40,
            "{p:?}
{t}"
        );
        let dot = (y1 + 1..bottom)
            .flat_map(|y| (0..80).map(move |x| (x, y)))
            .filter(|&(x, y)| buf[(x, y)].symbol() == "•" && buf[(x, y)].fg == Color::LightRed)
            .count();
        assert_eq!(
            dot, 1,
            "one decision:
{t}"
        );
        // Absolute torques: the axis spans joint 7's 60 Nm.
        let mut v = v;
        v.on_key(Key::Char('z'));
        let t = text(&draw(&v, 160, 40));
        assert!(
            t.contains("joint torques (Nm) over 5 s (z: centred)"),
            "{t}"
        );
        let hi = v.traces.torque_series(false).y_bounds[1];
        assert!(hi > 60.0, "{hi}");
        assert!(
            t.contains(&format!("│{hi:.2}│")),
            "the axis reaches {hi:.2}: {t}"
        );
    }

    #[test]
    fn the_panel_shows_the_step_the_last_press_the_generation_and_the_recording() {
        let v = press_view();
        for (w, h) in [(160, 40), (150, 24), (100, 40)] {
            let t = text(&draw(&v, w, h));
            // The panel's columns, its wrapped lines joined again.
            let title = "┌ snap-fit detector · task · recording";
            let (top, x0) = t
                .lines()
                .enumerate()
                .find_map(|(i, l)| l.find(title).map(|b| (i, l[..b].chars().count())))
                .unwrap_or_else(|| panic!("{w}×{h}: no panel:\n{t}"));
            let flat: String = t
                .lines()
                .skip(top + 1)
                .map(|l| l.chars().skip(x0).collect::<String>())
                .take_while(|l| !l.starts_with('└'))
                .map(|l| l.trim_matches(|c| c == '│' || c == ' ').to_string())
                .collect::<Vec<_>>()
                .join(" ");
            for want in [
                "rnn generation 1 · p(snap) 0.020 · no snap",
                "step 2/2 'retract' (retract) · 18 presses ended",
                "last press #18: snap after 3.52 s, stopped +3 samples from the true snap (detected at +2), generation 1",
                "● REC 'press-1': recording, 5000 messages, 123456 bytes · R stops it",
            ] {
                assert!(
                    flat.contains(want),
                    "{w}×{h}: no '{want}':
{t}"
                );
            }
            assert_eq!(
                t.contains("charts hidden"),
                h < 40,
                "{w}×{h}:
{t}"
            );
        }
        // Too small for the charts: said, and the rest still shown.
        let t = text(&draw(&v, 150, 24));
        assert!(
            t.contains("charts hidden: the terminal is 150×24; they need"),
            "{t}"
        );
        assert!(t.contains("controller") && t.contains(" command "), "{t}");
        // Tiny: nothing panics.
        let _ = draw(&v, 20, 5);
        // A console that fell behind says so.
        let mut v = v;
        v.lost_states = 312;
        let t = text(&draw(&v, 160, 40));
        assert!(
            t.contains("the console fell behind: it lost 312 states"),
            "{t}"
        );
    }

    #[test]
    fn the_help_fits_a_160_column_terminal() {
        assert!(HELP.chars().count() <= 160, "{}", HELP.chars().count());
        let t = text(&draw(&press_view(), 160, 40));
        assert!(t.lines().last().unwrap().starts_with(HELP), "{t}");
    }

    #[test]
    fn the_record_key_starts_a_recording_or_stops_the_one_under_way() {
        let mut v = View::new("press");
        assert_eq!(
            v.on_key(Key::Char(RECORD_KEY)),
            Action::Send("record start".into()),
            "no status yet: the cell decides"
        );
        v.status = Some(running_status(None));
        assert_eq!(
            v.on_key(Key::Char(RECORD_KEY)),
            Action::Send("record start".into())
        );
        v.status = Some(running_status(Some(
            shared_types::RecordingState::Recording,
        )));
        assert_eq!(
            v.on_key(Key::Char(RECORD_KEY)),
            Action::Send("record stop".into())
        );
        v.status = Some(running_status(Some(shared_types::RecordingState::DiskFull)));
        assert_eq!(
            v.on_key(Key::Char(RECORD_KEY)),
            Action::Send("record stop".into()),
            "waiting out a full disk is still under way"
        );
        v.status = Some(running_status(Some(shared_types::RecordingState::Done)));
        assert_eq!(
            v.on_key(Key::Char(RECORD_KEY)),
            Action::Send("record start".into())
        );
        let t = text(&draw(&v, 160, 40));
        assert!(t.contains("not recording · last 'press-1': done"), "{t}");
        // Typed into the command line, R is a letter.
        v.on_key(Key::Char(':'));
        assert_eq!(v.on_key(Key::Char(RECORD_KEY)), Action::None);
        assert_eq!(v.input.as_deref(), Some("R"));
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
