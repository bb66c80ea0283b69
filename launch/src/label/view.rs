//! The labelling screen: one press at a time, its joint torques with a
//! cursor, the operator's label and the model's suggestion.
//!
//! [`View`] and [`View::on_key`] are pure (no terminal, no file, no clock:
//! the caller passes the time of each key); the tests drive them with
//! ratatui's test backend. `super::run` wires them to a terminal and
//! writes the labels file when [`View::on_key`] asks.

mod render;

use std::time::Duration;

use snapfit::labels::Label;
use snapfit::model::Model;
use snapfit::rnn::{MAX_CH, Vector};
use snapfit::suggest::{self, Suggestion};

/// One press to label: its episode (the states a label covers) and the
/// torques around it.
#[derive(Debug, Clone, PartialEq)]
pub struct Press {
    /// Its index on `/press_result`.
    pub index: u32,
    /// How the press step ended (`snap`, `guard`, ...).
    pub outcome: String,
    /// The episode's first state (a label's `start_seq`).
    pub start: u64,
    /// Its last state (a label's `end_seq`).
    pub end: u64,
    /// The state at which the press step stopped.
    pub stop: u64,
    /// The `seq` of `tau[0]`: some states of context before `start`.
    pub first: u64,
    /// Joint torques of the states `first ..`, contiguous, through `end`
    /// and some context after it.
    pub tau: Vec<Vector>,
}

impl Press {
    /// The last state shown.
    pub fn last(&self) -> u64 {
        self.first + self.tau.len() as u64 - 1
    }

    /// The index into `tau` of state `seq` (within the shown states).
    fn at(&self, seq: u64) -> usize {
        (seq.clamp(self.first, self.last()) - self.first) as usize
    }
}

/// How a press's label was decided.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum How {
    /// Marked (or declared no snap) by the operator.
    Hand,
    /// The model's suggestion, accepted.
    Accepted,
    /// Read from the labels file at the start.
    Loaded,
}

/// A decided label: the snap's peak state (None: no snap), and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Decided {
    /// The peak's `seq`; None: the press did not snap.
    pub snap: Option<u64>,
    /// How it was decided.
    pub how: How,
}

/// A key, as the labelling screen understands keys.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Key {
    /// ← : the cursor one state back.
    Left,
    /// → : one state on.
    Right,
    /// Shift+← or PageUp: [`FAST`] states back.
    FastLeft,
    /// Shift+→ or PageDown: [`FAST`] states on.
    FastRight,
    /// Home: the episode's first state.
    Home,
    /// End: its last.
    End,
    /// ↑: the previous press.
    Up,
    /// ↓: the next press.
    Down,
    /// Tab: the next press without a label.
    Tab,
    /// Shift+Tab: the previous press without a label.
    BackTab,
    /// Enter: as Space, mark the snap at the cursor.
    Enter,
    /// Escape: as `q`.
    Esc,
    /// Delete or Backspace: as `x`, clear the label.
    Delete,
    /// A printable character.
    Char(char),
}

/// States a fast cursor step moves.
pub const FAST: u64 = 10;

/// How far either side of the cursor `p` looks for the torque peak.
pub const PEAK_KEY_RADIUS: usize = 8;

/// The narrowest zoom (states shown).
pub const MIN_SPAN: u64 = 20;

/// An accepted suggestion or hand label within this many states of the
/// other agrees with it (the status line's agreement, the summary's).
pub const AGREE: u64 = 2;

/// Largest habit offset (states) learnt from the operator's labels.
pub const HABIT_LIMIT: i64 = 5;

/// What a key asks of the caller.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Nothing.
    None,
    /// The labels changed: write the file now ([`View::labels`]).
    Save,
    /// Leave (the labels are written).
    Quit,
}

/// The suggestions' source and when they start.
#[derive(Debug, Clone)]
pub struct Suggester {
    /// The model, and what names it in the status line.
    pub model: Model,
    /// Its name (the file).
    pub name: String,
    /// Labels by hand (loaded ones count) before the first suggestion.
    pub after: usize,
}

