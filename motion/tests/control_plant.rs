//! Controller faults and limits, plant behaviour, loop stability vs delay.

use motion::control::{ControlFault, Controller, ControllerConfig, Law, Signal};
use motion::coupled::Reference;
use motion::plant::{ALL_JOINTS, Conditions, Knot, Measurement, Perturbation, Plant};
use motion::{DT, Joints, MAX_JOINTS};

fn reference(n: usize, y: f64, yd: f64, ydd: f64) -> Reference {
    let mut r = Reference {
        n,
        y_c: [0.0; MAX_JOINTS],
        yd_c: [0.0; MAX_JOINTS],
        ydd_c: [0.0; MAX_JOINTS],
        phase: 1.0,
        tau_a: 1.0,
        measurement_fault: false,
    };
    for j in 0..n {
        r.y_c[j] = y;
        r.yd_c[j] = yd;
        r.ydd_c[j] = ydd;
    }
    r
}

#[test]
fn two_dof_law_numbers() {
    let mut cfg = ControllerConfig::two_dof();
    cfg.velocity_filter_hz = None;
    let mut c = Controller::new(2, cfg).unwrap();
    let r = reference(2, 0.1, 0.2, 0.3);
    let m = Measurement::default();
    let u = c.step(&r, &m, DT).unwrap();
    // 25·0.1 + 10·0.2 + 0.3
    assert!((u.ydd_r[0] - 4.8).abs() < 1e-12 && (u.ydd_r[1] - 4.8).abs() < 1e-12);
    assert_eq!(u.ydd_r[2], 0.0);
    let mut b = Controller::new(
        1,
        ControllerConfig {
            velocity_filter_hz: None,
            ..ControllerConfig::baseline()
        },
    )
    .unwrap();
    let u = b.step(&reference(1, 0.01, 0.02, 5.0), &m, DT).unwrap();
    assert!((u.ydd_r[0] - (10.0 + 2.5)).abs() < 1e-12);
}

#[test]
fn non_finite_inputs_are_faults_and_do_not_touch_state() {
    let cfg = ControllerConfig::two_dof();
    let good_r = reference(3, 0.1, 0.0, 0.0);
    let good_m = Measurement {
        y: [0.05; MAX_JOINTS],
        yd: [0.3; MAX_JOINTS],
    };
    let mut c = Controller::new(3, cfg).unwrap();
    let mut twin = Controller::new(3, cfg).unwrap();
    c.step(&good_r, &good_m, DT).unwrap();
    twin.step(&good_r, &good_m, DT).unwrap();
    let mut faults = 0;
    for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        for which in 0..5 {
            let mut r = good_r;
            let mut m = good_m;
            match which {
                0 => r.y_c[2] = bad,
                1 => r.yd_c[2] = bad,
                2 => r.ydd_c[2] = bad,
                3 => m.y[2] = bad,
                _ => m.yd[2] = bad,
            }
            let e = c.step(&r, &m, DT).unwrap_err();
            faults += 1;
            let expected = [
                Signal::RefPosition,
                Signal::RefVelocity,
                Signal::RefAcceleration,
                Signal::MeasPosition,
                Signal::MeasVelocity,
            ][which];
            assert_eq!(
                e,
                ControlFault::NonFinite {
                    signal: expected,
                    joint: 2
                }
            );
        }
    }
    // Overflowing but finite inputs: an error too, never inf.
    let mut r = good_r;
    r.y_c[0] = 1e308;
    assert!(matches!(
        c.step(&r, &good_m, DT),
        Err(ControlFault::NonFinite {
            signal: Signal::Output,
            ..
        })
    ));
    faults += 1;
    assert!(matches!(
        c.step(&good_r, &good_m, f64::NAN),
        Err(ControlFault::BadDt(_))
    ));
    faults += 1;
    assert_eq!(c.faults(), faults);
    // The filter state is untouched: the next good step equals the twin's.
    let a = c.step(&good_r, &good_m, DT).unwrap();
    let b = twin.step(&good_r, &good_m, DT).unwrap();
    assert_eq!(a, b);
    assert!(a.ydd_r.iter().all(|v| v.is_finite()));
}

#[test]
fn limits_are_enforced() {
    let cfg = ControllerConfig::two_dof();
    let mut c = Controller::new(1, cfg).unwrap();
    let m = Measurement::default();
    let u = c.step(&reference(1, 1e6, 0.0, 0.0), &m, DT).unwrap();
    assert_eq!(u.ydd_r[0], cfg.accel_limit);
    assert!(u.saturated);
    // Near the velocity limit the command may not push past it.
    let mut c = Controller::new(
        1,
        ControllerConfig {
            velocity_filter_hz: None,
            ..cfg
        },
    )
    .unwrap();
    let m = Measurement {
        y: [0.0; MAX_JOINTS],
        yd: [cfg.velocity_limit - 0.01; MAX_JOINTS],
    };
    let u = c.step(&reference(1, 1.0, 0.0, 0.0), &m, DT).unwrap();
    assert!((m.yd[0] + u.ydd_r[0] * DT) <= cfg.velocity_limit + 1e-12);
    assert!(u.saturated);
    assert!(Controller::new(0, cfg).is_err());
    assert!(
        Controller::new(
            1,
            ControllerConfig {
                accel_limit: f64::INFINITY,
                ..cfg
            }
        )
        .is_err()
    );
    assert!(
        Controller::new(
            1,
            ControllerConfig {
                velocity_filter_hz: Some(0.0),
                ..cfg
            }
        )
        .is_err()
    );
}

