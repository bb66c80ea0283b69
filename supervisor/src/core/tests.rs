//! The supervision rules, on the pure core with a fake clock.

use runtime::config::CellConfig;
use runtime::handover::Handover;
use shared_types::{
    CellMode, CellStatus, CommandKind, CommandResponse, FixedStr, MotionStatus, ProcessState,
    RobotMode, SupervisedState, SwapOutcome,
};

use super::{Action, Beat, Core, Event, Phase, Request, Slot, SwappedModel, Timing};
use crate::policy::ExitKind;

const DEFAULT: &str = include_str!("../../../config/cell.toml");
const TICK: u64 = 10;

/// The core driven as the shell drives it: spawns get pids, sends are
/// taken (or not), everything the core asked for is kept for the asserts.
struct Cell {
    core: Core,
    now: u64,
    next_pid: i32,
    /// Whether a command sent to the processes reaches a receiver.
    taken: bool,
    /// Spawns in order: the instance, its pid, what it was handed.
    spawns: Vec<(Slot, i32, Handover)>,
    /// Spawns that fail (by process index) with this error.
    fail_spawn: Option<(usize, String)>,
    signals: Vec<(i32, i32)>,
    statuses: Vec<CellStatus>,
    answers: Vec<CommandResponse>,
    logs: Vec<String>,
    sent: Vec<(CommandKind, u32, [f64; 4], String)>,
}

impl Cell {
    fn new() -> Self {
        Self::with(&[])
    }

    /// The default cell with each `(old, new)` replaced in its config.
    fn with(edits: &[(&str, &str)]) -> Self {
        Self::with_cfg(edits, |_| {})
    }

    /// As [`Cell::with`], then `change` applied to the parsed config.
    fn with_cfg(edits: &[(&str, &str)], change: impl FnOnce(&mut CellConfig)) -> Self {
        let mut text = DEFAULT.to_string();
        for (old, new) in edits {
            assert!(text.contains(old), "fragment '{old}' not in the config");
            text = text.replacen(old, new, 1);
        }
        let mut cfg = CellConfig::parse(&text, "cell.toml").expect("test config parses");
        change(&mut cfg);
        let mut core = Core::new(&cfg, 4242);
        core.set_timing(Timing {
            stall_ms: 1000,
            hung_ms: 2000,
            ready_ms: 5000,
            shutdown_ms: 3000,
            rest_ms: 2000,
            retire_ms: 3000,
            kill_wait_ms: 5000,
        });
        Self {
            core,
            now: 0,
            next_pid: 100,
            taken: true,
            spawns: Vec::new(),
            fail_spawn: None,
            signals: Vec::new(),
            statuses: Vec::new(),
            answers: Vec::new(),
            logs: Vec::new(),
            sent: Vec::new(),
        }
    }

    fn on(&mut self, event: Event<'_>) {
        let mut work: Vec<Action> = self.core.on(self.now, event);
        while !work.is_empty() {
            let action = work.remove(0);
            let follow = match action {
                Action::Spawn { slot, handover } => match &self.fail_spawn {
                    Some((i, e)) if *i == slot.index() => Some(Event::SpawnFailed {
                        slot,
                        error: e.clone(),
                    }),
                    _ => {
                        self.next_pid += 1;
                        self.spawns.push((slot, self.next_pid, handover));
                        Some(Event::Spawned {
                            slot,
                            pid: self.next_pid,
                        })
                    }
                },
                Action::Signal { pid, signal } => {
                    self.signals.push((pid, signal));
                    None
                }
                Action::PublishStatus(s) => {
                    self.statuses.push(*s);
                    None
                }
                Action::SendCommand {
                    kind,
                    joints,
                    args,
                    text,
                } => {
                    self.sent.push((kind, joints, args, text));
                    Some(Event::CommandSent { taken: self.taken })
                }
                Action::Answer(r) => {
                    self.answers.push(*r);
                    None
                }
                Action::Log(e) => {
                    self.logs.push(format!("{}: {}", e.process, e.what));
                    None
                }
                Action::RemoveStale(_) => None,
            };
            if let Some(e) = follow {
                work.extend(self.core.on(self.now, e));
            }
        }
    }

    /// Lets `ms` pass, ticking every 10 ms.
    fn advance(&mut self, ms: u64) {
        let end = self.now + ms;
        while self.now < end {
            self.now += TICK;
            self.on(Event::Tick);
        }
    }

    fn idx(&self, name: &str) -> usize {
        self.core.index_of(name).expect("process exists")
    }

    fn pid(&self, name: &str) -> i32 {
        self.core.procs()[self.idx(name)].pid.expect("runs")
    }

    fn state(&self, name: &str) -> SupervisedState {
        self.core.procs()[self.idx(name)].state
    }

    fn beat_pid(&mut self, name: &str, pid: i32, state: ProcessState, processed: u64) {
        let n = name.to_string();
        self.on(Event::Heartbeat(Beat {
            name: &n,
            pid: pid as u32,
            state: Some(state),
            processed,
            faults: 0,
            detail: FixedStr::new("detail"),
            inputs: &[],
            outputs: &[],
            log_dropped: processed / 10,
            memory: &Default::default(),
        }));
    }

    /// Every running process but `silent` sends a heartbeat.
    fn beat_all_but(&mut self, silent: &str) {
        let running: Vec<String> = self
            .core
            .procs()
            .iter()
            .filter(|p| p.pid.is_some() && p.name != silent)
            .map(|p| p.name.clone())
            .collect();
        for n in running {
            self.beat(&n);
        }
    }

    /// The status of process `name` as the cell publishes it.
    fn status_of(&self, name: &str) -> shared_types::ProcessStatus {
        self.core.status().processes()[self.idx(name)]
    }

    fn beat(&mut self, name: &str) {
        let pid = self.pid(name);
        self.beat_pid(name, pid, ProcessState::Running, 0);
    }

    /// Every running process sends a heartbeat.
    fn beat_all(&mut self) {
        let running: Vec<String> = self
            .core
            .procs()
            .iter()
            .filter(|p| p.pid.is_some())
            .map(|p| p.name.clone())
            .collect();
        for n in running {
            self.beat(&n);
        }
    }

    /// Starts the cell: each process reports ready after 20 ms.
    fn start(&mut self) {
        self.on(Event::Start);
        for _ in 0..100 {
            if self.core.phase() == Phase::Running {
                return;
            }
            self.advance(20);
            self.beat_all();
            self.advance(TICK);
        }
        panic!("the cell did not start: {:?}", self.core.phase());
    }

    /// Runs the cell for `ms` with every process beating every 100 ms.
    fn run(&mut self, ms: u64) {
        let end = self.now + ms;
        while self.now < end {
            self.advance(100);
            self.beat_all();
        }
    }

    fn exit(&mut self, pid: i32, exit: ExitKind) {
        self.exit_saying(pid, exit, "");
    }

    /// An exit with an exit note.
    fn exit_saying(&mut self, pid: i32, exit: ExitKind, said: &str) {
        self.on(Event::Exited {
            pid,
            exit,
            cpu_s: 0.5,
            said,
        });
    }

    fn command(&mut self, line: &str, request: Request) -> CommandResponse {
        let n = self.answers.len();
        self.on(Event::Request { line, request });
        assert_eq!(self.answers.len(), n + 1, "one answer per request");
        self.answers.last().cloned().unwrap()
    }

    fn swap(&mut self, target: &str, path: &str) -> CommandResponse {
        self.command(
            &format!("swap {target} {path}"),
            Request::Swap {
                target: target.into(),
                model: SwappedModel {
                    path: path.into(),
                    text: format!("model of {path}"),
                },
            },
        )
    }

    fn spawned(&self, name: &str) -> Vec<&(Slot, i32, Handover)> {
        let i = self.idx(name);
        self.spawns.iter().filter(|s| s.0.index() == i).collect()
    }

    fn signalled(&self, pid: i32, signal: i32) -> bool {
        self.signals.contains(&(pid, signal))
    }

    fn logged(&self, fragment: &str) -> bool {
        self.logs.iter().any(|l| l.contains(fragment))
    }
}

