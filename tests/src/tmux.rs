//! A real terminal for the tests of terminal programs (the console, the
//! labelling tool): a tmux server of the test's own, driven by send-keys and
//! read by capture-pane.

use std::process::Command;
use std::time::{Duration, Instant};

/// A tmux server of this test alone, killed when dropped.
pub struct Tmux {
    socket: String,
    session: String,
}

impl Tmux {
    /// Starts `program` in a 160×40 terminal of a tmux server named for `tag`.
    pub fn new(tag: &str, program: &str) -> Self {
        let t = Tmux {
            socket: format!("snapcell-{tag}"),
            session: "console".into(),
        };
        let ok = t
            .cmd(&[
                "new-session",
                "-d",
                "-s",
                &t.session,
                "-x",
                "160",
                "-y",
                "40",
                program,
            ])
            .status()
            .expect("tmux runs (install it: apt-get install tmux)")
            .success();
        assert!(ok, "tmux new-session");
        t
    }

    /// A tmux command on this server.
    pub fn cmd(&self, args: &[&str]) -> Command {
        let mut c = Command::new("tmux");
        c.args(["-L", &self.socket]).args(args);
        c
    }

    /// What the terminal shows now.
    pub fn screen(&self) -> String {
        let out = self
            .cmd(&["capture-pane", "-p", "-t", &self.session])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    }

    /// Types `keys` (tmux send-keys names: "Enter", "Left", "q").
    pub fn keys(&self, keys: &[&str]) {
        let mut args = vec!["send-keys", "-t", self.session.as_str()];
        args.extend_from_slice(keys);
        assert!(self.cmd(&args).status().unwrap().success());
    }

    /// Waits until the screen shows every one of `what` (at most 15 s).
    pub fn wait_for(&self, what: &[&str]) -> String {
        self.wait_for_within(what, Duration::from_secs(15))
    }

    /// Waits until the screen shows every one of `what`, at most `limit`.
    pub fn wait_for_within(&self, what: &[&str], limit: Duration) -> String {
        let t = Instant::now();
        loop {
            let s = self.screen();
            if what.iter().all(|w| s.contains(w)) {
                return s;
            }
            assert!(
                t.elapsed() < limit,
                "the terminal never showed {what:?}:\n{s}"
            );
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// The pid of the program in the terminal.
    pub fn pid(&self) -> i32 {
        let out = self
            .cmd(&["display-message", "-p", "-t", &self.session, "#{pane_pid}"])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout)
            .trim()
            .parse()
            .expect("tmux names the pane's pid")
    }

    /// Whether the program still runs in its terminal.
    pub fn alive(&self) -> bool {
        self.cmd(&["has-session", "-t", &self.session])
            .stderr(std::process::Stdio::null())
            .status()
            .unwrap()
            .success()
    }
}

impl Drop for Tmux {
    fn drop(&mut self) {
        let _ = self
            .cmd(&["kill-server"])
            .stderr(std::process::Stdio::null())
            .status();
    }
}
