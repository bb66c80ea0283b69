//! The robot backend seam (notes §36) with a fake backend: the lifecycle,
//! the gate, the safe stop and the cycle statistics work against the trait,
//! not against the simulated arm; a robot-clocked backend's read that times
//! out is a miss.

use std::collections::VecDeque;

use robot_io::backend::{
    BackendCounters, BackendError, BackendMode, ClockSource, Command, Hardware, JointLimits,
    Lifecycle, Read, RobotBackend, TransitionError,
};
use robot_io::core::RobotCore;
use robot_io::cycle_stats::{CycleStatsCollector, Judged};
use robot_io::gate::Outcome;
use robot_io::pace::{Pace, Tick};
use runtime::CellConfig;
use shared_types::{CellMode, Joints, MAX_JOINTS, RobotMode};

const DT: f64 = 0.004;
const PERIOD: u64 = 4_000_000;

/// What the fake's next read does.
#[derive(Debug, Clone, Copy)]
enum Next {
    /// A state arrives this late after it was due (ns).
    Arrive(u64),
    /// Nothing by the deadline.
    Silent,
}

/// A fake robot: a noise-free double integrator behind the trait, whose
/// mode, clock and reads the test sets, and which records every callback.
struct Fake {
    clock: ClockSource,
    limits: JointLimits,
    q: Joints,
    qd: Joints,
    tau: Joints,
    t: f64,
    mode: BackendMode,
    reads: VecDeque<Next>,
    writes: Vec<Command>,
    calls: Vec<&'static str>,
    fail_configure: bool,
    counters: BackendCounters,
}

impl Fake {
    fn new(clock: ClockSource) -> Self {
        Self {
            clock,
            limits: JointLimits {
                n: 2,
                max_velocity: [1.0; MAX_JOINTS],
                max_acceleration: [10.0; MAX_JOINTS],
                position_min: [-10.0; MAX_JOINTS],
                position_max: [10.0; MAX_JOINTS],
            },
            q: [0.0; MAX_JOINTS],
            qd: [0.0; MAX_JOINTS],
            tau: [0.0; MAX_JOINTS],
            t: 0.0,
            mode: BackendMode::Ready,
            reads: VecDeque::new(),
            writes: Vec::new(),
            calls: Vec::new(),
            fail_configure: false,
            counters: BackendCounters::default(),
        }
    }
}

impl RobotBackend for Fake {
    fn name(&self) -> &'static str {
        "fake"
    }
    fn clock(&self) -> ClockSource {
        self.clock
    }
    fn on_configure(&mut self) -> Result<(), BackendError> {
        self.calls.push("configure");
        if self.fail_configure {
            return Err(BackendError("port 6510 is taken".into()));
        }
        Ok(())
    }
    fn on_activate(&mut self) -> Result<(), BackendError> {
        self.calls.push("activate");
        Ok(())
    }
    fn on_deactivate(&mut self) -> Result<(), BackendError> {
        self.calls.push("deactivate");
        Ok(())
    }
    fn on_error(&mut self) {
        self.calls.push("error");
    }
    fn read(&mut self, deadline_ns: u64) -> Read {
        self.calls.push("read");
        match self.reads.pop_front() {
            // `deadline_ns` is the due time plus half a period (Pace's grace).
            Some(Next::Arrive(late)) => {
                self.counters.received += 1;
                Read::State {
                    rx_ns: deadline_ns - PERIOD / 2 + late,
                }
            }
            Some(Next::Silent) => Read::Timeout,
            None if self.clock == ClockSource::Timer => Read::State { rx_ns: 0 },
            None => Read::Timeout,
        }
    }
    fn write(&mut self, cmd: &Command) {
        self.writes.push(*cmd);
        if cmd.stand {
            return;
        }
        for j in 0..self.limits.n {
            self.q[j] += self.qd[j] * cmd.dt + 0.5 * cmd.qdd[j] * cmd.dt * cmd.dt;
            self.qd[j] += cmd.qdd[j] * cmd.dt;
        }
        self.t += cmd.dt;
    }
    fn mode(&self) -> BackendMode {
        self.mode
    }
    fn counters(&self) -> BackendCounters {
        self.counters
    }
    fn limits(&self) -> &JointLimits {
        &self.limits
    }
    fn q(&self) -> Joints {
        self.q
    }
    fn qd(&self) -> Joints {
        self.qd
    }
    fn tau(&self) -> &Joints {
        &self.tau
    }
    fn time(&self) -> f64 {
        self.t
    }
    fn true_q(&self) -> &Joints {
        &self.q
    }
    fn true_qd(&self) -> &Joints {
        &self.qd
    }
}

