//! `[cell]`: instance name, rates, budgets and the supervision timings.

use serde::{Deserialize, Serialize};

use crate::CellConfig;
use crate::error::{Invalid, bad};

/// Cell-wide settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CellSection {
    /// Instance name: separates the shared memory of cells on one machine.
    #[serde(default = "default_instance")]
    pub instance: String,
    /// Control rate of robot-io (Hz).
    #[serde(default = "default_rate")]
    pub rate_hz: u32,
    /// How long robot-io waits for the command answering a state (µs).
    #[serde(default = "default_budget")]
    pub command_budget_us: u32,
    /// A clock wake-up later than this is reported as an overrun (µs).
    #[serde(default = "default_overrun")]
    pub overrun_threshold_us: u32,
    /// Cycles the last command is held when commands are missing, before the
    /// safe stop begins.
    #[serde(default = "default_hold")]
    pub hold_cycles: u32,
    /// Heartbeat period of every process (ms).
    #[serde(default = "default_heartbeat")]
    pub heartbeat_ms: u32,
    /// A process with no heartbeat for this long is reported unresponsive (ms).
    #[serde(default = "default_stall")]
    pub stall_timeout_ms: u32,
    /// robot-io safe-stops the arm when the launcher's cell status has not
    /// come for this long (a stopped or hung launcher), and follows
    /// commands again once it comes back (ms).
    #[serde(default = "default_status_timeout")]
    pub status_timeout_ms: u32,
    /// How long a process may take to report readiness (ms); a start or
    /// restart that is not ready by then is killed.
    #[serde(default = "default_ready")]
    pub ready_timeout_ms: u32,
    /// A process with no heartbeat for this long is hung: killed (SIGKILL),
    /// and its restart policy applies, critical or not (ms; absent: twice
    /// `stall_timeout_ms`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hung_timeout_ms: Option<u32>,
    /// How long the ordered shutdown waits for a process before SIGKILL (ms).
    #[serde(default = "default_shutdown")]
    pub shutdown_timeout_ms: u32,
    /// Busy-poll instead of sleeping on events (costs a whole core per process).
    #[serde(default)]
    pub busy_poll: bool,
    /// Stamps inside robot-io's and dmp's cycles that cut the first hop
    /// into its segments (`CycleStats.hop_segments`, the report's
    /// `hop_segments_us`; `snapcell bench --hop-trace`). Off: no stamp is
    /// taken. On: a few clock reads per cycle, nothing else. Written out
    /// only when on, so a process built before the key reads the config
    /// the launcher hands it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub hop_trace: bool,
    /// Period of the launcher's canary (µs; 0 = no canary): a thread on each
    /// CPU of the 250 Hz path, at the path's priority, that records when
    /// the host did not let it run on time.
    #[serde(default = "default_canary_period")]
    pub canary_period_us: u32,
    /// A deadline miss is put down to the host when the canary saw a stall
    /// at least this long overlapping the miss's window (µs).
    #[serde(default = "default_canary_excuse")]
    pub canary_excuse_us: u32,
}

fn default_instance() -> String {
    "default".into()
}
fn default_rate() -> u32 {
    250
}
fn default_budget() -> u32 {
    2000
}
fn default_overrun() -> u32 {
    1000
}
fn default_hold() -> u32 {
    5
}
fn default_heartbeat() -> u32 {
    100
}
fn default_stall() -> u32 {
    1000
}
fn default_status_timeout() -> u32 {
    500
}
fn default_ready() -> u32 {
    5000
}
fn default_shutdown() -> u32 {
    3000
}
fn default_canary_period() -> u32 {
    1000
}
fn default_canary_excuse() -> u32 {
    500
}

impl CellSection {
    /// No heartbeat for this long: the process is killed (ms); twice the
    /// stall timeout unless `hung_timeout_ms` says otherwise.
    pub fn hung_timeout_ms(&self) -> u32 {
        self.hung_timeout_ms
            .unwrap_or_else(|| self.stall_timeout_ms.saturating_mul(2))
    }
}

