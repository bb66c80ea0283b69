//! Criterion benchmarks of the correction's cone programme: 7 joints,
//! M = 250 and M = 1000, the exact fast path and clarabel.

#[path = "../tests/common/mod.rs"]
mod common;

use correction::{FastSolver, Problem, Solver, correct, correct_with, straight_line_lambda};
use criterion::{BenchmarkId, Criterion, criterion_group, criterion_main};
use std::hint::black_box;

/// A 7-joint case whose nearest-sample rule keeps M rows (junction M − 1),
/// 1.2 s of y_cr, hand tremor σ = 0.2 mrad.
fn case(m: usize) -> common::Case {
    let c = common::case(7, m + m / 2, m - 1, 300, 2e-4, 42);
    let p = problem(&c, 1.0);
    let got = correct(&p, Solver::Fast).unwrap().report.retained_until;
    assert!(got.abs_diff(m) <= 3, "M {got}");
    c
}

fn problem(c: &common::Case, lambda: f64) -> Problem<'_> {
    Problem {
        dims: 7,
        deficient: &c.deficient,
        corrective: &c.corrective,
        split: c.split,
        lambda,
        retain_until: None,
    }
}

fn benches(cr: &mut Criterion) {
    let mut g = cr.benchmark_group("correct_7j");
    g.sample_size(20);
    for m in [250usize, 1000] {
        let c = case(m);
        let mm = correct(&problem(&c, 1.0), Solver::Fast)
            .unwrap()
            .report
            .retained_until;
        let ycr = &c.corrective[c.split * 7..];
        let ydr = &c.deficient[..mm * 7];
        let line = straight_line_lambda(7, ydr, &ycr[..7], &ycr[7..14]);
        // λ = 1e3: μ ≈ 10⁵, smoothing over ≈ 20 samples; and 0.9·h(∞), near
        // the straight-line corner (μ ≈ 10¹⁰, the most Newton steps).
        for (name, lambda) in [("lambda_1e3", 1e3), ("near_corner", 0.9 * line)] {
            let p = problem(&c, lambda);
            let mut ws = FastSolver::with_capacity(mm, 7);
            g.bench_function(BenchmarkId::new(format!("fast_{name}"), m), |b| {
                b.iter(|| correct_with(black_box(&p), Solver::Fast, &mut ws).unwrap())
            });
            // The solve alone, preallocated: no allocation per call.
            let mut out = vec![0.0; mm * 7];
            g.bench_function(
                BenchmarkId::new(format!("fast_solve_only_{name}"), m),
                |b| {
                    b.iter(|| {
                        ws.solve(7, black_box(ydr), &ycr[..7], &ycr[7..14], lambda, &mut out)
                            .unwrap()
                    })
                },
            );
        }
        // clarabel with its polish (see `cone`), at λ = 10³ and near the
        // corner (where the polish does the most: the ray, 1–3 Newton steps).
        for (name, lambda) in [("lambda_1e3", 1e3), ("near_corner", 0.9 * line)] {
            let p = problem(&c, lambda);
            g.bench_function(BenchmarkId::new(format!("clarabel_{name}"), m), |b| {
                b.iter(|| correct(black_box(&p), Solver::Clarabel).unwrap())
            });
        }
    }
    g.finish();
}

criterion_group!(correct_benches, benches);
criterion_main!(correct_benches);
