//! controller: wakes on every motion reference, pairs it with the state it
//! answers, and publishes the joint command.

use std::process::ExitCode;

use crate::Tracker;
use runtime::clock::monotonic_ns;
use runtime::config::Role;
use runtime::trust::Source;
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::services::{JOINT_COMMAND, JOINT_STATE, MOTION_REFERENCE};
use shared_types::{JointState, RobotMode};

/// The process's entry point (its own executable, or `snapcell` started by
/// the launcher for this role).
pub fn main() -> ExitCode {
    runtime::process::main("controller", run)
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    let mut tracker = Tracker::new(ctx.config()).map_err(ProcessError::Other)?;
    let references = ctx.subscriber_from(MOTION_REFERENCE, Source::Role(Role::Dmp))?;
    let states = ctx.subscriber_from(JOINT_STATE, Source::Role(Role::RobotIo))?;
    let commands = ctx.publisher(JOINT_COMMAND)?;
    let mut last_state: Option<JointState> = None;
    let mut was_following = false;
    ctx.ready();
    ctx.run(&[&references], |ctx, wake| {
        if wake != Wake::Input {
            return Flow::Continue;
        }
        let Some(reference) = references.latest() else {
            return Flow::Continue;
        };
        let rx = monotonic_ns();
        if let Some(s) = states.latest() {
            last_state = Some(s);
        }
        // Answer only the state the reference answers; an older reference is stale.
        let Some(state) = last_state.filter(|s| s.seq == reference.state_seq) else {
            return Flow::Continue;
        };
        let following = matches!(
            state.robot_mode(),
            Some(RobotMode::Running | RobotMode::Holding)
        );
        if following && !was_following {
            tracker.reset();
        }
        was_following = following;
        let faults = tracker.faults();
        let mut command = tracker.step(&reference, &state);
        command.trace.ctl_rx_ns = rx;
        command.trace.ctl_tx_ns = monotonic_ns();
        commands.send(&command);
        ctx.processed(1);
        // New subscribers are connected after the answer, not inside a send.
        commands.update_connections();
        // Reported after the answer went out, and rate-limited: a stream of
        // bad samples must not turn the 250 Hz thread into a log writer.
        if tracker.faults() > faults {
            ctx.fault();
            let n = ctx.faults();
            if let Some(f) = tracker.last_fault()
                && (n <= 10 || n.is_multiple_of(1000))
            {
                tracing::warn!(
                    "state {}: {f}; asking for a safe stop (fault #{n})",
                    state.seq
                );
            }
        }
        Flow::Continue
    })
}
