//! Lead-through: the arm released to the operator's hand, and the
//! demonstration it records (Paper I).
//!
//! `snapcell ctl demo start NAME --hand FILE | --operator ...` reaches
//! robot-io as a [`shared_types::CommandKind::DemoStart`] whose text is the
//! command's arguments ([`DemoSpec::parse`], the same parser the launcher
//! checks them with). In lead-through robot-io does not apply the
//! controller's commands (they still arrive, in time, and are judged like
//! any other); the arm follows the hand instead, within its velocity,
//! acceleration and position limits ([`crate::arm::SimArm::follow`]; a hand
//! that asks for more is held at the limit and that is counted). In the
//! simulated arm the hand is scripted: the rows of a CSV file (joint
//! positions at 250 Hz), or the built-in operator model
//! ([`motion::operator`]) retracing the path the arm just ran
//! ([`LastRun`]) and following a corrected one.
//!
//! Every cycle's measured joint positions (the published `JointState.q`)
//! are recorded into a buffer allocated once, when robot-io starts
//! ([`Recorder`]): row k is the state of the k-th cycle of the recording.
//! The 250 Hz thread never allocates, frees, reads or writes a file for
//! this: the hand is read or planned, and the finished recording stored in
//! the DMP library, by a worker thread (`crate::demo_worker`), and buffers
//! travel between the two by move.
//!
//! The mark (the thesis's terminal button: where the retained corrective
//! part starts) is the row recorded in the cycle in which robot-io takes
//! `ctl demo mark`, or the row a scripted hand presses it at (`--mark-at
//! ROW`, a `mark` column, the operator model's turn). **The last mark
//! wins**: an operator who presses again moves it.

use std::fmt::Write as _;

use motion::operator::OperatorParams;
use shared_types::{CorrectionState, DemoState, DemoStatus, FixedStr, Joints, MAX_JOINTS};

/// The longest demonstration name (bytes).
pub const MAX_NAME: usize = 64;
/// How far a hand's first row may lie from where the arm stands (rad, per
/// joint): the hand takes the arm where it is.
pub const START_TOLERANCE: f64 = 0.02;
/// Below this true speed (rad/s, every joint) the arm counts as at rest for
/// [`LastRun`] and a demo's start.
pub const REST_SPEED: f64 = 5e-3;
/// Cycles at rest after which a run has ended ([`LastRun`]).
pub const REST_CYCLES: u32 = 25;

/// The hand of a demonstration.
#[derive(Debug, Clone, PartialEq)]
pub enum HandSpec {
    /// A CSV file of joint positions, one row per cycle (an absolute path).
    File(String),
    /// The built-in operator model on the path the arm just ran.
    Operator(OperatorParams),
}

/// A demonstration to record: `NAME (--hand FILE | --operator --target
/// Q,.. [--via Q,..] [--back-to F] [--speed V] [--pause S] [--noise R]
/// [--seed S]) [--mark-at ROW] [--dmp NAME] [--parent NAME] [--lambda L]
/// [--retain-until M] [--no-correct]`.
#[derive(Debug, Clone, PartialEq)]
pub struct DemoSpec {
    /// The name it is stored under in the library.
    pub name: String,
    /// The hand.
    pub hand: HandSpec,
    /// The row at which the hand presses the mark itself.
    pub mark_at: Option<usize>,
    /// What the cell forms from it once stored.
    pub correct: CorrectSpec,
}

/// The corrected DMP the cell forms when a demonstration with a mark is
/// stored (Paper I): the arm's last run before the demonstration is the
/// deficient trajectory, the demonstration from its mark the corrective
/// part. The run is stored as a demonstration entry of its own, so the
/// correction can be formed again from the library (`snapcell dmp correct
/// --deficient RUN --corrective NAME`).
#[derive(Debug, Clone, PartialEq)]
pub struct CorrectSpec {
    /// Form it (`--no-correct`: only store the demonstration).
    pub enabled: bool,
    /// The corrected DMP's entry (`--dmp NAME`; by default `NAME-dmp`).
    pub dmp: String,
    /// The entry the run is stored under (`NAME-run`).
    pub run: String,
    /// The DMP that ran (`--parent NAME`; the launcher names the library
    /// entry it last ran when the operator gives none).
    pub parent: Option<String>,
    /// λ (`--lambda`).
    pub lambda: f64,
    /// M instead of the nearest-sample rule (`--retain-until`).
    pub retain_until: Option<usize>,
}

/// The suffix of the corrected DMP's default entry name.
pub const DMP_SUFFIX: &str = "-dmp";
/// The suffix of the entry that keeps the run a demonstration corrects.
pub const RUN_SUFFIX: &str = "-run";

/// The usage of `demo start`.
pub const USAGE: &str = "usage: demo start NAME (--hand FILE.csv | --operator --target Q0,Q1,.. [--via Q0,..]... [--back-to F] [--speed RAD_S] [--pause S] [--noise RAD] [--seed S]) [--mark-at ROW] [--dmp NAME] [--parent NAME] [--lambda L] [--retain-until M] [--no-correct] | demo mark | demo stop";

