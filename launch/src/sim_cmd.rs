//! `snapcell sim`: the cell's cores in one process, faster than real time.

use std::process::ExitCode;

use motion::paper2::PerturbationKind;
use runtime::config::CellConfig;
use tools::sim;

use crate::cli::SimArgs;

/// What a simulation runs: the cell, its primitives, the cycles and a title.
type Setup = (CellConfig, Vec<dmp_process::sequencer::Step>, usize, String);

/// Runs the scenario or config of `a`, prints its summary and writes the
/// files asked for.
pub fn run(a: SimArgs) -> ExitCode {
    let (cfg, prims, steps, title) = match setup(&a) {
        Ok(s) => s,
        Err(code) => return code,
    };
    let run = match sim::run(&cfg, prims, steps, a.joint) {
        Ok(r) => r,
        Err(e) => return crate::usage(&e),
    };
    // A task with press steps: the same cores with the classifier's, and
    // the presses as the live report gives them.
    let presses = if cfg
        .dmp
        .tasks
        .iter()
        .any(|t| t.kind == runtime::config::TaskKind::Press)
    {
        match tools::press_sim::run(&cfg, steps) {
            Ok(p) => Some(p.presses),
            Err(e) => return crate::usage(&e),
        }
    } else {
        None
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
    if let Some(s) = presses
        .as_deref()
        .and_then(supervisor::report::PressSummary::of)
    {
        println!("{}", s.line());
    }
    let written = a
        .out
        .as_ref()
        .map(|p| sim::write_csv(&run.rows, p).map_err(|e| format!("{}: {e}", p.display())))
        .transpose()
        .and_then(|_| {
            a.json
                .as_ref()
                .map(|p| {
                    let mut v = serde_json::to_value(s).expect("summary serialises");
                    if let (Some(p), Some(o)) = (&presses, v.as_object_mut()) {
                        o.insert(
                            "presses".into(),
                            serde_json::to_value(p).expect("presses serialise"),
                        );
                    }
                    let text = serde_json::to_string_pretty(&v).expect("summary serialises");
                    supervisor::report::write_atomic(p, text.as_bytes())
                        .map_err(|e| format!("{}: {e}", p.display()))
                })
                .transpose()
        })
        .and_then(|_| {
            a.plot
                .as_ref()
                .map(|p| tools::plot::plot_run(&run.rows, &title, p).map_err(|e| e.to_string()))
                .transpose()
        });
    match written {
        Ok(_) => ExitCode::SUCCESS,
        Err(e) => crate::fail(&format!("cannot write {e}")),
    }
}

/// The setup of `a`; `Err` is a usage error, already reported.
fn setup(a: &SimArgs) -> Result<Setup, ExitCode> {
    match (a.scenario.as_deref(), &a.config) {
        (Some("paper2"), None) => {
            let p = match a.perturbation.as_str() {
                "none" => PerturbationKind::None,
                "stop" => PerturbationKind::Stop,
                "move" => PerturbationKind::Move,
                other => {
                    return Err(crate::usage(&format!(
                        "--perturbation '{other}': use none, stop or move"
                    )));
                }
            };
            let controller = &a.controller;
            if !matches!(controller.as_str(), "twodof" | "baseline") {
                return Err(crate::usage(&format!(
                    "--controller '{controller}': use twodof or baseline"
                )));
            }
            Ok((
                sim::paper2_config(controller, p, a.noise, a.delay_samples, a.seed),
                sim::paper2_primitives(),
                a.steps.unwrap_or(2100),
                format!(
                    "paper2: {controller}, {}{}",
                    a.perturbation,
                    if a.noise { ", noise + delay" } else { "" }
                ),
            ))
        }
        (None, Some(path)) => CellConfig::load(path)
            .map_err(|e| e.to_string())
            .and_then(|cfg| {
                let prims = dmp_process::load_steps(&cfg)?;
                Ok((
                    cfg,
                    prims,
                    a.steps.unwrap_or(2500),
                    path.display().to_string(),
                ))
            })
            .map_err(|e| crate::usage(&e)),
        (Some(other), None) => Err(crate::usage(&format!(
            "unknown scenario '{other}'; known: paper2 (or --config FILE)"
        ))),
        _ => Err(crate::usage("name a scenario (paper2) or --config FILE")),
    }
}
