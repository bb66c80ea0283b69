//! `cargo xtask test [ARGS...]`: the README's test command. Checks for
//! what the suite needs beyond Rust and installs what is missing, one line
//! per thing checked:
//!
//! - cargo-nextest, the test runner (`cargo install cargo-nextest --locked`);
//! - Python's `mcap` 1.6.0, the independent reader of the logger's MCAP
//!   files (`python3 -m pip install mcap==1.6.0`, with
//!   `--break-system-packages` where pip refuses an externally managed
//!   environment);
//! - Python's `websockets` 15.0.1, with which a test speaks the Foxglove
//!   WebSocket protocol to the cell's Foxglove bridge (installed the same
//!   way);
//! - tmux, in which a test drives the terminal console (`apt-get install -y
//!   tmux` as root; otherwise it names the package to install).
//!
//! Then it runs `cargo nextest run --workspace --release ARGS...` and exits
//! with its status. std only, so that it builds in seconds on a fresh machine.

use std::process::{Command, ExitCode, Output, Stdio};

/// The version of Python's `mcap` the recording tests are written against.
const MCAP: &str = "1.6.0";

/// The version of Python's `websockets` the Foxglove bridge's test client
/// (`tests/foxglove_client.py`) is written against.
const WEBSOCKETS: &str = "15.0.1";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match args.first().map(String::as_str) {
        Some("test") => test(&args[1..]),
        Some("deps") => match prerequisites() {
            Ok(()) => ExitCode::SUCCESS,
            Err(code) => code,
        },
        _ => {
            eprintln!(
                "usage: cargo xtask test [ARGS...] | cargo xtask deps\n  test: installs what the tests need, then runs `cargo nextest run --workspace --release ARGS...`\n  deps: only installs what the tests need"
            );
            ExitCode::from(2)
        }
    }
}

/// A prerequisite could not be had: what to do about it.
type Missing = String;

/// Checks one prerequisite, installing it if it can: its version and
/// whether it was there or installed.
type Check = fn() -> Result<String, Missing>;

fn test(extra: &[String]) -> ExitCode {
    if let Err(code) = prerequisites() {
        return code;
    }
    run_tests(extra)
}

/// Checks (and installs what it can of) what the suite needs beyond Rust:
/// `cargo xtask deps` alone, as `.ci/run` calls it before the test command.
fn prerequisites() -> Result<(), ExitCode> {
    let checks: [(&str, Check); 4] = [
        ("cargo-nextest", nextest),
        ("python mcap", mcap),
        ("python websockets", websockets),
        ("tmux", tmux),
    ];
    let mut missing = 0;
    for (what, check) in checks {
        match check() {
            Ok(state) => println!("xtask: {what}: {state}"),
            Err(why) => {
                println!("xtask: {what}: MISSING: {why}");
                missing += 1;
            }
        }
    }
    if missing > 0 {
        eprintln!("xtask: {missing} prerequisite(s) missing (above); not running the tests");
        return Err(ExitCode::from(1));
    }
    Ok(())
}

fn run_tests(extra: &[String]) -> ExitCode {
    println!(
        "xtask: running cargo nextest run --workspace --release {}",
        extra.join(" ")
    );
    let status = Command::new(cargo())
        .args(["nextest", "run", "--workspace", "--release"])
        .args(extra)
        .status();
    match status {
        Ok(s) => ExitCode::from(s.code().map_or(1, |c| c.clamp(0, 255) as u8)),
        Err(e) => {
            eprintln!("xtask: cannot run cargo: {e}");
            ExitCode::from(1)
        }
    }
}

/// The cargo that runs this (`$CARGO`), else `cargo` on the PATH.
fn cargo() -> String {
    std::env::var("CARGO").unwrap_or_else(|_| "cargo".into())
}

/// Runs `program args`, capturing its output; `None` if it cannot start.
fn run(program: &str, args: &[&str]) -> Option<Output> {
    Command::new(program)
        .args(args)
        .stdin(Stdio::null())
        .output()
        .ok()
}

/// The first line of a successful command's stdout.
fn first_line(out: &Output) -> String {
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .next()
        .unwrap_or("")
        .trim()
        .to_string()
}

