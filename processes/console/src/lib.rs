//! The console: talks to a running cell over its command channel.
//!
//! [`Console`] is the client `snapcell status` and `snapcell ctl` use; the
//! rendering functions turn a [`CellStatus`] into a table or JSON.

pub mod panels;
pub mod plots;
pub mod tui;

use std::time::Duration;

use runtime::ipc::{CellNode, CommandClient, IpcError};
use serde::Serialize;
use shared_types::{CellStatus, CommandResponse};

/// How long a command waits for the cell's answer.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(2);

/// A connection to the command channel of one cell instance.
pub struct Console {
    _node: CellNode,
    client: CommandClient,
}

impl Console {
    /// Connects to the cell `instance`; [`IpcError::NoCell`] when none runs.
    pub fn connect(instance: &str) -> Result<Self, IpcError> {
        Self::connect_in(instance, &runtime::cell_dir::path())
    }

    /// As [`Console::connect`], to a cell whose cell directory is `dir`
    /// (see [`runtime::cell_dir`]).
    pub fn connect_in(instance: &str, dir: &std::path::Path) -> Result<Self, IpcError> {
        runtime::ipc::quiet_iceoryx_logs();
        let node = CellNode::new_in(instance, &format!("console-{}", std::process::id()), dir)?;
        let client = node.command_client()?;
        Ok(Self {
            _node: node,
            client,
        })
    }

    /// Sends a command line and returns the cell's answer.
    pub fn call(&self, line: &str) -> Result<CommandResponse, IpcError> {
        self.client.call(line, ANSWER_TIMEOUT)
    }
}

/// One process as shown by `snapcell status --json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ProcessView {
    /// Name.
    pub name: String,
    /// Pid (0 when not running).
    pub pid: u32,
    /// Supervised state.
    pub state: String,
    /// Restarts.
    pub restarts: u32,
    /// Whether it is critical.
    pub critical: bool,
    /// Milliseconds since its last heartbeat (null: none yet).
    pub heartbeat_age_ms: Option<u32>,
    /// Work items it reported.
    pub processed: u64,
    /// Faults it reported.
    pub faults: u64,
    /// Log lines it dropped because its output did not take them.
    pub log_dropped: u64,
    /// Why it last exited.
    pub last_exit: String,
    /// Its own status line.
    pub detail: String,
    /// Another instance that may publish for its role (a hot swap's), 0: none.
    pub overlap_pid: u32,
    /// What it refused or lost of each topic it reads.
    pub inputs: Vec<runtime::trust::InputSummary>,
    /// What it sent and failed to send of each topic it writes.
    pub outputs: Vec<runtime::trust::OutputSummary>,
}

/// The cell as shown by `snapcell status --json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct CellView {
    /// The launcher's status counter (one per published status; it starts
    /// again with every launcher).
    pub seq: u64,
    /// Cell mode.
    pub mode: String,
    /// Launcher pid.
    pub launcher_pid: u32,
    /// Nodes in the instance that are neither the cell's nor a known
    /// client's (an alarm).
    pub unknown_nodes: u32,
    /// Samples the launcher refused for their publisher.
    pub foreign_samples: u64,
    /// Log lines the launcher dropped because its output did not take them.
    pub launcher_log_dropped: u64,
    /// Processes in start order.
    pub processes: Vec<ProcessView>,
    /// robot-io's lead-through demonstration (the newest).
    pub demo: DemoView,
    /// The logger's recordings in this run (the newest
    /// [`shared_types::MAX_RECORDINGS`]), oldest first.
    pub recordings: Vec<RecordingView>,
    /// Recordings started in this run (some perhaps no longer listed).
    pub recordings_total: u32,
}

/// One recording as shown by `snapcell status --json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct RecordingView {
    /// Its name.
    pub name: String,
    /// The file being written (`.mcap.part`) or finished (`.mcap`).
    pub file: String,
    /// `recording`, `disk-full`, `stopping`, `done` or `failed`.
    pub state: String,
    /// Part files begun.
    pub parts: u32,
    /// Messages in its files (up to their last checkpoints).
    pub messages: u64,
    /// Bytes of its files (up to their last checkpoints).
    pub bytes: u64,
    /// Messages it could not keep (a full disk, a failure).
    pub lost: u64,
    /// Why it failed, or what went wrong on the way (null: nothing).
    pub reason: Option<String>,
}

