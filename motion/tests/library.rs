//! The DMP library on disk: entries of both kinds, names, atomic writes
//! that never replace an entry, leftovers of a crashed writer, removal and
//! the parent chain.

use motion::csv;
use motion::file::{DmpFile, rfc3339_utc};
use motion::library::{
    Ancestor, DEMO_CSV, DEMO_META, Demonstration, EntryKind, Library, LibraryError, check_name,
    resolve_dir_with,
};
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};

fn tmpdir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("motion-lib-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn demo(name: &str, dims: usize, n: usize) -> Demonstration {
    let mut rows = Vec::with_capacity(n * dims);
    for k in 0..n {
        for j in 0..dims {
            rows.push(0.1 * j as f64 + (k as f64 * 0.004).sin() * 0.3 + 1.0 / 3.0);
        }
    }
    Demonstration {
        name: name.into(),
        dims,
        rows,
        mark_row: Some(n / 2),
        created_at: rfc3339_utc(1_700_000_000),
        source: "lead-through, instance test".into(),
    }
}

fn dmp_of(d: &Demonstration) -> DmpFile {
    let dmp = motion::dmp::Dmp::fit(&d.rows, d.dims, motion::DT, Default::default()).unwrap();
    DmpFile::from_dmp(&dmp, "ignored", "fitted", rfc3339_utc(1_700_000_100), None)
}

