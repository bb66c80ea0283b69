//! `snapcell up`: start the cell and supervise it.

use std::process::ExitCode;

use runtime::config::CellConfig;
use supervisor::report::RunReport;
use supervisor::{Supervisor, UpError, UpOptions};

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
        .and_then(|cfg| up_config(cfg, &opts));
    match result {
        Ok(r) => {
            println!(
                "cell '{}' stopped ({}): {} cycles, {} misses, {} overruns (max {:.2} ms), state->command p50 {:.0} us p99 {:.0} us",
                r.instance,
                r.ended_by,
                r.cycles,
                r.misses,
                r.overruns.count,
                r.overruns.max_ms,
                r.state_to_command_us.p50,
                r.state_to_command_us.p99
            );
            if r.ok {
                ExitCode::SUCCESS
            } else {
                eprintln!("snapcell: {}", r.ended_by);
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("snapcell: error: {e}");
            match e {
                UpError::Config(_) | UpError::Usage(_) => ExitCode::from(crate::EXIT_USAGE),
                _ => ExitCode::from(1),
            }
        }
    }
}

/// [`supervisor::up`] for a config already loaded (the built-in default
/// has no file to load): start, supervise, shut down, report.
// Interim: this belongs in the supervisor (`up` = load + this); replace it
// by the supervisor's own once it has one.
fn up_config(cfg: CellConfig, opts: &UpOptions) -> Result<RunReport, UpError> {
    let mut sup = Supervisor::prepare_config(cfg, opts)?;
    if let Err(e) = sup.start() {
        sup.abort();
        return Err(e);
    }
    let instance = sup.config().cell.instance.clone();
    tracing::info!(
        "cell '{instance}' running; `snapcell status --instance {instance}` to look, Ctrl-C to stop"
    );
    sup.supervise(opts.duration);
    sup.shutdown();
    let report = sup.report();
    if let Some(path) = &opts.report {
        report.write(path).map_err(|source| UpError::Report {
            path: path.display().to_string(),
            source,
        })?;
    }
    Ok(report)
}