impl From<&shared_types::Recording> for RecordingView {
    fn from(r: &shared_types::Recording) -> Self {
        Self {
            name: r.name.to_string(),
            file: r.file.to_string(),
            state: r.state_name(),
            parts: r.parts,
            messages: r.messages,
            bytes: r.bytes,
            lost: r.lost,
            reason: (!r.reason.as_str().is_empty()).then(|| r.reason.to_string()),
        }
    }
}

impl RecordingView {
    /// One line for people: `recording r1: done, 12034 messages, 1.2 MB,
    /// /rec/r1.mcap`.
    pub fn line(&self) -> String {
        let mut s = format!(
            "recording {}: {}, {} messages, {} bytes",
            self.name, self.state, self.messages, self.bytes
        );
        if self.parts > 1 {
            s.push_str(&format!(", {} parts", self.parts));
        }
        if self.lost > 0 {
            s.push_str(&format!(", {} lost", self.lost));
        }
        if !self.file.is_empty() {
            s.push_str(&format!(", {}", self.file));
        }
        if let Some(r) = &self.reason {
            s.push_str(&format!(": {r}"));
        }
        s
    }
}

/// A lead-through demonstration as shown by `snapcell status --json`.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct DemoView {
    /// `none`, `preparing`, `recording`, `storing`, `stored` or `failed`.
    pub state: String,
    /// Its name.
    pub name: String,
    /// Rows recorded so far (one per cycle).
    pub rows: u64,
    /// The joint state recorded as row 0 (row k is state `first_seq + k`).
    pub first_seq: u64,
    /// The mark's row (null: none).
    pub mark_row: Option<u64>,
    /// Cycles in which the hand was held at the arm's limits.
    pub limited_cycles: u64,
    /// The first such row (null: none).
    pub first_limited_row: Option<u64>,
    /// Whether the recording ended because its buffer was full.
    pub buffer_full: bool,
    /// The file it was stored in (once stored).
    pub path: Option<String>,
    /// Why it failed (once failed).
    pub error: Option<String>,
    /// Demo commands robot-io has taken.
    pub commands_taken: u64,
    /// The corrected DMP: `none` (not asked), `formed` or `not-formed`.
    pub correction: String,
    /// Its library entry, once formed.
    pub dmp: Option<String>,
    /// M, the rows of the run it kept (once formed).
    pub retained_until: Option<u64>,
    /// The correction's figures, or why it was not formed.
    pub correction_detail: Option<String>,
}

impl From<&shared_types::DemoStatus> for DemoView {
    fn from(d: &shared_types::DemoStatus) -> Self {
        use shared_types::DemoState;
        let state = d.demo_state();
        let result = d.result.to_string();
        Self {
            state: state.map_or_else(|| format!("unknown({})", d.state), |s| s.to_string()),
            name: d.name.to_string(),
            rows: d.rows,
            first_seq: d.first_seq,
            mark_row: u64::try_from(d.mark_row).ok(),
            limited_cycles: d.limited_cycles,
            first_limited_row: u64::try_from(d.first_limited_row).ok(),
            buffer_full: d.buffer_full != 0,
            path: (state == Some(DemoState::Stored)).then(|| result.clone()),
            error: (state == Some(DemoState::Failed)).then_some(result),
            commands_taken: d.commands_taken,
            correction: d.correction_state().map_or_else(
                || format!("unknown({})", d.correction_state),
                |c| c.to_string(),
            ),
            dmp: (!d.dmp.as_str().is_empty()).then(|| d.dmp.to_string()),
            retained_until: u64::try_from(d.retained_until).ok(),
            correction_detail: (!d.correction.as_str().is_empty())
                .then(|| d.correction.to_string()),
        }
    }
}

