//! The runtime core, shown with real processes and real shared memory.

use std::time::{Duration, Instant};

use shared_types::services::JOINT_STATE;
use shared_types::{JointState, RobotMode};
use snapcell_e2e::*;

const RUN: Duration = Duration::from_secs(60);

#[test]
fn headless_10s_run_is_exact_and_reports() {
    let inst = unique_instance("headless");
    let mut cell = Cell::start(&inst, DEFAULT_CONFIG, Some("10s"));
    let status = cell.wait_exit(RUN);
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    assert!(r.ok, "{}", r.ended_by);
    assert_eq!(r.ended_by, "duration elapsed");
    let cycles = r.running_cycles + r.overruns.skipped_ticks;
    assert!(
        (2498..=2502).contains(&cycles),
        "{} running cycles (+{} given up) in 10 s",
        r.running_cycles,
        r.overruns.skipped_ticks
    );
    cell.assert_no_misses(&r);
    assert_eq!(r.rejected, 0);
    // Overruns are reported (with their size), whatever their number here.
    assert!(r.overruns.max_ms >= 0.0);
    if r.overruns.count > 0 {
        assert!(
            r.overruns.max_ms > 1.0,
            "an overrun is a wake-up over the 1 ms threshold"
        );
    }
    assert_latency_counted(
        r.state_to_command_us.count,
        r.running_cycles,
        r.misses,
        r.cycles,
    );
    assert!(r.state_to_command_us.p50 > 0.0);
    assert!(r.state_to_command_us.p50 <= r.state_to_command_us.p99);
    assert!(r.state_to_command_us.p99 <= r.state_to_command_us.max);
    assert!(r.period_jitter_us.count > 2400);
    let names: Vec<&str> = r.processes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        ["controller", "dmp", "robot-io", "classifier", "logger"]
    );
    for p in &r.processes {
        assert_eq!(p.restarts, 0, "{}", p.name);
        assert_eq!(p.state, "stopped", "{}", p.name);
        assert_eq!(
            p.last_exit, "exit status 0",
            "{} exits cleanly on SIGTERM",
            p.name
        );
        assert!(p.cpu_s > 0.0, "{} CPU time measured", p.name);
    }
    // The logger took (nearly) every sample of four topics per running
    // cycle; a stall long enough to overflow a buffer may cost it a few.
    let logged = r
        .processes
        .iter()
        .find(|p| p.name == "logger")
        .unwrap()
        .processed;
    assert!(
        logged >= 4 * r.running_cycles * 99 / 100,
        "logger took {logged} samples in {} running cycles",
        r.running_cycles
    );
}

fn run_with_fault(tag: &str, fault: impl FnOnce(&Cell)) -> supervisor::report::RunReport {
    run_with_fault_in(tag, DEFAULT_CONFIG, fault)
}

fn run_with_fault_in(
    tag: &str,
    config: &str,
    fault: impl FnOnce(&Cell),
) -> supervisor::report::RunReport {
    let inst = unique_instance(tag);
    let mut cell = Cell::start(&inst, config, Some("8s"));
    cell.wait_running(Duration::from_secs(20));
    std::thread::sleep(Duration::from_secs(1));
    fault(&cell);
    let status = cell.wait_exit(RUN);
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    cell.assert_no_misses(&r);
    r
}

#[test]
fn kill_9_of_the_classifier_costs_the_path_nothing() {
    let r = run_with_fault("kill-cls", |cell| {
        let pid = cell.pid_of("classifier");
        signal(pid, libc::SIGKILL);
        // it comes back with a new pid
        let p = cell.wait_process("classifier", Duration::from_secs(5), "restarted", |p| {
            p.pid != 0
                && p.pid as i32 != pid
                && p.state == shared_types::SupervisedState::Running.code()
        });
        assert_eq!(p.restarts, 1);
        assert_eq!(p.last_exit.as_str(), "killed by signal 9 (SIGKILL)");
    });
    assert_eq!(r.safe_stops, 1, "only the final shutdown stops the arm");
    let c = r.processes.iter().find(|p| p.name == "classifier").unwrap();
    assert_eq!(c.restarts, 1);
    assert_eq!(c.exits[0], "killed by signal 9 (SIGKILL)");
    assert!(
        r.events
            .iter()
            .any(|e| e.process == "classifier" && e.what.starts_with("ready after"))
    );
}

