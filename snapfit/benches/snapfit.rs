//! Criterion benchmarks of the detector's per-sample step and of training.

use criterion::{Criterion, criterion_group, criterion_main};
use shared_types::JointState;
use snapfit::dataset::{ALL, split_halves, windows};
use snapfit::detector::RnnDetector;
use snapfit::search::SearchOptions;
use snapfit::synth::{SynthConfig, dataset};
use snapfit::train::train;
use std::hint::black_box;

fn benches(c: &mut Criterion) {
    let data = dataset(&SynthConfig {
        snaps: 20,
        touches: 4,
        ..SynthConfig::default()
    });
    let (tr, _) = split_halves(&data);
    let set = windows(&tr, 5, 3, ALL);
    let mut opts = SearchOptions::default().train;
    opts.epochs = 20;
    let model = train(&set, 7, 5, 3, &opts).unwrap().model;

    // One live decision: the window (T = 9) ending at the newest state.
    let mut det = RnnDetector::new(model.clone(), 0, 50);
    let mut s = JointState::zeroed(7);
    let tau = &data[0].tau;
    c.bench_function("rnn_detector_step_t9_7ch", |b| {
        b.iter(|| {
            s.seq += 1;
            s.tau = tau[s.seq as usize % tau.len()];
            black_box(det.step(black_box(&s)))
        })
    });
    let long = {
        let mut m = model.clone();
        m.n_pre = 30;
        m.n_post = 30;
        m
    };
    let mut det = RnnDetector::new(long, 0, 50);
    c.bench_function("rnn_detector_step_t61_7ch", |b| {
        b.iter(|| {
            s.seq += 1;
            s.tau = tau[s.seq as usize % tau.len()];
            black_box(det.step(black_box(&s)))
        })
    });

    let mut g = c.benchmark_group("training");
    g.sample_size(10);
    g.bench_function("train_epoch_t9_per_1000_windows", |b| {
        let sub: Vec<_> = set.iter().take(1000).cloned().collect();
        let mut o = opts.clone();
        o.epochs = 1;
        b.iter(|| train(black_box(&sub), 7, 5, 3, &o).unwrap())
    });
    g.finish();
}

criterion_group!(all, benches);
criterion_main!(all);