impl DemoView {
    /// One line for people: `demo d1: recording, 412 rows, mark at row 200`.
    pub fn line(&self) -> String {
        if self.state == "none" {
            return "demo: none".into();
        }
        let mut s = format!("demo {}: {}, {} rows", self.name, self.state, self.rows);
        if let Some(m) = self.mark_row {
            s.push_str(&format!(", mark at row {m}"));
        }
        if self.limited_cycles > 0 {
            s.push_str(&format!(
                ", held at the arm's limits in {} cycles",
                self.limited_cycles
            ));
        }
        if self.buffer_full {
            s.push_str(", ended: buffer full (robot.demo_max_s)");
        }
        if let Some(p) = &self.path {
            s.push_str(&format!(", stored in {p}"));
        }
        if let Some(e) = &self.error {
            s.push_str(&format!(": {e}"));
        }
        match (self.correction.as_str(), &self.dmp, &self.correction_detail) {
            ("formed", Some(d), _) => s.push_str(&format!(
                "; corrected DMP '{d}' (M {}): run it with dmp run {d}",
                self.retained_until.unwrap_or(0)
            )),
            ("not-formed", _, Some(why)) => s.push_str(&format!("; no corrected DMP: {why}")),
            _ => {}
        }
        s
    }
}

impl From<&CellStatus> for CellView {
    fn from(s: &CellStatus) -> Self {
        Self {
            seq: s.seq,
            mode: s
                .cell_mode()
                .map_or_else(|| format!("unknown({})", s.mode), |m| m.to_string()),
            launcher_pid: s.launcher_pid,
            unknown_nodes: s.unknown_nodes,
            foreign_samples: s.foreign_samples,
            launcher_log_dropped: s.launcher_log_dropped,
            processes: s
                .processes()
                .iter()
                .map(|p| ProcessView {
                    name: p.name.to_string(),
                    pid: p.pid,
                    state: p
                        .supervised_state()
                        .map_or_else(|| format!("unknown({})", p.state), |m| m.to_string()),
                    restarts: p.restarts,
                    critical: p.critical != 0,
                    heartbeat_age_ms: (p.heartbeat_age_ms != u32::MAX)
                        .then_some(p.heartbeat_age_ms),
                    processed: p.processed,
                    faults: p.faults,
                    log_dropped: p.log_dropped,
                    last_exit: p.last_exit.to_string(),
                    detail: p.detail.to_string(),
                    overlap_pid: p.overlap_pid,
                    inputs: runtime::trust::summaries(p.inputs()),
                    outputs: runtime::trust::output_summaries(p.outputs()),
                })
                .collect(),
            demo: DemoView::from(&s.demo),
            recordings: s
                .recordings
                .list()
                .iter()
                .map(RecordingView::from)
                .collect(),
            recordings_total: s.recordings.total,
        }
    }
}

/// The status as a fixed-width table.
pub fn render_table(s: &CellStatus) -> String {
    let v = CellView::from(s);
    let mut out = format!("cell: {}  (launcher pid {})\n", v.mode, v.launcher_pid);
    out.push_str(&format!(
        "{:<12} {:>7} {:<13} {:>8} {:>6} {:<28} {}\n",
        "PROCESS", "PID", "STATE", "RESTARTS", "HB ms", "LAST EXIT", "DETAIL"
    ));
    for p in &v.processes {
        let hb = p
            .heartbeat_age_ms
            .map_or_else(|| "-".to_string(), |a| a.to_string());
        let name = if p.critical {
            format!("{}*", p.name)
        } else {
            p.name.clone()
        };
        out.push_str(&format!(
            "{:<12} {:>7} {:<13} {:>8} {:>6} {:<28} {}\n",
            name,
            p.pid,
            p.state,
            p.restarts,
            hb,
            if p.last_exit.is_empty() {
                "-"
            } else {
                &p.last_exit
            },
            p.detail
        ));
    }
    out.push_str("(* critical: its failure puts the arm into safe stop)\n");
    if v.demo.state != "none" {
        out.push_str(&v.demo.line());
        out.push('\n');
    }
    for r in &v.recordings {
        out.push_str(&r.line());
        out.push('\n');
    }
    out
}

