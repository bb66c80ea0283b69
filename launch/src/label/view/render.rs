//! How the labelling screen draws a [`View`]: the title, the torques'
//! chart with its vertical lines, the label box and the help.

use ratatui::Frame;
use ratatui::layout::{Constraint, Layout};
use ratatui::style::{Color, Modifier, Style};
use ratatui::symbols::Marker;
use ratatui::text::{Line, Span};
use ratatui::widgets::{Axis, Block, Borders, Chart, Dataset, GraphType, Paragraph};
use snapfit::rnn::MAX_CH;

use super::{Decided, How, View};

impl View {
    /// Draws the whole screen.
    pub fn render(&self, f: &mut Frame) {
        let [head, chart, info, help] = Layout::vertical([
            Constraint::Length(1),
            Constraint::Min(8),
            Constraint::Length(7),
            Constraint::Length(2),
        ])
        .areas(f.area());
        let p = &self.presses[self.current];
        f.render_widget(
            Paragraph::new(format!(
                "snapcell label · {} · press {} of {} (index {}, states {}..={}, stopped at {} by {})",
                self.recording,
                self.current + 1,
                self.presses.len(),
                p.index,
                p.start,
                p.end,
                p.stop,
                p.outcome
            ))
            .style(Style::default().add_modifier(Modifier::BOLD)),
            head,
        );
        self.render_chart(f, chart);
        f.render_widget(
            Paragraph::new(self.info_lines())
                .block(Block::default().borders(Borders::ALL).title(" label ")),
            info,
        );
        f.render_widget(Paragraph::new(HELP), help);
    }

    /// The states shown: the whole press with its context, or the zoom
    /// around the cursor.
    pub(super) fn window(&self) -> (u64, u64) {
        let p = &self.presses[self.current];
        let (lo, hi) = (p.first, p.last());
        match self.span {
            Some(s) if s < hi - lo => {
                let a = self.cursor.saturating_sub(s / 2).max(lo);
                let b = (a + s).min(hi);
                (b.saturating_sub(s).max(lo), b)
            }
            _ => (lo, hi),
        }
    }

