//! Properties of the correction core on synthetic seeded cases in 1, 2 and 7
//! dimensions (see tests/common/mod.rs for how the cases are made).

mod common;

use common::{Case, case};
use correction::*;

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

/// The λ at which y_m becomes the straight line, for case `c` with M rows.
fn lambda_line(c: &Case, m: usize) -> f64 {
    let d = c.dims;
    let ycr = &c.corrective[c.split * d..];
    straight_line_lambda(d, &c.deficient[..m * d], &ycr[..d], &ycr[d..2 * d])
}

/// The cases most tests use: (dims, K, junction) in 1, 2 and 7 dimensions.
const SHAPES: [(usize, usize, usize); 6] = [
    (1, 80, 30),
    (1, 400, 200),
    (2, 120, 60),
    (2, 600, 350),
    (7, 300, 180),
    (7, 600, 250),
];

#[test]
fn y_m_ends_at_y_cr1_with_y_cr_direction_both_solvers() {
    for (i, &(d, k, junction)) in SHAPES.iter().enumerate() {
        let c = case(d, k, junction, 200, 2e-4, 100 + i as u64);
        for lambda in [0.1, 10.0, 1e3, 1e5] {
            for solver in [Solver::Fast, Solver::Clarabel] {
                let o = correct(&problem(&c, lambda, None), solver).unwrap();
                let r = &o.report;
                let m = r.retained_until;
                let ycr = &c.corrective[c.split * d..];
                for j in 0..d {
                    let last = o.smoothed[(m - 1) * d + j];
                    let prev = o.smoothed[(m - 2) * d + j];
                    assert!(
                        (last - ycr[j]).abs() <= 1e-9,
                        "{solver:?} d{d} λ{lambda} joint {j}"
                    );
                    assert!(
                        ((last - prev) - (ycr[d + j] - ycr[j])).abs() <= 1e-9,
                        "{solver:?} d{d} λ{lambda} joint {j}"
                    );
                }
                assert!(r.end_point_residual <= 1e-9 && r.end_direction_residual <= 1e-9);
                // merged = y_m then y_cr.
                assert_eq!(o.merged.len(), (m + ycr.len() / d) * d);
                assert_eq!(&o.merged[..m * d], &o.smoothed[..]);
                assert_eq!(&o.merged[m * d..], ycr);
            }
        }
    }
}

/// Far from the junction y_m ≈ y_dr: at rows more than W = 12·μ^¼ + 12
/// samples from both ends of y_dr (μ the equivalent weight of the squared
/// problem; μ^¼ is the smoother's length scale in samples),
/// |y_m − y_dr| ≤ 1 % of the largest change at the junction. (The start is
/// excluded as well: y_m's first rows are free too, and where y_d accelerates
/// from rest the second-difference term bends them by about μ·|Δ²y_d|.)
#[test]
fn far_from_the_junction_y_m_follows_y_dr() {
    let mut worst: f64 = 0.0;
    let mut checked = 0;
    for (i, &(d, k, junction)) in SHAPES.iter().enumerate() {
        let c = case(d, k, junction, 200, 2e-4, 200 + i as u64);
        for lambda in [0.1, 1.0, 10.0, 100.0, 1e3] {
            let o = correct(&problem(&c, lambda, None), Solver::Fast).unwrap();
            let r = &o.report;
            let Some(mu) = r.mu else { continue };
            let m = r.retained_until;
            let w = (12.0 * mu.powf(0.25)).ceil() as usize + 12;
            if 2 * w >= m {
                continue;
            }
            let dev = |row: usize| {
                (0..d)
                    .map(|j| (o.smoothed[row * d + j] - c.deficient[row * d + j]).abs())
                    .fold(0.0, f64::max)
            };
            let junction_change = (m - w..m).map(dev).fold(0.0, f64::max);
            let far = (w..m - w).map(dev).fold(0.0, f64::max);
            let ratio = far / junction_change;
            worst = worst.max(ratio);
            checked += 1;
            assert!(
                ratio <= 0.01,
                "d{d} M{m} λ{lambda} μ{mu:.3e}: far {far:.3e} vs {junction_change:.3e}"
            );
        }
    }
    assert!(checked >= 15, "{checked}");
    println!("far from the junction: {checked} cases, worst ratio {worst:.2e}");
}

