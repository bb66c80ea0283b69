//! Spawning children that die with the launcher, and reaping them with
//! their CPU time.

use std::os::fd::{FromRawFd, OwnedFd, RawFd};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use runtime::config::{ProcessConfig, Role};

use crate::policy::ExitKind;

/// A running child.
#[derive(Debug)]
pub struct Child {
    /// Its pid (also its process group id).
    pub pid: i32,
}

/// How a child ended, with the CPU time it used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reaped {
    /// How it ended.
    pub exit: ExitKind,
    /// User + system CPU time (s).
    pub cpu_s: f64,
}

/// What the launcher executes for a process: a path and the arguments
/// before the process's own.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Program {
    /// The executable.
    pub path: PathBuf,
    /// Leading arguments (`process ROLE` for a built-in program).
    pub args: Vec<String>,
}

/// The program of a process section: its `binary` (see [`locate`]), or
/// without one the program built into this `snapcell` for its role, run as
/// `snapcell process ROLE ...` (each still its own OS process).
pub fn program(cfg: &ProcessConfig, config_dir: &Path) -> Result<Program, String> {
    match &cfg.binary {
        Some(b) => locate(b, config_dir).map(|path| Program {
            path,
            args: Vec::new(),
        }),
        None if cfg.role == Role::Custom => {
            Err("a process without a built-in role needs a binary".to_string())
        }
        None => {
            let path = std::env::current_exe()
                .map_err(|e| format!("cannot find the running snapcell: {e}"))?;
            Ok(Program {
                path: builtin_host(path),
                args: vec![
                    runtime::process::BUILTIN_SUBCOMMAND.to_string(),
                    cfg.role.as_str().to_string(),
                ],
            })
        }
    }
}

/// The executable that hosts the built-in programs: the running `snapcell`,
/// or, when a test or a tool runs the supervisor in-process, the `snapcell`
/// beside it (`$SNAPCELL_BIN_DIR`, the executable's folder, one up from
/// `deps/`).
fn builtin_host(exe: PathBuf) -> PathBuf {
    if exe.file_name().is_some_and(|n| n == "snapcell") {
        return exe;
    }
    let dir = exe.parent().map(Path::to_path_buf).unwrap_or_default();
    let mut dirs: Vec<PathBuf> = std::env::var_os("SNAPCELL_BIN_DIR")
        .map(PathBuf::from)
        .into_iter()
        .collect();
    dirs.push(dir.clone());
    if dir.ends_with("deps")
        && let Some(up) = dir.parent()
    {
        dirs.push(up.to_path_buf());
    }
    dirs.iter()
        .map(|d| d.join("snapcell"))
        .find(|p| p.is_file())
        .unwrap_or(exe)
}

/// Finds `binary`: a path (relative to the config file's folder) if it
/// contains a `/`; otherwise in `$SNAPCELL_BIN_DIR`, beside the running
/// `snapcell`, then on `$PATH`.
pub fn locate(binary: &str, config_dir: &Path) -> Result<PathBuf, String> {
    if binary.contains('/') {
        let p = config_dir.join(binary);
        return if p.is_file() {
            Ok(p)
        } else {
            Err(format!("'{}' does not exist", p.display()))
        };
    }
    let mut dirs: Vec<PathBuf> = Vec::new();
    if let Some(d) = std::env::var_os("SNAPCELL_BIN_DIR") {
        dirs.push(PathBuf::from(d));
    }
    if let Ok(exe) = std::env::current_exe()
        && let Some(d) = exe.parent()
    {
        dirs.push(d.to_path_buf());
        // `cargo test` runs from target/debug/deps: the binaries are one up.
        if d.ends_with("deps")
            && let Some(up) = d.parent()
        {
            dirs.push(up.to_path_buf());
        }
    }
    if let Some(path) = std::env::var_os("PATH") {
        dirs.extend(std::env::split_paths(&path));
    }
    dirs.iter()
        .map(|d| d.join(binary))
        .find(|p| p.is_file())
        .ok_or_else(|| {
            format!(
                "'{binary}' not found beside snapcell, in $SNAPCELL_BIN_DIR or on $PATH (build it with `cargo build --workspace`)"
            )
        })
}

