//! `[processes.NAME]`: what each supervised process is to the cell, how the
//! launcher starts, restarts and hot-swaps it.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{Invalid, bad};
use crate::{CellConfig, MAX_PROCESSES};

/// When the launcher restarts a process that exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never restart.
    Never,
    /// Restart after an exit that was not a clean exit 0.
    OnFailure,
    /// Restart after any exit.
    Always,
}

/// What a process is to the cell. The launcher finds processes by role,
/// never by their name in the config: `[processes.my-detector]` with
/// `role = "classifier"` is the cell's classifier.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize, Default,
)]
#[serde(rename_all = "kebab-case")]
pub enum Role {
    /// The clock and the owner of the arm; the shutdown waits for its arm to rest.
    RobotIo,
    /// The motion generator; takes the running primitive and the queued DMP files on a restart.
    Dmp,
    /// The feedback controller.
    Controller,
    /// The snap-fit classifier; the target of `swap classifier MODEL`.
    Classifier,
    /// The recorder.
    Logger,
    /// The Foxglove live bridge (`[foxglove]`): a viewer's WebSocket
    /// server, best effort.
    Foxglove,
    /// Any other supervised process (a user's own, built with the SDK).
    #[default]
    Custom,
}

impl Role {
    /// The roles whose program is built into `snapcell` (every role but
    /// `custom`).
    pub const BUILT_IN: [Role; 6] = [
        Role::RobotIo,
        Role::Dmp,
        Role::Controller,
        Role::Classifier,
        Role::Logger,
        Role::Foxglove,
    ];

    /// The built-in role named `name` (its name in the config).
    pub fn built_in(name: &str) -> Option<Role> {
        Self::BUILT_IN.into_iter().find(|r| r.as_str() == name)
    }

    /// The role's name in the config.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::RobotIo => "robot-io",
            Role::Dmp => "dmp",
            Role::Controller => "controller",
            Role::Classifier => "classifier",
            Role::Logger => "logger",
            Role::Foxglove => "foxglove",
            Role::Custom => "custom",
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Data the launcher hands to a new instance of a process (a restart or a
/// swap's successor), through the SDK's hand-over (`ProcessContext::handover`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HandoverKind {
    /// The primitive of the task sequence that was running and the DMP
    /// files queued by `ctl dmp run`: a restarted generator carries on.
    Motion,
    /// The model file swapped in by `ctl swap` and its generation: a
    /// restart after a swap runs the swapped-in model.
    Model,
}

/// How a process is hot-swapped (make before break).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SwapConfig {
    /// The successor takes over once it reports ready and has processed at
    /// least this many inputs (a classifier: its longest window), so the
    /// old instance decides until the new one can. At least 1.
    #[serde(default)]
    pub ready_after_processed: u64,
}

/// How the launcher runs and supervises one process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    /// What the process is to the cell.
    #[serde(default)]
    pub role: Role,
    /// Executable name (looked up beside `snapcell`) or path; absent: the
    /// program built into `snapcell` for the role (a `custom` process must
    /// name one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub binary: Option<String>,
    /// Present when the process can be hot-swapped.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub swap: Option<SwapConfig>,
    /// What a new instance of it is handed.
    #[serde(default)]
    pub handover: Vec<HandoverKind>,
    /// Extra arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// Whether the launcher starts it.
    #[serde(default = "default_true")]
    pub enabled: bool,
    /// Processes that must be ready before this one starts.
    #[serde(default)]
    pub depends_on: Vec<String>,
    /// Whether its failure puts the arm into safe stop before the restart.
    #[serde(default)]
    pub critical: bool,
    /// Restart policy.
    #[serde(default = "default_restart")]
    pub restart: RestartPolicy,
    /// Restarts allowed within `restart_window_s` before giving up.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// Window for `max_restarts` (s).
    #[serde(default = "default_window")]
    pub restart_window_s: u32,
    /// Delay before the first restart (ms); doubles on each further restart
    /// within the window, up to `backoff_max_ms`.
    #[serde(default = "default_backoff")]
    pub backoff_ms: u32,
    /// Upper bound of the back-off (ms).
    #[serde(default = "default_backoff_max")]
    pub backoff_max_ms: u32,
    /// Real-time options.
    #[serde(default)]
    pub realtime: RealtimeConfig,
}