#[test]
fn larger_lambda_gives_smaller_second_difference() {
    let lambdas: Vec<f64> = (-4..=14).map(|e| 10f64.powf(e as f64 * 0.5)).collect();
    for (i, &(d, k, junction)) in SHAPES.iter().enumerate() {
        let c = case(d, k, junction, 200, 2e-4, 300 + i as u64);
        for solver in [Solver::Fast, Solver::Clarabel] {
            let mut prev_sd = f64::INFINITY;
            let mut prev_dev = 0.0;
            for &lambda in &lambdas {
                let r = correct(&problem(&c, lambda, None), solver).unwrap().report;
                // Clarabel solves to ~1e-7 relative (and reaches the straight
                // line only to ~1e-13): allow that much slack.
                let (slack, abs) = if solver == Solver::Fast {
                    (1e-12, 1e-15)
                } else {
                    (1e-6, 1e-12)
                };
                assert!(
                    r.second_difference <= prev_sd * (1.0 + slack) + abs,
                    "{solver:?} d{d} λ{lambda}: ‖Δ²y_m‖ {} after {prev_sd}",
                    r.second_difference
                );
                assert!(
                    r.deviation >= prev_dev * (1.0 - slack),
                    "{solver:?} d{d} λ{lambda}"
                );
                prev_sd = r.second_difference;
                prev_dev = r.deviation;
            }
            // The sweep reaches the straight line on the shorter cases.
            if k <= 120 && solver == Solver::Fast {
                assert!(prev_sd <= 1e-12, "d{d} K{k}: {prev_sd}");
            }
        }
    }
}

#[test]
fn fast_path_agrees_with_clarabel_to_1e6() {
    let mut worst: f64 = 0.0;
    let mut cases = 0;
    // (dims, K, junction): M from 3 to about 1000.
    let shapes: [(usize, usize, usize); 12] = [
        (1, 10, 2),
        (1, 60, 10),
        (1, 400, 300),
        (2, 10, 3),
        (2, 200, 40),
        (2, 700, 500),
        (7, 12, 4),
        (7, 100, 50),
        (7, 400, 250),
        (7, 900, 600),
        (7, 1300, 1000),
        (3, 300, 150),
    ];
    for (i, &(d, k, junction)) in shapes.iter().enumerate() {
        for seed in 0..3u64 {
            let c = case(d, k, junction, 150, 2e-4, 1000 + 10 * i as u64 + seed);
            let m0 = correct(&problem(&c, 1.0, None), Solver::Fast)
                .unwrap()
                .report
                .retained_until;
            let line = lambda_line(&c, m0);
            let big = k >= 900;
            let mut lambdas = vec![1e-2, 1.0, 1e-3 * line, 1e-2 * line, 0.1 * line, 2.0 * line];
            if big {
                lambdas = vec![1.0, 1e-2 * line, 0.1 * line, 2.0 * line];
            }
            for lambda in lambdas {
                let p = problem(&c, lambda, None);
                let f = correct(&p, Solver::Fast).unwrap();
                let cl = correct(&p, Solver::Clarabel).unwrap();
                assert_eq!(f.report.retained_until, cl.report.retained_until);
                let diff = max_abs_diff(&f.smoothed, &cl.smoothed);
                worst = worst.max(diff);
                cases += 1;
                assert!(
                    diff <= 1e-6,
                    "d{d} K{k} M{} seed {seed} λ{lambda:e}: fast vs clarabel {diff:e}",
                    f.report.retained_until
                );
                // The fast path is the more accurate: its objective is never
                // above clarabel's (beyond rounding).
                let (of, oc) = (f.report.objective, cl.report.objective);
                assert!(of <= oc * (1.0 + 1e-9), "{of} vs {oc}");
                if lambda >= line {
                    assert_eq!(f.report.case.as_deref(), Some("straight line"));
                    assert!(f.report.second_difference <= 1e-12);
                }
            }
        }
    }
    println!("fast vs clarabel: {cases} solves, worst max |Δy_m| {worst:.2e}");
}

