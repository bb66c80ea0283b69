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
