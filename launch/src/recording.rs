//! A recording as the commands that learn from it read it (`snapcell
//! dataset from-mcap`, `snapcell label`): its joint states' torques, its
//! presses (`/press_result`) and the simulator's ground truth
//! (`/snap_truth`), and where each press's episode lies in it.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

/// Input that cannot be used: the message names the file and where.
#[derive(Debug, PartialEq)]
pub struct Bad(pub String);

/// `path: msg`.
pub fn bad(path: &Path, msg: impl std::fmt::Display) -> Bad {
    Bad(format!("{}: {msg}", path.display()))
}

const MCAP_MAGIC: &[u8] = b"\x89MCAP0\r\n";

#[derive(Deserialize)]
struct StateMsg {
    seq: u64,
    tau: Vec<f64>,
}

/// A `/press_result` message (the fields used here).
#[derive(Debug, Clone, Deserialize)]
pub struct PressMsg {
    /// The press's index.
    pub index: u32,
    /// How it ended (`snap`, `timeout`, `guard`, `aborted`).
    pub outcome: String,
    /// The state it started at.
    pub start_seq: u64,
    /// The state whose reference first stopped it.
    pub stop_seq: u64,
}

#[derive(Deserialize)]
struct TruthMsg {
    event: String,
    state_seq: u64,
}

/// A joint state as recorded: its `seq` and torques.
pub type State = (u64, Vec<f64>);

/// What a recording holds for training.
#[derive(Debug, Default)]
pub struct Recorded {
    /// Joint states: `seq` and torques, in increasing `seq`.
    pub states: Vec<State>,
    /// The presses, in press order.
    pub presses: Vec<PressMsg>,
    /// Whether it has ground truth (any `/snap_truth` message).
    pub truth: bool,
    /// The `state_seq` of every SNAP event of the truth.
    pub snaps: Vec<u64>,
    /// Whether its end was torn (a killed logger's `.part`).
    pub torn: bool,
    /// The cell's rate (Hz), from the logger's `snapcell` metadata record
    /// (None: the record or its `rate_hz` is missing).
    pub rate_hz: Option<u32>,
}

/// Reads the recording at `path`: not an MCAP file, a damaged or truncated
/// one (a `.mcap.part` is read up to its tear), states out of order, or
/// messages that do not decode are refused.
pub fn read(path: &Path) -> Result<Recorded, Bad> {
    use mcap::read::{ChunkFlattener, Options};
    use mcap::records::Record;
    let bytes = std::fs::read(path).map_err(|e| bad(path, format!("cannot read: {e}")))?;
    if !bytes.starts_with(MCAP_MAGIC) {
        return Err(bad(
            path,
            "not an MCAP file (it does not begin with the MCAP magic)",
        ));
    }
    let partial = path.to_string_lossy().ends_with(".part");
    let reader = ChunkFlattener::new_with_options(&bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| bad(path, format!("not a readable MCAP file: {e}")))?;
    let mut topics: BTreeMap<u16, String> = BTreeMap::new();
    let mut rec = Recorded::default();
    let mut count = 0usize;
    let mut ended = false;
    for r in reader {
        let r = match r {
            Ok(r) => r,
            // A killed logger's part ends mid-record: keep what came before.
            Err(_) if partial => {
                rec.torn = true;
                break;
            }
            Err(e) => {
                return Err(bad(
                    path,
                    format!(
                        "damaged or truncated after {count} messages: {e} (a finished recording must be whole; a .mcap.part is read up to its end)"
                    ),
                ));
            }
        };
        match r {
            Record::Channel(c) => {
                topics.insert(c.id, c.topic);
            }
            Record::Footer(_) => ended = true,
            Record::Metadata(m) if m.name == "snapcell" => {
                rec.rate_hz = m.metadata.get("rate_hz").and_then(|r| r.parse().ok());
            }
            Record::Message { header, data } => {
                count += 1;
                let what = |topic: &str, e: serde_json::Error| {
                    bad(path, format!("{topic} message {}: {e}", header.sequence))
                };
                match topics.get(&header.channel_id).map(String::as_str) {
                    Some(t @ "/joint_state") => {
                        let s: StateMsg = serde_json::from_slice(&data).map_err(|e| what(t, e))?;
                        if let Some((prev, _)) = rec.states.last()
                            && s.seq <= *prev
                        {
                            return Err(bad(
                                path,
                                format!(
                                    "/joint_state seq {} after seq {prev}: the states are out of order",
                                    s.seq
                                ),
                            ));
                        }
                        rec.states.push((s.seq, s.tau));
                    }
                    Some(t @ "/press_result") => {
                        let p: PressMsg = serde_json::from_slice(&data).map_err(|e| what(t, e))?;
                        if p.start_seq > p.stop_seq {
                            return Err(bad(
                                path,
                                format!(
                                    "/press_result of press {}: start_seq {} is after stop_seq {}",
                                    p.index, p.start_seq, p.stop_seq
                                ),
                            ));
                        }
                        rec.presses.push(p);
                    }
                    Some(t @ "/snap_truth") => {
                        let m: TruthMsg = serde_json::from_slice(&data).map_err(|e| what(t, e))?;
                        rec.truth = true;
                        if m.event == "snap" {
                            rec.snaps.push(m.state_seq);
                        }
                    }
                    _ => {}
                }
            }
            _ => {}
        }
    }
    // A file cut at a record boundary reads without error but has no end.
    if !ended && !partial {
        return Err(bad(
            path,
            format!(
                "truncated after {count} messages: it has no MCAP footer (a finished recording must be whole; a .mcap.part is read up to its end)"
            ),
        ));
    }
    rec.presses.sort_by_key(|p| p.index);
    if let Some(w) = rec.presses.windows(2).find(|w| w[0].index == w[1].index) {
        return Err(bad(
            path,
            format!("/press_result: press {} is there twice", w[0].index),
        ));
    }
    Ok(rec)
}