#[test]
fn start_follows_the_dependencies_one_process_at_a_time() {
    let mut c = Cell::new();
    c.on(Event::Start);
    assert_eq!(c.spawns.len(), 1, "only the first process starts");
    assert_eq!(c.statuses[0].cell_mode(), Some(CellMode::Starting));
    // Nothing more until it is ready, however long it takes (within the timeout).
    c.advance(1000);
    assert_eq!(c.spawns.len(), 1);
    c.start();
    let order: Vec<&str> = c
        .spawns
        .iter()
        .map(|s| c.core.procs()[s.0.index()].name.as_str())
        .collect();
    assert_eq!(
        order,
        ["controller", "dmp", "robot-io", "classifier", "logger"]
    );
    assert_eq!(c.core.mode(), CellMode::Running);
    assert!(c.core.running_since().is_some());
    assert!(c.logged("controller: ready after 10"), "{:?}", c.logs);
    // Nothing is handed to a first instance but its generation.
    assert!(c.spawns.iter().all(|s| s.2 == Handover::default()));
}

#[test]
fn a_process_that_exits_before_it_is_ready_fails_the_start() {
    let mut c = Cell::new();
    c.on(Event::Start);
    c.advance(20);
    c.beat("controller");
    c.advance(TICK);
    let dmp = c.pid("dmp");
    c.exit(dmp, ExitKind::Status(2));
    c.advance(TICK);
    let f = c.core.start_failure().expect("the start failed");
    assert_eq!(
        (f.process.as_str(), f.reason.as_str()),
        (
            "dmp",
            "exited before it was ready: refused its input (exit status 2)"
        )
    );
    assert!(
        !c.logged("ctl restart"),
        "no advice while starting: {:?}",
        c.logs
    );
    // What it said is the reason `snapcell up` gives.
    let mut c = Cell::new();
    c.on(Event::Start);
    let pid = c.pid("controller");
    c.exit_saying(pid, ExitKind::Status(2), "controller.law: unknown");
    c.advance(TICK);
    assert_eq!(
        c.core.start_failure().unwrap().reason,
        "exited before it was ready: refused its input: controller.law: unknown"
    );
    assert_eq!(c.core.phase(), Phase::Done);
    // robot-io was never started.
    assert!(c.spawned("robot-io").is_empty());
}

#[test]
fn a_process_not_ready_in_time_is_killed_and_fails_the_start() {
    let mut c = Cell::new();
    c.on(Event::Start);
    let pid = c.pid("controller");
    c.advance(5000);
    assert!(c.core.start_failure().is_none());
    assert!(!c.signalled(pid, libc::SIGKILL));
    c.advance(20);
    assert!(c.signalled(pid, libc::SIGKILL));
    let f = c.core.start_failure().expect("failed");
    assert_eq!(f.reason, "not ready within 5000 ms");
    // Killed once, not once per tick.
    let kills = c
        .signals
        .iter()
        .filter(|s| **s == (pid, libc::SIGKILL))
        .count();
    assert_eq!(kills, 1);
}

#[test]
fn a_spawn_that_fails_fails_the_start_and_a_stop_interrupts_it() {
    let mut c = Cell::new();
    c.fail_spawn = Some((0, "no such file".into()));
    c.on(Event::Start);
    let f = c.core.start_failure().expect("failed");
    assert_eq!(
        (f.process.as_str(), f.reason.as_str()),
        ("controller", "no such file")
    );

    let mut c = Cell::new();
    c.on(Event::Start);
    c.on(Event::StopRequested("signal".into()));
    c.advance(TICK);
    assert_eq!(c.core.start_failure().unwrap().reason, "interrupted");
}

#[test]
fn a_critical_process_down_puts_the_arm_in_safe_stop_until_it_is_back() {
    let mut c = Cell::new();
    c.start();
    c.run(500);
    let old = c.pid("controller");
    c.exit(old, ExitKind::Signal(9));
    assert_eq!(
        c.core.mode(),
        CellMode::SafeStop,
        "at once, not at the next tick"
    );
    assert_eq!(c.state("controller"), SupervisedState::Restarting);
    assert!(c.logged("controller: exited: killed by signal 9 (SIGKILL)"));
    // Back-off 50 ms: no spawn before it.
    let n = c.spawned("controller").len();
    c.advance(40);
    assert_eq!(c.spawned("controller").len(), n);
    c.advance(20);
    assert_eq!(c.spawned("controller").len(), n + 1);
    assert_eq!(c.core.mode(), CellMode::SafeStop, "until it is ready");
    c.beat("controller");
    c.advance(TICK);
    assert_eq!(c.core.mode(), CellMode::Running);
    assert_eq!(c.core.procs()[c.idx("controller")].restarts, 1);
}

#[test]
fn a_best_effort_process_down_does_not_stop_the_arm_and_follows_its_policy() {
    let mut c = Cell::new();
    c.start();
    // on-failure: a crash is restarted, a clean exit is not.
    let pid = c.pid("classifier");
    c.exit(pid, ExitKind::Status(1));
    assert_eq!(c.core.mode(), CellMode::Running);
    assert_eq!(c.state("classifier"), SupervisedState::Restarting);
    c.run(1000);
    assert_eq!(c.state("classifier"), SupervisedState::Running);
    let pid = c.pid("classifier");
    c.exit(pid, ExitKind::Clean);
    c.run(1000);
    assert_eq!(c.state("classifier"), SupervisedState::Failed);
    assert!(
        c.logged("not restarted (restart = OnFailure)"),
        "{:?}",
        c.logs
    );
    assert_eq!(c.core.mode(), CellMode::Running);
    assert!(!c.core.should_stop());
}

#[test]
fn backoff_doubles_and_a_spent_budget_of_a_critical_process_ends_the_cell() {
    let mut c = Cell::with_cfg(&[], |cfg| {
        cfg.processes.get_mut("dmp").unwrap().max_restarts = 3;
    });
    c.start();
    let mut delays = Vec::new();
    for _ in 0..3 {
        let pid = c.pid("dmp");
        let n = c.spawned("dmp").len();
        c.exit(pid, ExitKind::Signal(9));
        let t = c.now;
        while c.spawned("dmp").len() == n {
            c.advance(TICK);
        }
        delays.push(c.now - t);
        c.beat("dmp");
        c.advance(TICK);
    }
    // 50, 100, 200 ms (to the tick).
    assert_eq!(delays, [50, 100, 200]);
    let pid = c.pid("dmp");
    c.exit(pid, ExitKind::Signal(9));
    assert_eq!(c.state("dmp"), SupervisedState::Failed);
    assert!(c.logged("dmp: not restarted: 3 restarts within 60 s"));
    assert!(
        c.core
            .fatal()
            .unwrap()
            .starts_with("critical process 'dmp' failed")
    );
    assert!(c.core.should_stop());
    assert_eq!(c.core.mode(), CellMode::SafeStop);
}

#[test]
fn robot_io_is_never_restarted() {
    let mut c = Cell::new();
    c.start();
    let pid = c.pid("robot-io");
    c.exit(pid, ExitKind::Signal(11));
    c.run(1000);
    assert_eq!(c.spawned("robot-io").len(), 1);
    assert!(c.core.fatal().unwrap().contains("'robot-io'"));
}