/// Checks a demonstration name: the DMP library's rule
/// ([`motion::library::check_name`]: 1 to 64 characters of `A-Z a-z 0-9 .
/// _ -`, not starting with `.` or `-`).
pub fn check_name(name: &str) -> Result<(), String> {
    motion::library::check_name(name).map_err(|e| e.to_string())
}

fn number(word: Option<&&str>, what: &str) -> Result<f64, String> {
    let w = word.ok_or_else(|| format!("{what} needs a value; {USAGE}"))?;
    match w.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{what} '{w}' is not a finite number")),
    }
}

fn point(word: Option<&&str>, what: &str) -> Result<Vec<f64>, String> {
    let w = word.ok_or_else(|| format!("{what} needs Q0,Q1,..; {USAGE}"))?;
    w.split(',')
        .enumerate()
        .map(|(j, v)| match v.trim().parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(x),
            _ => Err(format!("{what} value {j} '{v}' is not a finite number")),
        })
        .collect()
}

impl DemoSpec {
    /// Parses the arguments of `demo start` (the words after it).
    pub fn parse(words: &[&str]) -> Result<Self, String> {
        let Some((name, rest)) = words.split_first() else {
            return Err(USAGE.into());
        };
        if name.starts_with("--") {
            return Err(format!("the demonstration needs a NAME first; {USAGE}"));
        }
        check_name(name)?;
        let mut hand_file = None;
        let mut operator = false;
        let mut target = None;
        let mut op = OperatorParams::to_target(Vec::new());
        let mut op_options: Vec<&str> = Vec::new();
        let mut mark_at = None;
        let mut dmp = None;
        let mut parent = None;
        let mut lambda = None;
        let mut retain_until = None;
        let mut no_correct = false;
        let entry = |w: Option<&&str>, what: &str| -> Result<String, String> {
            let w = w.ok_or_else(|| format!("{what} needs a NAME; {USAGE}"))?;
            check_name(w).map_err(|e| format!("{what}: {e}"))?;
            Ok(w.to_string())
        };
        let mut it = rest.iter();
        while let Some(w) = it.next() {
            match *w {
                "--hand" => {
                    let f = it
                        .next()
                        .ok_or_else(|| format!("--hand needs a FILE; {USAGE}"))?;
                    if f.len() > 200 {
                        return Err(format!(
                            "--hand FILE is {} bytes long, out of range 1..=200 bytes",
                            f.len()
                        ));
                    }
                    hand_file = Some(f.to_string());
                }
                "--operator" => operator = true,
                "--target" => target = Some(point(it.next(), "--target")?),
                "--via" => {
                    op.via.push(point(it.next(), "--via")?);
                    op_options.push("--via");
                }
                "--back-to" => {
                    op.back_to = number(it.next(), "--back-to")?;
                    op_options.push("--back-to");
                }
                "--speed" => {
                    op.speed = number(it.next(), "--speed")?;
                    op_options.push("--speed");
                }
                "--pause" => {
                    op.pause_s = number(it.next(), "--pause")?;
                    op_options.push("--pause");
                }
                "--noise" => {
                    op.noise = number(it.next(), "--noise")?;
                    op_options.push("--noise");
                }
                "--seed" => {
                    let w = it
                        .next()
                        .ok_or_else(|| format!("--seed needs a value; {USAGE}"))?;
                    op.seed = w
                        .parse::<u64>()
                        .map_err(|_| format!("--seed '{w}' is not a whole number 0..=2^64-1"))?;
                    op_options.push("--seed");
                }
                "--mark-at" => {
                    let w = it
                        .next()
                        .ok_or_else(|| format!("--mark-at needs a ROW; {USAGE}"))?;
                    mark_at = Some(
                        w.parse::<usize>()
                            .map_err(|_| format!("--mark-at '{w}' is not a row number"))?,
                    );
                }
                "--dmp" => dmp = Some(entry(it.next(), "--dmp")?),
                "--parent" => parent = Some(entry(it.next(), "--parent")?),
                "--lambda" => {
                    let l = number(it.next(), "--lambda")?;
                    if l <= 0.0 {
                        return Err(format!("--lambda {l} is out of range: it must be > 0"));
                    }
                    lambda = Some(l);
                }
                "--retain-until" => {
                    let w = it
                        .next()
                        .ok_or_else(|| format!("--retain-until needs a row count M; {USAGE}"))?;
                    let m = w
                        .parse::<usize>()
                        .map_err(|_| format!("--retain-until '{w}' is not a row count"))?;
                    if m < correction::MIN_RETAINED {
                        return Err(format!(
                            "--retain-until {m} is out of range: at least {} rows are kept",
                            correction::MIN_RETAINED
                        ));
                    }
                    retain_until = Some(m);
                }
                "--no-correct" => no_correct = true,
                other => return Err(format!("unknown option '{other}'; {USAGE}")),
            }
        }
        if no_correct {
            let given = [
                ("--dmp", dmp.is_some()),
                ("--parent", parent.is_some()),
                ("--lambda", lambda.is_some()),
                ("--retain-until", retain_until.is_some()),
            ];
            if let Some((o, _)) = given.iter().find(|(_, g)| *g) {
                return Err(format!(
                    "{o} applies to the correction, which --no-correct turns off"
                ));
            }
        }
        let run = format!("{name}{RUN_SUFFIX}");
        let dmp = dmp.unwrap_or_else(|| format!("{name}{DMP_SUFFIX}"));
        if !no_correct {
            check_name(&run).map_err(|_| {
                format!(
                    "the name '{name}' is too long for the entry of the run it corrects ('{run}': at most {} characters); choose a shorter one, or give --no-correct",
                    motion::library::MAX_NAME_LEN
                )
            })?;
            check_name(&dmp)?;
            let names = [name.to_string(), run.clone(), dmp.clone()];
            if names[0] == names[2] || names[1] == names[2] {
                return Err(format!(
                    "--dmp {dmp}: the corrected DMP needs a name of its own (not the demonstration's or its run's)"
                ));
            }
            if parent.as_deref() == Some(dmp.as_str()) {
                return Err(format!(
                    "--parent {dmp}: the corrected DMP cannot be its own parent"
                ));
            }
        }
        let correct = CorrectSpec {
            enabled: !no_correct,
            dmp,
            run,
            parent,
            lambda: lambda.unwrap_or(correction::DEFAULT_LAMBDA),
            retain_until,
        };
        let hand = match (hand_file, operator) {
            (Some(_), true) => {
                return Err(format!("give --hand FILE or --operator, not both; {USAGE}"));
            }
            (None, false) => return Err(format!("the demonstration needs a hand: {USAGE}")),
            (Some(f), false) => {
                if let Some(o) = op_options.first().or(target.as_ref().map(|_| &"--target")) {
                    return Err(format!("{o} applies to --operator, not to --hand"));
                }
                HandSpec::File(f)
            }
            (None, true) => {
                op.target =
                    target.ok_or_else(|| format!("--operator needs --target Q0,Q1,..; {USAGE}"))?;
                // The model's own checks (ranges), without a path yet.
                let probe = vec![0.0; op.target.len()];
                if let Err(e) = motion::operator::plan(&probe, op.target.len(), &op, 0.004, 0)
                    && !matches!(e, motion::operator::OperatorError::TooLong { .. })
                {
                    return Err(e.to_string());
                }
                HandSpec::Operator(op)
            }
        };
        Ok(Self {
            name: name.to_string(),
            hand,
            mark_at,
            correct,
        })
    }
}

