//! Restarts that cannot help, with real processes: a process that refuses
//! its input (exit status 2) is not restarted blindly and says why; a
//! restart that never reports ready is killed after `ready_timeout_ms`; a
//! spent restart budget ends in a defined state; a hung best-effort process
//! is killed and restarted; the `dmp run` queue is bounded.

use std::os::unix::fs::PermissionsExt;
use std::path::Path;
use std::time::{Duration, Instant};

use shared_types::{CellMode, SupervisedState};
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);

fn state_is(s: SupervisedState) -> impl Fn(&shared_types::ProcessStatus) -> bool {
    move |p| p.state == s.code()
}

/// The cell's mode now.
fn mode(cell: &Cell) -> Option<CellMode> {
    cell.status().and_then(|s| s.cell_mode())
}
/// reach7 with its time constant set to `tau` (s), written to `path`.
fn write_reach(path: &Path, tau: f64) -> String {
    let mut doc: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(repo_file("config/dmp/reach7.json")).unwrap(),
    )
    .unwrap();
    doc["tau"] = tau.into();
    let text = doc.to_string();
    std::fs::write(path, &text).unwrap();
    text
}

#[test]
fn a_dmp_that_refuses_an_edited_task_file_is_not_restarted_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let task = dir.path().join("reach.json");
    let good = write_reach(&task, 0.5);
    let cfg = config_with(&[(
        "mode = \"hold\"",
        &format!(
            "mode = \"tasks\"\ntasks = [{{ name = \"reach\", file = \"{}\" }}]",
            task.display()
        ),
    )]);
    let inst = unique_instance("refuse");
    let mut cell = Cell::start(&inst, &cfg, None);
    cell.wait_running(Duration::from_secs(20));

    // Someone saves half a file; then dmp dies and is restarted onto it.
    std::fs::write(&task, &good[..good.len() / 2]).unwrap();
    signal(cell.pid_of("dmp"), libc::SIGKILL);
    let p = cell.wait_process(
        "dmp",
        Duration::from_secs(10),
        "refused its input",
        state_is(SupervisedState::Refused),
    );
    assert_eq!(p.pid, 0);
    assert_eq!(p.restarts, 1, "one restart, onto the bad file");
    assert_eq!(p.last_exit.as_str(), "exit status 2 (refused its input)");
    let detail = p.detail.as_str();
    assert!(
        detail.starts_with("refused its input: dmp.tasks[0] ('reach'): "),
        "{detail}"
    );
    assert!(detail.contains("reach.json"), "names the file: {detail}");

    // No restart storm, and the cell does not end: it waits in safe stop.
    std::thread::sleep(Duration::from_secs(3));
    let p = cell.process("dmp");
    assert_eq!((p.state, p.restarts), (SupervisedState::Refused.code(), 1));
    assert_eq!(mode(&cell), Some(CellMode::SafeStop));
    let (code, out, err) = snapcell(&["status", "--instance", &inst], None);
    assert_eq!(code, 0, "{err}");
    let line = out
        .lines()
        .find(|l| l.starts_with("dmp*"))
        .expect("dmp listed");
    assert!(
        line.contains("refused") && line.contains("refused its input: dmp.tasks[0]"),
        "{out}"
    );

    // Fixed and restarted by the operator: the cell runs again.
    std::fs::write(&task, &good).unwrap();
    let (code, out, err) = ctl(&inst, &["restart", "dmp"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(out.trim(), "restarting 'dmp'");
    cell.wait_running(Duration::from_secs(20));
    assert_eq!(cell.process("dmp").restarts, 2);
    let (code, _, err) = ctl(&inst, &["restart", "dmp"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("'dmp' is running; restart starts a process that is down"),
        "{err}"
    );

    signal(cell.launcher_pid(), libc::SIGTERM);
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let r = cell.report();
    assert!(r.ok);
    let said = |what: &str| {
        r.events
            .iter()
            .any(|e| e.process == "dmp" && e.what.starts_with(what))
    };
    assert!(
        said("exited: exit status 2 (refused its input): dmp.tasks[0] ('reach'): "),
        "{:?}",
        r.events
    );
    assert!(said(
        "not restarted: it refused its input; fix it, then `snapcell ctl restart dmp`"
    ));
    assert!(said("restart asked for by an operator"));
    let dmp = r.processes.iter().find(|p| p.name == "dmp").unwrap();
    assert_eq!(dmp.exits.len(), 3, "{:?}", dmp.exits);
}

/// A classifier that runs the real program the first time and, once the
/// marker exists, hangs in its start-up (never reports ready).
fn hanging_classifier(dir: &Path) -> (std::path::PathBuf, std::path::PathBuf) {
    let mark = dir.join("started-once");
    let script = dir.join("hangs-on-restart.sh");
    std::fs::write(
        &script,
        format!(
            "#!/bin/sh\nif [ -e '{m}' ]; then exec sleep 600; fi\ntouch '{m}'\nexec '{c}' \"$@\"\n",
            m = mark.display(),
            c = bin("snapcell-classifier").display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&script, std::fs::Permissions::from_mode(0o755)).unwrap();
    (script, mark)
}

#[test]
fn a_restart_that_never_gets_ready_is_killed_and_a_spent_budget_leaves_the_classifier_down() {
    let dir = tempfile::tempdir().unwrap();
    let (script, mark) = hanging_classifier(dir.path());
    let cfg = config_with(&[
        ("ready_timeout_ms = 5000", "ready_timeout_ms = 1500"),
        (
            "role = \"classifier\"",
            &format!(
                "role = \"classifier\"\nbinary = \"{}\"\nmax_restarts = 2",
                script.display()
            ),
        ),
    ]);
    let inst = unique_instance("notready");
    let mut cell = Cell::start(&inst, &cfg, None);
    cell.wait_running(Duration::from_secs(20));
    signal(cell.pid_of("classifier"), libc::SIGKILL);

    // Each restart hangs: killed after the ready timeout, restarted, until
    // the budget is spent.
    let mut hung = Vec::new();
    let t = Instant::now();
    loop {
        let p = cell.process("classifier");
        if p.state == SupervisedState::Starting.code() && !hung.contains(&p.pid) {
            hung.push(p.pid);
        }
        if p.state == SupervisedState::Failed.code() {
            break;
        }
        assert!(t.elapsed() < Duration::from_secs(20), "never failed: {p:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(hung.len(), 2, "two restarts: {hung:?}");
    let p = cell.process("classifier");
    assert_eq!((p.pid, p.restarts), (0, 2));
    assert_eq!(
        p.last_exit.as_str(),
        "killed by signal 9 (SIGKILL): not ready within 1500 ms"
    );
    assert_eq!(
        p.detail.as_str(),
        "not restarted: 2 restarts within 60 s; last exit: killed by signal 9 (SIGKILL): not ready within 1500 ms"
    );
    for pid in &hung {
        assert!(
            !process_alive(*pid as i32),
            "hung start-up {pid} left behind"
        );
    }
    // A best-effort process down for good: the cell runs on, the arm too.
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(mode(&cell), Some(CellMode::Running));
    assert_eq!(cell.process("classifier").restarts, 2);

    // The operator fixes the cause and restarts it.
    std::fs::remove_file(&mark).unwrap();
    let (code, out, err) = ctl(&inst, &["restart", "classifier"]);
    assert_eq!((code, out.trim()), (0, "restarting 'classifier'"), "{err}");
    cell.wait_running(Duration::from_secs(20));

    signal(cell.launcher_pid(), libc::SIGTERM);
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let r = cell.report();
    let c = r.processes.iter().find(|p| p.name == "classifier").unwrap();
    assert_eq!(
        c.exits,
        [
            "killed by signal 9 (SIGKILL)",
            "killed by signal 9 (SIGKILL): not ready within 1500 ms",
            "killed by signal 9 (SIGKILL): not ready within 1500 ms",
            "exit status 0",
        ]
    );
    let kills = r
        .events
        .iter()
        .filter(|e| e.process == "classifier" && e.what == "not ready within 1500 ms: killed")
        .count();
    assert_eq!(kills, 2);
}

#[test]
fn a_critical_process_out_of_restarts_ends_the_cell_in_safe_stop_with_status_3() {
    let cfg = config_with(&[(
        "max_restarts = 10\nrestart_window_s = 60",
        "max_restarts = 0",
    )]);
    let inst = unique_instance("budget");
    let mut cell = Cell::start(&inst, &cfg, None);
    cell.wait_running(Duration::from_secs(20));
    signal(cell.pid_of("controller"), libc::SIGKILL);
    let status = cell.wait_exit(RUN);
    assert_eq!(status.code(), Some(3), "{}", cell.stderr());
    assert!(
        cell.stderr().contains(
            "snapcell: critical process 'controller' failed: killed by signal 9 (SIGKILL); not restarted: 0 restarts within 60 s; the cell ended in safe stop"
        ),
        "{}",
        cell.stderr()
    );
    let r = cell.report();
    assert!(!r.ok);
    let at = |what: &str| {
        r.events
            .iter()
            .position(|e| e.process == "cell" && e.what == what)
            .unwrap_or_else(|| panic!("no '{what}' in {:?}", r.events))
    };
    assert!(at("mode safe-stop") < at("mode shutting-down"));
    let c = r.processes.iter().find(|p| p.name == "controller").unwrap();
    assert_eq!((c.state.as_str(), c.restarts), ("failed", 0));
    assert!(
        c.down_reason
            .starts_with("not restarted: 0 restarts within 60 s")
    );
}

#[test]
fn a_hung_classifier_is_killed_after_the_hung_timeout_and_restarted() {
    let inst = unique_instance("hung");
    let mut cell = Cell::start(&inst, DEFAULT_CONFIG, None);
    cell.wait_running(Duration::from_secs(20));
    let pid = cell.pid_of("classifier");
    signal(pid, libc::SIGSTOP);
    let t = Instant::now();
    cell.wait_process(
        "classifier",
        Duration::from_secs(5),
        "unresponsive",
        state_is(SupervisedState::Unresponsive),
    );
    // Killed at 2 s without a heartbeat (twice the stall timeout), then
    // restarted by its policy; the arm ran on all along.
    let p = cell.wait_process("classifier", Duration::from_secs(10), "restarted", |p| {
        p.pid != 0 && p.pid as i32 != pid && p.state == SupervisedState::Running.code()
    });
    assert!(
        t.elapsed() >= Duration::from_millis(1900),
        "{:?}",
        t.elapsed()
    );
    assert_eq!(p.restarts, 1);
    assert_eq!(
        p.last_exit.as_str(),
        "killed by signal 9 (SIGKILL): no heartbeat for 2000 ms"
    );
    assert!(!process_alive(pid));
    assert_eq!(mode(&cell), Some(CellMode::Running));
    signal(cell.launcher_pid(), libc::SIGTERM);
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let r = cell.report();
    assert_eq!(r.safe_stops, 1, "only the final shutdown stops the arm");
    assert!(
        r.events
            .iter()
            .any(|e| e.process == "classifier" && e.what == "no heartbeat for 2000 ms: killed")
    );
}

#[test]
fn the_dmp_run_queue_is_bounded_and_a_restarted_dmp_gets_all_of_it() {
    let dir = tempfile::tempdir().unwrap();
    // τ = 10 s: the first primitive runs for the whole test.
    let slow = dir.path().join("slow.json");
    write_reach(&slow, 10.0);
    let inst = unique_instance("queue");
    let mut cell = Cell::start(&inst, DEFAULT_CONFIG, None);
    cell.wait_running(Duration::from_secs(20));
    let max = supervisor::core::MAX_QUEUED;
    for k in 0..max {
        let (code, out, err) = ctl(&inst, &["dmp", "run", slow.to_str().unwrap()]);
        assert_eq!(code, 0, "file {k}: {err}");
        assert!(out.starts_with("queued the primitive"), "{out}");
    }
    let (code, _, err) = ctl(&inst, &["dmp", "run", slow.to_str().unwrap()]);
    assert_eq!(code, 2);
    assert!(
        err.contains(&format!(
            "the dmp queue is full: {max} primitives queued or running (at most {max})"
        )),
        "{err}"
    );
    cell.wait_process("dmp", Duration::from_secs(5), "runs the queue", |p| {
        p.detail.as_str() == format!("primitive 1/{max} 'slow'")
    });
    // The whole queue reaches a restarted dmp (in its hand-over file).
    signal(cell.pid_of("dmp"), libc::SIGKILL);
    cell.wait_process("dmp", Duration::from_secs(10), "resumed the queue", |p| {
        p.restarts == 1 && p.detail.as_str() == format!("primitive 1/{max} 'slow'")
    });
    signal(cell.launcher_pid(), libc::SIGTERM);
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let r = cell.report();
    assert!(
        r.events
            .iter()
            .any(|e| e.process == "dmp" && e.what == "resuming at primitive 1"),
        "{:?}",
        r.events
    );
}
