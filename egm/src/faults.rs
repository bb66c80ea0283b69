//! The simulated controller's fault-injection schedule and its text form.
//!
//! A schedule is a list of items separated by `,`, `;` or white space:
//!
//! ```text
//! ITEM   := KIND [ '=' VALUE ] [ '~' PROBABILITY ] '@' WINDOW
//! WINDOW := TIME | TIME '..' TIME | TIME '+' DURATION      (controller time since start)
//!         | '#' N | '#' N '..' ['#'] M | '#' N '+' COUNT     (EgmRobot message number, from 0)
//!         | 'motion+' TIME ['..' TIME | '+' DURATION]         (time since the motion started)
//! TIME, DURATION := a number with a unit: us, ms, s (none: s)
//! ```
//!
//! The motion starts with the first answer the controller uses that has a
//! non-zero speed reference (the cell's path commanding motion; robot-io's
//! holds send speed 0): `hold@motion+2s..3s` is the arm held from 2 s to
//! 3 s into the motion, whenever the cell started it. Before the motion
//! started, such a window contains nothing.
//!
//! Windows are half-open: `2s..3s` is 2 s ≤ t < 3 s, `#100..#110` the
//! messages 100 to 109; a single `TIME` or `#N` is one cycle (4 ms) or one
//! message. `~P` makes the fault hit each message of its window with
//! probability P (seeded, deterministic).
//!
//! | kind | value | what the controller does in the window |
//! |---|---|---|
//! | `drop` | | does not send its `EgmRobot` (the PC sees a seqno gap) |
//! | `delay` | a duration (> 0) | sends it that much later (longer than 4 ms: it arrives after newer ones) |
//! | `duplicate`, `dup` | copies, 1..=10 (default 1) | sends it and then the copies |
//! | `reorder` | | swaps pairs: holds a message and sends it right after the next one |
//! | `corrupt` | | damages it so that it cannot decode (first byte 0x0F: field 1 with the invalid wire type 7) |
//! | `foreign` | | also sends a copy from a second socket (another port: an unexpected sender) |
//! | `motors-off` | | motors off (EGM and RAPID stop; both run again when the motors come on) |
//! | `deaf` | | ignores the PC's answers (as if they were lost on the way: the EGM timeout follows) |
//! | `restart` | | at the window's start: restarts a stopped or failed EGM motion (the operator restarts the program) |
//! | `hold` | | the arm is held (a co-worker holds it, Paper II's "stop"): it does not move whatever the target, motors stay on, EGM runs, messages and answers go on as usual; after the window it follows the newest target again |
//!
//! Example: `drop@#500+3, dup@2s, reorder@#800..#804, corrupt@#900, delay=10ms@3s+20ms, motors-off@4s..5s, foreign@#1000, hold@motion+2s..3s`.

use serde::Deserialize;

use crate::CYCLE_NS;

/// What a fault does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultKind {
    /// The message is not sent.
    Drop,
    /// The message is sent this many ns later.
    Delay(u64),
    /// The message is sent, then this many copies.
    Duplicate(u32),
    /// Pairs are swapped.
    Reorder,
    /// The message is damaged so that it cannot decode.
    Corrupt,
    /// A copy also goes out from a second socket.
    Foreign,
    /// Motors off.
    MotorsOff,
    /// The PC's answers are ignored.
    Deaf,
    /// A stopped or failed EGM motion restarts at the window's start.
    Restart,
    /// The arm is held: the servo does not move it (motors on, EGM running).
    Hold,
}

impl FaultKind {
    /// The kind's name in the spec.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Drop => "drop",
            Self::Delay(_) => "delay",
            Self::Duplicate(_) => "duplicate",
            Self::Reorder => "reorder",
            Self::Corrupt => "corrupt",
            Self::Foreign => "foreign",
            Self::MotorsOff => "motors-off",
            Self::Deaf => "deaf",
            Self::Restart => "restart",
            Self::Hold => "hold",
        }
    }
}

/// When a fault acts (half-open).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Window {
    /// Controller time `from_ns` ≤ t < `until_ns`.
    Time {
        /// Start (ns since the controller started).
        from_ns: u64,
        /// End (ns).
        until_ns: u64,
    },
    /// Message number `from` ≤ k < `until` (the cycle's message, from 0).
    Count {
        /// First message.
        from: u64,
        /// One past the last.
        until: u64,
    },
    /// `from_ns` ≤ t − t_motion < `until_ns`, t_motion the controller time
    /// the motion started (see the module documentation).
    Motion {
        /// Start (ns after the motion started).
        from_ns: u64,
        /// End (ns).
        until_ns: u64,
    },
}

