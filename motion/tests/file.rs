//! DMP files: round trip, atomic save, and every kind of bad file refused
//! with a message naming the file and the field.

use motion::file::{self, DmpFile, Problem, SCHEMA_VERSION, rfc3339_utc};
use motion::paper2;
use std::path::PathBuf;

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("motion-file-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn doc() -> DmpFile {
    DmpFile::from_dmp(
        &paper2::paper_dmp(),
        "paper2",
        "Paper II demonstration",
        rfc3339_utc(1_700_000_000),
        Some("demo-1".into()),
    )
}

#[test]
fn round_trip_and_atomic_save() {
    let d = tmpdir("rt");
    let p = d.join("paper2.json");
    let f = doc();
    f.save(&p).unwrap();
    let back = file::load_file(&p, Some(1)).unwrap();
    assert_eq!(back, f);
    assert_eq!(file::load(&p).unwrap(), paper2::paper_dmp());
    assert_eq!(back.schema_version, SCHEMA_VERSION);
    // Overwrite; no temporary file is left behind.
    let mut f2 = f.clone();
    f2.description = "second".into();
    f2.save(&p).unwrap();
    assert_eq!(file::load_file(&p, None).unwrap().description, "second");
    let names: Vec<_> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(names.len(), 1, "{names:?}");
    // A document that cannot be represented is refused and the old file stays.
    let mut bad = f.clone();
    bad.weights[0][3] = f64::NAN;
    let e = bad.save(&p).unwrap_err();
    assert!(e.to_string().contains("weights[0][3]"), "{e}");
    assert_eq!(file::load_file(&p, None).unwrap().description, "second");
    assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
}

/// Writes `text` to a file and loads it; returns the error message.
fn refuse(name: &str, text: &str, expected_joints: Option<usize>) -> (String, Problem, String) {
    let d = tmpdir(name);
    let p = d.join(format!("{name}.json"));
    std::fs::write(&p, text).unwrap();
    let e = file::load_file(&p, expected_joints).unwrap_err();
    let msg = e.to_string();
    println!("{msg}");
    assert!(msg.contains(&p.display().to_string()), "no path in: {msg}");
    (
        msg,
        e.problem().unwrap().clone(),
        e.field().unwrap().to_string(),
    )
}

fn json_with(f: impl FnOnce(&mut serde_json::Value)) -> String {
    let mut v = serde_json::to_value(doc()).unwrap();
    f(&mut v);
    serde_json::to_string_pretty(&v).unwrap()
}

#[test]
fn wrong_version() {
    let (msg, pr, field) = refuse(
        "version",
        &json_with(|v| v["schema_version"] = 2.into()),
        None,
    );
    assert_eq!(field, "schema_version");
    assert!(matches!(pr, Problem::UnsupportedVersion { .. }));
    assert!(msg.contains("field 'schema_version'") && msg.contains('2'));
    let (_, pr, field) = refuse(
        "noversion",
        &json_with(|v| {
            v.as_object_mut().unwrap().remove("schema_version");
        }),
        None,
    );
    assert_eq!((field.as_str(), pr), ("schema_version", Problem::Missing));
}

#[test]
fn wrong_joint_count() {
    // Unsupported count.
    let (_, pr, field) = refuse("joints9", &json_with(|v| v["joints"] = 9.into()), None);
    assert_eq!(field, "joints");
    assert_eq!(
        pr,
        Problem::JointCount {
            found: 9,
            expected: None
        }
    );
    // Not the expected one.
    let (msg, pr, _) = refuse("joints-exp", &json_with(|_| {}), Some(7));
    assert_eq!(
        pr,
        Problem::JointCount {
            found: 1,
            expected: Some(7)
        }
    );
    assert!(msg.contains("field 'joints'"));
    // Inconsistent lengths.
    let (_, pr, field) = refuse(
        "len-goal",
        &json_with(|v| v["goal"] = serde_json::json!([0.1, 0.2])),
        None,
    );
    assert_eq!(field, "goal");
    assert_eq!(
        pr,
        Problem::Length {
            found: 2,
            expected: 1
        }
    );
    let (_, pr, field) = refuse(
        "len-w",
        &json_with(|v| {
            v["weights"][0].as_array_mut().unwrap().pop();
        }),
        None,
    );
    assert_eq!(field, "weights[0]");
    assert_eq!(
        pr,
        Problem::Length {
            found: 14,
            expected: 15
        }
    );
}

#[test]
fn non_finite_values() {
    // A literal beyond f64 (overflows to inf): the parser refuses it and
    // the path tracker names the element.
    let text = json_with(|_| {});
    let w5 = serde_json::to_string(&doc().weights[0][5]).unwrap();
    let overflowed = text.replacen(&w5, "1e999", 1);
    assert_ne!(overflowed, text);
    let (msg, pr, field) = refuse("inf", &overflowed, None);
    assert_eq!(field, "weights[0][5]");
    assert!(matches!(pr, Problem::NotFinite(_)));
    assert!(msg.contains("field 'weights[0][5]': not finite"), "{msg}");
    // null, which is what JSON writers emit for NaN.
    let (msg, pr, field) = refuse(
        "null",
        &json_with(|v| v["weights"][0][2] = serde_json::Value::Null),
        None,
    );
    assert_eq!(field, "weights[0][2]");
    assert!(matches!(pr, Problem::NotFinite(_)), "{msg}");
    let (_, pr, field) = refuse(
        "tau-null",
        &json_with(|v| v["tau"] = serde_json::Value::Null),
        None,
    );
    assert_eq!(field, "tau");
    assert!(matches!(pr, Problem::NotFinite(_)));
    let (_, _, field) = refuse("tau-neg", &json_with(|v| v["tau"] = (-1.0).into()), None);
    assert_eq!(field, "tau");
}

#[test]
fn truncated_and_malformed() {
    let text = json_with(|_| {});
    let cut = &text[..text.find("weights").unwrap() + 40];
    let (msg, pr, field) = refuse("truncated", cut, None);
    assert!(field.starts_with("weights[0]"), "{field}");
    assert!(matches!(pr, Problem::Malformed(_)));
    assert!(msg.contains("EOF"), "{msg}");
    let (_, _, field) = refuse("empty", "", None);
    assert_eq!(field, "(document)");
    let (_, pr, field) = refuse("string-tau", &json_with(|v| v["tau"] = "fast".into()), None);
    assert_eq!(field, "tau");
    assert!(matches!(pr, Problem::Malformed(_)));
    let (_, pr, field) = refuse(
        "missing",
        &json_with(|v| {
            v["params"].as_object_mut().unwrap().remove("alpha_z");
        }),
        None,
    );
    assert_eq!((field.as_str(), pr), ("params.alpha_z", Problem::Missing));
    let (_, _, field) = refuse("unknown", &json_with(|v| v["colour"] = "red".into()), None);
    assert_eq!(field, "colour");
    // A missing file: an I/O error naming the file.
    let e = file::load("/nonexistent/dir/x.json").unwrap_err();
    assert!(e.to_string().contains("/nonexistent/dir/x.json"));
}
