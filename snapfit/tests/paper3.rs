//! Paper III on synthetic presses: the paper's search for the window, and a
//! final model that detects every snap of presses it has never seen, live.

use snapfit::dataset::split_halves;
use snapfit::search::{SearchOptions, live, search, train_final};
use snapfit::synth::{SynthConfig, dataset};

/// Presses never used for training or the search (another seed).
fn fresh() -> Vec<snapfit::dataset::Episode> {
    dataset(&SynthConfig {
        seed: 99,
        ..SynthConfig::default()
    })
}

#[test]
fn the_papers_search_on_50_presses_grows_the_window_then_shortens_n_post() {
    // 50 snaps (and 10 touches that never snap), half for training, half
    // for the test, as in the paper.
    let data = dataset(&SynthConfig::default());
    let (train, test) = split_halves(&data);
    let r = search(&train, &test, 7, &SearchOptions::default()).unwrap();
    for row in &r.rows {
        println!(
            "{:2} {:2} r={:<5?} {}  live: {} detected, {} false alarms, {} missed",
            row.n_pre,
            row.n_post,
            row.r,
            row.test.row(),
            row.live.detected,
            row.live.false_positives,
            row.live.missed
        );
    }
    let (search_rows, last) = r.rows.split_at(r.rows.len() - 1);
    // n_pre = n_post = 1, 2, ... up to the first perfect window ...
    let first_perfect = search_rows
        .iter()
        .position(|r| r.perfect())
        .expect("a perfect window");
    for (k, row) in search_rows[..=first_perfect].iter().enumerate() {
        assert_eq!((row.n_pre, row.n_post), (k + 1, k + 1));
        assert_eq!(row.r, Some(20));
    }
    assert!(
        !search_rows[0].perfect(),
        "(1, 1) is too short, as in the paper"
    );
    assert!(
        search_rows[0].test.f1() < 0.9,
        "{}",
        search_rows[0].test.row()
    );
    // ... then n_post down while the model stays perfect.
    let side = first_perfect + 1;
    let lowered = &search_rows[first_perfect + 1..];
    for (i, row) in lowered.iter().enumerate() {
        assert_eq!((row.n_pre, row.n_post), (side, side - 1 - i));
        let is_last = i + 1 == lowered.len();
        assert_eq!(
            row.perfect(),
            !is_last,
            "the search stops at the first imperfect n_post"
        );
    }
    let chosen = lowered.len().saturating_sub(1);
    let n_post = side - chosen;
    assert_eq!((last[0].n_pre, last[0].n_post), (side, n_post));
    assert_eq!(
        last[0].r, None,
        "the final model takes every negative window"
    );
    assert_eq!((r.model.n_pre, r.model.n_post), (side, n_post));
    // The final model, trained with every negative window: F1 on the test
    // windows and live over the test presses.
    assert!(last[0].test.f1() >= 0.95, "{}", last[0].test.row());
    assert!(last[0].live.detected >= 24, "{:?}", last[0].live);
}

#[test]
fn trained_on_200_presses_the_papers_window_detects_every_fresh_snap_live() {
    // The paper's final window (n_pre, n_post) = (5, 3), trained on 100
    // snaps (synthetic data is free), judged live on 50 fresh presses that
    // snap and 10 that only touch.
    let data = dataset(&SynthConfig {
        snaps: 200,
        touches: 40,
        ..SynthConfig::default()
    });
    let (train, test) = split_halves(&data);
    let (model, _) = train_final(&train, &test, 7, 5, 3, &SearchOptions::default()).unwrap();
    println!("{:?}", model.provenance);
    let l = live(&model, &fresh());
    println!("{l:?}");
    assert_eq!(l.snaps, 50);
    assert_eq!(l.detected, 50, "every snap detected: {l:?}");
    assert_eq!(
        l.false_positives, 0,
        "no false alarm before a snap or in a touch: {l:?}"
    );
    // At most n_post = 3 samples (12 ms) after the transient's peak.
    assert!(l.delays.iter().all(|&d| d <= 3), "{:?}", l.delays);
}
