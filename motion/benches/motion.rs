//! Criterion benchmarks of the per-sample cores and the DMP fit.

use criterion::{Criterion, criterion_group, criterion_main};
use motion::control::{Controller, ControllerConfig};
use motion::coupled::{CoupledDmp, CouplingParams};
use motion::dmp::{Dmp, DmpParams};
use motion::plant::{Conditions, Plant};
use motion::{DT, MAX_JOINTS};
use std::hint::black_box;

/// A 7-joint demonstration: 10 s at 250 Hz.
fn demo() -> Vec<f64> {
    let n = 2500;
    let mut v = Vec::with_capacity(n * 7);
    for k in 0..n {
        let s = (k as f64 / (n as f64 - 125.0)).min(1.0);
        let mj = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
        for j in 0..7 {
            v.push(0.1 * j as f64 + (0.3 + 0.1 * j as f64) * mj);
        }
    }
    v
}

fn benches(c: &mut Criterion) {
    let demo = demo();
    c.bench_function("dmp_fit_7j_10s_250hz", |b| {
        b.iter(|| Dmp::fit(black_box(&demo), 7, DT, DmpParams::default()).unwrap())
    });

    let dmp = Dmp::fit(&demo, 7, DT, DmpParams::default()).unwrap();
    let mut cd = CoupledDmp::new(dmp, CouplingParams::default());
    let mut y_a = [0.0; MAX_JOINTS];
    let mut k = 0u32;
    c.bench_function("coupled_dmp_step_7j", |b| {
        b.iter(|| {
            k += 1;
            if k == 2500 {
                cd.reset();
                k = 0;
            }
            let r = cd.step(black_box(&y_a), DT);
            // The arm lags the reference by 1 mm: non-zero coupling.
            for (ya, yc) in y_a.iter_mut().zip(r.y_c) {
                *ya = yc - 1e-3;
            }
            r
        })
    });

    let mut ctrl = Controller::new(7, ControllerConfig::two_dof()).unwrap();
    let mut cd = CoupledDmp::new(
        Dmp::fit(&demo, 7, DT, DmpParams::default()).unwrap(),
        CouplingParams::default(),
    );
    let reference = cd.step(&[0.0; MAX_JOINTS], DT);
    let mut plant = Plant::new(7, Conditions::realistic(), 1).unwrap();
    let meas = plant.measured();
    c.bench_function("controller_step_7j", |b| {
        b.iter(|| {
            ctrl.step(black_box(&reference), black_box(&meas), DT)
                .unwrap()
        })
    });

    let cmd = [0.1; MAX_JOINTS];
    c.bench_function("plant_step_7j_realistic", |b| {
        b.iter(|| {
            plant.step(black_box(&cmd), DT);
            plant.measured()
        })
    });
}

criterion_group!(motion_benches, benches);
criterion_main!(motion_benches);