#[test]
fn a_silent_process_is_unresponsive_and_a_hung_critical_one_is_killed_once() {
    let mut c = Cell::new();
    c.start();
    c.run(300);
    let pid = c.pid("controller");
    // Everyone beats but the controller.
    let others = ["dmp", "robot-io", "classifier", "logger"];
    let mut t = 0;
    while t < 1050 {
        c.advance(50);
        t += 50;
        for n in others {
            c.beat(n);
        }
    }
    assert_eq!(c.state("controller"), SupervisedState::Unresponsive);
    assert_eq!(
        c.core.mode(),
        CellMode::SafeStop,
        "a critical one that hangs is down"
    );
    assert!(!c.signalled(pid, libc::SIGKILL));
    // It answers again: running again.
    c.beat("controller");
    c.advance(TICK);
    assert_eq!(c.state("controller"), SupervisedState::Running);
    assert_eq!(c.core.mode(), CellMode::Running);
    assert!(c.logged("controller: responsive again"));
    // Now it hangs for good: killed after twice the stall timeout, once.
    c.advance(2100);
    let kills = c
        .signals
        .iter()
        .filter(|s| **s == (pid, libc::SIGKILL))
        .count();
    assert_eq!(kills, 1);
    assert!(c.logged("controller: no heartbeat for 2000 ms: killed"));
    assert_eq!(c.core.procs()[c.idx("controller")].unresponsive, 2);
    assert_eq!(
        c.core.status().processes()[c.idx("controller")].state,
        SupervisedState::Unresponsive.code()
    );
    c.exit(pid, ExitKind::Signal(libc::SIGKILL));
    assert_eq!(
        c.core.procs()[c.idx("controller")].last_exit,
        "killed by signal 9 (SIGKILL): no heartbeat for 2000 ms"
    );
}

#[test]
fn a_hung_best_effort_process_is_killed_after_the_hung_timeout_and_restarted_by_its_policy() {
    let mut c = Cell::new();
    c.start();
    c.run(300);
    let logger = c.pid("logger");
    // Silent for the stall timeout: reported, the arm untouched.
    let mut t = 0u64;
    while t < 1990 {
        c.advance(10);
        t += 10;
        if t.is_multiple_of(100) {
            c.beat_all_but("logger");
        }
    }
    assert_eq!(c.state("logger"), SupervisedState::Unresponsive);
    assert_eq!(c.core.mode(), CellMode::Running);
    assert!(!c.signalled(logger, libc::SIGKILL));
    // Silent for the hung timeout: killed, once.
    c.advance(30);
    c.advance(500);
    let kills = c
        .signals
        .iter()
        .filter(|s| **s == (logger, libc::SIGKILL))
        .count();
    assert_eq!(kills, 1);
    assert!(
        c.logged("logger: no heartbeat for 2000 ms: killed"),
        "{:?}",
        c.logs
    );
    // Its exit: restarted by its policy (on-failure), the cell running all along.
    c.exit(logger, ExitKind::Signal(libc::SIGKILL));
    assert_eq!(c.state("logger"), SupervisedState::Restarting);
    assert_eq!(
        c.status_of("logger").last_exit.as_str(),
        "killed by signal 9 (SIGKILL): no heartbeat for 2000 ms"
    );
    c.run(1000);
    assert_eq!(c.state("logger"), SupervisedState::Running);
    assert_ne!(c.pid("logger"), logger);
    assert_eq!(c.core.procs()[c.idx("logger")].restarts, 1);
    assert_eq!(c.core.mode(), CellMode::Running);
    // The cell's own timing: twice the stall timeout unless the config says.
    let cfg = CellConfig::parse(DEFAULT, "cell.toml").unwrap();
    assert_eq!(Timing::of(&cfg).hung_ms, 2000);
    let text = DEFAULT.replace(
        "stall_timeout_ms = 1000",
        "stall_timeout_ms = 1000\nhung_timeout_ms = 7000",
    );
    let cfg = CellConfig::parse(&text, "cell.toml").unwrap();
    assert_eq!(Timing::of(&cfg).hung_ms, 7000);
}

#[test]
fn a_heartbeat_of_a_previous_instance_is_ignored() {
    let mut c = Cell::new();
    c.start();
    let old = c.pid("classifier");
    c.exit(old, ExitKind::Status(1));
    c.advance(200);
    assert_eq!(c.state("classifier"), SupervisedState::Starting);
    c.beat_pid("classifier", old, ProcessState::Running, 7);
    assert_eq!(c.state("classifier"), SupervisedState::Starting);
    assert_eq!(c.core.procs()[c.idx("classifier")].processed, 0);
}

#[test]
fn the_shutdown_waits_for_the_arm_then_stops_in_reverse_order() {
    let mut c = Cell::new();
    c.start();
    c.run(200);
    c.on(Event::StopRequested("ctl stop".into()));
    assert!(c.core.should_stop());
    c.on(Event::Shutdown);
    assert_eq!(c.core.mode(), CellMode::ShuttingDown);
    assert_eq!(
        c.statuses.last().unwrap().cell_mode(),
        Some(CellMode::ShuttingDown),
        "robot-io hears it at once"
    );
    // The arm is still moving: nothing is stopped yet.
    c.advance(500);
    assert!(c.signals.is_empty());
    c.on(Event::RobotMode(RobotMode::Stopped));
    c.advance(TICK);
    let mut order = Vec::new();
    for _ in 0..5 {
        let &(pid, sig) = c.signals.last().expect("a SIGTERM");
        assert_eq!(sig, libc::SIGTERM);
        let name = c
            .core
            .procs()
            .iter()
            .find(|p| p.pid == Some(pid))
            .unwrap()
            .name
            .clone();
        order.push(name);
        c.advance(30);
        c.exit(pid, ExitKind::Clean);
        c.advance(TICK);
    }
    assert_eq!(
        order,
        ["logger", "classifier", "robot-io", "dmp", "controller"]
    );
    assert_eq!(c.core.phase(), Phase::Done);
    assert!(
        c.core
            .procs()
            .iter()
            .all(|p| p.state == SupervisedState::Stopped)
    );
    assert!(c.logged("robot-io: arm stopped before shutdown"));
}

#[test]
fn the_shutdown_kills_what_does_not_stop_and_a_second_signal_stops_the_waiting() {
    let mut c = Cell::new();
    c.start();
    c.on(Event::Shutdown);
    c.advance(2000); // the arm never rests: 2 s
    let logger = c.pid("logger");
    assert!(c.signalled(logger, libc::SIGTERM));
    c.advance(2990);
    assert!(!c.signalled(logger, libc::SIGKILL));
    c.advance(20);
    assert!(c.signalled(logger, libc::SIGKILL));
    assert!(c.logged("logger: did not stop in time: SIGKILL"));
    c.exit(logger, ExitKind::Signal(9));
    c.advance(TICK);
    // A second Ctrl-C: no more waiting; every SIGTERM is followed by SIGKILL.
    c.on(Event::Force);
    c.advance(TICK);
    let classifier = c.pid("classifier");
    assert!(c.signalled(classifier, libc::SIGKILL));
}

#[test]
fn nothing_is_restarted_once_the_shutdown_began() {
    let mut c = Cell::new();
    c.start();
    // A crash just before the shutdown: its restart is pending.
    let pid = c.pid("classifier");
    c.exit(pid, ExitKind::Status(1));
    assert_eq!(c.state("classifier"), SupervisedState::Restarting);
    c.on(Event::Shutdown);
    // A crash during the shutdown.
    let dmp = c.pid("dmp");
    c.exit(dmp, ExitKind::Signal(9));
    c.advance(10_000);
    assert_eq!(c.spawned("classifier").len(), 1);
    assert_eq!(c.spawned("dmp").len(), 1);
    assert_eq!(c.state("dmp"), SupervisedState::Stopped);
    assert!(c.logged("dmp: stopped: killed by signal 9"));
}