/// A scripted hand read from a CSV file.
#[derive(Debug, Clone, PartialEq)]
pub struct HandRows {
    /// Joints per row.
    pub dims: usize,
    /// Positions, row-major.
    pub rows: Vec<f64>,
    /// The first row whose `mark` column is not 0, if it has one.
    pub mark_row: Option<usize>,
}

impl HandRows {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.rows.len() / self.dims.max(1)
    }

    /// Whether it has no rows.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

/// Parses a hand file (`motion::csv`'s format: a header row of column
/// names, then one row per cycle, 4 ms): one column per joint (`joints` of
/// them, in order), and optionally a column named `mark` (not 0 at the row
/// where the hand presses the mark). Rows are counted from 0, the header
/// excluded; an error names the file, row and column. Every position must
/// lie within the joint's limits; at most `max_rows` rows.
pub fn parse_hand_csv(
    text: &str,
    file: &str,
    joints: usize,
    limits: (&Joints, &Joints),
    max_rows: usize,
) -> Result<HandRows, String> {
    let path = std::path::Path::new(file);
    // One column per joint, and the mark's.
    let opts = motion::csv::ParseOptions {
        max_columns: MAX_JOINTS + 1,
    };
    let t = motion::csv::parse_with(text, path, opts).map_err(|e| format!("hand file {e}"))?;
    let mark_col = t.columns.iter().position(|n| n == "mark");
    let joint_cols: Vec<usize> = (0..t.dims()).filter(|&c| Some(c) != mark_col).collect();
    if joint_cols.len() != joints {
        return Err(format!(
            "hand file {file}: header (line 1): {} joint columns ({}), the arm has {joints} joints",
            joint_cols.len(),
            t.columns.join(",")
        ));
    }
    let n_rows = t.n_rows();
    if n_rows == 0 {
        return Err(format!(
            "hand file {file}: no rows after the header (a hand needs at least one)"
        ));
    }
    if n_rows > max_rows {
        return Err(format!(
            "hand file {file}: {n_rows} rows, more than {max_rows} (robot.demo_max_s at the cell's rate)"
        ));
    }
    let mut rows = Vec::with_capacity(n_rows * joints);
    let mut mark_row = None;
    for r in 0..n_rows {
        let row = t.row(r);
        for (j, &c) in joint_cols.iter().enumerate() {
            let v = row[c];
            if !(limits.0[j]..=limits.1[j]).contains(&v) {
                return Err(format!(
                    "hand file {file}: row {r}, column {c} ('{}'): {v} rad is outside the joint's position limits [{}, {}]",
                    t.columns[c], limits.0[j], limits.1[j]
                ));
            }
            rows.push(v);
        }
        if let Some(c) = mark_col
            && row[c] != 0.0
        {
            mark_row.get_or_insert(r);
        }
    }
    Ok(HandRows {
        dims: joints,
        rows,
        mark_row,
    })
}

