//! Press labels: which sample of each recorded press is the snap's peak
//! (or that it did not snap), as a person labelled them.
//!
//! `snapcell dataset from-mcap --labels FILE` reads them to cut training
//! presses from a recording that has no simulator ground truth (a real
//! arm's), and a labelling tool writes them. The format, one row per press:
//!
//! ```text
//! # snapcell labels v1
//! press,start_seq,end_seq,snap_seq
//! 0,1100,1290,1234
//! 1,1400,1590,
//! ```
//!
//! - `press`: the press's index as dmp counted it (`PressResult.index` on
//!   `/press_result` in the recording); rows in increasing press order,
//!   each press at most once.
//! - `start_seq`, `end_seq`: the first and last joint state (`seq` on
//!   `/joint_state`) of the press's episode, inclusive; `start_seq <=
//!   end_seq`.
//! - `snap_seq`: the joint state at the snap transient's peak, within
//!   `start_seq..=end_seq`; empty when the press did not snap.
//!
//! Blank lines are skipped; a line beginning with `#` after the first is a
//! comment. Every error names the line (and the column).

/// First line of a labels file.
pub const LABELS_MAGIC: &str = "# snapcell labels v1";

/// Its header line.
pub const LABELS_HEADER: &str = "press,start_seq,end_seq,snap_seq";

/// The label of one press.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Label {
    /// The press's index (`PressResult.index`).
    pub press: u32,
    /// Its first joint state's `seq`.
    pub start_seq: u64,
    /// Its last joint state's `seq` (inclusive).
    pub end_seq: u64,
    /// The joint state at the snap's peak; `None`: it did not snap.
    pub snap_seq: Option<u64>,
}

/// A labels file that cannot be read: where, and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("line {line}: {message}")]
pub struct LabelsError {
    /// The line (from 1).
    pub line: usize,
    /// What is wrong there.
    pub message: String,
}

fn err(line: usize, message: impl Into<String>) -> LabelsError {
    LabelsError {
        line,
        message: message.into(),
    }
}

/// Writes labels in the format [`from_csv`] reads (rows in the order
/// given: give them in increasing press order).
pub fn to_csv(labels: &[Label]) -> String {
    let mut s = format!("{LABELS_MAGIC}\n{LABELS_HEADER}\n");
    for l in labels {
        let snap = l.snap_seq.map_or_else(String::new, |x| x.to_string());
        s.push_str(&format!(
            "{},{},{},{snap}\n",
            l.press, l.start_seq, l.end_seq
        ));
    }
    s
}