/// Variables the launcher sets for a child when it means to.
const HANDED_ON: [&str; 2] = [
    runtime::handover::HANDOVER_FD_ENV,
    runtime::process::EXIT_NOTE_FD_ENV,
];

/// A pipe for a child's exit note ([`runtime::process::EXIT_NOTE_FD_ENV`]):
/// (read end, kept by the launcher; write end, for the child). Both
/// close-on-exec and non-blocking.
pub fn note_pipe() -> std::io::Result<(OwnedFd, OwnedFd)> {
    let mut fds = [0; 2];
    // SAFETY: a valid array for pipe2(2).
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_CLOEXEC | libc::O_NONBLOCK) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    // SAFETY: two fresh descriptors nobody else owns.
    Ok(unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) })
}

/// What a reaped child left on its note pipe (empty if nothing), one line.
pub fn read_note(read_end: OwnedFd) -> String {
    use std::io::Read;
    let mut buf = Vec::new();
    let _ = std::fs::File::from(read_end)
        .take(runtime::process::MAX_EXIT_NOTE as u64)
        .read_to_end(&mut buf);
    let text = String::from_utf8_lossy(&buf);
    text.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The signal a process of `role` gets when the launcher dies (even by
/// `kill -9`): SIGTERM for robot-io, which owns the arm and brakes it to
/// rest within its acceleration limit before it exits; SIGKILL for every
/// other process, which owns nothing that must be brought to rest.
pub fn death_signal(role: Role) -> i32 {
    match role {
        Role::RobotIo => libc::SIGTERM,
        _ => libc::SIGKILL,
    }
}

/// Spawns `path` as its own process group, with `death_signal` as its
/// parent-death signal (see [`death_signal`]), so it ends with the launcher
/// even after `kill -9`, and at `nice` and on the CPUs of `affinity` (if
/// given) from its first instruction on. The descriptors `inherit`
/// (close-on-exec in the launcher) stay open in this child only.
pub fn spawn(
    path: &Path,
    args: &[String],
    envs: &[(&str, &str)],
    inherit: &[RawFd],
    death_signal: i32,
    nice: Option<i32>,
    affinity: Option<runtime::rt::CpuSet>,
) -> std::io::Result<Child> {
    let parent = std::process::id() as i32;
    let inherit = inherit.to_vec();
    let mut cmd = Command::new(path);
    cmd.args(args).stdin(Stdio::null());
    // What the launcher hands a child on purpose is set below; the same
    // variables in the launcher's own environment must not leak through.
    for k in HANDED_ON {
        cmd.env_remove(k);
    }
    for (k, v) in envs {
        cmd.env(k, v);
    }
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        cmd.pre_exec(move || {
            if libc::setpgid(0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::prctl(libc::PR_SET_PDEATHSIG, death_signal, 0, 0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            for &fd in &inherit {
                if libc::fcntl(fd, libc::F_SETFD, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
            }
            if let Some(n) = nice {
                // A refusal (lowering without privilege) is reported by the
                // child itself, which tries again.
                libc::setpriority(libc::PRIO_PROCESS, 0, n);
            }
            if let Some(set) = &affinity {
                // Likewise: the child applies its own options again.
                let _ = set.pin_calling_thread();
            }
            // The launcher may have died before prctl took effect.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            Ok(())
        });
    }
    let child = cmd.spawn()?;
    // The std handle is dropped without waiting; `reap` waits by pid.
    Ok(Child {
        pid: child.id() as i32,
    })
}

impl Child {
    /// Sends `sig` to the child's whole process group.
    pub fn signal_group(&self, sig: i32) {
        // SAFETY: plain syscall.
        unsafe { libc::kill(-self.pid, sig) };
    }

    /// Reaps the child if it has exited (never blocks).
    pub fn try_reap(&self) -> Option<Reaped> {
        let mut status = 0;
        // SAFETY: zeroed rusage is valid; wait4 writes it.
        let mut usage: libc::rusage = unsafe { core::mem::zeroed() };
        let r = unsafe { libc::wait4(self.pid, &mut status, libc::WNOHANG, &mut usage) };
        if r == self.pid {
            let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 / 1e6;
            Some(Reaped {
                exit: ExitKind::from_wait_status(status),
                cpu_s: tv(usage.ru_utime) + tv(usage.ru_stime),
            })
        } else if r == -1 && std::io::Error::last_os_error().raw_os_error() == Some(libc::ECHILD) {
            // Reaped by someone else: gone, with its status lost.
            Some(Reaped {
                exit: ExitKind::Status(-1),
                cpu_s: 0.0,
            })
        } else {
            None
        }
    }

    /// The scheduling the OS gives the child: policy and priority or nice
    /// value, and the CPUs it may run on.
    pub fn scheduling(&self) -> String {
        // SAFETY: plain queries of another process's scheduling.
        unsafe {
            let policy = libc::sched_getscheduler(self.pid);
            let mut param = libc::sched_param { sched_priority: 0 };
            libc::sched_getparam(self.pid, &mut param);
            let nice = libc::getpriority(libc::PRIO_PROCESS, self.pid as libc::id_t);
            let cpus: Vec<String> = runtime::rt::CpuSet::of_thread(self.pid)
                .map(|s| s.cpus().iter().map(usize::to_string).collect())
                .unwrap_or_default();
            let sched = match policy {
                libc::SCHED_FIFO => format!("SCHED_FIFO {}", param.sched_priority),
                libc::SCHED_RR => format!("SCHED_RR {}", param.sched_priority),
                libc::SCHED_OTHER => format!("SCHED_OTHER nice {nice}"),
                libc::SCHED_BATCH => format!("SCHED_BATCH nice {nice}"),
                libc::SCHED_IDLE => "SCHED_IDLE".to_string(),
                p => format!("policy {p}"),
            };
            format!("{sched}, CPUs {}", cpus.join(","))
        }
    }

    /// CPU time used so far (s), from `/proc/<pid>/stat`.
    pub fn cpu_s(&self) -> Option<f64> {
        let stat = std::fs::read_to_string(format!("/proc/{}/stat", self.pid)).ok()?;
        // Fields after the parenthesised command name; utime and stime are 14 and 15.
        let rest = &stat[stat.rfind(')')? + 2..];
        let fields: Vec<&str> = rest.split_whitespace().collect();
        let utime: f64 = fields.get(11)?.parse().ok()?;
        let stime: f64 = fields.get(12)?.parse().ok()?;
        // SAFETY: plain sysconf query.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
        Some((utime + stime) / hz)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_child_leaves_a_note_the_launcher_reads_after_it_ended() {
        let (read, write) = note_pipe().unwrap();
        let fd = std::os::fd::AsRawFd::as_raw_fd(&write);
        let c = spawn(
            Path::new("/bin/sh"),
            &[
                "-c".into(),
                "printf 'bad input:\\n  line 3\\n' >&$SNAPCELL_EXIT_NOTE_FD; exit 2".into(),
            ],
            &[(runtime::process::EXIT_NOTE_FD_ENV, &fd.to_string())],
            &[fd],
            libc::SIGKILL,
            None,
            None,
        )
        .unwrap();
        drop(write);
        let r = loop {
            if let Some(r) = c.try_reap() {
                break r;
            }
            std::thread::sleep(std::time::Duration::from_millis(5));
        };
        assert_eq!(r.exit, ExitKind::Status(2));
        assert_eq!(read_note(read), "bad input: line 3");
        // Nothing written: an empty note, at once (non-blocking).
        let (read, write) = note_pipe().unwrap();
        drop(write);
        assert_eq!(read_note(read), "");
    }

    #[test]
    fn only_robot_io_is_asked_to_stop_when_the_launcher_dies() {
        assert_eq!(death_signal(Role::RobotIo), libc::SIGTERM);
        for role in Role::BUILT_IN.into_iter().chain([Role::Custom]) {
            if role != Role::RobotIo {
                assert_eq!(death_signal(role), libc::SIGKILL, "{role:?}");
            }
        }
    }
}