/// Checks an instance name: 1 to 32 characters of `a-z`, `0-9`, `-` and
/// `_` (it becomes part of file names in `/dev/shm`).
pub fn validate_instance(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > 32 {
        return Err(format!(
            "instance name '{name}' must have 1 to 32 characters"
        ));
    }
    if let Some(c) = name
        .chars()
        .find(|c| !(c.is_ascii_lowercase() || c.is_ascii_digit() || *c == '-' || *c == '_'))
    {
        return Err(format!(
            "instance name '{name}' contains '{c}'; use a-z, 0-9, '-' and '_'"
        ));
    }
    Ok(())
}

/// The rules of `[cell]` (and `cell.busy_poll` against the processes'
/// FIFO priorities).
pub(crate) fn validate(cfg: &CellConfig) -> Result<(), Invalid> {
    let c = &cfg.cell;
    validate_instance(&c.instance).or_else(|m| bad("cell.instance", m))?;
    if !(1..=2000).contains(&c.rate_hz) {
        return bad(
            "cell.rate_hz",
            format!("{} is out of range 1..=2000", c.rate_hz),
        );
    }
    let period_us = 1_000_000 / c.rate_hz;
    if c.command_budget_us == 0 || c.command_budget_us >= period_us {
        return bad(
            "cell.command_budget_us",
            format!(
                "{} µs must be above 0 and below the period of {period_us} µs",
                c.command_budget_us
            ),
        );
    }
    if c.overrun_threshold_us == 0 {
        return bad("cell.overrun_threshold_us", "must be above 0");
    }
    if c.hold_cycles > 10 * c.rate_hz {
        return bad(
            "cell.hold_cycles",
            format!("{} is more than 10 s of cycles", c.hold_cycles),
        );
    }
    for (key, v, lo, hi) in [
        ("cell.heartbeat_ms", c.heartbeat_ms, 10, 10_000),
        ("cell.stall_timeout_ms", c.stall_timeout_ms, 50, 600_000),
        ("cell.status_timeout_ms", c.status_timeout_ms, 50, 60_000),
        ("cell.ready_timeout_ms", c.ready_timeout_ms, 100, 600_000),
        (
            "cell.shutdown_timeout_ms",
            c.shutdown_timeout_ms,
            100,
            600_000,
        ),
    ] {
        if !(lo..=hi).contains(&v) {
            return bad(key, format!("{v} is out of range {lo}..={hi}"));
        }
    }
    if c.canary_period_us != 0 && !(100..=100_000).contains(&c.canary_period_us) {
        return bad(
            "cell.canary_period_us",
            format!(
                "{} is out of range 100..=100000 (or 0: no canary)",
                c.canary_period_us
            ),
        );
    }
    if !(50..=c.command_budget_us.max(50)).contains(&c.canary_excuse_us) {
        return bad(
            "cell.canary_excuse_us",
            format!(
                "{} µs must be at least 50 and at most cell.command_budget_us ({} µs)",
                c.canary_excuse_us, c.command_budget_us
            ),
        );
    }
    if c.stall_timeout_ms < 2 * c.heartbeat_ms {
        return bad(
            "cell.stall_timeout_ms",
            format!(
                "{} ms must be at least twice cell.heartbeat_ms ({} ms)",
                c.stall_timeout_ms, c.heartbeat_ms
            ),
        );
    }
    if let Some(h) = c.hung_timeout_ms
        && (h <= c.stall_timeout_ms || h > 600_000)
    {
        return bad(
            "cell.hung_timeout_ms",
            format!(
                "{h} ms must be above cell.stall_timeout_ms ({} ms) and at most 600000",
                c.stall_timeout_ms
            ),
        );
    }
    Ok(())
}

