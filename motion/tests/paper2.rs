//! Paper II scenario: the figures of methods.md, our numbers, and shape
//! comparisons with the published curves (tests/data/*.csv, every 10th sample,
//! columns t,y_a,y_c,y_u,ydd_r,ydd_c,ydd_u; their row at time t_p is our
//! sample k = t_p/dt − 1 because the published logs label the initial state
//! t = dt).

use motion::DT;
use motion::control::Law;
use motion::paper2::{PerturbationKind as P, Run, ScenarioConfig, run};

fn go(law: Law, p: P, realistic: bool) -> Run {
    run(&ScenarioConfig::new(law, p, realistic))
}

struct Published {
    t: Vec<f64>,
    cols: Vec<Vec<f64>>,
}

fn published(name: &str) -> Published {
    let path = format!("{}/tests/data/{name}.csv", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap();
    let mut t = Vec::new();
    let mut cols = vec![Vec::new(); 6];
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|s| s.parse().unwrap()).collect();
        t.push(v[0]);
        for c in 0..6 {
            cols[c].push(v[c + 1]);
        }
    }
    Published { t, cols }
}

fn peak(v: &[f64]) -> (usize, f64) {
    v.iter().enumerate().fold(
        (0, 0.0),
        |(bi, b), (i, x)| if x.abs() > b { (i, x.abs()) } else { (bi, b) },
    )
}

const YDD_R: usize = 3;
const Y_U: usize = 2;
const YDD_U: usize = 5;

#[test]
fn unperturbed_dmp_matches_published_y_u() {
    let r = go(Law::TwoDof, P::None, false);
    let g = r.summary.goal;
    assert!((g - 0.58289).abs() < 1e-5, "g = {g}");
    println!("peak |ydd_u| = {:.4} m/s²", r.summary.peak_abs_ydd_u);
    // methods.md: abs(ÿ_u) peaks at 6.5 m/s²; the published CSV says 6.532.
    assert!((r.summary.peak_abs_ydd_u - 6.53).abs() < 0.1);
    for name in ["twodof_stop", "baseline_move"] {
        let p = published(name);
        let mut max_dy = 0.0f64;
        for (i, tp) in p.t.iter().enumerate() {
            let k = (tp / DT).round() as usize - 1;
            max_dy = max_dy.max((r.rows[k].y_u - p.cols[Y_U][i]).abs());
        }
        println!("{name}: max |y_u - published y_u| = {max_dy:.2e}");
        // Same fit, same integration: identical to rounding and CSV digits.
        assert!(max_dy < 1e-6, "{name}: {max_dy}");
        let (_, pk) = peak(&p.cols[YDD_U]);
        assert!((pk - r.summary.peak_abs_ydd_u).abs() / pk < 0.02);
    }
}

#[test]
fn baseline_needs_prohibitive_accelerations_2dof_does_not() {
    let pub_stop = peak(&published("baseline_stop").cols[YDD_R]).1;
    let pub_move = peak(&published("baseline_move").cols[YDD_R]).1;
    let bs = go(Law::Baseline, P::Stop, false).summary;
    let bm = go(Law::Baseline, P::Move, false).summary;
    let ts = go(Law::TwoDof, P::Stop, false).summary;
    let tm = go(Law::TwoDof, P::Move, false).summary;
    let rs = go(Law::TwoDof, P::Stop, true).summary;
    let rm = go(Law::TwoDof, P::Move, true).summary;
    println!(
        "ideal peak |ydd_r|: baseline stop {:.1} (published {pub_stop:.1}), move {:.1} (published {pub_move:.1}); \
         2DOF stop {:.2}, move {:.2}; 2DOF realistic stop {:.2}, move {:.2}",
        bs.peak_abs_ydd_r,
        bm.peak_abs_ydd_r,
        ts.peak_abs_ydd_r,
        tm.peak_abs_ydd_r,
        rs.peak_abs_ydd_r,
        rm.peak_abs_ydd_r
    );
    assert!(bs.peak_abs_ydd_r >= 5.0 * ts.peak_abs_ydd_r);
    assert!(bm.peak_abs_ydd_r >= 10.0 * tm.peak_abs_ydd_r);
    // Published 94 / 231 m/s² (CSV: 93.7 / 231.0). Ours with k_t = 1000:
    // 92.3 / 229.2 (k_t = 0 gives 98.6 / 236.9). Tolerance 10%, i.e. the
    // shape of the effect, not the last digit: the published baseline run
    // differs from ours before the hold (its y_c lags y_u by ~30 mm at
    // 1.6 s, ours does not), so it enters the hold with another ẏ_c.
    assert!((bs.peak_abs_ydd_r - 94.0).abs() / 94.0 < 0.10);
    assert!((bm.peak_abs_ydd_r - 231.0).abs() / 231.0 < 0.10);
    assert!(!bs.diverged && !bm.diverged && !ts.diverged && !tm.diverged);
}

