//! Instance isolation (issue 10, item 2), with real `snapcell up`
//! processes: the cell directory (`SNAPCELL_RUN_DIR`, here one per test)
//! must be a directory of this user that nobody else may write to, and a
//! shared-memory file of the instance that another user owns stops the
//! start. Each refusal exits 2 naming the path, before anything of the
//! instance is touched; the normal case runs with every iceoryx2 file
//! outside `/dev/shm` in the cell directory.
//!
//! The tests of another owner chown to uid 65534 (nobody) and need root;
//! without it they print why and skip.

use std::ffi::OsStr;
use std::os::unix::fs::{MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};
use std::time::Duration;

use snapcell_e2e::{Cell, DEFAULT_CONFIG, process_alive, snapcell_env, unique_instance};

const NOBODY: u32 = 65534;

fn is_root() -> bool {
    runtime::cell_dir::euid() == 0
}

/// The instance's files in /dev/shm (iceoryx2's persistent per-prefix
/// node counter, `*.global_mgmt`, included when `all`).
fn shm_files(instance: &str, all: bool) -> Vec<String> {
    let prefix = shared_types::services::file_prefix(instance);
    let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with(&prefix) && (all || !n.ends_with(".global_mgmt")))
        .collect();
    v.sort();
    v
}

/// Removes the instance's files in /dev/shm when the test ends, passed or
/// not (iceoryx2 keeps its per-prefix node counter by design).
struct ShmGuard(String);

impl Drop for ShmGuard {
    fn drop(&mut self) {
        for f in shm_files(&self.0, true) {
            let _ = std::fs::remove_file(Path::new("/dev/shm").join(f));
        }
    }
}

/// `snapcell up` (the built-in default cell, 2 s) with the cell directory
/// `run_dir`: (exit status, stderr).
fn up(run_dir: &Path, instance: &str) -> (i32, String) {
    let (code, _, err) = snapcell_env(
        &[
            "up",
            "--headless",
            "--instance",
            instance,
            "--duration",
            "2s",
        ],
        None,
        &[(runtime::cell_dir::RUN_DIR_ENV, run_dir.as_os_str())],
    );
    (code, err)
}

/// Asserts a refusal: exit status 2, the message names `path` and `what`,
/// and nothing of the instance was created in /dev/shm.
fn assert_refused(code: i32, err: &str, path: &Path, what: &[&str], instance: &str) {
    assert_eq!(code, 2, "exit status 2 expected; stderr:\n{err}");
    assert!(
        err.contains(&path.display().to_string()),
        "the message names {}: {err}",
        path.display()
    );
    for w in what {
        assert!(err.contains(w), "the message says '{w}': {err}");
    }
    assert!(
        !err.contains("running ("),
        "the cell must not have started: {err}"
    );
    assert_eq!(
        shm_files(instance, true),
        Vec::<String>::new(),
        "a refused start touches no shared memory of the instance"
    );
    println!("refused as expected: {}", err.trim());
}