fn entries(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn open_creates_a_private_directory() {
    let top = tmpdir("open");
    let d = top.join("a/b");
    let lib = Library::open(&d).unwrap();
    assert_eq!(lib.dir(), d);
    let mode = std::fs::metadata(&d).unwrap().permissions().mode() & 0o777;
    assert_eq!(mode, 0o700);
    assert!(lib.list().unwrap().is_empty());
    // A file in the way is refused.
    let f = tmpdir("open-file");
    std::fs::write(&f, "x").unwrap();
    let e = Library::open(&f).unwrap_err();
    assert!(e.to_string().contains("not a directory"), "{e}");
    std::fs::remove_file(&f).unwrap();
    std::fs::remove_dir_all(&top).unwrap();
}

#[test]
fn demonstrations_and_dmps_round_trip() {
    let d = tmpdir("rt");
    let lib = Library::open(&d).unwrap();
    for dims in [1, 2, 7] {
        let dm = demo(&format!("demo-{dims}"), dims, 300);
        let path = lib.save_demonstration(&dm).unwrap();
        assert_eq!(path, d.join(format!("demo-{dims}")));
        let back = lib.demonstration(&dm.name).unwrap();
        assert_eq!(back, dm, "dims {dims}: bit-exact");
        // The CSV is the trajectory format with columns q0..
        let t = csv::load(&path.join(DEMO_CSV)).unwrap();
        assert_eq!(t.columns, csv::default_names(dims));
        assert_eq!(t.n_rows(), 300);
    }
    let mut f = dmp_of(&demo("x", 2, 300));
    f.demonstrations = vec!["demo-2".into()];
    f.lambda = Some(0.1);
    f.retained_until = Some(120);
    let p = lib.save_dmp("fit-2", &f).unwrap();
    assert_eq!(p, lib.dmp_path("fit-2"));
    let back = lib.dmp("fit-2").unwrap();
    assert_eq!(back.name, "fit-2", "the stored name is the entry's");
    assert_eq!(
        DmpFile {
            name: "ignored".into(),
            ..back.clone()
        },
        f
    );

    let list = lib.list().unwrap();
    let names: Vec<_> = list.iter().map(|e| (e.name.as_str(), e.kind)).collect();
    assert_eq!(
        names,
        [
            ("demo-1", EntryKind::Demonstration),
            ("demo-2", EntryKind::Demonstration),
            ("demo-7", EntryKind::Demonstration),
            ("fit-2", EntryKind::Dmp)
        ]
    );
    assert_eq!(list[2].dims, 7);
    assert_eq!(list[2].rows, Some(300));
    assert_eq!(list[3].description, "fitted");

    // Asking for the wrong kind says what it is.
    let e = lib.dmp("demo-1").unwrap_err();
    assert!(matches!(e, LibraryError::WrongKind { .. }), "{e}");
    assert_eq!(
        e.to_string(),
        "library entry 'demo-1' is a demonstration, not a dmp"
    );
    let e = lib.demonstration("nope").unwrap_err();
    assert!(matches!(e, LibraryError::NotFound { .. }), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn an_existing_name_is_refused_and_the_old_entry_untouched() {
    let d = tmpdir("exists");
    let lib = Library::open(&d).unwrap();
    let first = dmp_of(&demo("a", 1, 200));
    lib.save_dmp("reach", &first).unwrap();
    let before = std::fs::read(lib.dmp_path("reach")).unwrap();
    let mut second = first.clone();
    second.description = "a corrected one".into();
    second.parent = Some("reach".into());
    let e = lib.save_dmp("reach", &second).unwrap_err();
    assert!(matches!(e, LibraryError::Exists { .. }), "{e}");
    assert!(e.to_string().contains("'reach' exists"), "{e}");
    assert_eq!(std::fs::read(lib.dmp_path("reach")).unwrap(), before);
    // One namespace: a demonstration cannot take a DMP's name either.
    let e = lib.save_demonstration(&demo("reach", 1, 10)).unwrap_err();
    assert!(matches!(e, LibraryError::Exists { .. }), "{e}");
    assert_eq!(std::fs::read(lib.dmp_path("reach")).unwrap(), before);
    // Nothing else was left behind.
    assert_eq!(entries(&d), ["reach"]);
    // Its own parent is refused.
    let e = lib.save_dmp(
        "loop",
        &DmpFile {
            parent: Some("loop".into()),
            ..first.clone()
        },
    );
    assert!(e.unwrap_err().to_string().contains("its own parent"));
    assert_eq!(entries(&d), ["reach"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn racing_writers_of_one_name_one_wins() {
    let d = tmpdir("race");
    let lib = Library::open(&d).unwrap();
    let threads: Vec<_> = (0..8)
        .map(|i| {
            let lib = lib.clone();
            std::thread::spawn(move || {
                let mut f = dmp_of(&demo("a", 1, 100));
                f.description = format!("writer {i}");
                lib.save_dmp("same", &f).map(|_| i)
            })
        })
        .collect();
    let results: Vec<_> = threads.into_iter().map(|t| t.join().unwrap()).collect();
    let winners: Vec<usize> = results
        .iter()
        .filter_map(|r| r.as_ref().ok().copied())
        .collect();
    assert_eq!(winners.len(), 1, "{results:?}");
    for r in &results {
        if let Err(e) = r {
            assert!(matches!(e, LibraryError::Exists { .. }), "{e}");
        }
    }
    assert_eq!(
        lib.dmp("same").unwrap().description,
        format!("writer {}", winners[0])
    );
    assert_eq!(entries(&d), ["same"]);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_crashed_writers_leftovers_are_ignored_then_cleaned() {
    let d = tmpdir("leftover");
    let lib = Library::open(&d).unwrap();
    lib.save_dmp("kept", &dmp_of(&demo("a", 1, 100))).unwrap();
    // A writer (pid 999999999: not a process) died half-way through an
    // entry, and one through a removal.
    let dead = d.join(".tmp-999999999-0-half");
    std::fs::create_dir(&dead).unwrap();
    std::fs::write(dead.join(DEMO_CSV), "q0\n1\n").unwrap();
    let rm = d.join(".rm-999999999-3-gone");
    std::fs::create_dir(&rm).unwrap();
    // A live writer's (this process's) temporary directory.
    let live = d.join(format!(".tmp-{}-77-busy", std::process::id()));
    std::fs::create_dir(&live).unwrap();
    let names: Vec<_> = lib.list().unwrap().into_iter().map(|e| e.name).collect();
    assert_eq!(names, ["kept"]);
    assert!(matches!(
        lib.demonstration("half"),
        Err(LibraryError::NotFound { .. })
    ));
    // The next open removes the dead writers' leftovers, not the live one's.
    let lib = Library::open(&d).unwrap();
    assert!(!dead.exists() && !rm.exists());
    assert!(live.exists());
    assert_eq!(lib.list().unwrap().len(), 1);
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn names_are_checked() {
    for ok in ["a", "reach-7", "v1.2_fixed", &"x".repeat(64)] {
        check_name(ok).unwrap();
    }
    for (bad, why) in [
        ("", "empty"),
        (".hidden", "starts with '.'"),
        ("-x", "starts with '-'"),
        ("a/b", "'/'"),
        ("..", "starts with '.'"),
        ("a b", "' '"),
        ("ä", "'ä'"),
        ("r.json", "ends in '.json'"),
        (&"x".repeat(65), "at most 64"),
    ] {
        let e = check_name(bad).unwrap_err();
        assert!(e.to_string().contains(why), "{bad:?}: {e}");
    }
    let d = tmpdir("names");
    let lib = Library::open(&d).unwrap();
    let e = lib
        .save_demonstration(&demo("../escape", 1, 10))
        .unwrap_err();
    assert!(matches!(e, LibraryError::BadName { .. }), "{e}");
    assert!(matches!(lib.dmp("a/b"), Err(LibraryError::BadName { .. })));
    assert!(matches!(lib.remove("."), Err(LibraryError::BadName { .. })));
    assert!(entries(&d).is_empty());
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_bad_demonstration_is_refused_and_nothing_stored() {
    let d = tmpdir("baddemo");
    let lib = Library::open(&d).unwrap();
    let mut nan = demo("nan", 2, 10);
    nan.rows[7] = f64::NAN;
    let e = lib.save_demonstration(&nan).unwrap_err().to_string();
    assert!(e.contains("row 3") && e.contains("column 1 ('q1')"), "{e}");
    let mut mark = demo("mark", 2, 10);
    mark.mark_row = Some(10);
    let e = lib.save_demonstration(&mark).unwrap_err().to_string();
    assert!(e.contains("'mark_row'") && e.contains("0..10"), "{e}");
    let mut dims = demo("dims", 2, 10);
    dims.dims = 8;
    assert!(
        lib.save_demonstration(&dims)
            .unwrap_err()
            .to_string()
            .contains("'dims'")
    );
    let mut ragged = demo("ragged", 2, 10);
    ragged.rows.pop();
    assert!(lib.save_demonstration(&ragged).is_err());
    let mut t = demo("time", 1, 10);
    t.created_at = "now".into();
    assert!(
        lib.save_demonstration(&t)
            .unwrap_err()
            .to_string()
            .contains("RFC 3339")
    );
    let mut empty = demo("empty", 1, 10);
    empty.rows.clear();
    assert!(lib.save_demonstration(&empty).is_err());
    assert!(entries(&d).is_empty());
    // A tampered entry: metadata and CSV disagree.
    lib.save_demonstration(&demo("ok", 2, 10)).unwrap();
    std::fs::write(d.join("ok").join(DEMO_CSV), "q0,q1\n1,2\n").unwrap();
    let e = lib.demonstration("ok").unwrap_err().to_string();
    assert!(
        e.contains(DEMO_META) && e.contains("'rows'") && e.contains("has 1 rows"),
        "{e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn removing_a_parent_is_allowed_and_the_child_says_so() {
    let d = tmpdir("lineage");
    let lib = Library::open(&d).unwrap();
    let base = dmp_of(&demo("a", 1, 100));
    lib.save_dmp("gen0", &base).unwrap();
    lib.save_dmp(
        "gen1",
        &DmpFile {
            parent: Some("gen0".into()),
            ..base.clone()
        },
    )
    .unwrap();
    lib.save_dmp(
        "gen2",
        &DmpFile {
            parent: Some("gen1".into()),
            ..base.clone()
        },
    )
    .unwrap();
    let chain = lib.lineage("gen2").unwrap();
    let names: Vec<_> = chain
        .iter()
        .map(|a| match a {
            Ancestor::Present(f) => f.name.clone(),
            other => panic!("{other:?}"),
        })
        .collect();
    assert_eq!(names, ["gen1", "gen0"]);
    lib.remove("gen1").unwrap();
    assert_eq!(entries(&d), ["gen0", "gen2"]);
    assert_eq!(
        lib.lineage("gen2").unwrap(),
        [Ancestor::Missing("gen1".into())]
    );
    assert!(matches!(
        lib.remove("gen1"),
        Err(LibraryError::NotFound { .. })
    ));
    // The removed name is free again.
    lib.save_dmp("gen1", &base).unwrap();
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn an_unreadable_entry_is_listed_with_its_reason() {
    let d = tmpdir("unreadable");
    let lib = Library::open(&d).unwrap();
    std::fs::create_dir(d.join("stray")).unwrap();
    lib.save_dmp("good", &dmp_of(&demo("a", 1, 100))).unwrap();
    std::fs::create_dir(d.join("broken")).unwrap();
    std::fs::write(d.join("broken").join("dmp.json"), "{\"schema_version\": 1,").unwrap();
    let list = lib.list().unwrap();
    let kinds: Vec<_> = list.iter().map(|e| (e.name.as_str(), e.kind)).collect();
    assert_eq!(
        kinds,
        [
            ("broken", EntryKind::Unreadable),
            ("good", EntryKind::Dmp),
            ("stray", EntryKind::Unreadable)
        ]
    );
    assert!(
        list[0].problem.as_ref().unwrap().contains("dmp.json"),
        "{:?}",
        list[0]
    );
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn the_directory_is_resolved_in_order() {
    use std::ffi::OsString;
    let env = |pairs: &'static [(&'static str, &'static str)]| {
        move |k: &str| {
            pairs
                .iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| OsString::from(v))
        }
    };
    let all = env(&[
        ("SNAPCELL_LIBRARY", "/env/lib"),
        ("XDG_DATA_HOME", "/xdg"),
        ("HOME", "/home/u"),
    ]);
    let cli = Path::new("/cli");
    let cfg = Path::new("/cfg");
    assert_eq!(resolve_dir_with(Some(cli), Some(cfg), &all).unwrap(), cli);
    assert_eq!(
        resolve_dir_with(None, Some(cfg), &all).unwrap(),
        Path::new("/env/lib")
    );
    let no_env = env(&[
        ("SNAPCELL_LIBRARY", ""),
        ("XDG_DATA_HOME", "/xdg"),
        ("HOME", "/home/u"),
    ]);
    assert_eq!(resolve_dir_with(None, Some(cfg), &no_env).unwrap(), cfg);
    assert_eq!(
        resolve_dir_with(None, None, &no_env).unwrap(),
        Path::new("/xdg/snapcell/library")
    );
    let relative_xdg = env(&[("XDG_DATA_HOME", "rel"), ("HOME", "/home/u")]);
    assert_eq!(
        resolve_dir_with(None, None, &relative_xdg).unwrap(),
        Path::new("/home/u/.local/share/snapcell/library")
    );
    assert!(matches!(
        resolve_dir_with(None, None, &env(&[])),
        Err(LibraryError::NoDirectory)
    ));
}