    fn render_chart(&self, f: &mut Frame, area: ratatui::layout::Rect) {
        const COLORS: [Color; MAX_CH] = [
            Color::Red,
            Color::Green,
            Color::Blue,
            Color::Magenta,
            Color::Cyan,
            Color::LightRed,
            Color::LightBlue,
        ];
        let p = &self.presses[self.current];
        let (lo, hi) = self.window();
        let base = p.tau[p.at(p.start)];
        let series: Vec<Vec<(f64, f64)>> = (0..self.n)
            .map(|j| {
                (lo..=hi)
                    .map(|s| (s as f64, p.tau[p.at(s)][j] - base[j]))
                    .collect()
            })
            .collect();
        let shown: Vec<usize> = (0..self.n).filter(|&j| !self.hidden[j]).collect();
        let (mut ymin, mut ymax) = shown
            .iter()
            .flat_map(|&j| series[j].iter().map(|x| x.1))
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
                (a.min(y), b.max(y))
            });
        if !ymin.is_finite() {
            (ymin, ymax) = (-1.0, 1.0);
        }
        let pad = ((ymax - ymin) * 0.05).max(0.01);
        let (ymin, ymax) = (ymin - pad, ymax + pad);
        let vline = |x: u64| vec![(x as f64, ymin), (x as f64, ymax)];
        let mut lines: Vec<(Vec<(f64, f64)>, Color)> = Vec::new();
        for (s, c) in [(p.start, Color::DarkGray), (p.end, Color::DarkGray)] {
            if (lo..=hi).contains(&s) {
                lines.push((vline(s), c));
            }
        }
        if let Some(Some(s)) = self.shown_suggestion(self.current)
            && (lo..=hi).contains(&s)
        {
            lines.push((vline(s), Color::Yellow));
        }
        if let Some(Decided { snap: Some(s), .. }) = self.labels[self.current]
            && (lo..=hi).contains(&s)
        {
            lines.push((vline(s), Color::LightGreen));
        }
        lines.push((vline(self.cursor), Color::White));
        let names = ["τ1", "τ2", "τ3", "τ4", "τ5", "τ6", "τ7"];
        let mut datasets: Vec<Dataset> = shown
            .iter()
            .map(|&j| {
                Dataset::default()
                    .name(names[j])
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(Style::default().fg(COLORS[j]))
                    .data(&series[j])
            })
            .collect();
        for (l, c) in &lines {
            datasets.push(
                Dataset::default()
                    .marker(Marker::Braille)
                    .graph_type(GraphType::Line)
                    .style(Style::default().fg(*c))
                    .data(l),
            );
        }
        let zoom = match self.span {
            Some(s) if s < p.last() - p.first => format!(" · zoom {s} states"),
            _ => String::new(),
        };
        let chart = Chart::new(datasets)
            .hidden_legend_constraints((Constraint::Percentage(30), Constraint::Percentage(90)))
            .block(Block::default().borders(Borders::ALL).title(format!(
                " joint torques − at the press's start (Nm) · states {lo}..={hi}{zoom} "
            )))
            .x_axis(
                Axis::default()
                    .bounds([lo as f64, hi.max(lo + 1) as f64])
                    .labels([
                        Span::raw(lo.to_string()),
                        Span::raw(((lo + hi) / 2).to_string()),
                        Span::raw(hi.to_string()),
                    ]),
            )
            .y_axis(Axis::default().bounds([ymin, ymax]).labels([
                Span::raw(format!("{ymin:+.2}")),
                Span::raw(format!("{ymax:+.2}")),
            ]));
        f.render_widget(chart, area);
    }

    fn info_lines(&self) -> Vec<Line<'static>> {
        let i = self.current;
        let p = &self.presses[i];
        let base = p.tau[p.at(p.start)];
        let at = p.tau[p.at(self.cursor)];
        let dtau: Vec<String> = (0..self.n)
            .map(|j| format!("τ{} {:+.3}", j + 1, at[j] - base[j]))
            .collect();
        let cursor = format!(
            "cursor {} (+{} from the start) · {}",
            self.cursor,
            self.cursor - p.start,
            dtau.join(" ")
        );
        let label = match self.labels[i] {
            None => {
                "label: none yet — Space marks the snap's peak at the cursor, n: no snap".into()
            }
            Some(d) => {
                let what = d.snap.map_or("no snap".into(), |s| format!("snap at {s}"));
                let how = match d.how {
                    How::Hand => "by hand",
                    How::Accepted => "accepted suggestion",
                    How::Loaded => "from the labels file",
                };
                format!(
                    "label: {what} ({how}) — Space moves it to the cursor, n: no snap, x clears"
                )
            }
        };
        let suggestion = match (&self.suggester, self.shown_suggestion(i)) {
            (None, _) => format!("suggestions: off ({})", self.no_suggestions),
            (Some(s), _) if !self.revealed => format!(
                "suggestions ({}): after {} more label(s) by hand",
                s.name,
                s.after.saturating_sub(self.hand_labels())
            ),
            (Some(_), Some(sug)) => {
                let (agree, of) = self.model_agreement();
                let what = sug.map_or("no snap".into(), |s| format!("snap at {s}"));
                format!(
                    "suggested: {what} — a accepts, r rejects · the model agrees with {agree} of {of} labels by hand (habit offset {:+})",
                    self.offset
                )
            }
            (Some(_), None) if self.rejected[i] && self.labels[i].is_none() => {
                "suggestion rejected: label it by hand".into()
            }
            (Some(_), None) => {
                let (agree, of) = self.model_agreement();
                format!("suggestions on · the model agrees with {agree} of {of} labels by hand")
            }
        };
        let c = self.counts();
        let saved = match (&self.save_error, self.written) {
            (Some(e), _) => format!("NOT SAVED: {e}"),
            (None, true) => format!("saved to {}", self.out),
            (None, false) => format!("labels file {} (written at every change)", self.out),
        };
        let counts = format!(
            "by hand {} · accepted {} · rejected {} · loaded {} · left {} of {} · {saved}",
            c.by_hand,
            c.accepted,
            c.rejected,
            c.loaded,
            c.left,
            self.presses.len()
        );
        let mut out = vec![
            Line::from(cursor),
            Line::from(label),
            Line::from(suggestion),
            Line::from(counts),
        ];
        if let Some((good, m)) = &self.message {
            let style = if *good {
                Style::default()
            } else {
                Style::default().fg(Color::LightRed)
            };
            out.push(Line::from(Span::styled(m.clone(), style)));
        }
        out
    }
}

/// The help lines at the bottom.
pub const HELP: &str = "←/→ cursor · Shift+←/→ PgUp/PgDn ×10 · Home/End · p cursor to the torque peak · Space/Enter mark the snap's peak here · n no snap · x clear\n\
a accept · r reject the suggestion · ↑/↓ press · Tab next unlabelled · +/- zoom · z whole · 1-7 hide a joint · s save · q quit (saved at every change)";