impl Window {
    /// Whether cycle `k` at time `t_ns` is inside, before any motion started.
    pub fn contains(&self, t_ns: u64, k: u64) -> bool {
        self.contains_after(t_ns, k, None)
    }

    /// Whether cycle `k` at time `t_ns` is inside, the motion having started
    /// at controller time `motion_ns` (None: not yet; a
    /// [`Window::Motion`] then contains nothing).
    pub fn contains_after(&self, t_ns: u64, k: u64, motion_ns: Option<u64>) -> bool {
        match *self {
            Self::Time { from_ns, until_ns } => (from_ns..until_ns).contains(&t_ns),
            Self::Count { from, until } => (from..until).contains(&k),
            Self::Motion { from_ns, until_ns } => motion_ns
                .and_then(|m| t_ns.checked_sub(m))
                .is_some_and(|dt| (from_ns..until_ns).contains(&dt)),
        }
    }
}

/// One scheduled fault.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fault {
    /// What.
    pub kind: FaultKind,
    /// When.
    pub window: Window,
    /// Probability per message inside the window (1: every message).
    pub probability: f64,
}

/// A bad fault spec: the item and why.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("fault '{item}': {reason}")]
pub struct FaultSpecError {
    /// The item as written.
    pub item: String,
    /// Why it is refused.
    pub reason: String,
}

/// The faults of a run.
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(try_from = "SpecToml")]
pub struct FaultSchedule {
    /// The faults, in the order written.
    pub faults: Vec<Fault>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum SpecToml {
    One(String),
    Many(Vec<String>),
}

impl TryFrom<SpecToml> for FaultSchedule {
    type Error = FaultSpecError;
    fn try_from(v: SpecToml) -> Result<Self, Self::Error> {
        match v {
            SpecToml::One(s) => Self::parse(&s),
            SpecToml::Many(items) => {
                let mut faults = Vec::new();
                for s in items {
                    faults.extend(Self::parse(&s)?.faults);
                }
                Ok(Self { faults })
            }
        }
    }
}

/// Parses a duration: a number and a unit (us, ms, s; none is s).
pub fn parse_duration_ns(s: &str) -> Result<u64, String> {
    let split = s
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(s.len());
    let (num, unit) = s.split_at(split);
    let v: f64 = num
        .parse()
        .map_err(|_| format!("'{s}' is not a time (e.g. 2s, 500ms, 250us)"))?;
    let scale = match unit {
        "us" => 1e3,
        "ms" => 1e6,
        "s" | "" => 1e9,
        _ => return Err(format!("'{s}': unknown unit '{unit}' (use us, ms or s)")),
    };
    let ns = v * scale;
    if !(ns.is_finite() && (0.0..=1e18).contains(&ns)) {
        return Err(format!("'{s}' is out of range"));
    }
    Ok(ns.round() as u64)
}

fn parse_count(s: &str) -> Result<u64, String> {
    s.strip_prefix('#')
        .unwrap_or(s)
        .parse()
        .map_err(|_| format!("'{s}' is not a message number"))
}

fn parse_window(s: &str) -> Result<Window, String> {
    if let Some(rest) = s.strip_prefix('#') {
        let (from, until) = if let Some((a, b)) = rest.split_once("..") {
            (parse_count(a)?, parse_count(b)?)
        } else if let Some((a, c)) = rest.split_once('+') {
            let from = parse_count(a)?;
            (from, from.saturating_add(parse_count(c)?))
        } else {
            let from = parse_count(rest)?;
            (from, from + 1)
        };
        if until <= from {
            return Err(format!("window '{s}' is empty"));
        }
        return Ok(Window::Count { from, until });
    }
    if let Some(rest) = s.strip_prefix("motion+") {
        return match parse_window(rest)? {
            Window::Time { from_ns, until_ns } => Ok(Window::Motion { from_ns, until_ns }),
            _ => Err(format!(
                "window '{s}': after 'motion+' comes a time (motion+2s..3s), not a message number"
            )),
        };
    }
    let (from_ns, until_ns) = if let Some((a, b)) = s.split_once("..") {
        (parse_duration_ns(a)?, parse_duration_ns(b)?)
    } else if let Some((a, d)) = s.split_once('+') {
        let from = parse_duration_ns(a)?;
        (from, from.saturating_add(parse_duration_ns(d)?))
    } else {
        let from = parse_duration_ns(s)?;
        (from, from + CYCLE_NS)
    };
    if until_ns <= from_ns {
        return Err(format!("window '{s}' is empty"));
    }
    Ok(Window::Time { from_ns, until_ns })
}

fn parse_item(item: &str) -> Result<Fault, String> {
    let (left, window) = item
        .split_once('@')
        .ok_or("no window: write KIND@WHEN, e.g. drop@2s or drop@#100")?;
    let window = parse_window(window)?;
    let (kind_value, probability) = match left.split_once('~') {
        Some((kv, p)) => {
            let p: f64 = p
                .parse()
                .map_err(|_| format!("probability '{p}' is not a number"))?;
            if !(p > 0.0 && p <= 1.0) {
                return Err(format!("probability {p} is outside (0, 1]"));
            }
            (kv, p)
        }
        None => (left, 1.0),
    };
    let (kind, value) = match kind_value.split_once('=') {
        Some((k, v)) => (k, Some(v)),
        None => (kind_value, None),
    };
    let none = |k: FaultKind| match value {
        Some(v) => Err(format!("'{}' takes no value (got '{v}')", k.name())),
        None => Ok(k),
    };
    let kind = match kind {
        "drop" => none(FaultKind::Drop)?,
        "reorder" => none(FaultKind::Reorder)?,
        "corrupt" => none(FaultKind::Corrupt)?,
        "foreign" => none(FaultKind::Foreign)?,
        "motors-off" => none(FaultKind::MotorsOff)?,
        "deaf" => none(FaultKind::Deaf)?,
        "restart" => none(FaultKind::Restart)?,
        "hold" => none(FaultKind::Hold)?,
        "delay" => {
            let v = value.ok_or("'delay' needs a time: delay=10ms@...")?;
            let ns = parse_duration_ns(v)?;
            if ns == 0 {
                return Err("a delay must be longer than 0".into());
            }
            FaultKind::Delay(ns)
        }
        "duplicate" | "dup" => {
            let copies = match value {
                Some(v) => v
                    .parse::<u32>()
                    .ok()
                    .filter(|c| (1..=10).contains(c))
                    .ok_or(format!("copies '{v}' must be a whole number 1..=10"))?,
                None => 1,
            };
            FaultKind::Duplicate(copies)
        }
        other => {
            return Err(format!(
                "unknown kind '{other}' (drop, delay, duplicate, reorder, corrupt, foreign, motors-off, deaf, restart, hold)"
            ));
        }
    };
    Ok(Fault {
        kind,
        window,
        probability,
    })
}

impl FaultSchedule {
    /// Parses the text form (see the module documentation); an empty text
    /// is an empty schedule.
    pub fn parse(spec: &str) -> Result<Self, FaultSpecError> {
        let mut faults = Vec::new();
        for item in spec
            .split(|c: char| c == ',' || c == ';' || c.is_whitespace())
            .filter(|s| !s.is_empty())
        {
            faults.push(parse_item(item).map_err(|reason| FaultSpecError {
                item: item.to_string(),
                reason,
            })?);
        }
        Ok(Self { faults })
    }

