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

/// Braille cells (a chart's strokes) in the rows of `screen` from the one
/// that holds `from` up to the one that holds `to`.
fn chart_cells(screen: &str, from: &str, to: &str) -> usize {
    let lines: Vec<&str> = screen.lines().collect();
    let a = lines.iter().position(|l| l.contains(from)).unwrap();
    let b = lines.iter().position(|l| l.contains(to)).unwrap();
    lines[a + 1..b]
        .iter()
        .flat_map(|l| l.chars())
        .filter(|c| ('\u{2801}'..='\u{28ff}').contains(c))
        .count()
}

/// The console's panel (task, detector, recording) of `screen`, its
/// wrapped lines joined again.
fn panel(screen: &str) -> String {
    let title = "┌ snap-fit detector · task · recording";
    let Some((top, x0)) = screen
        .lines()
        .enumerate()
        .find_map(|(i, l)| l.find(title).map(|b| (i, l[..b].chars().count())))
    else {
        return String::new();
    };
    screen
        .lines()
        .skip(top + 1)
        .map(|l| l.chars().skip(x0).collect::<String>())
        .take_while(|l| !l.starts_with('└'))
        .map(|l| l.trim_matches(|c| c == '│' || c == ' ').to_string())
        .collect::<Vec<_>>()
        .join(" ")
}

