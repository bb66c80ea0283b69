//! `snapcell process ROLE [ARGS...]`: one executable for the whole cell.
//! The launcher starts a process whose config section names no `binary`
//! as `snapcell process ROLE --name NAME ...`; the role's program then runs
//! in that process and reads its own arguments from the command line,
//! skipping `process ROLE` ([`runtime::process::ProcessArgs::from_argv`]).

use std::process::ExitCode;

use crate::cli::BuiltinRole;

/// Runs the built-in program of `role` in this process.
pub fn run(role: BuiltinRole) -> ExitCode {
    debug_assert_eq!(
        std::env::args().nth(1).as_deref(),
        Some(runtime::process::BUILTIN_SUBCOMMAND)
    );
    match role {
        BuiltinRole::RobotIo => robot_io::program::main(),
        BuiltinRole::Dmp => dmp_process::program::main(),
        BuiltinRole::Controller => controller::program::main(),
        BuiltinRole::Classifier => classifier::program::main(),
        BuiltinRole::Logger => logger::program::main(),
    }
}
