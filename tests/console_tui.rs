//! The terminal console in a real terminal (tmux): it shows the running
//! cell and sends commands to it.

use std::time::{Duration, Instant};

use snapcell_e2e::tmux::Tmux;
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);

#[test]
fn the_console_shows_the_cell_in_a_terminal_and_commands_it() {
    let inst = unique_instance("tui");
    let mut cell = Cell::start(
        &inst,
        &config_with(&[("mode = \"hold\"", "mode = \"sine\"")]),
        Some("10s"),
    );
    cell.wait_running(Duration::from_secs(20));
    let program = format!("{} console --instance {inst}", bin("snapcell").display());
    let tmux = Tmux::new(&inst, &program);
    // The processes, the path's statistics and the detector's decisions.
    let s = tmux.wait_for(&[
        "cell running",
        "robot-io*",
        "classifier",
        "misses ",
        "state→command p50",
        "torque-rate generation 0",
    ]);
    assert!(s.contains(&format!("instance {inst}")), "{s}");
    // `p` holds the arm for a second, through the cell's command channel.
    tmux.keys(&["p"]);
    tmux.wait_for(&["ok: holding the arm for 1 s"]);
    // A typed command, and the cell's refusal of a wrong one.
    tmux.keys(&[":", "fly", "Enter"]);
    tmux.wait_for(&["refused: unknown command 'fly'"]);
    tmux.keys(&[":", "status", "Enter"]);
    tmux.wait_for(&["ok: ok"]);
    // q leaves the console (and its terminal).
    tmux.keys(&["q"]);
    let t = Instant::now();
    while tmux.alive() && t.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(!tmux.alive(), "the console quit on q");

    let status = cell.wait_exit(RUN);
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    // Watching the cell costs the path nothing where the path runs with
    // SCHED_FIFO (the shipped config asks for it). Without it, starting
    // tmux and the console on a 2-CPU machine can delay a wake-up on the
    // path's CPU: the console lowers its own priority, but tmux does not.
    let fifo = r
        .processes
        .iter()
        .filter(|p| ["robot-io", "dmp", "controller"].contains(&p.name.as_str()))
        .all(|p| p.scheduling.starts_with("SCHED_FIFO"));
    if fifo {
        cell.assert_no_misses(&r);
    } else {
        println!(
            "no SCHED_FIFO: {} misses while the console started and ran",
            r.misses
        );
    }
    assert!(
        cell.stderr().contains("perturbation from the console"),
        "the hold reached robot-io"
    );
}

#[test]
fn the_console_without_a_cell_says_so_and_leaves_the_terminal_alone() {
    let (code, _, stderr) = snapcell(&["console", "--instance", "t-no-such-cell"], None);
    assert_eq!(code, 1);
    assert!(stderr.contains("snapcell console: error:"), "{stderr}");
}

#[test]
fn the_console_keys_start_mark_and_end_a_demonstration() {
    let lib = tempfile::tempdir().unwrap();
    // 8 s of a hand that moves joint 0 by 0.2 rad from the start pose.
    let q0 = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7];
    let mut text = String::from("q0,q1,q2,q3,q4,q5,q6\n");
    for k in 0..2000 {
        let t = (k as f64 / 1500.0).min(1.0);
        let mut q = q0;
        q[0] += 0.2 * t * t * (3.0 - 2.0 * t);
        let cells: Vec<String> = q.iter().map(|v| format!("{v:?}")).collect();
        text.push_str(&cells.join(","));
        text.push('\n');
    }
    let hand = lib.path().join("hand.csv");
    std::fs::write(&hand, text).unwrap();
    let library = lib.path().join("library");
    let inst = unique_instance("tuidemo");
    let mut cell = Cell::start_with_env(
        &inst,
        DEFAULT_CONFIG,
        Some("30s"),
        &[("SNAPCELL_LIBRARY", library.to_str().unwrap())],
    );
    cell.wait_running(Duration::from_secs(20));
    let program = format!("{} console --instance {inst}", bin("snapcell").display());
    let tmux = Tmux::new(&inst, &program);
    tmux.wait_for(&["cell running", "robot-io*"]);
    // `m` with no demonstration: the cell's refusal is shown.
    tmux.keys(&["m"]);
    tmux.wait_for(&["refused: no demonstration is under way"]);
    // `d` asks for the name (and the hand) on the command line.
    tmux.keys(&["d"]);
    tmux.wait_for(&[":demo start "]);
    tmux.keys(&[&format!("d5 --hand {}", hand.display()), "Enter"]);
    tmux.wait_for(&["ok: demonstration 'd5' started"]);
    tmux.wait_for(&["demo d5: recording"]);
    std::thread::sleep(Duration::from_millis(500));
    tmux.keys(&["m"]);
    tmux.wait_for(&["ok: mark sent to demonstration 'd5'", "mark at row"]);
    tmux.keys(&["e"]);
    let s = tmux.wait_for(&[
        "ok: demonstration 'd5' ends",
        "demo d5: stored",
        "stored in",
    ]);
    assert!(s.contains("mark at row"), "{s}");
    let d = cell.status().unwrap().demo;
    assert!(d.mark_row > 0 && (d.mark_row as u64) < d.rows, "{d:?}");
    let stored = motion::library::Library::open(&library)
        .unwrap()
        .demonstration("d5")
        .unwrap();
    assert_eq!(stored.n_rows() as u64, d.rows);
    assert_eq!(stored.mark_row, Some(d.mark_row as usize));
    tmux.keys(&["q"]);
    let (code, _, err) = snapcell(&["ctl", "--instance", &inst, "stop"], None);
    assert_eq!(code, 0, "{err}");
    let status = cell.wait_exit(RUN);
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
}
