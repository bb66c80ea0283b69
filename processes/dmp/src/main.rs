//! The dmp process: see [`dmp_process::program`].

fn main() -> std::process::ExitCode {
    dmp_process::program::main()
}