/// Real-time options of one process. Where the OS refuses one, the process
/// says so once and carries on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    /// `mlockall` current and future pages.
    #[serde(default)]
    pub lock_memory: bool,
    /// SCHED_FIFO priority (1..=99); none: normal scheduling.
    #[serde(default)]
    pub fifo_priority: Option<u32>,
    /// CPUs to pin to; empty: no pinning.
    #[serde(default)]
    pub cpu_affinity: Vec<usize>,
    /// Nice value (-20..=19) the process starts with: best-effort processes
    /// (classifier, logger) run above 0 so that even their start-up after a
    /// restart cannot delay the 250 Hz path; below 0 needs privileges.
    #[serde(default)]
    pub nice: Option<i32>,
}

fn default_true() -> bool {
    true
}
fn default_restart() -> RestartPolicy {
    RestartPolicy::OnFailure
}
fn default_max_restarts() -> u32 {
    5
}
fn default_window() -> u32 {
    60
}
fn default_backoff() -> u32 {
    100
}
fn default_backoff_max() -> u32 {
    5000
}

/// The rules of `[processes]` but the dependency cycle.
pub(crate) fn validate(cfg: &CellConfig) -> Result<(), Invalid> {
    let procs = &cfg.processes;
    if procs.len() > MAX_PROCESSES {
        return bad(
            "processes",
            format!(
                "{} processes; at most {MAX_PROCESSES} are supported",
                procs.len()
            ),
        );
    }
    let mut roles: BTreeMap<Role, &str> = BTreeMap::new();
    for (name, p) in procs {
        let key = |k: &str| format!("processes.{name}.{k}");
        if name.is_empty() || name.len() > 31 || name.contains(|c: char| c.is_whitespace()) {
            return bad(
                format!("processes.{name}"),
                "a process name has 1 to 31 characters and no spaces",
            );
        }
        match &p.binary {
            Some(b) if b.trim().is_empty() => return bad(key("binary"), "must not be empty"),
            None if p.role == Role::Custom => {
                return bad(
                    key("binary"),
                    "a process of role 'custom' (the default) needs a binary; or set its role",
                );
            }
            _ => {}
        }
        if p.role != Role::Custom
            && let Some(other) = roles.insert(p.role, name)
        {
            return bad(
                key("role"),
                format!(
                    "processes.{other} has role '{}' already; a cell has one process per role (but 'custom')",
                    p.role
                ),
            );
        }
        for h in &p.handover {
            match h {
                HandoverKind::Motion if p.role != Role::Dmp => {
                    return bad(
                        key("handover"),
                        format!(
                            "\"motion\" is handed to the motion generator only (role 'dmp'), not to role '{}'",
                            p.role
                        ),
                    );
                }
                HandoverKind::Model if p.swap.is_none() => {
                    return bad(
                        key("handover"),
                        "\"model\" is what a swap hands on: the process needs a `swap` section",
                    );
                }
                _ => {}
            }
        }
        if let Some(s) = &p.swap
            && s.ready_after_processed < 1
        {
            return bad(
                key("swap.ready_after_processed"),
                "must be at least 1: the successor takes over only after it has processed inputs",
            );
        }
        for d in &p.depends_on {
            if !procs.contains_key(d) {
                return bad(key("depends_on"), format!("unknown process '{d}'"));
            }
            if d == name {
                return bad(key("depends_on"), "a process cannot depend on itself");
            }
        }
        if p.backoff_ms < 10 {
            return bad(
                key("backoff_ms"),
                format!("{} ms is below the supervisor's 10 ms tick", p.backoff_ms),
            );
        }
        if p.restart_window_s == 0 {
            return bad(key("restart_window_s"), "must be above 0");
        }
        if p.backoff_max_ms < p.backoff_ms {
            return bad(
                key("backoff_max_ms"),
                format!(
                    "{} is below backoff_ms ({})",
                    p.backoff_max_ms, p.backoff_ms
                ),
            );
        }
        validate_realtime(&p.realtime, &key)?;
    }
    Ok(())
}

