//! The cell's motion over ABB EGM against the simulated backend's (issue
//! 11, "the same motion as the simulated backend, within the controller's
//! servo model, 0 misses"): reach7's 7-joint reach and Paper II's held arm,
//! each run on `backend = "sim"` and over loopback EGM against `snapcell
//! egm-robot`, the published `JointState`s (and the DMP's references)
//! compared as numbers.

use std::time::Duration;

use egm::controller::{Controller, ControllerConfig, Deg};
use egm::mapping::{AxisMap, SensorEncoder, SeventhAxis};
use shared_types::services::{JOINT_STATE, MOTION_REFERENCE};
use shared_types::{JointState, MAX_JOINTS, MotionReference, MotionStatus, RobotMode};
use snapcell_e2e::egm_robot::{REACH7_START_DEG, Robot, egm_config, free_udp_port};
use snapcell_e2e::*;
use supervisor::report::RunReport;

const DT: f64 = 0.004;
const REACH7_GOAL: [f64; 7] = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];

/// One run's record.
struct Run {
    states: Vec<JointState>,
    refs: Vec<MotionReference>,
    report: RunReport,
}

/// Runs `config` (text) for `duration` with the recorders on, and checks
/// that it ended well with no unexcused miss.
fn run_cell(tag: &str, config: &str, duration: &str) -> Run {
    let inst = unique_instance(tag);
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let refs = Recorder::<MotionReference>::start(&inst, MOTION_REFERENCE);
    let mut cell = Cell::start(&inst, config, Some(duration));
    cell.wait_running(Duration::from_secs(20));
    assert!(
        cell.wait_exit(Duration::from_secs(60)).success(),
        "{}",
        cell.stderr()
    );
    let (states, refs) = (states.finish(), refs.finish());
    let report = cell.report();
    println!(
        "{tag}: {} cycles ({} running), {} misses ({} unexcused); robot link: {}",
        report.cycles,
        report.running_cycles,
        report.misses,
        report.misses_judged.unexcused,
        serde_json::to_string(&report.robot_link).unwrap()
    );
    cell.assert_no_misses(&report);
    Run {
        states,
        refs,
        report,
    }
}

/// A scenario file's text with its DMP by absolute path.
fn scenario(name: &str) -> String {
    std::fs::read_to_string(repo_file(&format!("config/scenarios/{name}"))).unwrap()
}

fn with_abs_dmp(text: &str, dmp: &str) -> String {
    text.replace(
        &format!("../dmp/{dmp}"),
        repo_file(&format!("config/dmp/{dmp}")).to_str().unwrap(),
    )
}

/// The states in order of `seq`, one per cycle: a state the recorder
/// missed (a test thread polling every 20 ms on a busy machine may) is
/// filled in halfway between its neighbours, and counted.
fn by_seq(states: &[JointState]) -> Vec<JointState> {
    let mut v = states.to_vec();
    v.sort_by_key(|s| s.seq);
    v.dedup_by_key(|s| s.seq);
    let mut out: Vec<JointState> = Vec::with_capacity(v.len());
    let mut filled = 0;
    for s in v {
        while let Some(p) = out.last().copied()
            && p.seq + 1 < s.seq
        {
            let f = 1.0 / (s.seq - p.seq) as f64;
            let mut m = p;
            m.seq += 1;
            for j in 0..MAX_JOINTS {
                m.q[j] += (s.q[j] - p.q[j]) * f;
                m.qd[j] += (s.qd[j] - p.qd[j]) * f;
            }
            out.push(m);
            filled += 1;
        }
        out.push(s);
    }
    assert!(filled < 10, "the recorder missed {filled} states");
    if filled > 0 {
        println!("the recorder missed {filled} state(s): filled in");
    }
    out
}

/// The index of the first state that moved more than `eps` from the first.
fn motion_start(q: &[[f64; MAX_JOINTS]], n: usize, eps: f64) -> usize {
    q.iter()
        .position(|x| (0..n).any(|j| (x[j] - q[0][j]).abs() > eps))
        .expect("the arm moved")
}

