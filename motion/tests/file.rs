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
        &json_with(|v| v["schema_version"] = 3.into()),
        None,
    );
    assert_eq!(field, "schema_version");
    assert!(matches!(pr, Problem::UnsupportedVersion { .. }));
    assert!(msg.contains("field 'schema_version'") && msg.contains('3'));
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

/// A version-1 document as shipped before schema 2 (no history fields).
const V1: &str = r#"{
  "schema_version": 1, "name": "old", "description": "", "created_at": "yesterday",
  "parent": "any parent name, schema 1 did not check it", "joints": 1, "tau": 1.0,
  "start": [0.0], "goal": [1.0], "weights": [[0.0, 0.5, 0.0]],
  "params": { "alpha_z": 25.0, "beta_z": 6.25, "alpha_x": 1.0, "n_basis": 3 }
}"#;

#[test]
fn version_1_files_still_load_and_keep_their_version() {
    let d = tmpdir("v1");
    let p = d.join("old.json");
    std::fs::write(&p, V1).unwrap();
    let f = file::load_file(&p, Some(1)).unwrap();
    assert_eq!(f.schema_version, 1);
    assert_eq!(f.demonstrations, Vec::<String>::new());
    assert_eq!((f.lambda, f.retained_until), (None, None));
    assert_eq!(f.to_dmp().unwrap().goal()[0], 1.0);
    f.save(&p).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert!(text.contains("\"schema_version\": 1"), "{text}");
    assert!(!text.contains("lambda"), "{text}");
    assert_eq!(file::load_file(&p, None).unwrap(), f);
    // The shipped files are version 1.
    let shipped = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/dmp/reach7.json");
    assert_eq!(
        file::load_file(&shipped, Some(7)).unwrap().schema_version,
        1
    );
    // History fields belong to version 2.
    let mut v: serde_json::Value = serde_json::from_str(V1).unwrap();
    v["lambda"] = 0.5.into();
    let (msg, _, field) = refuse("v1lambda", &v.to_string(), None);
    assert_eq!(field, "lambda");
    assert!(msg.contains("not in schema version 1"), "{msg}");
}

#[test]
fn version_2_history_round_trips_and_every_field_is_checked() {
    let d = tmpdir("v2");
    let p = d.join("new.json");
    let mut f = doc();
    assert_eq!(f.schema_version, 2);
    f.demonstrations = vec!["demo-1".into(), "demo-2".into()];
    f.lambda = Some(0.25);
    f.retained_until = Some(812);
    f.save(&p).unwrap();
    let back = file::load_file(&p, None).unwrap();
    assert_eq!(back, f);
    assert_eq!(back.lambda, Some(0.25));
    assert_eq!(back.retained_until, Some(812));
    // Without history the fields are not written at all.
    let plain = serde_json::to_string(&doc()).unwrap();
    assert!(!plain.contains("lambda") && !plain.contains("demonstrations"));

    type Edit = Box<dyn Fn(&mut serde_json::Value)>;
    let cases: Vec<(&str, Edit, &str, &str)> = vec![
        (
            "lneg",
            Box::new(|v| v["lambda"] = (-1.0).into()),
            "lambda",
            "not >= 0",
        ),
        (
            "lnull",
            Box::new(|v| v["lambda"] = serde_json::Value::Null),
            "lambda",
            "",
        ),
        (
            "lstr",
            Box::new(|v| v["lambda"] = "x".into()),
            "lambda",
            "malformed",
        ),
        (
            "mneg",
            Box::new(|v| v["retained_until"] = (-3).into()),
            "retained_until",
            "malformed",
        ),
        (
            "mbig",
            Box::new(|v| v["retained_until"] = 1_000_000_000u64.into()),
            "retained_until",
            "not in 0..=",
        ),
        (
            "dbad",
            Box::new(|v| v["demonstrations"] = serde_json::json!(["ok", "no/slash"])),
            "demonstrations[1]",
            "not allowed",
        ),
        (
            "ddup",
            Box::new(|v| v["demonstrations"] = serde_json::json!(["a", "a"])),
            "demonstrations[1]",
            "again",
        ),
        (
            "pbad",
            Box::new(|v| v["parent"] = ".hidden".into()),
            "parent",
            "starts with '.'",
        ),
        (
            "tbad",
            Box::new(|v| v["created_at"] = "yesterday".into()),
            "created_at",
            "RFC 3339",
        ),
        (
            "desc",
            Box::new(|v| v["description"] = "x".repeat(5000).into()),
            "description",
            "at most 4096",
        ),
        (
            "extra",
            Box::new(|v| v["history"] = 1.into()),
            "history",
            "unknown field",
        ),
    ];
    for (name, edit, field, needle) in cases {
        let text = json_with(|v| edit(v));
        let d = tmpdir(name);
        let p = d.join(format!("{name}.json"));
        std::fs::write(&p, &text).unwrap();
        let e = file::load_file(&p, None);
        if name == "lnull" {
            // null = not set: an optional field may be null.
            assert_eq!(e.unwrap().lambda, None);
            continue;
        }
        let e = e.unwrap_err();
        let msg = e.to_string();
        assert!(msg.contains(&p.display().to_string()), "{name}: {msg}");
        assert!(
            e.field().unwrap_or("").starts_with(field) || msg.contains(field),
            "{name}: field {:?} in {msg}",
            e.field()
        );
        assert!(msg.contains(needle), "{name}: {msg}");
    }
    let text = json_with(|v| v["lambda"] = 7.into()).replace("\"lambda\": 7", "\"lambda\": 1e999");
    let (msg, pr, field) = refuse("lbig", &text, None);
    assert_eq!(field, "lambda");
    assert!(matches!(pr, Problem::NotFinite(_)), "{msg}");
}
