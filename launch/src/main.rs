//! `snapcell`: run, inspect and command a cell.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::{Parser, Subcommand};
use motion::paper2::PerturbationKind;
use runtime::config::CellConfig;
use runtime::ipc::IpcError;
use supervisor::{UpError, UpOptions};
use tools::{bench, sim};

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
    /// Run the cell's cores in one process, faster than real time, deterministic for a seed.
    ///
    /// `snapcell sim paper2 ...` runs Paper II's scenario; `snapcell sim --config cell.toml`
    /// runs any cell config (its dmp tasks, conditions and perturbations).
    Sim {
        /// Built-in scenario: `paper2`.
        scenario: Option<String>,
        /// A cell config to simulate instead of a built-in scenario.
        #[arg(long, conflicts_with = "scenario")]
        config: Option<PathBuf>,
        /// paper2: control law, `twodof` or `baseline`.
        #[arg(long, default_value = "twodof")]
        controller: String,
        /// paper2: `none`, `stop` (the arm is held 2–3 s) or `move` (pushed at 0.15 m/s).
        #[arg(long, default_value = "none")]
        perturbation: String,
        /// paper2: realistic conditions (1 mm noise, 1 mm slow error, 1 mm/s velocity noise, 12 ms delay).
        #[arg(long)]
        noise: bool,
        /// paper2: measurement delay in samples of 4 ms (overrides the default of the conditions).
        #[arg(long)]
        delay_samples: Option<u32>,
        /// paper2: seed of the arm's noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Cycles to simulate (paper2: 2N = 2100).
        #[arg(long)]
        steps: Option<usize>,
        /// Joint to record.
        #[arg(long, default_value_t = 0)]
        joint: usize,
        /// CSV of every cycle: t, y_a, y_c, y_u, ydd_r, ydd_c, ydd_u, e, tau_a, y_m.
        #[arg(long)]
        out: Option<PathBuf>,
        /// JSON summary: peak |ydd_r|, final |y_a - g|, diverged, max tau_a/tau.
        #[arg(long)]
        json: Option<PathBuf>,
        /// SVG of the paper's two-panel figure (positions; accelerations).
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// Measure the 250 Hz path on this machine against the raw iceoryx2 hop
    /// and the same cores in one process; report JSON and a latency plot.
    Bench {
        /// The cell config to measure.
        #[arg(long, default_value = "config/cell.toml")]
        config: PathBuf,
        /// Duration of each load's run, e.g. 30s.
        #[arg(long, default_value = "30s", value_parser = parse_duration)]
        duration: Duration,
        /// Load(s), comma-separated: none, cpu, classifier-stall, logger-heavy, or all.
        #[arg(long, default_value = "none")]
        load: String,
        /// Busy-poll instead of sleeping on events (a whole core per process).
        #[arg(long)]
        busy_poll: bool,
        /// Pin the path processes to the last CPU, the others to the rest.
        #[arg(long)]
        pin: bool,
        /// Write the report here.
        #[arg(long)]
        json: Option<PathBuf>,
        /// Write the latency histogram (SVG) here.
        #[arg(long)]
        plot: Option<PathBuf>,
    },
    /// (internal) The echo side of the raw-hop baseline.
    #[command(hide = true)]
    BenchPong {
        /// Service name prefix.
        #[arg(long)]
        service: String,
        /// Busy-poll instead of waiting on events.
        #[arg(long)]
        busy: bool,
    },
    /// Train a snap-fit detector (Paper III's RNN) and write its model file.
    ///
    /// Trains on recorded presses (--data, CSV) or on synthetic ones. Without
    /// --window, the paper's search chooses n_pre and n_post.
    Train {
        /// Write the model file here (atomically).
        #[arg(long)]
        out: PathBuf,
        /// Recorded presses: CSV '# snapcell presses v1', header episode,snap,tau0,...
        #[arg(long)]
        data: Option<PathBuf>,
        /// Synthetic presses that snap (without --data).
        #[arg(long, default_value_t = 200)]
        snaps: usize,
        /// Synthetic presses that touch and never snap (hard negatives).
        #[arg(long, default_value_t = 40)]
        touches: usize,
        /// Joints of the synthetic arm (6 or 7).
        #[arg(long, default_value_t = 7)]
        joints: usize,
        /// Seed of the synthetic presses and of the initial weights.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The window as N_PRE,N_POST (e.g. 5,3); without it, the paper's search.
        #[arg(long)]
        window: Option<String>,
        /// Epochs of Adam per model.
        #[arg(long, default_value_t = 250)]
        epochs: usize,
        /// Sample rate of the --data presses (Hz); the model fits only a cell at this rate.
        #[arg(long, default_value_t = 250)]
        rate_hz: u32,
        /// Write the presses trained on as CSV (the --data format) here.
        #[arg(long)]
        export: Option<PathBuf>,
        /// Write a JSON report (every model tried, live result) here.
        #[arg(long)]
        report: Option<PathBuf>,
    },
    /// Validate a config file and print the start order.
    Check {
        /// The cell config.
        #[arg(default_value = "config/cell.toml")]
        config: PathBuf,
    },
    /// The terminal console of a running cell: processes, the 250 Hz path,
    /// the snap-fit detector, and a command line (q quits).
    Console {
        /// Instance name.
        #[arg(long, default_value = "default")]
        instance: String,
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
    /// Hot-swap the classifier of a running cell onto a new model file;
    /// returns when the new generation has taken over (or the swap failed).
    Swap {
        /// Instance name.
        #[arg(long, default_value = "default")]
        instance: String,
        /// The model file (from `snapcell train`).
        model: PathBuf,
        /// How long to wait for the new generation to take over (the cell
        /// itself gives up after its `ready_timeout_ms` and says so sooner).
        #[arg(long, default_value = "60s", value_parser = parse_duration)]
        timeout: Duration,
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
        Cmd::Sim {
            scenario,
            config,
            controller,
            perturbation,
            noise,
            delay_samples,
            seed,
            steps,
            joint,
            out,
            json,
            plot,
        } => {
            let setup =
                match (scenario.as_deref(), &config) {
                    (Some("paper2"), None) => {
                        let p = match perturbation.as_str() {
                            "none" => PerturbationKind::None,
                            "stop" => PerturbationKind::Stop,
                            "move" => PerturbationKind::Move,
                            other => {
                                return usage(&format!(
                                    "--perturbation '{other}': use none, stop or move"
                                ));
                            }
                        };
                        if !matches!(controller.as_str(), "twodof" | "baseline") {
                            return usage(&format!(
                                "--controller '{controller}': use twodof or baseline"
                            ));
                        }
                        Ok((
                            sim::paper2_config(&controller, p, noise, delay_samples, seed),
                            sim::paper2_primitives(),
                            steps.unwrap_or(2100),
                            format!(
                                "paper2: {controller}, {perturbation}{}",
                                if noise { ", noise + delay" } else { "" }
                            ),
                        ))
                    }
                    (None, Some(path)) => CellConfig::load(path)
                        .map_err(|e| e.to_string())
                        .and_then(|cfg| {
                            let prims = dmp_process::load_primitives(&cfg)?;
                            Ok((
                                cfg,
                                prims,
                                steps.unwrap_or(2500),
                                path.display().to_string(),
                            ))
                        }),
                    (Some(other), None) => {
                        return usage(&format!(
                            "unknown scenario '{other}'; known: paper2 (or --config FILE)"
                        ));
                    }
                    _ => return usage("name a scenario (paper2) or --config FILE"),
                };
            let (cfg, prims, steps, title) = match setup {
                Ok(s) => s,
                Err(e) => {
                    eprintln!("snapcell: error: {e}");
                    return ExitCode::from(EXIT_USAGE);
                }
            };
            let run = match sim::run(&cfg, prims, steps, joint) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("snapcell: error: {e}");
                    return ExitCode::from(EXIT_USAGE);
                }
            };
            let s = &run.summary;
            println!(
                "{title}: {} steps, peak |ydd_r| {:.2}, final |y_a - g| {:.2e}, max tau_a/tau {:.1}, {}",
                s.steps,
                s.peak_abs_ydd_r,
                s.final_abs_error,
                s.max_tau_ratio,
                if s.diverged { "DIVERGED" } else { "stable" }
            );
            let written = out
                .as_ref()
                .map(|p| sim::write_csv(&run.rows, p).map_err(|e| format!("{}: {e}", p.display())))
                .transpose()
                .and_then(|_| {
                    json.as_ref()
                        .map(|p| {
                            let text = serde_json::to_string_pretty(s).expect("summary serialises");
                            supervisor::report::write_atomic(p, text.as_bytes())
                                .map_err(|e| format!("{}: {e}", p.display()))
                        })
                        .transpose()
                })
                .and_then(|_| {
                    plot.as_ref()
                        .map(|p| tools::plot::plot_run(&run.rows, &title, p).map_err(|e| e.to_string()))
                        .transpose()
                });
            match written {
                Ok(_) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("snapcell: error: cannot write {e}");
                    ExitCode::from(1)
                }
            }
        }
        Cmd::Bench {
            config,
            duration,
            load,
            busy_poll,
            pin,
            json,
            plot,
        } => {
            let loads = match bench::Load::parse(&load) {
                Ok(l) => l,
                Err(e) => return usage(&e),
            };
            let opts = bench::BenchOptions {
                config,
                duration,
                loads,
                busy_poll,
                pin,
            };
            let report = match bench::run(&opts) {
                Ok(r) => r,
                Err(e) => {
                    eprintln!("snapcell: error: {e}");
                    return ExitCode::from(1);
                }
            };
            print!("{}", bench::summary(&report));
            if let Some(p) = &json {
                let text = serde_json::to_string_pretty(&report).expect("report serialises");
                if let Err(e) = supervisor::report::write_atomic(p, text.as_bytes()) {
                    eprintln!("snapcell: error: cannot write {}: {e}", p.display());
                    return ExitCode::from(1);
                }
            }
            if let Some(p) = &plot
                && let Err(e) = bench::plot(&report, p)
            {
                eprintln!("snapcell: error: cannot draw {}: {e}", p.display());
                return ExitCode::from(1);
            }
            ExitCode::SUCCESS
        }
        Cmd::BenchPong { service, busy } => match tools::raw_hop::pong_main(&service, busy) {
            Ok(()) => ExitCode::SUCCESS,
            Err(e) => {
                eprintln!("snapcell bench-pong: {e}");
                ExitCode::from(1)
            }
        },
        Cmd::Train {
            out,
            data,
            snaps,
            touches,
            joints,
            seed,
            window,
            epochs,
            rate_hz,
            export,
            report,
        } => {
            if !(joints == 6 || joints == 7) {
                return usage(&format!("--joints {joints}: the synthetic arm has 6 or 7"));
            }
            if data.is_none() && snaps < 2 {
                return usage("--snaps: at least 2 (one per half)");
            }
            let window = match window
                .as_deref()
                .map(tools::train::parse_window)
                .transpose()
            {
                Ok(w) => w,
                Err(e) => return usage(&e),
            };
            let args = tools::train::TrainArgs {
                out,
                data,
                synth: snapfit::synth::SynthConfig {
                    seed,
                    joints,
                    snaps,
                    touches,
                    ..Default::default()
                },
                window,
                epochs,
                seed,
                rate_hz,
                export,
            };
            match tools::train::run(&args) {
                Ok(r) => {
                    print!("{}", tools::train::table(&r));
                    if let Some(p) = &report {
                        let text = serde_json::to_string_pretty(&r).expect("report serialises");
                        if let Err(e) = supervisor::report::write_atomic(p, text.as_bytes()) {
                            eprintln!("snapcell: error: cannot write {}: {e}", p.display());
                            return ExitCode::from(1);
                        }
                    }
                    ExitCode::SUCCESS
                }
                Err(e) => {
                    eprintln!("snapcell: error: {e}");
                    ExitCode::from(EXIT_USAGE)
                }
            }
        }
        Cmd::Check { config } => match CellConfig::load(&config)
            .map_err(|e| e.to_string())
            .and_then(|c| {
                // The files the config names, as `up` checks them.
                if c.dmp.mode == "tasks" {
                    dmp_process::load_primitives(&c)
                        .map_err(|m| format!("{}: dmp.tasks: {m}", config.display()))?;
                }
                if c.classifier.detector == "rnn"
                    && let Some(m) = &c.classifier.model
                {
                    classifier::detector::load_model(m, c.robot.joints as usize, c.cell.rate_hz)
                        .map_err(|e| format!("{}: classifier.model: {e}", config.display()))?;
                }
                Ok(c)
            }) {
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
        Cmd::Console { instance } => {
            if let Err(m) = shared_types::services::validate_instance(&instance) {
                return usage(&format!("--instance: {m}"));
            }
            match console::tui::run(&instance) {
                Ok(()) => ExitCode::SUCCESS,
                Err(e) => {
                    eprintln!("snapcell console: error: {e}");
                    ExitCode::from(1)
                }
            }
        }
        Cmd::Status { instance, json } => ctl(&instance, "status", |resp| {
            if json {
                println!("{}", console::render_json(&resp.cell));
            } else {
                print!("{}", console::render_table(&resp.cell));
            }
        }),
        Cmd::Swap {
            instance,
            model,
            timeout,
        } => swap(&instance, &model, timeout),
        Cmd::Ctl {
            instance,
            mut words,
        } => {
            // A file names a place on the client's side: send it absolute.
            if words.len() == 3
                && matches!(
                    (words[0].as_str(), words[1].as_str()),
                    ("dmp", "run") | ("swap", _)
                )
                && let Ok(abs) = std::path::absolute(&words[2])
            {
                words[2] = abs.display().to_string();
            }
            ctl(&instance, &words.join(" "), |resp| {
                println!("{}", resp.message);
            })
        }
    }
}

