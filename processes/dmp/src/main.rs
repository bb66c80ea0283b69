//! dmp: wakes on every joint state and answers it with a motion reference.

use std::process::ExitCode;

use dmp_process::generator::{Generator, Mode};
use dmp_process::sequencer::Sequencer;
use motion::coupled::CouplingParams;
use runtime::clock::monotonic_ns;
use runtime::config::RobotSection;
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::services::{JOINT_STATE, MOTION_REFERENCE};

fn main() -> ExitCode {
    runtime::process::main("dmp", run)
}

fn sequencer(cfg: &runtime::CellConfig) -> Result<Sequencer, ProcessError> {
    let primitives = dmp_process::load_primitives(cfg).map_err(ProcessError::BadInput)?;
    let coupling = CouplingParams {
        alpha_e: cfg.dmp.alpha_e,
        k_c: cfg.dmp.k_c,
        k_t: cfg.dmp.k_t,
    };
    Ok(Sequencer::new(primitives, coupling, cfg.dt()))
}

fn run(ctx: &mut ProcessContext) -> Result<(), ProcessError> {
    let cfg = ctx.config().dmp.clone();
    let mode = match cfg.mode.as_str() {
        "sine" => Mode::Sine {
            amplitude: RobotSection::per_joint(&cfg.sine_amplitude, ctx.config().robot.joints),
            period: cfg.sine_period_s,
        },
        "tasks" => Mode::Tasks(Box::new(sequencer(ctx.config())?)),
        _ => Mode::Hold,
    };
    let mut generator = Generator::new(mode);
    let states = ctx.node().subscriber(JOINT_STATE)?;
    let references = ctx.node().publisher(MOTION_REFERENCE)?;
    ctx.ready();
    ctx.run(&[&states], |ctx, wake| {
        if wake == Wake::Input
            && let Some(state) = states.latest()
        {
            let rx = monotonic_ns();
            let faults = generator.faults();
            let mut reference = generator.step(&state);
            if generator.faults() > faults {
                ctx.fault();
                tracing::warn!(
                    "state {} rejected: non-finite or bad joint count",
                    state.seq
                );
            }
            reference.trace.state_tx_ns = state.stamp_ns;
            reference.trace.dmp_rx_ns = rx;
            reference.trace.dmp_tx_ns = monotonic_ns();
            references.send(&reference);
            ctx.processed(1);
        }
        Flow::Continue
    })
}
