//! DMP fitting, rollout, coupled execution without perturbation, 7 joints.
#![allow(clippy::needless_range_loop)]

use motion::coupled::{CoupledDmp, CouplingParams};
use motion::dmp::{Dmp, DmpError, DmpParams};
use motion::paper2::{self, DEMO_SAMPLES, PerturbationKind, ScenarioConfig};
use motion::{DT, MAX_JOINTS};

#[test]
fn paper_demo_fit_reaches_goal() {
    let dmp = paper2::paper_dmp();
    assert_eq!(dmp.n_joints(), 1);
    assert!((dmp.tau() - 1.4).abs() < 1e-12);
    let g = dmp.goal()[0];
    assert!((g - 0.582_893).abs() < 1e-6, "g = {g}");
    let r = dmp.rollout(2 * DEMO_SAMPLES, DT);
    let last = r.last().unwrap();
    println!("|y_u(2N) - g| = {:.3e}", (last.y[0] - g).abs());
    assert!((last.y[0] - g).abs() < 1e-4);
    assert!(last.yd[0].abs() < 1e-3);
    // The first part reproduces the demonstration's hump (15 bases smooth
    // its kinks: peak 0.864 instead of 1.0, as in the published y_u).
    let peak = r.iter().map(|s| s.y[0]).fold(f64::MIN, f64::max);
    assert!((peak - 0.8637).abs() < 1e-3, "peak {peak}");
}

#[test]
fn coupled_without_error_equals_rollout_exactly() {
    let dmp = paper2::paper_dmp();
    let r = dmp.rollout(2100, DT);
    let mut c = CoupledDmp::new(dmp, CouplingParams::default());
    let mut y_a = c.dmp().start().to_owned();
    for s in &r {
        let reference = c.step(&y_a, DT);
        assert_eq!(reference.y_c[0].to_bits(), s.y[0].to_bits());
        assert_eq!(reference.yd_c[0].to_bits(), s.yd[0].to_bits());
        assert_eq!(reference.ydd_c[0].to_bits(), s.ydd[0].to_bits());
        assert_eq!(reference.tau_a, c.dmp().tau());
        // The arm is exactly where the DMP will be next.
        y_a = c.state().y;
    }
}

#[test]
fn closed_loop_ideal_run_equals_uncoupled_dmp() {
    let run = paper2::run(&ScenarioConfig::new(
        motion::control::Law::TwoDof,
        PerturbationKind::None,
        false,
    ));
    let mut max_c = 0.0f64;
    let mut max_a = 0.0f64;
    for row in &run.rows {
        max_c = max_c.max((row.y_c - row.y_u).abs());
        max_a = max_a.max((row.y_a - row.y_u).abs());
    }
    println!(
        "ideal 2DOF, no perturbation: max|y_c-y_u| = {max_c:.2e}, max|y_a-y_u| = {max_a:.2e}, max tau_a/tau - 1 = {:.2e}",
        run.summary.max_tau_ratio - 1.0
    );
    assert!(max_c < 1e-9);
    assert!(max_a < 1e-9);
    assert!(run.summary.max_tau_ratio - 1.0 < 1e-12);
}

fn seven_joint_demo() -> Vec<[f64; 7]> {
    // 10 s at 250 Hz: a minimum-jerk move per joint plus a bump, held still
    // for the last 0.5 s.
    let n = 2500;
    (0..n)
        .map(|k| {
            let s = (k as f64 / (n as f64 - 125.0)).min(1.0);
            let mj = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
            std::array::from_fn(|j| {
                let amp = 0.3 + 0.2 * j as f64 * if j % 2 == 0 { 1.0 } else { -1.0 };
                let bump = 0.1 * (j as f64 + 1.0) / 7.0 * (std::f64::consts::PI * s).sin().powi(2);
                0.1 * j as f64 + amp * mj + bump
            })
        })
        .collect()
}

#[test]
fn seven_joint_fit_reaches_goal() {
    let demo = seven_joint_demo();
    let dmp = Dmp::fit_rows(&demo, DT).unwrap();
    assert_eq!(dmp.n_joints(), MAX_JOINTS);
    let r = dmp.rollout(2 * demo.len(), DT);
    let last = r.last().unwrap();
    let mut worst = 0.0f64;
    for j in 0..7 {
        worst = worst.max((last.y[j] - demo.last().unwrap()[j]).abs());
    }
    // And the shape: within 6 cm/rad of the demonstration (moves of up to
    // 1.5 rad; 15 bases over 10 s smooth the demo a little).
    let mut shape = 0.0f64;
    for (k, d) in demo.iter().enumerate() {
        for j in 0..7 {
            shape = shape.max((r[k].y[j] - d[j]).abs());
        }
    }
    println!("7 joints: final error {worst:.2e}, max deviation from demo {shape:.3}");
    assert!(worst < 1e-3);
    assert!(shape < 0.06);
}

#[test]
fn time_scale_and_goal_change() {
    let demo = seven_joint_demo();
    let mut dmp = Dmp::fit_rows(&demo, DT).unwrap();
    let base = dmp.rollout(2500, DT);
    let tau = dmp.tau();
    dmp.set_tau(2.0 * tau).unwrap();
    let slow = dmp.rollout(5000, DT);
    let mut dev = 0.0f64;
    for k in 0..2500 {
        for j in 0..7 {
            dev = dev.max((slow[2 * k].y[j] - base[k].y[j]).abs());
        }
    }
    println!("time scale x2: max deviation {dev:.2e}");
    assert!(dev < 2e-3);
    let new_goal: Vec<f64> = (0..7).map(|j| 1.0 - 0.1 * j as f64).collect();
    dmp.set_tau(tau).unwrap();
    dmp.set_goal(&new_goal).unwrap();
    let r = dmp.rollout(6000, DT);
    for j in 0..7 {
        assert!((r.last().unwrap().y[j] - new_goal[j]).abs() < 1e-3);
    }
    assert!(dmp.set_tau(0.0).is_err());
    assert!(dmp.set_goal(&[f64::NAN; 7]).is_err());
    assert!(dmp.set_goal(&[0.0; 3]).is_err());
}

#[test]
fn fit_rejects_bad_input() {
    let p = DmpParams::default();
    assert_eq!(
        Dmp::fit(&[0.0, f64::NAN, 1.0], 1, DT, p),
        Err(DmpError::NotFinite {
            what: "demo[1][0]".into()
        })
    );
    assert_eq!(Dmp::fit(&[0.0; 16], 8, DT, p), Err(DmpError::JointCount(8)));
    assert_eq!(Dmp::fit(&[0.0; 4], 2, DT, p), Err(DmpError::TooShort(2)));
    assert!(Dmp::fit(&[0.0; 10], 1, 0.0, p).is_err());
    assert!(Dmp::fit(&[0.0; 10], 1, DT, DmpParams { n_basis: 1, ..p }).is_err());
    // A joint that does not move gets zero weights and stays put.
    let d = Dmp::fit(&[0.5; 30], 1, DT, p).unwrap();
    assert!(d.weights(0).iter().all(|w| *w == 0.0));
    assert!(d.rollout(100, DT).iter().all(|s| s.y[0] == 0.5));
}
