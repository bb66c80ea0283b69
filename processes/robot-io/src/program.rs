//! robot-io: publishes the arm's state every period, waits (within the
//! budget) for the command answering it, and applies it through the gate.
//! It goes by the launcher's cell status while that keeps coming
//! ([`crate::status_watch`]); asked to stop (SIGTERM, or the launcher's
//! death) while the arm moves, it brakes the arm to rest first.

use std::fmt::Write;
use std::process::ExitCode;
use std::time::Duration;

use crate::backend::{ClockSource, Lifecycle, RobotBackend};
use crate::core::RobotCore;
use crate::cycle_stats::{CycleStatsCollector, IoStamps, Judged};
use crate::demo_worker::{Job, Reply, Worker};
use crate::gate::Outcome;
use crate::lead::{Ended, Formed, LastRun, REST_SPEED, Recorder};
use crate::pace::{Pace, Tick};
use crate::status_watch::{Change, StatusWatch};
use runtime::clock::monotonic_ns;
use runtime::config::{Backend, Role};
use runtime::trust::Source;
use runtime::{ProcessContext, ProcessError, signals};
use shared_types::services::{
    CELL_COMMAND, CYCLE_STATS, DEMO_STATUS, JOINT_COMMAND, JOINT_STATE, LATENCY_HISTOGRAM,
    PATH_MISS, SNAP_TRUTH,
};
use shared_types::{
    CellMode, CommandKind, DemoStatus, JointCommand, PathMiss, ProcessState, RobotLink,
};

/// How often the cycle statistics are published (cycles).
const STATS_EVERY: u64 = 50;

/// The process's entry point (its own executable, or `snapcell` started by
/// the launcher for this role).
pub fn main() -> ExitCode {
    runtime::process::main("robot-io", run)
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    // The backend behind the seam (notes §36), by `robot.backend`.
    match ctx.config().robot.backend {
        Backend::Sim => {
            let robot = RobotCore::from_config(ctx.config()).map_err(ProcessError::Other)?;
            run_with(ctx, robot)
        }
        Backend::Egm => {
            let arm = crate::egm_arm::EgmArm::from_config(ctx.config())
                .map_err(ProcessError::BadInput)?;
            let mut robot = RobotCore::new(ctx.config(), arm)
                .map_err(|e| ProcessError::BadInput(format!("robot backend egm: {e}")))?;
            robot
                .activate()
                .map_err(|e| ProcessError::Other(format!("robot backend egm: {e}")))?;
            if let Some(a) = robot.arm().local_addr() {
                tracing::info!("EGM: listening on {a} for the robot's messages");
            }
            run_with(ctx, robot)
        }
    }
}

