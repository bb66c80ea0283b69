//! The robot-io binary refuses bad usage with exit status 2 and a message.

runtime::process_cli_tests!(env!("CARGO_BIN_EXE_snapcell-robot-io"));

/// The EGM backend on an address this machine does not have (TEST-NET-1)
/// cannot listen: robot-io refuses to start, exit status 2, naming the key
/// and the address.
#[test]
fn an_egm_backend_that_cannot_listen_is_refused_with_exit_status_2() {
    let dir = std::env::temp_dir().join(format!("robot-io-egm-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("egm.toml");
    let instance = format!("robot-io-egm-{}", std::process::id());
    std::fs::write(
        &config,
        format!(
            "[cell]\ninstance = \"{instance}\"\n[robot]\nbackend = \"egm\"\njoints = 2\nmax_velocity = [1.0]\nmax_acceleration = [10.0]\n[robot.egm]\naddress = \"192.0.2.1\"\nport = 6510\n[processes.robot-io]\nrole = \"robot-io\"\n"
        ),
    )
    .unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_snapcell-robot-io"))
        .arg("--config")
        .arg(&config)
        .env_remove("SNAPCELL_CONFIG_TOML")
        .output()
        .unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
    // The refused process's node leaves its management file: removed.
    for e in std::fs::read_dir("/dev/shm")
        .into_iter()
        .flatten()
        .flatten()
    {
        if e.file_name().to_string_lossy().contains(&instance) {
            let _ = std::fs::remove_file(e.path());
        }
    }
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("config key 'robot.egm': cannot listen for EGM on 192.0.2.1:6510"),
        "{err}"
    );
}
