//! The simulated EGM controller and the cell PC's endpoint over real UDP on
//! loopback: a tiny sensor loop answers each `EgmRobot` with an `EgmSensor`
//! that steps the joint target; the controller's reported position follows
//! within the servo model's bound, and every injected fault shows in the
//! receiving side's link counters.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::Sender;
use std::thread::JoinHandle;
use std::time::Duration;

use egm::controller::{Control, ServoParams, StopReason};
use egm::faults::FaultSchedule;
use egm::link::{Health, LinkConfig, LinkCounters, PeerFilter};
use egm::mapping::{AxisMap, ControllerMode, SeventhAxis};
use egm::sensor::{Endpoint, EndpointConfig, Received};
use egm::sim_robot::{Options, Report, SimError, SimRobot};
use runtime::clock::monotonic_ns;
use shared_types::{Joints, MAX_JOINTS};

const MS: u64 = 1_000_000;

/// What a sensor loop saw: the applied states and the link's health, each
/// with its time (s since the loop started).
type Run = (Vec<(f64, Received)>, Vec<(f64, Health)>);

struct Rig {
    ep: Endpoint,
    robot: Option<JoinHandle<Result<Report, SimError>>>,
    stop: Arc<AtomicBool>,
    controls: Sender<Control>,
    foreign: SocketAddr,
}

impl Rig {
    fn new(joints: usize, silence_ms: u64, set: impl FnOnce(&mut Options)) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let sensor = sock.local_addr().unwrap();
        let mut o = Options::new(sensor);
        o.bind = "127.0.0.1:0".parse().unwrap();
        o.joints = joints;
        o.duration = Some(Duration::from_secs(30)); // a bound; the test stops it sooner
        set(&mut o);
        let robot = SimRobot::bind(o).unwrap();
        let robot_addr = robot.local_addr().unwrap();
        let foreign = robot.foreign_addr().unwrap();
        assert_ne!(robot_addr, foreign);
        let stop = robot.stopper();
        let controls = robot.controls();
        let ep = Endpoint::from_socket(
            sock,
            EndpointConfig {
                bind: sensor,
                link: LinkConfig {
                    peer: PeerFilter::Addr(robot_addr),
                    silence_timeout_ns: silence_ms * MS,
                },
                axes: AxisMap::new(joints, SeventhAxis::Rotational).unwrap(),
                max_gap_us: 200_000,
            },
        )
        .unwrap();
        let robot = std::thread::spawn(move || robot.run());
        Self {
            ep,
            robot: Some(robot),
            stop,
            controls,
            foreign,
        }
    }

    /// Runs the sensor loop for `secs`: every applied state is recorded and
    /// answered with `target(t since start, state)` when it gives one; the
    /// link's health is polled every cycle (and on every 10 ms without a
    /// datagram).
    fn run(&mut self, secs: f64, mut target: impl FnMut(f64, &Received) -> Option<Joints>) -> Run {
        let t0 = monotonic_ns();
        let end = t0 + (secs * 1e9) as u64;
        let mut got = Vec::new();
        let mut health = Vec::new();
        loop {
            let now = monotonic_ns();
            if now >= end {
                break;
            }
            let r = self.ep.wait_state((now + 10 * MS).min(end)).unwrap();
            let now = monotonic_ns();
            let t = (now - t0) as f64 * 1e-9;
            health.push((t, self.ep.health(now)));
            if let Some(r) = r {
                if let Some(q) = target(t, &r) {
                    self.ep.answer(&q, None).unwrap();
                }
                got.push((t, r));
            }
        }
        (got, health)
    }

    fn finish(mut self) -> (Report, LinkCounters) {
        self.stop.store(true, Ordering::Relaxed);
        let report = self.robot.take().unwrap().join().unwrap().unwrap();
        (report, self.ep.counters())
    }
}

/// The target of the step test: every 250 ms all joints step by 2 degrees.
fn step_target(t: f64) -> (f64, usize) {
    let i = (t / 0.25) as usize;
    ((i as f64 * 2.0).to_radians(), i)
}

fn joints_all(v: f64, n: usize) -> Joints {
    let mut q = [0.0; MAX_JOINTS];
    q[..n].fill(v);
    q
}