fn config() -> CellConfig {
    CellConfig::parse(
        "[cell]\nhold_cycles = 5\n[robot]\njoints = 2\nmax_velocity = [1.0]\nmax_acceleration = [10.0]\n[processes.a]\nbinary = \"a\"\n",
        "t.toml",
    )
    .unwrap()
}

fn accel(a: f64) -> Outcome {
    let mut q = [0.0; MAX_JOINTS];
    q[0] = a;
    q[1] = -a;
    Outcome::Command(q)
}

/// One cycle as robot-io runs it: state, outcome, statistics, gate.
fn cycle(
    robot: &mut RobotCore<Fake>,
    stats: &mut CycleStatsCollector,
    outcome: Outcome,
) -> (RobotMode, Judged) {
    let state = robot.begin_cycle(CellMode::Running);
    let judged = stats.judge(robot.path_runs(CellMode::Running), &outcome);
    robot.end_cycle(outcome, CellMode::Running);
    (state.robot_mode().expect("a known mode"), judged)
}

#[test]
fn the_lifecycle_runs_in_its_order_and_refuses_any_other() {
    let mut hw = Hardware::new(Fake::new(ClockSource::Timer));
    assert_eq!(hw.state(), Lifecycle::Unconfigured);
    // Not configured: no activation, no read, no write, no path.
    assert_eq!(
        hw.activate(),
        Err(TransitionError::NotFrom {
            transition: "activate",
            state: Lifecycle::Unconfigured
        })
    );
    assert_eq!(hw.read(0), Read::Timeout);
    hw.write(&Command {
        qdd: [1.0; MAX_JOINTS],
        dt: DT,
        mode: RobotMode::Running,
        stand: false,
    });
    assert!(hw.backend().writes.is_empty());
    assert!(!hw.path_runs());
    // configure → inactive: read and written, the path does not run.
    hw.configure().unwrap();
    assert_eq!(hw.state(), Lifecycle::Inactive);
    assert!(!hw.path_runs());
    assert_eq!(
        hw.deactivate().unwrap_err().to_string(),
        "cannot deactivate a backend that is inactive"
    );
    // activate → active: the path runs while the robot is ready.
    hw.activate().unwrap();
    assert_eq!(hw.state(), Lifecycle::Active);
    assert!(hw.path_runs());
    hw.backend_mut().mode = BackendMode::MotorsOff;
    assert!(!hw.path_runs(), "motors off: active, but no path");
    hw.backend_mut().mode = BackendMode::Ready;
    assert_eq!(hw.read(0), Read::State { rx_ns: 0 });
    hw.deactivate().unwrap();
    assert_eq!(hw.state(), Lifecycle::Inactive);
    assert!(!hw.path_runs());
    assert_eq!(
        hw.backend().calls,
        ["configure", "activate", "read", "deactivate"]
    );
    // A backend reporting a fault on a read: error, once.
    hw.activate().unwrap();
    hw.backend_mut().mode = BackendMode::Fault;
    hw.read(0);
    hw.read(0);
    assert_eq!(hw.state(), Lifecycle::Error);
    assert_eq!(hw.errors(), 1);
    assert_eq!(
        hw.backend().calls.iter().filter(|c| **c == "error").count(),
        1
    );
    assert!(hw.activate().is_err(), "error is left only by configuring");
    hw.backend_mut().mode = BackendMode::Ready;
    hw.configure().unwrap();
    hw.activate().unwrap();
    assert!(hw.path_runs());
    // A failing callback is an error too, with the backend's reason.
    let mut broken = Fake::new(ClockSource::Robot);
    broken.fail_configure = true;
    let mut hw = Hardware::new(broken);
    assert_eq!(
        hw.configure().unwrap_err().to_string(),
        "configure failed: port 6510 is taken"
    );
    assert_eq!(hw.state(), Lifecycle::Error);
}

