//! Who may drive the arm (issue 10, item 1): samples count only from the
//! process the launcher started for the topic's role. A rogue process of the
//! same user publishes commands and a cell status of its own; the arm
//! ignores them, every refusal is counted, and the launcher raises an alarm.

use std::time::{Duration, Instant};

use runtime::CellNode;
use shared_types::services::{CELL_STATUS, HEARTBEAT, JOINT_COMMAND, JOINT_STATE};
use shared_types::{
    CellMode, CellStatus, FixedStr, Heartbeat, JointCommand, JointState, MAX_INPUTS, PathTrace,
    ProcessState, RobotMode,
};
use snapcell_e2e::*;

/// A command that would move every joint at 5 rad/s² if it were applied.
fn push(state: &JointState) -> JointCommand {
    JointCommand {
        state_seq: state.seq,
        n_joints: state.n_joints,
        safe_stop: 0,
        qdd: [5.0; 7],
        faults: 0,
        trace: PathTrace::default(),
    }
}

/// Answers every state robot-io publishes with [`push`], and (with
/// `status`) publishes that cell status every 5 ms, for `how_long`: how many
/// states it answered, and the first state's seq.
fn play_rogue(node: &CellNode, how_long: Duration, status: Option<CellStatus>) -> (u64, u64) {
    let commands = node
        .publisher(JOINT_COMMAND)
        .expect("rogue command publisher");
    let statuses = node.publisher(CELL_STATUS).expect("rogue status publisher");
    let states = node
        .subscriber(JOINT_STATE)
        .expect("rogue state subscriber");
    let t = Instant::now();
    let mut sent = 0;
    let mut first = None;
    let mut last_status = Instant::now();
    while t.elapsed() < how_long {
        if let Some(s) = states.latest() {
            commands.send(&push(&s));
            sent += 1;
            first.get_or_insert(s.seq);
        }
        if let Some(st) = &status
            && last_status.elapsed() >= Duration::from_millis(5)
        {
            statuses.send(st);
            last_status = Instant::now();
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    (sent, first.unwrap_or(u64::MAX))
}

/// The counts process `name` reports for `topic`.
fn input(cell: &Cell, name: &str, topic: &str) -> shared_types::InputCount {
    let p = cell.process(name);
    *p.inputs()
        .iter()
        .find(|c| c.topic.as_str() == topic)
        .unwrap_or_else(|| panic!("{name} reports no input '{topic}': {:?}", p.inputs()))
}

#[test]
fn a_rogue_can_neither_drive_the_arm_nor_end_a_safe_stop_and_is_counted_and_alarmed() {
    let inst = unique_instance("rogue");
    // The controller comes back only after 8 s when killed, so the cell sits
    // in safe stop meanwhile; the arm holds its pose while running.
    let config = config_with(&[
        (
            "restart_window_s = 60\nbackoff_ms = 50\n",
            "restart_window_s = 60\nbackoff_ms = 8000\nbackoff_max_ms = 8000\n",
        ),
        (
            "[processes.classifier]\n",
            "[processes.classifier]\nenabled = false\n",
        ),
        (
            "[processes.logger]\n",
            "[processes.logger]\nenabled = false\n",
        ),
    ]);
    let rec = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let cell = Cell::start(&inst, &config, Some("40s"));
    let running = cell.wait_running(Duration::from_secs(20));
    let me = std::process::id();
    let rogue = CellNode::new(&inst, "rogue").expect("rogue node");

    // 1. The cell runs and holds the arm still; the rogue answers every
    // state first, with a push. Not one push is applied.
    let (pushes, _) = play_rogue(&rogue, Duration::from_millis(1500), None);
    assert!(pushes > 100, "the rogue answered only {pushes} states");
    let c = input(&cell, "robot-io", "joint_command");
    assert!(
        c.foreign >= pushes / 2 && c.last_foreign_pid == me,
        "robot-io refused {} foreign commands (last from pid {}) of the {pushes} the rogue (pid {me}) sent",
        c.foreign,
        c.last_foreign_pid
    );
    assert!(
        c.accepted > 0,
        "robot-io accepted no command of the controller"
    );

    // 2. The controller dies and stays down for 8 s: safe stop. The rogue
    // says the cell runs (a copy of the launcher's own status) and keeps
    // answering states.
    let controller = cell.pid_of("controller");
    signal(controller, libc::SIGKILL);
    let t = Instant::now();
    while cell.status().and_then(|s| s.cell_mode()) != Some(CellMode::SafeStop) {
        assert!(
            t.elapsed() < Duration::from_secs(3),
            "no safe stop after the controller died"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    let mut fake = running;
    fake.mode = CellMode::Running.code();
    fake.seq += 1_000_000;
    let (_, stop_began) = play_rogue(&rogue, Duration::from_secs(3), Some(fake));
    let states = rec.finish();
    let during: Vec<&JointState> = states.iter().filter(|s| s.seq >= stop_began).collect();
    assert!(
        during.len() > 500,
        "only {} states recorded (seq {}..); launcher log:\n{}",
        during.len(),
        stop_began,
        cell.stderr()
    );
    let running_states: Vec<u64> = during
        .iter()
        .skip(50) // the brake's first cycles
        .filter(|s| s.robot_mode() == Some(RobotMode::Running))
        .map(|s| s.seq)
        .collect();
    assert!(
        running_states.is_empty(),
        "the arm ran again while the controller was down: states {:?}",
        &running_states[..running_states.len().min(10)]
    );
    // Never moved by the pushes: the arm held still, then stayed at rest.
    let fastest = states
        .iter()
        .flat_map(|s| s.qd[..s.n_joints as usize].iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    assert!(fastest < 1e-3, "the arm moved at {fastest} rad/s");
    let st = input(&cell, "robot-io", "cell_status");
    assert!(
        st.foreign > 100 && st.last_foreign_pid == me,
        "robot-io refused {} foreign cell statuses (last from pid {})",
        st.foreign,
        st.last_foreign_pid
    );

    // 3. The launcher saw the rogue node and its samples.
    let s = cell.status().expect("status");
    assert!(s.unknown_nodes >= 1, "no unknown node counted");
    assert!(
        cell.stderr().contains("ALARM: unknown node 'rogue'"),
        "no alarm in the launcher's log:\n{}",
        cell.stderr()
    );
    // The JSON status shows the counts per process and topic.
    let (code, out, err) = snapcell(&["status", "--json", "--instance", &inst], None);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("status JSON");
    assert!(v["unknown_nodes"].as_u64().unwrap() >= 1, "{out}");
    let robot = v["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "robot-io")
        .expect("robot-io in the status");
    let cmd = robot["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .find(|i| i["topic"] == "joint_command")
        .expect("joint_command counts");
    assert!(cmd["foreign"].as_u64().unwrap() >= pushes / 2, "{robot}");
}

#[test]
fn a_forged_heartbeat_does_not_keep_a_hung_process_alive() {
    let inst = unique_instance("fake-hb");
    let config = config_with(&[
        (
            "[processes.logger]\n",
            "[processes.logger]\nenabled = false\n",
        ),
        ("# hung_timeout_ms = 2000", "hung_timeout_ms = 1500"),
    ]);
    let cell = Cell::start(&inst, &config, Some("30s"));
    cell.wait_running(Duration::from_secs(20));
    let classifier = cell.process("classifier");
    // The classifier hangs; a rogue sends heartbeats in its name and pid.
    signal(classifier.pid as i32, libc::SIGSTOP);
    let rogue = CellNode::new(&inst, "rogue").expect("rogue node");
    let beats = rogue
        .publisher(HEARTBEAT)
        .expect("rogue heartbeat publisher");
    let t = Instant::now();
    let mut restarted = None;
    let mut seq = 1_000_000;
    while t.elapsed() < Duration::from_secs(8) {
        seq += 1;
        beats.send(&Heartbeat {
            process: FixedStr::new("classifier"),
            pid: classifier.pid,
            state: ProcessState::Running.code(),
            seq,
            stamp_ns: runtime::clock::monotonic_ns(),
            processed: classifier.processed + seq,
            faults: 0,
            detail: FixedStr::new("all is well"),
            log_dropped: 0,
            n_inputs: 0,
            reserved: 0,
            inputs: [Default::default(); MAX_INPUTS],
            n_outputs: 0,
            reserved2: 0,
            outputs: Default::default(),
            memory: Default::default(),
        });
        let p = cell.process("classifier");
        if p.pid != classifier.pid && p.pid != 0 {
            restarted = Some(p);
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let p = restarted.unwrap_or_else(|| {
        panic!(
            "the hung classifier was kept alive by forged heartbeats; log:\n{}",
            cell.stderr()
        )
    });
    assert!(p.restarts >= 1);
    let s = cell.status().expect("status");
    assert!(
        s.foreign_samples > 10,
        "the launcher counted {} forged samples",
        s.foreign_samples
    );
    assert!(
        cell.stderr()
            .contains("ALARM: refused a sample on 'heartbeat'"),
        "no alarm for the forged heartbeats:\n{}",
        cell.stderr()
    );
}

#[test]
fn a_second_command_server_cannot_join_a_running_cell() {
    let inst = unique_instance("rogue-srv");
    let config = config_with(&[
        (
            "[processes.classifier]\n",
            "[processes.classifier]\nenabled = false\n",
        ),
        (
            "[processes.logger]\n",
            "[processes.logger]\nenabled = false\n",
        ),
    ]);
    let cell = Cell::start(&inst, &config, Some("20s"));
    cell.wait_running(Duration::from_secs(20));
    let rogue = CellNode::new(&inst, "rogue").expect("rogue node");
    let e = match rogue.command_server() {
        Ok(_) => panic!("a second server answers the cell's commands"),
        Err(e) => e.to_string(),
    };
    assert!(e.contains("server"), "{e}");
    // ctl still reaches the launcher.
    let (code, out, err) = snapcell(&["status", "--json", "--instance", &inst], None);
    assert_eq!(code, 0, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).expect("status JSON");
    assert_eq!(v["launcher_pid"].as_u64(), Some(cell.launcher_pid() as u64));
}

#[test]
fn ctl_refuses_an_answer_from_a_server_that_is_not_the_instances_launcher() {
    let inst = unique_instance("rogue-ans");
    // No cell runs; a rogue sets up the command service and answers "ok".
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let s = stop.clone();
    let name = inst.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    let server = std::thread::spawn(move || {
        let node = CellNode::new(&name, "rogue").expect("rogue node");
        let srv = node.command_server().expect("rogue server");
        tx.send(()).unwrap();
        let mut answered = 0;
        while !s.load(std::sync::atomic::Ordering::SeqCst) {
            answered += srv.serve(|_| shared_types::CommandResponse {
                ok: 1,
                generation: 0,
                message: FixedStr::new("done"),
                cell: CellStatus::default(),
            });
            std::thread::sleep(Duration::from_millis(2));
        }
        answered
    });
    rx.recv().unwrap();
    let (code, out, err) = snapcell(&["ctl", "--instance", &inst, "stop"], None);
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let answered = server.join().unwrap();
    assert_eq!(answered, 1, "the rogue got no request");
    assert_ne!(code, 0, "ctl took the rogue's answer: {out}");
    let me = std::process::id();
    assert!(
        err.contains(&format!("pid {me}")) && err.contains("not the launcher"),
        "{err}"
    );
}
