//! Prints the summary of every Paper II variant:
//! `cargo run -p motion --release --example paper2_summary [filter_hz]`.

use motion::control::Law;
use motion::paper2::{PerturbationKind, ScenarioConfig, run};

fn main() {
    let filter: Option<f64> = std::env::args().nth(1).and_then(|a| a.parse().ok());
    for (law, realistic, delay) in [
        (Law::TwoDof, false, None),
        (Law::Baseline, false, None),
        (Law::TwoDof, true, None),
        (Law::Baseline, true, None),
        (Law::TwoDof, true, Some(25)),
        (Law::Baseline, false, Some(4)),
        (Law::Baseline, true, Some(4)),
    ] {
        for pert in [
            PerturbationKind::None,
            PerturbationKind::Stop,
            PerturbationKind::Move,
        ] {
            let mut cfg = ScenarioConfig::new(law, pert, realistic);
            if let Some(d) = delay {
                cfg = cfg.with_delay(d);
            }
            if realistic && filter.is_some() {
                cfg.velocity_filter_hz = filter;
            }
            let r = run(&cfg);
            let s = r.summary;
            println!(
                "{law:?} realistic={realistic} delay={} {pert:?}: peak|ydd_r|={:.3} peak|ydd_c|={:.3} peak|ydd_u|={:.3} final|ya-g|={:.2e} max tau_a/tau={:.1} diverged={} at {:?}",
                cfg.conditions.delay_samples,
                s.peak_abs_ydd_r,
                s.peak_abs_ydd_c,
                s.peak_abs_ydd_u,
                s.final_abs_error,
                s.max_tau_ratio,
                s.diverged,
                s.diverged_at
            );
        }
    }
}
