//! `snapcell bench` and its internal echo side, `snapcell bench-pong`.

use std::process::ExitCode;

use tools::bench;

use crate::cli::BenchArgs;
use crate::config_cmd::Source;

/// Measures the cell of `a.config` (or the built-in default) once per
/// load, prints the summary and writes the report and plot asked for.
pub fn run(a: BenchArgs) -> ExitCode {
    if let Some(d) = a.soak {
        return soak(a, d);
    }
    let loads = match bench::Load::parse(&a.load) {
        Ok(l) => l,
        Err(e) => return crate::usage(&e),
    };
    let robot = match tools::egm_bench::RobotSource::parse(&a.robot) {
        Ok(r) => r,
        Err(e) => return crate::usage(&format!("--robot: {e}")),
    };
    let source = Source::from_arg(a.config);
    let config = match source.load() {
        Ok(c) => c,
        Err(e) => return crate::fail(&e.to_string()),
    };
    let opts = bench::BenchOptions {
        config,
        config_name: source.name(),
        duration: a.duration,
        loads,
        busy_poll: a.busy_poll,
        pin: a.pin,
        hop_trace: a.hop_trace,
        robot,
        egm_robot_exe: None,
    };
    let report = match bench::run(&opts) {
        Ok(r) => r,
        Err(e) => return crate::fail(&e),
    };
    print!("{}", bench::summary(&report));
    if let Some(p) = &a.json {
        let text = serde_json::to_string_pretty(&report).expect("report serialises");
        if let Err(e) = supervisor::report::write_atomic(p, text.as_bytes()) {
            return crate::fail(&format!("cannot write {}: {e}", p.display()));
        }
    }
    if let Some(p) = &a.plot
        && let Err(e) = bench::plot(&report, p)
    {
        return crate::fail(&format!("cannot draw {}: {e}", p.display()));
    }
    ExitCode::SUCCESS
}

/// `snapcell bench --soak DURATION`.
fn soak(a: BenchArgs, duration: std::time::Duration) -> ExitCode {
    if a.fault_every.is_zero() || a.fault_every > duration {
        return crate::usage("--fault-every must be above 0 and at most the soak's duration");
    }
    let source = Source::from_arg(a.config);
    let config = match source.load() {
        Ok(c) => c,
        Err(e) => return crate::fail(&e.to_string()),
    };
    let opts = tools::soak::SoakOptions {
        config,
        config_name: source.name(),
        duration,
        fault_every: a.fault_every,
    };
    let report = match tools::soak::run(&opts) {
        Ok(r) => r,
        Err(e) => return crate::fail(&e),
    };
    print!("{}", tools::soak::summary(&report));
    if let Some(p) = &a.json {
        let text = serde_json::to_string_pretty(&report).expect("report serialises");
        if let Err(e) = supervisor::report::write_atomic(p, text.as_bytes()) {
            return crate::fail(&format!("cannot write {}: {e}", p.display()));
        }
    }
    if report.report.ok && report.report.misses_judged.unexcused == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// The echo side of the event wake-up limit, started by `bench` itself.
pub fn wake_pong(fd: i32) -> ExitCode {
    match tools::limit::pong_main(fd) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("snapcell bench-wake-pong: {e}");
            ExitCode::from(1)
        }
    }
}

/// The echo side of the raw-hop baseline, started by `bench` itself.
pub fn pong(service: &str, busy: bool, hop_trace: bool) -> ExitCode {
    match tools::raw_hop::pong_main(service, busy, hop_trace) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("snapcell bench-pong: {e}");
            ExitCode::from(1)
        }
    }
}