/// The path the arm just ran, for the operator model: the measured
/// positions from the moment the arm last started moving from rest, through
/// the run, until it has been at rest again for [`REST_CYCLES`]. The buffer
/// is allocated once; [`LastRun::push`] never allocates.
#[derive(Debug)]
pub struct LastRun {
    n: usize,
    buf: Vec<f64>,
    rest_cycles: u32,
    /// A run is being recorded (moving, or resting less than REST_CYCLES).
    active: bool,
    overflow: bool,
}

impl LastRun {
    /// A buffer for `max_rows` rows of `n` joints.
    pub fn new(n: usize, max_rows: usize) -> Self {
        Self {
            n,
            buf: Vec::with_capacity(n * max_rows),
            rest_cycles: REST_CYCLES,
            active: false,
            overflow: false,
        }
    }

    /// Takes one cycle: the measured position and whether the arm is at rest.
    pub fn push(&mut self, q: &Joints, at_rest: bool) {
        if at_rest {
            self.rest_cycles = self.rest_cycles.saturating_add(1);
        } else {
            if !self.active && self.rest_cycles >= REST_CYCLES {
                // A new run: forget the old one.
                self.buf.clear();
                self.overflow = false;
            }
            self.active = true;
            self.rest_cycles = 0;
        }
        if self.active {
            if self.buf.len() + self.n <= self.buf.capacity() {
                self.buf.extend_from_slice(&q[..self.n]);
            } else {
                self.overflow = true;
            }
            if self.rest_cycles >= REST_CYCLES {
                self.active = false;
            }
        }
    }

    /// The last run's rows (row-major), once it has ended; why not otherwise.
    pub fn path(&self) -> Result<&[f64], &'static str> {
        if self.active {
            Err("the arm is still running its path (wait until it has rested for 0.1 s)")
        } else if self.buf.is_empty() {
            Err("the arm has not run a path since robot-io started (run a DMP first)")
        } else if self.overflow {
            Err("the last run was longer than robot.demo_max_s: too long to retrace")
        } else {
            Ok(&self.buf)
        }
    }
}

/// How a demonstration ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ended {
    /// `ctl demo stop`.
    Stopped,
    /// The scripted hand reached its last row.
    HandDone,
    /// The buffer (`robot.demo_max_s`) is full.
    BufferFull,
}

/// The recording buffer and the demonstration's state, stepped by the
/// 250 Hz thread: nothing here allocates after [`Recorder::new`].
#[derive(Debug)]
pub struct Recorder {
    n: usize,
    max_rows: usize,
    /// The recording buffer: with robot-io, or away at the writer (None).
    buf: Option<Vec<f64>>,
    /// The hand: its rows, once the worker has them.
    hand: Option<Vec<f64>>,
    hand_mark: Option<usize>,
    status: DemoStatus,
    /// The hand's position while it is being prepared (where the arm stood).
    hold: Joints,
}

impl Recorder {
    /// A recorder for `n` joints and at most `max_rows` rows.
    pub fn new(n: usize, max_rows: usize) -> Self {
        Self {
            n,
            max_rows,
            buf: Some(Vec::with_capacity(n * max_rows)),
            hand: None,
            hand_mark: None,
            status: DemoStatus::default(),
            hold: [0.0; MAX_JOINTS],
        }
    }

    /// The most rows a recording holds.
    pub fn max_rows(&self) -> usize {
        self.max_rows
    }

    /// The status to publish.
    pub fn status(&self) -> &DemoStatus {
        &self.status
    }

    /// Whether the arm is the hand's (preparing or recording).
    pub fn is_active(&self) -> bool {
        self.status.is_active()
    }

    /// Whether it records (the hand has arrived).
    pub fn is_recording(&self) -> bool {
        self.status.demo_state() == Some(DemoState::Recording)
    }

    fn set_state(&mut self, s: DemoState) {
        self.status.state = s.code();
    }

    fn fail_text(&mut self, why: std::fmt::Arguments<'_>) {
        self.status.result.clear();
        let _ = self.status.result.write_fmt(why);
    }

    /// Counts a demo command as taken (start, mark, stop).
    pub fn command_taken(&mut self) {
        self.status.commands_taken += 1;
    }

