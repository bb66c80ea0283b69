//! The synthetic data sets are frozen: the shipped model
//! (config/models/snapfit.toml) and tests/paper3.rs were made from them, so
//! a refactoring of the physics (`snapfit::physics`) must reproduce every
//! bit. The hashes below were recorded from the generator before the
//! physics was moved out of `synth` (commit 108f915).

use snapfit::dataset::Episode;
use snapfit::synth::{SynthConfig, dataset};

/// FNV-1a over every torque's bits, every episode's length, snap index,
/// channel count and kind.
fn hash(eps: &[Episode]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for e in eps {
        eat(e.n as u64);
        eat(e.tau.len() as u64);
        eat(e.snap.map_or(u64::MAX, |s| s as u64));
        for b in e.kind.bytes() {
            eat(u64::from(b));
        }
        for tau in &e.tau {
            for x in tau {
                eat(x.to_bits());
            }
        }
    }
    h
}

fn summary(eps: &[Episode]) -> (usize, usize, Vec<Option<usize>>) {
    (
        eps.len(),
        eps.iter().map(|e| e.tau.len()).sum(),
        eps.iter().take(5).map(|e| e.snap).collect(),
    )
}

#[test]
fn the_default_data_set_is_unchanged() {
    let eps = dataset(&SynthConfig::default());
    println!("default: {:#x} {:?}", hash(&eps), summary(&eps));
    assert_eq!(
        summary(&eps),
        (
            60,
            39237,
            vec![Some(476), Some(677), Some(455), Some(518), Some(503)]
        )
    );
    assert_eq!(hash(&eps), 0x60a9_7563_a91f_b800);
}

#[test]
fn the_six_joint_and_training_data_sets_are_unchanged() {
    let six = dataset(&SynthConfig {
        joints: 6,
        seed: 7,
        snaps: 20,
        touches: 5,
        ..SynthConfig::default()
    });
    println!("six: {:#x} {:?}", hash(&six), summary(&six));
    // The shipped model's training set (its provenance: 200 snaps, 40
    // touches, 7 joints, seed 1).
    let train = dataset(&SynthConfig {
        snaps: 200,
        touches: 40,
        ..SynthConfig::default()
    });
    println!("train: {:#x} {:?}", hash(&train), summary(&train));
    assert_eq!(
        summary(&six),
        (
            25,
            16624,
            vec![Some(529), Some(406), Some(479), Some(444), Some(648)]
        )
    );
    assert_eq!(hash(&six), 0x1ab2_5e78_de69_0703);
    assert_eq!(summary(&train).0, 240);
    assert_eq!(summary(&train).1, 154_399);
    assert_eq!(hash(&train), 0xa82c_6fb7_d4ee_a664);
}