fn validate_realtime(rt: &RealtimeConfig, key: &dyn Fn(&str) -> String) -> Result<(), Invalid> {
    if let Some(prio) = rt.fifo_priority
        && !(1..=99).contains(&prio)
    {
        return bad(
            key("realtime.fifo_priority"),
            format!("{prio} is out of range 1..=99"),
        );
    }
    if let Some(nice) = rt.nice
        && !(-20..=19).contains(&nice)
    {
        return bad(
            key("realtime.nice"),
            format!("{nice} is out of range -20..=19"),
        );
    }
    if let Some(cpu) = rt.cpu_affinity.iter().find(|&&c| c >= 1024) {
        return bad(
            key("realtime.cpu_affinity"),
            format!("CPU {cpu} is out of range 0..1024"),
        );
    }
    Ok(())
}

/// No dependency cycle (checked last, as it always was).
pub(crate) fn validate_cycles(cfg: &CellConfig) -> Result<(), Invalid> {
    match find_cycle(&cfg.processes) {
        Some(cycle) => bad(
            format!("processes.{}.depends_on", cycle[0]),
            format!("dependency cycle: {}", cycle.join(" -> ")),
        ),
        None => Ok(()),
    }
}

fn find_cycle(procs: &BTreeMap<String, ProcessConfig>) -> Option<Vec<String>> {
    fn visit(
        procs: &BTreeMap<String, ProcessConfig>,
        name: &str,
        stack: &mut Vec<String>,
        done: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        if let Some(pos) = stack.iter().position(|s| s == name) {
            let mut cycle = stack[pos..].to_vec();
            cycle.push(name.to_string());
            return Some(cycle);
        }
        if done.iter().any(|d| d == name) {
            return None;
        }
        stack.push(name.to_string());
        for d in &procs[name].depends_on {
            if let Some(c) = visit(procs, d, stack, done) {
                return Some(c);
            }
        }
        stack.pop();
        done.push(name.to_string());
        None
    }
    let mut done = Vec::new();
    for name in procs.keys() {
        if let Some(c) = visit(procs, name, &mut Vec::new(), &mut done) {
            return Some(c);
        }
    }
    None
}

