//! Helpers of the end-to-end tests: start a real cell under a unique
//! instance name, look at it, and clean up its processes and shared memory.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use shared_types::{CellMode, CellStatus, ProcessStatus, SupervisedState};
pub use supervisor::misses::MissReport;
use supervisor::report::RunReport;

pub mod egm_robot;
pub mod tmux;

/// The default cell config, as shipped.
pub const DEFAULT_CONFIG: &str = include_str!("../../config/cell.toml");

static COUNTER: AtomicU32 = AtomicU32::new(0);

/// The folder with the workspace's binaries (`target/<profile>`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let mut dir = exe.parent().expect("test executable folder").to_path_buf();
    if dir.ends_with("deps") {
        dir.pop();
    }
    dir
}

/// The path of the workspace binary `name`, which must have been built.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.is_file(),
        "{} is missing: run the tests with `cargo nextest run --workspace` (or `cargo build --workspace` first)",
        p.display()
    );
    p
}

/// A file of the repository (config, scenario, DMP).
pub fn repo_file(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("..")
        .join(rel)
}

/// A unique instance name for a test (tests run in parallel).
pub fn unique_instance(tag: &str) -> String {
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    let tag: String = tag.chars().take(12).collect();
    format!("t-{tag}-{}-{n}", std::process::id())
}

/// The press cell (`config/scenarios/press.toml`) with `edits` applied
/// (each `(old, new)` must be present) and its model named by an absolute
/// path (the cell runs from a temporary folder).
pub fn press_scenario(edits: &[(&str, &str)]) -> String {
    const SCENARIO: &str = "config/scenarios/press.toml";
    let mut text = std::fs::read_to_string(repo_file(SCENARIO)).unwrap();
    let model = repo_file("config/models/snapfit.toml");
    text = text.replace(
        "\"../models/snapfit.toml\"",
        &format!("\"{}\"", model.display()),
    );
    for (old, new) in edits {
        assert!(text.contains(old), "'{old}' not in {SCENARIO}");
        text = text.replacen(old, new, 1);
    }
    text
}

/// The default config with `edits` applied: each `(old, new)` replaces one
/// exact line fragment, which must be present.
pub fn config_with(edits: &[(&str, &str)]) -> String {
    let mut text = DEFAULT_CONFIG.to_string();
    for (old, new) in edits {
        assert!(text.contains(old), "config fragment '{old}' not found");
        text = text.replacen(old, new, 1);
    }
    text
}

/// A cell started by `snapcell up` in its own folder.
pub struct Cell {
    /// Instance name.
    pub instance: String,
    /// Folder of the config, report and logs.
    pub dir: tempfile::TempDir,
    launcher: Option<Child>,
    exit: Option<ExitStatus>,
    /// The cell directory it was started with (`SNAPCELL_RUN_DIR`), when
    /// not the default.
    run_dir: Option<PathBuf>,
}

impl Cell {
    /// Starts `snapcell up` with `config` text, the instance name and optional duration.
    pub fn start(instance: &str, config: &str, duration: Option<&str>) -> Cell {
        let dir = tempfile::tempdir().expect("temp dir");
        let cfg_path = dir.path().join("cell.toml");
        std::fs::write(&cfg_path, config).expect("write config");
        Self::launch(instance, dir, &cfg_path, duration, None, &[])
    }

    /// As [`Cell::start`], with the cell directory `run_dir`
    /// (`SNAPCELL_RUN_DIR`) instead of the default; the cell's status and
    /// clean-up look there too.
    pub fn start_in(run_dir: &Path, instance: &str, config: &str, duration: Option<&str>) -> Cell {
        let dir = tempfile::tempdir().expect("temp dir");
        let cfg_path = dir.path().join("cell.toml");
        std::fs::write(&cfg_path, config).expect("write config");
        Self::launch(instance, dir, &cfg_path, duration, Some(run_dir), &[])
    }

    /// [`Cell::start`] with `env` set for the launcher and its processes.
    pub fn start_with_env(
        instance: &str,
        config: &str,
        duration: Option<&str>,
        env: &[(&str, &str)],
    ) -> Cell {
        let dir = tempfile::tempdir().expect("temp dir");
        let cfg_path = dir.path().join("cell.toml");
        std::fs::write(&cfg_path, config).expect("write config");
        Self::launch(instance, dir, &cfg_path, duration, None, env)
    }

