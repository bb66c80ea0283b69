//! `snapcell train`: train a snap-fit detector and write its model file.

use std::process::ExitCode;

use crate::cli::TrainArgs;

/// Trains on `a.data` or synthetic presses, prints the paper's table and
/// writes the model (and the report asked for).
pub fn run(a: TrainArgs) -> ExitCode {
    if !(a.joints == 6 || a.joints == 7) {
        return crate::usage(&format!(
            "--joints {}: the synthetic arm has 6 or 7",
            a.joints
        ));
    }
    if a.data.is_none() && a.snaps < 2 {
        return crate::usage("--snaps: at least 2 (one per half)");
    }
    let window = match a
        .window
        .as_deref()
        .map(tools::train::parse_window)
        .transpose()
    {
        Ok(w) => w,
        Err(e) => return crate::usage(&e),
    };
    let args = tools::train::TrainArgs {
        out: a.out,
        data: a.data,
        synth: snapfit::synth::SynthConfig {
            seed: a.seed,
            joints: a.joints,
            snaps: a.snaps,
            touches: a.touches,
            ..Default::default()
        },
        window,
        epochs: a.epochs,
        seed: a.seed,
        rate_hz: a.rate_hz,
        export: a.export,
    };
    match tools::train::run(&args) {
        Ok(r) => {
            print!("{}", tools::train::table(&r));
            if let Some(p) = &a.report {
                let text = serde_json::to_string_pretty(&r).expect("report serialises");
                if let Err(e) = supervisor::report::write_atomic(p, text.as_bytes()) {
                    return crate::fail(&format!("cannot write {}: {e}", p.display()));
                }
            }
            ExitCode::SUCCESS
        }
        Err(e) => crate::usage(&e),
    }
}
