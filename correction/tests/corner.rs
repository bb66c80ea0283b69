//! The straight-line corner (λ near and above h(∞), where the optimal Δ²y_m
//! goes to 0, the apex of the second cone): which solver is right there, and
//! the fast path's agreement with the (polished) clarabel reference to 1e-6
//! on every case, in 1, 2 and 7 dimensions.

mod common;

use common::{Case, case};
use correction::*;
use motion::rng::Rng;

fn problem(c: &Case, lambda: f64, retain_until: Option<usize>) -> Problem<'_> {
    Problem {
        dims: c.dims,
        deficient: &c.deficient,
        corrective: &c.corrective,
        split: c.split,
        lambda,
        retain_until,
    }
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

/// Kahan-compensated sum: the objectives compared below differ in their 12th
/// to 15th digit.
fn ksum(it: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut c) = (0.0f64, 0.0f64);
    for x in it {
        let y = x - c;
        let t = s + y;
        c = (t - s) - y;
        s = t;
    }
    s
}

/// ‖y_dr − y‖ + λ‖Δ²y‖, evaluated here (not by the crate).
fn objective(ydr: &[f64], y: &[f64], d: usize, lambda: f64) -> f64 {
    let r1 = ksum(ydr.iter().zip(y).map(|(a, b)| (a - b) * (a - b))).sqrt();
    let m = y.len() / d;
    let r2 = ksum((0..m - 2).flat_map(|i| {
        (0..d).map(move |j| {
            let v = y[i * d + j] - 2.0 * y[(i + 1) * d + j] + y[(i + 2) * d + j];
            v * v
        })
    }))
    .sqrt();
    r1 + lambda * r2
}

/// The straight line of the end constraints on all M rows.
fn end_line(d: usize, m: usize, c1: &[f64], c2: &[f64]) -> Vec<f64> {
    (0..m)
        .flat_map(|i| (0..d).map(move |j| c1[j] - (m - 1 - i) as f64 * (c2[j] - c1[j])))
        .collect()
}

/// Both end constraints to 1e-9 on y (M rows).
fn assert_ends(y: &[f64], d: usize, c1: &[f64], c2: &[f64], what: &str) {
    let m = y.len() / d;
    for j in 0..d {
        let last = y[(m - 1) * d + j];
        let prev = y[(m - 2) * d + j];
        assert!((last - c1[j]).abs() <= 1e-9, "{what}: end point joint {j}");
        assert!(
            ((last - prev) - (c2[j] - c1[j])).abs() <= 1e-9,
            "{what}: end direction joint {j}"
        );
    }
}

/// Fractions of h(∞) at and around the corner.
const FRACTIONS: [f64; 13] = [
    0.1,
    0.3,
    0.5,
    0.7,
    0.9,
    0.99,
    0.999,
    0.9999,
    0.99999,
    1.0 - 1e-7,
    1.0,
    1.0 + 1e-9,
    1.01,
];

/// (dims, K, junction): M from 11 to about 600.
const SHAPES: [(usize, usize, usize); 7] = [
    (1, 60, 10),
    (1, 400, 300),
    (2, 200, 40),
    (2, 500, 300),
    (7, 100, 50),
    (7, 400, 250),
    (7, 900, 600),
];