/// Waits until the console's panel shows every one of `what`: the
/// screen and the panel.
fn wait_panel(tmux: &Tmux, what: &[&str], limit: Duration) -> (String, String) {
    let t = Instant::now();
    loop {
        let s = tmux.screen();
        let p = panel(&s);
        if what.iter().all(|w| p.contains(w)) {
            return (s, p);
        }
        assert!(t.elapsed() < limit, "the panel never showed {what:?}:\n{s}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// CPU seconds a process has used (utime + stime).
fn cpu_s(pid: i32) -> f64 {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap();
    let fields: Vec<&str> = stat
        .rsplit_once(')')
        .unwrap()
        .1
        .split_whitespace()
        .collect();
    // utime and stime are fields 14 and 15 of stat, 12 and 13 after the name.
    let ticks: f64 = fields[11].parse::<f64>().unwrap() + fields[12].parse::<f64>().unwrap();
    // SAFETY: a plain query.
    ticks / unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64
}

/// Issue 9, item 6: the console on a live press cell charts the seven
/// torques and ŷ₁ with its threshold, shows the task step, how a press
/// ended (with its delay from the simulator's true snap), the model
/// generation, and starts and stops a recording with a key; the path
/// misses nothing meanwhile.
#[test]
fn the_console_charts_a_press_cell_and_records_it_with_a_key() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let config = press_scenario(&[(
        "[logger]\n",
        &format!(
            "[logger]\ndirectory = \"{}\"\nrecord = \"command\"\n",
            rec.display()
        ),
    )]);
    let inst = unique_instance("tuipress");
    // A bound only: the test stops the cell when it has seen enough.
    let mut cell = Cell::start(&inst, &config, Some("120s"));
    cell.wait_running(Duration::from_secs(20));
    let program = format!("{} console --instance {inst}", bin("snapcell").display());
    let tmux = Tmux::new(&inst, &program);
    let started = Instant::now();
    let console = tmux.pid();
    let torques = "joint torques (Nm), each minus its mean over 5 s";
    let y1 = "ŷ₁ = p(snap), generation 0 · threshold 0.50";
    tmux.wait_for(&[torques, " τ7 ", y1]);
    let (_, p) = wait_panel(
        &tmux,
        &[
            "rnn generation 0 · p(snap)",
            "step 1/2 'press' (press) · press #",
        ],
        Duration::from_secs(15),
    );
    assert!(p.contains("not recording · R starts a recording"), "{p}");
    // A press ends on the shipped model's snap: the outcome with its delay
    // from the true snap (a touch ends by the guard first, now and then).
    let (s, p) = wait_panel(
        &tmux,
        &[
            "last press #",
            ": snap after",
            "samples from the true snap (detected at",
        ],
        Duration::from_secs(40),
    );
    assert!(
        p.contains("generation 0") && p.contains("presses ended"),
        "{p}"
    );
    println!("{s}");

    // R starts a recording (named by the cell), R again stops it.
    let last_press = |p: &str| -> u32 {
        p.split("last press #")
            .nth(1)
            .and_then(|r| r.split(':').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no last press in {p}"))
    };
    tmux.keys(&["R"]);
    tmux.wait_for(&["ok: recording '"]);
    let (_, p) = wait_panel(&tmux, &["● REC '", "R stops it"], Duration::from_secs(15));
    let before = cell.status().unwrap().recordings.active().copied().unwrap();
    assert!(
        p.contains(&format!("● REC '{}'", before.name.as_str())),
        "{p}"
    );
    // Recorded while a press ends: the next result.
    let first = last_press(&p);
    let t0 = Instant::now();
    while last_press(&panel(&tmux.screen())) == first {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no press ended:\n{}",
            tmux.screen()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    tmux.keys(&["R"]);
    tmux.wait_for(&["ok: recording '"]);
    let (s, p) = wait_panel(
        &tmux,
        &["not recording · last '", "': done, "],
        Duration::from_secs(15),
    );
    // The charts have data: strokes in both, across the window (5 s and
    // more into the run by now).
    let t = chart_cells(&s, torques, y1);
    let y = chart_cells(&s, y1, " command ");
    println!("{s}\nbraille cells: torques {t}, ŷ₁ {y}");
    assert!(t > 300 && y > 100, "torques {t}, ŷ₁ {y}:\n{s}");
    let status = cell.status().unwrap();
    let r = status
        .recordings
        .list()
        .iter()
        .find(|r| r.name == before.name)
        .unwrap();
    let file = std::path::PathBuf::from(r.file.as_str());
    assert!(
        file.extension().is_some_and(|e| e == "mcap") && file.starts_with(&rec),
        "{r:?}"
    );
    assert!(std::fs::metadata(&file).unwrap().len() > 0, "{r:?}");
    assert!(r.messages > 0, "{r:?}");
    assert!(
        p.contains(&format!("last '{}': done", r.name.as_str())),
        "{p}"
    );
    // Python's reader: every message the status counted, the press that
    // ended while recording, and each decision with its threshold.
    let mcap = read_mcap(&file, false);
    assert_eq!(
        mcap["statistics"]["message_count"].as_u64(),
        Some(r.messages)
    );
    let presses = mcap["messages"]["/press_result"]
        .as_array()
        .map_or(0, Vec::len);
    assert!(presses >= 1, "no press result recorded");
    assert_eq!(mcap["messages"]["/snap_detection"][0]["threshold"], 0.5);
    println!(
        "recorded {}: {} messages, {presses} press results",
        file.display(),
        r.messages
    );

    // What watching cost: the console's CPU, and whether it kept up.
    let cpu = cpu_s(console);
    let wall = started.elapsed().as_secs_f64();
    println!(
        "console: {cpu:.2} s CPU in {wall:.1} s ({:.1} % of a CPU); {}",
        100.0 * cpu / wall,
        if tmux.screen().contains("the console fell behind") {
            "it fell behind and said so"
        } else {
            "it lost no sample"
        }
    );
    tmux.keys(&["q"]);
    let (code, _, err) = ctl(&inst, &["stop"]);
    assert_eq!(code, 0, "{err}");
    let status = cell.wait_exit(RUN);
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let report = cell.report();
    assert!(!report.presses.is_empty(), "no press in the report");
    let fifo = report
        .processes
        .iter()
        .filter(|p| ["robot-io", "dmp", "controller"].contains(&p.name.as_str()))
        .all(|p| p.scheduling.starts_with("SCHED_FIFO"));
    if fifo {
        cell.assert_no_misses(&report);
    } else {
        println!(
            "no SCHED_FIFO: {} misses while the console started and ran",
            report.misses
        );
    }
}
