//! classifier: wakes on joint states, publishes snap-fit decisions.

use std::path::PathBuf;
use std::process::ExitCode;

use crate::classify::Classifier;
use crate::detector::Detector;
use runtime::clock::monotonic_ns;
use runtime::config::Role;
use runtime::trust::Source;
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::services::{JOINT_STATE, SNAP_DETECTION};

/// The process's entry point (its own executable, or `snapcell` started by
/// the launcher for this role).
pub fn main() -> ExitCode {
    runtime::process::main("classifier", run)
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    // A swapped-in model (and its generation), handed over by the launcher.
    let handover = ctx.handover().clone();
    let generation = handover.generation;
    let swapped = handover.model.map(|m| (PathBuf::from(m.path), m.text));
    let cfg = ctx.config();
    // The model in use: a swapped-in one, or the config's for `rnn`.
    let model_name = swapped
        .as_ref()
        .map(|(p, _)| p.clone())
        .or_else(|| {
            (cfg.classifier.detector == runtime::config::DetectorKind::Rnn)
                .then(|| cfg.classifier.model.clone())
                .flatten()
        })
        .map(|p| {
            p.file_name().map_or_else(
                || p.display().to_string(),
                |f| f.to_string_lossy().into_owned(),
            )
        });
    let detector = Detector::from_config(
        &cfg.classifier,
        cfg.robot.joints as usize,
        cfg.cell.rate_hz,
        swapped,
        generation,
    )
    .map_err(ProcessError::Other)?;
    let describe = match &model_name {
        Some(m) => format!("{} generation={generation} model={m}", detector.describe()),
        None => detector.describe(),
    };
    let mut classifier = Classifier::new(detector, cfg.robot.backend, describe);
    // Said once: without torque input no state is decided (notes §38).
    if classifier.decides() {
        tracing::info!("{}", classifier.start_line());
    } else {
        tracing::warn!("{}", classifier.start_line());
    }
    ctx.set_detail(&classifier.detail());
    // Every state matters to a window: buffer a few cycles. Without torque
    // input the states are still taken (and counted as processed, which a
    // swap's readiness counts), so robot-io's publisher is read.
    let states = ctx
        .subscriber_from_with_buffer(JOINT_STATE, Source::Role(Role::RobotIo), 16)?
        .count_gaps(|s| s.seq);
    let detections = ctx.publisher(SNAP_DETECTION)?;
    ctx.ready();
    ctx.run(&[&states], |ctx, wake| {
        if wake == Wake::Input {
            let mut n = 0;
            states.for_each(|s| {
                n += 1;
                let Some(mut d) = classifier.on_state(s) else {
                    return;
                };
                d.stamp_ns = monotonic_ns();
                if d.decision == 1 {
                    tracing::info!(
                        "snap detected at state {} (p = {:.3})",
                        s.seq,
                        d.probability
                    );
                }
                detections.send(&d);
            });
            ctx.processed(n as u64);
        } else {
            ctx.set_detail(&classifier.detail());
        }
        Flow::Continue
    })
}