/// y_dr that already meets the end constraints: y_cr starts where y_dr ends,
/// in y_dr's last direction. For small λ the optimum is y_dr
/// itself (zero deviation); if y_dr is also straight, y_m = y_dr for any λ.
#[test]
fn corners_unchanged_and_straight() {
    for d in [1usize, 2, 7] {
        let c = case(d, 200, 100, 10, 0.0, 40 + d as u64);
        let m = 120;
        // y_cr¹ = y_d^M and y_cr² − y_cr¹ = y_d^M − y_d^{M−1} (0-based rows
        // m − 1 and m − 2), then anything.
        let mut corrective = c.deficient[(m - 1) * d..m * d].to_vec();
        for j in 0..d {
            corrective.push(2.0 * c.deficient[(m - 1) * d + j] - c.deficient[(m - 2) * d + j]);
        }
        corrective.extend_from_slice(&c.corrective);
        let p = Problem {
            dims: d,
            deficient: &c.deficient,
            corrective: &corrective,
            split: 0,
            lambda: 1e-3,
            retain_until: None,
        };
        for solver in [Solver::Fast, Solver::Clarabel] {
            let o = correct(&p, solver).unwrap();
            assert_eq!(o.report.retained_until, m);
            let tol = if solver == Solver::Fast { 1e-12 } else { 1e-7 };
            assert!(
                max_abs_diff(&o.smoothed, &c.deficient[..m * d]) <= tol,
                "{solver:?}"
            );
            if solver == Solver::Fast {
                // E is 0 up to rounding (≈ 1e-32), so the root μ is tiny or
                // below the search range ("unchanged"): y_m = y_dr to rounding.
                assert!(o.report.deviation <= 1e-12, "{}", o.report.deviation);
            }
        }
        // A straight deficient line continued by y_cr: y_m = y_dr, objective 0.
        let line: Vec<f64> = (0..50)
            .flat_map(|k| (0..d).map(move |j| 0.1 * j as f64 + 0.002 * k as f64 * (j as f64 - 1.5)))
            .collect();
        let p = Problem {
            dims: d,
            deficient: &line[..30 * d],
            corrective: &line[29 * d..],
            split: 0,
            lambda: 5.0,
            retain_until: None,
        };
        for solver in [Solver::Fast, Solver::Clarabel] {
            let o = correct(&p, solver).unwrap();
            assert_eq!(o.report.retained_until, 30);
            assert!(max_abs_diff(&o.smoothed, &line[..30 * d]) <= 1e-9);
            assert!(
                o.report.objective <= 1e-8,
                "{solver:?} {}",
                o.report.objective
            );
        }
    }
}

/// The exact "unchanged" corner: y_d = k²/1024 (exact in binary), y_cr¹ =
/// y_d^M and y_cr² = 2y_d^M − y_d^{M−1}, so E = 0 exactly. Δ²y_dr is the
/// constant c = 2/1024 on all nf = M − 2 rows, so ‖Δ²y_dr‖ = c√nf and
/// ‖DᵀΔ²y_dr‖ = c√2 (only the first two rows of Dᵀ do not cancel):
/// h(0⁺) = √(nf/2) = 3 at M = 20. Below it y_m = y_dr exactly, above it not.
#[test]
fn corner_unchanged_exactly_below_h0() {
    let m = 20;
    let deficient: Vec<f64> = (0..30).map(|k| (k * k) as f64 / 1024.0).collect();
    let c1 = deficient[m - 1];
    let corrective = [c1, 2.0 * c1 - deficient[m - 2], 1.0];
    let p = Problem {
        dims: 1,
        deficient: &deficient,
        corrective: &corrective,
        split: 0,
        lambda: 2.9,
        retain_until: Some(m),
    };
    let o = correct(&p, Solver::Fast).unwrap();
    assert_eq!(o.report.case.as_deref(), Some("unchanged"));
    assert_eq!(&o.smoothed[..], &deficient[..m]);
    let cl = correct(&p, Solver::Clarabel).unwrap();
    assert!(max_abs_diff(&cl.smoothed, &deficient[..m]) <= 1e-8);
    let o = correct(&Problem { lambda: 3.1, ..p }, Solver::Fast).unwrap();
    assert_eq!(o.report.case.as_deref(), Some("interior"));
    assert!(o.report.deviation > 0.0);
    let cl = correct(&Problem { lambda: 3.1, ..p }, Solver::Clarabel).unwrap();
    assert!(max_abs_diff(&cl.smoothed, &o.smoothed) <= 1e-6);
}