/// Everything the labelling screen shows, and the session's counts.
#[derive(Debug, Clone)]
pub struct View {
    /// The recording (for the title).
    pub recording: String,
    /// The labels file (for the status line).
    pub out: String,
    presses: Vec<Press>,
    n: usize,
    labels: Vec<Option<Decided>>,
    suggester: Option<Suggester>,
    /// The model's suggestion of each press without an offset.
    raw: Option<Vec<Suggestion>>,
    /// Why there are no suggestions (no model), for the status line.
    pub no_suggestions: String,
    revealed: bool,
    offset: i64,
    rejected: Vec<bool>,
    pub(super) current: usize,
    cursor: u64,
    span: Option<u64>,
    hidden: [bool; MAX_CH],
    spent: Vec<Duration>,
    keys: Vec<u32>,
    review_keys: u32,
    shown_since: Option<Duration>,
    decided_at: Vec<Option<Duration>>,
    /// A message for the operator: (good news, text).
    pub message: Option<(bool, String)>,
    /// The last write of the labels file failed: why. Quitting asks first.
    pub save_error: Option<String>,
    /// Whether the labels file was written in this session.
    pub written: bool,
    quit_asked: bool,
}

impl View {
    /// A view of `presses` (non-empty, `n` joints each) with the labels
    /// `loaded` (rows of presses not in `presses` are ignored: the caller
    /// checks them), suggestions from `suggester`, shown from time `now`.
    pub fn new(
        presses: Vec<Press>,
        n: usize,
        loaded: &[Label],
        suggester: Option<Suggester>,
        now: Duration,
    ) -> Self {
        assert!(!presses.is_empty(), "a view of no presses");
        let labels: Vec<Option<Decided>> = presses
            .iter()
            .map(|p| {
                loaded.iter().find(|l| l.press == p.index).map(|l| Decided {
                    snap: l.snap_seq,
                    how: How::Loaded,
                })
            })
            .collect();
        let count = presses.len();
        let raw = suggester.as_ref().map(|s| {
            presses
                .iter()
                .map(|p| {
                    let (from, to) = decision_range(p, &s.model);
                    suggest::suggest(&s.model, &p.tau, from, to, 0)
                })
                .collect()
        });
        let mut v = Self {
            recording: String::new(),
            out: String::new(),
            presses,
            n,
            labels,
            suggester,
            raw,
            no_suggestions: "no model".into(),
            revealed: false,
            offset: 0,
            rejected: vec![false; count],
            current: 0,
            cursor: 0,
            span: None,
            hidden: [false; MAX_CH],
            spent: vec![Duration::ZERO; count],
            keys: vec![0; count],
            review_keys: 0,
            shown_since: None,
            decided_at: vec![None; count],
            message: None,
            save_error: None,
            written: false,
            quit_asked: false,
        };
        v.reveal_if_due();
        let first = v.labels.iter().position(Option::is_none).unwrap_or(0);
        v.show(first, now);
        v
    }

    /// The presses.
    pub fn presses(&self) -> &[Press] {
        &self.presses
    }

    /// The label of each press (None: undecided).
    pub fn decided(&self) -> &[Option<Decided>] {
        &self.labels
    }

    /// The habit offset applied to suggestions (states).
    pub fn offset(&self) -> i64 {
        self.offset
    }

    /// The operator's time on press `i` while it had no label.
    pub fn spent(&self, i: usize) -> Duration {
        self.spent[i]
    }

    /// Keys typed while press `i` was shown without a label (the deciding
    /// key included).
    pub fn keys(&self, i: usize) -> u32 {
        self.keys[i]
    }

    /// Keys typed while a labelled press was shown (reviews, moved marks).
    pub fn review_keys(&self) -> u32 {
        self.review_keys
    }

    /// Whether press `i` was decided in this session.
    pub fn decided_now(&self, i: usize) -> bool {
        self.decided_at[i].is_some()
    }

    /// The labels file's rows: every decided press, in press order.
    pub fn labels(&self) -> Vec<Label> {
        let mut rows: Vec<Label> = self
            .presses
            .iter()
            .zip(&self.labels)
            .filter_map(|(p, d)| {
                d.map(|d| Label {
                    press: p.index,
                    start_seq: p.start,
                    end_seq: p.end,
                    snap_seq: d.snap,
                })
            })
            .collect();
        rows.sort_by_key(|l| l.press);
        rows
    }

    /// The model's suggestion for press `i` with the current habit offset
    /// (None: no model): the peak's `seq` (None: no snap), and what the
    /// model decided.
    pub fn suggestion(&self, i: usize) -> Option<(Option<u64>, Suggestion)> {
        self.suggestion_with(i, self.offset)
    }