#[test]
fn stopping_the_classifier_for_3s_costs_the_path_nothing() {
    // A stall shorter than the hung timeout is reported, not killed (a
    // longer one is: tests/restarts.rs).
    let config = config_with(&[(
        "stall_timeout_ms = 1000",
        "stall_timeout_ms = 1000\nhung_timeout_ms = 5000",
    )]);
    let r = run_with_fault_in("stop-cls", &config, |cell| {
        let pid = cell.pid_of("classifier");
        signal(pid, libc::SIGSTOP);
        std::thread::sleep(Duration::from_secs(3));
        let p = cell.process("classifier");
        assert_eq!(p.state, shared_types::SupervisedState::Unresponsive.code());
        signal(pid, libc::SIGCONT);
    });
    let c = r.processes.iter().find(|p| p.name == "classifier").unwrap();
    assert_eq!(c.unresponsive, 1, "the stall is reported");
    assert_eq!(
        c.restarts, 0,
        "a process stopped for less than the hung timeout is not killed"
    );
    assert!(
        r.events
            .iter()
            .any(|e| e.process == "classifier" && e.what == "responsive again")
    );
}

#[test]
fn kill_9_of_the_controller_safe_stops_within_the_hold_time_and_resumes() {
    let inst = unique_instance("kill-ctl");
    // A moving arm: the sine jog at up to 0.4·π rad/s. The controller
    // comes back after 300 ms, long after the arm is at rest (hold 20 ms,
    // braking at most 63 ms), so the test sees rest, then the resumption.
    let config = config_with(&[
        ("mode = \"hold\"", "mode = \"sine\""),
        (
            "restart_window_s = 60\nbackoff_ms = 50",
            "restart_window_s = 60\nbackoff_ms = 300",
        ),
    ]);
    let amax = 10.0;
    let hold_cycles = 5;
    // Subscribed before the cell starts: joining a running path costs it a connection set-up.
    let rec = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &config, Some("8s"));
    cell.wait_running(Duration::from_secs(20));
    // 1.25 s into the 2 s sine the arm moves at 70 % of its top speed (at
    // 1.5 s it would be at a turning point, not moving).
    std::thread::sleep(Duration::from_millis(1250));
    let pid = cell.pid_of("controller");
    signal(pid, libc::SIGKILL);
    let status = cell.wait_exit(RUN);
    let states = rec.finish();
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    let ctl = r.processes.iter().find(|p| p.name == "controller").unwrap();
    assert_eq!(ctl.restarts, 1);
    assert_eq!(ctl.exits[0], "killed by signal 9 (SIGKILL)");

    assert!(states.len() > 1000, "recorded {} states", states.len());
    // Acceleration limit never exceeded, no jump, over the whole run.
    assert_smooth(&states, 7, amax, 0.004);
    // The arm was moving, lost its commands, held the last one for the
    // hold time, then braked.
    let stop = states
        .iter()
        .position(|s| s.robot_mode() == Some(RobotMode::SafeStopping))
        .expect("robot-io began a safe stop");
    let first_hold = (0..stop)
        .rev()
        .take_while(|&i| states[i].robot_mode() == Some(RobotMode::Holding))
        .last()
        .unwrap_or_else(|| {
            panic!(
                "no hold before the safe stop: {:?}",
                modes(&states[stop.saturating_sub(8)..stop + 2])
            )
        });
    let moving = states[first_hold].qd.iter().any(|v| v.abs() > 0.05);
    assert!(moving, "the arm was moving when the controller died");
    let held = stop - first_hold;
    assert!(
        held <= hold_cycles,
        "held {held} cycles before the safe stop: {:?}",
        modes(&states[first_hold.saturating_sub(3)..stop + 2])
    );
    let rest = states[first_hold..]
        .iter()
        .position(|s| s.robot_mode() == Some(RobotMode::Stopped))
        .expect("robot-io reached rest");
    assert!(states[first_hold + rest].qd.iter().all(|v| v.abs() < 1e-6));
    // ... and resumed once the controller was back.
    let resumed = states[first_hold + rest..]
        .iter()
        .any(|s| s.robot_mode() == Some(RobotMode::Running));
    assert!(
        resumed,
        "the cell resumed after the restart: {:?}",
        r.events
    );
    assert!(
        r.events
            .iter()
            .any(|e| e.process == "cell" && e.what == "mode safe-stop")
    );
}