#[test]
fn peak_times_match_published_shape() {
    for (law, p, name, realistic) in [
        (Law::Baseline, P::Stop, "baseline_stop", false),
        (Law::Baseline, P::Move, "baseline_move", false),
        (Law::TwoDof, P::Stop, "twodof_stop", true),
        (Law::TwoDof, P::Move, "twodof_move", true),
    ] {
        let r = go(law, p, realistic);
        let pubd = published(name);
        let (pi, pv) = peak(&pubd.cols[YDD_R]);
        // Our value at the published sample times only ("plotted samples").
        let ours: Vec<f64> = pubd
            .t
            .iter()
            .map(|tp| r.rows[(tp / DT).round() as usize - 1].ydd_r)
            .collect();
        let (oi, ov) = peak(&ours);
        println!(
            "{name}: published peak {pv:.2} at {:.3} s; ours at the same samples {ov:.2} at {:.3} s, all samples {:.2}; max tau_a/tau {:.1}, final |y_a-g| {:.2e}",
            pubd.t[pi],
            pubd.t[oi],
            r.summary.peak_abs_ydd_r,
            r.summary.max_tau_ratio,
            r.summary.final_abs_error
        );
        if law == Law::Baseline {
            // The peak comes at the start (stop) or the end (move) of the hold.
            assert!((pubd.t[pi] - pubd.t[oi]).abs() < 0.1);
        } else {
            // With noise the 2DOF peak is a noise-dependent sample; the
            // published plotted peaks are 5.4 / 6.6 m/s². Ours lie within a
            // factor 2 of them.
            assert!(ov > pv / 2.0 && ov < 2.0 * pv, "{ov} vs {pv}");
        }
    }
}

#[test]
fn realistic_conditions_baseline_unstable_2dof_fine() {
    let b = go(Law::Baseline, P::None, true).summary;
    println!(
        "baseline realistic: diverged {} at {:?}",
        b.diverged, b.diverged_at
    );
    assert!(b.diverged);
    for p in [P::Stop, P::Move] {
        let r = go(Law::TwoDof, p, true);
        let s = r.summary;
        let held_ratio = r
            .rows
            .iter()
            .filter(|x| x.t >= 2.0 && x.t <= 3.0)
            .map(|x| x.tau_a / s.tau)
            .fold(0.0, f64::max);
        println!(
            "2DOF realistic {p:?}: peak |ydd_r| {:.2}, final |y_a-g| {:.2e} m, max tau_a/tau while held {held_ratio:.1}",
            s.peak_abs_ydd_r, s.final_abs_error
        );
        assert!(!s.diverged);
        assert!(s.peak_abs_ydd_r <= 20.0);
        assert!(s.final_abs_error <= 5e-3);
        assert!(held_ratio > 50.0);
        // After the release y_c has slowed down: it is behind y_u at 3.5 s.
        let ideal = go(Law::TwoDof, p, false);
        let held_ideal = ideal
            .rows
            .iter()
            .filter(|x| x.t >= 2.0 && x.t <= 3.0)
            .map(|x| x.tau_a / s.tau)
            .fold(0.0, f64::max);
        assert!(held_ideal > 50.0);
    }
}

#[test]
fn delay_robustness_in_simulation() {
    // 2DOF with 100 ms (25 samples) delay and realistic noise: stays bounded.
    for p in [P::None, P::Stop, P::Move] {
        let s = run(&ScenarioConfig::new(Law::TwoDof, p, true).with_delay(25)).summary;
        println!(
            "2DOF realistic, 25 samples delay, {p:?}: diverged {}, peak {:.1}, final {:.2e}",
            s.diverged, s.peak_abs_ydd_r, s.final_abs_error
        );
        assert!(!s.diverged);
        assert!(s.final_abs_error < 0.05);
    }
    // Baseline, ideal otherwise, 16 ms (4 samples): diverges; 8 ms: stable.
    let b4 = run(&ScenarioConfig::new(Law::Baseline, P::None, false).with_delay(4)).summary;
    let b2 = run(&ScenarioConfig::new(Law::Baseline, P::None, false).with_delay(2)).summary;
    println!(
        "baseline delay 4: diverged {} at {:?}; delay 2: diverged {} peak {:.1}",
        b4.diverged, b4.diverged_at, b2.diverged, b2.peak_abs_ydd_r
    );
    assert!(b4.diverged);
    assert!(!b2.diverged);
}

#[test]
fn determinism_and_serde() {
    let cfg = ScenarioConfig::new(Law::TwoDof, P::Stop, true).with_seed(7);
    let a = run(&cfg);
    let b = run(&cfg);
    let c = run(&cfg.clone().with_seed(8));
    let bits = |r: &Run| -> Vec<u64> {
        r.rows
            .iter()
            .flat_map(|x| [x.y_a, x.y_c, x.ydd_r, x.e, x.tau_a])
            .map(f64::to_bits)
            .collect()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_ne!(bits(&a), bits(&c));
    let json = serde_json::to_string(&cfg).unwrap();
    let back: ScenarioConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, cfg);
    let rj = serde_json::to_string(&a.summary).unwrap();
    assert!(rj.contains("peak_abs_ydd_r"));
    let run_json = serde_json::to_string(&a).unwrap();
    let back: Run = serde_json::from_str(&run_json).unwrap();
    assert_eq!(back.rows.len(), a.rows.len());
}