    fn suggestion_with(&self, i: usize, offset: i64) -> Option<(Option<u64>, Suggestion)> {
        let raw = self.raw.as_ref()?[i];
        let p = &self.presses[i];
        let (from, to) = self.decision_range(i)?;
        let snap = raw.snap.map(|k| {
            let k = (k as i64 + offset).clamp(from as i64, to as i64);
            p.first + k as u64
        });
        Some((snap, raw))
    }

    fn decision_range(&self, i: usize) -> Option<(usize, usize)> {
        let s = self.suggester.as_ref()?;
        Some(decision_range(&self.presses[i], &s.model))
    }

    /// The suggestion to show on press `i` now: revealed, the press has no
    /// label and its suggestion was not rejected.
    fn shown_suggestion(&self, i: usize) -> Option<Option<u64>> {
        if !self.revealed || self.labels[i].is_some() || self.rejected[i] {
            return None;
        }
        self.suggestion(i).map(|(s, _)| s)
    }

    fn hand_labels(&self) -> usize {
        self.labels
            .iter()
            .flatten()
            .filter(|d| d.how != How::Accepted)
            .count()
    }

    /// Turns suggestions on once there are enough labels by hand, and
    /// learns the operator's habit from them: the median offset of their
    /// snap labels from the model's peaks.
    fn reveal_if_due(&mut self) {
        let Some(after) = self.suggester.as_ref().map(|s| s.after) else {
            return;
        };
        if !self.revealed && self.hand_labels() >= after {
            self.revealed = true;
            let pairs = self.habit_pairs();
            self.offset = suggest::habit_offset(&pairs, HABIT_LIMIT);
        }
    }

    /// (hand label, model's peak) of every hand-labelled snap the model
    /// also calls a snap, without an offset.
    fn habit_pairs(&self) -> Vec<(i64, i64)> {
        (0..self.presses.len())
            .filter_map(|i| match (self.labels[i], self.suggestion_with(i, 0)) {
                (
                    Some(Decided {
                        snap: Some(l),
                        how: How::Hand | How::Loaded,
                    }),
                    Some((Some(p), _)),
                ) => Some((l as i64, p as i64)),
                _ => None,
            })
            .collect()
    }

    /// How the model's suggestions agree with the labels by hand:
    /// (agreeing, compared).
    pub fn model_agreement(&self) -> (usize, usize) {
        let mut n = (0, 0);
        for i in 0..self.presses.len() {
            let Some(Decided {
                snap,
                how: How::Hand | How::Loaded,
            }) = self.labels[i]
            else {
                continue;
            };
            let Some((s, _)) = self.suggestion(i) else {
                continue;
            };
            n.1 += 1;
            n.0 += usize::from(agree(snap, s));
        }
        n
    }

    /// Shows press `i` at time `now`: its clock runs while it has no label.
    fn show(&mut self, i: usize, now: Duration) {
        self.stop_clock(now);
        self.current = i;
        let p = &self.presses[i];
        // The cursor starts on the label, else the suggestion, else where
        // the press step stopped (a detection that stopped it lies a few
        // states after the peak).
        self.cursor = match (self.labels[i], self.shown_suggestion(i)) {
            (Some(Decided { snap: Some(s), .. }), _) => s,
            (None, Some(Some(s))) => s,
            _ => p.stop.clamp(p.start, p.end),
        };
        if self.labels[i].is_none() {
            self.shown_since = Some(now);
        }
    }

    fn stop_clock(&mut self, now: Duration) {
        if let Some(t) = self.shown_since.take() {
            self.spent[self.current] += now.saturating_sub(t);
        }
    }

    /// The next press without a label after the current one (wrapping),
    /// or before it with `back`.
    fn next_open(&self, back: bool) -> Option<usize> {
        let n = self.presses.len();
        (1..=n)
            .map(|d| {
                if back {
                    (self.current + n - d) % n
                } else {
                    (self.current + d) % n
                }
            })
            .find(|&i| self.labels[i].is_none())
    }