#[test]
fn a_swap_starts_beside_the_old_instance_and_takes_over_when_its_window_is_full() {
    let mut c = Cell::new();
    c.start();
    let old = c.pid("classifier");
    let r = c.swap("classifier", "/m/v2.toml");
    assert_eq!(r.ok, 1, "{}", r.message.as_str());
    assert_eq!(r.generation, 1);
    assert_eq!(
        r.message.as_str(),
        "swapping the classifier to '/m/v2.toml' (generation 1); it takes over when ready"
    );
    let (slot, new, handover) = c.spawns.last().cloned().unwrap();
    assert_eq!(slot, Slot::Successor(c.idx("classifier")));
    assert_eq!(handover.generation, 1);
    assert_eq!(handover.model.as_ref().unwrap().path, "/m/v2.toml");
    assert_eq!(handover.model.as_ref().unwrap().text, "model of /m/v2.toml");
    assert_eq!(
        c.core.last_swap().swap_outcome(),
        Some(SwapOutcome::InProgress)
    );
    // Ready, but its window is not full: the old one decides on.
    c.beat_pid("classifier", new, ProcessState::Running, 60);
    c.advance(TICK);
    assert_eq!(c.pid("classifier"), old);
    assert!(!c.signalled(old, libc::SIGTERM));
    // A second swap meanwhile is refused.
    let r2 = c.swap("classifier", "/m/v3.toml");
    assert_eq!(
        (r2.ok, r2.message.as_str()),
        (0, "a swap is in progress; wait until it is done")
    );
    c.beat_pid("classifier", new, ProcessState::Running, 61);
    c.advance(TICK);
    assert_eq!(c.pid("classifier"), new);
    assert!(c.signalled(old, libc::SIGTERM));
    let p = &c.core.procs()[c.idx("classifier")];
    assert_eq!((p.generation, p.restarts), (1, 0));
    assert_eq!(
        c.core.last_swap().swap_outcome(),
        Some(SwapOutcome::TookOver)
    );
    let s = c.statuses.last().unwrap();
    assert_eq!(s.last_swap.generation, 1);
    assert_eq!(s.processes()[c.idx("classifier")].generation, 1);
    // While the replaced one exits, no new swap.
    let r3 = c.swap("classifier", "/m/v3.toml");
    assert_eq!(r3.ok, 0);
    c.exit(old, ExitKind::Clean);
    assert!(c.logged(&format!(
        "replaced instance pid {old} stopped: exit status 0"
    )));
    // Its exit is no crash: nothing restarts.
    c.run(500);
    assert_eq!(c.spawned("classifier").len(), 2);
    let st = c.command("status", Request::Status);
    assert_eq!(st.message.as_str(), "ok; last swap: generation 1 took over");
    let r4 = c.swap("classifier", "/m/v3.toml");
    assert_eq!((r4.ok, r4.generation), (1, 2));
    let st = c.command("status", Request::Status);
    assert_eq!(
        st.message.as_str(),
        "ok; last swap: generation 2 in progress"
    );
}

#[test]
fn a_replaced_instance_that_lingers_is_killed() {
    let mut c = Cell::new();
    c.start();
    let old = c.pid("classifier");
    c.swap("classifier", "/m/v2.toml");
    let new = c.spawns.last().unwrap().1;
    c.beat_pid("classifier", new, ProcessState::Running, 100);
    c.advance(TICK);
    c.advance(3000);
    assert!(!c.signalled(old, libc::SIGKILL));
    c.advance(20);
    assert!(c.signalled(old, libc::SIGKILL));
}

#[test]
fn a_successor_that_dies_or_is_late_leaves_the_old_generation_running() {
    let mut c = Cell::new();
    c.start();
    let old = c.pid("classifier");
    c.swap("classifier", "/m/bad.toml");
    let new = c.spawns.last().unwrap().1;
    c.advance(100);
    c.exit(new, ExitKind::Status(3));
    assert_eq!(c.pid("classifier"), old);
    assert_eq!(c.core.last_swap().swap_outcome(), Some(SwapOutcome::Failed));
    assert_eq!(
        c.command("status", Request::Status).message.as_str(),
        "ok; last swap: generation 1 failed: exited before it was ready: exit status 3"
    );
    assert!(c.logged(
        "swap: generation 1 failed: exited before it was ready: exit status 3; generation 0 runs on"
    ));
    assert_eq!(c.state("classifier"), SupervisedState::Running);
    assert_eq!(c.core.procs()[c.idx("classifier")].restarts, 0);
    // Late: killed after the ready timeout.
    let r = c.swap("classifier", "/m/slow.toml");
    assert_eq!(
        (r.ok, r.generation),
        (1, 1),
        "the generation was not used up"
    );
    let slow = c.spawns.last().unwrap().1;
    c.run(5100);
    assert!(c.signalled(slow, libc::SIGKILL));
    assert!(c.logged("generation 1 failed: not ready within 5000 ms"));
    assert_eq!(c.pid("classifier"), old);
    // The killed one is reaped; then a swap is possible again.
    assert_eq!(c.swap("classifier", "/m/x.toml").ok, 0);
    c.exit(slow, ExitKind::Signal(9));
    assert_eq!(c.swap("classifier", "/m/x.toml").ok, 1);
}

#[test]
fn a_successor_that_cannot_be_spawned_fails_the_swap() {
    let mut c = Cell::new();
    c.start();
    let i = c.idx("classifier");
    c.fail_spawn = Some((i, "E2BIG".into()));
    let r = c.swap("classifier", "/m/v2.toml");
    assert_eq!(r.ok, 1);
    assert_eq!(c.core.last_swap().swap_outcome(), Some(SwapOutcome::Failed));
    assert_eq!(c.core.last_swap().reason.as_str(), "cannot start: E2BIG");
    assert!(c.core.live_pids().contains(&c.pid("classifier")));
}

#[test]
fn a_classifier_without_torque_input_is_not_swapped() {
    // Over EGM the robot measures no torques: no model decides anything.
    let mut c = Cell::with_cfg(&[], |cfg| {
        cfg.robot.backend = runtime::config::Backend::Egm;
    });
    c.start();
    let old = c.pid("classifier");
    let spawns = c.spawns.len();
    let r = c.swap("classifier", "/m/v2.toml");
    assert_eq!(
        (r.ok, r.message.as_str()),
        (
            0,
            "the classifier has no torque input: robot.backend = \"egm\" measures no joint torques, so no model decides anything in this cell; no swap"
        )
    );
    assert_eq!(c.spawns.len(), spawns, "no successor started");
    assert_eq!(c.pid("classifier"), old);
    assert_eq!(c.state("classifier"), SupervisedState::Running);
    assert_eq!(c.core.last_swap().generation, 0, "no swap began");
    // The same cell on the simulated arm swaps as ever.
    let mut c = Cell::new();
    c.start();
    assert_eq!(c.swap("classifier", "/m/v2.toml").ok, 1);
}

#[test]
fn swaps_are_refused_where_they_cannot_work() {
    let mut c = Cell::new();
    c.on(Event::Start);
    let r = c.swap("classifier", "/m.toml");
    assert_eq!(
        (r.ok, r.message.as_str()),
        (0, "the cell is starting; swap while it runs")
    );
    c.start();
    let r = c.swap("dmp", "/m.toml");
    assert_eq!(r.ok, 0);
    assert!(
        r.message.as_str().contains("cannot be swapped"),
        "{}",
        r.message.as_str()
    );
    let r = c.swap("bogus", "/m.toml");
    assert_eq!(
        r.message.as_str(),
        "this cell has no process or role 'bogus'"
    );
    let pid = c.pid("classifier");
    c.exit(pid, ExitKind::Status(1));
    let r = c.swap("classifier", "/m.toml");
    assert_eq!(
        (r.ok, r.message.as_str()),
        (0, "the classifier is restarting; swap when it runs")
    );
    // Every refusal is logged; a status is not.
    assert!(c.logged("command 'swap bogus /m.toml': refused: this cell has no process"));
}

#[test]
fn a_role_is_found_whatever_the_section_is_called() {
    let mut c = Cell::with(&[("[processes.classifier]", "[processes.my-detector]")]);
    c.start();
    let r = c.swap("classifier", "/m/v2.toml");
    assert_eq!(r.ok, 1, "{}", r.message.as_str());
    assert!(r.message.as_str().starts_with("swapping the my-detector"));
}

#[test]
fn a_restart_after_a_swap_runs_the_swapped_in_model() {
    let mut c = Cell::new();
    c.start();
    c.swap("classifier", "/m/v2.toml");
    let new = c.spawns.last().unwrap().1;
    c.beat_pid("classifier", new, ProcessState::Running, 100);
    c.advance(TICK);
    c.exit(new, ExitKind::Signal(9));
    c.run(1000);
    let (slot, _, h) = c.spawns.last().cloned().unwrap();
    assert_eq!(slot, Slot::Main(c.idx("classifier")));
    assert_eq!(h.generation, 1);
    assert_eq!(h.model.unwrap().path, "/m/v2.toml");
    assert!(h.motion.is_none(), "a classifier takes no motion");
}

