//! `snapcell bench` over ABB EGM (issue 11): for a config whose
//! `robot.backend` is `egm`, the robot is the cell's clock, so each load's
//! run needs one. By default the bench starts the simulated controller
//! itself (`<this executable> egm-robot`, as it starts `bench-pong` for the
//! raw hop), pinned beside the path (robot-io's CPUs, SCHED_FIFO one below
//! robot-io's priority where the OS grants it), and stops it after the run;
//! `--robot external` leaves the robot to the integrator (a real controller).
//!
//! What is measured over the link is robot-io's own figure: from an
//! `EgmRobot` datagram's arrival (the kernel's receive stamp) to the send of
//! its `EgmSensor` answer. The in-process counterpart is the EGM codec alone
//! ([`egm::codec::CodecPath`]: decode, judge and map the `EgmRobot`, encode
//! the `EgmSensor`), paced like the cell.

use std::fs::File;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use egm::codec::CodecPath;
use egm::controller::{Controller, ControllerConfig};
use egm::mapping::{AxisMap, SeventhAxis};
use runtime::config::{CellConfig, Role};
use runtime::stats::Histogram;
use serde::{Deserialize, Serialize};

/// The target for the answer latency's p99 (µs).
pub const ANSWER_P99_TARGET_US: f64 = 500.0;

/// How long after the cell's start the first `EgmRobot` must have arrived.
pub const FIRST_MESSAGE_WITHIN: Duration = Duration::from_secs(3);

/// The simulated controller's EGM communication timeout in the bench: it
/// runs from the controller's start, before the cell answers (the cell is
/// started after it, so that the robot's messages are there from robot-io's
/// first cycle on).
const SIM_COMM_TIMEOUT: &str = "10s";

/// The simulated controller's time beyond the run: the cell's start and
/// its shutdown (robot-io brakes the arm on the robot's clock).
const SIM_MARGIN: Duration = Duration::from_secs(20);

/// Who plays the robot of an EGM config.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RobotSource {
    /// The bench starts `snapcell egm-robot` for each run.
    #[default]
    Simulated,
    /// A controller the bench does not start (a real robot, or one the
    /// integrator runs).
    External,
}

impl RobotSource {
    /// Parses `simulated` or `external`.
    pub fn parse(s: &str) -> Result<Self, String> {
        match s {
            "simulated" | "sim" => Ok(Self::Simulated),
            "external" => Ok(Self::External),
            other => Err(format!(
                "unknown robot '{other}'; known: simulated (the bench starts `snapcell egm-robot`), external"
            )),
        }
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Simulated => "simulated",
            Self::External => "external",
        }
    }
}

/// Where the EGM link of a config is.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    /// Where robot-io listens (robot.egm.address:port).
    pub listen: SocketAddr,
    /// Where a simulated controller on this machine sends to (the listen
    /// address; loopback for `0.0.0.0`).
    pub sensor: SocketAddr,
    /// The simulated controller's own address (robot.egm.controller's IP,
    /// port 0; loopback when unset).
    pub controller_bind: SocketAddr,
    /// robot.initial_position in degrees: where the simulated arm stands.
    pub start_deg: Vec<f64>,
}

impl Link {
    /// The link of `cfg`; `None` unless `robot.backend` is `egm`.
    pub fn of(cfg: &CellConfig) -> Result<Option<Self>, String> {
        if cfg.robot.backend != runtime::config::Backend::Egm {
            return Ok(None);
        }
        let e = cfg
            .robot
            .egm
            .as_ref()
            .ok_or("config key 'robot.egm': backend \"egm\" needs a [robot.egm] table")?;
        let ip: IpAddr = e.address.parse().map_err(|_| {
            format!(
                "config key 'robot.egm.address': '{}' is not an IP address",
                e.address
            )
        })?;
        let listen = SocketAddr::new(ip, e.port);
        let local = if ip.is_unspecified() {
            IpAddr::V4(Ipv4Addr::LOCALHOST)
        } else {
            ip
        };
        let controller_ip = match &e.controller {
            Some(c) => c.parse().map_err(|_| {
                format!("config key 'robot.egm.controller': '{c}' is not an IP address")
            })?,
            None => local,
        };
        let n = cfg.robot.joints as usize;
        let start_deg = cfg.robot.initial_position[..n.min(cfg.robot.initial_position.len())]
            .iter()
            .map(|r| r.to_degrees())
            .collect();
        Ok(Some(Self {
            listen,
            sensor: SocketAddr::new(local, e.port),
            controller_bind: SocketAddr::new(controller_ip, 0),
            start_deg,
        }))
    }

    /// An error naming the port if something listens there already (the
    /// cell's robot-io could not, and the bench would measure nothing).
    pub fn check_port_free(&self) -> Result<(), String> {
        match UdpSocket::bind(self.listen) {
            Ok(_) => Ok(()),
            Err(e) => Err(format!(
                "robot.egm: cannot listen for EGM on UDP {}: {e} (another cell, a \
                 `snapcell egm-robot --sensor` test or another program has the port; \
                 free it or set robot.egm.port)",
                self.listen
            )),
        }
    }
}

