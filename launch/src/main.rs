//! `snapcell`: run, inspect and command a cell. This is the dispatch; the
//! command line is in [`cli`], each command group in its own module.

mod bench_cmd;
mod cli;
mod client;
mod config_cmd;
mod dataset_cmd;
mod dmp_cmd;
mod egm_cmd;
mod from_run;
mod host_cmd;
mod label;
mod process_cmd;
mod recording;
mod sim_cmd;
mod train_cmd;
mod up;

use std::process::ExitCode;

use clap::Parser;

use cli::{Cli, Cmd, ConfigCmd, DatasetCmd};
use config_cmd::Source;

/// The allocator of every process of the cell (they all run this
/// executable): the system's, counting what the 250 Hz thread allocates
/// after its start-up (`runtime::path_memory`; the heartbeats report it).
#[global_allocator]
static ALLOC: runtime::path_memory::CountingAlloc = runtime::path_memory::CountingAlloc;

/// Exit status of usage and config errors.
const EXIT_USAGE: u8 = runtime::process::EXIT_USAGE;

fn main() -> ExitCode {
    runtime::process::init_tracing();
    let code = run(Cli::parse().command);
    // The log lines still queued go out now, if the output takes them in time.
    runtime::log_output::flush(runtime::log_output::EXIT_FLUSH);
    code
}

fn run(command: Cmd) -> ExitCode {
    match command {
        Cmd::Up(args) => up::run(args),
        Cmd::Sim(args) => sim_cmd::run(args),
        Cmd::Bench(args) => bench_cmd::run(args),
        Cmd::BenchPong {
            service,
            busy,
            hop_trace,
        } => bench_cmd::pong(&service, busy, hop_trace),
        Cmd::BenchWakePong { fd } => bench_cmd::wake_pong(fd),
        Cmd::Train(args) => train_cmd::run(args),
        Cmd::Dataset {
            cmd: DatasetCmd::FromMcap(args),
        } => dataset_cmd::run(&args),
        Cmd::Label(args) => label::run(&args),
        Cmd::Dmp { cmd } => dmp_cmd::run(cmd),
        Cmd::EgmRobot(args) => egm_cmd::run(args),
        Cmd::Check {
            config,
            host: false,
        } => config_cmd::check(&Source::from_arg(config)),
        Cmd::Check { config, host: true } => host_cmd::run(&Source::from_arg(config)),
        Cmd::Config {
            what: ConfigCmd::Default,
        } => config_cmd::print_default(),
        Cmd::Console { instance } => client::console(&instance),
        Cmd::Status { instance, json } => client::status(&instance, json),
        Cmd::Swap {
            instance,
            model,
            timeout,
        } => client::swap(&instance, &model, timeout),
        Cmd::Ctl { instance, words } => client::ctl_words(&instance, words),
        Cmd::Process { role, args: _ } => process_cmd::run(role),
    }
}

/// Reports a usage or config error: exit status 2.
fn usage(message: &str) -> ExitCode {
    eprintln!("snapcell: error: {message}");
    ExitCode::from(EXIT_USAGE)
}

/// Reports a failure: exit status 1.
fn fail(message: &str) -> ExitCode {
    eprintln!("snapcell: error: {message}");
    ExitCode::from(1)
}