#[test]
fn a_restarted_generator_resumes_the_sequence_with_the_queued_files() {
    let mut c = Cell::new();
    c.start();
    // Holding, nothing queued: a restart is handed nothing to resume.
    let pid = c.pid("dmp");
    c.exit(pid, ExitKind::Signal(9));
    c.run(500);
    assert!(c.spawns.last().unwrap().2.motion.is_none());
    // A file queued (taken by dmp), then primitive 0 runs.
    let r = c.command(
        "dmp run /d/a.json",
        Request::DmpRun {
            file: "/d/a.json".into(),
        },
    );
    assert_eq!(
        (r.ok, r.message.as_str()),
        (1, "queued the primitive of '/d/a.json'")
    );
    assert_eq!(c.sent.last().unwrap().3, "/d/a.json");
    assert_eq!(c.core.ran_file(), None, "queued, not run yet");
    assert!(!c.core.starts_from_the_arm(), "one is queued before it");
    c.on(Event::Reference {
        primitive: 0,
        status: Some(MotionStatus::Executing),
    });
    // The file that runs is what a demonstration's correction names.
    assert_eq!(c.core.ran_file(), Some("/d/a.json"));
    assert!(!c.core.starts_from_the_arm(), "one is executing");
    c.on(Event::Reference {
        primitive: 0,
        status: Some(MotionStatus::Done),
    });
    assert!(
        c.core.starts_from_the_arm(),
        "the last one is done: the next starts from the arm"
    );
    c.on(Event::Reference {
        primitive: 0,
        status: Some(MotionStatus::Executing),
    });
    // A reference while holding does not move the index.
    c.on(Event::Reference {
        primitive: 5,
        status: Some(MotionStatus::Holding),
    });
    assert_eq!(c.core.ran_file(), Some("/d/a.json"));
    let pid = c.pid("dmp");
    c.exit(pid, ExitKind::Signal(9));
    c.run(500);
    let h = &c.spawns.last().unwrap().2;
    let m = h.motion.as_ref().expect("motion handed on");
    assert_eq!(
        (m.primitive, m.queued.clone()),
        (0, vec!["/d/a.json".to_string()])
    );
    assert!(h.model.is_none());
    assert!(c.logged("dmp: resuming at primitive 1"));
    // A file nobody took is not queued.
    c.taken = false;
    let r = c.command(
        "dmp run /d/b.json",
        Request::DmpRun {
            file: "/d/b.json".into(),
        },
    );
    assert_eq!(
        (r.ok, r.message.as_str()),
        (0, "dmp did not take the command")
    );
    assert_eq!(c.core.queued(), ["/d/a.json"]);
}

#[test]
fn commands_are_checked_against_the_cell() {
    let mut c = Cell::new();
    c.start();
    let r = c.command(
        "perturb stop 1 7",
        Request::Perturb {
            kind: CommandKind::PerturbStop,
            seconds: 1.0,
            velocity: 0.0,
            joints: vec![7],
        },
    );
    assert_eq!(
        (r.ok, r.message.as_str()),
        (0, "joint 7 is out of range 0..=6 (the arm has 7 joints)")
    );
    assert!(c.sent.is_empty());
    // A push beyond the arm's velocity limit (2 rad/s) is refused, naming
    // the value and the range; at the limit it is taken.
    for v in [1e30, -2.001, f64::NAN] {
        let r = c.command(
            "perturb move V 1",
            Request::Perturb {
                kind: CommandKind::PerturbMove,
                seconds: 1.0,
                velocity: v,
                joints: vec![3],
            },
        );
        assert_eq!(r.ok, 0, "{v}");
        assert!(
            r.message.as_str().ends_with(
                "rad/s is out of range [-2, 2] rad/s (robot.max_velocity of the pushed joints)"
            ),
            "{}",
            r.message
        );
    }
    assert!(c.sent.is_empty());
    assert!(c.logged("velocity 1e30 rad/s is out of range [-2, 2] rad/s"));
    let r = c.command(
        "perturb move 0.1 2 0 2",
        Request::Perturb {
            kind: CommandKind::PerturbMove,
            seconds: 2.0,
            velocity: 0.1,
            joints: vec![0, 2],
        },
    );
    assert_eq!(
        (r.ok, r.message.as_str()),
        (1, "pushing the arm at 0.1 for 2 s")
    );
    assert_eq!(
        c.sent[0],
        (
            CommandKind::PerturbMove,
            0b101,
            [2.0, 0.1, 0.0, 0.0],
            String::new()
        )
    );
    c.taken = false;
    let r = c.command(
        "perturb stop 1",
        Request::Perturb {
            kind: CommandKind::PerturbStop,
            seconds: 1.0,
            velocity: 0.0,
            joints: vec![],
        },
    );
    assert_eq!(
        (r.ok, r.message.as_str()),
        (0, "robot-io did not take the command")
    );
    let r = c.command("bogus", Request::Refused("unknown command 'bogus'".into()));
    assert_eq!(r.ok, 0);
    assert!(c.logged("command 'bogus': refused: unknown command 'bogus'"));
    let r = c.command("stop", Request::Stop);
    assert_eq!(r.ok, 1);
    assert_eq!(c.core.stop_asked(), Some("ctl stop"));
    // The answer carries the cell's status.
    assert_eq!(r.cell.launcher_pid, 4242);
    assert_eq!(r.cell.n_processes, 5);
}

#[test]
fn a_swap_under_way_at_the_shutdown_is_given_up_and_waited_for() {
    let mut c = Cell::new();
    c.start();
    c.swap("classifier", "/m/v2.toml");
    let new = c.spawns.last().unwrap().1;
    c.on(Event::Shutdown);
    c.on(Event::RobotMode(RobotMode::Stopped));
    c.advance(TICK);
    assert!(c.signalled(new, libc::SIGKILL));
    assert!(c.logged("generation 1 failed: the cell is shutting down"));
    // The processes are not stopped until the successor is reaped.
    let logger = c.pid("logger");
    c.advance(100);
    assert!(!c.signalled(logger, libc::SIGTERM));
    c.exit(new, ExitKind::Signal(9));
    c.advance(TICK);
    assert!(c.signalled(logger, libc::SIGTERM));
}

#[test]
fn abort_kills_every_instance_including_a_successor() {
    let mut c = Cell::new();
    c.start();
    c.swap("classifier", "/m/v2.toml");
    let new = c.spawns.last().unwrap().1;
    let pids = c.core.live_pids();
    assert_eq!(pids.len(), 6);
    c.on(Event::Abort);
    for pid in &pids {
        assert!(c.signalled(*pid, libc::SIGKILL), "pid {pid}");
    }
    assert!(matches!(c.core.phase(), Phase::Aborting { .. }));
    for pid in pids {
        c.exit(pid, ExitKind::Signal(9));
    }
    c.advance(TICK);
    assert_eq!(c.core.phase(), Phase::Done);
    assert!(!c.core.live_pids().contains(&new));
    // Nothing restarted.
    assert_eq!(c.spawns.len(), 6);
}

#[test]
fn abort_gives_up_after_the_kill_wait() {
    let mut c = Cell::new();
    c.start();
    c.on(Event::Abort);
    c.advance(4990);
    assert!(matches!(c.core.phase(), Phase::Aborting { .. }));
    c.advance(20);
    assert_eq!(c.core.phase(), Phase::Done);
}

#[test]
fn a_critical_process_that_failed_for_good_during_the_start_fails_it() {
    let mut c = Cell::with_cfg(&[], |cfg| {
        cfg.processes.get_mut("controller").unwrap().max_restarts = 0;
    });
    c.on(Event::Start);
    c.advance(20);
    c.beat_all();
    c.advance(TICK);
    let pid = c.pid("controller");
    c.exit(pid, ExitKind::Signal(9));
    assert_eq!(c.state("controller"), SupervisedState::Failed);
    // The others still start; then the start-up fails on the controller.
    for _ in 0..20 {
        c.advance(20);
        c.beat_all();
        c.advance(TICK);
    }
    let f = c.core.start_failure().expect("failed");
    assert_eq!(f.process, "cell");
    assert!(
        f.reason
            .starts_with("critical process 'controller' failed: killed by signal 9"),
        "{}",
        f.reason
    );
}

