//! dmp: wakes on every joint state and answers it with a motion reference.

use std::fmt::Write as _;
use std::process::ExitCode;

use crate::generator::{Generator, Mode};
use crate::resume::initial_mode;
use crate::sequencer::Primitive;
use motion::coupled::CouplingParams;
use runtime::clock::monotonic_ns;
use runtime::config::Role;
use runtime::config::TaskKind;
use runtime::trust::Source;
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::services::{
    CELL_COMMAND, JOINT_STATE, MOTION_REFERENCE, PRESS_RESULT, SNAP_DETECTION, TASK_STEP,
};
use shared_types::{CommandKind, TaskStep};

/// The process's entry point (its own executable, or `snapcell` started by
/// the launcher for this role).
pub fn main() -> ExitCode {
    runtime::process::main("dmp", run)
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    let resume = ctx.handover().motion.clone();
    let (mode, warning) =
        initial_mode(ctx.config(), resume.as_ref()).map_err(ProcessError::BadInput)?;
    if let Some(w) = warning {
        tracing::error!("{w}");
    }
    if let (Some(r), Mode::Tasks(seq)) = (&resume, &mode) {
        tracing::info!(
            "resuming the task sequence at primitive {} of {} (from where the arm is)",
            (r.primitive as usize).min(seq.len() - 1) + 1,
            seq.len()
        );
    }
    let tasks = matches!(mode, Mode::Tasks(_));
    let mut generator = Generator::new(mode);
    let states = ctx.subscriber_from(JOINT_STATE, Source::Role(Role::RobotIo))?;
    let references = ctx.publisher(MOTION_REFERENCE)?;
    let commands = ctx.subscriber_from(CELL_COMMAND, Source::Launcher)?;
    let cell = ctx.config().clone();
    // A press step ends on a snap: only then does dmp read the classifier's
    // decisions (every one: a buffer of 16 never loses a positive between
    // two states) and publish how each press ended.
    let presses = cell.dmp.tasks.iter().any(|t| t.kind == TaskKind::Press);
    let detections = if presses {
        Some(ctx.subscriber_from_with_buffer(SNAP_DETECTION, Source::Role(Role::Classifier), 16)?)
    } else {
        None
    };
    let press_results = if presses {
        Some(ctx.publisher(PRESS_RESULT)?)
    } else {
        None
    };
    // The current step, for the console: published at a change, on the
    // tick (never inside a state's answer), only by a task sequence.
    let task_steps = if tasks {
        Some(ctx.publisher(TASK_STEP)?)
    } else {
        None
    };
    let mut last_step = TaskStep::default();
    let (to_loader, from_loader) = spawn_loader(cell.robot.joints as usize);
    let coupling = CouplingParams::from_config(&cell.dmp);
    let mut press_log = None;
    ctx.ready();
    ctx.run(&[&states], |ctx, wake| {
        if wake == Wake::Input
            && let Some(state) = states.latest()
        {
            let rx = monotonic_ns();
            if let Some(d) = &detections {
                d.for_each(|d| generator.observe_detection(d));
            }
            let faults = generator.faults();
            let mut reference = generator.step(&state);
            reference.trace.state_tx_ns = state.stamp_ns;
            // Zeros unless `cell.hop_trace` is on.
            let hop = ctx.hop_stamps();
            reference.trace.dmp_woke_ns = hop.woke_ns;
            reference.trace.dmp_cleared_ns = hop.cleared_ns;
            reference.trace.dmp_rx_ns = rx;
            reference.trace.dmp_tx_ns = monotonic_ns();
            references.send(&reference);
            ctx.processed(1);
            // A new subscriber (a restarted logger, say) is connected now,
            // after the answer went out, not inside the next state's send.
            references.update_connections();
            // A press's result goes out seconds apart: its connections are
            // made here too, not inside the first press's send. So are the
            // task step's (a console's): its send, on the tick, may come
            // just before a state.
            if let Some(p) = &press_results {
                p.update_connections();
            }
            if let Some(p) = &task_steps {
                p.update_connections();
            }
            if let Some(mut r) = generator.take_press_result() {
                r.stamp_ns = monotonic_ns();
                if let Some(p) = &press_results {
                    p.send(&r);
                }
                // Logged off the cycle, at the next tick (formatting allocates).
                press_log = Some(r);
            }
            // After the answer, rate-limited (see the controller).
            if generator.faults() > faults {
                ctx.fault();
                let n = ctx.faults();
                if n <= 10 || n.is_multiple_of(1000) {
                    tracing::warn!(
                        "state {} rejected: non-finite or bad joint count (fault #{n})",
                        state.seq
                    );
                }
            }
        }
        if wake == Wake::Tick {
            if let Some(r) = press_log.take() {
                tracing::info!(
                    "press {} ended: {} at state {} (started at state {})",
                    r.index + 1,
                    r.outcome_name(),
                    r.stop_seq,
                    r.start_seq
                );
            }
            // The task step, when it changed.
            if let Some(p) = &task_steps
                && let Some(mut step) = generator.task_step()
                && !step.same_step(&last_step)
            {
                step.seq = last_step.seq + 1;
                step.stamp_ns = monotonic_ns();
                // Not sent (counted): the next tick tries again.
                if p.send(&step) {
                    last_step = step;
                }
            }
            commands.for_each(|c| {
                if c.command_kind() == Some(CommandKind::DmpRun) {
                    let _ = to_loader.send(c.text.as_str().to_string());
                }
            });
            while let Ok(loaded) = from_loader.try_recv() {
                match loaded {
                    Ok(p) => {
                        tracing::info!("queued the primitive '{}'", p.name);
                        generator.run_primitive(p, coupling, cell.dt());
                    }
                    // The launcher checked the file; it changed since. The
                    // running primitive goes on.
                    Err(e) => tracing::error!("{e}; the current primitive goes on"),
                }
            }
            // Formatted in place: the tick runs on the 250 Hz thread, which
            // allocates nothing after its start-up.
            let detail = ctx.detail_mut();
            detail.clear();
            let _ = match generator.progress() {
                Some((i, name, n)) => write!(
                    detail,
                    "primitive {}/{n} '{name}'{}",
                    i + 1,
                    if generator.is_done() { " done" } else { "" }
                ),
                None => write!(detail, "mode {}", cell.dmp.mode),
            };
        }
        Flow::Continue
    })
}

/// Reading and checking a DMP file takes milliseconds: a thread of its own,
/// at normal priority, does it, so the 250 Hz thread only picks up the result.
fn spawn_loader(
    joints: usize,
) -> (
    crossbeam_channel::Sender<String>,
    crossbeam_channel::Receiver<Result<Primitive, String>>,
) {
    let (to_loader, requests) = crossbeam_channel::unbounded::<String>();
    let (results, from_loader) = crossbeam_channel::unbounded();
    std::thread::Builder::new()
        .name("dmp-loader".into())
        .spawn(move || {
            let param = libc::sched_param { sched_priority: 0 };
            // SAFETY: valid parameters for the calling thread.
            unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
            for path in requests {
                let r = motion::file::load_expecting(&path, joints)
                    .map(|dmp| Primitive {
                        name: crate::dmp_name(&path),
                        dmp,
                    })
                    .map_err(|e| e.to_string());
                if results.send(r).is_err() {
                    break;
                }
            }
        })
        .expect("spawn the DMP loader thread");
    (to_loader, from_loader)
}
