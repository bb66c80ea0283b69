//! `snapcell dmp correct` (issue 8, item 4): the correction from the
//! command line, on files, with its report, the stored DMP's history and
//! its refusals.

use std::path::Path;

use snapcell_e2e::snapcell;

/// A deficient trajectory (2 joints, 500 rows: a smooth move that ends
/// 0.2 rad off) and a corrective demonstration (back along it from its end
/// to row 300, then on to the right end), as CSV.
fn write_case(dir: &Path) -> (String, String) {
    let s = |t: f64| t * t * t * (10.0 - 15.0 * t + 6.0 * t * t);
    let deficient: Vec<[f64; 2]> = (0..500)
        .map(|k| {
            let t = s(k as f64 / 499.0);
            [0.8 * t, -0.5 * t]
        })
        .collect();
    let mut corrective: Vec<[f64; 2]> = (0..200).rev().map(|k| deficient[300 + k]).collect();
    let turn = deficient[300];
    for k in 1..=300 {
        let t = s(k as f64 / 300.0);
        corrective.push([
            turn[0] + t * (0.6 - turn[0]),
            turn[1] + t * (-0.1 - turn[1]),
        ]);
    }
    let csv = |rows: &[[f64; 2]]| {
        let mut out = String::from("q0,q1\n");
        for r in rows {
            out.push_str(&format!("{},{}\n", r[0], r[1]));
        }
        out
    };
    let (d, c) = (dir.join("d.csv"), dir.join("c.csv"));
    std::fs::write(&d, csv(&deficient)).unwrap();
    std::fs::write(&c, csv(&corrective)).unwrap();
    (d.display().to_string(), c.display().to_string())
}

fn read_csv(path: &Path) -> Vec<Vec<f64>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect()
}

#[test]
fn dmp_correct_writes_the_merged_trajectory_its_report_and_the_dmp_with_its_history() {
    let dir = tempfile::tempdir().unwrap();
    let lib = dir.path().join("lib");
    let lib_s = lib.display().to_string();
    let (d, c) = write_case(dir.path());
    let out = dir.path().join("merged.csv");
    let json = dir.path().join("report.json");
    // A parent to name.
    let (code, _, err) = snapcell(
        &[
            "dmp",
            "fit",
            "--demo",
            &d,
            "--name",
            "reach",
            "--library",
            &lib_s,
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let (code, stdout, err) = snapcell(
        &[
            "dmp",
            "correct",
            "--deficient",
            &d,
            "--corrective",
            &c,
            "--split",
            "199",
            "--lambda",
            "2",
            "--out",
            out.to_str().unwrap(),
            "--json",
            json.to_str().unwrap(),
            "--name",
            "reach-fixed",
            "--parent",
            "reach",
            "--library",
            &lib_s,
        ],
        None,
    );
    assert_eq!(code, 0, "{stdout}{err}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // The mark is row 199 of the corrective demonstration: its sample is
    // deficient row 300 (the operator retraced exactly), so M = 301.
    assert_eq!(report["retained_until"], 301, "{report}");
    assert_eq!(report["lambda"], 2.0);
    assert_eq!(report["solver"], "fast");
    for key in ["solve_ms", "deviation", "second_difference"] {
        assert!(report[key].as_f64().unwrap() >= 0.0, "{key}: {report}");
    }
    assert!(
        report["end_point_residual"].as_f64().unwrap() < 1e-9,
        "{report}"
    );
    assert!(
        report["end_direction_residual"].as_f64().unwrap() < 1e-9,
        "{report}"
    );
    // y_m (M rows) then y_cr (rows 199.. of the corrective, 301 rows).
    let merged = read_csv(&out);
    assert_eq!(merged.len(), 301 + 301);
    let cr = read_csv(Path::new(&c));
    assert_eq!(merged[301..], cr[199..]);
    for j in 0..2 {
        assert!((merged[300][j] - cr[199][j]).abs() < 1e-9);
    }
    // The stored DMP names its history.
    let (code, stdout, err) = snapcell(
        &["dmp", "show", "reach-fixed", "--json", "--library", &lib_s],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let show: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let text = show.to_string();
    assert!(text.contains("\"reach\""), "parent: {text}");
    assert!(text.contains("301"), "M: {text}");
    // The same with clarabel agrees with the fast path to 1e-6.
    let out2 = dir.path().join("merged-clarabel.csv");
    let (code, _, err) = snapcell(
        &[
            "dmp",
            "correct",
            "--deficient",
            &d,
            "--corrective",
            &c,
            "--split",
            "199",
            "--lambda",
            "2",
            "--solver",
            "clarabel",
            "--out",
            out2.to_str().unwrap(),
            "--library",
            &lib_s,
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let m2 = read_csv(&out2);
    let worst = merged
        .iter()
        .zip(&m2)
        .flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| (x - y).abs()))
        .fold(0.0, f64::max);
    assert!(worst < 1e-6, "fast vs clarabel: {worst}");
}

#[test]
fn dmp_correct_refuses_bad_input_naming_it_and_stores_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let lib = dir.path().join("lib");
    let lib_s = lib.display().to_string();
    let (d, c) = write_case(dir.path());
    let out = dir.path().join("merged.csv");
    let out_s = out.to_str().unwrap();
    let run = |extra: &[&str]| {
        let mut args = vec!["dmp", "correct", "--out", out_s, "--library", &lib_s];
        args.extend_from_slice(extra);
        snapcell(&args, None)
    };
    // The split row out of range.
    let (code, _, err) = run(&["--deficient", &d, "--corrective", &c, "--split", "500"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("500") && err.contains("c.csv"), "{err}");
    // A non-finite value, named by row and column.
    let bad = dir.path().join("bad.csv");
    let text = std::fs::read_to_string(&d)
        .unwrap()
        .replacen("\n0,", "\nNaN,", 1);
    std::fs::write(&bad, text).unwrap();
    let (code, _, err) = run(&[
        "--deficient",
        bad.to_str().unwrap(),
        "--corrective",
        &c,
        "--split",
        "199",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("bad.csv") && err.contains("row 0"), "{err}");
    // Mismatched columns.
    let three = dir.path().join("three.csv");
    std::fs::write(&three, "a,b,c\n0,0,0\n1,1,1\n2,2,2\n3,3,3\n").unwrap();
    let (code, _, err) = run(&[
        "--deficient",
        three.to_str().unwrap(),
        "--corrective",
        &c,
        "--split",
        "199",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("same columns"), "{err}");
    // A λ that is not positive.
    let (code, _, err) = run(&[
        "--deficient",
        &d,
        "--corrective",
        &c,
        "--split",
        "199",
        "--lambda=-1",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("lambda") || err.contains("λ"), "{err}");
    // A name that exists: refused before anything is written.
    let (code, _, err) = snapcell(
        &[
            "dmp",
            "fit",
            "--demo",
            &d,
            "--name",
            "taken",
            "--library",
            &lib_s,
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let (code, _, err) = run(&[
        "--deficient",
        &d,
        "--corrective",
        &c,
        "--split",
        "199",
        "--name",
        "taken",
    ]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("taken"), "{err}");
    assert!(!out.exists(), "nothing written after a refusal");
}
