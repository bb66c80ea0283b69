//! The simulated EGM controller (`snapcell egm-robot`) beside a test's cell,
//! on loopback UDP.

use std::io::Read;
use std::net::UdpSocket;
use std::process::{Child, Command, Stdio};

use crate::{bin, repo_file};

/// Where reach7.toml's arm stands (degrees), the controller's `--start`.
pub const REACH7_START_DEG: &str = "0,-28.648,0,-103.132,0,74.485,40.107";

/// A UDP port free on loopback now.
pub fn free_udp_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// The simulated controller, sending to robot-io's `port`.
pub struct Robot(Child);

impl Robot {
    /// Starts `snapcell egm-robot` for 60 s, standing at `start_deg`, with
    /// `extra` arguments (faults, joints, ...).
    pub fn start(port: u16, start_deg: &str, extra: &[&str]) -> Self {
        use std::os::unix::process::CommandExt;
        let mut cmd = Command::new(bin("snapcell"));
        // A robot controller's clock is a real-time one: the simulated
        // controller runs beside the path (CPU 1, SCHED_FIFO 59 where the
        // OS grants it), so that its lateness is the host's, which the
        // canary sees, and not a normal process's.
        // SAFETY: only async-signal-safe calls between fork and exec.
        unsafe {
            cmd.pre_exec(|| {
                // Ends with the test, even one killed before its Drop runs.
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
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
                start_deg,
                "--duration",
                "60s",
                // Counted from the controller's start, which is before
                // the cell's first answer when a test starts it first (a
                // loaded machine takes seconds to bring a cell up).
                "--comm-timeout",
                "10s",
            ])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start snapcell egm-robot");
        Self(child)
    }

    /// Stops it (SIGTERM: it prints its counters) and returns what it
    /// printed (stdout, stderr).
    pub fn finish(mut self) -> (String, String) {
        crate::signal(self.0.id() as i32, libc::SIGTERM);
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while self.0.try_wait().ok().flatten().is_none() && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let _ = self.0.kill();
        let _ = self.0.wait();
        let mut out = String::new();
        let mut err = String::new();
        if let Some(o) = self.0.stdout.as_mut() {
            let _ = o.read_to_string(&mut out);
        }
        if let Some(e) = self.0.stderr.as_mut() {
            let _ = e.read_to_string(&mut err);
        }
        (out, err)
    }
}

impl Drop for Robot {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// config/scenarios/egm.toml listening on `port`, its DMP by absolute path.
pub fn egm_config(port: u16) -> String {
    std::fs::read_to_string(repo_file("config/scenarios/egm.toml"))
        .unwrap()
        .replace("port = 6510", &format!("port = {port}"))
        .replace(
            "../dmp/reach7.json",
            repo_file("config/dmp/reach7.json").to_str().unwrap(),
        )
}
