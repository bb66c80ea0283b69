//! The assembly task in one process: the cores of robot-io (with its
//! simulated part), dmp (the press steps), controller and classifier called
//! in lockstep, in the order the live cell runs them. The classifier's
//! decision about a state reaches dmp with the next state, as it does live
//! (the classifier runs beside the path and answers after dmp has).
//! Deterministic for a seed; with no missed cycle and a classifier that
//! keeps up, the live cell ends each press in the same state.

use classifier::detector::Detector;
use controller::Tracker;
use dmp_process::generator::{Generator, Mode};
use robot_io::core::RobotCore;
use runtime::config::CellConfig;
use shared_types::{CellMode, PressResult, SnapTruth};
use supervisor::report::{PressReport, presses};

/// What an in-process press run did.
#[derive(Debug, Clone)]
pub struct PressSim {
    /// The presses, as the live report gives them.
    pub presses: Vec<PressReport>,
    /// dmp's raw results.
    pub results: Vec<PressResult>,
    /// The part's ground truth.
    pub truths: Vec<SnapTruth>,
    /// Cycles run.
    pub cycles: usize,
    /// Cycles in which the gate put the arm into safe stop.
    pub safe_stops: usize,
    /// Positive decisions of the detector.
    pub detections: u64,
}

/// Runs the task of `cfg` (mode `tasks`, with its press steps) for `cycles`
/// cycles with the detector of `[classifier]`.
pub fn run(cfg: &CellConfig, cycles: usize) -> Result<PressSim, String> {
    let steps = dmp_process::load_steps(cfg)?;
    let mut robot = RobotCore::from_config(cfg)?;
    let mut generator = Generator::new(Mode::from_config(cfg, steps));
    let mut tracker = Tracker::new(cfg)?;
    let joints = cfg.robot.joints as usize;
    let mut detector = Detector::from_config(&cfg.classifier, joints, cfg.cell.rate_hz, None, 0)?;
    let n_pre = match &detector {
        Detector::Rnn(d) => d.model().n_pre,
        _ => 0,
    };
    let mut results = Vec::new();
    let mut truths = Vec::new();
    let mut pending = None;
    let mut safe_stops = 0;
    for _ in 0..cycles {
        let state = robot.begin_cycle(CellMode::Running);
        if let Some(d) = pending.take() {
            generator.observe_detection(&d);
        }
        let reference = generator.step(&state);
        let command = tracker.step(&reference, &state);
        if command.safe_stop != 0 {
            safe_stops += 1;
        }
        robot.end_cycle(robot.outcome(&command), CellMode::Running);
        results.extend(generator.take_press_result());
        truths.extend(std::iter::from_fn(|| robot.take_truth()));
        pending = Some(detector.step(&state));
    }
    Ok(PressSim {
        presses: presses(&results, &truths, cfg.dt(), n_pre),
        results,
        truths,
        cycles,
        safe_stops,
        detections: detector.detections(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> CellConfig {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../config/scenarios/press.toml"
        );
        CellConfig::load(std::path::Path::new(path)).unwrap()
    }

    #[test]
    fn the_press_task_stops_each_snapping_part_on_its_snap() {
        let cfg = scenario();
        let sim = run(&cfg, 250 * 160).unwrap();
        let (n_pre, n_post) = (5, 3);
        let mut snapped = 0;
        for p in &sim.presses {
            match p.true_snap_s {
                Some(_) => {
                    snapped += 1;
                    assert_eq!(p.outcome, "snap", "{p:?}");
                    let d = p.delay_samples.unwrap();
                    assert!((-n_pre..=n_post).contains(&d), "{p:?}");
                    assert!(p.stop_delay_samples.unwrap() <= n_post + 1, "{p:?}");
                }
                None => assert!(p.outcome == "guard" || p.outcome == "timeout", "{p:?}"),
            }
        }
        assert!(
            snapped >= 40,
            "{snapped} of {} presses snapped",
            sim.presses.len()
        );
        assert_eq!(sim.safe_stops, 0);
        // Deterministic.
        let again = run(&cfg, 250 * 20).unwrap();
        assert_eq!(again.results[..], sim.results[..again.results.len()]);
    }
}
