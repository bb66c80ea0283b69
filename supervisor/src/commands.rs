//! The text commands a running cell understands (`snapcell ctl ...`).

/// A parsed command.
#[derive(Debug, Clone, PartialEq)]
pub enum CellCommand {
    /// Report the processes.
    Status,
    /// Safe stop, then ordered shutdown of the cell.
    Stop,
    /// Hold the simulated arm for `seconds` (joints: empty = all).
    PerturbStop {
        /// Duration (s).
        seconds: f64,
        /// Joints.
        joints: Vec<u32>,
    },
    /// Push the simulated arm at `velocity` for `seconds`.
    PerturbMove {
        /// Imposed velocity (m/s or rad/s).
        velocity: f64,
        /// Duration (s).
        seconds: f64,
        /// Joints.
        joints: Vec<u32>,
    },
    /// Queue the primitive of a DMP file.
    DmpRun {
        /// The file.
        file: String,
    },
    /// Start a process that is down (refused its input, or failed) again.
    Restart {
        /// The process (or role).
        process: String,
    },
    /// Hot-swap a process onto a new model file (the classifier).
    Swap {
        /// The process.
        process: String,
        /// The model file.
        file: String,
    },
    /// Release the arm to the operator and record a demonstration.
    DemoStart {
        /// What it asks for.
        spec: Box<robot_io::lead::DemoSpec>,
        /// Its arguments as robot-io gets them (the words after `demo start`).
        text: String,
    },
    /// The separation mark of the running demonstration.
    DemoMark,
    /// End the running demonstration and store it.
    DemoStop,
    /// Start a recording of every topic (the logger's), named `name` or
    /// for the instance and the time.
    RecordStart {
        /// Its name (the file is `logger.directory/NAME.mcap`).
        name: Option<String>,
    },
    /// Finish the running recording.
    RecordStop,
}

/// The commands and their one-line help.
pub const HELP: &[(&str, &str)] = &[
    (
        "status",
        "report every process (pid, state, restarts, last exit)",
    ),
    (
        "stop",
        "bring the arm to rest, then shut the cell down in order",
    ),
    (
        "perturb",
        "perturb stop SECONDS [JOINT..] | perturb move VELOCITY SECONDS [JOINT..]",
    ),
    (
        "dmp",
        "dmp run FILE|NAME: queue the primitive of a DMP file or library entry after the current one",
    ),
    (
        "swap",
        "swap classifier MODEL: start a classifier on MODEL; it takes over when ready",
    ),
    (
        "restart",
        "restart NAME: start a process that is down (refused its input, or failed) again",
    ),
    (
        "demo",
        "demo start NAME (--hand FILE.csv | --operator --target Q0,..) [--mark-at ROW] | demo mark | demo stop: lead-through",
    ),
    (
        "record",
        "record start [NAME] | record stop: record every topic to logger.directory/NAME.mcap",
    ),
];

/// How `record` is used.
pub const RECORD_USAGE: &str = "usage: record start [NAME] | record stop (NAME: a file name of A-Z a-z 0-9 . _ -, without .mcap; default INSTANCE-TIME)";

/// The longest perturbation `ctl perturb` asks for (s).
pub const MAX_PERTURB_SECONDS: f64 = 600.0;
/// The longest file path or process name a command takes (bytes).
pub const MAX_ARGUMENT_BYTES: usize = 256;
/// Joints a command can name (the most an arm has).
const MAX_JOINTS: u32 = shared_types::MAX_JOINTS as u32;

/// A number for messages: plain when short, in exponent form when huge or tiny.
pub fn show(v: f64) -> String {
    let a = v.abs();
    if a != 0.0 && !(1e-4..1e6).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

fn number(word: &str, what: &str) -> Result<f64, String> {
    match word.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{what} '{word}' is not a finite number")),
    }
}

fn joints(words: &[&str]) -> Result<Vec<u32>, String> {
    let mut out: Vec<u32> = Vec::with_capacity(words.len());
    for w in words {
        let j = w
            .parse::<u32>()
            .map_err(|_| format!("joint '{w}' is not a joint number"))?;
        if j >= MAX_JOINTS {
            return Err(format!(
                "joint {j} is out of range 0..={} (an arm has at most {MAX_JOINTS} joints)",
                MAX_JOINTS - 1
            ));
        }
        if out.contains(&j) {
            return Err(format!("joint {j} is named twice"));
        }
        out.push(j);
    }
    Ok(out)
}

