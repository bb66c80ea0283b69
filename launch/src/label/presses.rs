//! The presses of a recording as the labelling screen shows them.

use std::path::Path;

use snapfit::labels::Label;
use snapfit::rnn::{MAX_CH, Vector};

use super::CONTEXT;
use super::view::Press;
use crate::recording::{Bad, Bounds, Recorded, bad};

/// The presses of `rec` as the view shows them: each press's episode (a
/// loaded label's states, else the default cut with `tail`) with context.
/// A press that cannot be cut (it began before the recording, stopped
/// after it, or lost states inside its episode) is left out and said why;
/// a loaded label that does not fit the recording is refused, naming the
/// labels file.
pub fn presses(
    rec: &Recorded,
    path: &Path,
    tail: u64,
    context_before: u64,
    loaded: &[Label],
    labels_file: &Path,
) -> Result<(Vec<Press>, Vec<String>), Bad> {
    let Some(&(first, ref tau0)) = rec.states.first() else {
        return Err(bad(path, "no /joint_state message"));
    };
    let (_, last) = rec.seq_range().unwrap_or((first, first));
    let n = tau0.len();
    if !(1..=MAX_CH).contains(&n) {
        return Err(bad(
            path,
            format!("/joint_state seq {first}: {n} torques, 1..={MAX_CH} supported"),
        ));
    }
    if rec.presses.is_empty() {
        return Err(bad(
            path,
            "no /press_result message: no press step ended while it recorded",
        ));
    }
    if let Some(l) = loaded
        .iter()
        .find(|l| !rec.presses.iter().any(|p| p.index == l.press))
    {
        let known: Vec<String> = rec.presses.iter().map(|p| p.index.to_string()).collect();
        return Err(bad(
            labels_file,
            format!(
                "the row of press {} (states {}..={}): the recording {} has no such press (its presses: {})",
                l.press,
                l.start_seq,
                l.end_seq,
                path.display(),
                known.join(", ")
            ),
        ));
    }
    let mut out = Vec::new();
    let mut left_out = Vec::new();
    for p in &rec.presses {
        let row = loaded.iter().find(|l| l.press == p.index);
        let (a, b) = match row {
            Some(l) if l.start_seq < first || l.end_seq > last => {
                return Err(bad(
                    labels_file,
                    format!(
                        "the row of press {}: its states {}..={} are not inside the recording's {first}..={last}",
                        l.press, l.start_seq, l.end_seq
                    ),
                ));
            }
            Some(l) => (l.start_seq, l.end_seq),
            None => match rec.bounds(p, tail) {
                Bounds::Inside { start, end, .. } => (start, end),
                Bounds::BeforeRecording => {
                    left_out.push(format!(
                        "press {} began at state {}, before the recording's first state {first}",
                        p.index, p.start_seq
                    ));
                    continue;
                }
                Bounds::PastEnd => {
                    left_out.push(format!(
                        "press {} stopped at state {}, after the recording's last state {last}",
                        p.index, p.stop_seq
                    ));
                    continue;
                }
            },
        };
        if let Err((from, to)) = rec.span(a, b) {
            let why = format!(
                "press {}: /joint_state seqs {from}..={to} are missing inside its episode {a}..={b} (a gap: the logger lost them)",
                p.index
            );
            if row.is_some() {
                return Err(bad(labels_file, why));
            }
            left_out.push(why);
            continue;
        }
        // The contiguous states around the episode, up to the context.
        let i = rec.states.partition_point(|s| s.0 < a);
        let j = rec.states.partition_point(|s| s.0 <= b);
        let mut lo = i;
        while lo > 0
            && rec.states[lo - 1].0 + 1 == rec.states[lo].0
            && (i - (lo - 1)) as u64 <= context_before
        {
            lo -= 1;
        }
        let mut hi = j; // exclusive
        while hi < rec.states.len()
            && rec.states[hi].0 == rec.states[hi - 1].0 + 1
            && (hi + 1 - j) as u64 <= CONTEXT
        {
            hi += 1;
        }
        let mut tau = Vec::with_capacity(hi - lo);
        for (seq, t) in &rec.states[lo..hi] {
            if t.len() != n {
                return Err(bad(
                    path,
                    format!(
                        "/joint_state seq {seq}: {} torques, the first state has {n}",
                        t.len()
                    ),
                ));
            }
            let mut v: Vector = [0.0; MAX_CH];
            v[..n].copy_from_slice(t);
            tau.push(v);
        }
        out.push(Press {
            index: p.index,
            outcome: p.outcome.clone(),
            start: a,
            end: b,
            stop: p.stop_seq.clamp(a, b),
            first: rec.states[lo].0,
            tau,
        });
    }
    if out.is_empty() {
        return Err(bad(
            path,
            format!("no press can be labelled: {}", left_out.join("; ")),
        ));
    }
    Ok((out, left_out))
}