    /// Starts `snapcell up` with the config file at `path` (its relative
    /// paths resolve beside it).
    pub fn start_file(instance: &str, path: &Path, duration: Option<&str>) -> Cell {
        let dir = tempfile::tempdir().expect("temp dir");
        Self::launch(instance, dir, path, duration, None, &[])
    }

    fn launch(
        instance: &str,
        dir: tempfile::TempDir,
        cfg_path: &Path,
        duration: Option<&str>,
        run_dir: Option<&Path>,
        env: &[(&str, &str)],
    ) -> Cell {
        let mut cmd = Command::new(bin("snapcell"));
        cmd.envs(env.iter().copied());
        if let Some(r) = run_dir {
            cmd.env(runtime::cell_dir::RUN_DIR_ENV, r);
        }
        cmd.arg("up")
            .arg(cfg_path)
            .args(["--headless", "--instance", instance, "--report"])
            .arg(dir.path().join("report.json"))
            .env("SNAPCELL_BIN_DIR", bin_dir())
            .stdin(Stdio::null())
            .stdout(std::fs::File::create(dir.path().join("stdout.log")).unwrap())
            .stderr(std::fs::File::create(dir.path().join("stderr.log")).unwrap());
        if let Some(d) = duration {
            cmd.args(["--duration", d]);
        }
        let launcher = cmd.spawn().expect("spawn snapcell up");
        Cell {
            instance: instance.into(),
            dir,
            launcher: Some(launcher),
            exit: None,
            run_dir: run_dir.map(Path::to_path_buf),
        }
    }

    /// The launcher's pid.
    pub fn launcher_pid(&self) -> i32 {
        self.launcher.as_ref().map_or(0, |c| c.id() as i32)
    }

    /// The launcher's log so far.
    pub fn stderr(&self) -> String {
        std::fs::read_to_string(self.dir.path().join("stderr.log")).unwrap_or_default()
    }

    /// The cell's status through its command channel.
    pub fn status(&self) -> Option<CellStatus> {
        let c = match &self.run_dir {
            Some(r) => console::Console::connect_in(&self.instance, r),
            None => console::Console::connect(&self.instance),
        }
        .ok()?;
        c.call("status").ok().map(|r| r.cell)
    }