#[test]
fn motors_off_mid_run_stops_the_path_without_misses_and_it_resumes() {
    let mut robot = RobotCore::new(&config(), Fake::new(ClockSource::Timer)).unwrap();
    assert!(
        !robot.path_runs(CellMode::Running),
        "inactive until activated"
    );
    robot.activate().unwrap();
    let mut stats = CycleStatsCollector::new(PERIOD, 1_000_000);
    for _ in 0..50 {
        assert_eq!(
            cycle(&mut robot, &mut stats, accel(10.0)),
            (RobotMode::Running, Judged::Answered)
        );
    }
    let speed = robot.arm().qd()[0];
    assert!((speed - 1.0).abs() < 1e-9, "at the velocity limit: {speed}");
    // The robot's motors go off: the path stops (a safe stop, braked within
    // the limit), commands are not expected, so no miss is counted.
    robot.arm_mut().mode = BackendMode::MotorsOff;
    assert!(!robot.path_runs(CellMode::Running));
    let mut braked = 0;
    loop {
        let before = robot.arm().qd()[0];
        let (mode, judged) = cycle(&mut robot, &mut stats, Outcome::Missing);
        assert_eq!(judged, Judged::NotExpected);
        let a = robot.arm().writes.last().unwrap().qdd[0];
        assert!((-10.0..=0.0).contains(&a), "a brake within the limit: {a}");
        assert!(robot.arm().qd()[0] <= before + 1e-12);
        braked += 1;
        if robot.gate().mode() == RobotMode::Stopped {
            break;
        }
        assert_eq!(robot.gate().mode(), RobotMode::SafeStopping, "{mode}");
        assert!(braked < 100, "never stopped");
    }
    // 1 rad/s at 10 rad/s²: 25 cycles.
    assert_eq!(braked, 25);
    assert!(robot.at_rest());
    assert_eq!(robot.gate().safe_stops(), 1);
    // Commands that still come are ignored while the motors are off.
    let (mode, judged) = cycle(&mut robot, &mut stats, accel(10.0));
    assert_eq!((mode, judged), (RobotMode::Stopped, Judged::NotExpected));
    assert_eq!(robot.arm().qd()[0], 0.0);
    // Motors on: the path resumes from the first command.
    robot.arm_mut().mode = BackendMode::Ready;
    let (_, judged) = cycle(&mut robot, &mut stats, accel(10.0));
    assert_eq!(judged, Judged::Answered);
    assert_eq!(robot.gate().mode(), RobotMode::Running);
    assert!(robot.arm().qd()[0] > 0.0);
    let s = stats.snapshot(0, robot.gate().safe_stops());
    assert_eq!((s.misses, s.running_cycles), (0, 51));
}

#[test]
fn a_backend_fault_is_a_safe_stop_and_recovers_only_at_rest() {
    let mut robot = RobotCore::new(&config(), Fake::new(ClockSource::Timer)).unwrap();
    robot.activate().unwrap();
    let mut stats = CycleStatsCollector::new(PERIOD, 1_000_000);
    for _ in 0..30 {
        robot.read(0);
        cycle(&mut robot, &mut stats, accel(10.0));
    }
    robot.arm_mut().mode = BackendMode::Fault;
    robot.read(0);
    assert_eq!(robot.lifecycle(), Lifecycle::Error);
    assert_eq!(robot.arm().calls.last(), Some(&"error"));
    // Error: the gate brakes, whatever comes.
    robot.arm_mut().mode = BackendMode::Ready;
    assert!(!robot.path_runs(CellMode::Running));
    let (_, judged) = cycle(&mut robot, &mut stats, accel(10.0));
    assert_eq!(judged, Judged::NotExpected);
    assert_eq!(robot.gate().mode(), RobotMode::SafeStopping);
    assert!(robot.arm().writes.last().unwrap().qdd[0] < 0.0);
    assert!(robot.recover().is_err(), "not while the arm moves");
    while !robot.at_rest() {
        cycle(&mut robot, &mut stats, accel(10.0));
    }
    robot.recover().unwrap();
    assert_eq!(robot.lifecycle(), Lifecycle::Active);
    cycle(&mut robot, &mut stats, accel(10.0));
    assert_eq!(robot.gate().mode(), RobotMode::Running);
    assert_eq!(robot.gate().safe_stops(), 1);
}