/// What the simulated EGM controller's servo model makes of the sim run's
/// motion: the sim arm's states (position and velocity) are the reference
/// robot-io's integrator would answer with for the same commands (both
/// integrate the command semi-implicitly, `qd += a dt; q += qd dt`), the
/// answer to message k being state k + 1; the egm crate's own controller
/// follows it (transport delay, lag, speed feed-forward, cap) and its
/// feedback is the prediction of what the EGM run measures.
fn servo_model(sim: &[[f64; MAX_JOINTS]], simd: &[[f64; MAX_JOINTS]], n: usize) -> Vec<Deg> {
    let ms = 1_000_000u64;
    let mut q0 = [0.0; MAX_JOINTS];
    for j in 0..n {
        q0[j] = sim[0][j].to_degrees();
    }
    let mut c = Controller::new(ControllerConfig {
        n_joints: n,
        q0_deg: q0,
        ..Default::default()
    })
    .unwrap();
    let mut enc = SensorEncoder::new(AxisMap::new(n, SeventhAxis::Rotational).unwrap(), 0);
    let mut out = Vec::new();
    let mut pred = Vec::with_capacity(sim.len());
    for k in 0..sim.len() {
        let t = k as u64 * 4 * ms;
        c.tick(t, &mut out);
        pred.push(c.status().q_deg);
        let next = (k + 1).min(sim.len() - 1);
        let b = enc
            .encode((t / ms) as u32, &sim[next], Some(&simd[next]))
            .unwrap()
            .to_vec();
        c.receive(t + ms, &b);
    }
    pred.iter()
        .map(|d| {
            let mut r = [0.0; MAX_JOINTS];
            for j in 0..n {
                r[j] = d[j].to_radians();
            }
            r
        })
        .collect()
}

/// Seconds from `from` until the first state within `tol` of `goal` on
/// every joint.
fn time_to_goal(q: &[[f64; MAX_JOINTS]], from: usize, goal: &[f64], tol: f64) -> f64 {
    let k = q[from..]
        .iter()
        .position(|x| goal.iter().enumerate().all(|(j, g)| (x[j] - g).abs() < tol))
        .expect("reaches its goal");
    k as f64 * DT
}