#[test]
fn the_status_says_who_runs_and_how_long_since_its_heartbeat() {
    let mut c = Cell::new();
    c.start();
    c.run(300);
    c.advance(70);
    let s = c.core.status();
    let p = &s.processes()[c.idx("controller")];
    assert_eq!(p.supervised_state(), Some(SupervisedState::Running));
    assert_eq!(p.heartbeat_age_ms, 70);
    assert_eq!(p.critical, 1);
    assert_eq!(s.processes()[c.idx("logger")].critical, 0);
    assert_eq!(p.pid as i32, c.pid("controller"));
}

#[test]
fn a_process_that_refuses_its_input_is_not_restarted_until_an_operator_asks() {
    let mut c = Cell::new();
    c.start();
    c.run(300);
    let dmp = c.pid("dmp");
    // It exits 2, its exit note saying why (the SDK leaves its error).
    let why = "dmp.tasks[0] ('reach'): /d/reach.json: expected value at line 1 column 1";
    c.exit_saying(dmp, ExitKind::Status(2), why);
    assert_eq!(c.state("dmp"), SupervisedState::Refused);
    assert_eq!(c.core.mode(), CellMode::SafeStop, "a critical one is down");
    let p = c.status_of("dmp");
    assert_eq!(p.last_exit.as_str(), "exit status 2 (refused its input)");
    assert_eq!(p.detail.as_str(), format!("refused its input: {why}"));
    assert_eq!(p.pid, 0);
    assert!(c.logged(&format!(
        "dmp: exited: exit status 2 (refused its input): {why}"
    )));
    assert!(c.logged(
        "dmp: not restarted: it refused its input; fix it, then `snapcell ctl restart dmp`"
    ));
    // No restart storm: nothing is spawned however long the cell waits, and
    // the cell does not end; it waits in safe stop.
    let spawns = c.spawned("dmp").len();
    c.run(30_000);
    assert_eq!(c.spawned("dmp").len(), spawns);
    assert_eq!(c.core.procs()[c.idx("dmp")].restarts, 0);
    assert!(c.core.fatal().is_none() && !c.core.should_stop());
    assert_eq!(c.core.mode(), CellMode::SafeStop);
    // Only a process that is down can be restarted.
    let r = c.command(
        "restart controller",
        Request::Restart {
            target: "controller".into(),
        },
    );
    assert_eq!(
        (r.ok, r.message.as_str()),
        (
            0,
            "'controller' is running; restart starts a process that is down (refused or failed)"
        )
    );
    let r = c.command(
        "restart nobody",
        Request::Restart {
            target: "nobody".into(),
        },
    );
    assert_eq!(
        r.message.as_str(),
        "this cell has no process or role 'nobody'"
    );
    // The operator fixed the file: restarted, by name or role, once.
    let r = c.command(
        "restart dmp",
        Request::Restart {
            target: "dmp".into(),
        },
    );
    assert_eq!((r.ok, r.message.as_str()), (1, "restarting 'dmp'"));
    assert!(c.logged("dmp: restart asked for by an operator"));
    c.advance(TICK);
    assert_eq!(c.spawned("dmp").len(), spawns + 1);
    let r = c.command(
        "restart dmp",
        Request::Restart {
            target: "dmp".into(),
        },
    );
    assert_eq!(r.ok, 0, "it is starting already: {}", r.message.as_str());
    c.run(200);
    assert_eq!(c.state("dmp"), SupervisedState::Running);
    assert_eq!(c.core.mode(), CellMode::Running);
    assert_eq!(
        c.status_of("dmp").detail.as_str(),
        "detail",
        "its own line again"
    );
    assert_eq!(c.core.procs()[c.idx("dmp")].restarts, 1);

    // Without last words (it died before it could say): still refused.
    let pid = c.pid("classifier");
    c.exit(pid, ExitKind::Status(2));
    assert_eq!(
        c.status_of("classifier").detail.as_str(),
        "refused its input (exit status 2)"
    );
    assert_eq!(
        c.core.mode(),
        CellMode::Running,
        "best effort: the arm goes on"
    );
    // Another exit with a note: restarted; the note is in the log.
    let pid = c.pid("logger");
    c.exit_saying(pid, ExitKind::Status(1), "event loop of 'logger': gone");
    assert_eq!(c.state("logger"), SupervisedState::Restarting);
    assert!(c.logged("logger: exited: exit status 1: event loop of 'logger': gone"));
    // robot-io (restart = never) that refuses ends the cell as any exit does.
    let pid = c.pid("robot-io");
    c.exit(pid, ExitKind::Status(2));
    assert_eq!(c.state("robot-io"), SupervisedState::Failed);
    assert!(
        c.core
            .fatal()
            .unwrap()
            .contains("'robot-io' failed: exit status 2 (refused its input)")
    );
    let r = c.command(
        "restart classifier",
        Request::Restart {
            target: "classifier".into(),
        },
    );
    assert!(
        r.message
            .as_str()
            .starts_with("the cell is ending: critical process 'robot-io'"),
        "{}",
        r.message.as_str()
    );
}

#[test]
fn a_restart_that_never_reports_ready_is_killed_and_a_spent_budget_leaves_a_best_effort_process_down()
 {
    let mut c = Cell::with_cfg(&[], |cfg| {
        cfg.processes.get_mut("classifier").unwrap().max_restarts = 2;
    });
    c.start();
    c.run(300);
    let first = c.pid("classifier");
    c.exit(first, ExitKind::Signal(libc::SIGSEGV));
    // Its restarts never report ready: each is killed after the ready timeout.
    let mut killed = Vec::new();
    for _ in 0..2 {
        while c.state("classifier") != SupervisedState::Starting {
            c.advance(TICK);
        }
        let pid = c.pid("classifier");
        let spawned = c.now;
        while !c.signalled(pid, libc::SIGKILL) {
            c.advance(TICK);
            if c.now.is_multiple_of(100) {
                c.beat_all_but("classifier");
            }
        }
        killed.push(c.now - spawned);
        c.exit(pid, ExitKind::Signal(libc::SIGKILL));
    }
    assert_eq!(killed, [5010, 5010], "killed once past the ready timeout");
    assert!(c.logged("classifier: not ready within 5000 ms: killed"));
    // The budget is spent: down for good, the cell runs on.
    assert_eq!(c.state("classifier"), SupervisedState::Failed);
    let p = c.status_of("classifier");
    assert_eq!(
        p.last_exit.as_str(),
        "killed by signal 9 (SIGKILL): not ready within 5000 ms"
    );
    assert_eq!(
        p.detail.as_str(),
        "not restarted: 2 restarts within 60 s; last exit: killed by signal 9 (SIGKILL): not ready within 5000 ms"
    );
    assert!(c.logged(
        "classifier: not restarted: 2 restarts within 60 s; the cell runs on (`snapcell ctl restart classifier` tries again)"
    ));
    let n = c.spawned("classifier").len();
    c.run(5000);
    assert_eq!(c.spawned("classifier").len(), n);
    assert_eq!(c.core.mode(), CellMode::Running);
    assert!(c.core.fatal().is_none() && !c.core.should_stop());
    // An operator's restart, by role, with a fresh budget.
    let r = c.command(
        "restart classifier",
        Request::Restart {
            target: "classifier".into(),
        },
    );
    assert_eq!(r.ok, 1, "{}", r.message.as_str());
    c.run(300);
    assert_eq!(c.state("classifier"), SupervisedState::Running);
    let pid = c.pid("classifier");
    c.exit(pid, ExitKind::Signal(libc::SIGSEGV));
    assert_eq!(
        c.state("classifier"),
        SupervisedState::Restarting,
        "budget fresh"
    );
}

