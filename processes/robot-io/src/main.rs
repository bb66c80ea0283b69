//! The robot-io process: see [`robot_io::program`].

fn main() -> std::process::ExitCode {
    robot_io::program::main()
}