#[test]
fn reach7_over_egm_moves_as_the_sim_backend_through_the_servo_model() {
    let n = 7;
    // the simulated backend
    let sim = run_cell(
        "m-sim",
        &with_abs_dmp(&scenario("reach7.toml"), "reach7.json"),
        "6s",
    );
    assert!(sim.report.robot_link.is_none(), "the sim arm has no link");
    // over EGM
    let port = free_udp_port();
    let robot = Robot::start(port, REACH7_START_DEG, &[]);
    let egm = run_cell("m-egm", &egm_config(port), "6s");
    let (_, robot_err) = robot.finish();
    let link = egm.report.robot_link.as_ref().expect("the EGM link");
    assert_eq!(
        (link.lost, link.reordered, link.malformed, link.silences),
        (0, 0, 0, 0),
        "{robot_err}"
    );
    assert!(link.answers >= 1500, "{} answers", link.answers);
    // the cell's own states only: from the first running one
    let running = |r: &Run| {
        let v = by_seq(&r.states);
        let i = v
            .iter()
            .position(|s| s.robot_mode() == Some(RobotMode::Running))
            .expect("running states");
        v[i..].to_vec()
    };
    let (s, e) = (running(&sim), running(&egm));
    let sq: Vec<_> = s.iter().map(|x| x.q).collect();
    let sqd: Vec<_> = s.iter().map(|x| x.qd).collect();
    let eq: Vec<_> = e.iter().map(|x| x.q).collect();
    let pred = servo_model(&sq, &sqd, n);
    // aligned by the start of motion (the first state 1e-4 rad away)
    let eps = 1e-4;
    let (s0, e0, p0) = (
        motion_start(&sq, n, eps),
        motion_start(&eq, n, eps),
        motion_start(&pred, n, eps),
    );
    let len = (sq.len() - s0).min(eq.len() - e0).min(pred.len() - p0);
    assert!(len > 750, "{len} aligned cycles (3 s)");
    // peak velocity of the sim run, per joint
    let vpeak: Vec<f64> = (0..n)
        .map(|j| sqd[s0..].iter().map(|v| v[j].abs()).fold(0.0, f64::max))
        .collect();
    let servo = egm::controller::ServoParams::default();
    let d = f64::from(servo.delay_cycles);
    let mut worst_model = 0.0f64;
    let mut worst_sim = 0.0f64;
    println!(
        "joint  v_peak(rad/s)  max|egm-sim|(rad)  max|egm-model|(rad)  bound(rad)  final egm-sim(rad)"
    );
    for j in 0..n {
        let dev_sim = (0..len)
            .map(|k| (eq[e0 + k][j] - sq[s0 + k][j]).abs())
            .fold(0.0, f64::max);
        let dev_model = (0..len)
            .map(|k| (eq[e0 + k][j] - pred[p0 + k][j]).abs())
            .fold(0.0, f64::max);
        // The bound: the servo model's trail at the run's peak velocity.
        // An answer computed from message k enters the servo at cycle
        // k + 1 + d (the next cycle, then the transport delay of d
        // cycles); with the speed reference as feed-forward the 20 ms lag
        // adds no steady trail (q ← q + α(r + T v − q) follows a ramp
        // exactly), so at velocity v the measured position trails the
        // reference by v (d + 1) Δt, at most v_peak (d + 1) Δt = 12 ms ·
        // v_peak. Aligned by the start of motion, what is left is how the
        // trail varies with the velocity and how the cell's closed loop
        // (the 2-DOF feedback, the DMP's temporal coupling) reacts to the
        // trail it sees: a correction of the trail, never more than the
        // trail itself. So both the deviation from the sim run and the
        // deviation from the servo model run on the sim run's motion stay
        // within v_peak (d + 1) Δt.
        let bound = vpeak[j] * (d + 1.0) * DT;
        let fin = eq.last().unwrap()[j] - sq.last().unwrap()[j];
        println!(
            "{j}      {:.3}          {dev_sim:.5}            {dev_model:.5}              {bound:.5}     {fin:+.6}",
            vpeak[j]
        );
        worst_model = worst_model.max(dev_model / bound);
        worst_sim = worst_sim.max(dev_sim / bound);
        assert!(
            dev_sim <= bound,
            "joint {j}: EGM deviates {dev_sim} rad from the sim run (bound {bound})"
        );
        assert!(
            dev_model <= bound,
            "joint {j}: EGM deviates {dev_model} rad from the servo model of the sim run (bound {bound})"
        );
        assert!(
            fin.abs() < 2e-3,
            "joint {j}: final positions differ by {fin} rad"
        );
        assert!(
            (eq.last().unwrap()[j] - REACH7_GOAL[j]).abs() < 2e-3,
            "joint {j} over EGM ended at {}",
            eq.last().unwrap()[j]
        );
    }
    let (ts, te) = (
        time_to_goal(&sq, s0, &REACH7_GOAL, 2e-3),
        time_to_goal(&eq, e0, &REACH7_GOAL, 2e-3),
    );
    println!(
        "time to goal (within 2e-3 rad, from the start of motion): sim {ts:.3} s, EGM {te:.3} s; \
         worst deviation from the sim run {:.0} %, from the servo model {:.0} % of the bound",
        worst_sim * 100.0,
        worst_model * 100.0
    );
    // the controller's delay and lag add cycles, not seconds
    assert!((te - ts).abs() < 0.1, "time to goal: sim {ts}, EGM {te}");
}

