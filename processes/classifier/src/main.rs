//! classifier: wakes on joint states, publishes snap-fit decisions.

use std::process::ExitCode;

use classifier::torque_rate::TorqueRateDetector;
use runtime::clock::monotonic_ns;
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::services::{JOINT_STATE, SNAP_DETECTION};

fn main() -> ExitCode {
    runtime::process::main("classifier", run)
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    let c = ctx.config().classifier.clone();
    let mut detector = TorqueRateDetector::new(
        c.torque_rate_threshold,
        ctx.config().dt(),
        c.refractory_samples,
    );
    // Every state matters to a rate estimate: buffer a few cycles.
    let states = ctx.node().subscriber_with_buffer(JOINT_STATE, 16)?;
    let detections = ctx.node().publisher(SNAP_DETECTION)?;
    ctx.ready();
    ctx.run(&[&states], |ctx, wake| {
        if wake == Wake::Input {
            let mut n = 0;
            states.for_each(|s| {
                let mut d = detector.step(s);
                d.stamp_ns = monotonic_ns();
                if d.decision == 1 {
                    tracing::info!("snap detected at state {}", s.seq);
                }
                detections.send(&d);
                n += 1;
            });
            ctx.processed(n as u64);
        } else {
            ctx.set_detail(&format!(
                "detector=torque-rate detections={} rejected={}",
                detector.detections(),
                detector.rejected()
            ));
        }
        Flow::Continue
    })
}
