//! Restart decisions: policy, budget within a window, exponential back-off,
//! and no blind restart of a process that refused its input.

use std::collections::VecDeque;

use runtime::config::{ProcessConfig, RestartPolicy};

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExitKind {
    /// Exited with status 0.
    Clean,
    /// Exited with a non-zero status.
    Status(i32),
    /// Killed by a signal.
    Signal(i32),
}

/// The exit status of a process that refuses its input (usage, config, a
/// DMP or model file): the SDK's `EXIT_USAGE`.
pub const EXIT_REFUSED: i32 = runtime::process::EXIT_USAGE as i32;

impl ExitKind {
    /// Whether the process refused its input (exit status 2): the same
    /// input would be refused again, so a restart cannot help.
    pub fn refused_input(&self) -> bool {
        *self == ExitKind::Status(EXIT_REFUSED)
    }

    /// Decodes a `wait` status.
    pub fn from_wait_status(status: i32) -> Self {
        if libc::WIFSIGNALED(status) {
            ExitKind::Signal(libc::WTERMSIG(status))
        } else {
            match libc::WEXITSTATUS(status) {
                0 => ExitKind::Clean,
                s => ExitKind::Status(s),
            }
        }
    }

    /// A human-readable reason ("exit status 1", "killed by signal 9 (SIGKILL)").
    pub fn describe(&self) -> String {
        match self {
            ExitKind::Clean => "exit status 0".into(),
            ExitKind::Status(EXIT_REFUSED) => {
                format!("exit status {EXIT_REFUSED} (refused its input)")
            }
            ExitKind::Status(s) => format!("exit status {s}"),
            ExitKind::Signal(s) => format!("killed by signal {s} ({})", signal_name(*s)),
        }
    }
}

/// The conventional name of a signal.
pub fn signal_name(sig: i32) -> &'static str {
    match sig {
        libc::SIGHUP => "SIGHUP",
        libc::SIGINT => "SIGINT",
        libc::SIGQUIT => "SIGQUIT",
        libc::SIGILL => "SIGILL",
        libc::SIGABRT => "SIGABRT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGPIPE => "SIGPIPE",
        libc::SIGTERM => "SIGTERM",
        _ => "signal",
    }
}

/// What to do after an exit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Restart after this many milliseconds.
    RestartAfter(u64),
    /// Do not restart: the policy says so.
    NoRestart,
    /// Do not restart: too many restarts within the window.
    BudgetExhausted,
    /// Do not restart until an operator asks: it refused its input (exit
    /// status 2), which a restart would hand it again.
    Refused,
}

/// The restart bookkeeping of one process.
#[derive(Debug, Clone)]
pub struct RestartTracker {
    policy: RestartPolicy,
    max_restarts: u32,
    window_ms: u64,
    backoff_ms: u64,
    backoff_max_ms: u64,
    recent: VecDeque<u64>,
}

impl RestartTracker {
    /// Bookkeeping for a process configured as `cfg`.
    pub fn new(cfg: &ProcessConfig) -> Self {
        Self {
            policy: cfg.restart,
            max_restarts: cfg.max_restarts,
            window_ms: u64::from(cfg.restart_window_s) * 1000,
            backoff_ms: u64::from(cfg.backoff_ms),
            backoff_max_ms: u64::from(cfg.backoff_max_ms),
            recent: VecDeque::new(),
        }
    }

    /// Decides after an exit of kind `exit` at `now_ms`; a restart is
    /// recorded against the budget. A refused input (exit status 2) is not
    /// restarted and costs no budget (with `restart = "never"` it is just
    /// not restarted).
    pub fn on_exit(&mut self, exit: ExitKind, now_ms: u64) -> Decision {
        let wanted = match self.policy {
            RestartPolicy::Never => false,
            RestartPolicy::OnFailure => exit != ExitKind::Clean,
            RestartPolicy::Always => true,
        };
        if !wanted {
            return Decision::NoRestart;
        }
        if exit.refused_input() {
            return Decision::Refused;
        }
        while let Some(&t) = self.recent.front() {
            if now_ms.saturating_sub(t) >= self.window_ms {
                self.recent.pop_front();
            } else {
                break;
            }
        }
        if self.recent.len() as u32 >= self.max_restarts {
            return Decision::BudgetExhausted;
        }
        let shift = self.recent.len().min(20) as u32;
        let delay = self
            .backoff_ms
            .saturating_mul(1u64 << shift)
            .min(self.backoff_max_ms);
        self.recent.push_back(now_ms);
        Decision::RestartAfter(delay)
    }