fn entries(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

#[test]
fn a_directory_of_another_owner_is_refused() {
    if !is_root() {
        println!(
            "skipped: chown to uid {NOBODY} needs root (euid {})",
            runtime::cell_dir::euid()
        );
        return;
    }
    let base = tempfile::tempdir().unwrap();
    let run = base.path().join("run");
    std::fs::create_dir(&run).unwrap();
    std::fs::set_permissions(&run, std::fs::Permissions::from_mode(0o700)).unwrap();
    std::os::unix::fs::chown(&run, Some(NOBODY), Some(NOBODY)).unwrap();
    let inst = unique_instance("iso-owner");
    let _shm = ShmGuard(inst.clone());
    let (code, err) = up(&run, &inst);
    assert_refused(
        code,
        &err,
        &run,
        &[
            &format!("owned by uid {NOBODY}"),
            "mode 0700",
            "SNAPCELL_RUN_DIR",
        ],
        &inst,
    );
    // Nothing was written into the other user's directory (no lock file).
    assert_eq!(entries(&run), Vec::<PathBuf>::new());
    assert_eq!(std::fs::metadata(&run).unwrap().uid(), NOBODY);
}

#[test]
fn a_directory_others_may_write_to_is_refused() {
    let base = tempfile::tempdir().unwrap();
    let run = base.path().join("run");
    std::fs::create_dir(&run).unwrap();
    let inst = unique_instance("iso-mode");
    let _shm = ShmGuard(inst.clone());
    for mode in [0o777, 0o720] {
        std::fs::set_permissions(&run, std::fs::Permissions::from_mode(mode)).unwrap();
        let (code, err) = up(&run, &inst);
        assert_refused(
            code,
            &err,
            &run,
            &[&format!("mode {mode:04o}"), "writable by group or others"],
            &inst,
        );
        assert_eq!(entries(&run), Vec::<PathBuf>::new());
        // The launcher did not "fix" the mode behind the user's back.
        assert_eq!(
            std::fs::metadata(&run).unwrap().permissions().mode() & 0o777,
            mode
        );
    }
}

#[test]
fn a_symlink_in_its_place_is_refused() {
    let base = tempfile::tempdir().unwrap();
    // A perfectly good private directory, reached through a symlink.
    let target = base.path().join("target");
    std::fs::create_dir(&target).unwrap();
    std::fs::set_permissions(&target, std::fs::Permissions::from_mode(0o700)).unwrap();
    let run = base.path().join("run");
    std::os::unix::fs::symlink(&target, &run).unwrap();
    let inst = unique_instance("iso-link");
    let _shm = ShmGuard(inst.clone());
    let (code, err) = up(&run, &inst);
    assert_refused(code, &err, &run, &["is a symlink"], &inst);
    // The link was not followed: no lock file, no iceoryx2 file behind it.
    assert_eq!(entries(&target), Vec::<PathBuf>::new());
}

#[test]
fn a_directory_too_long_for_the_event_sockets_is_refused() {
    let base = tempfile::tempdir().unwrap();
    let run = base.path().join("x".repeat(70));
    let inst = unique_instance("iso-long");
    let _shm = ShmGuard(inst.clone());
    let (code, err) = up(&run, &inst);
    // Said at once, not as iceoryx2's "ResourceCreationFailed" of a
    // listener half-way through the start.
    assert_refused(code, &err, &run, &["too long", "at most 107"], &inst);
}

#[test]
fn a_foreign_shared_memory_file_of_the_instance_is_refused() {
    if !is_root() {
        println!(
            "skipped: chown to uid {NOBODY} needs root (euid {})",
            runtime::cell_dir::euid()
        );
        return;
    }
    let base = tempfile::tempdir().unwrap();
    let run = base.path().join("run");
    let inst = unique_instance("iso-shm");
    let _shm = ShmGuard(inst.clone());
    let prefix = shared_types::services::file_prefix(&inst);
    let planted = PathBuf::from(format!("/dev/shm/{prefix}planted.data"));
    std::fs::write(&planted, b"not yours").unwrap();
    std::os::unix::fs::chown(&planted, Some(NOBODY), Some(NOBODY)).unwrap();
    let (code, err) = up(&run, &inst);
    let kept = planted.exists();
    let others: Vec<String> = shm_files(&inst, true)
        .into_iter()
        .filter(|f| !planted.ends_with(f))
        .collect();
    let _ = std::fs::remove_file(&planted);
    assert_eq!(code, 2, "exit status 2 expected; stderr:\n{err}");
    assert!(
        err.contains(&planted.display().to_string()) && err.contains(&format!("uid {NOBODY}")),
        "the message names the file and its owner: {err}"
    );
    assert!(kept, "the launcher left the other user's file alone");
    assert_eq!(others, Vec::<String>::new(), "nothing else was created");
    println!("refused as expected: {}", err.trim());
    // The directory itself was fine: made private, and the lock was
    // released with the refusing launcher.
    let m = std::fs::symlink_metadata(&run).unwrap();
    assert!(m.is_dir());
    assert_eq!(m.mode() & 0o777, 0o700);
    let lock = runtime::instance_lock::InstanceLock::acquire(&run, &inst).unwrap();
    drop(lock);
}

#[test]
fn the_normal_case_runs_in_its_own_directory() {
    let base = tempfile::tempdir().unwrap();
    // Absent: snapcell up creates it.
    let run = base.path().join("run");
    let inst = unique_instance("iso-ok");
    let _shm = ShmGuard(inst.clone());
    let iox_default_before = files_with(Path::new("/tmp/iceoryx2"), &inst);
    let mut cell = Cell::start_in(&run, &inst, DEFAULT_CONFIG, None);
    let status = cell.wait_running(Duration::from_secs(30));
    let launcher = cell.launcher_pid();
    assert_eq!(status.launcher_pid as i32, launcher);

    // A private directory of this user.
    let m = std::fs::symlink_metadata(&run).unwrap();
    assert!(m.is_dir());
    assert_eq!(m.mode() & 0o7777, 0o700);
    assert_eq!(m.uid(), runtime::cell_dir::euid());
    // The lock, with the launcher's pid, and iceoryx2's node and service
    // files all below it; none in iceoryx2's shared default root.
    let lock = run.join(format!("{inst}.lock"));
    assert_eq!(
        std::fs::read_to_string(&lock).unwrap().trim(),
        launcher.to_string()
    );
    for sub in ["nodes", "services"] {
        let n = files_with(&run.join(sub), &inst).len();
        assert!(n > 0, "iceoryx2 files of the instance in {sub}/: {n}");
    }
    assert!(!files_with(&run, &inst).is_empty());
    assert_eq!(
        files_with(Path::new("/tmp/iceoryx2"), &inst),
        iox_default_before,
        "no file of the instance in /tmp/iceoryx2"
    );
    assert!(iox_default_before.is_empty());

    // Every child was handed the launcher's directory, and none of them
    // holds the lock (close-on-exec); the launcher does.
    let pids: Vec<i32> = status.processes().iter().map(|p| p.pid as i32).collect();
    assert_eq!(pids.len(), 5);
    for &pid in &pids {
        let env = std::fs::read(format!("/proc/{pid}/environ")).unwrap();
        let want = format!("{}={}", runtime::cell_dir::RUN_DIR_ENV, run.display());
        assert!(
            env.split(|b| *b == 0).any(|v| v == want.as_bytes()),
            "pid {pid} has {want}"
        );
        assert!(
            !holds(pid, &lock),
            "child pid {pid} holds the lock file open"
        );
    }
    assert!(
        holds(launcher, &lock),
        "the launcher holds the lock file open"
    );

    // Clients find the cell through the same directory, and only there.
    let env = [(runtime::cell_dir::RUN_DIR_ENV, run.as_os_str())];
    let (code, out, err) = snapcell_env(&["status", "--instance", &inst, "--json"], None, &env);
    assert_eq!(code, 0, "{err}");
    let j: serde_json::Value = serde_json::from_str(&out).unwrap();
    assert_eq!(j["launcher_pid"], launcher);
    let elsewhere = base.path().join("elsewhere");
    let (code, _, err) = snapcell_env(
        &["status", "--instance", &inst],
        None,
        &[(runtime::cell_dir::RUN_DIR_ENV, OsStr::new(&elsewhere))],
    );
    assert_eq!(code, 1, "another cell directory sees no cell: {err}");
    assert!(err.contains("no cell"), "{err}");

    let (code, _, err) = snapcell_env(&["ctl", "--instance", &inst, "stop"], None, &env);
    assert_eq!(code, 0, "{err}");
    let exit = cell.wait_exit(Duration::from_secs(20));
    assert!(exit.success(), "{exit:?}\n{}", cell.stderr());
    let r = cell.report();
    assert!(r.ok, "{:?}", r.events);
    cell.assert_no_misses(&r);
    for pid in pids {
        assert!(!process_alive(pid), "pid {pid} outlived the cell");
    }
    // Everything of the run is gone but the lock file and iceoryx2's
    // persistent node counter of the prefix.
    assert_eq!(shm_files(&inst, false), Vec::<String>::new());
    assert!(
        files_with(&run, &inst).is_empty(),
        "{:?}",
        files_with(&run, &inst)
    );
    assert!(lock.exists());
}

/// Files below `dir` (recursively) whose name contains the instance's prefix.
fn files_with(dir: &Path, instance: &str) -> Vec<PathBuf> {
    let prefix = shared_types::services::file_prefix(instance);
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in rd.flatten() {
        let p = e.path();
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            out.extend(files_with(&p, instance));
        } else if e.file_name().to_string_lossy().contains(&prefix) {
            out.push(p);
        }
    }
    out.sort();
    out
}

/// Whether process `pid` has `file` open.
fn holds(pid: i32, file: &Path) -> bool {
    std::fs::read_dir(format!("/proc/{pid}/fd"))
        .unwrap()
        .flatten()
        .any(|fd| std::fs::read_link(fd.path()).is_ok_and(|l| l == file))
}