#[test]
fn the_dmp_queue_is_bounded_and_finished_files_are_not_handed_on() {
    let mut c = Cell::new();
    c.start();
    let file = |k: usize| format!("/d/f{k}.json");
    for k in 0..super::MAX_QUEUED {
        let r = c.command("dmp run", Request::DmpRun { file: file(k) });
        assert_eq!(r.ok, 1, "{}", r.message.as_str());
    }
    let sent = c.sent.len();
    let r = c.command("dmp run", Request::DmpRun { file: file(99) });
    assert_eq!(
        (r.ok, r.message.as_str()),
        (
            0,
            "the dmp queue is full: 32 primitives queued or running (at most 32); queue more once one has finished"
        )
    );
    assert_eq!(c.sent.len(), sent, "nothing sent to dmp");
    assert!(c.logged("refused: the dmp queue is full"));
    // Three primitives finished (the fourth runs): room for three more.
    c.on(Event::Reference {
        primitive: 3,
        status: Some(MotionStatus::Executing),
    });
    assert_eq!(c.core.queued().len(), 29);
    assert_eq!(c.core.queued()[0], file(3));
    let r = c.command("dmp run", Request::DmpRun { file: file(32) });
    assert_eq!(r.ok, 1);
    // A restarted dmp is handed the running file and those after it, with
    // the running primitive counted in its own list.
    let pid = c.pid("dmp");
    c.exit(pid, ExitKind::Signal(9));
    c.run(300);
    let m = c
        .spawns
        .last()
        .unwrap()
        .2
        .motion
        .clone()
        .expect("motion handed on");
    assert_eq!(m.primitive, 0);
    assert_eq!(m.queued.len(), 30);
    assert_eq!(
        (m.queued[0].as_str(), m.queued[29].as_str()),
        ("/d/f3.json", "/d/f32.json")
    );
    assert!(c.logged("dmp: resuming at primitive 1"));
    // Its index 1 is the predecessor's 4.
    c.on(Event::Reference {
        primitive: 1,
        status: Some(MotionStatus::Executing),
    });
    assert_eq!(c.core.queued()[0], file(4));
    assert_eq!(c.core.queued().len(), 29);
}

#[test]
fn the_queue_counts_after_the_tasks_of_the_config() {
    let mut c = Cell::with(&[(
        "mode = \"hold\"",
        "mode = \"tasks\"\ntasks = [{ name = \"a\", file = \"/d/a.json\" }, { name = \"b\", file = \"/d/b.json\" }]",
    )]);
    c.start();
    assert!(
        !c.core.starts_from_the_arm(),
        "the config's tasks run before a queued file"
    );
    for f in ["/d/q0.json", "/d/q1.json"] {
        c.command("dmp run", Request::DmpRun { file: f.into() });
    }
    for (primitive, file) in [(0, "/d/a.json"), (1, "/d/b.json"), (2, "/d/q0.json")] {
        c.on(Event::Reference {
            primitive,
            status: Some(MotionStatus::Executing),
        });
        assert_eq!(
            c.core.queued().len(),
            2,
            "primitive {primitive}: the config's or q0 runs"
        );
        assert_eq!(c.core.ran_file(), Some(file));
        assert!(!c.core.starts_from_the_arm());
    }
    c.on(Event::Reference {
        primitive: 3,
        status: Some(MotionStatus::Done),
    });
    assert_eq!(c.core.queued(), ["/d/q1.json"]);
    assert_eq!(c.core.ran_file(), Some("/d/q1.json"));
    assert!(c.core.starts_from_the_arm(), "all done");
    let pid = c.pid("dmp");
    c.exit(pid, ExitKind::Signal(9));
    c.run(300);
    let m = c.spawns.last().unwrap().2.motion.clone().unwrap();
    // The new dmp's list: a, b, q1 — q1 (index 2) ran last.
    assert_eq!((m.primitive, m.queued), (2, vec!["/d/q1.json".to_string()]));
}

#[test]
fn a_dmp_that_is_handed_no_motion_starts_with_an_empty_queue() {
    let mut c = Cell::with_cfg(&[], |cfg| {
        cfg.processes.get_mut("dmp").unwrap().handover.clear();
    });
    c.start();
    c.command(
        "dmp run",
        Request::DmpRun {
            file: "/d/a.json".into(),
        },
    );
    assert_eq!(c.core.queued().len(), 1);
    let pid = c.pid("dmp");
    c.exit(pid, ExitKind::Signal(9));
    c.run(300);
    assert!(c.spawns.last().unwrap().2.motion.is_none());
    assert!(c.core.queued().is_empty(), "the new dmp knows none of them");
}

#[test]
fn a_process_running_in_a_fault_is_an_event_and_so_is_its_end() {
    let mut c = Cell::new();
    c.start();
    let pid = c.pid("logger");
    let beat = |c: &mut Cell, state: ProcessState, detail: &str| {
        c.on(Event::Heartbeat(Beat {
            name: "logger",
            pid: pid as u32,
            state: Some(state),
            processed: 1,
            faults: 1,
            detail: FixedStr::new(detail),
            inputs: &[],
            outputs: &[],
            log_dropped: 0,
            memory: &Default::default(),
        }));
    };
    beat(&mut c, ProcessState::Faulted, "disk-full part=1");
    beat(&mut c, ProcessState::Faulted, "disk-full part=1");
    // A fault is no failure: the process runs, the arm too.
    assert_eq!(c.state("logger"), SupervisedState::Running);
    assert_eq!(c.core.mode(), CellMode::Running);
    assert_eq!(c.status_of("logger").detail.as_str(), "disk-full part=1");
    beat(&mut c, ProcessState::Running, "recording part=2");
    let events: Vec<&String> = c.logs.iter().filter(|l| l.contains("fault")).collect();
    assert_eq!(events.len(), 2, "{events:?}");
    assert!(
        events[0].contains("running in a fault: disk-full part=1"),
        "{events:?}"
    );
    assert!(
        events[1].contains("fault cleared: recording part=2"),
        "{events:?}"
    );
}

#[test]
fn a_process_s_dropped_log_lines_travel_from_its_heartbeat_to_the_status() {
    let mut c = Cell::new();
    c.start();
    let pid = c.pid("robot-io");
    // The test heartbeats report a tenth of `processed` as dropped lines.
    c.beat_pid("robot-io", pid, ProcessState::Running, 1230);
    let s = c.core.status();
    let p = s
        .processes()
        .iter()
        .find(|p| p.name.as_str() == "robot-io")
        .unwrap();
    assert_eq!((p.processed, p.log_dropped), (1230, 123));
    let i = c.idx("robot-io");
    assert_eq!(c.core.procs()[i].log_dropped, 123);
    // A heartbeat of another pid (an earlier instance) changes nothing.
    c.beat_pid("robot-io", pid + 1, ProcessState::Running, 5000);
    assert_eq!(c.core.status().processes()[i].log_dropped, 123);
}