    /// Forgets the restarts so far: an operator's restart starts a fresh
    /// budget (and back-off).
    pub fn reset(&mut self) {
        self.recent.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(policy: RestartPolicy) -> ProcessConfig {
        ProcessConfig {
            role: Default::default(),
            binary: Some("x".into()),
            swap: None,
            handover: vec![],
            args: vec![],
            enabled: true,
            depends_on: vec![],
            critical: false,
            restart: policy,
            max_restarts: 3,
            restart_window_s: 10,
            backoff_ms: 100,
            backoff_max_ms: 250,
            realtime: Default::default(),
        }
    }

    #[test]
    fn policies() {
        let mut never = RestartTracker::new(&cfg(RestartPolicy::Never));
        assert_eq!(never.on_exit(ExitKind::Signal(9), 0), Decision::NoRestart);
        let mut on_failure = RestartTracker::new(&cfg(RestartPolicy::OnFailure));
        assert_eq!(on_failure.on_exit(ExitKind::Clean, 0), Decision::NoRestart);
        assert_eq!(
            on_failure.on_exit(ExitKind::Status(1), 0),
            Decision::RestartAfter(100)
        );
        let mut always = RestartTracker::new(&cfg(RestartPolicy::Always));
        assert_eq!(
            always.on_exit(ExitKind::Clean, 0),
            Decision::RestartAfter(100)
        );
    }

    #[test]
    fn backoff_doubles_up_to_the_cap_and_the_budget_refills_after_the_window() {
        let mut t = RestartTracker::new(&cfg(RestartPolicy::Always));
        assert_eq!(
            t.on_exit(ExitKind::Signal(9), 0),
            Decision::RestartAfter(100)
        );
        assert_eq!(
            t.on_exit(ExitKind::Signal(9), 1000),
            Decision::RestartAfter(200)
        );
        assert_eq!(
            t.on_exit(ExitKind::Signal(9), 2000),
            Decision::RestartAfter(250)
        );
        assert_eq!(
            t.on_exit(ExitKind::Signal(9), 3000),
            Decision::BudgetExhausted
        );
        // 10 s after the first restart, one slot is free again
        assert_eq!(
            t.on_exit(ExitKind::Signal(9), 10_000),
            Decision::RestartAfter(250)
        );
    }

    #[test]
    fn a_refused_input_is_not_restarted_and_costs_no_budget() {
        let mut t = RestartTracker::new(&cfg(RestartPolicy::Always));
        for _ in 0..5 {
            assert_eq!(t.on_exit(ExitKind::Status(2), 0), Decision::Refused);
        }
        assert_eq!(
            t.on_exit(ExitKind::Status(1), 0),
            Decision::RestartAfter(100),
            "the budget is whole, the back-off at its start"
        );
        let mut never = RestartTracker::new(&cfg(RestartPolicy::Never));
        assert_eq!(never.on_exit(ExitKind::Status(2), 0), Decision::NoRestart);
        // An operator's restart starts a fresh budget.
        for k in 0..3 {
            t.on_exit(ExitKind::Signal(9), k);
        }
        assert_eq!(t.on_exit(ExitKind::Signal(9), 5), Decision::BudgetExhausted);
        t.reset();
        assert_eq!(
            t.on_exit(ExitKind::Signal(9), 6),
            Decision::RestartAfter(100)
        );
    }

    #[test]
    fn exit_reasons() {
        assert_eq!(
            ExitKind::Signal(9).describe(),
            "killed by signal 9 (SIGKILL)"
        );
        assert_eq!(
            ExitKind::Status(2).describe(),
            "exit status 2 (refused its input)"
        );
        assert_eq!(ExitKind::Status(3).describe(), "exit status 3");
    }
}