#[test]
fn the_controller_follows_stepped_targets_within_the_servo_bound() {
    let n = 7;
    let mut rig = Rig::new(n, 100, |o| o.seqno_start = u32::MAX - 200);
    let servo = ServoParams::default();
    let alpha = servo.alpha();
    let d = servo.delay_cycles;
    // per step: the seqno of the state whose answer first carried it
    let mut first_answer_seqno: Vec<u32> = Vec::new();
    let (got, _) = rig.run(2.1, |t, r| {
        let (q, i) = step_target(t);
        if first_answer_seqno.len() <= i {
            first_answer_seqno.push(r.feedback.seqno.unwrap());
        }
        Some(joints_all(q, n))
    });
    let (report, c) = rig.finish();
    let step = 2.0f64.to_radians();
    let cap = (servo.max_speed_deg_s * 0.004).to_radians();
    // (a) the servo law, exactly, between successive states (the planned
    // position of a message is the target its cycle followed)
    let mut checked = 0;
    for w in got.windows(2) {
        let (p, f) = (&w[0].1.feedback, &w[1].1.feedback);
        if f.seqno.unwrap() != p.seqno.unwrap().wrapping_add(1) {
            // states queued while this loop was busy: the endpoint hands
            // out the newest only
            assert!(w[1].1.superseded > 0, "a gap without a reason");
            continue;
        }
        let r = f.planned.expect("planned joints");
        for j in 0..n {
            let want = p.q[j] + (alpha * (r[j] - p.q[j])).clamp(-cap, cap);
            assert!(
                (f.q[j] - want).abs() < 1e-9,
                "seqno {:?}, joint {j}: {} vs the model's {want}",
                f.seqno,
                f.q[j]
            );
        }
        checked += 1;
    }
    assert!(checked > 250, "{checked} cycles checked");
    // (b) what the servo followed: a target the sensor sent, answered at
    // least d + 1 states before (the transport delay), reached within
    // 25 cycles of slack for the answer's way and the scheduler
    for (_, r) in &got {
        let f = &r.feedback;
        let s = f.seqno.unwrap();
        let pl = f.planned.unwrap()[0];
        let i = (pl / step).round() as usize;
        assert!(
            (pl - i as f64 * step).abs() < 1e-12,
            "planned {pl} is no target"
        );
        if i > 0 {
            let a = first_answer_seqno[i];
            let behind = s.wrapping_sub(a);
            assert!(
                behind < 1 << 31 && behind > d,
                "seqno {s} follows step {i} answered at {a}: sooner than the delay"
            );
        }
        if let Some(&a) = first_answer_seqno.get(i + 1) {
            let late = s.wrapping_sub(a);
            assert!(
                late >= 1 << 31 || late <= d + 1 + 25,
                "seqno {s} still follows step {i}, step {} was answered at {a}",
                i + 1
            );
        }
        assert!(f.status.path_may_run);
        assert_eq!(f.status.mode, ControllerMode::Running);
        for j in 0..n {
            assert!(
                f.q[j] <= pl + 1e-9 && f.q[j] >= -1e-9,
                "monotone, no overshoot"
            );
        }
    }
    // (c) the last plateau (8 steps, from 2.0 s) is reached within the lag's bound
    let last = got.last().unwrap().1.feedback.q[0];
    assert!((last - 8.0 * step).abs() < 0.05 * step, "{last}");
    // nothing went wrong on the link, across the seqno wrap
    assert_eq!(
        (c.lost, c.duplicated, c.reordered, c.malformed, c.foreign),
        (0, 0, 0, 0, 0),
        "{c:?}"
    );
    assert!(c.applied >= 500, "{c:?}");
    assert!(first_answer_seqno[0] > u32::MAX - 201);
    assert!(
        got.last().unwrap().1.feedback.seqno.unwrap() < 400,
        "wrapped"
    );
    assert_eq!(report.status.counters.comm_timeouts, 0);
    assert!(report.status.counters.answers >= 500);
}

