use motion::control::Law;
use motion::paper2::{PerturbationKind, ScenarioConfig, run};
fn main() {
    for f in [None, Some(10.0), Some(20.0), Some(40.0)] {
        let mut c = ScenarioConfig::new(Law::TwoDof, PerturbationKind::None, true);
        c.velocity_filter_hz = f;
        let r = run(&c);
        let seg: Vec<f64> = r
            .rows
            .iter()
            .filter(|x| x.t > 0.3 && x.t < 1.2)
            .map(|x| x.ydd_r - x.ydd_c)
            .collect();
        let m = seg.iter().sum::<f64>() / seg.len() as f64;
        let sd = (seg.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / seg.len() as f64).sqrt();
        let mut c2 = ScenarioConfig::new(Law::TwoDof, PerturbationKind::None, false).with_delay(25);
        c2.velocity_filter_hz = f;
        let r2 = run(&c2);
        let late = r2
            .rows
            .iter()
            .filter(|x| x.t > 7.4)
            .map(|x| (x.y_a - x.y_c).abs())
            .fold(0.0, f64::max);
        let mid = r2
            .rows
            .iter()
            .filter(|x| x.t > 1.0 && x.t < 3.0)
            .map(|x| (x.y_a - x.y_c).abs())
            .fold(0.0, f64::max);
        println!(
            "{f:?}: realistic noise std(ydd_r-ydd_c)={sd:.3}; ideal+25: peak {:.2} tau {:.2} max|ya-yc| 1-3s {mid:.4} last1s {late:.2e} final {:.2e}",
            r2.summary.peak_abs_ydd_r, r2.summary.max_tau_ratio, r2.summary.final_abs_error
        );
    }
}
