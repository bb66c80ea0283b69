//! Test helpers for process binaries written with the SDK.

/// Defines the tests every process binary must pass: an unknown option and
/// a missing config file are usage errors (exit status 2) with a message
/// naming them. Use it in the process crate's `tests/cli.rs`:
///
/// ```ignore
/// runtime::process_cli_tests!(env!("CARGO_BIN_EXE_snapcell-robot-io"));
/// ```
#[macro_export]
macro_rules! process_cli_tests {
    ($bin:expr) => {
        #[test]
        fn unknown_option_is_a_usage_error() {
            let out = std::process::Command::new($bin)
                .arg("--frobnicate")
                .output()
                .unwrap();
            assert_eq!(out.status.code(), Some(2));
            assert!(String::from_utf8_lossy(&out.stderr).contains("unknown option '--frobnicate'"));
        }

        #[test]
        fn a_missing_config_names_the_file() {
            let out = std::process::Command::new($bin)
                .args(["--config", "/nonexistent/cell.toml"])
                .env_remove("SNAPCELL_CONFIG_TOML")
                .output()
                .unwrap();
            assert_eq!(out.status.code(), Some(2));
            let err = String::from_utf8_lossy(&out.stderr);
            assert!(
                err.contains("/nonexistent/cell.toml") && err.contains("cannot read"),
                "{err}"
            );
        }
    };
}