fn seconds(word: &str) -> Result<f64, String> {
    let s = number(word, "duration")?;
    if s > 0.0 && s <= MAX_PERTURB_SECONDS {
        Ok(s)
    } else {
        Err(format!(
            "duration {} s is out of range (0, {MAX_PERTURB_SECONDS}] s",
            show(s)
        ))
    }
}

/// A file path or process name, at most [`MAX_ARGUMENT_BYTES`] long.
fn argument(word: &str, what: &str) -> Result<String, String> {
    if word.len() > MAX_ARGUMENT_BYTES {
        Err(format!(
            "{what} is {} bytes long, out of range 1..={MAX_ARGUMENT_BYTES} bytes",
            word.len()
        ))
    } else {
        Ok(word.to_string())
    }
}

/// Parses one command line.
pub fn parse(line: &str) -> Result<CellCommand, String> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let known = HELP.iter().map(|(c, _)| *c).collect::<Vec<_>>().join(", ");
    match words.as_slice() {
        [] => Err(format!("empty command; known: {known}")),
        ["status"] => Ok(CellCommand::Status),
        ["stop"] => Ok(CellCommand::Stop),
        ["perturb", "stop", d, js @ ..] => Ok(CellCommand::PerturbStop {
            seconds: seconds(d)?,
            joints: joints(js)?,
        }),
        ["perturb", "move", v, d, js @ ..] => Ok(CellCommand::PerturbMove {
            velocity: number(v, "velocity")?,
            seconds: seconds(d)?,
            joints: joints(js)?,
        }),
        ["perturb", ..] => Err(
            "usage: perturb stop SECONDS [JOINT..] | perturb move VELOCITY SECONDS [JOINT..]"
                .into(),
        ),
        ["dmp", "run", file] => Ok(CellCommand::DmpRun {
            file: argument(file, "FILE|NAME")?,
        }),
        ["dmp", ..] => {
            Err("usage: dmp run FILE|NAME (a DMP file, or a library entry's name)".into())
        }
        ["swap", process, file] => Ok(CellCommand::Swap {
            process: argument(process, "the process")?,
            file: argument(file, "MODEL")?,
        }),
        ["swap", ..] => Err("usage: swap classifier MODEL".into()),
        ["restart", process] => Ok(CellCommand::Restart {
            process: argument(process, "NAME")?,
        }),
        ["restart", ..] => Err("usage: restart NAME".into()),
        ["demo", "start", rest @ ..] => {
            let spec = Box::new(robot_io::lead::DemoSpec::parse(rest)?);
            let text = rest.join(" ");
            if text.len() > 255 {
                return Err(format!(
                    "the arguments of demo start are {} bytes long, out of range 1..=255 bytes",
                    text.len()
                ));
            }
            Ok(CellCommand::DemoStart { spec, text })
        }
        ["demo", "mark"] => Ok(CellCommand::DemoMark),
        ["demo", "stop"] => Ok(CellCommand::DemoStop),
        ["demo", ..] => Err(robot_io::lead::USAGE.into()),
        ["record", "start"] => Ok(CellCommand::RecordStart { name: None }),
        ["record", "start", name] => {
            shared_types::Recording::check_name(name)?;
            Ok(CellCommand::RecordStart {
                name: Some(name.to_string()),
            })
        }
        ["record", "stop"] => Ok(CellCommand::RecordStop),
        ["record", ..] => Err(RECORD_USAGE.into()),
        [c @ ("status" | "stop"), extra @ ..] => Err(format!(
            "command '{c}' takes no arguments (got '{}')",
            extra.join(" ")
        )),
        [c, ..] => Err(format!("unknown command '{c}'; known: {known}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_names_what_is_wrong() {
        assert_eq!(parse(" status "), Ok(CellCommand::Status));
        assert_eq!(parse("stop"), Ok(CellCommand::Stop));
        assert!(parse("fly").unwrap_err().contains("unknown command 'fly'"));
        assert!(
            parse("stop now")
                .unwrap_err()
                .contains("takes no arguments")
        );
        assert!(parse("").unwrap_err().contains("empty command"));
        assert_eq!(
            parse("perturb move 0.15 1 0 2"),
            Ok(CellCommand::PerturbMove {
                velocity: 0.15,
                seconds: 1.0,
                joints: vec![0, 2]
            })
        );
        assert!(
            parse("perturb stop -1")
                .unwrap_err()
                .contains("out of range")
        );
        assert!(
            parse("perturb stop x")
                .unwrap_err()
                .contains("'x' is not a finite number")
        );
        assert!(parse("perturb stop 1 q").unwrap_err().contains("joint 'q'"));
    }

    #[test]
    fn record_commands_parse_and_the_name_is_a_plain_file_name() {
        assert_eq!(
            parse("record start"),
            Ok(CellCommand::RecordStart { name: None })
        );
        assert_eq!(
            parse("record start press-1"),
            Ok(CellCommand::RecordStart {
                name: Some("press-1".into())
            })
        );
        assert_eq!(parse("record stop"), Ok(CellCommand::RecordStop));
        for (line, why) in [
            ("record", "usage: record start [NAME] | record stop"),
            ("record stop now", "usage: record start"),
            ("record start a b", "usage: record start"),
            ("record start ../x", "has '/'"),
            ("record start x.mcap", "without it"),
            ("record start .x", "must begin with a letter or digit"),
        ] {
            let e = parse(line).unwrap_err();
            assert!(e.contains(why), "{line}: {e}");
        }
    }

    #[test]
    fn demo_commands_parse_and_their_arguments_are_checked() {
        let c = parse("demo start d1 --hand /tmp/h.csv --mark-at 3").unwrap();
        let CellCommand::DemoStart { spec, text } = c else {
            panic!("{c:?}")
        };
        assert_eq!(spec.name, "d1");
        assert_eq!(text, "d1 --hand /tmp/h.csv --mark-at 3");
        assert_eq!(parse("demo mark"), Ok(CellCommand::DemoMark));
        assert_eq!(parse("demo stop"), Ok(CellCommand::DemoStop));
        assert!(
            parse("demo")
                .unwrap_err()
                .starts_with("usage: demo start NAME")
        );
        assert!(
            parse("demo mark 3")
                .unwrap_err()
                .starts_with("usage: demo start")
        );
        assert!(
            parse("demo start d1")
                .unwrap_err()
                .contains("the demonstration needs a hand")
        );
    }

    #[test]
    fn every_argument_is_bounded_and_a_refusal_names_it_its_value_and_the_range() {
        let refused = |line: &str, why: &str| {
            let e = parse(line).unwrap_err();
            assert_eq!(e, why, "{line}");
        };
        refused("perturb stop 0", "duration 0 s is out of range (0, 600] s");
        refused(
            "perturb move 0.1 601 0",
            "duration 601 s is out of range (0, 600] s",
        );
        refused(
            "perturb move 0.1 1e30",
            "duration 1e30 s is out of range (0, 600] s",
        );
        refused(
            "perturb move 1e999 1",
            "velocity '1e999' is not a finite number",
        );
        refused(
            "perturb move nan 1",
            "velocity 'nan' is not a finite number",
        );
        refused(
            "perturb stop 1 7",
            "joint 7 is out of range 0..=6 (an arm has at most 7 joints)",
        );
        refused(
            "perturb stop 1 4294967296",
            "joint '4294967296' is not a joint number",
        );
        refused("perturb stop 1 2 2", "joint 2 is named twice");
        let long = "f".repeat(257);
        refused(
            &format!("dmp run {long}"),
            "FILE|NAME is 257 bytes long, out of range 1..=256 bytes",
        );
        refused(
            &format!("swap classifier {long}"),
            "MODEL is 257 bytes long, out of range 1..=256 bytes",
        );
        refused(
            &format!("restart {long}"),
            "NAME is 257 bytes long, out of range 1..=256 bytes",
        );
        // At the bounds: accepted.
        assert!(parse("perturb stop 600 0 1 2 3 4 5 6").is_ok());
        assert!(parse(&format!("dmp run {}", "f".repeat(256))).is_ok());
        // The velocity is bounded by the arm's limits (the core's check).
        assert!(parse("perturb move 1e30 1").is_ok());
        assert_eq!(show(1e30), "1e30");
        assert_eq!(show(-2.5), "-2.5");
        assert_eq!(show(0.0), "0");
        assert!(parse("perturb hop").unwrap_err().contains("usage: perturb"));
        assert_eq!(
            parse("swap classifier m.toml"),
            Ok(CellCommand::Swap {
                process: "classifier".into(),
                file: "m.toml".into()
            })
        );
        assert!(parse("swap m.toml").unwrap_err().contains("usage: swap"));
        assert_eq!(
            parse("dmp run a.json"),
            Ok(CellCommand::DmpRun {
                file: "a.json".into()
            })
        );
        assert!(
            parse("dmp run")
                .unwrap_err()
                .contains("usage: dmp run FILE")
        );
        assert_eq!(
            parse("restart dmp"),
            Ok(CellCommand::Restart {
                process: "dmp".into()
            })
        );
        assert!(
            parse("restart")
                .unwrap_err()
                .contains("usage: restart NAME")
        );
    }
}