/// `snapcell swap`: asks for the swap, then watches the classifier until
/// the new generation runs (its heartbeat says so) or the swap failed.
fn swap(instance: &str, model: &std::path::Path, timeout: Duration) -> ExitCode {
    if let Err(m) = shared_types::services::validate_instance(instance) {
        return usage(&format!("--instance: {m}"));
    }
    let abs = std::path::absolute(model).unwrap_or_else(|_| model.to_path_buf());
    let console = match console::Console::connect(instance) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("snapcell: error: {e}");
            return ExitCode::from(1);
        }
    };
    let line = format!("swap classifier {}", abs.display());
    let generation = match console.call(&line) {
        Ok(r) if r.ok != 0 => {
            println!("{}", r.message);
            let generation = r
                .message
                .as_str()
                .split("(generation ")
                .nth(1)
                .and_then(|s| s.split(')').next())
                .and_then(|g| g.parse::<u32>().ok());
            match generation {
                Some(g) => g,
                None => {
                    eprintln!("snapcell: error: the cell's answer names no generation");
                    return ExitCode::from(1);
                }
            }
        }
        Ok(r) => {
            eprintln!("snapcell: the cell refused the swap: {}", r.message);
            return ExitCode::from(EXIT_USAGE);
        }
        Err(e) => {
            eprintln!("snapcell: error: {e}");
            return ExitCode::from(1);
        }
    };
    // The cell's status answer tells how the last swap ended.
    let took_over = format!("last swap: generation {generation} took over");
    let failed = format!("last swap: generation {generation} failed");
    let t = std::time::Instant::now();
    while t.elapsed() < timeout {
        std::thread::sleep(Duration::from_millis(50));
        let Ok(r) = console.call("status") else {
            continue;
        };
        let message = r.message.as_str();
        if message.contains(&took_over) {
            let cell = &r.cell;
            let detail = cell.processes[..cell.n_processes as usize]
                .iter()
                .find(|p| p.name.as_str() == "classifier")
                .map(|p| format!("pid {}: {}", p.pid, p.detail.as_str()))
                .unwrap_or_default();
            println!("generation {generation} runs ({detail})");
            return ExitCode::SUCCESS;
        }
        if message.contains(&failed) {
            let why = message.split("last swap: ").nth(1).unwrap_or(message);
            eprintln!("snapcell: error: the swap failed: {why}; the old generation runs on");
            return ExitCode::from(1);
        }
    }
    eprintln!(
        "snapcell: error: generation {generation} did not take over within {:.0} s (see `snapcell status` and the launcher's log)",
        timeout.as_secs_f64()
    );
    ExitCode::from(1)
}

fn usage(message: &str) -> ExitCode {
    eprintln!("snapcell: error: {message}");
    ExitCode::from(EXIT_USAGE)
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