/// Solves min ‖y_dr − y‖² + μ‖Δ²y‖² s.t. the two end constraints for one
/// joint as a dense KKT system [2(I + μΔ²ᵀΔ²) Cᵀ; C 0][y; ν] = [2y_dr; c],
/// Gaussian elimination with partial pivoting. Written independently of the
/// crate (no elimination of the fixed rows, no banded algebra).
fn squared_dense(ydr: &[f64], c1: f64, c2: f64, mu: f64) -> Vec<f64> {
    let m = ydr.len();
    let n = m + 2;
    let mut a = vec![vec![0.0; n + 1]; n];
    for i in 0..m {
        a[i][i] += 2.0;
        a[i][n] = 2.0 * ydr[i];
    }
    for r in 0..m - 2 {
        let coef = [(r, 1.0), (r + 1, -2.0), (r + 2, 1.0)];
        for &(p, cp) in &coef {
            for &(q, cq) in &coef {
                a[p][q] += 2.0 * mu * cp * cq;
            }
        }
    }
    // y_{m−1} = c1;  y_{m−1} − y_{m−2} = c2 − c1.
    let cons = [
        (vec![(m - 1, 1.0)], c1),
        (vec![(m - 1, 1.0), (m - 2, -1.0)], c2 - c1),
    ];
    for (ci, (terms, rhs)) in cons.iter().enumerate() {
        for &(p, v) in terms {
            a[m + ci][p] = v;
            a[p][m + ci] = v;
        }
        a[m + ci][n] = *rhs;
    }
    for col in 0..n {
        let piv = (col..n)
            .max_by(|&x, &y| a[x][col].abs().total_cmp(&a[y][col].abs()))
            .unwrap();
        a.swap(col, piv);
        for r in col + 1..n {
            let f = a[r][col] / a[col][col];
            if f != 0.0 {
                for cc in col..=n {
                    a[r][cc] -= f * a[col][cc];
                }
            }
        }
    }
    let mut x = vec![0.0; n];
    for r in (0..n).rev() {
        let mut s = a[r][n];
        for cc in r + 1..n {
            s -= a[r][cc] * x[cc];
        }
        x[r] = s / a[r][r];
    }
    x.truncate(m);
    x
}

/// Along the Pareto front: for each μ the squared problem's solution y(μ)
/// (dense, per joint) is the cone programme's solution at
/// λ = μ‖r₂(μ)‖/‖r₁(μ)‖ (r₁ = y_dr − y, r₂ = Δ²y, all joints), and that λ
/// grows with μ (the front is convex). The sweep μ = 10⁻¹..10⁶ runs from
/// light smoothing to within a few % of the straight-line corner.
#[test]
fn squared_problem_cross_check_along_the_pareto_front() {
    for (i, &(d, k, junction)) in [(1usize, 60usize, 30usize), (2, 150, 80), (7, 200, 120)]
        .iter()
        .enumerate()
    {
        let c = case(d, k, junction, 100, 2e-4, 500 + i as u64);
        let m = correct(&problem(&c, 1.0, None), Solver::Fast)
            .unwrap()
            .report
            .retained_until;
        let ycr = &c.corrective[c.split * d..];
        let mut prev_lambda = 0.0;
        for e in -2..=12 {
            let mu = 10f64.powf(e as f64 * 0.5);
            let mut y = vec![0.0; m * d];
            for j in 0..d {
                let col: Vec<f64> = (0..m).map(|r| c.deficient[r * d + j]).collect();
                let yj = squared_dense(&col, ycr[j], ycr[d + j], mu);
                for r in 0..m {
                    y[r * d + j] = yj[r];
                }
            }
            let r1 = max_norm(&c.deficient[..m * d], &y);
            let r2 = second_difference_norm(&y, d);
            let lambda = mu * r2 / r1;
            assert!(
                lambda > prev_lambda,
                "d{d} μ{mu}: λ {lambda} after {prev_lambda}"
            );
            prev_lambda = lambda;
            // clarabel (polished, see `cone`) matches the dense reference as
            // closely as the fast path, near the straight-line corner too
            // (unpolished it was 2·10⁻⁴ off there).
            for (solver, tol) in [(Solver::Fast, 1e-8), (Solver::Clarabel, 1e-8)] {
                let o = correct(&problem(&c, lambda, Some(m)), solver).unwrap();
                let diff = max_abs_diff(&o.smoothed, &y);
                assert!(
                    diff <= tol,
                    "{solver:?} d{d} μ{mu:e} λ{lambda:e}: {diff:e} (fast μ {:?}, case {:?})",
                    o.report.mu,
                    o.report.case
                );
                if solver == Solver::Fast {
                    let got = o.report.mu.unwrap();
                    assert!((got / mu - 1.0).abs() <= 1e-6, "μ {got} vs {mu}");
                }
            }
        }
    }
}