/// robot-io's loop on the robot `robot` (any backend, in its lifecycle).
fn run_with<B: RobotBackend>(
    ctx: &mut ProcessContext,
    mut robot: RobotCore<B>,
) -> Result<(), ProcessError> {
    let cfg = ctx.config().clone();
    let n = cfg.robot.joints;
    let period = cfg.period_ns();
    let budget = u64::from(cfg.cell.command_budget_us) * 1_000;
    let busy = cfg.cell.busy_poll;
    let hop_trace = cfg.cell.hop_trace;
    let heartbeat_every = (u64::from(cfg.cell.heartbeat_ms) * 1_000_000 / period).max(1);

    let states = ctx.publisher(JOINT_STATE)?;
    // Only the controller the launcher started drives the arm; only the
    // launcher sets the cell's mode and sends perturbations (anything else
    // is refused and counted: runtime::trust).
    let commands = ctx.subscriber_from(JOINT_COMMAND, Source::Role(Role::Controller))?;
    let stats_pub = ctx.publisher(CYCLE_STATS)?;
    let hist_pub = ctx.publisher(LATENCY_HISTOGRAM)?;
    let miss_pub = ctx.publisher(PATH_MISS)?;
    let peers = std::rc::Rc::clone(ctx.peers());
    let cell_commands = ctx.subscriber_from(CELL_COMMAND, Source::Launcher)?;
    let demo_pub = ctx.node().publisher(DEMO_STATUS)?;
    // The simulated part's ground truth (only a simulated arm with a part
    // has one; a real robot's parts are real).
    let truth_pub = match cfg.robot.part {
        Some(_) if cfg.robot.backend == Backend::Sim => Some(ctx.publisher(SNAP_TRUTH)?),
        _ => None,
    };

    // Lead-through: every buffer allocated here, once (robot.demo_max_s).
    let max_rows = (cfg.robot.demo_max_s * f64::from(cfg.cell.rate_hz)).ceil() as usize;
    let mut lead = Lead {
        recorder: Recorder::new(n as usize, max_rows),
        last_run: LastRun::new(n as usize, max_rows),
        path_buf: Some(Vec::with_capacity(n as usize * max_rows)),
        text: shared_types::FixedStr::empty(),
        worker: Worker::spawn(
            n as usize,
            max_rows,
            cfg.dt(),
            cfg.cell.instance.clone(),
            cfg.robot.position_limits(),
            motion::library::resolve_dir(None, cfg.library.dir.as_deref())
                .map_err(|e| e.to_string()),
        ),
        published: DemoStatus::default(),
    };
    demo_pub.send(lead.recorder.status());

    let mut stats =
        CycleStatsCollector::new(period, u64::from(cfg.cell.overrun_threshold_us) * 1_000);
    if hop_trace {
        stats.trace_hops();
    }
    let mut watch = StatusWatch::new(u64::from(cfg.cell.status_timeout_ms) * 1_000_000);
    let mut late = LateLog::default();
    // Rate-limited reports of refused commands and of states not published.
    let mut refused = RateLog::default();
    let mut bad_states = RateLog::default();
    let mut failed_recoveries = RateLog::default();
    // Once a stop is asked (SIGTERM; the launcher's death, by the parent-death
    // signal it set): the cycles left to brake the arm to rest before exiting.
    let mut exit_brake: Option<u64> = None;

    ctx.ready();
    let mut pace = Pace::new(robot.clock(), period, busy, monotonic_ns());
    let mut backend_mode = robot.arm().mode();
    loop {
        if exit_brake.is_none() && signals::stop_requested() {
            if robot.at_rest() {
                break;
            }
            let cycles = robot.cycles_to_rest();
            tracing::warn!(
                "asked to stop while the arm moves: braking it to rest (at most {cycles} cycles) before exiting"
            );
            ctx.set_state(ProcessState::Stopping);
            exit_brake = Some(cycles);
        }
        // The cycle's pace: robot-io's timer, or the robot's messages
        // (a read that timed out is a cycle without a state).
        let Tick::Cycle {
            wake_ns: wake,
            fresh,
            skipped,
            late_ns,
            ..
        } = pace.next(&mut robot, &mut stats)
        else {
            continue; // interrupted by a signal: check the stop flag, wait again
        };
        if skipped > 0 {
            tracing::warn!(
                "clock woke {:.1} ms late: {skipped} tick(s) given up (overrun, not a miss)",
                late_ns as f64 / 1e6
            );
        }
        if robot.lifecycle() == Lifecycle::Error && robot.arm().mode().is_ready() && robot.at_rest()
        {
            match robot.recover() {
                Ok(()) => tracing::warn!("robot backend recovered from its error: active again"),
                Err(e) => {
                    if failed_recoveries.report() {
                        tracing::error!(
                            "robot backend (#{}): {e}; safe stop",
                            failed_recoveries.count
                        );
                    }
                }
            }
        }

        if robot.arm().mode() != backend_mode {
            let was = std::mem::replace(&mut backend_mode, robot.arm().mode());
            tracing::warn!(
                "robot ({} backend) {was} -> {backend_mode}: the path {}",
                robot.arm().name(),
                if robot.hardware().path_runs() {
                    "runs again"
                } else {
                    "stops (safe stop)"
                }
            );
        }
        let status = peers
            .poll()
            .map(|s| s.cell_mode().unwrap_or(CellMode::SafeStop));
        let (mode, change) = watch.update(wake, status);
        match change {
            Change::Lost { age_ns } => tracing::warn!(
                "no cell status from the launcher for {} ms: safe stop until it comes again",
                age_ns / 1_000_000
            ),
            Change::Back { gap_ns } => tracing::warn!(
                "cell status from the launcher again after {} ms: mode {}",
                gap_ns / 1_000_000,
                mode
            ),
            Change::None => {}
        }
        // Stopping: the arm is braked whatever the launcher says.
        let cell_mode = if exit_brake.is_some() {
            CellMode::ShuttingDown
        } else {
            mode
        };

        // What the demo worker has finished (a hand, a stored recording).
        lead.take_replies(robot.arm().q());
        robot.set_lead(lead.recorder.is_active());

        // New or departed subscribers (a restarted classifier, say) are
        // connected here, before the state's stamp, not inside its send.
        states.update_connections();
        // The truth is sent only at a part's events, seconds apart: its
        // connections too are made here, not at the first contact's send.
        if let Some(p) = &truth_pub {
            p.update_connections();
        }
        let mut io = IoStamps::default();
        let mut state = robot.begin_cycle(cell_mode);
        let seq = state.seq;
        state.stamp_ns = monotonic_ns();
        // robot-io's own output is checked like its input: a state with a
        // non-finite field or a position out of its limits is not published,
        // and the arm is brought to a safe stop (the gate takes the cycle as
        // a refused one).
        let state_fault = robot.check_state(&state).err();
        match state_fault {
            // No new state from the robot (its message did not come): none
            // to publish. The link's fault, not the path's: counted as a
            // read timeout (and `lost`, if it never comes), not a miss;
            // the gate holds, then brakes, as for any missing command.
            _ if !fresh => {}
            None => {
                // dmp (the path's next process, on this CPU) is woken now;
                // the other listeners (the classifier, on the other CPU:
                // an inter-processor interrupt) once the command is in,
                // after the hop (notes §NN).
                states.publish(&state);
                if hop_trace {
                    io.published_ns = monotonic_ns();
                }
                states.notify_first(|pid| peers.is_role(Role::Dmp, pid));
                if hop_trace {
                    io.notified_ns = monotonic_ns();
                }
                // One line per cycle under `SNAPCELL_LOG=info,robot_io=trace`
                // (off by default): a test's way of producing lots of output.
                tracing::trace!("cycle {seq}: state sent, mode {cell_mode}");
                // Lead-through records what was just published; otherwise
                // the path the arm runs is kept for the operator model.
                if lead.recorder.is_active() {
                    if let Some(how) = lead.recorder.record(seq, &state.q) {
                        lead.finish(how);
                    }
                } else {
                    let at_rest = robot.arm().at_rest(REST_SPEED);
                    lead.last_run.push(&state.q, at_rest);
                }
                // A recording that just ended gives the arm back with this
                // cycle's command (checked as any other).
                robot.set_lead(lead.recorder.is_active());
            }
            Some(why) => {
                if bad_states.report() {
                    tracing::error!(
                        "state {seq} not published (#{}): {why}; safe stop",
                        bad_states.count
                    );
                }
                ctx.fault();
            }
        }
        // Stopping: the state just published shows the arm at rest (or the
        // brake's bound is spent): exit.
        if let Some(left) = exit_brake.as_mut() {
            if robot.at_rest() || *left == 0 {
                states.notify_rest();
                break;
            }
            *left -= 1;
        }

        // Wait for the command answering this state, within the budget
        // (none is expected for a state that was not published).
        let expected = robot.path_runs(cell_mode) && fresh && state_fault.is_none();
        let deadline = state.stamp_ns + budget;
        let mut outcome = Outcome::Missing;
        if fresh && state_fault.is_some() {
            outcome = Outcome::Rejected;
        }
        while fresh && state_fault.is_none() {
            if let Some(cmd) = newest_answer(&commands, seq, &mut late) {
                let rx = monotonic_ns();
                stats.on_command(&cmd.trace, rx);
                if hop_trace {
                    stats.on_hop_segments(&cmd.trace, &io);
                }
                // Judged by when the controller sent it: robot-io reading it
                // late (its own stall) is an overrun, not the path's miss.
                let sent = if cmd.trace.ctl_tx_ns != 0 {
                    cmd.trace.ctl_tx_ns
                } else {
                    rx
                };
                if sent <= deadline {
                    outcome = match robot.classify(&cmd) {
                        Ok(o) => o,
                        Err(why) => {
                            if refused.report() {
                                tracing::warn!(
                                    "command for state {seq} refused (#{}): {why}; safe stop",
                                    refused.count
                                );
                            }
                            Outcome::Rejected
                        }
                    };
                } else {
                    late.report(&cmd);
                }
                break;
            }
            let now = monotonic_ns();
            if now >= deadline {
                break;
            }
            if hop_trace && io.waiting_ns == 0 {
                io.waiting_ns = now;
            }
            if busy {
                commands.clear_wakeups();
                std::thread::yield_now();
            } else {
                commands.wait_wakeup(Duration::from_nanos(deadline - now));
            }
        }
        // The hop is over (or its budget spent): the other listeners now.
        states.notify_rest();
        match stats.judge(expected, &outcome) {
            Judged::Miss => {
                // Each miss with its window, for the launcher to hold
                // against the host's stalls (rare: a send per miss).
                miss_pub.send(&PathMiss {
                    state_seq: seq,
                    state_tx_ns: state.stamp_ns,
                    deadline_ns: deadline,
                    count: stats.counters().misses,
                });
            }
            Judged::Rejected => ctx.fault(),
            Judged::Answered | Judged::NotExpected => {}
        }

        let accel = if lead.recorder.is_active() {
            let step = robot.end_cycle_led(outcome, cell_mode, &lead.recorder.hand_target());
            if !step.led {
                tracing::warn!(
                    "lead-through ended by a safe stop (robot mode {}, cell {cell_mode}): demonstration '{}' given up",
                    robot.gate().mode(),
                    lead.recorder.status().name
                );
                if let Some(h) = lead.recorder.abort("the arm went into safe stop") {
                    lead.free(h);
                }
            } else if step.limited && lead.recorder.is_recording() {
                lead.recorder.limited();
            }
            step.accel
        } else {
            robot.end_cycle(outcome, cell_mode)
        };
        let max_abs = accel[..n as usize]
            .iter()
            .fold(0.0f64, |m, a| m.max(a.abs()));
        stats.on_applied(max_abs);
        ctx.processed(1);

        // The part's events of the sample just written, after the command
        // is applied (off the critical timing).
        while let Some(mut t) = robot.take_truth() {
            if let Some(p) = &truth_pub {
                t.stamp_ns = monotonic_ns();
                p.send(&t);
                tracing::debug!(
                    "part {}: {} at state {} (force {:.2} N)",
                    t.part,
                    match t.event {
                        shared_types::SnapTruth::CONTACT => "contact",
                        shared_types::SnapTruth::SNAP => "snap",
                        _ => "released",
                    },
                    t.state_seq,
                    t.force
                );
            }
        }

        // Run-time perturbations and demo commands, taken after this
        // cycle's command.
        cell_commands.for_each(|c| {
            if let Some(p) = perturbation_command(c, n) {
                tracing::info!(
                    "perturbation from the console: {} for {} s",
                    p.kind.as_str(),
                    p.t1
                );
                if !robot.perturb_from_now(&p) {
                    tracing::warn!(
                        "perturbation refused: the {} backend has no simulated co-worker",
                        robot.arm().name()
                    );
                }
            }
            if let Some(
                k @ (CommandKind::DemoStart | CommandKind::DemoMark | CommandKind::DemoStop),
            ) = c.command_kind()
            {
                lead.command(k, &c.text, &robot, cell_mode);
            }
        });
        if lead.recorder.status() != &lead.published || seq.is_multiple_of(heartbeat_every) {
            lead.published = *lead.recorder.status();
            demo_pub.send(&lead.published);
        }

        if seq.is_multiple_of(STATS_EVERY) {
            let mut snapshot =
                stats.snapshot(robot.gate().mode().code(), robot.gate().safe_stops());
            snapshot.link = link_stats(&robot, &stats);
            stats_pub.send(&snapshot);
            hist_pub.send(stats.latency_histogram());
        }
        if seq.is_multiple_of(heartbeat_every) {
            let s = *stats.counters();
            let safe_stops = robot.gate().safe_stops();
            let detail = ctx.detail_mut();
            detail.clear();
            // Formatted in place: no allocation in the 250 Hz loop.
            let _ = write!(
                detail,
                "mode={} cycles={} misses={} overruns={} safe_stops={}",
                robot.gate().mode(),
                s.cycles,
                s.misses,
                s.overruns,
                safe_stops,
            );
            // The rare ones only when they happened (the line holds 160 bytes).
            for (what, n) in [
                ("status_timeouts", watch.timeouts()),
                ("rejected", s.rejected),
                ("unpublished_states", bad_states.count),
            ] {
                if n > 0 {
                    let _ = write!(detail, " {what}={n}");
                }
            }
            // A robot on a link says how the link does (the simulated arm
            // has none: its line stays as it was).
            let link = robot.arm().counters();
            if robot.clock() == ClockSource::Robot || link.any_fault() {
                let _ = write!(
                    detail,
                    " robot={} lost={} reord={} dup={} bad={} foreign={} late={}",
                    robot.arm().mode(),
                    link.lost,
                    link.reordered,
                    link.duplicated,
                    link.malformed,
                    link.foreign,
                    stats.read_timeouts()
                );
            }
            ctx.send_heartbeat();
        }
    }
    if exit_brake.is_some() {
        if robot.at_rest() {
            tracing::info!("arm at rest: exiting");
        } else {
            let speed = robot.arm().true_qd()[..n as usize]
                .iter()
                .fold(0.0f64, |m, v| m.max(v.abs()));
            tracing::warn!(
                "exiting with the arm still moving at {speed:.3} rad/s (held in motion from outside)"
            );
        }
    }
    ctx.set_state(ProcessState::Stopping);
    if robot.lifecycle() == Lifecycle::Active
        && let Err(e) = robot.deactivate()
    {
        tracing::warn!("robot backend: {e}");
    }
    let mut last = stats.snapshot(robot.gate().mode().code(), robot.gate().safe_stops());
    last.link = link_stats(&robot, &stats);
    stats_pub.send(&last);
    hist_pub.send(stats.latency_histogram());
    // Samples live in the publisher's memory: give the launcher (which reads
    // every 10 ms) the time to take the final ones before the ports close.
    std::thread::sleep(Duration::from_millis(40));
    tracing::info!(
        "robot-io stopping after {} cycles: {} misses, {} overruns (max {:.2} ms), state->command p99 {:.0} us",
        last.cycles,
        last.misses,
        last.overruns,
        last.overrun_max_ns as f64 / 1e6,
        last.state_to_command.p99_ns as f64 / 1e3
    );
    Ok(())
}

