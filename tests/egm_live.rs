//! The cell over ABB EGM (issue 11): robot-io's `egm` backend against the
//! simulated EGM controller (`snapcell egm-robot`) on loopback UDP. The
//! robot's messages are the clock; the 7-joint reach of reach7.toml runs
//! to its goal through the controller's servo model.

use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use shared_types::services::JOINT_STATE;
use shared_types::{JointState, RobotMode};
use snapcell_e2e::*;

const START_DEG: &str = "0,-28.648,0,-103.132,0,74.485,40.107";

fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The simulated controller, sending to `port`.
struct Robot(Child);

impl Robot {
    fn start(port: u16, extra: &[&str]) -> Self {
        use std::os::unix::process::CommandExt;
        let mut cmd = Command::new(bin("snapcell"));
        // A robot controller's clock is a real-time one: the simulated
        // controller runs beside the path (CPU 1, SCHED_FIFO 59 where the
        // OS grants it), so that its lateness is the host's, which the
        // canary sees, and not a normal process's.
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                let mut set: libc::cpu_set_t = std::mem::zeroed();
                libc::CPU_SET(1, &mut set);
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set);
                let param = libc::sched_param { sched_priority: 59 };
                libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
                Ok(())
            });
        }
        let child = cmd
            .args([
                "egm-robot",
                "--sensor",
                &format!("127.0.0.1:{port}"),
                "--bind",
                "127.0.0.1:0",
                "--start",
                START_DEG,
                "--duration",
                "60s",
            ])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start snapcell egm-robot");
        Self(child)
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn egm_config(port: u16) -> String {
    std::fs::read_to_string(repo_file("config/scenarios/egm.toml"))
        .unwrap()
        .replace("port = 6510", &format!("port = {port}"))
        .replace(
            "../dmp/reach7.json",
            repo_file("config/dmp/reach7.json").to_str().unwrap(),
        )
}

#[test]
fn the_seven_joint_reach_runs_to_its_goal_over_egm() {
    let goal: [f64; 7] = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];
    let port = free_udp_port();
    let inst = unique_instance("egm");
    let _robot = Robot::start(port, &[]);
    let states = Recorder::<JointState>::start(&inst, JOINT_STATE);
    let mut cell = Cell::start(&inst, &egm_config(port), Some("8s"));
    cell.wait_running(Duration::from_secs(20));
    assert!(
        cell.wait_exit(Duration::from_secs(60)).success(),
        "{}",
        cell.stderr()
    );
    let states = states.finish();
    let report = cell.report();
    println!(
        "{} cycles, {} misses; robot-io: {}",
        report.cycles,
        report.misses,
        report
            .processes
            .iter()
            .find(|p| p.name == "robot-io")
            .map(|p| p.detail.clone())
            .unwrap_or_default()
    );
    cell.assert_no_misses(&report);
    let last = states
        .iter()
        .rev()
        .find(|s| s.robot_mode() == Some(RobotMode::Running))
        .expect("a running state");
    for j in 0..7 {
        assert!(
            (last.q[j] - goal[j]).abs() < 2e-3,
            "joint {j} ended at {} (goal {})",
            last.q[j],
            goal[j]
        );
    }
    // It moved, measured through the controller: joint 0 travelled 0.4 rad.
    assert!(states.iter().any(|s| s.q[0].abs() < 0.01));
}