fn max_norm(a: &[f64], b: &[f64]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y) * (x - y))
        .sum::<f64>()
        .sqrt()
}

#[test]
fn nearest_sample_rule_on_a_hand_made_case() {
    // 2 joints; rows 0..6. The point (2.1, 0.2) is nearest to row 2.
    let deficient = [
        0.0, 0.0, //
        1.0, 0.0, //
        2.0, 0.0, //
        3.0, 0.0, //
        4.0, 1.0, //
        2.0, 0.6, //
    ];
    assert_eq!(nearest_sample(2, &deficient, &[2.1, 0.2]), 3);
    // Row 5 (2.0, 0.6) is nearer to (2.0, 0.5) than row 2.
    assert_eq!(nearest_sample(2, &deficient, &[2.0, 0.5]), 6);
    // Equidistant from rows 0 and 1: the earliest row wins.
    assert_eq!(nearest_sample(2, &deficient, &[0.5, 0.0]), 1);
    assert_eq!(nearest_sample(1, &[5.0, 3.0, 4.0], &[3.9]), 3);
    assert_eq!(nearest_sample(3, &[], &[0.0, 0.0, 0.0]), 0);

    // In a correction: y_cr¹ = (2.1, 0.2), y_cr² = (2.2, 0.25).
    let corrective = [9.0, 9.0, 2.1, 0.2, 2.2, 0.25, 2.3, 0.3];
    let p = Problem {
        dims: 2,
        deficient: &deficient,
        corrective: &corrective,
        split: 1,
        lambda: 1.0,
        retain_until: None,
    };
    let o = correct(&p, Solver::Fast).unwrap();
    assert_eq!(o.report.retained_until, 3);
    assert_eq!(o.smoothed.len(), 6);
    assert_eq!(o.merged.len(), (3 + 3) * 2);
    // retain_until overrides the rule.
    for m in [4, 6] {
        let o = correct(
            &Problem {
                retain_until: Some(m),
                ..p
            },
            Solver::Auto,
        )
        .unwrap();
        assert_eq!(o.report.retained_until, m);
        assert_eq!(o.smoothed.len(), m * 2);
        assert_eq!(&o.smoothed[(m - 1) * 2..], &[2.1, 0.2]);
    }
}

/// The fitted DMP's rollout follows the retained corrective part: 50 basis
/// functions ([`MERGED_BASIS`]; motion's default 15 is measured alongside),
/// rollout as long as the merged trajectory; then run on to twice that, it
/// ends at the corrective demonstration's last sample.
#[test]
fn fitted_dmp_follows_the_corrective_part() {
    let mut worst: f64 = 0.0;
    for (i, &(d, k, junction, ycr)) in [
        (1usize, 500usize, 250usize, 400usize),
        (2, 600, 300, 400),
        (7, 700, 400, 500),
        (7, 1000, 600, 700),
    ]
    .iter()
    .enumerate()
    {
        let c = case(d, k, junction, ycr, 2e-4, 600 + i as u64);
        let o = correct(&problem(&c, 1e3, None), Solver::Auto).unwrap();
        let rows = o.merged.len() / d;
        let m = o.report.retained_until;
        let follow = |dmp: &motion::dmp::Dmp| {
            let roll = dmp.rollout(2 * rows, motion::DT);
            let mut err: f64 = 0.0;
            for r in m..rows {
                for j in 0..d {
                    err = err.max((roll[r].y[j] - o.merged[r * d + j]).abs());
                }
            }
            let end = (0..d)
                .map(|j| (roll[2 * rows - 1].y[j] - o.merged[(rows - 1) * d + j]).abs())
                .fold(0.0, f64::max);
            (err, end)
        };
        let dmp = fit_merged(&o.merged, d, motion::DT).unwrap();
        assert_eq!(dmp.params().n_basis, MERGED_BASIS);
        let (err, end) = follow(&dmp);
        let default = fit_merged_with(&o.merged, d, motion::DT, Default::default()).unwrap();
        let (err15, _) = follow(&default);
        worst = worst.max(err);
        println!(
            "d{d} M{m} rows {rows}: max |rollout − y_cr| = {err:.3e} rad ({err15:.3e} with 15 bases), end {end:.1e}"
        );
        assert!(err <= FOLLOW_BOUND, "d{d}: {err}");
        assert!(err < err15, "d{d}: 50 bases {err} vs 15 {err15}");
        assert!(end <= 1e-4, "d{d}: end {end}");
    }
    println!("DMP follows y_cr: worst {worst:.3e} rad");
}

