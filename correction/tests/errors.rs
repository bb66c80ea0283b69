//! Every bad input gives its own error, whose message names the input, row
//! and column where there is one.

use correction::*;

fn line(rows: usize, dims: usize) -> Vec<f64> {
    (0..rows * dims).map(|k| 0.01 * k as f64).collect()
}

fn err(p: &Problem) -> (CorrectionError, String) {
    let e = correct(p, Solver::Auto).unwrap_err();
    let s = e.to_string();
    (e, s)
}

#[test]
fn every_bad_input_is_named() {
    let def = line(50, 2);
    let cor = line(40, 2);
    let ok = Problem {
        dims: 2,
        deficient: &def,
        corrective: &cor,
        split: 10,
        lambda: 1.0,
        retain_until: None,
    };
    assert!(correct(&ok, Solver::Auto).is_ok());

    for dims in [0, 8] {
        let (e, s) = err(&Problem { dims, ..ok });
        assert_eq!(e, CorrectionError::Dims(dims));
        assert!(
            s.contains(&format!("dims is {dims}")) && s.contains("1..=7"),
            "{s}"
        );
    }

    let (e, s) = err(&Problem {
        deficient: &def[..99],
        ..ok
    });
    assert!(
        matches!(
            e,
            CorrectionError::Length {
                input: "deficient",
                len: 99,
                dims: 2
            }
        ),
        "{e:?}"
    );
    assert!(
        s.starts_with("deficient: 99 values") && s.contains("2 columns"),
        "{s}"
    );
    let (_, s) = err(&Problem {
        corrective: &cor[..79],
        ..ok
    });
    assert!(s.starts_with("corrective: 79 values"), "{s}");

    let (e, s) = err(&Problem {
        deficient: &[],
        ..ok
    });
    assert_eq!(e, CorrectionError::Empty { input: "deficient" });
    assert!(s.contains("deficient trajectory is empty"), "{s}");
    let (_, s) = err(&Problem {
        corrective: &[],
        ..ok
    });
    assert!(s.contains("corrective trajectory is empty"), "{s}");

    let mut bad = def.clone();
    bad[2 * 17 + 1] = f64::NAN;
    let (e, s) = err(&Problem {
        deficient: &bad,
        ..ok
    });
    assert!(
        matches!(
            e,
            CorrectionError::NotFinite {
                input: "deficient",
                row: 17,
                column: 1,
                ..
            }
        ),
        "{e:?}"
    );
    assert_eq!(s, "deficient: row 17, column 1 is not finite (NaN)");
    let mut bad = cor.clone();
    bad[2 * 3] = f64::INFINITY;
    let (_, s) = err(&Problem {
        corrective: &bad,
        ..ok
    });
    assert_eq!(s, "corrective: row 3, column 0 is not finite (inf)");

    let (e, s) = err(&Problem {
        deficient: &def[..4],
        ..ok
    });
    assert_eq!(e, CorrectionError::DeficientTooShort { rows: 2, min: 3 });
    assert!(
        s.contains("has 2 row(s), at least 3 are needed")
            && s.contains("end constraints fix the last two"),
        "{s}"
    );

    let (e, s) = err(&Problem { split: 40, ..ok });
    assert_eq!(
        e,
        CorrectionError::SplitOutOfRange {
            split: 40,
            rows: 40
        }
    );
    assert!(
        s.contains("split row 40 is out of range") && s.contains("40 rows (0..=39)"),
        "{s}"
    );

    let (e, s) = err(&Problem { split: 39, ..ok });
    assert_eq!(
        e,
        CorrectionError::CorrectiveTooShort { split: 39, rows: 1 }
    );
    assert!(
        s.contains("corrective rows 39..40") && s.contains("at least 2 are needed"),
        "{s}"
    );

    for lambda in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let (e, s) = err(&Problem { lambda, ..ok });
        assert!(matches!(e, CorrectionError::Lambda(_)), "{e:?}");
        assert!(s.starts_with("lambda must be finite and > 0"), "{s}");
    }

    for m in [0, 2, 51] {
        let (e, s) = err(&Problem {
            retain_until: Some(m),
            ..ok
        });
        assert_eq!(
            e,
            CorrectionError::RetainUntilOutOfRange {
                m,
                rows: 50,
                min: 3
            }
        );
        assert!(
            s.contains(&format!("retain_until {m} is out of range")) && s.contains("3..=50"),
            "{s}"
        );
    }

    // y_cr¹ nearest to deficient row 1: M = 2 is too short, retain_until mends it.
    let near_start = [0.0, 0.0, 0.021, 0.029, 0.5, 0.5];
    let p = Problem {
        corrective: &near_start,
        split: 1,
        ..ok
    };
    let (e, s) = err(&p);
    assert_eq!(
        e,
        CorrectionError::RetainedTooShort {
            m: 2,
            nearest_row: 1,
            split: 1,
            min: 3
        }
    );
    assert!(
        s.contains("is row 1, which keeps M = 2") && s.contains("retain_until"),
        "{s}"
    );
    assert!(
        correct(
            &Problem {
                retain_until: Some(3),
                ..p
            },
            Solver::Auto
        )
        .is_ok()
    );

    // fit_merged checks its input too.
    assert_eq!(
        fit_merged(&def[..3], 2, 0.004).unwrap_err().to_string(),
        "merged: 3 values is not a whole number of rows of 2 columns"
    );
    let mut bad = def.clone();
    bad[9] = f64::NAN;
    assert_eq!(
        fit_merged(&bad, 2, 0.004).unwrap_err().to_string(),
        "merged: row 4, column 1 is not finite (NaN)"
    );
    assert!(matches!(
        fit_merged(&def, 2, 0.0).unwrap_err(),
        CorrectionError::Fit(_)
    ));
}

/// clarabel's failure is reported with its status (an iteration cap of 1
/// cannot reach `Solved`).
#[test]
fn clarabel_failure_names_its_status() {
    let def = line(50, 2);
    let cor: Vec<f64> = (0..40)
        .flat_map(|k| [0.3 + 0.001 * k as f64, 0.31])
        .collect();
    let ydr = &def[..30 * 2];
    let mut out = vec![0.0; ydr.len()];
    let cs = cone::ConeSettings {
        max_iter: 1,
        ..Default::default()
    };
    let e = cone::solve_with(2, ydr, &cor[..2], &cor[2..4], 1.0, &mut out, &cs).unwrap_err();
    assert!(
        matches!(&e, CorrectionError::Clarabel { status, iterations: 1, .. } if status == "MaxIterations"),
        "{e:?}"
    );
    let s = e.to_string();
    assert!(
        s.starts_with("clarabel did not solve the cone programme: status MaxIterations after 1 iterations (relative gap "),
        "{s}"
    );
}
