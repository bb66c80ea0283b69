//! logger: drains every topic ten times a second, counts, and (with
//! `logger.directory`) records every sample as CSV lines, synced to disk.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::process::ExitCode;

use logger::SeqCounter;
use runtime::{Flow, ProcessContext, ProcessError, Wake};
use shared_types::services::{JOINT_COMMAND, JOINT_STATE, MOTION_REFERENCE, SNAP_DETECTION};

fn main() -> ExitCode {
    runtime::process::main("logger", run)
}

/// The CSV files of a recording.
struct Recording {
    files: [BufWriter<File>; 4],
}

impl Recording {
    fn open(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let open = |name: &str, header: &str| -> std::io::Result<BufWriter<File>> {
            let mut f = BufWriter::new(File::create(dir.join(name))?);
            writeln!(f, "{header}")?;
            Ok(f)
        };
        Ok(Self {
            files: [
                open("joint_state.csv", "seq,stamp_ns,mode,q,qd,tau")?,
                open(
                    "motion_reference.csv",
                    "state_seq,status,phase,tau_a,y,yd,ydd",
                )?,
                open("joint_command.csv", "state_seq,safe_stop,qdd")?,
                open(
                    "snap_detection.csv",
                    "state_seq,probability,decision,detector",
                )?,
            ],
        })
    }

    fn sync(&mut self) -> std::io::Result<()> {
        for f in &mut self.files {
            f.flush()?;
            f.get_ref().sync_data()?;
        }
        Ok(())
    }
}

fn joined(v: &[f64]) -> String {
    v.iter().map(f64::to_string).collect::<Vec<_>>().join(" ")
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
    let mut recording = match &ctx.config().logger.directory {
        Some(dir) => match Recording::open(dir) {
            Ok(rec) => {
                tracing::info!("recording every topic to {}", dir.display());
                Some(rec)
            }
            Err(e) => {
                tracing::error!("cannot record to {}: {e}; counting only", dir.display());
                ctx.fault();
                None
            }
        },
        None => None,
    };
    ctx.ready();
    // Woken by the ticks only: drains ~25 cycles of samples each time,
    // well within the 256-sample buffers, and costs 10 wake-ups a second.
    ctx.run(&[], |ctx, wake| {
        if wake != Wake::Tick {
            return Flow::Continue;
        }
        let mut failed = None;
        let mut w = |i: usize, line: String, rec: &mut Option<Recording>| {
            if let Some(rec) = rec
                && let Err(e) = writeln!(rec.files[i], "{line}")
            {
                failed = Some(e);
            }
        };
        let n = states.for_each(|x| {
            s.record(x.seq);
            let k = x.n_joints as usize;
            w(
                0,
                format!(
                    "{},{},{},{},{},{}",
                    x.seq,
                    x.stamp_ns,
                    x.mode,
                    joined(&x.q[..k]),
                    joined(&x.qd[..k]),
                    joined(&x.tau[..k])
                ),
                &mut recording,
            );
        }) + references.for_each(|x| {
            r.record(x.state_seq);
            let k = x.n_joints as usize;
            w(
                1,
                format!(
                    "{},{},{},{},{},{},{}",
                    x.state_seq,
                    x.status,
                    x.phase,
                    x.tau_a,
                    joined(&x.y[..k]),
                    joined(&x.yd[..k]),
                    joined(&x.ydd[..k])
                ),
                &mut recording,
            );
        }) + commands.for_each(|x| {
            c.record(x.state_seq);
            let k = x.n_joints as usize;
            w(
                2,
                format!("{},{},{}", x.state_seq, x.safe_stop, joined(&x.qdd[..k])),
                &mut recording,
            );
        }) + detections.for_each(|x| {
            d.record(x.state_seq);
            w(
                3,
                format!(
                    "{},{},{},{}",
                    x.state_seq, x.probability, x.decision, x.detector
                ),
                &mut recording,
            );
        });
        if let Some(rec) = &mut recording
            && failed.is_none()
            && let Err(e) = rec.sync()
        {
            failed = Some(e);
        }
        if let Some(e) = failed {
            // Never back-pressure the cell: stop recording, keep counting.
            tracing::error!("recording failed: {e}; counting only from now on");
            ctx.fault();
            recording = None;
        }
        ctx.processed(n as u64);
        ctx.set_detail(&format!(
            "rx state={} ref={} cmd={} det={} dropped={}{}",
            s.received,
            r.received,
            c.received,
            d.received,
            s.dropped + r.dropped + c.dropped + d.dropped,
            if recording.is_some() {
                " recording"
            } else {
                ""
            }
        ));
        Flow::Continue
    })
}
