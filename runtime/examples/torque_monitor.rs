//! A complete process of the cell in a few lines: watches the joint torques
//! and publishes, as a snap detection, when their RMS over the last 25
//! samples exceeds a limit. Add it to a cell with
//!
//! ```toml
//! [processes.torque-monitor]
//! binary = "../target/debug/examples/torque_monitor"
//! ```
//!
//! A process of your own takes its settings from a section of its own,
//! `[ext.NAME]`: the launcher hands the whole config to every process
//! without looking inside the ext sections, and the process reads its
//! section as a type it defines with `CellConfig::ext`. An error names the
//! key (`ext.torque-monitor.limit_nm`) and stops the process with exit 2;
//! without the section the defaults apply. Here, the limit:
//!
//! ```toml
//! [ext.torque-monitor]
//! limit_nm = 8.0      # RMS torque above which a snap is reported (Nm)
//! ```

use std::process::ExitCode;

use runtime::{Flow, Wake};
use shared_types::services::{JOINT_STATE, SNAP_DETECTION};
use shared_types::{FixedStr, SnapDetection};

const WINDOW: usize = 25;

/// The section `[ext.torque-monitor]`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Settings {
    /// RMS torque above which a snap is reported (Nm).
    #[serde(default = "default_limit")]
    limit_nm: f64,
}

fn default_limit() -> f64 {
    5.0
}

fn main() -> ExitCode {
    runtime::process::main("torque-monitor", |ctx| {
        let settings: Option<Settings> = ctx.config().ext("torque-monitor")?;
        let limit_nm = settings.map_or_else(default_limit, |s| s.limit_nm);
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
                        probability: (rms / limit_nm).min(1.0),
                        // It decides where the score saturates.
                        threshold: 1.0,
                        decision: u32::from(rms > limit_nm),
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
