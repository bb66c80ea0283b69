//! logger: drains every topic each cycle and counts.

use std::process::ExitCode;

use logger::SeqCounter;
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::services::{JOINT_COMMAND, JOINT_STATE, MOTION_REFERENCE, SNAP_DETECTION};

fn main() -> ExitCode {
    runtime::process::main("logger", run)
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    let node = ctx.node();
    let states = node.subscriber_with_buffer(JOINT_STATE, 256)?;
    let references = node.subscriber_with_buffer(MOTION_REFERENCE, 256)?;
    let commands = node.subscriber_with_buffer(JOINT_COMMAND, 256)?;
    let detections = node.subscriber_with_buffer(SNAP_DETECTION, 256)?;
    let (mut s, mut r, mut c, mut d) = (
        SeqCounter::default(),
        SeqCounter::default(),
        SeqCounter::default(),
        SeqCounter::default(),
    );
    ctx.ready();
    // Woken by the ticks only: drains ~25 cycles of samples each time,
    // well within the 256-sample buffers, and costs 10 wake-ups a second.
    ctx.run(&[], |ctx, wake| {
        if wake == Wake::Tick {
            let n = states.for_each(|x| s.record(x.seq))
                + references.for_each(|x| r.record(x.state_seq))
                + commands.for_each(|x| c.record(x.state_seq))
                + detections.for_each(|x| d.record(x.state_seq));
            ctx.processed(n as u64);
            ctx.set_detail(&format!(
                "rx state={} ref={} cmd={} det={} dropped={}",
                s.received,
                r.received,
                c.received,
                d.received,
                s.dropped + r.dropped + c.dropped + d.dropped
            ));
        }
        Flow::Continue
    })
}
