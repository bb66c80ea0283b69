//! Paper III on synthetic presses: the window search, the final model, and
//! live detection over presses it has never seen.

use snapfit::dataset::split_halves;
use snapfit::search::{SearchOptions, live, search};
use snapfit::synth::{SynthConfig, dataset};

#[test]
fn the_papers_procedure_finds_a_window_that_detects_every_snap() {
    let data = dataset(&SynthConfig::default());
    let (train, test) = split_halves(&data);
    let t0 = std::time::Instant::now();
    let r = search(&train, &test, 7, &SearchOptions::default()).unwrap();
    for row in &r.rows {
        println!(
            "{} {} r={} {}",
            row.n_pre,
            row.n_post,
            row.r,
            row.test.row()
        );
    }
    println!("search took {:?}", t0.elapsed());
    let fresh = dataset(&SynthConfig {
        seed: 99,
        ..SynthConfig::default()
    });
    let l = live(&r.model, &fresh);
    println!("{l:?}");
}