fn modes(states: &[JointState]) -> Vec<(u64, String)> {
    states
        .iter()
        .map(|s| (s.seq, s.robot_mode().map_or("?".into(), |m| m.to_string())))
        .collect()
}

#[test]
fn kill_9_of_the_launcher_leaves_no_orphans_and_the_next_up_is_clean() {
    let inst = unique_instance("kill-launch");
    let mut cell = Cell::start(&inst, DEFAULT_CONFIG, None);
    let s = cell.wait_running(Duration::from_secs(20));
    let pids: Vec<i32> = s.processes().iter().map(|p| p.pid as i32).collect();
    assert_eq!(pids.len(), 5);
    assert!(pids.iter().all(|p| process_alive(*p)));
    let mut launcher = cell.forget_launcher().unwrap();
    signal(launcher.id() as i32, libc::SIGKILL);
    let _ = launcher.wait();
    let t = Instant::now();
    while pids.iter().any(|p| process_alive(*p)) {
        assert!(
            t.elapsed() < Duration::from_secs(1),
            "children outlived the launcher by 1 s"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    // robot-io goes last (it gets SIGTERM when the launcher dies, brakes,
    // then exits) and, as the last live node, takes the services of the
    // killed ones with it; what is left, the next run removes.
    let prefix = format!("snapcell_{inst}_");
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with(&prefix) && !n.ends_with(".global_mgmt"))
        .collect();
    // The next run of the same instance cleans up and starts.
    let mut again = Cell::start(&inst, DEFAULT_CONFIG, Some("2s"));
    let status = again.wait_exit(RUN);
    assert!(status.success(), "second run failed:\n{}", again.stderr());
    let r = again.report();
    assert!(r.ok);
    again.assert_no_misses(&r);
    let removed = r
        .events
        .iter()
        .any(|e| e.process == "cell" && e.what.contains("stale node"));
    assert!(
        left.is_empty() || removed,
        "stale resources of the killed run ({left:?}) were removed: {:?}",
        r.events
    );
}

fn expect_config_error(config: Option<&str>, file_name: &str, key: &str) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(file_name);
    if let Some(text) = config {
        std::fs::write(&path, text).unwrap();
    }
    let inst = unique_instance("badcfg");
    let t = Instant::now();
    let (code, _, err) = snapcell(
        &[
            "up",
            path.to_str().unwrap(),
            "--instance",
            &inst,
            "--duration",
            "5s",
        ],
        None,
    );
    assert_eq!(code, 2, "exit status for a config error; stderr:\n{err}");
    assert!(err.contains(file_name), "message names the file: {err}");
    assert!(err.contains(key), "message names '{key}': {err}");
    assert!(t.elapsed() < Duration::from_secs(3), "refused at once");
    assert!(
        runtime::cleanup::remove_stale(&inst).alive.is_empty(),
        "nothing started"
    );
}

#[test]
fn bad_configs_exit_2_naming_file_and_key_and_start_nothing() {
    expect_config_error(
        Some("[cell\nrate_hz = 250"),
        "malformed.toml",
        "malformed.toml",
    );
    // (fragment of the default config, its replacement, file name, what the message names)
    let cases: &[(&str, &str, &str, &str)] = &[
        (
            "hold_cycles = 5",
            "hold_cycles = 5\nhold_cylces = 4",
            "unknown.toml",
            "cell.hold_cylces",
        ),
        ("rate_hz = 250", "rate_hz = 0", "range.toml", "cell.rate_hz"),
        (
            "command_budget_us = 2000",
            "command_budget_us = 5000",
            "budget.toml",
            "cell.command_budget_us",
        ),
        ("joints = 7", "joints = 9", "joints.toml", "robot.joints"),
        (
            "restart = \"on-failure\"",
            "restart = \"sometimes\"",
            "policy.toml",
            "processes.classifier.restart",
        ),
        (
            "role = \"logger\"",
            "role = \"logger\"\nbinary = \"no-such-binary\"",
            "binary.toml",
            "processes.logger.binary",
        ),
        (
            "depends_on = [\"controller\", \"dmp\"]",
            "depends_on = [\"controller\", \"dmp\", \"logger\"]",
            "cycle.toml",
            "dependency cycle",
        ),
        (
            "busy_poll = false",
            "busy_poll = true",
            "busypoll.toml",
            "cell.busy_poll",
        ),
        (
            "mode = \"hold\"",
            "mode = \"hold\"\nalpha_e = 500.0",
            "alpha.toml",
            "dmp.alpha_e",
        ),
        (
            "backoff_ms = 50",
            "backoff_ms = 0",
            "backoff.toml",
            "processes.controller.backoff_ms",
        ),
        (
            "position_min = [-2.9, -2.9, -2.9, -2.9,",
            "position_min = [-2.9, -2.9, -2.9, -1.0,",
            "limits.toml",
            "robot.initial_position[3]",
        ),
        (
            "position_max = [2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9]",
            "position_max = [2.9, 2.9]",
            "limitlen.toml",
            "robot.position_max",
        ),
    ];
    for (old, new, file, key) in cases {
        expect_config_error(Some(&config_with(&[(old, new)])), file, key);
    }
    expect_config_error(None, "missing.toml", "cannot read");
    let (code, _, err) = snapcell(&["up", "--instance", "Bad Name", "x.toml"], None);
    assert_eq!(code, 2, "{err}");
}