    fn decide(&mut self, snap: Option<u64>, how: How, now: Duration) -> Action {
        let i = self.current;
        let had_suggestion = self.shown_suggestion(i).is_some();
        if how == How::Hand && had_suggestion {
            // A suggestion overruled by hand is a rejected one.
            self.rejected[i] = true;
        }
        let first_time = self.labels[i].is_none();
        self.labels[i] = Some(Decided { snap, how });
        self.stop_clock(now);
        if first_time {
            self.decided_at[i] = Some(now);
        }
        let what = match snap {
            Some(s) => format!("snap at {s}"),
            None => "no snap".into(),
        };
        let how_s = match how {
            How::Hand => "by hand",
            How::Accepted => "suggestion accepted",
            How::Loaded => "loaded",
        };
        let idx = self.presses[i].index;
        self.reveal_if_due();
        match self.next_open(false) {
            Some(j) => {
                self.message = Some((true, format!("press {idx}: {what} ({how_s})")));
                self.show(j, now);
            }
            None => {
                self.message = Some((
                    true,
                    format!(
                        "press {idx}: {what} ({how_s}) · all {} presses labelled: q quits",
                        self.presses.len()
                    ),
                ));
                self.show(i, now);
            }
        }
        Action::Save
    }

    fn episode_of_current(&self) -> (u64, u64) {
        let p = &self.presses[self.current];
        (p.start, p.end)
    }

    /// Handles a key typed at time `now` (since any fixed instant).
    pub fn on_key(&mut self, key: Key, now: Duration) -> Action {
        let i = self.current;
        if self.labels[i].is_none() {
            self.keys[i] += 1;
        } else {
            self.review_keys += 1;
        }
        if self.quit_asked {
            self.quit_asked = false;
            if matches!(key, Key::Char('q') | Key::Esc) {
                return Action::Quit;
            }
            self.message = Some((true, "going on".into()));
            return Action::None;
        }
        let (start, end) = self.episode_of_current();
        match key {
            Key::Left => self.cursor = self.cursor.saturating_sub(1).max(start),
            Key::Right => self.cursor = (self.cursor + 1).min(end),
            Key::FastLeft => self.cursor = self.cursor.saturating_sub(FAST).max(start),
            Key::FastRight => self.cursor = (self.cursor + FAST).min(end),
            Key::Home => self.cursor = start,
            Key::End => self.cursor = end,
            Key::Up | Key::Down => {
                let n = self.presses.len();
                let j = if key == Key::Up {
                    (i + n - 1) % n
                } else {
                    (i + 1) % n
                };
                self.show(j, now);
            }
            Key::Tab | Key::BackTab => match self.next_open(key == Key::BackTab) {
                Some(j) => self.show(j, now),
                None => {
                    self.message = Some((true, "every press has a label".into()));
                }
            },
            Key::Char(' ') | Key::Enter => {
                return self.decide(Some(self.cursor), How::Hand, now);
            }
            Key::Char('n') => return self.decide(None, How::Hand, now),
            Key::Char('a') => match self.shown_suggestion(i) {
                Some(s) => return self.decide(s, How::Accepted, now),
                None => {
                    self.message = Some((false, self.why_no_suggestion(i)));
                }
            },
            Key::Char('r') => match self.shown_suggestion(i) {
                Some(_) => {
                    self.rejected[i] = true;
                    self.message = Some((
                        true,
                        format!(
                            "press {}: suggestion rejected; mark the peak (Space) or no snap (n)",
                            self.presses[i].index
                        ),
                    ));
                }
                None => {
                    self.message = Some((false, self.why_no_suggestion(i)));
                }
            },
            Key::Char('x') | Key::Delete => {
                if self.labels[i].take().is_some() {
                    self.shown_since = Some(now);
                    self.message = Some((
                        true,
                        format!("press {}: label cleared", self.presses[i].index),
                    ));
                    return Action::Save;
                }
            }
            Key::Char('p') => {
                let p = &self.presses[i];
                let k = suggest::peak_near(&p.tau, self.n, p.at(self.cursor), PEAK_KEY_RADIUS);
                self.cursor = (p.first + k as u64).clamp(start, end);
            }
            Key::Char('+') | Key::Char('=') => {
                let whole = self.presses[i].tau.len() as u64;
                self.span = Some((self.span.unwrap_or(whole) / 2).max(MIN_SPAN));
            }
            Key::Char('-') => {
                let whole = self.presses[i].tau.len() as u64;
                self.span = self.span.map(|s| s * 2).filter(|&s| s < whole);
            }
            Key::Char('z') => self.span = None,
            Key::Char(c @ '1'..='7') => {
                let j = c as usize - '1' as usize;
                if j < self.n {
                    self.hidden[j] = !self.hidden[j];
                }
            }
            Key::Char('s') => return Action::Save,
            Key::Char('q') | Key::Esc => {
                if let Some(e) = &self.save_error {
                    self.quit_asked = true;
                    self.message = Some((
                        false,
                        format!(
                            "the labels file was not written ({e}): q again quits without the last labels, any other key goes on (s retries)"
                        ),
                    ));
                    return Action::None;
                }
                self.stop_clock(now);
                return Action::Quit;
            }
            Key::Char(_) => {}
        }
        Action::None
    }

