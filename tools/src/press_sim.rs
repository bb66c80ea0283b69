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
    /// The torque-rate detector (`[classifier]`'s threshold and
    /// refractory time) run beside, over the same states, deciding nothing
    /// of the task: per press, its first positive from the press's start
    /// to its stop + n_post (state seq).
    pub shadow: Vec<Option<u64>>,
    /// The detector's positive window (n_pre, n_post samples); (0, 0) for
    /// a detector without one.
    pub window: (i64, i64),
}

/// How a detector did over the presses of a run, against the truth.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DetectorScore {
    /// Presses whose part snapped.
    pub snaps: usize,
    /// Of those, detected inside the positive window.
    pub detected: usize,
    /// Detections more than n_pre before the true snap, or in a press
    /// whose part did not snap.
    pub false_alarms: usize,
    /// Detection − true snap of the detected ones (samples), sorted.
    pub delays: Vec<i64>,
}

impl DetectorScore {
    /// Scores first detections `first` (one per press) against `presses`.
    pub fn of(
        results: &[PressResult],
        truths: &[SnapTruth],
        first: &[Option<u64>],
        (n_pre, n_post): (i64, i64),
    ) -> Self {
        let mut s = Self::default();
        for (i, r) in results.iter().enumerate() {
            let until = results.get(i + 1).map_or(u64::MAX, |n| n.start_seq);
            let truth = truths.iter().find(|t| {
                t.event == SnapTruth::SNAP && (r.start_seq..until).contains(&t.state_seq)
            });
            if truth.is_some() {
                s.snaps += 1;
            }
            match (first.get(i).copied().flatten(), truth) {
                (Some(d), Some(t)) => {
                    let delay = d as i64 - t.state_seq as i64;
                    if delay < -n_pre {
                        s.false_alarms += 1;
                    } else if delay <= n_post {
                        s.detected += 1;
                        s.delays.push(delay);
                    }
                }
                (Some(_), None) => s.false_alarms += 1,
                _ => {}
            }
        }
        s.delays.sort_unstable();
        s
    }
}

impl PressSim {
    /// Per press, the state whose detection ended it (`None`: it ended
    /// otherwise): the detector in the loop's first detections, for
    /// [`DetectorScore::of`].
    pub fn detections_that_ended_presses(&self) -> Vec<Option<u64>> {
        self.results
            .iter()
            .map(|r| (r.outcome == PressResult::SNAP).then_some(r.detection_seq))
            .collect()
    }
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
    let mut shadow_detector = classifier::torque_rate::TorqueRateDetector::new(
        cfg.classifier.torque_rate_threshold,
        cfg.dt(),
        cfg.classifier.refractory_samples,
    );
    let n_post = match &detector {
        Detector::Rnn(d) => d.model().n_post as u64,
        _ => 0,
    };
    let mut shadow_hits = Vec::new();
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
        if shadow_detector.step(&state).decision == 1 {
            shadow_hits.push(state.seq);
        }
    }
    let shadow = results
        .iter()
        .map(|r: &PressResult| {
            shadow_hits
                .iter()
                .copied()
                .find(|&k| (r.start_seq..=r.stop_seq + n_post).contains(&k))
        })
        .collect();
    Ok(PressSim {
        presses: presses(&results, &truths, cfg.dt(), n_pre),
        results,
        truths,
        cycles,
        safe_stops,
        detections: detector.detections(),
        shadow,
        window: (n_pre as i64, n_post as i64),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_press_task_stops_each_snapping_part_on_its_snap() {
        let cfg = crate::fixtures::press_scenario();
        let sim = run(&cfg, 250 * 160).unwrap();
        let (n_pre, n_post) = sim.window;
        assert_eq!(sim.window, (5, 3));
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
        // The RNN that ended the presses against the torque-rate detector
        // run beside it over the same states.
        let rnn = sim.detections_that_ended_presses();
        let w = (n_pre, n_post);
        let rnn = DetectorScore::of(&sim.results, &sim.truths, &rnn, w);
        let rate = DetectorScore::of(&sim.results, &sim.truths, &sim.shadow, w);
        println!("rnn {rnn:?}\ntorque-rate {rate:?}");
        assert_eq!((rnn.detected, rnn.false_alarms), (rnn.snaps, 0));
        assert!(
            rate.detected < rnn.detected || rate.false_alarms > 0,
            "{rate:?}"
        );
        // Deterministic.
        let again = run(&cfg, 250 * 20).unwrap();
        assert_eq!(again.results[..], sim.results[..again.results.len()]);
    }
}