/// Reads a labels file (see the module's documentation for the format and
/// its rules).
pub fn from_csv(text: &str) -> Result<Vec<Label>, LabelsError> {
    let mut lines = text.lines().enumerate().map(|(i, l)| (i + 1, l));
    match lines.next() {
        Some((_, l)) if l.trim() == LABELS_MAGIC => {}
        _ => return Err(err(1, format!("expected '{LABELS_MAGIC}'"))),
    }
    match lines.next() {
        Some((_, h)) if h.split(',').map(str::trim).eq(LABELS_HEADER.split(',')) => {}
        Some((_, h)) => {
            return Err(err(2, format!("header '{h}': expected '{LABELS_HEADER}'")));
        }
        None => return Err(err(2, format!("no header: expected '{LABELS_HEADER}'"))),
    }
    let mut out: Vec<Label> = Vec::new();
    for (line, l) in lines {
        let l = l.trim();
        if l.is_empty() || l.starts_with('#') {
            continue;
        }
        let f: Vec<&str> = l.split(',').map(str::trim).collect();
        if f.len() != 4 {
            return Err(err(
                line,
                format!("{} fields, expected 4 ({LABELS_HEADER})", f.len()),
            ));
        }
        let num = |i: usize, name: &str| -> Result<u64, LabelsError> {
            f[i].parse::<u64>().map_err(|_| {
                err(
                    line,
                    format!("column {name}: '{}' is not a whole number", f[i]),
                )
            })
        };
        let press = u32::try_from(num(0, "press")?)
            .map_err(|_| err(line, format!("column press: {} is too large", f[0])))?;
        let start_seq = num(1, "start_seq")?;
        let end_seq = num(2, "end_seq")?;
        let snap_seq = if f[3].is_empty() {
            None
        } else {
            Some(num(3, "snap_seq")?)
        };
        if start_seq > end_seq {
            return Err(err(
                line,
                format!("press {press}: start_seq {start_seq} is after end_seq {end_seq}"),
            ));
        }
        if let Some(s) = snap_seq
            && !(start_seq..=end_seq).contains(&s)
        {
            return Err(err(
                line,
                format!(
                    "press {press}: snap_seq {s} is outside its states {start_seq}..={end_seq}"
                ),
            ));
        }
        if let Some(prev) = out.last()
            && press <= prev.press
        {
            return Err(err(
                line,
                format!(
                    "press {press} after press {}: one row per press, in increasing press order",
                    prev.press
                ),
            ));
        }
        out.push(Label {
            press,
            start_seq,
            end_seq,
            snap_seq,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn two() -> Vec<Label> {
        vec![
            Label {
                press: 0,
                start_seq: 1100,
                end_seq: 1290,
                snap_seq: Some(1234),
            },
            Label {
                press: 2,
                start_seq: 1400,
                end_seq: 1590,
                snap_seq: None,
            },
        ]
    }

    #[test]
    fn labels_survive_their_file() {
        let text = to_csv(&two());
        assert_eq!(
            text,
            "# snapcell labels v1\npress,start_seq,end_seq,snap_seq\n0,1100,1290,1234\n2,1400,1590,\n"
        );
        assert_eq!(from_csv(&text).unwrap(), two());
        // Blank lines, comments and spaces around fields are fine.
        let loose = "# snapcell labels v1\n press , start_seq,end_seq ,snap_seq\n\n# checked\n 0, 1100 ,1290,1234\n2,1400,1590, \n";
        assert_eq!(from_csv(loose).unwrap(), two());
        assert_eq!(from_csv(&to_csv(&[])).unwrap(), []);
    }

    #[test]
    fn a_bad_row_is_named_by_line_and_column() {
        let good = to_csv(&two());
        let bad = |from: &str, to: &str| from_csv(&good.replacen(from, to, 1)).unwrap_err();
        assert_eq!(bad("# snapcell labels v1", "x").line, 1);
        let e = bad("snap_seq", "peak");
        assert_eq!(e.line, 2);
        assert!(
            e.message
                .starts_with("header 'press,start_seq,end_seq,peak'"),
            "{e}"
        );
        assert_eq!(
            bad("0,1100", "x,1100").to_string(),
            "line 3: column press: 'x' is not a whole number"
        );
        assert_eq!(
            bad(",1234", ",-5").to_string(),
            "line 3: column snap_seq: '-5' is not a whole number"
        );
        assert_eq!(
            bad("0,1100,1290,1234", "0,1100,1290").to_string(),
            "line 3: 3 fields, expected 4 (press,start_seq,end_seq,snap_seq)"
        );
        assert_eq!(
            bad("1100,1290", "1300,1290").to_string(),
            "line 3: press 0: start_seq 1300 is after end_seq 1290"
        );
        assert_eq!(
            bad(",1234", ",1291").to_string(),
            "line 3: press 0: snap_seq 1291 is outside its states 1100..=1290"
        );
        assert_eq!(
            bad("2,1400", "0,1400").to_string(),
            "line 4: press 0 after press 0: one row per press, in increasing press order"
        );
        assert_eq!(from_csv("").unwrap_err().line, 1);
        assert_eq!(from_csv(LABELS_MAGIC).unwrap_err().line, 2);
    }
}