/// `cell.busy_poll` with FIFO priorities: checked after the processes.
pub(crate) fn validate_busy_poll(cfg: &CellConfig) -> Result<(), Invalid> {
    if cfg.cell.busy_poll
        && let Some((name, _)) = cfg
            .processes
            .iter()
            .find(|(_, p)| p.realtime.fifo_priority.is_some())
    {
        return bad(
            "cell.busy_poll",
            format!(
                "busy-polling processes under SCHED_FIFO starve each other (processes.{name}.realtime.fifo_priority is set); remove the FIFO priorities to busy-poll"
            ),
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use crate::testing::{assert_rules, with};

    #[test]
    fn hop_trace_is_off_by_default_and_written_out_only_when_on() {
        let off = crate::CellConfig::parse(&with(""), "t.toml").unwrap();
        assert!(!off.cell.hop_trace);
        // A process built before the key still reads what the launcher hands it.
        assert!(!off.to_toml().contains("hop_trace"), "{}", off.to_toml());
        let on = crate::CellConfig::parse(&with("[cell]\nhop_trace = true"), "t.toml").unwrap();
        assert!(on.cell.hop_trace);
        let again = crate::CellConfig::parse(&on.to_toml(), "t.toml").unwrap();
        assert!(again.cell.hop_trace, "{}", on.to_toml());
    }

    #[test]
    fn every_rule_names_its_key() {
        assert_rules(&[
            (
                with("[cell]\ninstance = \"Cell\""),
                "cell.instance",
                "contains 'C'",
            ),
            (with("[cell]\ninstance = \"\""), "cell.instance", "1 to 32"),
            (
                with("[cell]\nrate_hz = 0"),
                "cell.rate_hz",
                "out of range 1..=2000",
            ),
            (
                with("[cell]\nrate_hz = 2001"),
                "cell.rate_hz",
                "out of range",
            ),
            (
                with("[cell]\ncommand_budget_us = 4000"),
                "cell.command_budget_us",
                "below the period of 4000",
            ),
            (
                with("[cell]\ncommand_budget_us = 0"),
                "cell.command_budget_us",
                "above 0",
            ),
            (
                with("[cell]\noverrun_threshold_us = 0"),
                "cell.overrun_threshold_us",
                "above 0",
            ),
            (
                with("[cell]\nhold_cycles = 2501"),
                "cell.hold_cycles",
                "10 s",
            ),
            (
                with("[cell]\nheartbeat_ms = 9"),
                "cell.heartbeat_ms",
                "10..=10000",
            ),
            (
                with("[cell]\nstall_timeout_ms = 49"),
                "cell.stall_timeout_ms",
                "50..=600000",
            ),
            (
                with("[cell]\nstatus_timeout_ms = 49"),
                "cell.status_timeout_ms",
                "50..=60000",
            ),
            (
                with("[cell]\nstatus_timeout_ms = 60001"),
                "cell.status_timeout_ms",
                "50..=60000",
            ),
            (
                with("[cell]\nready_timeout_ms = 99"),
                "cell.ready_timeout_ms",
                "100..=600000",
            ),
            (
                with("[cell]\nshutdown_timeout_ms = 600001"),
                "cell.shutdown_timeout_ms",
                "100..=600000",
            ),
            (
                with("[cell]\nheartbeat_ms = 100\nstall_timeout_ms = 150"),
                "cell.stall_timeout_ms",
                "twice cell.heartbeat_ms",
            ),
            (
                with("[cell]\ncanary_period_us = 99"),
                "cell.canary_period_us",
                "100..=100000 (or 0",
            ),
            (
                with("[cell]\ncanary_excuse_us = 2001"),
                "cell.canary_excuse_us",
                "at most cell.command_budget_us (2000",
            ),
            (
                with("[cell]\ncanary_excuse_us = 49"),
                "cell.canary_excuse_us",
                "at least 50",
            ),
            (
                with("[cell]\nhung_timeout_ms = 1000"),
                "cell.hung_timeout_ms",
                "above cell.stall_timeout_ms (1000 ms)",
            ),
            (
                with("[cell]\nhung_timeout_ms = 600001"),
                "cell.hung_timeout_ms",
                "at most 600000",
            ),
            (
                with("[cell]\nbusy_poll = true\n[processes.a.realtime]\nfifo_priority = 80"),
                "cell.busy_poll",
                "processes.a.realtime.fifo_priority",
            ),
        ]);
    }

    #[test]
    fn instance_names() {
        use super::validate_instance;
        assert!(validate_instance("cell-1_a").is_ok());
        assert!(validate_instance(&"a".repeat(33)).is_err());
    }
}