/// Regulation around a fixed set-point with `delay` samples of measurement
/// delay and no noise: returns (initial error, max |error| over the last 5 s).
fn regulate(law: Law, filter: Option<f64>, delay: usize, seconds: f64) -> (f64, f64) {
    let cfg = ControllerConfig {
        accel_limit: 1e4,
        velocity_limit: 100.0,
        velocity_filter_hz: filter,
        ..ControllerConfig::for_law(law)
    };
    let mut ctrl = Controller::new(1, cfg).unwrap();
    let mut plant = Plant::new(
        1,
        Conditions {
            delay_samples: delay,
            ..Conditions::ideal()
        },
        0,
    )
    .unwrap();
    let mut y0 = [0.0; MAX_JOINTS];
    y0[0] = 0.01;
    plant.reset(&y0);
    let r = reference(1, 0.0, 0.0, 0.0);
    let steps = (seconds / DT) as usize;
    let mut late = 0.0f64;
    for k in 0..steps {
        let m = plant.measured();
        let u = ctrl
            .step(&r, &m, DT)
            .map(|c| c.ydd_r)
            .unwrap_or([0.0; MAX_JOINTS]);
        plant.step(&u, DT);
        if k as f64 * DT > seconds - 5.0 {
            late = late.max(plant.true_state().y[0].abs());
        }
    }
    (0.01, late)
}

#[test]
fn loop_stability_against_delay() {
    // 2DOF gains with the default 20 Hz velocity filter: 100 ms of delay is
    // inside the (filter-reduced) 120 ms margin, so the error decays.
    let f = Some(motion::control::DEFAULT_VELOCITY_FILTER_HZ);
    let (e0, late) = regulate(Law::TwoDof, f, 25, 40.0);
    println!("2DOF, 25 samples: late error {late:.2e} of {e0}");
    assert!(late < 1e-3 * e0);
    // 40 samples (160 ms) is beyond it: the error grows.
    let (_, late) = regulate(Law::TwoDof, f, 40, 40.0);
    println!("2DOF, 40 samples: late error {late:.2e}");
    assert!(late > 0.01, "{late}");
    // Baseline gains, unfiltered velocity (as in the paper's ideal runs):
    // 8 ms fine, 12 and 16 ms unstable.
    let (e0, late2) = regulate(Law::Baseline, None, 2, 20.0);
    let (_, late3) = regulate(Law::Baseline, None, 3, 20.0);
    let (_, late4) = regulate(Law::Baseline, None, 4, 20.0);
    println!("baseline, 2 samples: {late2:.2e}; 3 samples: {late3:.2e}; 4 samples: {late4:.2e}");
    assert!(late2 < 1e-3 * e0);
    assert!(late3 > 10.0 * e0);
    assert!(late4 > 10.0 * e0);
    // The baseline cannot even afford the 20 Hz filter (45° of lag at its
    // 125 rad/s crossover) with 8 ms of delay.
    let (_, late_f) = regulate(Law::Baseline, f, 2, 20.0);
    println!("baseline, 2 samples, 20 Hz filter: {late_f:.2e}");
    assert!(late_f > 10.0 * e0);
}