/// robot-io's side of lead-through: the recorder, the last run, the buffers
/// and the worker (see [`crate::lead`]).
struct Lead {
    recorder: Recorder,
    last_run: LastRun,
    /// The buffer the last run is copied into for the operator model (away
    /// at the worker while it plans).
    path_buf: Option<Vec<f64>>,
    /// The arguments of the running demonstration's `demo start`.
    text: shared_types::FixedStr<512>,
    worker: Worker,
    published: DemoStatus,
}

impl Lead {
    /// Hands a buffer to the worker to free (never freed on this thread;
    /// with the worker's queue full it is kept, which cannot happen with
    /// one demonstration at a time).
    fn free(&mut self, v: Vec<f64>) {
        if let Err(Job::Free(v)) = self.worker.try_send(Job::Free(v)) {
            std::mem::forget(v);
        }
    }

    fn take_replies(&mut self, q: shared_types::Joints) {
        while let Some(r) = self.worker.try_recv() {
            match r {
                Reply::Hand { rows, mark_row } => {
                    let dims = rows.len();
                    match self.recorder.hand_arrived(rows, mark_row, &q) {
                        Ok(()) => tracing::info!(
                            "lead-through '{}': the hand has {} values; recording",
                            self.recorder.status().name,
                            dims
                        ),
                        Err(rows) => self.free(rows),
                    }
                }
                Reply::HandFailed(why) => {
                    tracing::warn!("lead-through '{}': {why}", self.recorder.status().name);
                    self.recorder.hand_failed(why.as_str());
                }
                Reply::PathBuffer(mut b) => {
                    b.clear();
                    self.path_buf = Some(b);
                }
                Reply::Stored {
                    buf,
                    run,
                    result,
                    formed,
                } => {
                    if let Some(mut b) = run {
                        b.clear();
                        self.path_buf = Some(b);
                    }
                    self.recorder.stored(
                        buf,
                        result.as_ref().map(|p| p.as_str()).map_err(|e| e.as_str()),
                        &formed,
                    );
                }
            }
        }
    }