/// The scheduling the simulated controller asks for: robot-io's CPUs and
/// one FIFO priority below robot-io's (none when robot-io asks for none).
pub fn controller_scheduling(cfg: &CellConfig) -> (Vec<usize>, Option<i32>) {
    let rt = cfg
        .process_with_role(Role::RobotIo)
        .map(|(_, p)| p.realtime.clone())
        .unwrap_or_default();
    let prio = rt
        .fifo_priority
        .map(|p| (i32::try_from(p).unwrap_or(99) - 1).max(1))
        .filter(|_| !cfg.cell.busy_poll);
    (rt.cpu_affinity.clone(), prio)
}

/// A running simulated controller; killed and reaped when dropped.
pub struct SimController {
    child: Option<Child>,
    out: PathBuf,
    err: PathBuf,
    exe: PathBuf,
}

impl SimController {
    /// Starts `<exe> egm-robot` for `link`, for `run` plus a margin, with
    /// its stdout and stderr in files of `dir`.
    pub fn start(
        exe: Option<&Path>,
        link: &Link,
        run: Duration,
        cpus: &[usize],
        fifo_priority: Option<i32>,
        dir: &Path,
    ) -> Result<Self, String> {
        let exe = match exe {
            Some(p) => p.to_path_buf(),
            None => std::env::current_exe().map_err(|e| {
                format!("bench: cannot find the running executable for egm-robot: {e}")
            })?,
        };
        let out = dir.join("egm-robot.out");
        let err = dir.join("egm-robot.err");
        let file = |p: &Path| File::create(p).map_err(|e| format!("{}: {e}", p.display()));
        let start = link
            .start_deg
            .iter()
            .map(|d| format!("{d:.4}"))
            .collect::<Vec<_>>()
            .join(",");
        let mut cmd = Command::new(&exe);
        cmd.args([
            "egm-robot",
            "--sensor",
            &link.sensor.to_string(),
            "--bind",
            &link.controller_bind.to_string(),
            "--joints",
            &link.start_deg.len().to_string(),
            &format!("--start={start}"),
            "--duration",
            &format!("{}ms", (run + SIM_MARGIN).as_millis()),
            "--comm-timeout",
            SIM_COMM_TIMEOUT,
        ])
        .stdin(Stdio::null())
        .stdout(file(&out)?)
        .stderr(file(&err)?);
        // Built before the fork: nothing allocates between fork and exec.
        // SAFETY: a zeroed cpu_set_t is an empty set.
        let mut set: libc::cpu_set_t = unsafe { core::mem::zeroed() };
        for &c in cpus {
            // SAFETY: CPU_SET on a valid set; c < CPU_SETSIZE is checked by the config.
            unsafe { libc::CPU_SET(c, &mut set) };
        }
        let pin = !cpus.is_empty();
        // SAFETY: only async-signal-safe calls between fork and exec; a
        // refused affinity or priority leaves the child as it was (what it
        // got is read back and reported).
        unsafe {
            cmd.pre_exec(move || {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                if pin {
                    libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set);
                }
                if let Some(p) = fifo_priority {
                    let param = libc::sched_param { sched_priority: p };
                    libc::sched_setscheduler(0, libc::SCHED_FIFO, &param);
                }
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|e| {
            format!(
                "bench: cannot start the simulated EGM controller '{} egm-robot': {e}",
                exe.display()
            )
        })?;
        Ok(Self {
            child: Some(child),
            out,
            err,
            exe,
        })
    }

    /// The scheduling the OS gave it (policy, priority, CPUs).
    pub fn scheduling(&self) -> String {
        self.child.as_ref().map_or_else(String::new, |c| {
            supervisor::child::Child { pid: c.id() as i32 }.scheduling()
        })
    }

    /// An error with what it said if it has exited.
    pub fn check_alive(&mut self) -> Result<(), String> {
        let Some(child) = self.child.as_mut() else {
            return Err("the simulated EGM controller is gone".into());
        };
        match child.try_wait() {
            Ok(None) => Ok(()),
            Ok(Some(status)) => {
                self.child = None;
                Err(format!(
                    "the simulated EGM controller ('{} egm-robot') exited early ({status}): {}",
                    self.exe.display(),
                    read_trimmed(&self.err)
                ))
            }
            Err(e) => Err(format!("the simulated EGM controller: {e}")),
        }
    }

    /// Stops it (SIGTERM, SIGKILL after 2 s) and returns its count line.
    pub fn stop(mut self) -> String {
        if let Some(mut child) = self.child.take() {
            // SAFETY: plain syscall on our own child, not yet reaped.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            let until = Instant::now() + Duration::from_secs(2);
            loop {
                match child.try_wait() {
                    Ok(Some(_)) | Err(_) => break,
                    Ok(None) if Instant::now() >= until => {
                        let _ = child.kill();
                        let _ = child.wait();
                        break;
                    }
                    Ok(None) => std::thread::sleep(Duration::from_millis(10)),
                }
            }
        }
        read_trimmed(&self.out)
    }
}

impl Drop for SimController {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn read_trimmed(p: &Path) -> String {
    std::fs::read_to_string(p)
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}

/// The EGM codec in one process, paced like the cell (every `period_ns`):
/// an `EgmRobot` of the simulated controller decoded, judged and mapped,
/// and its `EgmSensor` answer encoded; `cycles` samples.
pub fn in_process_codec(joints: usize, cycles: usize, period_ns: u64) -> Result<Histogram, String> {
    let mut c = Controller::new(ControllerConfig {
        n_joints: joints,
        ..ControllerConfig::default()
    })
    .map_err(|e| format!("EGM codec baseline: {e}"))?;
    let mut out = Vec::with_capacity(cycles);
    for k in 0..cycles as u64 {
        c.tick(k * egm::CYCLE_NS, &mut out);
    }
    let grams: Vec<Vec<u8>> = out.into_iter().map(|o| o.bytes).collect();
    let axes = AxisMap::new(joints, SeventhAxis::Rotational)
        .map_err(|e| format!("EGM codec baseline: {e}"))?;
    let from: SocketAddr = (Ipv4Addr::LOCALHOST, 6511).into();
    let mut path = CodecPath::new(axes, from);
    let q = [0.1; shared_types::MAX_JOINTS];
    let qd = [0.01; shared_types::MAX_JOINTS];
    let mut h = Histogram::new();
    let mut due = runtime::clock::monotonic_ns() + period_ns;
    for (k, bytes) in grams.iter().enumerate() {
        runtime::clock::sleep_until_ns(due);
        due += period_ns;
        let t0 = runtime::clock::monotonic_ns();
        let f = path.receive(k as u64 * egm::CYCLE_NS, bytes);
        std::hint::black_box(&f);
        let n = path.answer(k as u32 * 4, &q, Some(&qd)).len();
        std::hint::black_box(n);
        h.record(runtime::clock::monotonic_ns() - t0);
    }
    Ok(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_link_of_the_egm_scenario() {
        let text = std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/scenarios/egm.toml"),
        )
        .unwrap();
        let cfg = CellConfig::parse(&text, "egm.toml").unwrap();
        let l = Link::of(&cfg).unwrap().unwrap();
        assert_eq!(l.listen, "127.0.0.1:6510".parse().unwrap());
        assert_eq!(l.sensor, l.listen);
        assert_eq!(l.controller_bind, "127.0.0.1:0".parse().unwrap());
        let want = [0.0, -28.648, 0.0, -103.132, 0.0, 74.485, 40.107];
        assert_eq!(l.start_deg.len(), 7);
        for (a, b) in l.start_deg.iter().zip(want) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
        assert_eq!(controller_scheduling(&cfg), (vec![1], Some(60)));
    }

    #[test]
    fn a_taken_port_is_named() {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = sock.local_addr().unwrap().port();
        let l = Link {
            listen: (Ipv4Addr::LOCALHOST, port).into(),
            sensor: (Ipv4Addr::LOCALHOST, port).into(),
            controller_bind: (Ipv4Addr::LOCALHOST, 0).into(),
            start_deg: vec![0.0; 7],
        };
        let e = l.check_port_free().unwrap_err();
        assert!(e.contains(&format!("127.0.0.1:{port}")), "{e}");
        drop(sock);
        l.check_port_free().unwrap();
    }

    #[test]
    fn a_controller_that_exits_is_seen_with_what_it_said() {
        let dir = tempfile::tempdir().unwrap();
        let l = Link {
            listen: (Ipv4Addr::LOCALHOST, 9).into(),
            sensor: (Ipv4Addr::LOCALHOST, 9).into(),
            controller_bind: (Ipv4Addr::LOCALHOST, 0).into(),
            start_deg: vec![0.0; 7],
        };
        // /bin/sh in place of snapcell: it finds no script named
        // "egm-robot", says so and exits
        let sh = Path::new("/bin/sh");
        let mut c =
            SimController::start(Some(sh), &l, Duration::from_secs(1), &[], None, dir.path())
                .unwrap();
        let t0 = Instant::now();
        let e = loop {
            match c.check_alive() {
                Ok(()) if t0.elapsed() < Duration::from_secs(5) => {
                    std::thread::sleep(Duration::from_millis(10));
                }
                Ok(()) => panic!("still running"),
                Err(e) => break e,
            }
        };
        assert!(
            e.contains("exited early")
                && e.contains("exit status: 2")
                && e.contains("cannot open egm-robot"),
            "{e}"
        );
    }

    #[test]
    fn the_codec_costs_microseconds() {
        let h = in_process_codec(7, 50, 100_000).unwrap();
        let p = h.percentiles();
        assert_eq!(p.count, 50);
        // decode + judge + map + encode of ~200-byte messages: far below a
        // millisecond, and above nothing
        assert!(p.p50_ns > 0 && p.p50_ns < 1_000_000, "{p:?}");
    }
}