/// Where a press's episode lies in a recording, by the default cut (its
/// `start_seq` to its `stop_seq` and `tail` states more).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Bounds {
    /// The states `start..=end`, all inside the recording (`tail_cut`: the
    /// tail was cut at the recording's last state).
    Inside {
        /// The first state.
        start: u64,
        /// The last state (inclusive).
        end: u64,
        /// Whether the tail was cut at the end of the recording.
        tail_cut: bool,
    },
    /// The press began before the recording's first state.
    BeforeRecording,
    /// The press stopped after the recording's last state.
    PastEnd,
}

impl Recorded {
    /// The first and last state's `seq` (None: no states).
    pub fn seq_range(&self) -> Option<(u64, u64)> {
        Some((self.states.first()?.0, self.states.last()?.0))
    }

    /// The default episode of press `p` with `tail` states after its stop.
    pub fn bounds(&self, p: &PressMsg, tail: u64) -> Bounds {
        let Some((first, last)) = self.seq_range() else {
            return Bounds::PastEnd;
        };
        if p.start_seq < first {
            return Bounds::BeforeRecording;
        }
        if p.stop_seq > last {
            return Bounds::PastEnd;
        }
        let end = p.stop_seq.saturating_add(tail);
        Bounds::Inside {
            start: p.start_seq,
            end: end.min(last),
            tail_cut: end > last,
        }
    }

    /// The states `a..=b`, every one of them; or the first missing run
    /// (`from..=to`, `to` at most `b`) when the logger lost some.
    pub fn span(&self, a: u64, b: u64) -> Result<&[State], (u64, u64)> {
        let i = self.states.partition_point(|s| s.0 < a);
        let want = (b - a + 1) as usize;
        let got = &self.states[i..(i + want).min(self.states.len())];
        match (0..want).find(|&k| got.get(k).is_none_or(|s| s.0 != a + k as u64)) {
            None => Ok(got),
            Some(k) => {
                let next = got.get(k).map_or(b + 1, |s| s.0);
                Err((a + k as u64, next.min(b + 1) - 1))
            }
        }
    }

    /// The ground truth's snaps inside `a..=b` (None: no ground truth).
    pub fn truth_in(&self, a: u64, b: u64) -> Option<Vec<u64>> {
        self.truth.then(|| {
            self.snaps
                .iter()
                .copied()
                .filter(|s| (a..=b).contains(s))
                .collect()
        })
    }
}
