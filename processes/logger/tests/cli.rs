//! The logger binary refuses bad usage with exit status 2 and a message.

runtime::process_cli_tests!(env!("CARGO_BIN_EXE_snapcell-logger"));
