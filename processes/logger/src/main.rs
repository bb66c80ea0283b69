//! The logger process: see [`logger::program`].

fn main() -> std::process::ExitCode {
    logger::program::main()
}
