//! Paper III's assembly task live (issue 9): the multi-process cell presses
//! part after part on the simulated arm (`config/scenarios/press.toml`),
//! each press ending on the shipped model's snap detection; a hot swap in
//! the middle of a press, and a classifier killed or stopped during one.

use std::time::{Duration, Instant};

use runtime::config::CellConfig;
use shared_types::PressResult;
use shared_types::services::PRESS_RESULT;
use snapcell_e2e::*;
use supervisor::report::{PressReport, RunReport};

const SCENARIO: &str = "config/scenarios/press.toml";
/// The classifier's restart policy in the scenario.
const CLASSIFIER_RESTART: &str = "handover = [\"model\"]\nswap = { ready_after_processed = 61 }   # the longest window a model may have\nrestart = \"on-failure\"";

/// The shipped model's window.
fn window() -> (i64, i64) {
    let cfg = CellConfig::load(&repo_file(SCENARIO)).unwrap();
    let m = snapfit::model::Model::load(cfg.classifier.model.as_ref().unwrap()).unwrap();
    (m.n_pre as i64, m.n_post as i64)
}

/// How long the cell needs for `n` presses and the next step after the
/// last: the in-process run of the same scenario and seed (the same cores)
/// tells, plus a margin for starting.
fn duration_for(n: usize) -> String {
    let cfg = CellConfig::load(&repo_file(SCENARIO)).unwrap();
    let sim = tools::press_sim::run(&cfg, 250 * 400).unwrap();
    assert!(
        sim.presses.len() > n,
        "the simulator pressed {}",
        sim.presses.len()
    );
    let end = sim.presses[n].start_s + 0.5;
    format!("{}s", end.ceil() as u64 + 2)
}

/// Checks that press `p` ended on its part's snap: detected inside the
/// positive window, stopped at most n_post + 1 samples after the true snap.
fn assert_on_snap(p: &PressReport, (n_pre, n_post): (i64, i64)) {
    assert_eq!(p.outcome, "snap", "press {}: {p:?}", p.index);
    let delay = p.delay_samples.expect("a true snap in the press");
    assert!(
        (-n_pre..=n_post).contains(&delay),
        "press {}: detected {delay} samples from the true snap: {p:?}",
        p.index
    );
    let stop = p.stop_delay_samples.unwrap();
    assert!(
        stop <= n_post + 1 && stop >= delay,
        "press {}: stopped {stop} samples after the true snap: {p:?}",
        p.index
    );
}

/// The only safe stop of the run is the shutdown's, and the only press cut
/// short (`aborted`) the one it ended.
fn assert_no_stop_but_the_last(r: &RunReport) {
    assert!(
        r.safe_stops <= 1,
        "{} safe stops: {:?}",
        r.safe_stops,
        r.events
    );
    let (last, rest) = r.presses.split_last().expect("presses ran");
    assert!(
        !rest.iter().any(|p| p.outcome == "aborted"),
        "a press was cut short before the end: {:?}",
        r.presses
    );
    if last.outcome == "aborted" {
        assert_eq!(r.safe_stops, 1);
    }
}

/// The task went on after each press: the next press began after it
/// stopped (the retract ran in between).
fn assert_went_on(presses: &[PressReport]) {
    for w in presses.windows(2) {
        assert!(
            w[1].start_s > w[0].stopped_s + 0.1,
            "press {} began {} s after press {} stopped",
            w[1].index,
            w[1].start_s - w[0].stopped_s,
            w[0].index
        );
    }
}

/// The scenario's text with `edits` applied (see [`press_scenario`]).
fn scenario_with(edits: &[(&str, &str)]) -> String {
    press_scenario(edits)
}

fn run_scenario(
    tag: &str,
    config: &str,
    duration: &str,
    during: impl FnOnce(&Cell, &PressWatch),
) -> (Cell, RunReport) {
    let inst = unique_instance(tag);
    let watch = PressWatch::new(&inst);
    let mut cell = Cell::start(&inst, config, Some(duration));
    cell.wait_running(Duration::from_secs(20));
    during(&cell, &watch);
    let status = cell.wait_exit(Duration::from_secs(600));
    assert!(status.success(), "launcher failed:\n{}", cell.stderr());
    let r = cell.report();
    (cell, r)
}

/// Presses per scenario before the swap: 50 and more snap (about one part
/// in six never does).
const RECORDED: usize = 62;