/// Bound of [`fitted_dmp_follows_the_corrective_part`] (rad, max over joints
/// and y_cr rows; measured worst 1.16·10⁻² with tremor σ = 0.2 mrad).
const FOLLOW_BOUND: f64 = 1.5e-2;

#[test]
fn auto_falls_back_to_clarabel_when_the_fast_path_fails() {
    let c = case(7, 300, 150, 100, 2e-4, 77);
    let p = problem(&c, 100.0, None);
    let mut crippled = FastSolver::with_capacity(300, 7).with_max_iterations(1);
    let err = correct_with(&p, Solver::Fast, &mut crippled).unwrap_err();
    assert!(matches!(err, CorrectionError::FastPath(_)), "{err}");
    assert!(
        err.to_string().contains("no convergence in 1 iterations"),
        "{err}"
    );
    let o = correct_with(&p, Solver::Auto, &mut crippled).unwrap();
    assert_eq!(o.report.solver, "clarabel");
    let why = o.report.fallback.as_deref().unwrap();
    assert!(why.contains("no convergence"), "{why}");
    assert!(matches!(
        o.report.solver_status.as_deref(),
        Some("Solved" | "AlmostSolved")
    ));
    assert_eq!(o.report.case, None);
    let good = correct(&p, Solver::Auto).unwrap();
    assert_eq!(good.report.solver, "fast");
    assert_eq!(good.report.fallback, None);
    assert_eq!(good.report.solver_status, None);
    assert_eq!(good.report.case.as_deref(), Some("interior"));
    assert!(max_abs_diff(&o.smoothed, &good.smoothed) <= 1e-6);
    // The report serialises with the names the CLI's --json promises.
    let json = serde_json::to_value(&o.report).unwrap();
    for key in [
        "retained_until",
        "lambda",
        "solver",
        "solve_ms",
        "deviation",
        "second_difference",
        "objective",
        "end_point_residual",
        "end_direction_residual",
        "fallback",
    ] {
        assert!(json.get(key).is_some(), "{key}");
    }
}

/// One workspace reused across problems of different sizes gives the same
/// answers as fresh ones, and the core runs on another thread.
#[test]
fn workspace_reuse_and_threads() {
    let mut ws = FastSolver::with_capacity(1000, 7);
    let cases: Vec<Case> = (0..4)
        .map(|s| {
            case(
                1 + 2 * s as usize,
                300 + 200 * s as usize,
                100 + 50 * s as usize,
                80,
                2e-4,
                s,
            )
        })
        .collect();
    for c in &cases {
        let a = correct_with(&problem(c, 50.0, None), Solver::Fast, &mut ws).unwrap();
        let b = correct(&problem(c, 50.0, None), Solver::Fast).unwrap();
        assert_eq!(a.smoothed, b.smoothed);
    }
    let c = case(7, 400, 200, 100, 2e-4, 9);
    let here = correct(&problem(&c, 10.0, None), Solver::Auto).unwrap();
    let there = std::thread::spawn(move || {
        correct(&problem(&c, 10.0, None), Solver::Auto)
            .unwrap()
            .smoothed
    })
    .join()
    .unwrap();
    assert_eq!(here.smoothed, there);
}