    /// A recording ended: to the writer.
    fn finish(&mut self, how: Ended) {
        if how == Ended::BufferFull {
            tracing::warn!(
                "lead-through '{}': the recording buffer is full ({} rows, robot.demo_max_s): recording ended there",
                self.recorder.status().name,
                self.recorder.max_rows()
            );
        }
        let (recording, hand) = self.recorder.finish(how);
        if let Some(h) = hand {
            self.free(h);
        }
        if let Some(recording) = recording {
            // The run before the demonstration, for the corrected DMP (copied
            // into the buffer kept for it: no allocation here).
            let run = match (self.last_run.path(), self.path_buf.take()) {
                (Ok(p), Some(mut buf)) => {
                    buf.clear();
                    buf.extend_from_slice(p);
                    Ok(buf)
                }
                (Err(why), buf) => {
                    self.path_buf = buf;
                    Err(why)
                }
                (Ok(_), None) => Err("the run's buffer is still with the demo worker"),
            };
            let job = Job::Store {
                recording,
                text: self.text,
                run,
            };
            if let Err(Job::Store { recording, run, .. }) = self.worker.try_send(job) {
                if let Ok(b) = run {
                    self.path_buf = Some(b);
                }
                self.recorder.stored(
                    recording.rows,
                    Err("not stored: the demo worker is busy"),
                    &Formed::not_asked("the demonstration was not stored"),
                );
            }
        }
    }

