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
        "dmp run FILE: queue the primitive of a DMP file after the current one",
    ),
    (
        "swap",
        "swap classifier MODEL: start a classifier on MODEL; it takes over when ready",
    ),
    (
        "restart",
        "restart NAME: start a process that is down (refused its input, or failed) again",
    ),
];

fn number(word: &str, what: &str) -> Result<f64, String> {
    match word.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(format!("{what} '{word}' is not a finite number")),
    }
}

fn joints(words: &[&str]) -> Result<Vec<u32>, String> {
    words
        .iter()
        .map(|w| {
            w.parse::<u32>()
                .map_err(|_| format!("joint '{w}' is not a joint number"))
        })
        .collect()
}

fn seconds(word: &str) -> Result<f64, String> {
    let s = number(word, "duration")?;
    if s > 0.0 && s <= 600.0 {
        Ok(s)
    } else {
        Err(format!("duration {s} s is out of range (0, 600]"))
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
            file: (*file).to_string(),
        }),
        ["dmp", ..] => Err("usage: dmp run FILE".into()),
        ["swap", process, file] => Ok(CellCommand::Swap {
            process: (*process).to_string(),
            file: (*file).to_string(),
        }),
        ["swap", ..] => Err("usage: swap classifier MODEL".into()),
        ["restart", process] => Ok(CellCommand::Restart {
            process: (*process).to_string(),
        }),
        ["restart", ..] => Err("usage: restart NAME".into()),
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
