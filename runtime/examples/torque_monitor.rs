//! A complete process of the cell in a few lines: watches the joint torques
//! and publishes, as a snap detection, when their RMS over the last 25
//! samples exceeds a limit. Add it to a cell with
//!
//! ```toml
//! [processes.torque-monitor]
//! binary = "../target/debug/examples/torque_monitor"
//! ```

use std::process::ExitCode;

use runtime::{Flow, Wake};
use shared_types::services::{JOINT_STATE, SNAP_DETECTION};
use shared_types::{FixedStr, SnapDetection};

const WINDOW: usize = 25;
const LIMIT_NM: f64 = 5.0;

fn main() -> ExitCode {
    runtime::process::main("torque-monitor", |ctx| {
        let states = ctx.node().subscriber_with_buffer(JOINT_STATE, 16)?;
        let out = ctx.node().publisher(SNAP_DETECTION)?;
        let mut window = [0.0f64; WINDOW];
        let mut k = 0usize;
        ctx.ready();
        ctx.run(&[&states], |ctx, wake| {
            if wake == Wake::Input {
                states.for_each(|s| {
                    let n = s.n_joints as usize;
                    window[k % WINDOW] = s.tau[..n].iter().map(|t| t * t).sum::<f64>() / n as f64;
                    k += 1;
                    let rms = (window.iter().sum::<f64>() / WINDOW as f64).sqrt();
                    out.send(&SnapDetection {
                        state_seq: s.seq,
                        stamp_ns: runtime::clock::monotonic_ns(),
                        probability: (rms / LIMIT_NM).min(1.0),
                        decision: u32::from(rms > LIMIT_NM),
                        model_generation: 0,
                        detections: 0,
                        detector: FixedStr::new("torque-rms"),
                    });
                    ctx.processed(1);
                });
            }
            Flow::Continue
        })
    })
}