#[test]
fn demo_commands_are_refused_by_the_cell_state_and_a_start_counts_until_robot_io_reports_it() {
    use shared_types::{DemoState, DemoStatus};
    let start = || Request::DemoStart {
        name: "d1".into(),
        text: "d1 --hand /h.csv".into(),
        hand: "hand file /h.csv, 10 rows".into(),
    };
    let mut c = Cell::new();
    // Not running yet: refused.
    let r = c.command("demo start d1 --hand /h.csv", start());
    assert_eq!(r.ok, 0);
    assert!(
        r.message
            .as_str()
            .contains("a demonstration needs a running cell"),
        "{}",
        r.message
    );
    c.start();
    // Mark and stop without one.
    for (line, req) in [
        ("demo mark", Request::DemoMark),
        ("demo stop", Request::DemoStop),
    ] {
        let r = c.command(line, req);
        assert_eq!(r.ok, 0, "{line}");
        assert!(
            r.message
                .as_str()
                .starts_with("no demonstration is under way; start one")
        );
    }
    // A primitive executing: refused.
    c.on(Event::Reference {
        primitive: 0,
        status: Some(MotionStatus::Executing),
    });
    let r = c.command("demo start d1 --hand /h.csv", start());
    assert!(
        r.message
            .as_str()
            .contains("the dmp is running a primitive"),
        "{}",
        r.message
    );
    c.on(Event::Reference {
        primitive: 0,
        status: Some(MotionStatus::Done),
    });
    assert!(c.sent.is_empty());
    let r = c.command("demo start d1 --hand /h.csv", start());
    assert_eq!(r.ok, 1, "{}", r.message);
    assert_eq!(
        c.sent[0],
        (
            CommandKind::DemoStart,
            0,
            [0.0; 4],
            "d1 --hand /h.csv".to_string()
        )
    );
    // robot-io has not said so yet (its status still from before): a second
    // start is refused all the same, and dmp run too.
    c.on(Event::Demo(Box::default()));
    let r = c.command("demo start d1 --hand /h.csv", start());
    assert!(r.message.as_str().contains("is under way"), "{}", r.message);
    let r = c.command(
        "dmp run /d/a.json",
        Request::DmpRun {
            file: "/d/a.json".into(),
        },
    );
    assert!(
        r.message.as_str().contains("the arm is in lead-through"),
        "{}",
        r.message
    );
    // robot-io reports it recording; mark and stop are sent.
    let mut d = DemoStatus {
        commands_taken: 1,
        state: DemoState::Recording.code(),
        name: FixedStr::new("d1"),
        rows: 40,
        ..DemoStatus::default()
    };
    c.on(Event::Demo(Box::new(d)));
    assert_eq!(c.core.status().demo.rows, 40, "in the cell status");
    assert_eq!(c.command("demo mark", Request::DemoMark).ok, 1);
    assert_eq!(c.command("demo stop", Request::DemoStop).ok, 1);
    let kinds: Vec<CommandKind> = c.sent.iter().map(|s| s.0).collect();
    assert_eq!(
        kinds,
        [
            CommandKind::DemoStart,
            CommandKind::DemoMark,
            CommandKind::DemoStop
        ]
    );
    // Stop sent: no longer under way, even before robot-io says so; while it
    // stores, a new start is refused.
    let r = c.command("demo mark", Request::DemoMark);
    assert_eq!(r.ok, 0);
    d.commands_taken = 3;
    d.state = DemoState::Storing.code();
    c.on(Event::Demo(Box::new(d)));
    let r = c.command("demo start d1 --hand /h.csv", start());
    assert!(
        r.message.as_str().contains("still being stored"),
        "{}",
        r.message
    );
    d.state = DemoState::Stored.code();
    d.result = FixedStr::new("/lib/d1");
    c.on(Event::Demo(Box::new(d)));
    let r = c.command("demo stop", Request::DemoStop);
    assert!(
        r.message
            .as_str()
            .contains("(the last one, 'd1', stored: /lib/d1)"),
        "{}",
        r.message
    );
}

#[test]
fn record_commands_are_checked_and_a_recording_the_logger_died_in_ends_failed() {
    use shared_types::{Recording, RecordingState, RecordingStatus};
    let start = |name: &str| Request::RecordStart {
        name: name.into(),
        file: format!("/rec/{name}.mcap"),
    };
    let mut c = Cell::new();
    c.start();
    // Nothing under way: a stop is refused.
    let r = c.command("record stop", Request::RecordStop);
    assert_eq!(r.ok, 0);
    assert_eq!(
        r.message.as_str(),
        "no recording is under way; start one: record start [NAME]"
    );
    let r = c.command("record start r1", start("r1"));
    assert_eq!(r.ok, 1, "{}", r.message);
    assert!(
        r.message
            .as_str()
            .starts_with("recording 'r1' to /rec/r1.mcap (written as /rec/r1.mcap.part"),
        "{}",
        r.message
    );
    assert_eq!(
        c.sent[0],
        (CommandKind::RecordStart, 0, [0.0; 4], "r1".to_string())
    );
    // The logger has not said so yet: a second start is refused all the same.
    c.on(Event::Recordings(Box::default()));
    let r = c.command("record start r2", start("r2"));
    assert_eq!(r.ok, 0);
    assert!(
        r.message
            .as_str()
            .starts_with("recording 'r1' is under way"),
        "{}",
        r.message
    );
    // The logger reports it: listed in the status.
    let mut s = RecordingStatus {
        commands_taken: 1,
        ..RecordingStatus::default()
    };
    s.push(Recording {
        name: FixedStr::new("r1"),
        file: FixedStr::new("/rec/r1.mcap.part"),
        state: RecordingState::Recording.code(),
        parts: 1,
        messages: 250,
        bytes: 9000,
        ..Recording::default()
    });
    c.on(Event::Recordings(Box::new(s)));
    let listed = c.core.status().recordings;
    assert_eq!(listed.list().len(), 1);
    assert_eq!(listed.list()[0].messages, 250);
    let r = c.command("record start r2", start("r2"));
    assert!(
        r.message
            .as_str()
            .contains("(/rec/r1.mcap.part, 250 messages, recording)"),
        "{}",
        r.message
    );
    // Stop: sent, and no longer under way before the logger says so.
    let r = c.command("record stop", Request::RecordStop);
    assert_eq!(r.ok, 1, "{}", r.message);
    assert_eq!(c.sent[1].0, CommandKind::RecordStop);
    let r = c.command("record stop", Request::RecordStop);
    assert_eq!(r.ok, 0);
    assert!(
        r.message.as_str().starts_with(
            "no recording is under way (the last one, 'r1', recording: /rec/r1.mcap.part)"
        ),
        "{}",
        r.message
    );
    s.commands_taken = 2;
    let e = s.get_mut("r1").unwrap();
    e.state = RecordingState::Done.code();
    e.file = FixedStr::new("/rec/r1.mcap");
    c.on(Event::Recordings(Box::new(s)));
    // A second recording; the logger is killed while writing it.
    assert_eq!(c.command("record start r2", start("r2")).ok, 1);
    s.commands_taken = 3;
    s.push(Recording {
        name: FixedStr::new("r2"),
        file: FixedStr::new("/rec/r2.mcap.part"),
        state: RecordingState::Recording.code(),
        ..Recording::default()
    });
    c.on(Event::Recordings(Box::new(s)));
    let pid = c.pid("logger");
    c.exit(pid, ExitKind::Signal(libc::SIGKILL));
    let listed = c.core.status().recordings;
    let r2 = listed.list()[1];
    assert_eq!(r2.recording_state(), Some(RecordingState::Failed));
    assert!(
        r2.reason
            .as_str()
            .starts_with("the logger exited while recording (killed by signal 9")
            && r2
                .reason
                .as_str()
                .contains("/rec/r2.mcap.part holds it up to its last checkpoint"),
        "{}",
        r2.reason
    );
    assert_eq!(
        listed.list()[0].recording_state(),
        Some(RecordingState::Done)
    );
    // Its last sample, read late, does not bring it back; a new start waits
    // for the logger to run again.
    c.on(Event::Recordings(Box::new(s)));
    assert_eq!(
        c.core.status().recordings.list()[1].recording_state(),
        Some(RecordingState::Failed)
    );
    let r = c.command("record start r3", start("r3"));
    assert_eq!(r.ok, 0);
    assert!(
        r.message.as_str().contains("a recording needs it running"),
        "{}",
        r.message
    );
    // The new logger counts its commands from 0, and lists only its own.
    c.run(3000);
    assert_eq!(c.state("logger"), SupervisedState::Running);
    c.on(Event::Recordings(Box::default()));
    assert_eq!(c.command("record start r3", start("r3")).ok, 1);
    let mut fresh = RecordingStatus {
        commands_taken: 1,
        ..RecordingStatus::default()
    };
    fresh.push(Recording {
        name: FixedStr::new("r3"),
        state: RecordingState::Recording.code(),
        ..Recording::default()
    });
    c.on(Event::Recordings(Box::new(fresh)));
    let names: Vec<String> = c
        .core
        .status()
        .recordings
        .list()
        .iter()
        .map(|r| r.name.to_string())
        .collect();
    assert_eq!(names, ["r1", "r2", "r3"]);
    assert!(
        c.command("record start r4", start("r4"))
            .message
            .as_str()
            .starts_with("recording 'r3' is under way")
    );
}