fn nextest() -> Result<String, Missing> {
    let version = || {
        run(&cargo(), &["nextest", "--version"])
            .filter(|o| o.status.success())
            .map(|o| first_line(&o))
    };
    if let Some(v) = version() {
        return Ok(format!("{v}, ok"));
    }
    println!("xtask: cargo-nextest: missing; running cargo install cargo-nextest --locked");
    let installed = Command::new(cargo())
        .args(["install", "cargo-nextest", "--locked"])
        .status()
        .is_ok_and(|s| s.success());
    match version() {
        Some(v) if installed => Ok(format!("{v}, installed")),
        _ => Err("`cargo install cargo-nextest --locked` failed (see above)".into()),
    }
}

fn mcap() -> Result<String, Missing> {
    python_package("mcap", MCAP)
}

fn websockets() -> Result<String, Missing> {
    python_package("websockets", WEBSOCKETS)
}

/// Python's package `name` at `want`: there, or installed with pip
/// (retried with `--break-system-packages` where pip refuses an externally
/// managed environment).
fn python_package(name: &str, want: &str) -> Result<String, Missing> {
    let probe = format!("import importlib.metadata as m; print(m.version('{name}'))");
    let version = || {
        run("python3", &["-c", &probe])
            .filter(|o| o.status.success())
            .map(|o| first_line(&o))
    };
    if run("python3", &["--version"]).is_none() {
        return Err("no python3: install Python 3 with pip (Debian: apt-get install -y python3 python3-pip)".into());
    }
    match version() {
        Some(v) if v == want => return Ok(format!("{v}, ok")),
        Some(v) => {
            println!("xtask: python {name}: {v} installed, the tests need {want}; installing")
        }
        None => {
            println!("xtask: python {name}: missing; running python3 -m pip install {name}=={want}")
        }
    }
    let spec = format!("{name}=={want}");
    let pip = |extra: &[&str]| {
        let mut args = vec!["-m", "pip", "install", "--quiet", &spec];
        args.extend_from_slice(extra);
        run("python3", &args)
    };
    let mut out = pip(&[]);
    let refused = out.as_ref().is_some_and(|o| {
        !o.status.success() && String::from_utf8_lossy(&o.stderr).contains("externally-managed")
    });
    if refused {
        println!(
            "xtask: python {name}: pip refuses an externally managed environment; retrying with --break-system-packages"
        );
        out = pip(&["--break-system-packages"]);
    }
    let how = if refused {
        format!("python3 -m pip install --break-system-packages {spec}")
    } else {
        format!("python3 -m pip install {spec}")
    };
    match (out, version()) {
        (Some(o), Some(v)) if o.status.success() && v == want => Ok(format!("{v}, installed")),
        (Some(o), _) => Err(format!(
            "`{how}` failed: {}; run it yourself (or in a virtualenv whose python3 is first on PATH)",
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        (None, _) => Err(format!("cannot run python3; run `{how}`")),
    }
}

fn tmux() -> Result<String, Missing> {
    let version = || {
        run("tmux", &["-V"])
            .filter(|o| o.status.success())
            .map(|o| first_line(&o))
    };
    if let Some(v) = version() {
        return Ok(format!("{v}, ok"));
    }
    if !is_root() {
        return Err(
            "install the package tmux (Debian/Ubuntu: sudo apt-get install -y tmux), then run this again".into(),
        );
    }
    println!("xtask: tmux: missing; running apt-get install -y tmux");
    let apt = |args: &[&str]| {
        Command::new("apt-get")
            .args(args)
            .env("DEBIAN_FRONTEND", "noninteractive")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .status()
            .is_ok_and(|s| s.success())
    };
    // A fresh machine's package lists may be empty: update once if need be.
    if !apt(&["install", "-y", "-qq", "tmux"]) {
        apt(&["update", "-qq"]);
        apt(&["install", "-y", "-qq", "tmux"]);
    }
    version().map(|v| format!("{v}, installed")).ok_or_else(|| {
        "`apt-get install -y tmux` failed (see above); install the package tmux".into()
    })
}

/// Whether this runs as root (effective uid 0), from /proc/self/status.
fn is_root() -> bool {
    std::fs::read_to_string("/proc/self/status").is_ok_and(|s| {
        s.lines()
            .find_map(|l| l.strip_prefix("Uid:"))
            .and_then(|ids| ids.split_whitespace().nth(1))
            == Some("0")
    })
}