    fn command<B: RobotBackend>(
        &mut self,
        kind: CommandKind,
        text: &shared_types::FixedStr<512>,
        robot: &RobotCore<B>,
        cell: CellMode,
    ) {
        self.recorder.command_taken();
        match kind {
            CommandKind::DemoStart => {
                if self.recorder.is_active() {
                    return; // the launcher refuses this; never two at once
                }
                let name = text.as_str().split_whitespace().next().unwrap_or("");
                let at_rest = robot.arm().at_rest(REST_SPEED) && cell == CellMode::Running;
                if !self.recorder.start(name, robot.arm().true_q(), at_rest) {
                    tracing::warn!("demo start '{name}': {}", self.recorder.status().result);
                    return;
                }
                self.text = *text;
                // The run ends where the hand takes the arm over.
                self.last_run.close();
                let operator = text.as_str().split_whitespace().any(|w| w == "--operator");
                let path = if operator {
                    let Some(mut buf) = self.path_buf.take() else {
                        self.recorder
                            .hand_failed("the operator model is still planning the last hand");
                        return;
                    };
                    match self.last_run.path() {
                        Ok(p) => {
                            buf.clear();
                            buf.extend_from_slice(p);
                            // The path ends where the arm stands now (it may
                            // have crept since), so the hand starts there.
                            let n = robot.arm().limits().n;
                            if buf.len() + n <= buf.capacity() {
                                buf.extend_from_slice(&robot.arm().q()[..n]);
                            }
                            Some(buf)
                        }
                        Err(why) => {
                            self.path_buf = Some(buf);
                            self.recorder.hand_failed(why);
                            return;
                        }
                    }
                } else {
                    None
                };
                tracing::info!("lead-through '{name}': the arm is released to the hand");
                if let Err(Job::Prepare { path, .. }) =
                    self.worker.try_send(Job::Prepare { text: *text, path })
                {
                    if let Some(p) = path {
                        self.path_buf = Some(p);
                    }
                    self.recorder.hand_failed("the demo worker is busy");
                }
            }
            CommandKind::DemoMark => {
                if let Some(old) = self.recorder.mark() {
                    tracing::info!(
                        "lead-through mark moved from row {old} to row {} (the last mark wins)",
                        self.recorder.status().mark_row
                    );
                } else {
                    tracing::info!(
                        "lead-through mark at row {}",
                        self.recorder.status().mark_row
                    );
                }
            }
            CommandKind::DemoStop => self.finish(Ended::Stopped),
            _ => {}
        }
    }
}

