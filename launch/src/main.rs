//! `snapcell`: run, inspect and command a cell.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use launch::supervisor::{self, UpError, UpOptions};
use runtime::config::CellConfig;
use runtime::ipc::IpcError;

const EXIT_USAGE: u8 = 2;

#[derive(Parser)]
#[command(
    name = "snapcell",
    version,
    about = "A runtime for robot assembly cells"
)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Start the cell and supervise it until Ctrl-C, `snapcell ctl stop` or --duration.
    Up {
        /// The cell config.
        #[arg(default_value = "config/cell.toml")]
        config: PathBuf,
        /// Instance name (overrides cell.instance): separates cells on one machine.
        #[arg(long)]
        instance: Option<String>,
        /// No terminal UI: log to stderr (the only mode for now).
        #[arg(long)]
        headless: bool,
        /// Stop after this long, e.g. 10s, 500ms, 2m.
        #[arg(long, value_parser = parse_duration)]
        duration: Option<Duration>,
        /// Write a JSON report of the run here.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Validate a config file and print the start order.
    Check {
        /// The cell config.
        #[arg(default_value = "config/cell.toml")]
        config: PathBuf,
    },
    /// Show the processes of a running cell.
    Status {
        /// Instance name.
        #[arg(long, default_value = "default")]
        instance: String,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Send a command to a running cell (`status`, `stop`).
    Ctl {
        /// Instance name.
        #[arg(long, default_value = "default")]
        instance: String,
        /// The command and its arguments.
        #[arg(required = true, num_args = 1..)]
        words: Vec<String>,
    },
}

fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let split = s
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(s.len());
    let (num, unit) = s.split_at(split);
    let v: f64 = num
        .parse()
        .map_err(|_| format!("'{s}' is not a duration (e.g. 10s, 500ms, 2m)"))?;
    let secs = match unit {
        "ms" => v / 1000.0,
        "s" | "" => v,
        "m" | "min" => v * 60.0,
        "h" => v * 3600.0,
        _ => return Err(format!("'{s}': unknown unit '{unit}' (use ms, s, m or h)")),
    };
    if !(secs.is_finite() && secs > 0.0) {
        return Err(format!("'{s}' must be a positive duration"));
    }
    Ok(Duration::from_secs_f64(secs))
}

fn main() -> ExitCode {
    runtime::process::init_tracing();
    let cli = Cli::parse();
    match cli.command {
        Cmd::Up {
            config,
            instance,
            headless: _,
            duration,
            report,
        } => {
            let opts = UpOptions {
                config,
                instance,
                duration,
                report,
            };
            match supervisor::up(&opts) {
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
                        UpError::Config(_) | UpError::Usage(_) => ExitCode::from(EXIT_USAGE),
                        _ => ExitCode::from(1),
                    }
                }
            }
        }
        Cmd::Check { config } => match CellConfig::load(&config) {
            Ok(c) => {
                println!(
                    "{}: ok; instance '{}', {} joints at {} Hz; start order: {}",
                    config.display(),
                    c.cell.instance,
                    c.robot.joints,
                    c.cell.rate_hz,
                    c.start_order().join(" -> ")
                );
                ExitCode::SUCCESS
            }
            Err(e) => {
                eprintln!("snapcell: error: {e}");
                ExitCode::from(EXIT_USAGE)
            }
        },
        Cmd::Status { instance, json } => ctl(&instance, "status", |resp| {
            if json {
                println!("{}", console::render_json(&resp.cell));
            } else {
                print!("{}", console::render_table(&resp.cell));
            }
        }),
        Cmd::Ctl { instance, words } => ctl(&instance, &words.join(" "), |resp| {
            println!("{}", resp.message);
        }),
    }
}

fn ctl(instance: &str, line: &str, show: impl FnOnce(&shared_types::CommandResponse)) -> ExitCode {
    if let Err(m) = shared_types::services::validate_instance(instance) {
        eprintln!("snapcell: error: --instance: {m}");
        return ExitCode::from(EXIT_USAGE);
    }
    let result = console::Console::connect(instance).and_then(|c| c.call(line));
    match result {
        Ok(resp) if resp.ok != 0 => {
            show(&resp);
            ExitCode::SUCCESS
        }
        Ok(resp) => {
            eprintln!("snapcell: the cell refused '{line}': {}", resp.message);
            ExitCode::from(EXIT_USAGE)
        }
        Err(e @ IpcError::NoCell(_)) => {
            eprintln!("snapcell: error: {e}");
            ExitCode::from(1)
        }
        Err(e) => {
            eprintln!("snapcell: error: {e}");
            ExitCode::from(1)
        }
    }
}
