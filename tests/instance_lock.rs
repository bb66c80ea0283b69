//! One launcher per instance (issue 10, item 3): 20 rounds of two `snapcell
//! up --instance SAME` started at the same moment. In every round exactly
//! one runs (its status answers, from its own pid only) and the other exits
//! 2 naming the instance and the winner's pid; the status `seq` that
//! `snapcell status --json` shows rises strictly while polled (two
//! launchers answering in turn would show two counters interleaved); and
//! each round ends clean: no process left, no shared memory of the
//! instance but iceoryx2's persistent node counter.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::{Arc, Barrier};
use std::time::{Duration, Instant};

use snapcell_e2e::{bin, bin_dir, process_alive, snapcell_env, unique_instance};

const ROUNDS: usize = 20;
/// Status polls per round once the winner runs.
const POLLS: usize = 6;

/// A launcher of the race; killed (and its children with it) if the test
/// fails half-way.
struct Racer {
    child: Child,
    log: PathBuf,
    exit: Option<ExitStatus>,
}

impl Racer {
    fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    fn stderr(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    fn try_exit(&mut self) -> Option<ExitStatus> {
        if self.exit.is_none() {
            self.exit = self.child.try_wait().expect("try_wait");
        }
        self.exit
    }
}

impl Drop for Racer {
    fn drop(&mut self) {
        if self.try_exit().is_none() {
            // SAFETY: plain syscall.
            unsafe { libc::kill(self.pid(), libc::SIGTERM) };
            let t = Instant::now();
            while t.elapsed() < Duration::from_secs(5) && self.try_exit().is_none() {
                std::thread::sleep(Duration::from_millis(20));
            }
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Spawns two launchers of `instance` from two threads released together.
fn race(run: &Path, logs: &Path, instance: &str, round: usize) -> (Racer, Racer) {
    let barrier = Arc::new(Barrier::new(2));
    let spawn = |side: &'static str| {
        let barrier = barrier.clone();
        let log = logs.join(format!("round{round}-{side}.log"));
        let run = run.to_path_buf();
        let instance = instance.to_string();
        std::thread::spawn(move || {
            let mut cmd = Command::new(bin("snapcell"));
            cmd.args(["up", "--headless", "--instance", &instance])
                .env("SNAPCELL_BIN_DIR", bin_dir())
                .env(runtime::cell_dir::RUN_DIR_ENV, &run)
                .stdin(Stdio::null())
                .stdout(Stdio::null())
                .stderr(std::fs::File::create(&log).unwrap());
            barrier.wait();
            let child = cmd.spawn().expect("spawn snapcell up");
            Racer {
                child,
                log,
                exit: None,
            }
        })
    };
    let (a, b) = (spawn("a"), spawn("b"));
    (a.join().unwrap(), b.join().unwrap())
}

fn status_json(run: &Path, instance: &str) -> Option<serde_json::Value> {
    let (code, out, _) = snapcell_env(
        &["status", "--instance", instance, "--json"],
        None,
        &[(runtime::cell_dir::RUN_DIR_ENV, run.as_os_str())],
    );
    (code == 0).then(|| serde_json::from_str(&out).expect("status --json is JSON"))
}

fn shm_files(instance: &str) -> Vec<String> {
    let prefix = shared_types::services::file_prefix(instance);
    let mut v: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok()?.file_name().into_string().ok())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    v.sort();
    v
}

/// Removes the instance's files in /dev/shm when the test ends, passed or
/// not (iceoryx2 keeps its per-prefix node counter by design).
struct ShmGuard(String);

impl Drop for ShmGuard {
    fn drop(&mut self) {
        for f in shm_files(&self.0) {
            let _ = std::fs::remove_file(Path::new("/dev/shm").join(f));
        }
    }
}

#[test]
fn two_racing_launchers_one_runs() {
    let base = tempfile::tempdir().unwrap();
    let run = base.path().join("run");
    let logs = base.path().join("logs");
    std::fs::create_dir(&logs).unwrap();
    let inst = unique_instance("race");
    let _shm = ShmGuard(inst.clone());
    let mut winners = Vec::new();
    let mut seqs_seen = 0;
    for round in 0..ROUNDS {
        let (a, b) = race(&run, &logs, &inst, round);
        let mut racers = [a, b];
        // The loser gives up at once; the winner runs on.
        let t = Instant::now();
        let loser = loop {
            let done: Vec<usize> = (0..2).filter(|&i| racers[i].try_exit().is_some()).collect();
            if let [i] = done[..] {
                break i;
            }
            assert!(
                done.is_empty(),
                "round {round}: both launchers ended: {:?} / {:?}\n{}\n{}",
                racers[0].exit,
                racers[1].exit,
                racers[0].stderr(),
                racers[1].stderr()
            );
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "round {round}: neither launcher gave up within 10 s (two cells run?)\n{}\n{}",
                racers[0].stderr(),
                racers[1].stderr()
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        let winner = 1 - loser;
        let wpid = racers[winner].pid();
        let code = racers[loser].exit.unwrap().code();
        let err = racers[loser].stderr();
        assert_eq!(code, Some(2), "round {round}: the loser exits 2:\n{err}");
        assert!(
            err.contains(&format!("instance '{inst}' is already running"))
                && err.contains(&format!("pid {wpid}")),
            "round {round}: the loser names the instance and the holder pid {wpid}:\n{err}"
        );
        assert!(
            !err.contains("running ("),
            "round {round}: the loser started nothing:\n{err}"
        );

        // The winner runs: its status answers, always from its own pid,
        // with a strictly rising seq.
        let t = Instant::now();
        let mut last: Option<u64> = None;
        let mut polls = 0;
        let mut pids = Vec::new();
        while polls < POLLS {
            assert!(
                racers[winner].try_exit().is_none(),
                "round {round}: the winner ended: {:?}\n{}",
                racers[winner].exit,
                racers[winner].stderr()
            );
            assert!(
                t.elapsed() < Duration::from_secs(30),
                "round {round}: the winner did not run within 30 s\n{}",
                racers[winner].stderr()
            );
            let Some(j) = status_json(&run, &inst) else {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            };
            assert_eq!(j["launcher_pid"], wpid, "round {round}: answered by {j}");
            let seq = j["seq"].as_u64().expect("seq");
            if let Some(prev) = last {
                assert!(seq > prev, "round {round}: seq {seq} after {prev}");
            }
            last = Some(seq);
            seqs_seen += 1;
            let running = j["mode"] == "running"
                && j["processes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .all(|p| p["state"] == "running");
            if running {
                polls += 1;
                pids = j["processes"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| p["pid"].as_i64().unwrap() as i32)
                    .collect();
            }
        }
        assert_eq!(pids.len(), 5);

        let (code, _, err) = snapcell_env(
            &["ctl", "--instance", &inst, "stop"],
            None,
            &[(runtime::cell_dir::RUN_DIR_ENV, run.as_os_str())],
        );
        assert_eq!(code, 0, "round {round}: stop: {err}");
        let t = Instant::now();
        while racers[winner].try_exit().is_none() {
            assert!(
                t.elapsed() < Duration::from_secs(20),
                "round {round}: the winner did not stop\n{}",
                racers[winner].stderr()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(
            racers[winner].exit.unwrap().success(),
            "round {round}: {:?}\n{}",
            racers[winner].exit,
            racers[winner].stderr()
        );
        // Clean: no process of the round left, no shared memory of the
        // instance but the persistent node counter.
        for pid in pids {
            assert!(
                !process_alive(pid),
                "round {round}: pid {pid} outlived the cell"
            );
        }
        let left: Vec<String> = shm_files(&inst)
            .into_iter()
            .filter(|f| !f.ends_with(".global_mgmt"))
            .collect();
        assert_eq!(
            left,
            Vec::<String>::new(),
            "round {round}: left in /dev/shm"
        );
        assert!(
            status_json(&run, &inst).is_none(),
            "round {round}: a status answers after the stop"
        );
        println!(
            "round {round}: launcher pid {wpid} ran (seq up to {}), pid {} exited 2",
            last.unwrap(),
            racers[loser].pid()
        );
        winners.push(wpid);
    }
    // Every round had its own launcher.
    let mut unique = winners.clone();
    unique.sort();
    unique.dedup();
    assert_eq!(unique.len(), ROUNDS);
    println!("{ROUNDS} rounds, {seqs_seen} status answers, each round's seq strictly rising");
}