/// The newest command answering state `seq`, if it has arrived. A command
/// for an earlier state arrived after its deadline: it is dropped, and its
/// stamps say which hop was late.
fn newest_answer(
    commands: &runtime::Sub<JointCommand>,
    seq: u64,
    late: &mut LateLog,
) -> Option<JointCommand> {
    let mut found = None;
    commands.for_each(|c| {
        if c.state_seq == seq {
            found = Some(*c);
        } else if c.state_seq < seq {
            late.report(c);
        }
    });
    found
}

/// Rate-limited reports of late commands.
#[derive(Default)]
struct LateLog {
    count: u64,
}

impl LateLog {
    fn report(&mut self, c: &JointCommand) {
        self.count += 1;
        if self.count <= 10 || self.count.is_multiple_of(100) {
            let t = &c.trace;
            let us = |a: u64, b: u64| a.saturating_sub(b) as f64 / 1e3;
            tracing::warn!(
                "late command #{} for state {}: robot-io->dmp {:.0} us, dmp {:.0} us, dmp->controller {:.0} us, controller {:.0} us",
                self.count,
                c.state_seq,
                us(t.dmp_rx_ns, t.state_tx_ns),
                us(t.dmp_tx_ns, t.dmp_rx_ns),
                us(t.ctl_rx_ns, t.dmp_tx_ns),
                us(t.ctl_tx_ns, t.ctl_rx_ns),
            );
        }
    }
}

