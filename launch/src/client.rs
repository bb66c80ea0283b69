//! The commands that talk to a running cell: `console`, `status`, `ctl`,
//! `swap`.

use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

use shared_types::SwapOutcome;

use crate::EXIT_USAGE;

/// `snapcell console`: the terminal UI of a running cell.
pub fn console(instance: &str) -> ExitCode {
    if let Err(m) = shared_types::services::validate_instance(instance) {
        return crate::usage(&format!("--instance: {m}"));
    }
    match console::tui::run(instance) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("snapcell console: error: {e}");
            ExitCode::from(1)
        }
    }
}

/// `snapcell status`: the processes of a running cell, as a table or JSON.
pub fn status(instance: &str, json: bool) -> ExitCode {
    ctl(instance, "status", |resp| {
        if json {
            println!("{}", console::render_json(&resp.cell));
        } else {
            print!("{}", console::render_table(&resp.cell));
        }
    })
}

/// `snapcell ctl WORDS...`: one command on the command channel; a file it
/// names is sent as an absolute path (it names a place on the client's side);
/// a library entry's name (`dmp run NAME`: no '/', not ending in .json) is
/// sent as it is, for the cell's library.
pub fn ctl_words(instance: &str, mut words: Vec<String>) -> ExitCode {
    if words.len() == 3
        && match (words[0].as_str(), words[1].as_str()) {
            ("dmp", "run") => supervisor::checks::names_a_file(&words[2]),
            ("swap", _) => true,
            _ => false,
        }
        && let Ok(abs) = std::path::absolute(&words[2])
    {
        words[2] = abs.display().to_string();
    }
    // `demo start NAME --hand FILE`: the hand file is the client's too.
    if words.len() > 2 && words[0] == "demo" && words[1] == "start" {
        for i in 2..words.len() - 1 {
            if words[i] == "--hand"
                && let Ok(abs) = std::path::absolute(&words[i + 1])
            {
                words[i + 1] = abs.display().to_string();
            }
        }
    }
    ctl(instance, &words.join(" "), |resp| {
        println!("{}", resp.message);
    })
}

/// `snapcell swap`: asks for the swap, then watches the classifier until
/// the new generation runs (its heartbeat says so) or the swap failed.
pub fn swap(instance: &str, model: &Path, timeout: Duration) -> ExitCode {
    if let Err(m) = shared_types::services::validate_instance(instance) {
        return crate::usage(&format!("--instance: {m}"));
    }
    let abs = std::path::absolute(model).unwrap_or_else(|_| model.to_path_buf());
    let console = match console::Console::connect(instance) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("snapcell: error: {e}");
            return ExitCode::from(1);
        }
    };
    let line = format!("swap classifier {}", abs.display());
    let generation = match console.call(&line) {
        Ok(r) if r.ok != 0 && r.generation > 0 => {
            println!("{}", r.message);
            r.generation
        }
        Ok(r) if r.ok != 0 => {
            eprintln!("snapcell: error: the cell's answer names no generation");
            return ExitCode::from(1);
        }
        Ok(r) => {
            eprintln!("snapcell: the cell refused the swap: {}", r.message);
            return ExitCode::from(EXIT_USAGE);
        }
        Err(e) => {
            eprintln!("snapcell: error: {e}");
            return ExitCode::from(1);
        }
    };
    // The cell's status says how the last swap stands (typed fields).
    let t = std::time::Instant::now();
    while t.elapsed() < timeout {
        std::thread::sleep(Duration::from_millis(50));
        let Ok(r) = console.call("status") else {
            continue;
        };
        let cell = &r.cell;
        let swap = &cell.last_swap;
        if swap.generation != generation {
            continue;
        }
        match swap.swap_outcome() {
            Some(SwapOutcome::TookOver) => {
                let detail = cell
                    .processes()
                    .iter()
                    .find(|p| p.name.as_str() == swap.process.as_str())
                    .map(|p| format!("pid {}: {}", p.pid, p.detail.as_str()))
                    .unwrap_or_default();
                println!("generation {generation} runs ({detail})");
                return ExitCode::SUCCESS;
            }
            Some(SwapOutcome::Failed) => {
                eprintln!(
                    "snapcell: error: the swap failed: generation {generation} failed: {}; the old generation runs on",
                    swap.reason.as_str()
                );
                return ExitCode::from(1);
            }
            _ => {}
        }
    }
    eprintln!(
        "snapcell: error: generation {generation} did not take over within {:.0} s (see `snapcell status` and the launcher's log)",
        timeout.as_secs_f64()
    );
    ExitCode::from(1)
}

/// The longest command line a request carries (bytes).
const MAX_LINE: usize = 256;

/// Sends `line` to the cell `instance` and `show`s an accepted answer; a
/// refusal (or a cell directory that cannot be trusted) exits 2, a cell
/// that cannot be reached 1.
fn ctl(instance: &str, line: &str, show: impl FnOnce(&shared_types::CommandResponse)) -> ExitCode {
    if let Err(m) = shared_types::services::validate_instance(instance) {
        return crate::usage(&format!("--instance: {m}"));
    }
    // The request holds 256 bytes; a longer line would arrive cut.
    if line.len() > MAX_LINE {
        return crate::usage(&format!(
            "the command is {} bytes long, out of range 1..={MAX_LINE} bytes",
            line.len()
        ));
    }
    let result = console::Console::connect(instance).and_then(|c| c.call(line));
    match result {
        Ok(resp) if resp.ok != 0 => {
            show(&resp);
            ExitCode::SUCCESS
        }
        Ok(resp) => {
            eprintln!("snapcell: the cell refused '{line}': {}", resp.message);
            ExitCode::from(EXIT_USAGE)
        }
        Err(e @ runtime::IpcError::RunDir(_)) => crate::usage(&e.to_string()),
        Err(e) => crate::fail(&e.to_string()),
    }
}
