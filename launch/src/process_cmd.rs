//! `snapcell process ROLE [ARGS...]`: one executable for the whole cell.
//! The launcher starts a process whose config section names no `binary`
//! as `snapcell process ROLE --name NAME ...`; the role's program then runs
//! in that process and reads its own arguments from the command line,
//! skipping `process ROLE` ([`runtime::process::ProcessArgs::from_argv`]).

use std::process::ExitCode;

use runtime::config::Role;

/// Runs the built-in program of `role` in this process.
pub fn run(role: Role) -> ExitCode {
    debug_assert_eq!(
        std::env::args().nth(1).as_deref(),
        Some(runtime::process::BUILTIN_SUBCOMMAND)
    );
    match role {
        Role::RobotIo => robot_io::program::main(),
        Role::Dmp => dmp_process::program::main(),
        Role::Controller => controller::program::main(),
        Role::Classifier => classifier::program::main(),
        Role::Logger => logger::program::main(),
        Role::Foxglove => foxglove_bridge::program::main(),
        // The argument parser admits only roles with a built-in program.
        Role::Custom => crate::usage("the custom role has no built-in program"),
    }
}

#[cfg(test)]
mod tests {
    use clap::Parser;
    use runtime::config::Role;

    use crate::cli::{Cli, Cmd};

    /// The launcher names a role as the config does (`Role::as_str`): every
    /// built-in role is accepted so, with the program's arguments after it.
    #[test]
    fn every_built_in_role_is_accepted_by_its_config_name() {
        for role in Role::BUILT_IN {
            let argv = [
                "snapcell",
                "process",
                role.as_str(),
                "--name",
                "x",
                "--help",
            ];
            let cli = Cli::try_parse_from(argv).unwrap();
            let Cmd::Process { role: parsed, args } = cli.command else {
                panic!("not the process subcommand");
            };
            assert_eq!(parsed, role);
            assert_eq!(args, ["--name", "x", "--help"]);
        }
        assert!(Cli::try_parse_from(["snapcell", "process", Role::Custom.as_str()]).is_err());
    }
}