#[test]
fn plant_follows_commands_and_perturbations() {
    let mut p = Plant::new(2, Conditions::ideal(), 1).unwrap();
    let mut a = [0.0; MAX_JOINTS];
    a[0] = 1.0;
    for _ in 0..250 {
        p.step(&a, DT);
    }
    let s = *p.true_state();
    assert!((s.t - 1.0).abs() < 1e-9);
    assert!((s.yd[0] - 1.0).abs() < 1e-12);
    assert!((s.y[0] - 0.5).abs() < 0.003); // semi-implicit Euler: 0.502
    assert_eq!(s.y[1], 0.0);
    // Stop, on joint 0 only, for exactly 250 samples.
    let mut p = Plant::new(2, Conditions::ideal(), 1)
        .unwrap()
        .with_perturbation(Perturbation::Stop {
            t0: 1.0,
            t1: 2.0,
            joints: 0b01,
        });
    let mut held = 0;
    let mut a = [0.0; MAX_JOINTS];
    a[0] = 1.0;
    a[1] = 1.0;
    for _ in 0..750 {
        let before = p.true_state().y[0];
        p.step(&a, DT);
        if p.true_state().y[0] == before {
            held += 1;
        }
    }
    assert_eq!(held, 250);
    assert!(p.true_state().yd[1] > 2.9);
    // Move imposes the velocity; a velocity profile interpolates.
    let mut v: Joints = [0.0; MAX_JOINTS];
    v[0] = 0.15;
    let mut p = Plant::new(1, Conditions::ideal(), 1)
        .unwrap()
        .with_perturbation(Perturbation::Move {
            t0: 0.0,
            t1: 1.0,
            velocity: v,
            joints: ALL_JOINTS,
        });
    for _ in 0..250 {
        p.step(&[0.0; MAX_JOINTS], DT);
    }
    assert!((p.true_state().y[0] - 0.15).abs() < 1e-9);
    let k = |t: f64, v: f64| Knot {
        t,
        value: [v; MAX_JOINTS],
    };
    let mut p = Plant::new(1, Conditions::ideal(), 1)
        .unwrap()
        .with_perturbation(Perturbation::VelocityProfile {
            knots: vec![k(0.0, 0.0), k(1.0, 1.0)],
            joints: ALL_JOINTS,
        });
    for _ in 0..125 {
        p.step(&[0.0; MAX_JOINTS], DT);
    }
    assert!((p.true_state().yd[0] - 0.5).abs() < 1e-9);
    let mut p = Plant::new(1, Conditions::ideal(), 1)
        .unwrap()
        .with_perturbation(Perturbation::AccelProfile {
            knots: vec![k(0.0, 2.0), k(1.0, 2.0)],
        });
    for _ in 0..250 {
        p.step(&[0.0; MAX_JOINTS], DT);
    }
    assert!((p.true_state().yd[0] - 2.0).abs() < 1e-9);
    // Non-finite commands do not poison the plant.
    p.step(&[f64::NAN; MAX_JOINTS], DT);
    assert!(p.true_state().y[0].is_finite());
}

#[test]
fn plant_delay_and_noise_statistics() {
    let cond = Conditions {
        delay_samples: 3,
        ..Conditions::ideal()
    };
    let mut p = Plant::new(1, cond, 1).unwrap();
    let mut a = [0.0; MAX_JOINTS];
    a[0] = 1.0;
    let mut hist = vec![p.true_state().y[0]];
    for _ in 0..20 {
        p.step(&a, DT);
        hist.push(p.true_state().y[0]);
        let k = hist.len() - 1;
        assert_eq!(p.measured().y[0], hist[k.saturating_sub(3)]);
    }
    // Noise levels: white 1 mm, slow 1 mm (correlated), velocity 1 mm/s.
    let n = 100_000;
    let mut white = Plant::new(
        1,
        Conditions {
            position_noise: 1e-3,
            ..Conditions::ideal()
        },
        5,
    )
    .unwrap();
    let mut slow = Plant::new(
        1,
        Conditions {
            slow_error: 1e-3,
            ..Conditions::ideal()
        },
        5,
    )
    .unwrap();
    let mut vel = Plant::new(
        1,
        Conditions {
            velocity_noise: 1e-3,
            ..Conditions::ideal()
        },
        5,
    )
    .unwrap();
    let (mut sw, mut ss, mut lag1) = (0.0, 0.0, 0.0);
    let mut prev = 0.0;
    let mut dv = 0.0;
    for _ in 0..n {
        white.step(&[0.0; MAX_JOINTS], DT);
        slow.step(&[0.0; MAX_JOINTS], DT);
        let v0 = vel.true_state().yd[0];
        vel.step(&[0.0; MAX_JOINTS], DT);
        let w = white.measured().y[0];
        let s = slow.measured().y[0];
        sw += w * w;
        ss += s * s;
        lag1 += s * prev;
        prev = s;
        dv += (vel.true_state().yd[0] - v0).powi(2);
    }
    let sd_w = (sw / n as f64).sqrt();
    let sd_s = (ss / n as f64).sqrt();
    let rho = lag1 / ss;
    let sd_v = (dv / n as f64).sqrt();
    println!(
        "white {sd_w:.2e}, slow {sd_s:.2e} (lag-1 corr {rho:.4}), velocity increments {sd_v:.2e}"
    );
    assert!((sd_w - 1e-3).abs() < 2e-5);
    assert!((sd_s - 1e-3).abs() < 1.5e-4); // 400 s of a 1 s process: few samples
    assert!((rho - (-DT / 1.0f64).exp()).abs() < 1e-3);
    assert!((sd_v - 1e-3).abs() < 2e-5);
    // Same seed, same stream; another seed, another.
    let mk = |seed| {
        let mut p = Plant::new(1, Conditions::realistic(), seed).unwrap();
        (0..100)
            .map(|_| {
                p.step(&[0.0; MAX_JOINTS], DT);
                p.measured().y[0].to_bits()
            })
            .collect::<Vec<_>>()
    };
    assert_eq!(mk(3), mk(3));
    assert_ne!(mk(3), mk(4));
    assert!(
        Plant::new(
            1,
            Conditions {
                delay_samples: 10_000,
                ..Conditions::ideal()
            },
            0
        )
        .is_err()
    );
    assert!(
        Plant::new(
            1,
            Conditions {
                position_noise: -1.0,
                ..Conditions::ideal()
            },
            0
        )
        .is_err()
    );
}