/// Which side is wrong near the corner, judged by neither solver: the
/// objective evaluated here, at the fast path's y_m and at points moved from
/// it along feasible directions (the end rows unchanged): along the ray from
/// the straight line through y_m (the flat direction), towards clarabel's
/// unpolished answer and back, and along seeded random smooth directions.
/// None is lower than the fast path's beyond the rounding of the evaluation,
/// clarabel's unpolished answer never is, and it is off by more than 10⁻⁶
/// on some of these cases (measured up to 1.4·10⁻⁴, `AlmostSolved`).
#[test]
fn the_fast_path_is_the_optimum_and_raw_clarabel_is_not() {
    let mut rng = Rng::new(8);
    let mut worst_raw: f64 = 0.0;
    let mut checked = 0;
    for (i, &(d, k, junction)) in SHAPES.iter().enumerate() {
        let c = case(d, k, junction, 150, 2e-4, 1000 + 10 * i as u64);
        let m = correct(&problem(&c, 1.0, None), Solver::Fast)
            .unwrap()
            .report
            .retained_until;
        let ycr = &c.corrective[c.split * d..];
        let (c1, c2) = (&ycr[..d], &ycr[d..2 * d]);
        let ydr = &c.deficient[..m * d];
        let h_inf = straight_line_lambda(d, ydr, c1, c2);
        let line = end_line(d, m, c1, c2);
        for f in [0.3, 0.9, 0.99, 0.999, 0.99999, 1.0, 1.01] {
            let lambda = f * h_inf;
            let fast = correct(&problem(&c, lambda, Some(m)), Solver::Fast).unwrap();
            let y = &fast.smoothed;
            let f0 = objective(ydr, y, d, lambda);
            // Rounding of the evaluation: 10⁻¹⁴ relative, and λ times the rounding
            // of ‖Δ²y‖ (≈ 4ε·max|y|·√(M·dims)), which dominates at large λ.
            let ymax = y.iter().fold(0.0f64, |a, x| a.max(x.abs()));
            let floor =
                f0 - 1e-14 * f0 - lambda * 4.0 * f64::EPSILON * ymax * ((m * d) as f64).sqrt();
            let mut raw = vec![0.0; m * d];
            let cs = cone::ConeSettings {
                polish: false,
                ..Default::default()
            };
            cone::solve_with(d, ydr, c1, c2, lambda, &mut raw, &cs).unwrap();
            worst_raw = worst_raw.max(max_abs_diff(&raw, y));
            let fr = objective(ydr, &raw, d, lambda);
            assert!(
                fr >= floor,
                "d{d} M{m} f{f}: raw clarabel lower: {fr} vs {f0} (fast {:?}, diff {:e}, line {})",
                fast.report.case,
                max_abs_diff(&raw, y),
                objective(ydr, &line, d, lambda)
            );
            let moved = |dir: &dyn Fn(usize) -> f64, t: f64| -> Vec<f64> {
                (0..m * d).map(|q| y[q] + t * dir(q)).collect()
            };
            let ray = |q: usize| y[q] - line[q];
            let to_raw = |q: usize| raw[q] - y[q];
            for t in [-1e-2, -1e-4, 1e-4, 1e-2] {
                let g = objective(ydr, &moved(&ray, t), d, lambda);
                assert!(g >= floor, "d{d} f{f} ray t{t}: {g} < {f0}");
            }
            for t in [-1.0, -0.5, 0.5] {
                let g = objective(ydr, &moved(&to_raw, t), d, lambda);
                assert!(g >= floor, "d{d} f{f} to raw t{t}: {g} < {f0}");
            }
            // Random smooth directions on the free rows (a few sines),
            // amplitude 1e-6 to 1e-4.
            for _ in 0..4 {
                let amp = 10f64.powf(rng.range(-6.0, -4.0));
                let phase: Vec<f64> = (0..3 * d).map(|_| rng.range(0.0, 6.3)).collect();
                let dir = |q: usize| {
                    let (row, j) = (q / d, q % d);
                    if row >= m - 2 {
                        return 0.0;
                    }
                    let s = row as f64 / m as f64;
                    (1..=3)
                        .map(|h| {
                            (h as f64 * std::f64::consts::PI * s + phase[(h - 1) * d + j]).sin()
                        })
                        .sum::<f64>()
                        * (1.0 - s)
                };
                for t in [-amp, amp] {
                    let g = objective(ydr, &moved(&dir, t), d, lambda);
                    assert!(g >= floor, "d{d} f{f} smooth t{t}: {g} < {f0}");
                }
            }
            checked += 1;
        }
    }
    println!("optimality checks: {checked} cases; raw clarabel off by up to {worst_raw:.2e}");
    assert!(worst_raw > 1e-6, "{worst_raw}");
}

/// Fast path vs clarabel (polished) at and around the corner, λ = f·h(∞)
/// from 0.1 to 1.01 (including 1 − 10⁻⁷, exactly h(∞) and 1 + 10⁻⁹) and far
/// above it: 1e-6 (max abs) on every case, both solvers meet the end
/// constraints to 1e-9, at and above h(∞) both give the straight line.
#[test]
fn fast_and_clarabel_agree_at_and_near_the_corner() {
    let mut worst: f64 = 0.0;
    let mut worst_raw_change: f64 = 0.0;
    let mut cases = 0;
    let mut statuses = std::collections::BTreeMap::<String, usize>::new();
    for (i, &(d, k, junction)) in SHAPES.iter().enumerate() {
        for seed in 0..2u64 {
            let c = case(d, k, junction, 150, 2e-4, 3000 + 10 * i as u64 + seed);
            let m = correct(&problem(&c, 1.0, None), Solver::Fast)
                .unwrap()
                .report
                .retained_until;
            let ycr = &c.corrective[c.split * d..];
            let (c1, c2) = (&ycr[..d], &ycr[d..2 * d]);
            let h_inf = straight_line_lambda(d, &c.deficient[..m * d], c1, c2);
            let mut lambdas: Vec<f64> = FRACTIONS.iter().map(|f| f * h_inf).collect();
            lambdas.extend([10.0 * h_inf, 1e8]);
            for lambda in lambdas {
                let p = problem(&c, lambda, Some(m));
                let f = correct(&p, Solver::Fast).unwrap();
                let what = format!("d{d} M{m} seed {seed} λ/h∞ {:.9}", lambda / h_inf);
                let cl = correct(&p, Solver::Clarabel).unwrap_or_else(|e| panic!("{what}: {e}"));
                assert_ends(&f.smoothed, d, c1, c2, &format!("fast {what}"));
                assert_ends(&cl.smoothed, d, c1, c2, &format!("clarabel {what}"));
                let diff = max_abs_diff(&f.smoothed, &cl.smoothed);
                assert!(
                    diff <= 1e-6,
                    "{what}: fast vs clarabel {diff:e} (fast {:?}, clarabel {:?} {:?})",
                    f.report.case,
                    cl.report.solver_status,
                    cl.report.polish
                );
                *statuses
                    .entry(cl.report.solver_status.clone().unwrap())
                    .or_default() += 1;
                worst = worst.max(diff);
                worst_raw_change = worst_raw_change.max(cl.report.polish_change.unwrap());
                cases += 1;
                // Exactly at h(∞) the two sides of λ ≥ h(∞) differ by rounding
                // (the fast path sums in another order): "interior" there,
                // 10⁻¹⁶ from the line.
                if lambda >= h_inf * (1.0 + 1e-12) {
                    assert_eq!(f.report.case.as_deref(), Some("straight line"), "{what}");
                    assert_eq!(cl.report.polish.as_deref(), Some("straight line"), "{what}");
                    assert!(f.report.second_difference <= 1e-12, "{what}");
                    assert!(cl.report.second_difference <= 1e-12, "{what}");
                }
            }
        }
    }
    println!(
        "corner sweep: {cases} solves, worst fast vs clarabel {worst:.2e}, polish moved clarabel by up to {worst_raw_change:.2e}; clarabel statuses {statuses:?}"
    );
}