    fn why_no_suggestion(&self, i: usize) -> String {
        match &self.suggester {
            None => format!("no suggestions: {}", self.no_suggestions),
            Some(s) if !self.revealed => format!(
                "no suggestions yet: {} more label(s) by hand first",
                s.after.saturating_sub(self.hand_labels())
            ),
            Some(_) if self.labels[i].is_some() => "this press has a label".into(),
            Some(_) => "its suggestion was rejected: label it by hand".into(),
        }
    }

    /// The session's counts: (by hand, accepted, rejected, loaded, left).
    pub fn counts(&self) -> Counts {
        let mut c = Counts::default();
        for (i, d) in self.labels.iter().enumerate() {
            match d.map(|d| d.how) {
                Some(How::Hand) => c.by_hand += 1,
                Some(How::Accepted) => c.accepted += 1,
                Some(How::Loaded) => c.loaded += 1,
                None => c.left += 1,
            }
            c.rejected += usize::from(self.rejected[i]);
        }
        c
    }
}

/// The samples of press `p` whose decisions count for its suggestion: the
/// states the press step pressed in, and the model's n_post + 1 after its
/// stop (where a detection that stopped it lies); the retract after it is
/// no press. Indices into its `tau`.
pub fn decision_range(p: &Press, model: &Model) -> (usize, usize) {
    let until = p.stop + model.n_post as u64 + 1;
    (p.at(p.start), p.at(until.min(p.end)))
}

/// Whether two labels of a press agree: both no snap, or snaps within
/// [`AGREE`] states.
pub fn agree(a: Option<u64>, b: Option<u64>) -> bool {
    match (a, b) {
        (None, None) => true,
        (Some(x), Some(y)) => x.abs_diff(y) <= AGREE,
        _ => false,
    }
}

/// A session's counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Labelled by hand in this session.
    pub by_hand: usize,
    /// Suggestions accepted.
    pub accepted: usize,
    /// Suggestions rejected (or overruled by a hand label).
    pub rejected: usize,
    /// Labels read from the file at the start (and not changed).
    pub loaded: usize,
    /// Presses without a label.
    pub left: usize,
}

#[cfg(test)]
mod tests {
    use super::*;
    use ratatui::Terminal;
    use ratatui::backend::TestBackend;
    use snapfit::synth::{SynthConfig, dataset};

    fn shipped() -> Model {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/models/snapfit.toml");
        Model::load(&path).unwrap()
    }

    /// Synthetic presses as a recording would hold them: press i's states
    /// from 10000·i, 30 of context before its episode, stopped one state
    /// after its true peak (as the live press stops on a detection) or, for
    /// a touch, 20 before its end. The true peaks' seqs beside.
    fn presses(snaps: usize, touches: usize) -> (Vec<Press>, Vec<Option<u64>>) {
        let eps = dataset(&SynthConfig {
            seed: 99,
            snaps,
            touches,
            ..SynthConfig::default()
        });
        let mut out = Vec::new();
        let mut truth = Vec::new();
        for (i, e) in eps.iter().enumerate() {
            let first = 10_000 * i as u64;
            let last = first + e.tau.len() as u64 - 1;
            let peak = e.snap.map(|k| first + k as u64);
            out.push(Press {
                index: i as u32,
                outcome: if peak.is_some() { "snap" } else { "guard" }.into(),
                start: first + 30,
                end: last,
                stop: peak.map_or(last - 20, |p| p + 1),
                first,
                tau: e.tau.clone(),
            });
            truth.push(peak);
        }
        (out, truth)
    }

    fn view(snaps: usize, touches: usize, after: Option<usize>) -> (View, Vec<Option<u64>>) {
        let (p, truth) = presses(snaps, touches);
        let s = after.map(|after| Suggester {
            model: shipped(),
            name: "snapfit.toml".into(),
            after,
        });
        (View::new(p, 7, &[], s, Duration::ZERO), truth)
    }