/// The first and fourth demonstrations in one run: 50 live presses
/// stopped on their snaps by the shipped model, recorded; then the
/// detector's life cycle on that recording — `dataset from-mcap` (labels
/// from the simulator's truth) → `train` → `swap` — and the new generation
/// ends the next snapping presses on their snaps.
#[test]
fn fifty_live_presses_then_a_model_trained_on_them_takes_over() {
    let window = window();
    let dir = tempfile::tempdir().unwrap();
    let rec_dir = dir.path().join("rec");
    let config = scenario_with(&[(
        "[logger]\n",
        &format!(
            "[logger]\ndirectory = \"{}\"\nrecord = \"command\"\n",
            rec_dir.display()
        ),
    )]);
    let model = dir.path().join("from-the-cell.toml");
    let (cell, r) = run_scenario("press50", &config, "600s", |cell, watch| {
        let inst = &cell.instance;
        let (code, out, err) = ctl(inst, &["record", "start", "presses"]);
        assert_eq!(code, 0, "{out}{err}");
        watch.presses(RECORDED, Duration::from_secs(300));
        let (code, out, err) = ctl(inst, &["record", "stop"]);
        assert_eq!(code, 0, "{out}{err}");
        let mcap = rec_dir.join("presses.mcap");
        let t = Instant::now();
        while !mcap.exists() {
            assert!(
                t.elapsed() < Duration::from_secs(10),
                "no {}",
                mcap.display()
            );
            std::thread::sleep(Duration::from_millis(50));
        }
        // The recorded presses, labelled by the simulator's ground truth.
        let csv = dir.path().join("presses.csv");
        let (code, out, err) = snapcell(
            &[
                "dataset",
                "from-mcap",
                mcap.to_str().unwrap(),
                "--out",
                csv.to_str().unwrap(),
            ],
            None,
        );
        assert_eq!(code, 0, "dataset from-mcap: {out}{err}");
        assert!(out.contains("from the ground truth"), "{out}");
        println!("{out}");
        // A model of this cell's presses, swapped in while the cell runs.
        let (code, out, err) = snapcell(
            &[
                "train",
                "--data",
                csv.to_str().unwrap(),
                "--out",
                model.to_str().unwrap(),
                "--window",
                "5,3",
            ],
            None,
        );
        assert_eq!(code, 0, "train: {out}{err}");
        println!("{out}");
        let (code, out, err) =
            snapcell(&["swap", "--instance", inst, model.to_str().unwrap()], None);
        assert_eq!(code, 0, "swap: {out}{err}");
        assert!(out.contains("(generation 1)"), "{out}");
        watch.presses(10, Duration::from_secs(120));
        let (code, out, err) = ctl(inst, &["stop"]);
        assert_eq!(code, 0, "{out}{err}");
    });
    cell.assert_no_misses(&r);
    assert_no_stop_but_the_last(&r);
    assert!(
        !r.presses.iter().any(|p| p.outcome == "false_alarm"),
        "{:?}",
        r.presses
    );
    assert_went_on(&r.presses);
    // A part that snaps stops its press on the snap; one that never snaps
    // (a touch, a hard negative) ends by the guard, never as a detection.
    let (snapped, touched): (Vec<&PressReport>, Vec<&PressReport>) = r
        .presses
        .iter()
        .filter(|p| p.outcome != "aborted")
        .partition(|p| p.true_snap_s.is_some());
    for p in &snapped {
        assert_on_snap(p, window);
    }
    for p in &touched {
        assert!(p.outcome == "guard" || p.outcome == "timeout", "{p:?}");
    }
    let shipped: Vec<&&PressReport> = snapped.iter().filter(|p| p.generation == Some(0)).collect();
    let retrained: Vec<&&PressReport> =
        snapped.iter().filter(|p| p.generation == Some(1)).collect();
    assert!(
        shipped.len() >= 50,
        "{} snaps by the shipped model",
        shipped.len()
    );
    assert!(
        retrained.len() >= 5,
        "{} snaps by the new model: {:?}",
        retrained.len(),
        r.presses
    );
    // Once generation 1 decided, it ended every snapping press.
    let first = snapped
        .iter()
        .position(|p| p.generation == Some(1))
        .unwrap();
    assert!(snapped[first..].iter().all(|p| p.generation == Some(1)));
    for (name, set) in [("shipped", &shipped), ("retrained", &retrained)] {
        let mut d: Vec<i64> = set.iter().map(|p| p.stop_delay_samples.unwrap()).collect();
        d.sort_unstable();
        println!(
            "{name}: {} snaps, stop after the true snap (samples) min {} p50 {} max {}",
            d.len(),
            d[0],
            d[d.len() / 2],
            d[d.len() - 1]
        );
    }
    println!("{} touches, all ended by the guard", touched.len());
}

/// dmp's press results of a cell, subscribed before the cell starts (a
/// subscriber joining later would cost dmp a connection set-up).
struct PressWatch {
    _node: runtime::CellNode,
    sub: runtime::ipc::Sub<PressResult>,
}