/// Counts events and says which to log: the first 10, then every 100th.
#[derive(Default)]
struct RateLog {
    count: u64,
}

impl RateLog {
    /// Counts one; whether to log it.
    fn report(&mut self) -> bool {
        self.count += 1;
        self.count <= 10 || self.count.is_multiple_of(100)
    }
}

/// A console perturbation as a perturbation starting now.
fn perturbation_command(
    c: &shared_types::CellCommand,
    n: u32,
) -> Option<runtime::config::PerturbationConfig> {
    let kind = match c.command_kind()? {
        CommandKind::PerturbStop => runtime::config::PerturbationKind::Stop,
        CommandKind::PerturbMove => runtime::config::PerturbationKind::Move,
        _ => return None,
    };
    let joints = (0..n).filter(|j| c.joints & (1 << j) != 0).collect();
    Some(runtime::config::PerturbationConfig {
        kind,
        t0: 0.0,
        t1: c.args[0],
        velocity: vec![c.args[1]],
        joints,
        knots: vec![],
    })
}

/// How the robot's link does, for the cycle statistics (all zero for the
/// simulated arm, which has no link).
fn link_stats<B: RobotBackend>(robot: &RobotCore<B>, stats: &CycleStatsCollector) -> RobotLink {
    let arm = robot.arm();
    let c = arm.counters();
    RobotLink {
        robot_clocked: u32::from(robot.clock() == ClockSource::Robot),
        backend_mode: arm.mode().code(),
        received: c.received,
        lost: c.lost,
        reordered: c.reordered,
        duplicated: c.duplicated,
        malformed: c.malformed,
        foreign: c.foreign,
        superseded: c.superseded,
        read_timeouts: stats.read_timeouts(),
        silences: c.silences,
        silence_detected_after_max_ns: c.silence_detected_after_max_ns,
        answers: c.answers,
        answer_errors: c.answer_errors,
        answer_latency: arm.answer_latency(),
    }
}
