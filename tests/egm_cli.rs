//! `snapcell egm-robot` from the command line: bad arguments exit 2 naming
//! what is wrong; a run sends one `EgmRobot` per 4 ms to the sensor
//! address, with the scheduled faults, and prints its counters. No cell.

use std::net::UdpSocket;
use std::time::Duration;

use snapcell_e2e::snapcell;

#[test]
fn bad_arguments_exit_2_naming_the_problem() {
    let cases: [(&[&str], &str); 6] = [
        (
            &["--joints", "2", "--start", "1,2,3"],
            "--start needs 2 finite values",
        ),
        (
            &["--faults", "explode@1s"],
            "--faults: fault 'explode@1s': unknown kind 'explode'",
        ),
        (
            &["--faults", "dup=11@1s"],
            "copies '11' must be a whole number 1..=10",
        ),
        (&["--joints", "9"], "9 is not in 1..=7"),
        (&["--servo-delay", "40"], "40 is not in 0..=32"),
        (
            &["--faults-file", "/nonexistent/faults.toml"],
            "--faults-file /nonexistent/faults.toml",
        ),
    ];
    for (args, want) in cases {
        let mut all = vec!["egm-robot", "--sensor", "127.0.0.1:6510"];
        all.extend_from_slice(args);
        let (code, _, err) = snapcell(&all, None);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
    let (code, _, err) = snapcell(&["egm-robot", "--sensor", "robot.local"], None);
    assert_eq!(code, 2);
    assert!(err.contains("--sensor"), "{err}");
}

#[test]
fn a_run_sends_every_4ms_with_its_faults_and_reports_them() {
    let sensor = UdpSocket::bind("127.0.0.1:0").unwrap();
    sensor
        .set_read_timeout(Some(Duration::from_millis(500)))
        .unwrap();
    let addr = sensor.local_addr().unwrap().to_string();
    let counter = std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        let mut n = 0;
        let mut foreign = 0;
        let mut from = None;
        while let Ok((_, a)) = sensor.recv_from(&mut buf) {
            match from {
                None => {
                    from = Some(a);
                    n += 1
                }
                Some(f) if f == a => n += 1,
                Some(_) => foreign += 1,
            }
        }
        (n, foreign)
    });
    // no answers: the 200 ms timeout ends EGM; 250 cycles, 5 dropped, 1 foreign copy
    let (code, out, err) = snapcell(
        &[
            "egm-robot",
            "--sensor",
            &addr,
            "--bind",
            "127.0.0.1:0",
            "--joints",
            "6",
            "--duration",
            "1s",
            "--comm-timeout",
            "200ms",
            "--faults",
            "drop@#10+5, foreign@#100",
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    let (n, foreign) = counter.join().unwrap();
    assert_eq!((n, foreign), (245, 1), "{out}");
    assert!(out.contains("egm-robot: 250 cycles, sent 246,"), "{out}");
    assert!(
        out.contains("dropped 5,") && out.contains("foreign 1,"),
        "{out}"
    );
    assert!(
        out.contains("comm timeouts 1,") && out.contains("EGM error"),
        "{out}"
    );
    assert!(err.contains("EGM communication timeout"), "{err}");
}