    /// Waits until the cell runs with every process running.
    pub fn wait_running(&self, timeout: Duration) -> CellStatus {
        let t = Instant::now();
        loop {
            if let Some(s) = self.status()
                && s.cell_mode() == Some(CellMode::Running)
                && s.processes()
                    .iter()
                    .all(|p| p.supervised_state() == Some(SupervisedState::Running))
            {
                return s;
            }
            assert!(
                t.elapsed() < timeout,
                "cell '{}' not running within {timeout:?}; launcher log:\n{}",
                self.instance,
                self.stderr()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// The supervised status of process `name` now.
    pub fn process(&self, name: &str) -> ProcessStatus {
        let s = self.status().expect("status");
        *s.processes()
            .iter()
            .find(|p| p.name.as_str() == name)
            .unwrap_or_else(|| panic!("no process '{name}'"))
    }

    /// Polls the status of process `name` until `until` holds, for at most
    /// `timeout` (then fails, saying `what` did not happen).
    pub fn wait_process(
        &self,
        name: &str,
        timeout: Duration,
        what: &str,
        until: impl Fn(&ProcessStatus) -> bool,
    ) -> ProcessStatus {
        let t = Instant::now();
        loop {
            let p = self.process(name);
            if until(&p) {
                return p;
            }
            assert!(t.elapsed() < timeout, "{name}: {what} within {timeout:?}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The pid of process `name` now.
    pub fn pid_of(&self, name: &str) -> i32 {
        self.process(name).pid as i32
    }

    /// Waits for the launcher to exit (up to `timeout`) and returns its status.
    pub fn wait_exit(&mut self, timeout: Duration) -> ExitStatus {
        if let Some(e) = self.exit {
            return e;
        }
        let t = Instant::now();
        let child = self.launcher.as_mut().expect("launcher");
        loop {
            if let Some(e) = child.try_wait().expect("try_wait") {
                self.exit = Some(e);
                return e;
            }
            if t.elapsed() > timeout {
                let _ = child.kill();
                panic!(
                    "launcher of '{}' did not exit within {timeout:?}; log:\n{}",
                    self.instance,
                    self.stderr()
                );
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The report written at the end of the run.
    pub fn report(&self) -> RunReport {
        let path = self.dir.path().join("report.json");
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
            panic!(
                "no report at {}: {e}; launcher log:\n{}",
                path.display(),
                self.stderr()
            )
        });
        serde_json::from_str(&text).expect("report is valid JSON of a RunReport")
    }

    /// Asserts that the run missed no deadline the host cannot account for.
    ///
    /// The launcher's canary (a thread on the path's CPU at the path's
    /// priority) records every late wake-up the host gave it; a miss is
    /// excused only when the canary saw a stall of at least
    /// `cell.canary_excuse_us` in the miss's window. Every excused miss is
    /// printed with its stall. A miss nothing explains — or one robot-io
    /// counted but the launcher never received — fails the test, on every
    /// try.
    pub fn assert_no_misses(&self, r: &RunReport) {
        let j = &r.misses_judged;
        for m in &j.list {
            if let Some(s) = m.excused_by {
                println!(
                    "excused miss: state {} at {:.1} ms, the host stalled CPU {} for >= {:.2} ms (canary slept {:.1} ms, woke {:.1} ms)",
                    m.state_seq, m.t_ms, s.cpu, s.late_ms, s.slept_ms, s.wake_ms
                );
            }
        }
        if let Some(c) = &r.canary {
            println!(
                "canary: {} wake-ups on CPUs {:?} ({}), max {:.2} ms late, {} stalls >= {} us covering {:.3} % of the run",
                c.wakeups,
                c.cpus,
                c.scheduling.join("; "),
                c.max_late_ms,
                c.stalls,
                c.excuse_us,
                c.coverage_percent
            );
        }
        if j.unexcused == 0 {
            return;
        }
        let late: Vec<String> = self
            .stderr()
            .lines()
            .filter(|l| l.contains("late command") || l.contains("tick(s) given up"))
            .take(12)
            .map(String::from)
            .collect();
        let unexcused: Vec<String> = j
            .list
            .iter()
            .filter(|m| m.excused_by.is_none())
            .take(12)
            .map(|m| format!("state {} at {:.1} ms", m.state_seq, m.t_ms))
            .collect();
        panic!(
            "{} deadline misses the host's stalls do not explain ({} excused, {} never reached the launcher) in {} cycles: {}; canary: {:?}; hypervisor steal {} ms, {} overruns (max {:.2} ms); state->command max {:.0} us\n{}\nevents: {:?}",
            j.unexcused,
            j.excused,
            j.unrecorded,
            r.running_cycles,
            unexcused.join(", "),
            r.canary,
            r.steal_ms,
            r.overruns.count,
            r.overruns.max_ms,
            r.state_to_command_us.max,
            late.join("\n"),
            r.events
        );
    }

    /// Forgets the launcher (after the test killed it itself).
    pub fn forget_launcher(&mut self) -> Option<Child> {
        self.launcher.take()
    }
}

impl Drop for Cell {
    fn drop(&mut self) {
        if let Some(mut c) = self.launcher.take()
            && self.exit.is_none()
        {
            // SAFETY: plain syscall.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(5) {
                if let Ok(Some(_)) = c.try_wait() {
                    break;
                }
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = c.kill();
            let _ = c.wait();
        }
        match &self.run_dir {
            Some(r) => runtime::cleanup::remove_stale_in(&self.instance, r),
            None => runtime::cleanup::remove_stale(&self.instance),
        };
    }
}

/// Whether a process exists and is not a zombie.
pub fn process_alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => {
            let state = stat
                .rfind(')')
                .and_then(|i| stat[i + 2..].chars().next())
                .unwrap_or('?');
            state != 'Z' && state != 'X'
        }
        Err(_) => false,
    }
}

/// Sends `sig` to `pid`.
pub fn signal(pid: i32, sig: i32) {
    // SAFETY: plain syscall.
    let r = unsafe { libc::kill(pid, sig) };
    assert_eq!(r, 0, "kill({pid}, {sig}) failed");
}

/// Runs `snapcell` with `args` to completion; returns (status, stdout, stderr).
pub fn snapcell(args: &[&str], cwd: Option<&Path>) -> (i32, String, String) {
    snapcell_env(args, cwd, &[])
}

/// As [`snapcell`], with extra environment variables (`SNAPCELL_RUN_DIR`).
pub fn snapcell_env(
    args: &[&str],
    cwd: Option<&Path>,
    envs: &[(&str, &std::ffi::OsStr)],
) -> (i32, String, String) {
    let mut cmd = Command::new(bin("snapcell"));
    cmd.args(args).env("SNAPCELL_BIN_DIR", bin_dir());
    for (k, v) in envs {
        cmd.env(k, v);
    }
    if let Some(d) = cwd {
        cmd.current_dir(d);
    }
    let out = cmd.output().expect("run snapcell");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Records every sample of a topic of an instance from a thread.
pub struct Recorder<T: Send + 'static> {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    handle: Option<std::thread::JoinHandle<Vec<T>>>,
}

impl<T: Copy + Send + core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static> Recorder<T> {
    /// Starts recording `topic` of `instance`.
    pub fn start(instance: &str, topic: shared_types::Topic<T>) -> Self {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s = stop.clone();
        let instance = instance.to_string();
        let (tx, rx) = std::sync::mpsc::channel();
        let handle = std::thread::spawn(move || {
            let node =
                runtime::CellNode::new(&instance, &format!("recorder-{}", std::process::id()))
                    .expect("recorder node");
            let sub = node
                .subscriber_with_buffer(topic, 256)
                .expect("recorder subscriber");
            tx.send(()).unwrap();
            let mut out = Vec::new();
            while !s.load(Ordering::SeqCst) {
                sub.for_each(|x| out.push(*x));
                std::thread::sleep(Duration::from_millis(20));
            }
            sub.for_each(|x| out.push(*x));
            out
        });
        rx.recv().expect("recorder ready");
        Self {
            stop,
            handle: Some(handle),
        }
    }

    /// Stops and returns every sample recorded.
    pub fn finish(mut self) -> Vec<T> {
        self.stop.store(true, Ordering::SeqCst);
        self.handle.take().unwrap().join().expect("recorder thread")
    }
}

/// Asserts that the state→command latency was measured for every running
/// cycle answered in time, and for no more states than were published.
///
/// While the cell starts and stops, a state may go unanswered without it
/// being a miss (no command is expected then), so the count may fall short
/// of `cycles`; a late answer is measured as well as missed.
pub fn assert_latency_counted(measured: u64, running_cycles: u64, misses: u64, cycles: u64) {
    let answered_in_time = running_cycles.saturating_sub(misses);
    assert!(
        (answered_in_time..=cycles).contains(&measured),
        "{measured} commands measured, {answered_in_time} running cycles answered in time, {cycles} cycles"
    );
}

/// Asserts that recorded states never exceed `amax` (rad/s²) on any of the
/// first `joints` joints and that the position never jumps: between
/// consecutive cycles, (q₁ − q₀)/dt equals the new velocity.
pub fn assert_smooth(states: &[shared_types::JointState], joints: usize, amax: f64, dt: f64) {
    for w in states.windows(2) {
        if w[1].seq == w[0].seq + 1 {
            for j in 0..joints {
                let a = (w[1].qd[j] - w[0].qd[j]) / dt;
                assert!(
                    a.abs() <= amax * (1.0 + 1e-9),
                    "seq {}: joint {j} accelerated at {a}",
                    w[1].seq
                );
                let v = (w[1].q[j] - w[0].q[j]) / dt;
                assert!(
                    (v - w[1].qd[j]).abs() < 1e-9,
                    "position jumped at seq {}",
                    w[1].seq
                );
            }
        }
    }
}

/// Runs the independent reader on `file`; its JSON summary.
pub fn read_mcap(file: &Path, lenient: bool) -> serde_json::Value {
    let mut cmd = std::process::Command::new("python3");
    cmd.arg(repo_file("tests/read_mcap.py"));
    if lenient {
        cmd.arg("--lenient");
    }
    let out = cmd.arg(file).output().expect("python3 runs");
    assert!(
        out.status.success(),
        "read_mcap.py {}: {}",
        file.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the reader prints JSON")
}

/// `snapcell ctl --instance INST WORDS...`.
pub fn ctl(inst: &str, words: &[&str]) -> (i32, String, String) {
    let mut args = vec!["ctl", "--instance", inst];
    args.extend_from_slice(words);
    snapcell(&args, None)
}
