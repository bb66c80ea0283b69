//! Reading the trajectory the arm took in a recorded run, for `snapcell
//! dmp from-run` (issue 8, item 5).
//!
//! - **An MCAP recording of the logger**: the `/joint_state` messages
//!   (JSON: `seq`, `sim_time`, `mode`, `q`, ...; see
//!   `processes/logger/src/mcap_log.rs`) while the arm's mode is `running`,
//!   in `seq` order, their measured positions `q`. A `.mcap.part` that a
//!   killed logger left is read up to where it ends. The recording must be
//!   of a 250 Hz cell (its `snapcell` metadata's `rate_hz`). A gap in `seq`
//!   (states the logger could not keep) of up to [`MAX_FILLED`] states is
//!   filled in linearly and said so in the description; a longer one is
//!   refused, naming the states missing and when.
//!   The recording's config (metadata `config_toml`) says which DMP files
//!   its tasks ran; `/motion_reference` says which primitive ran when.
//! - **A sim CSV** (`snapcell sim --out`): its `y_a` column (the arm's true
//!   position), its `t` column for `--from` / `--to`.
//!
//! `--from` / `--to` select by the run's time: `sim_time` (the arm's time,
//! 0 when the cell started running) or the CSV's `t`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use motion::csv::{self, Trajectory};

/// What was read.
#[derive(Debug)]
pub struct Run {
    /// The positions, one row per 4 ms sample.
    pub traj: Trajectory,
    /// The run's time of the first and last row (s).
    pub span: (f64, f64),
    /// What it is, for the description ("MCAP recording ... of instance X").
    pub what: String,
    /// The DMP files of the config tasks that ran in the part taken (MCAP
    /// only: from the recording's config and `/motion_reference`).
    pub ran: Vec<PathBuf>,
}

/// A run that cannot be used: the message names the file and where.
#[derive(Debug)]
pub struct Bad(pub String);

fn bad(path: &Path, msg: impl std::fmt::Display) -> Bad {
    Bad(format!("{}: {msg}", path.display()))
}

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

/// The most states in a row missing from a recording (the logger could not
/// keep them) that are filled in on the straight line between their
/// neighbours (100 ms); a longer gap is refused.
pub const MAX_FILLED: usize = 25;