    /// Starts a demonstration named `name`: the arm is released and held
    /// where it stands (`q`) until the hand arrives. Refused (the status
    /// says why, `Failed`) when the recording buffer is away at the writer
    /// or the arm moves.
    pub fn start(&mut self, name: &str, q: &Joints, at_rest: bool) -> bool {
        let taken = self.status.commands_taken;
        self.status = DemoStatus {
            commands_taken: taken,
            name: FixedStr::new(name),
            ..DemoStatus::default()
        };
        if self.buf.is_none() {
            self.set_state(DemoState::Failed);
            self.fail_text(format_args!(
                "refused: the last demonstration is still being stored"
            ));
            return false;
        }
        if !at_rest {
            self.set_state(DemoState::Failed);
            self.fail_text(format_args!(
                "refused: the arm is moving (a demonstration starts from rest)"
            ));
            return false;
        }
        self.hold = *q;
        self.set_state(DemoState::Preparing);
        true
    }

    /// The worker failed to prepare the hand: the demonstration ends,
    /// nothing recorded. Returns the hand buffer to give back, if any.
    pub fn hand_failed(&mut self, why: &str) {
        if self.status.demo_state() == Some(DemoState::Preparing) {
            self.set_state(DemoState::Failed);
            self.fail_text(format_args!("{why}"));
        }
    }

    /// The hand has arrived: recording starts with this cycle's state. A
    /// hand whose first row is not where the arm stands (`q`, measured) is
    /// refused and handed back (`Err`), as is one that arrives when no
    /// demonstration is being prepared (stopped meanwhile).
    pub fn hand_arrived(
        &mut self,
        rows: Vec<f64>,
        mark_row: Option<usize>,
        q: &Joints,
    ) -> Result<(), Vec<f64>> {
        if self.status.demo_state() != Some(DemoState::Preparing) || rows.len() < self.n {
            return Err(rows);
        }
        if let Some(j) = (0..self.n).find(|&j| (rows[j] - q[j]).abs() > START_TOLERANCE) {
            self.set_state(DemoState::Failed);
            self.fail_text(format_args!(
                "the hand's row 0, joint {j}: {} rad, but the arm stands at {:.4} rad (more than {START_TOLERANCE} rad away; a hand takes the arm where it is)",
                rows[j], q[j]
            ));
            return Err(rows);
        }
        if let Some(m) = mark_row
            && m * self.n >= rows.len()
        {
            self.set_state(DemoState::Failed);
            self.fail_text(format_args!(
                "the hand presses the mark at row {m}, but it has only {} rows",
                rows.len() / self.n
            ));
            return Err(rows);
        }
        self.hand = Some(rows);
        self.hand_mark = mark_row;
        self.set_state(DemoState::Recording);
        Ok(())
    }

    /// Records this cycle's measured position (the state `seq` just
    /// published). `Some` when the recording ends with it (the hand's last
    /// row, or the buffer full).
    pub fn record(&mut self, seq: u64, q: &Joints) -> Option<Ended> {
        if !self.is_recording() {
            return None;
        }
        let buf = self.buf.as_mut()?;
        buf.extend_from_slice(&q[..self.n]);
        let row = self.status.rows;
        if row == 0 {
            self.status.first_seq = seq;
        }
        self.status.rows += 1;
        if self.hand_mark == Some(row as usize) {
            self.status.mark_row = row as i64;
        }
        let hand_rows = self.hand.as_ref().map_or(0, |h| h.len() / self.n) as u64;
        if self.status.rows >= hand_rows {
            return Some(Ended::HandDone);
        }
        if self.status.rows as usize >= self.max_rows {
            self.status.buffer_full = 1;
            return Some(Ended::BufferFull);
        }
        None
    }

    /// Where the hand holds the arm for the step at the end of this cycle:
    /// the hand's next row (the row after the one just recorded), or, while
    /// the hand is being prepared, where the arm stood.
    pub fn hand_target(&self) -> Joints {
        let mut t = self.hold;
        if let (true, Some(h)) = (self.is_recording(), self.hand.as_ref()) {
            let i = (self.status.rows as usize).min(h.len() / self.n - 1);
            t[..self.n].copy_from_slice(&h[i * self.n..(i + 1) * self.n]);
        }
        t
    }

    /// The hand asked for more than the arm's limits in this cycle.
    pub fn limited(&mut self) {
        if self.status.limited_cycles == 0 {
            self.status.first_limited_row = self.status.rows as i64 - 1;
        }
        self.status.limited_cycles += 1;
    }

    /// `ctl demo mark`: the mark at the row recorded in this cycle (the
    /// first row while the hand is still being prepared). The last mark
    /// wins; returns the row it replaced, if any.
    pub fn mark(&mut self) -> Option<i64> {
        if !self.is_active() {
            return None;
        }
        let old = (self.status.mark_row >= 0).then_some(self.status.mark_row);
        self.status.mark_row = self.status.rows.saturating_sub(1) as i64;
        old
    }