#[test]
fn each_injected_fault_shows_in_the_link_counters() {
    let faults =
        "drop@#100+3, dup@#200, reorder@#300..#302, corrupt@#400, delay=10ms@#450, foreign@#500";
    let mut rig = Rig::new(6, 100, |o| o.faults = FaultSchedule::parse(faults).unwrap());
    let (got, health) = rig.run(2.4, |_, r| Some(r.feedback.q));
    let (report, c) = rig.finish();
    let applied: Vec<u32> = got.iter().map(|(_, r)| r.feedback.seqno.unwrap()).collect();
    // applied strictly in order, never a late one
    assert!(applied.windows(2).all(|w| w[1] > w[0]), "out of order");
    for s in [100, 101, 102] {
        assert!(!applied.contains(&s), "dropped {s} applied");
    }
    assert_eq!(applied.iter().filter(|&&s| s == 200).count(), 1);
    assert!(
        !applied.contains(&300),
        "the late half of the swapped pair was applied"
    );
    assert!(!applied.contains(&400), "the corrupted one");
    assert!(
        !applied.contains(&450),
        "the delayed one arrives after 451 and 452"
    );
    // 3 dropped + the corrupted one never arrives intact
    assert_eq!(c.lost, 4, "{c:?}");
    assert_eq!(c.duplicated, 1, "{c:?}");
    assert_eq!(c.reordered, 2, "swapped pair + delayed: {c:?}");
    assert_eq!(c.malformed, 1, "{c:?}");
    assert_eq!(c.foreign, 1, "{c:?}");
    assert_eq!(c.silences, 0);
    assert!(health.iter().all(|(_, h)| *h == Health::Ok));
    let k = report.status.counters;
    assert_eq!(
        (
            k.dropped,
            k.duplicated,
            k.reordered,
            k.corrupted,
            k.delayed,
            k.foreign
        ),
        (3, 1, 1, 1, 1, 1)
    );
    // every datagram is accounted for once
    assert_eq!(
        c.received,
        c.applied + c.foreign + c.malformed + c.duplicated + c.reordered
    );
    assert!(rig_foreign_differs(&got));
}

/// The foreign copy never reached the state: no state repeats a seqno.
fn rig_foreign_differs(got: &[(f64, Received)]) -> bool {
    let mut s: Vec<u32> = got.iter().map(|(_, r)| r.feedback.seqno.unwrap()).collect();
    let n = s.len();
    s.dedup();
    s.len() == n
}

#[test]
fn a_silent_robot_is_a_silence_fault_on_the_receiving_side() {
    // the robot sends nothing from 1 s to 1.3 s (messages 250..325); the
    // link's timeout is 100 ms
    let mut rig = Rig::new(6, 100, |o| {
        o.faults = FaultSchedule::parse("drop@1s..1.3s").unwrap()
    });
    let (got, health) = rig.run(2.0, |_, r| Some(r.feedback.q));
    let (_, c) = rig.finish();
    let rx = |seqno: u32| {
        got.iter()
            .find(|(_, r)| r.feedback.seqno == Some(seqno))
            .map(|(t, _)| *t)
    };
    // the first state after the gap (never superseded: nothing queues
    // before it); the last before it may have been, so the newest before
    let after = rx(325).expect("state 325");
    let before = got
        .iter()
        .filter(|(_, r)| r.feedback.seqno.unwrap() < 250)
        .map(|(t, _)| *t)
        .fold(0.0, f64::max);
    assert!(
        got.iter()
            .all(|(_, r)| !(250..325).contains(&r.feedback.seqno.unwrap()))
    );
    let silent: Vec<(f64, u64)> = health
        .iter()
        .filter_map(|(t, h)| match h {
            Health::Silent { for_ns } => Some((*t, *for_ns)),
            Health::Ok => None,
        })
        .collect();
    assert!(!silent.is_empty(), "no silence reported");
    for &(t, for_ns) in &silent {
        // never before the timeout, only inside the gap
        assert!(for_ns > 100 * MS);
        assert!(
            t > before + 0.1 && t <= after,
            "silent at {t} s, gap {before}..{after}"
        );
    }
    assert_eq!(c.silences, 1, "{c:?}");
    assert_eq!(c.resyncs, 1, "the first datagram after the silence resyncs");
    assert_eq!(c.lost, 0, "a resync is not a gap: {c:?}");
    assert!(
        got.iter()
            .any(|(_, r)| r.resync && r.feedback.seqno == Some(325))
    );
    assert!(
        got.last().unwrap().1.feedback.seqno.unwrap() > 450,
        "states again after the silence"
    );
}