#[test]
fn two_instances_run_side_by_side_without_seeing_each_other() {
    let a = unique_instance("pair-a");
    let b = unique_instance("pair-b");
    let cfg_a = config_with(&[(
        "initial_position = [0.0, -0.5",
        "initial_position = [0.25, -0.5",
    )]);
    let cfg_b = config_with(&[(
        "initial_position = [0.0, -0.5",
        "initial_position = [-0.75, -0.5",
    )]);
    // Subscribed before the cell starts: joining a running path costs it a connection set-up.
    let ra = Recorder::<JointState>::start(&a, JOINT_STATE);
    let rb = Recorder::<JointState>::start(&b, JOINT_STATE);
    let mut ca = Cell::start(&a, &cfg_a, Some("5s"));
    let mut cb = Cell::start(&b, &cfg_b, Some("5s"));
    ca.wait_running(Duration::from_secs(30));
    cb.wait_running(Duration::from_secs(30));
    std::thread::sleep(Duration::from_secs(1));
    let pids_a: Vec<u32> = ca
        .status()
        .unwrap()
        .processes()
        .iter()
        .map(|p| p.pid)
        .collect();
    let pids_b: Vec<u32> = cb
        .status()
        .unwrap()
        .processes()
        .iter()
        .map(|p| p.pid)
        .collect();
    assert!(pids_a.iter().all(|p| !pids_b.contains(p)));
    let (sa, sb) = (ra.finish(), rb.finish());
    assert!(sa.len() > 100 && sb.len() > 100);
    assert!(
        sa.iter().all(|s| (s.q[0] - 0.25).abs() < 1e-3),
        "A saw only A's arm"
    );
    assert!(
        sb.iter().all(|s| (s.q[0] + 0.75).abs() < 1e-3),
        "B saw only B's arm"
    );
    // sequence numbers strictly increase: one publisher per instance
    assert!(sa.windows(2).all(|w| w[1].seq > w[0].seq));
    assert!(ca.wait_exit(RUN).success() && cb.wait_exit(RUN).success());
    let (rpa, rpb) = (ca.report(), cb.report());
    assert_eq!(rpa.instance, a);
    assert_eq!(rpb.instance, b);
    assert!(rpa.ok && rpb.ok);
}

