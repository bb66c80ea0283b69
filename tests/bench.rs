//! `snapcell bench` is a test too: a short run must give a complete and
//! consistent report. No assertion on absolute times.

use snapcell_e2e::*;

fn ordered(p: &serde_json::Value) -> bool {
    let f = |k: &str| p[k].as_f64().unwrap();
    f("p50") <= f("p99") && f("p99") <= f("p999") && f("p999") <= f("max")
}

#[test]
fn a_short_bench_gives_a_complete_consistent_report() {
    let dir = tempfile::tempdir().unwrap();
    let (json, svg) = (dir.path().join("bench.json"), dir.path().join("bench.svg"));
    let config = repo_file("config/cell.toml");
    let (code, out, err) = snapcell(
        &[
            "bench",
            "--config",
            config.to_str().unwrap(),
            "--duration",
            "2s",
            "--load",
            "none,classifier-stall",
            "--json",
            json.to_str().unwrap(),
            "--plot",
            svg.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("per hop over the raw hop") && out.contains("classifier-stall"),
        "{out}"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(
        r["machine"]["cpus"].as_u64().unwrap() as usize,
        std::thread::available_parallelism().unwrap().get()
    );
    assert_eq!(r["cycle_us"], 4000.0);
    let runs = r["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    assert_eq!(runs[0]["load"], "none");
    assert_eq!(runs[1]["load"], "classifier-stall");
    for run in runs {
        let rep = &run["report"];
        let cycles = rep["running_cycles"].as_u64().unwrap()
            + rep["overruns"]["skipped_ticks"].as_u64().unwrap();
        assert!((498..=502).contains(&cycles), "{cycles} cycles in 2 s");
        let e2e = &rep["state_to_command_us"];
        assert!(ordered(e2e));
        assert_latency_counted(
            e2e["count"].as_u64().unwrap(),
            rep["running_cycles"].as_u64().unwrap(),
            rep["misses"].as_u64().unwrap(),
            rep["cycles"].as_u64().unwrap(),
        );
        for hop in [
            "robot_io_to_dmp",
            "dmp_to_controller",
            "controller_to_robot_io",
        ] {
            let h = &rep["hops_us"][hop];
            assert!(ordered(h), "{hop}");
            assert_eq!(h["count"], e2e["count"], "{hop}");
            assert!(
                h["p50"].as_f64().unwrap() <= e2e["p50"].as_f64().unwrap(),
                "a hop is part of the path"
            );
        }
        let hist: u64 = run["histogram_us"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b[1].as_u64().unwrap())
            .sum();
        assert_eq!(
            hist,
            e2e["count"].as_u64().unwrap(),
            "the histogram holds every sample"
        );
        for p in rep["processes"].as_array().unwrap() {
            assert!(p["cpu_s"].as_f64().unwrap() > 0.0, "{}", p["name"]);
            assert!(
                p["scheduling"].as_str().unwrap().contains("CPUs"),
                "{}",
                p["name"]
            );
        }
    }
    assert_eq!(runs[0]["p99_change_percent"], 0.0);
    let base = runs[0]["report"]["state_to_command_us"]["p99"]
        .as_f64()
        .unwrap();
    let stalled = runs[1]["report"]["state_to_command_us"]["p99"]
        .as_f64()
        .unwrap();
    let change = runs[1]["p99_change_percent"].as_f64().unwrap();
    assert!((change - 100.0 * (stalled - base) / base).abs() < 1e-9);
    // the stall really happened
    let cls = runs[1]["report"]["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == "classifier")
        .unwrap();
    assert!(cls["unresponsive"].as_u64().unwrap() >= 1, "{cls}");

    // Without --hop-trace no stamp is taken: no segments anywhere.
    assert!(r.get("raw_hop_segments_us").is_none(), "{r}");
    assert!(
        runs.iter()
            .all(|x| x["report"].get("hop_segments_us").is_none())
    );
    assert!(!out.contains("first hop in segments"), "{out}");

    let raw = &r["raw_hop_us"];
    assert!(ordered(raw));
    assert_eq!(raw["count"], 500);
    assert!(raw["p50"].as_f64().unwrap() < r["raw_round_trip_us"]["p50"].as_f64().unwrap());
    let rawh: u64 = r["raw_histogram_us"]
        .as_array()
        .unwrap()
        .iter()
        .map(|b| b[1].as_u64().unwrap())
        .sum();
    assert_eq!(rawh, 500);
    assert!(ordered(&r["in_process_us"]));
    assert_eq!(r["in_process_us"]["count"], 500);

    // The limit rows: same run, same scheduling as the raw hop, every sample.
    let limit = &r["limit"];
    assert_eq!(limit["scheduling"], r["baseline_scheduling"]);
    for row in ["timer_wake_us", "event_wake_us", "event_round_trip_us"] {
        assert!(ordered(&limit[row]), "{row}");
        assert_eq!(limit[row]["count"], 500, "{row}");
    }
    assert!(
        limit["event_wake_us"]["p50"].as_f64().unwrap()
            <= limit["event_round_trip_us"]["p50"].as_f64().unwrap()
    );
    assert!(
        limit["event_primitive"]
            .as_str()
            .unwrap()
            .contains("AF_UNIX")
    );
    assert!(
        out.contains("limit (") && out.contains("hop over the limit"),
        "{out}"
    );
    // Each run's hops against the limit and the raw hop follow from the figures.
    for run in runs {
        let ex = run["hop_excess"].as_array().unwrap();
        assert_eq!(ex.len(), 3);
        for (e, hop) in ex.iter().zip([
            "robot_io_to_dmp",
            "dmp_to_controller",
            "controller_to_robot_io",
        ]) {
            let h = &run["report"]["hops_us"][hop];
            let f = |v: &serde_json::Value| v.as_f64().unwrap();
            assert_eq!(f(&e["p50_us"]), f(&h["p50"]), "{hop}");
            assert_eq!(f(&e["p99_us"]), f(&h["p99"]), "{hop}");
            let wake = &limit["event_wake_us"];
            assert!((f(&e["excess_p50_us"]) - (f(&h["p50"]) - f(&wake["p50"]))).abs() < 1e-9);
            assert!((f(&e["excess_p99_us"]) - (f(&h["p99"]) - f(&wake["p99"]))).abs() < 1e-9);
            assert!((f(&e["over_raw_p50"]) - f(&h["p50"]) / f(&raw["p50"])).abs() < 1e-9);
        }
    }

    // ratios and targets follow from the figures
    let first = &runs[0]["report"];
    let hop0 =
        first["hops_us"]["robot_io_to_dmp"]["p50"].as_f64().unwrap() / raw["p50"].as_f64().unwrap();
    assert!((r["ratios"]["hop_p50_over_raw"][0].as_f64().unwrap() - hop0).abs() < 1e-9);
    let share = 100.0 * first["state_to_command_us"]["p99"].as_f64().unwrap() / 4000.0;
    assert!(
        (r["ratios"]["e2e_p99_share_of_cycle_percent"]
            .as_f64()
            .unwrap()
            - share)
            .abs()
            < 1e-9
    );
    assert_eq!(r["targets"]["e2e_p99_under_5_percent"], share < 5.0);
    let max_hop = r["ratios"]["max_hop_p50_over_raw"].as_f64().unwrap();
    assert_eq!(r["targets"]["hop_under_1_5x_raw"], max_hop < 1.5);
    assert_eq!(
        r["targets"]["loads_p99_change_under_20_percent"],
        change < 20.0
    );
    let misses: u64 = runs
        .iter()
        .map(|x| x["report"]["misses"].as_u64().unwrap())
        .sum();
    assert_eq!(r["targets"]["zero_misses"], misses == 0);

    let svg = std::fs::read_to_string(&svg).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("raw iceoryx2 hop"));

    let (code, _, err) = snapcell(&["bench", "--load", "tornado"], None);
    assert_eq!(code, 2);
    assert!(err.contains("unknown load 'tornado'"), "{err}");
}

/// `--hop-trace`: the first hop and the raw hop in the same six segments,
/// and the cell's add up to its hop.
#[test]
fn a_traced_bench_cuts_the_first_hop_and_the_raw_hop_into_segments() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let (code, out, err) = snapcell(
        &[
            "bench",
            "--duration",
            "2s",
            "--hop-trace",
            "--json",
            json.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("first hop in segments"), "{out}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let names = ["publish", "notify", "to_wait", "wake", "clear", "take"];
    let f = |v: &serde_json::Value| v.as_f64().unwrap();
    let segment_ok =
        |s: &serde_json::Value| f(&s["p50"]) <= f(&s["p99"]) && f(&s["p99"]) <= f(&s["max"]);

    let rep = &r["runs"][0]["report"];
    let hop = &rep["hops_us"]["robot_io_to_dmp"];
    let segs = &rep["hop_segments_us"];
    let n = segs["publish"]["count"].as_u64().unwrap();
    // A cycle has all seven stamps unless its command came before robot-io
    // waited (the path on two CPUs): on the shipped config, every one.
    assert!(n > 0 && n <= hop["count"].as_u64().unwrap(), "{segs} {hop}");
    let mut sum = 0.0;
    for name in names {
        let s = &segs[name];
        assert_eq!(s["count"].as_u64().unwrap(), n, "{name}");
        assert!(segment_ok(s), "{name}: {s}");
        assert!(f(&s["mean"]) <= f(&s["max"]), "{name}: {s}");
        sum += f(&s["mean"]);
    }
    // Each cycle's segments add up to its hop (stamp to stamp), so their
    // means add up to the hop's mean, which lies below its maximum.
    assert!(sum > 0.0 && sum <= f(&hop["max"]), "{sum} vs {hop}");

    let raw = &r["raw_hop_segments_us"];
    let rn = raw["publish"]["count"].as_u64().unwrap();
    assert!(
        rn > 0 && rn <= r["raw_hop_us"]["count"].as_u64().unwrap(),
        "{raw}"
    );
    let mut raw_sum = 0.0;
    for name in names {
        assert_eq!(raw[name]["count"].as_u64().unwrap(), rn, "{name}");
        assert!(segment_ok(&raw[name]), "{name}: {}", raw[name]);
        raw_sum += f(&raw[name]["mean"]);
    }
    assert!(
        raw_sum > 0.0 && raw_sum <= f(&r["raw_hop_us"]["max"]),
        "{raw_sum}"
    );
}

#[test]
fn a_short_soak_faults_the_classifier_and_measures_every_process() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("soak.json");
    let (code, out, err) = snapcell(
        &[
            "bench",
            "--soak",
            "20s",
            "--fault-every",
            "4s",
            "--json",
            json.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "{out}\n{err}");
    assert!(out.contains("soak of 20 s"), "{out}");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // Faults at 4, 8 and 12 s (none within 6 s of the end): kill, stop, kill.
    let kinds: Vec<&str> = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f["kind"].as_str().unwrap())
        .collect();
    assert_eq!(
        kinds,
        ["kill-classifier", "stall-classifier", "kill-classifier"]
    );
    let r = &s["report"];
    let procs = r["processes"].as_array().unwrap();
    let by = |n: &str| procs.iter().find(|p| p["name"] == n).unwrap();
    assert_eq!(by("classifier")["restarts"], 2, "restarted after each kill");
    assert!(
        by("classifier")["unresponsive"].as_u64().unwrap() >= 1,
        "the 1.5 s stop was seen"
    );
    for n in ["controller", "dmp", "robot-io", "logger"] {
        assert_eq!(by(n)["restarts"], 0, "{n}");
    }
    assert_eq!(r["misses_judged"]["unexcused"], 0, "{r}");
    assert!(r["running_cycles"].as_u64().unwrap() > 4700);
    assert!(s["console_sessions"].as_u64().unwrap() >= 2);
    assert_eq!(s["console_unanswered"], 0);
    assert!(
        s["recorded_bytes"].as_u64().unwrap() > 100_000,
        "the logger recorded"
    );
    let memory = s["memory"].as_array().unwrap();
    assert_eq!(memory.len(), 5, "every process measured");
    for m in memory {
        assert!(m["first_kib"].as_u64().unwrap() > 1000, "{m}");
        if m["name"] != "classifier" {
            assert!(m["measured_s"].as_f64().unwrap() > 15.0, "{m}");
        }
    }
}

/// `snapcell bench` over EGM (issue 11): the bench starts the simulated
/// controller beside the path itself; the report has the link's rows.
#[test]
fn a_bench_over_egm_measures_the_answer_of_every_robot_message() {
    use snapcell_e2e::egm_robot::{egm_config, free_udp_port};
    let dir = tempfile::tempdir().unwrap();
    let port = free_udp_port();
    let config = dir.path().join("egm.toml");
    std::fs::write(&config, egm_config(port)).unwrap();
    let json = dir.path().join("bench.json");
    let t0 = std::time::Instant::now();
    let (code, out, err) = snapcell(
        &[
            "bench",
            "--config",
            config.to_str().unwrap(),
            "--duration",
            "3s",
            "--load",
            "none",
            "--json",
            json.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "{out}\n{err}");
    println!("{out}");
    assert!(
        out.contains("over EGM: robot-io on UDP 127.0.0.1:"),
        "{out}"
    );
    assert!(out.contains("EGM answer p99 < 0.5 ms: "), "{out}");
    assert!(out.contains("EGM codec in one process"), "{out}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let egm = &r["egm"];
    assert_eq!(egm["listen"], format!("127.0.0.1:{port}"));
    assert_eq!(egm["robot"], "simulated");
    let codec = &egm["in_process_codec_us"];
    assert!(ordered(codec));
    assert_eq!(codec["count"], 750, "3 s of cycles, paced");
    let codec_p50 = codec["p50"].as_f64().unwrap();
    assert!(
        codec_p50 > 0.0 && codec_p50 < 200.0,
        "{codec_p50} µs to decode and encode"
    );

    let run = &r["runs"][0];
    let rep = &run["report"];
    let cycles = rep["cycles"].as_u64().unwrap();
    let running = rep["running_cycles"].as_u64().unwrap();
    // 3 s of the robot's clock (robot-io counts a few more: its start and
    // its braking before it exits)
    assert!((700..=1000).contains(&running), "{running} running cycles");
    let link = &rep["robot_link"];
    let n = |k: &str| link[k].as_u64().unwrap();
    // every robot message answered once, none lost, bad or foreign on loopback
    // (a message that queued behind another while robot-io was late is
    // received but superseded: received may pass the cycles a little)
    assert!(
        n("received") >= 700 && n("answers") <= n("received"),
        "{link}"
    );
    assert!(n("answers") <= cycles, "{link}");
    let gap = n("answers").abs_diff(n("received"));
    assert!(
        gap <= n("read_timeouts") + n("received") / 50,
        "answers {} vs received {} ({} read timeouts)",
        n("answers"),
        n("received"),
        n("read_timeouts")
    );
    for k in ["lost", "malformed", "foreign", "reordered", "answer_errors"] {
        assert_eq!(n(k), 0, "{k}: {link}");
    }
    assert_eq!(link["mode"], "ready");
    let answer = &link["answer_latency_us"];
    assert!(ordered(answer));
    assert_eq!(answer["count"], link["answers"]);
    let p50 = answer["p50"].as_f64().unwrap();
    // an answer waits for the path (state → dmp → controller → command): at
    // least the codec's cost, and within the cycle
    assert!(p50 >= codec_p50 && p50 < 4000.0, "answer p50 {p50} µs");
    let p99 = answer["p99"].as_f64().unwrap();
    assert_eq!(egm["answer_p99_worst_us"].as_f64().unwrap(), p99);
    assert_eq!(r["targets"]["egm_answer_p99_under_0_5_ms"], p99 < 500.0);

    let robot = &run["egm_robot"];
    assert_eq!(robot["source"], "simulated");
    let sched = robot["scheduling"].as_str().unwrap();
    assert!(sched.ends_with("CPUs 1"), "pinned beside the path: {sched}");
    let said = robot["said"].as_str().unwrap();
    assert!(
        said.contains("comm timeouts 0") && said.ends_with("EGM running, motors on"),
        "{said}"
    );
    assert!(
        t0.elapsed() < std::time::Duration::from_secs(40),
        "{:?}",
        t0.elapsed()
    );
}

/// Over EGM a taken port fails the bench at once with a message naming it.
#[test]
fn a_bench_over_egm_on_a_taken_port_says_so_at_once() {
    use snapcell_e2e::egm_robot::egm_config;
    let dir = tempfile::tempdir().unwrap();
    let taken = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let config = dir.path().join("egm.toml");
    std::fs::write(&config, egm_config(port)).unwrap();
    let t0 = std::time::Instant::now();
    let (code, _, err) = snapcell(
        &[
            "bench",
            "--config",
            config.to_str().unwrap(),
            "--duration",
            "3s",
        ],
        None,
    );
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains(&format!("cannot listen for EGM on UDP 127.0.0.1:{port}"))
            && err.contains("Address already in use"),
        "{err}"
    );
    assert!(t0.elapsed() < std::time::Duration::from_secs(2));
    let (code, _, err) = snapcell(&["bench", "--robot", "robbie"], None);
    assert_eq!(code, 2);
    assert!(err.contains("--robot: unknown robot 'robbie'"), "{err}");
}

/// Over EGM with `--robot external` and no controller sending, the bench
/// fails with a message saying what did not come, not a hang.
#[test]
fn a_bench_over_egm_without_a_robot_says_no_robot_message_came() {
    use snapcell_e2e::egm_robot::{egm_config, free_udp_port};
    let dir = tempfile::tempdir().unwrap();
    let port = free_udp_port();
    let config = dir.path().join("egm.toml");
    std::fs::write(&config, egm_config(port)).unwrap();
    let t0 = std::time::Instant::now();
    let (code, _, err) = snapcell(
        &[
            "bench",
            "--config",
            config.to_str().unwrap(),
            "--duration",
            "1s",
            "--robot",
            "external",
        ],
        None,
    );
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains(&format!(
            "no EgmRobot datagram arrived on UDP 127.0.0.1:{port}"
        )) && err.contains("the external controller"),
        "{err}"
    );
    assert!(
        t0.elapsed() < std::time::Duration::from_secs(30),
        "{:?}",
        t0.elapsed()
    );
}

/// With press steps, the bench measures the detection latency end to end:
/// from the part's true snap to the press step's stop, live and in one
/// process, beside the torque-rate detector, and the classifier's CPU.
#[test]
fn a_bench_of_the_press_task_measures_the_detection_latency() {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("bench.json");
    let config = repo_file("config/scenarios/press.toml");
    let (code, out, err) = snapcell(
        &[
            "bench",
            "--config",
            config.to_str().unwrap(),
            "--duration",
            "25s",
            "--load",
            "none",
            "--json",
            json.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("detection, true snap -> press stop (samples of 4 ms; window -5..+3"),
        "{out}"
    );
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let d = &r["detection"];
    assert_eq!(d["window"], serde_json::json!([5, 3]));
    assert_eq!(d["paper_delay_samples"], 3);
    // Live: the presses of the bench's run, each true snap stopped on
    // within the window and n_post + 1 after it, no false alarm.
    let live = &d["live"];
    let n = |v: &serde_json::Value, k: &str| v[k].as_u64().unwrap();
    assert!(n(live, "true_snaps") >= 2, "{live}");
    assert_eq!(n(live, "snap"), n(live, "true_snaps"), "{live}");
    assert_eq!(
        (n(live, "missed_snaps"), n(live, "false_alarm")),
        (0, 0),
        "{live}"
    );
    let stop = &live["stop_delay_samples"];
    assert!(stop["min"].as_i64().unwrap() >= -5, "{live}");
    assert!(stop["max"].as_i64().unwrap() <= 4, "{live}");
    // The same figures in the run's own report.
    let rep = &r["runs"][0]["report"];
    assert_eq!(&rep["press_summary"], live);
    assert_eq!(
        rep["presses"].as_array().unwrap().len() as u64,
        n(live, "presses")
    );
    assert_eq!(r["targets"]["snaps_stopped_within_n_post_plus_1"], true);
    let cpu = d["classifier_cpu_percent"].as_f64().unwrap();
    assert!(cpu > 0.0 && cpu < 50.0, "classifier CPU {cpu} %");
    // In one process over 200 s of cycles: every snap, no false alarm;
    // the torque-rate detector over the same states does worse.
    let inp = &d["in_process"];
    assert!(n(inp, "true_snaps") >= 50, "{inp}");
    assert_eq!(
        (n(inp, "missed_snaps"), n(inp, "false_alarm")),
        (0, 0),
        "{inp}"
    );
    let rnn = &d["in_process_rnn"];
    let rate = &d["in_process_torque_rate"];
    assert_eq!(n(rnn, "detected"), n(inp, "true_snaps"));
    assert!(
        n(rate, "detected") < n(rnn, "detected") || n(rate, "false_alarms") > 0,
        "{rate}"
    );
    assert_eq!(
        rep["misses_judged"]["unexcused"], 0,
        "{}",
        rep["misses_judged"]
    );
}