    /// Ends the demonstration. While recording: the recording (its buffer,
    /// rows, mark) goes to the writer (`Some`), the state is `Storing`, and
    /// the hand comes back for the worker to free. While preparing: it ends
    /// with nothing recorded (`Failed`).
    pub fn finish(&mut self, how: Ended) -> (Option<Recording>, Option<Vec<f64>>) {
        let hand = self.hand.take();
        match self.status.demo_state() {
            Some(DemoState::Recording) => {
                let rows = self.buf.take().expect("a recording has its buffer");
                self.set_state(DemoState::Storing);
                let mark_row = (self.status.mark_row >= 0).then_some(self.status.mark_row as usize);
                (
                    Some(Recording {
                        name: self.status.name,
                        rows,
                        mark_row,
                        ended: how,
                        limited_cycles: self.status.limited_cycles,
                    }),
                    hand,
                )
            }
            Some(DemoState::Preparing) => {
                self.set_state(DemoState::Failed);
                self.fail_text(format_args!(
                    "stopped before the hand was ready: nothing recorded"
                ));
                (None, hand)
            }
            _ => (None, hand),
        }
    }

    /// The cell left lead-through (a safe stop): the demonstration is
    /// given up, nothing stored.
    pub fn abort(&mut self, why: &str) -> Option<Vec<f64>> {
        if !self.is_active() {
            return None;
        }
        let rows = self.status.rows;
        self.set_state(DemoState::Failed);
        self.fail_text(format_args!("aborted at row {rows}: {why}; nothing stored"));
        if let Some(b) = self.buf.as_mut() {
            b.clear();
        }
        self.hand.take()
    }

    /// The writer is done: its buffer comes back (cleared), the result and
    /// what became of the corrected DMP.
    pub fn stored(&mut self, mut buf: Vec<f64>, result: Result<&str, &str>, formed: &Formed) {
        buf.clear();
        self.buf = Some(buf);
        if self.status.demo_state() == Some(DemoState::Storing) {
            match result {
                Ok(path) => {
                    self.set_state(DemoState::Stored);
                    self.fail_text(format_args!("{path}"));
                }
                Err(why) => {
                    self.set_state(DemoState::Failed);
                    self.fail_text(format_args!("{why}"));
                }
            }
            self.status.correction_state = formed.state.code();
            self.status.retained_until = formed.retained_until.map_or(-1, |m| m as i64);
            self.status.dmp = formed.dmp;
            self.status.correction = formed.text;
        }
    }
}

/// What became of a stored demonstration's corrected DMP (the writer's
/// answer, for [`DemoStatus`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Formed {
    /// Formed, not formed, or not asked.
    pub state: CorrectionState,
    /// Its library entry (once formed).
    pub dmp: FixedStr<64>,
    /// M, the run's rows kept.
    pub retained_until: Option<usize>,
    /// Its figures, or why it was not formed.
    pub text: FixedStr<256>,
}

impl Formed {
    /// Not asked (`--no-correct`, or the demonstration was not stored).
    pub fn not_asked(why: &str) -> Self {
        Self {
            state: CorrectionState::None,
            dmp: FixedStr::empty(),
            retained_until: None,
            text: FixedStr::new(why),
        }
    }

    /// Not formed, and why.
    pub fn not_formed(why: &str) -> Self {
        Self {
            state: CorrectionState::NotFormed,
            ..Self::not_asked(why)
        }
    }
}