/// The status as pretty JSON.
pub fn render_json(s: &CellStatus) -> String {
    serde_json::to_string_pretty(&CellView::from(s)).expect("a CellView always serialises")
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::{FixedStr, ProcessStatus, SupervisedState};

    #[test]
    fn renders_every_process() {
        let mut s = CellStatus {
            n_processes: 1,
            ..CellStatus::default()
        };
        s.processes[0] = ProcessStatus {
            name: FixedStr::new("classifier"),
            pid: 42,
            state: SupervisedState::Running.code(),
            restarts: 1,
            last_exit: FixedStr::new("killed by signal 9 (SIGKILL)"),
            heartbeat_age_ms: 12,
            ..ProcessStatus::default()
        };
        let t = render_table(&s);
        assert!(t.contains("classifier") && t.contains("killed by signal 9") && t.contains("42"));
        let j: serde_json::Value = serde_json::from_str(&render_json(&s)).unwrap();
        assert_eq!(j["processes"][0]["restarts"], 1);
        assert_eq!(j["processes"][0]["state"], "running");
        assert_eq!(j["mode"], "starting");
        assert_eq!(j["seq"], 0);
    }

    #[test]
    fn recordings_are_listed_in_the_table_and_the_json() {
        use shared_types::{Recording, RecordingState};
        let mut s = CellStatus::default();
        s.recordings.push(Recording {
            name: FixedStr::new("r1"),
            file: FixedStr::new("/rec/r1.mcap"),
            state: RecordingState::Done.code(),
            parts: 1,
            messages: 1200,
            bytes: 56_000,
            ..Recording::default()
        });
        s.recordings.push(Recording {
            name: FixedStr::new("r2"),
            file: FixedStr::new("/rec/r2.mcap.part"),
            state: RecordingState::Failed.code(),
            parts: 1,
            messages: 30,
            bytes: 4000,
            reason: FixedStr::new("the logger exited while recording"),
            ..Recording::default()
        });
        let t = render_table(&s);
        assert!(
            t.contains("recording r1: done, 1200 messages, 56000 bytes, /rec/r1.mcap\n"),
            "{t}"
        );
        assert!(
            t.contains("recording r2: failed, 30 messages, 4000 bytes, /rec/r2.mcap.part: the logger exited while recording\n"),
            "{t}"
        );
        let j: serde_json::Value = serde_json::from_str(&render_json(&s)).unwrap();
        assert_eq!(j["recordings_total"], 2);
        let r = &j["recordings"];
        assert_eq!(
            (r[0]["name"].as_str(), r[0]["state"].as_str()),
            (Some("r1"), Some("done"))
        );
        assert_eq!(
            (r[0]["messages"].as_u64(), r[0]["bytes"].as_u64()),
            (Some(1200), Some(56_000))
        );
        assert_eq!(r[0]["reason"], serde_json::Value::Null);
        assert_eq!(r[1]["state"], "failed");
        assert_eq!(r[1]["reason"], "the logger exited while recording");
    }

    #[test]
    fn the_demo_line_and_json_show_the_corrected_dmp_or_why_there_is_none() {
        use shared_types::{CorrectionState, DemoState, DemoStatus};
        let mut d = DemoStatus {
            state: DemoState::Stored.code(),
            name: FixedStr::new("fix"),
            rows: 900,
            mark_row: 412,
            result: FixedStr::new("/lib/fix"),
            correction_state: CorrectionState::Formed.code(),
            retained_until: 377,
            dmp: FixedStr::new("fix-dmp"),
            correction: FixedStr::new("M 377 of 800, fast in 0.21 ms"),
            ..DemoStatus::default()
        };
        let v = DemoView::from(&d);
        assert_eq!(
            v.line(),
            "demo fix: stored, 900 rows, mark at row 412, stored in /lib/fix; corrected DMP 'fix-dmp' (M 377): run it with dmp run fix-dmp"
        );
        let j = serde_json::to_value(&v).unwrap();
        assert_eq!(
            (j["correction"].as_str(), j["dmp"].as_str()),
            (Some("formed"), Some("fix-dmp"))
        );
        assert_eq!(j["retained_until"], 377);
        d.correction_state = CorrectionState::NotFormed.code();
        d.dmp = FixedStr::empty();
        d.retained_until = -1;
        d.correction = FixedStr::new("no mark was pressed in 'fix'");
        let v = DemoView::from(&d);
        assert!(
            v.line()
                .ends_with("; no corrected DMP: no mark was pressed in 'fix'"),
            "{}",
            v.line()
        );
        assert_eq!((v.dmp, v.retained_until), (None, None));
    }
}
