//! The classifier process: see [`classifier::program`].

fn main() -> std::process::ExitCode {
    classifier::program::main()
}