/// A finished recording, on its way to the writer.
#[derive(Debug)]
pub struct Recording {
    /// The demonstration's name.
    pub name: FixedStr<64>,
    /// The measured positions, one row per cycle.
    pub rows: Vec<f64>,
    /// The mark's row.
    pub mark_row: Option<usize>,
    /// How it ended.
    pub ended: Ended,
    /// Cycles the hand was held at the arm's limits.
    pub limited_cycles: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demo_arguments_are_parsed_and_refused_with_their_reason() {
        let s = DemoSpec::parse(&["d1", "--hand", "/tmp/h.csv", "--mark-at", "12"]).unwrap();
        assert_eq!(s.name, "d1");
        assert_eq!(s.hand, HandSpec::File("/tmp/h.csv".into()));
        assert_eq!(s.mark_at, Some(12));
        let s = DemoSpec::parse(&[
            "fix",
            "--operator",
            "--target",
            "0.1,0.2",
            "--speed",
            "0.15",
            "--seed",
            "9",
        ])
        .unwrap();
        let HandSpec::Operator(p) = s.hand else {
            panic!()
        };
        assert_eq!((p.target, p.speed, p.seed), (vec![0.1, 0.2], 0.15, 9));
        let refused = |w: &[&str], why: &str| {
            let e = DemoSpec::parse(w).unwrap_err();
            assert!(e.contains(why), "{w:?}: {e}");
        };
        // The correction's options, and its default names.
        let s = DemoSpec::parse(&["fix", "--hand", "/h.csv"]).unwrap();
        assert_eq!(
            s.correct,
            CorrectSpec {
                enabled: true,
                dmp: "fix-dmp".into(),
                run: "fix-run".into(),
                parent: None,
                lambda: correction::DEFAULT_LAMBDA,
                retain_until: None,
            }
        );
        let s = DemoSpec::parse(&[
            "fix",
            "--hand",
            "/h.csv",
            "--dmp",
            "place2",
            "--parent",
            "place",
            "--lambda",
            "3",
            "--retain-until",
            "120",
        ])
        .unwrap();
        assert_eq!(s.correct.dmp, "place2");
        assert_eq!(s.correct.parent.as_deref(), Some("place"));
        assert_eq!((s.correct.lambda, s.correct.retain_until), (3.0, Some(120)));
        let s = DemoSpec::parse(&["fix", "--hand", "/h.csv", "--no-correct"]).unwrap();
        assert!(!s.correct.enabled);
        refused(
            &["fix", "--hand", "/h.csv", "--no-correct", "--dmp", "x"],
            "--dmp applies to the correction, which --no-correct turns off",
        );
        refused(
            &["fix", "--hand", "/h.csv", "--lambda", "0"],
            "--lambda 0 is out of range",
        );
        refused(
            &["fix", "--hand", "/h.csv", "--retain-until", "2"],
            "at least 3 rows",
        );
        refused(
            &["fix", "--hand", "/h.csv", "--dmp", "fix"],
            "a name of its own",
        );
        refused(
            &["fix", "--hand", "/h.csv", "--dmp", "a/b"],
            "'/' is not allowed",
        );
        refused(
            &["fix", "--hand", "/h.csv", "--parent", "fix-dmp"],
            "its own parent",
        );
        let long = "x".repeat(61);
        refused(
            &[&long, "--hand", "/h.csv"],
            "too long for the entry of the run",
        );
        assert!(DemoSpec::parse(&[&long, "--hand", "/h.csv", "--no-correct"]).is_ok());
        refused(&[], "usage: demo start NAME");
        refused(&["d1"], "needs a hand");
        refused(&["d/1", "--operator"], "'/' is not allowed");
        refused(&[".x", "--operator"], "starts with '.'");
        refused(&["--hand", "f"], "needs a NAME first");
        refused(&["d1", "--hand", "f", "--operator"], "not both");
        refused(
            &["d1", "--hand", "f", "--seed", "3"],
            "--seed applies to --operator",
        );
        refused(&["d1", "--operator"], "needs --target");
        refused(&["d1", "--operator", "--target", "0.1,x"], "value 1 'x'");
        refused(
            &["d1", "--operator", "--target", "0.1", "--speed", "9"],
            "operator speed = 9 is out of range",
        );
        refused(
            &["d1", "--hand", "f", "--mark-at", "-1"],
            "not a row number",
        );
        refused(&["d1", "--hand", "f", "--fast"], "unknown option '--fast'");
    }

    #[test]
    fn a_hand_file_is_read_and_a_bad_one_is_named_by_row_and_column() {
        let lim = ([-1.0; MAX_JOINTS], [1.0; MAX_JOINTS]);
        let l = (&lim.0, &lim.1);
        let h = parse_hand_csv(
            "q0,q1,mark\n0.1,0.2,0\n0.1,0.3,1\n0.2,0.3,0\n",
            "h",
            2,
            l,
            10,
        )
        .unwrap();
        assert_eq!(h.rows, vec![0.1, 0.2, 0.1, 0.3, 0.2, 0.3]);
        assert_eq!((h.len(), h.mark_row), (3, Some(1)));
        let bad = |text: &str, why: &str| {
            let e = parse_hand_csv(text, "h.csv", 2, l, 3).unwrap_err();
            assert!(e.starts_with("hand file h.csv: "), "{e}");
            assert!(e.contains(why), "{e}\n does not say: {why}");
        };
        bad("q0,q1\n", "no data rows after the header");
        bad(
            "q0\n0.1\n",
            "header (line 1): 1 joint columns (q0), the arm has 2 joints",
        );
        bad("q0,q1\n0.1,0.2\n0.1,x\n", "row 1 (line 3), column 1 ('q1')");
        bad(
            "q0,q1\n1.5,0.2\n",
            "row 0, column 0 ('q0'): 1.5 rad is outside the joint's position limits [-1, 1]",
        );
        bad("q0,q1\n0,0\n0,0\n0,0\n0,0\n", "4 rows, more than 3");
        bad("q0,mark,q1\n0,y,0\n", "row 0 (line 2), column 1 ('mark')");
    }

    fn q(v: f64) -> Joints {
        let mut q = [0.0; MAX_JOINTS];
        q[0] = v;
        q
    }