    /// Reads a TOML document's `faults` key: a spec string or an array of
    /// them (`faults = ["drop@#100", "motors-off@2s..3s"]`).
    pub fn from_toml(text: &str) -> Result<Self, String> {
        #[derive(Deserialize)]
        struct Doc {
            #[serde(default)]
            faults: FaultSchedule,
        }
        toml::from_str::<Doc>(text)
            .map(|d| d.faults)
            .map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn every_kind_and_window_form_parses() {
        let s = FaultSchedule::parse(
            "drop@#500+3, dup@2s; reorder@#800..#804 corrupt@#900,delay=10ms@3s+20ms, \
             motors-off@4s..5s, foreign@#1000, deaf@1.5s..1750ms, restart@6s, dup=3~0.5@#10..20, drop@250us",
        )
        .unwrap();
        let f = &s.faults;
        assert_eq!(f.len(), 11);
        assert_eq!(f[0].kind, FaultKind::Drop);
        assert_eq!(
            f[0].window,
            Window::Count {
                from: 500,
                until: 503
            }
        );
        assert_eq!(f[1].kind, FaultKind::Duplicate(1));
        assert_eq!(
            f[1].window,
            Window::Time {
                from_ns: 2000 * MS,
                until_ns: 2004 * MS
            }
        );
        assert_eq!(
            f[2].window,
            Window::Count {
                from: 800,
                until: 804
            }
        );
        assert_eq!(f[3].kind, FaultKind::Corrupt);
        assert_eq!(f[4].kind, FaultKind::Delay(10 * MS));
        assert_eq!(
            f[4].window,
            Window::Time {
                from_ns: 3000 * MS,
                until_ns: 3020 * MS
            }
        );
        assert_eq!(f[5].kind, FaultKind::MotorsOff);
        assert_eq!(f[6].kind, FaultKind::Foreign);
        assert_eq!(
            f[7].window,
            Window::Time {
                from_ns: 1500 * MS,
                until_ns: 1750 * MS
            }
        );
        assert_eq!(f[8].kind, FaultKind::Restart);
        assert_eq!(f[9].kind, FaultKind::Duplicate(3));
        assert_eq!(f[9].probability, 0.5);
        assert_eq!(
            f[9].window,
            Window::Count {
                from: 10,
                until: 20
            }
        );
        assert_eq!(
            f[10].window,
            Window::Time {
                from_ns: 250_000,
                until_ns: 250_000 + CYCLE_NS
            }
        );
        assert!(f[2].window.contains(0, 803) && !f[2].window.contains(0, 804));
        assert!(FaultSchedule::parse("  ").unwrap().faults.is_empty());
    }

    #[test]
    fn hold_and_motion_windows_parse_and_count_from_the_motion_start() {
        let s = FaultSchedule::parse("hold@motion+2s..3s, hold@motion+500ms, hold@motion+1s+250ms")
            .unwrap();
        let f = &s.faults;
        assert_eq!(f[0].kind, FaultKind::Hold);
        assert_eq!(
            f[0].window,
            Window::Motion {
                from_ns: 2000 * MS,
                until_ns: 3000 * MS
            }
        );
        assert_eq!(
            f[1].window,
            Window::Motion {
                from_ns: 500 * MS,
                until_ns: 504 * MS
            }
        );
        assert_eq!(
            f[2].window,
            Window::Motion {
                from_ns: 1000 * MS,
                until_ns: 1250 * MS
            }
        );
        let w = f[0].window;
        // before the motion started, and from 2 s to 3 s after it (at 5 s)
        assert!(!w.contains(8000 * MS, 0));
        assert!(!w.contains_after(8000 * MS, 0, None));
        assert!(!w.contains_after(6996 * MS, 0, Some(5000 * MS)));
        assert!(w.contains_after(7000 * MS, 0, Some(5000 * MS)));
        assert!(w.contains_after(7996 * MS, 0, Some(5000 * MS)));
        assert!(!w.contains_after(8000 * MS, 0, Some(5000 * MS)));
        assert!(
            !w.contains_after(1000 * MS, 0, Some(5000 * MS)),
            "before the start"
        );
        // the other windows do not care about the motion
        let t = Window::Time {
            from_ns: 0,
            until_ns: 4 * MS,
        };
        assert!(t.contains_after(0, 0, Some(9 * MS)));
    }

    #[test]
    fn bad_items_are_refused_naming_the_item_and_why() {
        let cases = [
            ("drop", "no window"),
            ("explode@1s", "unknown kind 'explode'"),
            ("delay@1s", "needs a time"),
            ("delay=0s@1s", "longer than 0"),
            ("drop=3@1s", "takes no value"),
            ("dup=11@1s", "1..=10"),
            ("drop~1.5@1s", "outside (0, 1]"),
            ("drop@3s..2s", "is empty"),
            ("drop@#5..#5", "is empty"),
            ("drop@2parsecs", "unknown unit"),
            ("drop@#x", "not a message number"),
            ("hold=1@2s", "takes no value"),
            ("hold@motion+#5", "not a message number"),
            ("hold@motion+3s..2s", "is empty"),
        ];
        for (spec, why) in cases {
            let e = FaultSchedule::parse(&format!("dup@1s, {spec}")).unwrap_err();
            assert_eq!(e.item, spec);
            assert!(e.to_string().contains(why), "{spec}: {e}");
            assert!(e.to_string().starts_with(&format!("fault '{spec}': ")));
        }
    }

    #[test]
    fn toml_takes_a_string_or_an_array() {
        let a = FaultSchedule::from_toml("faults = \"drop@#1, corrupt@#2\"").unwrap();
        let b = FaultSchedule::from_toml("faults = [\"drop@#1\", \"corrupt@#2\"]").unwrap();
        assert_eq!(a, b);
        assert_eq!(a.faults.len(), 2);
        assert!(FaultSchedule::from_toml("").unwrap().faults.is_empty());
        let e = FaultSchedule::from_toml("faults = [\"drop@nowhere\"]").unwrap_err();
        assert!(e.contains("fault 'drop@nowhere'"), "{e}");
    }
}
