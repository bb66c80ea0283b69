//! The Foxglove live bridge, seen by a real Foxglove WebSocket client
//! (`tests/foxglove_client.py`: Python's `websockets` speaking
//! `foxglove.websocket.v1`), and compared with the recording of the same
//! run (read by Foxglove's Python `mcap`).

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use serde_json::Value;
use snapcell_e2e::*;

const WATCH_S: f64 = 8.0;
const STALL_S: u64 = 5;
/// `/joint_state` is configured at 50 Hz (every 5th state).
const STATE_EVERY: u64 = 5;

fn client(args: &[&str]) -> Child {
    Command::new("python3")
        .arg(repo_file("tests/foxglove_client.py"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3 runs")
}

fn output(c: Child, what: &str) -> Value {
    let out = c.wait_with_output().expect("the client ends");
    assert!(
        out.status.success(),
        "{what}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("the client prints JSON")
}

/// The bridge's port and the counts of its status line (see
/// `foxglove_bridge::program`): `(key=value map, per viewer port: (sent,
/// dropped))`.
type Line = (
    std::collections::BTreeMap<String, String>,
    std::collections::BTreeMap<u16, (u64, u64)>,
);

fn parse_line(detail: &str) -> Line {
    let mut kv = std::collections::BTreeMap::new();
    let mut viewers = std::collections::BTreeMap::new();
    let mut words = detail.split_whitespace();
    assert_eq!(words.next(), Some("serving"), "{detail}");
    kv.insert("addr".into(), words.next().unwrap().to_string());
    for w in words {
        if let Some(v) = w.strip_prefix('@') {
            let (port, rest) = v.split_at(v.find(['+', '-']).unwrap());
            let (sent, dropped) = rest[1..].split_once('/').unwrap();
            viewers.insert(
                port.parse().unwrap(),
                (sent.parse().unwrap(), dropped.parse().unwrap()),
            );
        } else if let Some((k, v)) = w.split_once('=') {
            kv.insert(k.to_string(), v.to_string());
        }
    }
    (kv, viewers)
}

fn num(kv: &std::collections::BTreeMap<String, String>, k: &str) -> u64 {
    kv.get(k)
        .unwrap_or_else(|| panic!("no {k} in {kv:?}"))
        .parse()
        .unwrap()
}

/// Every message path of the layout (`/topic.field...`).
fn layout_paths(layout: &Value) -> Vec<String> {
    layout["configById"]
        .as_object()
        .expect("configById")
        .values()
        .flat_map(|panel| panel["paths"].as_array().cloned().unwrap_or_default())
        .map(|p| p["value"].as_str().expect("a path's value").to_string())
        .collect()
}

/// The shipped layout names only advertised topics and fields of their
/// schemas: positions and torques of every joint, ŷ₁ and the latency.
fn assert_layout_fits(layout_file: &Path, channels: &[Value]) {
    let layout: Value =
        serde_json::from_str(&std::fs::read_to_string(layout_file).unwrap()).expect("layout JSON");
    let paths = layout_paths(&layout);
    for p in &paths {
        let (topic, field) = p.split_once('.').expect("a /topic.field path");
        let field = field.split(['[', '.']).next().unwrap();
        let ch = channels
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("layout path {p}: topic {topic} is not advertised"));
        let schema: Value = serde_json::from_str(ch["schema"].as_str().unwrap()).unwrap();
        assert!(
            schema["properties"].get(field).is_some(),
            "layout path {p}: no field {field} in {}",
            ch["schemaName"]
        );
    }
    for j in 0..7 {
        for f in ["q", "tau"] {
            let want = format!("/joint_state.{f}[{j}]");
            assert!(paths.contains(&want), "no {want} in the layout");
        }
    }
    for want in ["/snap_detection.probability", "/joint_command.latency_us"] {
        assert!(paths.iter().any(|p| p == want), "no {want} in the layout");
    }
}

#[test]
fn a_foxglove_client_gets_every_topic_live_and_a_stalled_one_costs_only_counted_drops() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    let inst = unique_instance("foxglove");
    let directory = format!("[logger]\ndirectory = \"{}\"\n", rec.display());
    let config = config_with(&[
        ("mode = \"hold\"", "mode = \"sine\""),
        ("[logger]\n", directory.as_str()),
        (
            "port = 8765 ",
            "port = 0\nrate_hz = { \"/joint_state\" = 50 }\n",
        ),
        (
            "role = \"foxglove\"\nenabled = false",
            "role = \"foxglove\"\nenabled = true",
        ),
    ]);
    let mut cell = Cell::start(&inst, &config, None);
    cell.wait_running(Duration::from_secs(20));
    let bridge = cell.wait_process("foxglove", Duration::from_secs(10), "serving", |p| {
        p.detail.as_str().starts_with("serving ")
    });
    let (kv, _) = parse_line(bridge.detail.as_str());
    let url = format!("ws://{}", kv["addr"]);
    println!("bridge: {}", bridge.detail.as_str());

    // A viewer that stops reading for 5 s, and one that reads throughout.
    let stalled = client(&["stall", &url, &STALL_S.to_string()]);
    let watcher = client(&["watch", &url, &WATCH_S.to_string()]);
    let watched = output(watcher, "watch");
    let stalled = output(stalled, "stall");
    let line = cell.process("foxglove").detail;
    println!("bridge: {}", line.as_str());
    let (kv, viewers) = parse_line(line.as_str());

    let (code, out, err) = ctl(&inst, &["stop"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        cell.wait_exit(Duration::from_secs(30)).success(),
        "{}",
        cell.stderr()
    );
    let report = cell.report();
    // The stalled viewer cost the path nothing.
    cell.assert_no_misses(&report);
    let misses = report.misses_judged.excused + report.misses_judged.unexcused;
    let fox = report
        .processes
        .iter()
        .find(|p| p.name == "foxglove")
        .expect("the bridge in the report");
    assert_eq!(
        (fox.restarts, fox.unresponsive),
        (0, 0),
        "{:?}",
        report.events
    );

    // The advertisement: every topic of the cell, with the recording's
    // schema name, encodings and JSON Schema byte for byte.
    let channels = watched["channels"].as_array().unwrap();
    let topics: Vec<&str> = channels
        .iter()
        .map(|c| c["topic"].as_str().unwrap())
        .collect();
    assert_eq!(topics, logger::mcap_log::TOPICS, "every topic, in order");
    assert_eq!(
        watched["server_info"]["name"],
        format!("snapcell {inst}").as_str()
    );
    let recordings: Vec<_> = std::fs::read_dir(&rec)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    assert_eq!(recordings.len(), 1, "{recordings:?}");
    let recorded = read_mcap(&recordings[0], false);
    for ch in channels {
        let topic = ch["topic"].as_str().unwrap();
        assert_eq!(ch["encoding"], "json", "{topic}");
        assert_eq!(ch["schemaEncoding"], "jsonschema", "{topic}");
        let Some(r) = recorded["channels"].get(topic) else {
            // Event topics this cell never published (no press task).
            assert!(
                ["/snap_truth", "/press_result"].contains(&topic),
                "{topic} not recorded"
            );
            continue;
        };
        assert_eq!(ch["schemaName"], r["schema"], "{topic}");
        assert_eq!(
            ch["schema"], r["schema_data"],
            "{topic}: the recording's schema"
        );
        // A live message has exactly the recorded messages' fields.
        let live = &watched["first"][topic];
        let mut fields: Vec<&String> = live.as_object().unwrap().keys().collect();
        fields.sort();
        let keys: Vec<&str> = r["schema_keys"]
            .as_array()
            .unwrap()
            .iter()
            .map(|k| k.as_str().unwrap())
            .collect();
        assert_eq!(fields, keys, "{topic}");
    }

    // The watcher's viewer: no drops; joint states at 50 Hz, every 5th
    // state with none missing; commands at the full 250 Hz, gapless but
    // for the path's misses.
    let wport = watched["port"].as_u64().unwrap() as u16;
    let sport = stalled["port"].as_u64().unwrap() as u16;
    let (_, wdrop) = viewers[&wport];
    let (_, sdrop) = viewers[&sport];
    assert_eq!(
        wdrop,
        0,
        "the reading viewer lost nothing: {}",
        line.as_str()
    );
    let states = watched["messages"]["/joint_state"].as_array().unwrap();
    let seq: Vec<u64> = states.iter().map(|m| m[2].as_u64().unwrap()).collect();
    assert!(seq.iter().all(|s| s % STATE_EVERY == 0), "{seq:?}");
    assert!(
        seq.windows(2).all(|w| w[1] - w[0] == STATE_EVERY),
        "every 5th state, none missing: {seq:?}"
    );
    let rx_s = |m: &Value| m[1].as_f64().unwrap();
    let span = rx_s(states.last().unwrap()) - rx_s(&states[0]);
    let rate = (states.len() - 1) as f64 / span;
    println!(
        "joint states: {} in {span:.2} s received = {rate:.1} Hz",
        states.len()
    );
    assert!(
        (rate - 50.0).abs() <= 5.0,
        "{rate:.1} Hz received, 50 configured"
    );
    assert!(
        states.len() as f64 >= 50.0 * (WATCH_S - 1.5),
        "{} states in {WATCH_S} s",
        states.len()
    );
    // Log times are the states' stamps on the wall clock: 20 ms apart.
    let log = |m: &Value| m[0].as_u64().unwrap();
    let mean_ns = (log(states.last().unwrap()) - log(&states[0])) / (states.len() as u64 - 1);
    assert!(
        mean_ns.abs_diff(20_000_000) < 200_000,
        "{mean_ns} ns between states"
    );
    let commands = watched["messages"]["/joint_command"].as_array().unwrap();
    let cseq: Vec<u64> = commands.iter().map(|m| m[2].as_u64().unwrap()).collect();
    let gaps: u64 = cseq.windows(2).map(|w| w[1] - w[0] - 1).sum();
    assert!(
        commands.len() >= 250 * 6,
        "{} commands in {WATCH_S} s",
        commands.len()
    );
    assert!(gaps <= misses, "{gaps} commands missing, {misses} misses");
    let latency = watched["first"]["/joint_command"]["latency_us"].as_f64();
    assert!(latency.is_some_and(|l| l > 0.0), "{latency:?}");

    // The stalled viewer: its queue overflowed, and the bridge counted it
    // (the status while the cell ran, and the report at its end).
    assert!(
        sdrop > 0,
        "the stalled viewer's drops are counted: {}",
        line.as_str()
    );
    assert!(num(&kv, "drop") >= sdrop);
    assert_eq!(
        num(&kv, "busy"),
        0,
        "the drain never waited: {}",
        line.as_str()
    );
    assert_eq!(num(&kv, "lost"), 0, "no state lost: {}", line.as_str());
    let (fkv, fviewers) = parse_line(&fox.detail);
    assert_eq!(num(&fkv, "clients"), 0, "{}", fox.detail);
    assert!(fviewers[&sport].1 >= sdrop, "{}", fox.detail);
    assert!(num(&fkv, "drop") >= sdrop, "{}", fox.detail);
    println!(
        "stalled viewer: {sdrop} dropped, {} received after its stall",
        stalled["received_after"]
    );

    // The shipped layout fits what the bridge advertises.
    assert_layout_fits(&repo_file("deploy/foxglove-layout.json"), channels);
}

#[test]
fn bad_settings_a_port_in_use_and_a_client_without_the_subprotocol_are_refused_and_named() {
    // A bad [foxglove] value: exit 2, naming the file and the key.
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    let text = config_with(&[(
        "port = 8765 ",
        "port = 8765\nrate_hz = { \"/joint_state\" = 60 }\n",
    )]);
    std::fs::write(&bad, text).unwrap();
    let (code, out, err) = snapcell(&["check", bad.to_str().unwrap()], None);
    assert_eq!(code, 2, "{out}{err}");
    assert!(
        err.contains(&format!("config file '{}'", bad.display()))
            && err.contains("key 'foxglove.rate_hz.\"/joint_state\"'")
            && err.contains("60 Hz must divide cell.rate_hz (250 Hz)"),
        "{err}"
    );

    // A port someone else holds: the bridge refuses it (exit 2, naming
    // the keys and the address), which fails the cell's start.
    let holder = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = holder.local_addr().unwrap().port();
    let inst = unique_instance("fox-port");
    let config = config_with(&[
        ("port = 8765 ", &format!("port = {port} ")),
        (
            "role = \"foxglove\"\nenabled = false",
            "role = \"foxglove\"\nenabled = true",
        ),
    ]);
    let mut cell = Cell::start(&inst, &config, Some("4s"));
    let status = cell.wait_exit(Duration::from_secs(30));
    let log = cell.stderr();
    assert!(!status.success(), "{log}");
    let want = format!(
        "cannot start process 'foxglove': exited before it was ready: refused its input: foxglove.address/foxglove.port: cannot listen on 127.0.0.1:{port}"
    );
    assert!(log.contains(&want), "{log}");
    drop(holder);

    // A WebSocket client that does not ask for foxglove.websocket.v1.
    let inst = unique_instance("fox-proto");
    let config = config_with(&[
        ("port = 8765 ", "port = 0 "),
        (
            "role = \"foxglove\"\nenabled = false",
            "role = \"foxglove\"\nenabled = true",
        ),
    ]);
    let mut cell = Cell::start(&inst, &config, None);
    cell.wait_running(Duration::from_secs(20));
    let bridge = cell.wait_process("foxglove", Duration::from_secs(10), "serving", |p| {
        p.detail.as_str().starts_with("serving ")
    });
    let (kv, _) = parse_line(bridge.detail.as_str());
    let probe = format!(
        "import websockets.sync.client as c\ntry:\n    c.connect('ws://{}')\n    print('accepted')\nexcept Exception as e:\n    print('refused', e)\n",
        kv["addr"]
    );
    let out = Command::new("python3")
        .args(["-c", &probe])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stdout);
    assert!(
        said.starts_with("refused") && said.contains("400"),
        "{said}"
    );
    let refused = cell.wait_process("foxglove", Duration::from_secs(5), "counted", |p| {
        p.detail.as_str().contains("refused=1")
    });
    println!("bridge: {}", refused.detail.as_str());
    let (code, out, err) = ctl(&inst, &["stop"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(
        cell.wait_exit(Duration::from_secs(30)).success(),
        "{}",
        cell.stderr()
    );
    cell.assert_no_misses(&cell.report());
}