/// Paper II's phase over a run: from the DMP's start (its first executing
/// reference), the cycles whose phase ran at less than a tenth of its
/// nominal rate (τ/τ_a < 0.1: "stopped"), and when the task was done.
struct Phase {
    /// First and last stopped cycle (s from the DMP's start).
    stopped: Option<(f64, f64)>,
    /// Cycles stopped × Δt (s).
    stopped_s: f64,
    /// The task done (s from the DMP's start).
    done_s: f64,
    /// The state seq of the DMP's start.
    start_seq: u64,
}

fn phase_of(refs: &[MotionReference]) -> Phase {
    let mut r = refs.to_vec();
    r.sort_by_key(|x| x.state_seq);
    r.dedup_by_key(|x| x.state_seq);
    let executing = |x: &MotionReference| x.status == MotionStatus::Executing.code();
    let start = r.iter().position(executing).expect("the DMP ran");
    let start_seq = r[start].state_seq;
    let t = |x: &MotionReference| (x.state_seq - start_seq) as f64 * DT;
    let stopped: Vec<f64> = r[start..]
        .iter()
        .filter(|x| executing(x) && x.tau_a > 0.0 && x.tau / x.tau_a < 0.1)
        .map(t)
        .collect();
    let done = r[start..]
        .iter()
        .find(|x| x.status == MotionStatus::Done.code())
        .expect("the task was done");
    Phase {
        stopped: stopped.first().map(|a| (*a, *stopped.last().unwrap())),
        stopped_s: stopped.len() as f64 * DT,
        done_s: t(done),
        start_seq,
    }
}

/// The mean of joint 0 over the last 50 states (200 ms: the noise averaged).
fn final_q0(states: &[JointState]) -> f64 {
    let v = by_seq(states);
    let tail = &v[v.len() - 50..];
    tail.iter().map(|s| s.q[0]).sum::<f64>() / tail.len() as f64
}

/// Paper II's scenario on the sim backend and over EGM with the
/// controller's hold; what the two tests judge.
struct Paper2 {
    sim: Phase,
    egm: Phase,
    /// Mean of joint 0 over the last 200 ms.
    final_sim: f64,
    final_egm: f64,
    goal: f64,
    /// The fastest |qd| of joint 0 from the release (3 s) to 4.5 s.
    release_speed_sim: f64,
    release_speed_egm: f64,
}

fn paper2_runs() -> Paper2 {
    let dmp = motion::file::load(repo_file("config/dmp/paper2.json")).expect("paper2's DMP");
    let goal = dmp.goal()[0];
    // the simulated backend: the arm held by robot-io's simulator from 2 s to 3 s of the run
    let sim = run_cell(
        "p2-sim",
        &with_abs_dmp(&scenario("paper2.toml"), "paper2.json"),
        "10s",
    );
    // over EGM: the simulated controller holds it from 2 s to 3 s into the motion
    let port = free_udp_port();
    let robot = Robot::start(
        port,
        "0",
        &["--joints", "1", "--faults", "hold@motion+2s..3s"],
    );
    let cfg = with_abs_dmp(&scenario("paper2-egm.toml"), "paper2.json")
        .replace("port = 6511", &format!("port = {port}"));
    let egm = run_cell("p2-egm", &cfg, "10s");
    let (robot_out, robot_err) = robot.finish();
    println!("{}\n{}", robot_err.trim_end(), robot_out.trim_end());
    // the controller held the arm for exactly 1 s, EGM running throughout
    assert!(
        robot_out.contains("held cycles 250,") && robot_out.contains("comm timeouts 0,"),
        "{robot_out}"
    );
    assert!(robot_err.contains("the arm is held"), "{robot_err}");
    let link = egm.report.robot_link.as_ref().expect("the EGM link");
    assert_eq!((link.lost, link.malformed, link.silences), (0, 0, 0));
    let release_speed = |r: &Run, p: &Phase| {
        let start = p.start_seq;
        by_seq(&r.states)
            .iter()
            .filter(|s| (start + 750..start + 1125).contains(&s.seq))
            .map(|s| s.qd[0].abs())
            .fold(0.0, f64::max)
    };
    let (ps, pe) = (phase_of(&sim.refs), phase_of(&egm.refs));
    let out = Paper2 {
        release_speed_sim: release_speed(&sim, &ps),
        release_speed_egm: release_speed(&egm, &pe),
        final_sim: final_q0(&sim.states),
        final_egm: final_q0(&egm.states),
        sim: ps,
        egm: pe,
        goal,
    };
    println!(
        "phase stopped (rate < 10 % of nominal), s from the DMP's start: sim {:?} ({:.3} s), EGM {:?} ({:.3} s)",
        out.sim.stopped, out.sim.stopped_s, out.egm.stopped, out.egm.stopped_s
    );
    println!(
        "task done after: sim {:.3} s, EGM {:.3} s; final joint 0 (mean of 200 ms): sim {:.5}, EGM {:.5}, goal {:.5}; \
         fastest after the release: sim {:.3} rad/s, EGM {:.3} rad/s",
        out.sim.done_s,
        out.egm.done_s,
        out.final_sim,
        out.final_egm,
        goal,
        out.release_speed_sim,
        out.release_speed_egm
    );
    out
}

