//! The controller process: see [`controller::program`].

fn main() -> std::process::ExitCode {
    controller::program::main()
}