/// Nearly straight demonstrations: y_d is a straight line plus a small
/// smooth bump (amplitude 10⁻⁷ to 10⁻³ rad) and y_cr continues nearly along
/// it (offset and bend of the same order), so h(∞) is small and the corner
/// is reached at ordinary λ. λ from 10⁻³·h(∞) to 10·h(∞), and λ = 1 and 10³:
/// 1e-6 agreement and the end constraints to 1e-9 on every case.
#[test]
fn nearly_straight_demonstrations_agree() {
    let mut rng = Rng::new(31);
    let mut worst: f64 = 0.0;
    let mut cases = 0;
    for d in [1usize, 2, 7] {
        for (k, amp) in [(40usize, 1e-3), (150, 1e-5), (300, 1e-7), (600, 1e-4)] {
            let base: Vec<f64> = (0..d).map(|_| rng.range(-1.0, 1.0)).collect();
            let slope: Vec<f64> = (0..d).map(|_| rng.range(-2e-3, 2e-3)).collect();
            let bump: Vec<f64> = (0..d).map(|_| rng.range(-1.0, 1.0) * amp).collect();
            let at = |r: f64, j: usize| {
                let s = r / (k - 1) as f64;
                base[j] + slope[j] * r + bump[j] * (std::f64::consts::PI * s).sin().powi(2)
            };
            let deficient: Vec<f64> = (0..k)
                .flat_map(|r| (0..d).map(move |j| (r, j)))
                .map(|(r, j)| at(r as f64, j))
                .collect();
            // y_cr from row k − 1 on, offset and bent by about `amp`.
            let off: Vec<f64> = (0..d).map(|_| rng.range(-1.0, 1.0) * amp).collect();
            let bend: Vec<f64> = (0..d).map(|_| rng.range(-1.0, 1.0) * amp).collect();
            let corrective: Vec<f64> = (0..60)
                .flat_map(|r| (0..d).map(move |j| (r, j)))
                .map(|(r, j)| at((k - 1 + r) as f64, j) + off[j] + bend[j] * (r as f64 / 60.0))
                .collect();
            let (c1, c2) = (&corrective[..d], &corrective[d..2 * d]);
            let h_inf = straight_line_lambda(d, &deficient, c1, c2);
            let mut lambdas: Vec<f64> = [1e-3, 1e-2, 0.1, 0.5, 0.9, 0.99, 0.9999, 1.0, 1.5, 10.0]
                .iter()
                .map(|f| f * h_inf)
                .collect();
            lambdas.extend([1.0, 1e3]);
            for lambda in lambdas {
                let p = Problem {
                    dims: d,
                    deficient: &deficient,
                    corrective: &corrective,
                    split: 0,
                    lambda,
                    retain_until: Some(k),
                };
                let what = format!("d{d} K{k} amp {amp:e} λ {lambda:e} (h∞ {h_inf:e})");
                let f = correct(&p, Solver::Fast).unwrap();
                let cl = correct(&p, Solver::Clarabel).unwrap_or_else(|e| panic!("{what}: {e}"));
                assert_ends(&f.smoothed, d, c1, c2, &format!("fast {what}"));
                assert_ends(&cl.smoothed, d, c1, c2, &format!("clarabel {what}"));
                let diff = max_abs_diff(&f.smoothed, &cl.smoothed);
                assert!(
                    diff <= 1e-6,
                    "{what}: fast vs clarabel {diff:e} ({:?}, {:?} {:?})",
                    f.report.case,
                    cl.report.solver_status,
                    cl.report.polish
                );
                worst = worst.max(diff);
                cases += 1;
            }
        }
    }
    println!("nearly straight: {cases} solves, worst fast vs clarabel {worst:.2e}");
}