#[test]
fn status_and_ctl_talk_to_a_running_cell() {
    let inst = unique_instance("ctl");
    let mut cell = Cell::start(&inst, DEFAULT_CONFIG, None);
    cell.wait_running(Duration::from_secs(20));
    let (code, out, err) = snapcell(&["status", "--instance", &inst, "--json"], None);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("status --json is JSON");
    assert_eq!(v["mode"], "running");
    assert_eq!(v["processes"].as_array().unwrap().len(), 5);
    assert!(
        v["processes"]
            .as_array()
            .unwrap()
            .iter()
            .all(|p| p["pid"].as_u64().unwrap() > 0 && p["state"] == "running")
    );
    let (code, out, _) = snapcell(&["status", "--instance", &inst], None);
    assert_eq!(code, 0);
    assert!(out.contains("robot-io*") && out.contains("PID"));
    let (code, _, err) = snapcell(&["ctl", "--instance", &inst, "fly", "away"], None);
    assert_eq!(code, 2);
    assert!(
        err.contains("unknown command 'fly'") && err.contains("known: status, stop"),
        "{err}"
    );
    let (code, _, err) = snapcell(&["ctl", "--instance", &inst, "stop", "now"], None);
    assert_eq!(code, 2);
    assert!(err.contains("takes no arguments"), "{err}");
    let (code, _, err) = snapcell(&["ctl", "--instance", "t-nobody-here", "status"], None);
    assert_eq!(code, 1);
    assert!(
        err.contains("no cell with instance name 't-nobody-here'"),
        "{err}"
    );
    // A FIFO named as a file never blocks the launcher: opened without
    // blocking, refused as not a regular file, and the cell answers on.
    let fifo = cell.dir.path().join("fifo");
    let c_path = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: plain syscall on a NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c_path.as_ptr(), 0o600) }, 0);
    for words in [["swap", "classifier"], ["dmp", "run"]] {
        let t = std::time::Instant::now();
        let (code, _, err) = snapcell(
            &[
                "ctl",
                "--instance",
                &inst,
                words[0],
                words[1],
                fifo.to_str().unwrap(),
            ],
            None,
        );
        assert_eq!(code, 2, "{err}");
        assert!(err.contains("not a regular file"), "{err}");
        assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
    }
    let (code, _, err) = snapcell(&["status", "--instance", &inst], None);
    assert_eq!(code, 0, "{err}");
    let (code, out, _) = snapcell(&["ctl", "--instance", &inst, "stop"], None);
    assert_eq!(code, 0);
    assert!(out.contains("stopping"));
    assert!(cell.wait_exit(RUN).success());
    let r = cell.report();
    assert_eq!(r.ended_by, "ctl stop");
    assert!(r.ok);
}

/// Item 5 of issue 10: a file a client names is read off the supervision
/// thread. A read that a stalled file system holds for 2.5 s (injected)
/// refuses that command after 1.5 s, and the launcher answers every other
/// command meanwhile.
#[test]
fn a_file_that_takes_long_to_read_stalls_only_its_own_command() {
    let inst = unique_instance("slow-file");
    let mut cell = Cell::start_with_env(
        &inst,
        DEFAULT_CONFIG,
        Some("20s"),
        &[("SNAPCELL_CLIENT_FILE_DELAY_MS", "2500")],
    );
    cell.wait_running(Duration::from_secs(20));
    let dmp = repo_file("config/dmp/reach7.json");
    let t = std::time::Instant::now();
    let slow = std::process::Command::new(bin("snapcell"))
        .args(["ctl", "--instance", &inst, "dmp", "run"])
        .arg(&dmp)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("snapcell ctl");
    // While the file is being read, the launcher answers at once.
    std::thread::sleep(Duration::from_millis(200));
    for _ in 0..5 {
        let asked = std::time::Instant::now();
        let (code, _, err) = snapcell(&["status", "--instance", &inst], None);
        assert_eq!(code, 0, "status while a file is read: {err}");
        assert!(
            asked.elapsed() < Duration::from_millis(900),
            "status took {:?} while a file was read",
            asked.elapsed()
        );
        std::thread::sleep(Duration::from_millis(150));
    }
    let out = slow.wait_with_output().expect("ctl ends");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the slow dmp run was taken");
    assert!(
        err.contains("took longer than 1500 ms") && err.contains("reach7.json"),
        "{err}"
    );
    assert!(
        (Duration::from_millis(1400)..Duration::from_millis(2400)).contains(&t.elapsed()),
        "refused after {:?}",
        t.elapsed()
    );
    let (code, out, _) = snapcell(&["ctl", "--instance", &inst, "stop"], None);
    assert_eq!(code, 0, "{out}");
    assert!(cell.wait_exit(RUN).success());
    let r = cell.report();
    cell.assert_no_misses(&r);
    assert!(
        r.events
            .iter()
            .any(|e| e.what.contains("took longer than 1500 ms")),
        "{:?}",
        r.events
    );
}