/// Reads `path` (MCAP or sim CSV, told apart by the MCAP magic bytes),
/// keeping the samples whose time is within `[from, to]`.
pub fn read(path: &Path, from: Option<f64>, to: Option<f64>) -> Result<Run, Bad> {
    for (name, v) in [("--from", from), ("--to", to)] {
        if let Some(v) = v
            && !v.is_finite()
        {
            return Err(Bad(format!("{name} {v} is not a finite time")));
        }
    }
    if let (Some(f), Some(t)) = (from, to)
        && f >= t
    {
        return Err(Bad(format!("--from {f} s is not before --to {t} s")));
    }
    let mut head = [0u8; 8];
    let n = {
        use std::io::Read;
        let mut f =
            std::fs::File::open(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
        f.read(&mut head)
            .map_err(|e| bad(path, format!("cannot read: {e}")))?
    };
    let run = if n == 8 && head == MCAP_MAGIC {
        read_mcap(path, from, to)?
    } else {
        read_sim_csv(path, from, to)?
    };
    Ok(run)
}

fn in_window(t: f64, from: Option<f64>, to: Option<f64>) -> bool {
    from.is_none_or(|f| t >= f - 1e-9) && to.is_none_or(|e| t <= e + 1e-9)
}

fn read_sim_csv(path: &Path, from: Option<f64>, to: Option<f64>) -> Result<Run, Bad> {
    let all = csv::load_with(path, csv::ParseOptions { max_columns: 64 })
        .map_err(|e| Bad(e.to_string()))?;
    let ya: Vec<&str> = all
        .columns
        .iter()
        .map(String::as_str)
        .filter(|c| *c == "y_a" || c.starts_with("y_a"))
        .collect();
    if ya.is_empty() {
        return Err(bad(
            path,
            format!(
                "header (line 1): no column 'y_a' (not a `snapcell sim --out` CSV nor an MCAP recording; columns: {})",
                all.columns.join(",")
            ),
        ));
    }
    let y = csv::select(&all, path, &ya).map_err(|e| Bad(e.to_string()))?;
    let t = csv::select(&all, path, &["t"]).ok();
    let mut rows = Vec::new();
    let mut span = (f64::NAN, f64::NAN);
    for k in 0..y.n_rows() {
        let tk = t.as_ref().map_or(k as f64 * motion::DT, |t| t.rows[k]);
        if in_window(tk, from, to) {
            if rows.is_empty() {
                span.0 = tk;
            }
            span.1 = tk;
            rows.extend_from_slice(y.row(k));
        }
    }
    if let Some(t) = &t {
        for k in 1..t.n_rows() {
            let dt = t.rows[k] - t.rows[k - 1];
            if (dt - motion::DT).abs() > 1e-6 {
                return Err(bad(
                    path,
                    format!(
                        "row {k} (line {}), column 't': {dt} s after the row before, a trajectory has one row per 4 ms",
                        k + 2
                    ),
                ));
            }
        }
    }
    Ok(Run {
        traj: Trajectory::with_default_names(ya.len(), rows),
        span,
        what: format!("sim CSV {} (column {})", path.display(), ya.join(",")),
        ran: Vec::new(),
    })
}

/// One `/joint_state` message.
#[derive(serde::Deserialize)]
struct StateMsg {
    seq: u64,
    sim_time: f64,
    mode: String,
    q: Vec<f64>,
}

/// One `/motion_reference` message (the fields used).
#[derive(serde::Deserialize)]
struct RefMsg {
    state_seq: u64,
    primitive: u32,
    status: String,
}

fn read_mcap(path: &Path, from: Option<f64>, to: Option<f64>) -> Result<Run, Bad> {
    use mcap::read::{ChunkFlattener, Options};
    use mcap::records::Record;
    let bytes = std::fs::read(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
    let partial = path.to_string_lossy().ends_with(".part");
    let reader = ChunkFlattener::new_with_options(&bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| bad(path, format!("not a readable MCAP file: {e}")))?;
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let mut meta: BTreeMap<String, String> = BTreeMap::new();
    let mut states: Vec<StateMsg> = Vec::new();
    let mut prims: BTreeMap<u64, u32> = BTreeMap::new();
    let mut count = 0usize;
    for r in reader {
        let r = match r {
            Ok(r) => r,
            // A killed logger's part ends mid-record: keep what came before.
            Err(_) if partial => break,
            Err(e) => {
                return Err(bad(
                    path,
                    format!(
                        "damaged after {count} messages: {e} (a .mcap.part is read up to its end)"
                    ),
                ));
            }
        };
        match r {
            Record::Channel(c) => {
                topics.insert(c.id, c.topic);
            }
            Record::Metadata(m) if m.name == "snapcell" => meta = m.metadata,
            Record::Message { header, data } => {
                count += 1;
                let topic = topics.get(&header.channel_id).map(String::as_str);
                match topic {
                    Some("/joint_state") => {
                        let s: StateMsg = serde_json::from_slice(&data).map_err(|e| {
                            bad(
                                path,
                                format!("/joint_state message {}: {e}", header.sequence),
                            )
                        })?;
                        states.push(s);
                    }
                    Some("/motion_reference") => {
                        if let Ok(m) = serde_json::from_slice::<RefMsg>(&data)
                            && m.status == "executing"
                        {
                            prims.insert(m.state_seq, m.primitive);
                        }
                    }
                    _ => {}
                }
            }
            _ => {}
        }
    }
    if let Some(rate) = meta.get("rate_hz")
        && rate != "250"
    {
        return Err(bad(
            path,
            format!(
                "a recording of a {rate} Hz cell; a trajectory has one sample per 4 ms (250 Hz)"
            ),
        ));
    }
    states.sort_by_key(|s| s.seq);
    states.dedup_by_key(|s| s.seq);
    let total = states.len();
    let kept: Vec<&StateMsg> = states
        .iter()
        .filter(|s| s.mode == "running" && in_window(s.sim_time, from, to))
        .collect();
    if kept.is_empty() {
        return Err(bad(
            path,
            format!(
                "no /joint_state with the arm running{} ({total} states in the recording)",
                match (from, to) {
                    (None, None) => String::new(),
                    _ => format!(" between --from {from:?} and --to {to:?} s"),
                }
            ),
        ));
    }
    let dims = kept[0].q.len();
    if !(1..=csv::MAX_COLUMNS).contains(&dims) {
        return Err(bad(
            path,
            format!(
                "/joint_state seq {}: {dims} joints, 1..=7 supported",
                kept[0].seq
            ),
        ));
    }
    let mut rows = Vec::with_capacity(kept.len() * dims);
    let mut filled = 0usize;
    for (i, s) in kept.iter().enumerate() {
        if s.q.len() != dims {
            return Err(bad(
                path,
                format!(
                    "/joint_state seq {}: {} joints, the first state has {dims}",
                    s.seq,
                    s.q.len()
                ),
            ));
        }
        if let Some(j) = s.q.iter().position(|v| !v.is_finite()) {
            return Err(bad(
                path,
                format!("/joint_state seq {}: q[{j}] is not finite", s.seq),
            ));
        }
        if i > 0 && s.seq != kept[i - 1].seq + 1 {
            let prev = kept[i - 1];
            let missing = s.seq - prev.seq - 1;
            if missing > MAX_FILLED as u64 {
                return Err(bad(
                    path,
                    format!(
                        "/joint_state seq {} follows seq {} (at sim_time {:.3} s): {missing} states missing in the part taken, more than the {MAX_FILLED} filled in (the recording lost them, or the arm stopped running); choose --from/--to around it",
                        s.seq, prev.seq, prev.sim_time
                    ),
                ));
            }
            // A few states the logger could not keep: filled in on the
            // straight line between their neighbours (and said so).
            for m in 1..=missing {
                let w = m as f64 / (missing + 1) as f64;
                rows.extend(prev.q.iter().zip(&s.q).map(|(a, b)| a + w * (b - a)));
            }
            filled += missing as usize;
        }
        rows.extend_from_slice(&s.q);
    }
    // The config tasks that ran in the part taken.
    let mut ran = Vec::new();
    if let Some(text) = meta.get("config_toml")
        && let Ok(cfg) = runtime::config::CellConfig::parse(text, "the recording's config")
    {
        let mut seen: Vec<u32> = kept
            .iter()
            .filter_map(|s| prims.get(&s.seq).copied())
            .collect();
        seen.sort_unstable();
        seen.dedup();
        for p in seen {
            if let Some(f) = cfg.dmp.tasks.get(p as usize).and_then(|t| t.file.clone()) {
                ran.push(f);
            }
        }
    }
    let instance = meta.get("instance").cloned().unwrap_or_default();
    let started = meta.get("started_utc").cloned().unwrap_or_default();
    Ok(Run {
        traj: Trajectory::with_default_names(dims, rows),
        span: (kept[0].sim_time, kept[kept.len() - 1].sim_time),
        what: format!(
            "MCAP recording {} (instance '{instance}', started {started}), measured q of /joint_state{}",
            path.display(),
            if filled > 0 {
                format!(", {filled} states the recording lost filled in linearly")
            } else {
                String::new()
            }
        ),
        ran,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use logger::mcap_log::McapLog;
    use shared_types::{JointState, MotionReference, RobotMode};

    fn state(seq: u64, mode: RobotMode) -> JointState {
        let mut s = JointState::zeroed(2);
        s.seq = seq;
        s.sim_time = (seq - 1) as f64 * 0.004;
        s.stamp_ns = 1_000_000 * seq;
        s.q[0] = 0.01 * seq as f64;
        s.q[1] = -0.5;
        s.mode = mode.code();
        s
    }

    fn record(dir: &Path, seqs: impl Iterator<Item = u64>, config: Option<&str>) -> PathBuf {
        let mut meta = BTreeMap::from([
            ("instance".to_string(), "x".to_string()),
            ("rate_hz".to_string(), "250".to_string()),
        ]);
        if let Some(c) = config {
            meta.insert("config_toml".into(), c.into());
        }
        let mut log = McapLog::create(dir, "run", meta, 0).unwrap();
        log.joint_state(&state(1, RobotMode::Idle)).unwrap();
        for seq in seqs {
            log.joint_state(&state(seq, RobotMode::Running)).unwrap();
            let mut r = MotionReference::new(seq, 2);
            r.status = shared_types::MotionStatus::Executing.code();
            log.motion_reference(&r).unwrap();
        }
        log.finish().unwrap()
    }

    #[test]
    fn an_mcap_recording_gives_the_measured_positions_while_running() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = include_str!("../../config/cell.toml").replace(
            "mode = \"hold\" ",
            "mode = \"tasks\"\ntasks = [{ name = \"r\", file = \"/lib/reach/dmp.json\" }] ",
        );
        let p = record(dir.path(), 2..=101, Some(&cfg));
        let run = read(&p, None, None).unwrap();
        assert_eq!(run.traj.dims(), 2);
        assert_eq!(run.traj.n_rows(), 100, "the idle state is left out");
        assert_eq!(run.traj.row(0), [0.02, -0.5]);
        assert_eq!(run.traj.row(99), [1.01, -0.5]);
        assert!(run.what.contains("instance 'x'"), "{}", run.what);
        let part = read(&p, Some(0.1), Some(0.2)).unwrap();
        assert_eq!(part.traj.n_rows(), 26);
        assert!((part.span.0 - 0.1).abs() < 1e-9 && (part.span.1 - 0.2).abs() < 1e-9);
        assert!(cfg.contains("tasks = ["));
        assert_eq!(run.ran, [PathBuf::from("/lib/reach/dmp.json")]);
    }

    #[test]
    fn a_gap_or_nothing_running_is_refused_naming_where() {
        let dir = tempfile::tempdir().unwrap();
        // Two states lost: filled in on the line between their neighbours.
        let p = record(dir.path(), (2..=50).chain(53..=60), None);
        let run = read(&p, None, None).unwrap();
        assert_eq!(run.traj.n_rows(), 59);
        assert!(
            (run.traj.row(49)[0] - 0.51).abs() < 1e-12,
            "{:?}",
            run.traj.row(49)
        );
        assert!((run.traj.row(50)[0] - 0.52).abs() < 1e-12);
        assert!(
            run.what.contains("2 states the recording lost filled in"),
            "{}",
            run.what
        );
        // More than MAX_FILLED in a row: refused, naming where.
        let dir = tempfile::tempdir().unwrap();
        let p = record(dir.path(), (2..=50).chain(77..=90), None);
        let e = read(&p, None, None).unwrap_err().0;
        assert!(
            e.contains("/joint_state seq 77 follows seq 50") && e.contains("26 states missing"),
            "{e}"
        );
        // The part before the gap is fine.
        assert_eq!(read(&p, None, Some(0.1)).unwrap().traj.n_rows(), 25);
        let e = read(&p, Some(5.0), None).unwrap_err().0;
        assert!(
            e.contains("no /joint_state with the arm running between"),
            "{e}"
        );
        let e = read(&p, Some(2.0), Some(1.0)).unwrap_err().0;
        assert!(e.contains("is not before"), "{e}");
    }

    #[test]
    fn a_sim_csv_gives_y_a() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("run.csv");
        let mut text = String::from("t,y_a,y_c,y_u,ydd_r,ydd_c,ydd_u,e,tau_a,y_m\n");
        for k in 1..=50 {
            text.push_str(&format!(
                "{},{},0,0,0,0,0,0,1,0\n",
                k as f64 * 0.004,
                k as f64 * 0.1
            ));
        }
        std::fs::write(&p, &text).unwrap();
        let run = read(&p, None, None).unwrap();
        assert_eq!((run.traj.dims(), run.traj.n_rows()), (1, 50));
        assert_eq!(run.traj.rows[49], 5.0);
        assert_eq!(read(&p, Some(0.1), None).unwrap().traj.n_rows(), 26);
        std::fs::write(
            &p,
            text.replace("\n0.012,0.30000000000000004,", "\n0.012,nan,"),
        )
        .unwrap();
        let e = read(&p, None, None).unwrap_err().0;
        assert!(
            e.contains("row 2 (line 4), column 1 ('y_a'): not finite"),
            "{e}"
        );
        std::fs::write(&p, "a,b\n1,2\n").unwrap();
        let e = read(&p, None, None).unwrap_err().0;
        assert!(e.contains("no column 'y_a'"), "{e}");
    }
}