#[test]
fn motors_off_stops_the_path_and_on_resumes_it() {
    let n = 1;
    let mut rig = Rig::new(n, 100, |o| {
        o.faults = FaultSchedule::parse("motors-off@0.6s..1.2s").unwrap()
    });
    let (got, _) = rig.run(2.0, |t, _| Some(joints_all(step_target(t).0, n)));
    let (report, c) = rig.finish();
    let off: Vec<&Received> = got
        .iter()
        .filter(|(_, r)| r.feedback.status.mode == ControllerMode::MotorsOff)
        .map(|(_, r)| r)
        .collect();
    // 0.6 s of motors off: the messages 150..300, and only those
    assert!(!off.is_empty());
    for (_, r) in &got {
        let s = r.feedback.seqno.unwrap();
        let is_off = r.feedback.status.mode == ControllerMode::MotorsOff;
        assert_eq!(is_off, (150..300).contains(&s), "seqno {s}");
    }
    assert!(off.iter().all(|r| !r.feedback.status.path_may_run));
    // the arm stands still while the targets step on
    let q_off = off[0].feedback.q[0];
    assert!(off.iter().all(|r| r.feedback.q[0] == q_off));
    // after motors on: running again, following (at 2 s the target is 14 deg)
    let after = &got.last().unwrap().1.feedback;
    assert_eq!(after.status.mode, ControllerMode::Running);
    assert!(after.status.path_may_run);
    assert!(
        after.q[0] > q_off + 4.0f64.to_radians(),
        "{} vs {q_off}",
        after.q[0]
    );
    assert_eq!(report.status.counters.motors_off, 1);
    assert_eq!((c.lost, c.malformed), (0, 0));
}

#[test]
fn answers_stopping_ends_egm_with_the_controllers_timeout() {
    let n = 6;
    let mut rig = Rig::new(n, 100, |o| o.comm_timeout = Duration::from_millis(200));
    let mut last_answered = None;
    let (got, health) = rig.run(1.2, |t, r| {
        let q = (t < 0.5).then(|| joints_all(step_target(t + 0.25).0, n));
        if q.is_some() {
            last_answered = r.feedback.seqno;
        }
        q
    });
    let a = last_answered.unwrap();
    // the controller keeps sending: the receiving side is never silent
    assert!(health.iter().all(|(_, h)| *h == Health::Ok));
    let err: Vec<&(f64, Received)> = got
        .iter()
        .filter(|(_, r)| r.feedback.status.mode == ControllerMode::Error)
        .collect();
    assert!(!err.is_empty(), "no EGM error seen");
    // the last answer reached the controller after message a was sent:
    // the timeout (200 ms = 50 cycles) cannot end EGM before a + 50; 25
    // cycles of slack for the answer's way and the scheduler
    let e = err[0].1.feedback.seqno.unwrap();
    assert!(
        e > a + 50 && e <= a + 51 + 25,
        "EGM error at message {e}, last answer to {a}"
    );
    assert!(got.iter().all(|(_, r)| {
        let s = r.feedback.seqno.unwrap();
        (r.feedback.status.mode == ControllerMode::Error) == (s >= e)
    }));
    assert!(err.iter().all(|(_, r)| !r.feedback.status.path_may_run));
    // the arm stopped: every position after the error is the same
    let q = err[0].1.feedback.q;
    assert!(err.iter().all(|(_, r)| r.feedback.q == q));
    assert!(q[0] > 1.0f64.to_radians(), "it had moved first");
    // the answers resume: EGM stays in error (a program restart is needed)
    rig.controls.send(Control::Motors(true)).unwrap();
    let (got2, _) = rig.run(0.3, |_, r| Some(r.feedback.q));
    assert!(
        got2.iter()
            .all(|(_, r)| r.feedback.status.mode == ControllerMode::Error)
    );
    rig.controls.send(Control::RestartEgm).unwrap();
    let (got3, _) = rig.run(0.2, |_, r| Some(r.feedback.q));
    assert_eq!(
        got3.last().unwrap().1.feedback.status.mode,
        ControllerMode::Running
    );
    let _ = rig.foreign;
    let (report, _) = rig.finish();
    assert_eq!(report.status.counters.comm_timeouts, 1);
    assert_eq!(report.status.stop_reason, StopReason::None);
}
