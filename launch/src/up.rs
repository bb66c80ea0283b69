//! `snapcell up`: start the cell and supervise it.

use std::process::ExitCode;

use supervisor::{UpError, UpOptions};

use crate::cli::UpArgs;
use crate::config_cmd::Source;

/// Runs the cell of `args.config` (or the built-in default) until Ctrl-C,
/// `snapcell ctl stop` or `--duration`, and prints a one-line summary.
/// `--headless` changes nothing: the launcher never opens a terminal UI.
pub fn run(args: UpArgs) -> ExitCode {
    let source = Source::from_arg(args.config);
    let opts = UpOptions {
        config: source.name(),
        instance: args.instance,
        duration: args.duration,
        report: args.report,
    };
    let result = source
        .load()
        .map_err(UpError::from)
        .and_then(|cfg| supervisor::up_config(cfg, &opts));
    match result {
        Ok(r) => {
            println!(
                "cell '{}' stopped ({}): {} cycles, {} misses ({} excused by host stalls the canary saw), {} overruns (max {:.2} ms), state->command p50 {:.0} us p99 {:.0} us",
                r.instance,
                r.ended_by,
                r.cycles,
                r.misses,
                r.misses_judged.excused,
                r.overruns.count,
                r.overruns.max_ms,
                r.state_to_command_us.p50,
                r.state_to_command_us.p99
            );
            if let Some(l) = &r.robot_link {
                println!(
                    "robot link: {} received, {} lost, {} reordered, {} duplicated, {} malformed, {} foreign, {} late cycles, {} silences; answer p50 {:.0} us p99 {:.0} us max {:.0} us",
                    l.received,
                    l.lost,
                    l.reordered,
                    l.duplicated,
                    l.malformed,
                    l.foreign,
                    l.read_timeouts,
                    l.silences,
                    l.answer_latency_us.p50,
                    l.answer_latency_us.p99,
                    l.answer_latency_us.max
                );
            }
            if let Some(s) = &r.press_summary {
                println!("{}", s.line());
            }
            if r.ok {
                ExitCode::SUCCESS
            } else {
                // Only a critical process that failed for good ends a run
                // that is not ok.
                eprintln!("snapcell: {}; the cell ended in safe stop", r.ended_by);
                ExitCode::from(supervisor::up::EXIT_CRITICAL_FAILED)
            }
        }
        Err(e) => {
            eprintln!("snapcell: error: {e}");
            match e {
                UpError::Config(_)
                | UpError::Usage(_)
                | UpError::RunDir(_)
                | UpError::Locked(runtime::instance_lock::LockError::Held { .. })
                | UpError::AlreadyRunning { .. } => ExitCode::from(crate::EXIT_USAGE),
                _ => ExitCode::from(1),
            }
        }
    }
}