impl PressWatch {
    fn new(instance: &str) -> Self {
        let node =
            runtime::CellNode::new(instance, &format!("recorder-press-{}", std::process::id()))
                .expect("watch node");
        let sub = node
            .subscriber_with_buffer(PRESS_RESULT, 64)
            .expect("subscriber");
        Self { _node: node, sub }
    }

    /// Waits until the next press has been going for `into`: the end of a
    /// press, then the retract (well under 0.6 s), then `into`.
    fn inside_the_next_press(&self, into: Duration) {
        let t = Instant::now();
        loop {
            if self.sub.for_each(|_| {}) > 0 {
                std::thread::sleep(Duration::from_millis(600) + into);
                return;
            }
            assert!(
                t.elapsed() < Duration::from_secs(30),
                "no press ended in 30 s"
            );
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

#[test]
fn a_hot_swap_in_the_middle_of_a_press_still_ends_it_on_the_snap() {
    let window = window();
    let model = repo_file("config/models/snapfit.toml");
    let (cell, r) = run_scenario(
        "pressswap",
        &scenario_with(&[]),
        &duration_for(6),
        |cell, watch| {
            watch.inside_the_next_press(Duration::from_millis(300));
            let (code, stdout, stderr) = snapcell(
                &[
                    "swap",
                    "--instance",
                    &cell.instance,
                    model.to_str().unwrap(),
                ],
                None,
            );
            assert_eq!(code, 0, "snapcell swap: {stdout}{stderr}");
            assert!(stdout.contains("(generation 1)"), "{stdout}");
        },
    );
    cell.assert_no_misses(&r);
    let generations: Vec<Option<u32>> = r
        .presses
        .iter()
        .filter(|p| p.outcome == "snap")
        .map(|p| p.generation)
        .collect();
    assert!(
        generations.contains(&Some(0)) && generations.contains(&Some(1)),
        "{generations:?}"
    );
    assert_no_stop_but_the_last(&r);
    for p in r.presses.iter().filter(|p| p.outcome != "aborted") {
        if p.true_snap_s.is_some() {
            assert_on_snap(p, window);
        } else {
            assert_eq!(p.outcome, "guard", "{p:?}");
        }
    }
    // Once generation 1 decided, no press took generation 0's word.
    let first1 = generations.iter().position(|g| *g == Some(1)).unwrap();
    assert!(generations[first1..].iter().all(|g| *g == Some(1)));
    assert_went_on(&r.presses);
}

#[test]
fn a_classifier_killed_or_stopped_during_a_press_costs_the_path_nothing() {
    // The classifier does not come back during the run (a restarted one
    // would detect the next snap): the presses after the fault have no
    // detector at all and must end by their guard or timeout.
    let config = scenario_with(&[(
        CLASSIFIER_RESTART,
        &CLASSIFIER_RESTART.replace("\"on-failure\"", "\"never\""),
    )]);
    for (tag, sig) in [("presskill", libc::SIGKILL), ("pressstop", libc::SIGSTOP)] {
        let (cell, r) = run_scenario(tag, &config, "25s", |cell, watch| {
            watch.inside_the_next_press(Duration::from_millis(100));
            signal(cell.pid_of("classifier"), sig);
        });
        cell.assert_no_misses(&r);
        assert_no_stop_but_the_last(&r);
        let classifier = r.processes.iter().find(|p| p.name == "classifier").unwrap();
        assert_ne!(classifier.state, "running", "{tag}: {classifier:?}");
        let blind: Vec<&PressReport> = r
            .presses
            .iter()
            .filter(|p| p.outcome == "timeout" || p.outcome == "guard")
            .collect();
        assert!(
            blind.len() >= 2,
            "{tag}: presses ended without their detector: {:?}",
            r.presses
        );
        assert!(
            !r.presses.iter().any(|p| p.outcome == "false_alarm"),
            "{tag}: {:?}",
            r.presses
        );
        // Every press was followed by the next step: none pressed forever.
        assert_went_on(&r.presses);
        // Before the fault, the snapping parts ended on their snaps.
        let first_blind = blind[0].index as usize;
        assert!(
            r.presses[..first_blind]
                .iter()
                .all(|p| p.outcome == "snap" || p.true_snap_s.is_none()),
            "{tag}: {:?}",
            r.presses
        );
    }
}
impl PressWatch {
    /// Waits for `n` more presses to end; returns them.
    fn presses(&self, n: usize, within: Duration) -> Vec<PressResult> {
        let t = Instant::now();
        let mut seen = Vec::new();
        while seen.len() < n {
            self.sub.for_each(|r| seen.push(*r));
            assert!(
                t.elapsed() < within,
                "{} of {n} presses ended in {within:?}",
                seen.len()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
        seen
    }
}
