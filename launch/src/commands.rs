//! The text commands a running cell understands (`snapcell ctl ...`).

/// A parsed command.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CellCommand {
    /// Report the processes.
    Status,
    /// Safe stop, then ordered shutdown of the cell.
    Stop,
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
];

/// Parses one command line.
pub fn parse(line: &str) -> Result<CellCommand, String> {
    let words: Vec<&str> = line.split_whitespace().collect();
    let known = HELP.iter().map(|(c, _)| *c).collect::<Vec<_>>().join(", ");
    match words.as_slice() {
        [] => Err(format!("empty command; known: {known}")),
        ["status"] => Ok(CellCommand::Status),
        ["stop"] => Ok(CellCommand::Stop),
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
    }
}