    #[test]
    fn the_recorder_keeps_every_row_the_last_mark_and_hands_its_buffer_back() {
        let mut r = Recorder::new(1, 5);
        let cap = r.buf.as_ref().unwrap().capacity();
        assert!(r.start("d", &q(0.0), true));
        assert_eq!(r.status().demo_state(), Some(DemoState::Preparing));
        assert_eq!(r.hand_target()[0], 0.0, "held where it stood");
        // A hand that does not start where the arm is: refused.
        assert!(r.hand_arrived(vec![0.5, 0.6], None, &q(0.0)).is_err());
        assert_eq!(r.status().demo_state(), Some(DemoState::Failed));
        assert!(
            r.status()
                .result
                .as_str()
                .contains("row 0, joint 0: 0.5 rad")
        );
        assert!(r.start("d", &q(0.0), true));
        r.hand_arrived(vec![0.0, 0.1, 0.2], Some(2), &q(0.0))
            .unwrap();
        assert_eq!(r.record(7, &q(0.0)), None);
        assert_eq!(r.status().first_seq, 7, "row 0 is state 7");
        assert_eq!(r.hand_target()[0], 0.1);
        assert_eq!(r.mark(), None);
        assert_eq!(r.status().mark_row, 0);
        assert_eq!(r.record(7, &q(0.1)), None);
        assert_eq!(r.mark(), Some(0), "the last mark wins");
        assert_eq!(r.status().mark_row, 1);
        // The hand's mark at row 2 comes later: it wins.
        assert_eq!(r.record(7, &q(0.2)), Some(Ended::HandDone));
        assert_eq!(r.status().mark_row, 2);
        let (rec, hand) = r.finish(Ended::HandDone);
        let rec = rec.unwrap();
        assert_eq!(rec.rows, vec![0.0, 0.1, 0.2]);
        assert_eq!(rec.mark_row, Some(2));
        assert_eq!(hand.unwrap().len(), 3);
        assert_eq!(r.status().demo_state(), Some(DemoState::Storing));
        // While the buffer is away, a new start is refused.
        assert!(!r.start("e", &q(0.0), true));
        assert!(r.status().result.as_str().contains("still being stored"));
        let formed = Formed {
            state: CorrectionState::Formed,
            dmp: FixedStr::new("d-dmp"),
            retained_until: Some(40),
            text: FixedStr::new("M 40 of 90"),
        };
        r.stored(rec.rows, Ok("/lib/d.json"), &formed);
        assert_eq!(r.buf.as_ref().unwrap().capacity(), cap, "the same buffer");
        // The refused start above took the status: the store's answer does
        // not overwrite it.
        assert_eq!(r.status().demo_state(), Some(DemoState::Failed));
        assert_eq!(r.status().correction_state(), Some(CorrectionState::None));
        // The buffer's end ends the recording.
        assert!(r.start("f", &q(0.0), true));
        r.hand_arrived(vec![0.0; 10], None, &q(0.0)).unwrap();
        for k in 0..4 {
            assert_eq!(r.record(7, &q(0.0)), None, "row {k}");
        }
        assert_eq!(r.record(7, &q(0.0)), Some(Ended::BufferFull));
        assert_eq!(r.status().buffer_full, 1);
        let (rec, _) = r.finish(Ended::BufferFull);
        assert_eq!(rec.unwrap().rows.len(), 5);
        assert_eq!(r.buf.as_ref().map(Vec::capacity), None);
    }

    #[test]
    fn the_stored_answer_shows_the_corrected_dmp_or_why_there_is_none() {
        let mut r = Recorder::new(1, 10);
        for (name, formed) in [
            (
                "a",
                Formed {
                    state: CorrectionState::Formed,
                    dmp: FixedStr::new("a-dmp"),
                    retained_until: Some(40),
                    text: FixedStr::new("M 40 of 90"),
                },
            ),
            ("b", Formed::not_formed("no mark was pressed in 'b'")),
        ] {
            assert!(r.start(name, &q(0.0), true));
            r.hand_arrived(vec![0.0; 3], None, &q(0.0)).unwrap();
            r.record(1, &q(0.0));
            let (rec, _) = r.finish(Ended::Stopped);
            r.stored(rec.unwrap().rows, Ok("/lib/x"), &formed);
            let st = r.status();
            assert_eq!(st.demo_state(), Some(DemoState::Stored));
            assert_eq!(st.correction_state(), Some(formed.state));
            assert_eq!(st.dmp, formed.dmp);
            assert_eq!(
                st.retained_until,
                formed.retained_until.map_or(-1, |m| m as i64)
            );
            assert_eq!(st.correction, formed.text);
        }
        // A new demonstration starts with no correction shown.
        assert!(r.start("c", &q(0.0), true));
        assert_eq!(r.status().correction_state(), Some(CorrectionState::None));
        assert_eq!(
            (r.status().dmp.as_str(), r.status().retained_until),
            ("", -1)
        );
    }

    #[test]
    fn the_last_run_is_the_path_from_the_last_start_from_rest() {
        let mut l = LastRun::new(1, 100);
        assert!(l.path().is_err());
        for k in 0..10 {
            l.push(&q(0.0), true);
            assert!(l.path().is_err(), "{k}");
        }
        for k in 0..20 {
            l.push(&q(k as f64), false);
        }
        assert!(l.path().unwrap_err().contains("still running"));
        for _ in 0..REST_CYCLES {
            l.push(&q(19.0), true);
        }
        let p = l.path().unwrap();
        assert_eq!(p.len(), 20 + REST_CYCLES as usize);
        assert_eq!((p[0], p[p.len() - 1]), (0.0, 19.0));
        // A new run replaces it.
        for k in 0..5 {
            l.push(&q(-(k as f64)), false);
        }
        for _ in 0..REST_CYCLES {
            l.push(&q(-4.0), true);
        }
        assert_eq!(l.path().unwrap()[0], 0.0);
        assert_eq!(l.path().unwrap().len(), 5 + REST_CYCLES as usize);
    }
}