#[test]
fn on_a_robot_clock_a_read_that_times_out_is_a_miss_and_a_late_message_an_overrun() {
    let mut fake = Fake::new(ClockSource::Robot);
    // On time, 0.3 ms late, silent, 1.5 ms late (an overrun), on time.
    fake.reads = [
        Next::Arrive(0),
        Next::Arrive(300_000),
        Next::Silent,
        Next::Arrive(1_500_000),
        Next::Arrive(0),
    ]
    .into();
    let mut robot = RobotCore::new(&config(), fake).unwrap();
    robot.activate().unwrap();
    let mut stats = CycleStatsCollector::new(PERIOD, 1_000_000);
    let mut pace = Pace::new(robot.clock(), PERIOD, false, 1_000_000_000);
    let mut fresh_seen = Vec::new();
    let mut judged = Vec::new();
    let mut dues = Vec::new();
    for _ in 0..5 {
        dues.push(pace.due_ns());
        let Tick::Cycle {
            fresh,
            wake_ns,
            window,
            ..
        } = pace.next(&mut robot, &mut stats)
        else {
            panic!("not interrupted");
        };
        fresh_seen.push(fresh);
        if fresh {
            assert_eq!(window.0, dues[dues.len() - 1]);
            assert!(wake_ns >= window.0);
        } else {
            assert_eq!(window.1 - window.0, PERIOD / 2, "the read's grace");
        }
        // No state: nothing to answer, the command is missing.
        let outcome = if fresh { accel(1.0) } else { Outcome::Missing };
        let state = robot.begin_cycle(CellMode::Running);
        judged.push(stats.judge(robot.path_runs(CellMode::Running), &outcome));
        robot.end_cycle(outcome, CellMode::Running);
        assert_eq!(state.n_joints, 2);
    }
    assert_eq!(fresh_seen, [true, true, false, true, true]);
    assert_eq!(
        judged,
        [
            Judged::Answered,
            Judged::Answered,
            Judged::Miss,
            Judged::Answered,
            Judged::Answered
        ]
    );
    // The robot sets the pace: each message is due a period after the last
    // one came (0.3 ms late moves the next due by as much); a silent period
    // moves it by one period.
    assert_eq!(dues[1] - dues[0], PERIOD);
    assert_eq!(dues[2] - dues[1], PERIOD + 300_000);
    assert_eq!(dues[3] - dues[2], PERIOD);
    assert_eq!(dues[4] - dues[3], PERIOD + 1_500_000);
    let s = stats.snapshot(0, 0);
    assert_eq!(s.cycles, 5);
    assert_eq!(s.misses, 1, "the silent period");
    assert_eq!(stats.read_timeouts(), 1);
    assert_eq!(s.overruns, 1, "the message 1.5 ms late");
    assert_eq!(s.overrun_max_ns, 1_500_000);
    // One hold, not a safe stop: the gate holds a single missing command.
    assert_eq!(robot.gate().safe_stops(), 0);
    assert_eq!(robot.gate().mode(), RobotMode::Running);
}

#[test]
fn a_silent_robot_clock_holds_then_safe_stops_and_counts_every_period() {
    let mut fake = Fake::new(ClockSource::Robot);
    fake.reads = std::iter::repeat_n(Next::Arrive(0), 30).collect();
    let mut robot = RobotCore::new(&config(), fake).unwrap();
    robot.activate().unwrap();
    let mut stats = CycleStatsCollector::new(PERIOD, 1_000_000);
    let mut pace = Pace::new(robot.clock(), PERIOD, false, 1_000_000_000);
    let mut modes = Vec::new();
    for _ in 0..60 {
        let Tick::Cycle { fresh, .. } = pace.next(&mut robot, &mut stats) else {
            panic!()
        };
        let outcome = if fresh { accel(10.0) } else { Outcome::Missing };
        robot.begin_cycle(CellMode::Running);
        stats.judge(robot.path_runs(CellMode::Running), &outcome);
        robot.end_cycle(outcome, CellMode::Running);
        modes.push(robot.gate().mode());
    }
    // 30 messages, then silence: held for hold_cycles (5), then braked.
    assert!(modes[..30].iter().all(|m| *m == RobotMode::Running));
    assert!(modes[30..35].iter().all(|m| *m == RobotMode::Holding));
    assert_eq!(modes[35], RobotMode::SafeStopping);
    assert_eq!(robot.gate().safe_stops(), 1);
    let s = stats.snapshot(0, 1);
    assert_eq!((s.cycles, s.misses, s.overruns), (60, 30, 0));
}