/// The enabled processes in start order: every process after the
/// processes it depends on, ties by name.
pub(crate) fn start_order(procs: &BTreeMap<String, ProcessConfig>) -> Vec<String> {
    let mut order: Vec<String> = Vec::new();
    let enabled: Vec<&String> = procs
        .iter()
        .filter(|(_, p)| p.enabled)
        .map(|(n, _)| n)
        .collect();
    while order.len() < enabled.len() {
        let before = order.len();
        for name in &enabled {
            if order.contains(name) {
                continue;
            }
            if procs[*name]
                .depends_on
                .iter()
                .all(|d| order.contains(d) || !procs[d].enabled)
            {
                order.push((*name).clone());
            }
        }
        assert!(order.len() > before, "validate() rejects dependency cycles");
    }
    order
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{BASE, accepted, assert_rules, with};

    #[test]
    fn every_rule_names_its_key() {
        let many: String = (0..=MAX_PROCESSES)
            .map(|i| format!("[processes.p{i}]\nbinary = \"x\"\n"))
            .collect();
        let long = "n".repeat(32);
        assert_rules(&[
            (with(&many), "processes", "at most 16"),
            (
                with(&format!("[processes.{long}]\nbinary = \"x\"")),
                &format!("processes.{long}"),
                "1 to 31 characters",
            ),
            (
                with("[processes.\"a b\"]\nbinary = \"x\""),
                "processes.a b",
                "no spaces",
            ),
            (
                with("[processes.a]\nbinary = \" \""),
                "processes.a.binary",
                "must not be empty",
            ),
            (
                with("[processes.b]\nrole = \"custom\""),
                "processes.b.binary",
                "role 'custom' (the default) needs a binary",
            ),
            (
                with("[processes.x]\nrole = \"classifier\"\n[processes.y]\nrole = \"classifier\""),
                "processes.y.role",
                "processes.x has role 'classifier' already",
            ),
            (
                with("[processes.x]\nrole = \"controller\"\nhandover = [\"motion\"]"),
                "processes.x.handover",
                "role 'dmp'",
            ),
            (
                with("[processes.x]\nrole = \"classifier\"\nhandover = [\"model\"]"),
                "processes.x.handover",
                "needs a `swap` section",
            ),
            (
                with("[processes.x]\nrole = \"classifier\"\nswap = {}"),
                "processes.x.swap.ready_after_processed",
                "at least 1",
            ),
            (
                with("[processes.a]\nhandover = [\"state\"]"),
                "processes.a.handover[0]",
                "unknown variant `state`",
            ),
            (
                with("[processes.a]\nrole = \"planner\""),
                "processes.a.role",
                "unknown variant `planner`",
            ),
            (
                with("[processes.a]\nrestart = \"sometimes\""),
                "processes.a.restart",
                "unknown variant",
            ),
            (
                with("[processes.a]\ndepends_on = [\"z\"]"),
                "processes.a.depends_on",
                "unknown process 'z'",
            ),
            (
                with("[processes.a]\ndepends_on = [\"a\"]"),
                "processes.a.depends_on",
                "itself",
            ),
            (
                with("[processes.a]\nbackoff_ms = 9"),
                "processes.a.backoff_ms",
                "10 ms tick",
            ),
            (
                with("[processes.a]\nrestart_window_s = 0"),
                "processes.a.restart_window_s",
                "above 0",
            ),
            (
                with("[processes.a]\nbackoff_ms = 200\nbackoff_max_ms = 100"),
                "processes.a.backoff_max_ms",
                "below backoff_ms (200)",
            ),
            (
                with("[processes.a.realtime]\nfifo_priority = 0"),
                "processes.a.realtime.fifo_priority",
                "1..=99",
            ),
            (
                with("[processes.a.realtime]\nnice = 20"),
                "processes.a.realtime.nice",
                "-20..=19",
            ),
            (
                with("[processes.a.realtime]\ncpu_affinity = [1024]"),
                "processes.a.realtime.cpu_affinity",
                "CPU 1024",
            ),
            (
                with(
                    "[processes.a]\ndepends_on = [\"b\"]\n[processes.b]\nbinary = \"b\"\ndepends_on = [\"a\"]",
                ),
                "processes.a.depends_on",
                "dependency cycle: a -> b -> a",
            ),
        ]);
    }

    #[test]
    fn roles_binaries_swap_and_handover() {
        let c = accepted(&with(
            "[processes.dmp]\nrole = \"dmp\"\nhandover = [\"motion\"]\n\
             [processes.det]\nrole = \"classifier\"\nbinary = \"my-det\"\nhandover = [\"model\"]\n\
             swap = { ready_after_processed = 61 }\n\
             [processes.b]\nbinary = \"b\"\n[processes.c]\nbinary = \"c\"",
        ));
        let dmp = &c.processes["dmp"];
        assert_eq!((dmp.role, dmp.binary.as_deref()), (Role::Dmp, None));
        assert_eq!(dmp.handover, [HandoverKind::Motion]);
        let (name, det) = c.process_with_role(Role::Classifier).unwrap();
        assert_eq!((name, det.binary.as_deref()), ("det", Some("my-det")));
        assert_eq!(det.swap.as_ref().unwrap().ready_after_processed, 61);
        assert_eq!(c.process_with_role(Role::Dmp).unwrap().0, "dmp");
        assert!(c.process_with_role(Role::Logger).is_none());
        // Several custom processes are fine; the first by name is returned.
        assert_eq!(c.process_with_role(Role::Custom).unwrap().0, "a");
        assert_eq!(accepted(BASE).processes["a"].role, Role::Custom);
        // The binary survives the round trip, absent stays absent.
        let again = accepted(&c.to_toml());
        assert_eq!(again, c);
    }

    #[test]
    fn start_order_puts_dependencies_first() {
        let c = accepted(&with(
            "[processes.a]\ndepends_on = [\"c\"]\n[processes.b]\nbinary = \"b\"\n\
             [processes.c]\nbinary = \"c\"\n[processes.d]\nbinary = \"d\"\nenabled = false",
        ));
        assert_eq!(c.start_order(), ["b", "c", "a"]);
    }
}