#[test]
fn paper2_over_egm_the_phase_stops_while_the_controller_holds_the_arm() {
    let p = paper2_runs();
    for (name, ph) in [("sim", &p.sim), ("EGM", &p.egm)] {
        // Paper II's behaviour: the phase stops while the arm is held (from
        // 2 s, as soon as the tracking error grows; the error filter has a
        // 0.2 s time constant); it runs again after the release (3 s) and
        // the motion completes after it
        let (a, b) = ph
            .stopped
            .unwrap_or_else(|| panic!("{name}: the phase never stopped"));
        assert!(
            (2.0..2.4).contains(&a) && (3.0..5.0).contains(&b),
            "{name}: the phase stopped from {a} s to {b} s"
        );
        assert!(ph.done_s > b + 2.0, "{name}: done at {} s", ph.done_s);
    }
    // The same stop and the same end as on the simulated arm, within the
    // controller's servo: its delay and lag (2 cycles + 20 ms, a trail of
    // about 3 cycles) make the tracking error grow and shrink a few cycles
    // later, and the hold is counted from the motion's start, which is
    // the cell's running start within a cycle: 0.1 s (25 cycles) for the
    // stop's start, end and length, 0.15 s for the end of the task (the
    // phase's delay accumulated over the run). robot-io's reference stays
    // within a following robot's trail of the held arm, so the release is
    // no faster than the sim's (1.5 ×: the servo catches up the band of
    // 0.01 rad the reference may lead by)
    let (sa, sb) = p.sim.stopped.unwrap();
    let (ea, eb) = p.egm.stopped.unwrap();
    assert!(
        (ea - sa).abs() < 0.1 && (eb - sb).abs() < 0.1,
        "stopped: sim {sa}..{sb} s, EGM {ea}..{eb} s"
    );
    assert!(
        (p.egm.stopped_s - p.sim.stopped_s).abs() < 0.1,
        "stopped: sim {} s, EGM {} s",
        p.sim.stopped_s,
        p.egm.stopped_s
    );
    assert!(
        (p.egm.done_s - p.sim.done_s).abs() < 0.15,
        "done: sim {} s, EGM {} s",
        p.sim.done_s,
        p.egm.done_s
    );
    assert!(
        p.release_speed_egm < 1.5 * p.release_speed_sim,
        "after the release: sim {} rad/s, EGM {} rad/s",
        p.release_speed_sim,
        p.release_speed_egm
    );
    // Both end at the goal: EGM's feedback is the servo's exact position
    // (2e-3 rad as reach7); the sim's measurement carries paper2.toml's 1e-3
    // slowly varying error and noise (3e-3)
    assert!(
        (p.final_egm - p.goal).abs() < 2e-3,
        "EGM ended at {}, goal {}",
        p.final_egm,
        p.goal
    );
    assert!(
        (p.final_sim - p.goal).abs() < 3e-3,
        "sim ended at {}, goal {}",
        p.final_sim,
        p.goal
    );
}