#[test]
fn a_process_written_with_the_sdk_joins_the_cell() {
    let example = bin_dir().join("examples").join("torque_monitor");
    assert!(example.is_file(), "{} not built", example.display());
    let inst = unique_instance("example");
    let config = format!(
        "{DEFAULT_CONFIG}\n[processes.torque-monitor]\nbinary = \"{}\"\ndepends_on = [\"robot-io\"]\n",
        example.display()
    );
    let mut cell = Cell::start(&inst, &config, Some("3s"));
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let r = cell.report();
    let p = r
        .processes
        .iter()
        .find(|p| p.name == "torque-monitor")
        .expect("listed");
    assert!(p.processed > 500, "it processed {} states", p.processed);
    assert_eq!(p.last_exit, "exit status 0");

    // A process with its own `realtime.cpu_affinity` runs on those CPUs
    // (set before exec, so from its first instruction on); one without
    // inherits the launcher's.
    let mine = runtime::rt::CpuSet::of_calling_thread().unwrap().cpus();
    if mine.starts_with(&[0, 1]) {
        let cpus = |name: &str| {
            let p = r.processes.iter().find(|p| p.name == name).unwrap();
            p.scheduling.rsplit("CPUs ").next().unwrap().to_string()
        };
        let all: Vec<String> = mine.iter().map(usize::to_string).collect();
        assert_eq!(cpus("torque-monitor"), all.join(","));
        assert_eq!(cpus("robot-io"), "1");
        assert_eq!(cpus("classifier"), "0");
    }
}

#[test]
fn sigterm_to_the_launcher_is_a_safe_stop_then_an_ordered_shutdown() {
    let inst = unique_instance("sigterm");
    let config = config_with(&[("mode = \"hold\"", "mode = \"sine\"")]);
    let mut cell = Cell::start(&inst, &config, None);
    cell.wait_running(Duration::from_secs(20));
    std::thread::sleep(Duration::from_millis(700));
    signal(cell.launcher_pid(), libc::SIGTERM);
    let status = cell.wait_exit(RUN);
    assert_eq!(status.code(), Some(0), "{}", cell.stderr());
    let r = cell.report();
    assert!(r.ok);
    assert_eq!(r.ended_by, "signal");
    cell.assert_no_misses(&r);
    // the moving arm was brought to rest before the processes were stopped
    assert!(
        r.events
            .iter()
            .any(|e| e.process == "robot-io" && e.what == "arm stopped before shutdown"),
        "{:?}",
        r.events
    );
    // stopped in reverse start order, each cleanly
    let stops: Vec<&str> = r
        .events
        .iter()
        .filter(|e| e.what.starts_with("stopped:"))
        .map(|e| e.process.as_str())
        .collect();
    assert_eq!(
        stops,
        ["logger", "classifier", "robot-io", "dmp", "controller"]
    );
    assert!(r.processes.iter().all(|p| p.last_exit == "exit status 0"));
    assert!(runtime::cleanup::remove_stale(&inst).alive.is_empty());
}

#[test]
fn a_six_joint_cell_runs() {
    let inst = unique_instance("six");
    let config = config_with(&[
        ("joints = 7", "joints = 6"),
        (
            "initial_position = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7]",
            "initial_position = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3]",
        ),
        (
            "position_min = [-2.9, -2.9, -2.9, -2.9, -2.9, -2.9, -2.9]",
            "position_min = [-2.9, -2.9, -2.9, -2.9, -2.9, -2.9]",
        ),
        (
            "position_max = [2.9, 2.9, 2.9, 2.9, 2.9, 2.9, 2.9]",
            "position_max = [2.9, 2.9, 2.9, 2.9, 2.9, 2.9]",
        ),
        ("mode = \"hold\"", "mode = \"sine\""),
    ]);
    // Subscribed before the cell starts: joining a running path costs it a connection set-up.
    let rec = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &config, Some("3s"));
    cell.wait_running(Duration::from_secs(20));
    assert!(cell.wait_exit(RUN).success(), "{}", cell.stderr());
    let states = rec.finish();
    let r = cell.report();
    assert!(r.ok);
    cell.assert_no_misses(&r);
    assert!(states.iter().all(|s| s.n_joints == 6 && s.q[6] == 0.0));
    // the jog moved all six joints
    let moved = |j: usize| {
        states
            .iter()
            .map(|s| s.q[j])
            .fold(f64::NEG_INFINITY, f64::max)
            - states.iter().map(|s| s.q[j]).fold(f64::INFINITY, f64::min)
    };
    assert!((0..6).all(|j| moved(j) > 0.1), "every joint moved");
}