    fn screen(v: &View) -> String {
        let mut t = Terminal::new(TestBackend::new(160, 40)).unwrap();
        t.draw(|f| v.render(f)).unwrap();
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

    const T0: Duration = Duration::ZERO;

    /// Moves the cursor to `seq` with ← and →.
    fn go(v: &mut View, seq: u64) {
        while v.cursor > seq {
            v.on_key(Key::Left, T0);
        }
        while v.cursor < seq {
            v.on_key(Key::Right, T0);
        }
    }

    #[test]
    fn the_cursor_moves_inside_the_episode_and_a_key_marks_the_peak() {
        let (mut v, truth) = view(2, 1, None);
        let p = v.presses()[0].clone();
        assert_eq!((v.current, v.cursor), (0, p.stop), "it starts at the stop");
        v.on_key(Key::Left, T0);
        v.on_key(Key::Left, T0);
        assert_eq!(v.cursor, p.stop - 2);
        v.on_key(Key::FastLeft, T0);
        assert_eq!(v.cursor, p.stop - 12);
        v.on_key(Key::FastRight, T0);
        v.on_key(Key::Right, T0);
        assert_eq!(v.cursor, p.stop - 1);
        // Never outside the episode (a label's snap_seq lies inside it).
        v.on_key(Key::Home, T0);
        assert_eq!(v.cursor, p.start);
        v.on_key(Key::Left, T0);
        v.on_key(Key::FastLeft, T0);
        assert_eq!(v.cursor, p.start);
        v.on_key(Key::End, T0);
        v.on_key(Key::Right, T0);
        v.on_key(Key::FastRight, T0);
        assert_eq!(v.cursor, p.end);
        // p: the torque peak near the cursor — the true peak, here.
        go(&mut v, p.stop + 3);
        v.on_key(Key::Char('p'), T0);
        assert_eq!(Some(v.cursor), truth[0]);
        // Space marks it; the next press without a label is shown.
        assert_eq!(v.on_key(Key::Char(' '), T0), Action::Save);
        assert_eq!(v.current, 1);
        assert_eq!(
            v.labels(),
            [Label {
                press: 0,
                start_seq: p.start,
                end_seq: p.end,
                snap_seq: truth[0],
            }]
        );
        // Enter marks too; n says no snap; then every press has a label.
        v.on_key(Key::Enter, T0);
        assert_eq!(v.current, 2);
        assert_eq!(v.on_key(Key::Char('n'), T0), Action::Save);
        assert_eq!(v.labels()[2].snap_seq, None);
        assert!(
            v.message
                .as_ref()
                .unwrap()
                .1
                .contains("all 3 presses labelled")
        );
        let c = v.counts();
        assert_eq!((c.by_hand, c.accepted, c.left), (3, 0, 0));
    }

    #[test]
    fn a_mark_moves_and_clears_and_presses_wrap() {
        let (mut v, _) = view(2, 1, None);
        v.on_key(Key::Up, T0);
        assert_eq!(v.current, 2, "↑ from the first is the last");
        v.on_key(Key::Down, T0);
        assert_eq!(v.current, 0);
        let stop = v.presses()[0].stop;
        v.on_key(Key::Char(' '), T0);
        assert_eq!(v.labels()[0].snap_seq, Some(stop));
        // Back to it: the cursor is on its mark; Space moves the mark.
        v.on_key(Key::Up, T0);
        assert_eq!((v.current, v.cursor), (0, stop));
        v.on_key(Key::Left, T0);
        v.on_key(Key::Left, T0);
        v.on_key(Key::Char(' '), T0);
        assert_eq!(v.labels()[0].snap_seq, Some(stop - 2));
        assert_eq!(v.labels().len(), 1);
        // x clears it: the press has no label again.
        v.on_key(Key::Up, T0);
        assert_eq!(v.on_key(Key::Char('x'), T0), Action::Save);
        assert!(v.labels().is_empty());
        assert_eq!(v.counts().left, 3);
        // Tab: the next press without a label.
        v.on_key(Key::Char('n'), T0);
        assert_eq!(v.current, 1);
        v.on_key(Key::Tab, T0);
        assert_eq!(v.current, 2);
        v.on_key(Key::BackTab, T0);
        assert_eq!(v.current, 1);
    }

    #[test]
    fn suggestions_come_after_three_hand_labels_and_are_accepted_or_rejected() {
        let (mut v, truth) = view(6, 2, Some(3));
        // Before three labels by hand: no suggestion, and the screen says so.
        assert!(!v.revealed);
        let s = screen(&v);
        assert!(
            s.contains("suggestions (snapfit.toml): after 3 more label(s) by hand"),
            "{s}"
        );
        v.on_key(Key::Char('a'), T0);
        assert_eq!(
            v.message.as_ref().unwrap().1,
            "no suggestions yet: 3 more label(s) by hand first"
        );
        for i in 0..3 {
            go(&mut v, truth[i].unwrap());
            v.on_key(Key::Char(' '), T0);
        }
        assert!(v.revealed);
        assert_eq!(v.offset, 0, "labels on the true peaks: no habit");
        assert_eq!(v.model_agreement(), (3, 3));
        // Press 3: the suggestion is shown, and the cursor is on it.
        assert_eq!(v.current, 3);
        let (sug, raw) = v.suggestion(3).unwrap();
        assert!(
            sug.unwrap().abs_diff(truth[3].unwrap()) <= 1,
            "{sug:?} {raw:?}"
        );
        assert_eq!(v.cursor, sug.unwrap());
        let s = screen(&v);
        assert!(
            s.contains(&format!(
                "suggested: snap at {} — a accepts, r rejects",
                sug.unwrap()
            )),
            "{s}"
        );
        assert!(
            s.contains("the model agrees with 3 of 3 labels by hand"),
            "{s}"
        );
        assert_eq!(v.on_key(Key::Char('a'), T0), Action::Save);
        assert_eq!(
            v.decided()[3],
            Some(Decided {
                snap: sug,
                how: How::Accepted
            })
        );
        // Press 4: rejected, then labelled by hand two states later.
        assert_eq!(v.current, 4);
        assert_eq!(v.on_key(Key::Char('r'), T0), Action::None);
        assert!(v.rejected[4]);
        assert!(screen(&v).contains("suggestion rejected: label it by hand"));
        assert_eq!(
            v.on_key(Key::Char('a'), T0),
            Action::None,
            "nothing to accept"
        );
        v.on_key(Key::Right, T0);
        v.on_key(Key::Right, T0);
        v.on_key(Key::Char(' '), T0);
        assert_eq!(v.decided()[4].unwrap().how, How::Hand);
        // Press 5: overruled by hand (n) counts as rejected too.
        v.on_key(Key::Char('n'), T0);
        assert!(v.rejected[5]);
        // The touches (6, 7): the model suggests no snap.
        assert_eq!(v.current, 6);
        assert_eq!(v.suggestion(6).unwrap().0, None);
        assert!(screen(&v).contains("suggested: no snap — a accepts"));
        v.on_key(Key::Char('a'), T0);
        v.on_key(Key::Char('a'), T0);
        assert_eq!(v.labels()[7].snap_seq, None);
        let c = v.counts();
        assert_eq!(
            (c.by_hand, c.accepted, c.rejected, c.loaded, c.left),
            (5, 3, 2, 0, 0)
        );
    }

    #[test]
    fn the_operators_habit_moves_the_suggestions() {
        let (mut v, truth) = view(5, 0, Some(3));
        // This operator marks two states after the peak.
        for i in 0..3 {
            go(&mut v, truth[i].unwrap() + 2);
            v.on_key(Key::Char(' '), T0);
        }
        let raw: Vec<i64> = (0..3)
            .map(|i| {
                let (s, _) = v.suggestion_with(i, 0).unwrap();
                truth[i].unwrap() as i64 + 2 - s.unwrap() as i64
            })
            .collect();
        assert_eq!(
            v.offset,
            suggest::habit_offset(
                &raw.iter().map(|&d| (d, 0)).collect::<Vec<_>>(),
                HABIT_LIMIT
            )
        );
        assert!((1..=3).contains(&v.offset), "{}", v.offset);
        let (plain, _) = v.suggestion_with(3, 0).unwrap();
        let (moved, _) = v.suggestion(3).unwrap();
        assert_eq!(moved.unwrap() as i64, plain.unwrap() as i64 + v.offset);
    }

    #[test]
    fn loaded_labels_count_and_the_first_open_press_is_shown() {
        let (p, truth) = presses(4, 0);
        let loaded: Vec<Label> = p[..3]
            .iter()
            .zip(&truth)
            .map(|(p, t)| Label {
                press: p.index,
                start_seq: p.start,
                end_seq: p.end,
                snap_seq: *t,
            })
            .collect();
        let s = Suggester {
            model: shipped(),
            name: "m".into(),
            after: 3,
        };
        let v = View::new(p, 7, &loaded, Some(s), T0);
        assert_eq!(v.current, 3);
        assert!(v.revealed, "three loaded labels count as labels by hand");
        let c = v.counts();
        assert_eq!((c.loaded, c.left), (3, 1));
        assert_eq!(v.labels(), loaded);
    }

    #[test]
    fn time_and_keys_count_per_press_while_it_has_no_label() {
        let (mut v, _) = view(3, 0, None);
        let s = Duration::from_secs;
        v.on_key(Key::Left, s(1));
        v.on_key(Key::Char(' '), s(2)); // press 0: 2 s, 2 keys
        v.on_key(Key::Down, s(5)); // press 1 shown from 2 s to 5 s, its key
        v.on_key(Key::Up, s(6)); // press 2 from 5 s to 6 s, its key
        v.on_key(Key::Left, s(7)); // press 1 again from 6 s
        v.on_key(Key::Char('n'), s(9)); // press 1: 3 s + 3 s, 3 keys
        v.on_key(Key::Up, s(10)); // press 2 again from 9 s, its 2nd key
        v.on_key(Key::Left, s(11)); // on press 1, labelled: a review key
        assert_eq!(v.spent(0), s(2));
        assert_eq!(v.spent(1), s(6));
        assert_eq!(v.spent(2), s(1) + s(1));
        assert_eq!((v.keys(0), v.keys(1), v.keys(2)), (2, 3, 2));
        assert_eq!(v.review_keys(), 1);
        assert!(v.decided_now(0) && v.decided_now(1) && !v.decided_now(2));
    }

    #[test]
    fn zoom_and_hidden_joints() {
        let (mut v, _) = view(1, 0, None);
        let p = v.presses()[0].clone();
        assert_eq!(v.window(), (p.first, p.last()));
        v.on_key(Key::Char('+'), T0);
        let (a, b) = v.window();
        assert!(b - a <= p.tau.len() as u64 / 2 && (a..=b).contains(&v.cursor));
        for _ in 0..20 {
            v.on_key(Key::Char('+'), T0);
        }
        let (a, b) = v.window();
        assert_eq!(b - a, MIN_SPAN);
        assert!(screen(&v).contains(&format!("states {a}..={b} · zoom {MIN_SPAN} states")));
        v.on_key(Key::Char('z'), T0);
        assert_eq!(v.window(), (p.first, p.last()));
        v.on_key(Key::Char('2'), T0);
        assert!(v.hidden[1]);
        v.on_key(Key::Char('2'), T0);
        assert!(!v.hidden[1]);
    }

    #[test]
    fn the_screen_shows_the_press_and_never_the_truth() {
        let (v, _) = view(2, 0, None);
        let s = screen(&v);
        let p = &v.presses()[0];
        assert!(
            s.contains(&format!(
                "press 1 of 2 (index 0, states {}..={}, stopped at {} by snap)",
                p.start, p.end, p.stop
            )),
            "{s}"
        );
        assert!(s.contains(&format!(
            "cursor {} (+{} from the start)",
            p.stop,
            p.stop - p.start
        )));
        assert!(s.contains("label: none yet"));
        assert!(s.contains("suggestions: off (no model)"));
        assert!(s.contains("by hand 0 · accepted 0 · rejected 0 · loaded 0 · left 2 of 2"));
        assert!(s.contains("←/→ cursor"));
        assert!(!s.to_lowercase().contains("truth"));
    }

    #[test]
    fn quitting_after_a_failed_write_asks_first() {
        let (mut v, _) = view(1, 0, None);
        assert_eq!(v.on_key(Key::Char('q'), T0), Action::Quit);
        v.save_error = Some("cannot write x: Permission denied".into());
        assert_eq!(v.on_key(Key::Char('q'), T0), Action::None);
        assert!(v.message.as_ref().unwrap().1.contains("q again quits"));
        assert!(screen(&v).contains("NOT SAVED: cannot write x"));
        // Any other key goes on; q, q quits.
        assert_eq!(v.on_key(Key::Left, T0), Action::None);
        assert_eq!(v.on_key(Key::Esc, T0), Action::None);
        assert_eq!(v.on_key(Key::Char('q'), T0), Action::Quit);
        // s asks for a write again.
        assert_eq!(v.on_key(Key::Char('s'), T0), Action::Save);
    }
}
