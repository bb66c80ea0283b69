//! The assembly task's detection latency in `snapcell bench` (a config
//! with press steps): from the part's true snap to the press step's stop,
//! in samples, in the live cell of the bench's first run and in one process
//! over as many cycles, beside the torque-rate detector over the same
//! states, and what the classifier cost the machine meanwhile.

use runtime::config::{CellConfig, Role, TaskKind};
use serde::{Deserialize, Serialize};
use supervisor::report::{PressSummary, RunReport};

use crate::press_sim::{self, DetectorScore};

/// The paper's detection delay (Paper III): 3 samples at 250 Hz (12 ms),
/// against more than 40 ms for the earlier force-sensor method.
pub const PAPER_DELAY_SAMPLES: i64 = 3;

/// The detection part of a bench report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DetectionBench {
    /// The detector's positive window: samples before and after the true
    /// snap that count as detecting it (n_pre, n_post).
    pub window: (i64, i64),
    /// One sample (ms).
    pub sample_ms: f64,
    /// The paper's detection delay (samples).
    pub paper_delay_samples: i64,
    /// The live cell (the bench's first run): its presses in figures.
    pub live: Option<PressSummary>,
    /// The classifier's CPU over that run, as a share of one core (%): the
    /// run is the press task throughout (approach, press, retract).
    pub classifier_cpu_percent: Option<f64>,
    /// The same task in one process over as many cycles (deterministic).
    pub in_process: PressSummary,
    /// The model in one process, scored against the truth.
    pub in_process_rnn: DetectorScore,
    /// The torque-rate detector run beside it over the same states.
    pub in_process_torque_rate: DetectorScore,
}

impl DetectionBench {
    /// Whether every true snap of the live run ended its press within
    /// n_post + 1 samples after the snap, with no false alarm; `None`
    /// without a live run that had true snaps.
    pub fn target_met(&self) -> Option<bool> {
        let live = self.live.as_ref().filter(|l| l.true_snaps > 0)?;
        let within = live
            .stop_delay_samples
            .is_some_and(|d| d.max <= self.window.1 + 1 && d.min >= -self.window.0);
        Some(within && live.missed_snaps == 0 && live.false_alarm == 0)
    }
}

/// Whether `cfg` runs press steps (the bench then measures detection).
pub fn has_presses(cfg: &CellConfig) -> bool {
    cfg.dmp.tasks.iter().any(|t| t.kind == TaskKind::Press)
}

/// The detection bench of `cfg` over `cycles` in-process cycles, with the
/// live run `live` (the bench's first) when there is one.
pub fn measure(
    cfg: &CellConfig,
    cycles: usize,
    live: Option<&RunReport>,
) -> Result<DetectionBench, String> {
    let sim = press_sim::run(cfg, cycles)?;
    let rnn = sim.detections_that_ended_presses();
    let window = sim.window;
    let classifier = cfg.process_with_role(Role::Classifier).map(|(n, _)| n);
    Ok(DetectionBench {
        window,
        sample_ms: cfg.dt() * 1e3,
        paper_delay_samples: PAPER_DELAY_SAMPLES,
        live: live.and_then(|r| PressSummary::of(&r.presses)),
        classifier_cpu_percent: live.and_then(|r| {
            r.processes
                .iter()
                .find(|p| Some(p.name.as_str()) == classifier)
                .map(|p| p.cpu_percent)
        }),
        in_process: PressSummary::of(&sim.presses).unwrap_or_default(),
        in_process_rnn: DetectorScore::of(&sim.results, &sim.truths, &rnn, window),
        in_process_torque_rate: DetectorScore::of(&sim.results, &sim.truths, &sim.shadow, window),
    })
}

/// The summary's lines.
pub fn summary(d: &DetectionBench) -> String {
    let spread = |s: &PressSummary| match s.stop_delay_samples {
        Some(x) => format!(
            "p50 {} max {} (min {}) = p50 {:.0} ms max {:.0} ms",
            x.p50,
            x.max,
            x.min,
            x.p50 as f64 * d.sample_ms,
            x.max as f64 * d.sample_ms
        ),
        None => "none stopped on a snap".to_string(),
    };
    let counts = |s: &PressSummary| {
        format!(
            "{} presses, {} true snaps, {} stopped on their snap, {} missed, {} false alarms, {} guard, {} timeout",
            s.presses, s.true_snaps, s.snap, s.missed_snaps, s.false_alarm, s.guard, s.timeout
        )
    };
    let mut out = format!(
        "detection, true snap -> press stop (samples of {:.0} ms; window -{}..+{}; the paper: {} samples = {:.0} ms):\n",
        d.sample_ms,
        d.window.0,
        d.window.1,
        d.paper_delay_samples,
        d.paper_delay_samples as f64 * d.sample_ms
    );
    match &d.live {
        Some(l) => out.push_str(&format!(
            "  live:       {}; {}{}\n",
            spread(l),
            counts(l),
            d.classifier_cpu_percent
                .map_or_else(String::new, |c| format!(
                    "; classifier CPU {c:.1} % of a core"
                ))
        )),
        None => out.push_str("  live:       no press ran\n"),
    }
    out.push_str(&format!(
        "  in process: {}; {}\n",
        spread(&d.in_process),
        counts(&d.in_process)
    ));
    let score = |name: &str, s: &DetectorScore| {
        let mid = s.delays.get(s.delays.len() / 2);
        format!(
            "  {name}: detected {} of {} snaps, {} false alarms{}\n",
            s.detected,
            s.snaps,
            s.false_alarms,
            match (mid, s.delays.last()) {
                (Some(m), Some(x)) => format!(", detection - snap p50 {m} max {x}"),
                _ => String::new(),
            }
        )
    };
    out.push_str(&score("in process, RNN        ", &d.in_process_rnn));
    out.push_str(&score(
        "same states, torque-rate",
        &d.in_process_torque_rate,
    ));
    if let Some(ok) = d.target_met() {
        out.push_str(&format!(
            "every live snap stopped within n_post + 1 = {} samples, no false alarm: {}\n",
            d.window.1 + 1,
            if ok { "met" } else { "NOT met" }
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_in_process_detection_matches_the_press_runs_figures() {
        let cfg = crate::fixtures::press_scenario();
        assert!(has_presses(&cfg));
        let d = measure(&cfg, 250 * 40, None).unwrap();
        assert_eq!(d.window, (5, 3));
        assert!(d.live.is_none() && d.target_met().is_none());
        let p = &d.in_process;
        assert!(p.true_snaps >= 8, "{p:?}");
        assert_eq!((p.missed_snaps, p.false_alarm), (0, 0), "{p:?}");
        assert_eq!(d.in_process_rnn.detected, p.true_snaps);
        let s = p.stop_delay_samples.unwrap();
        assert!(s.max <= 4 && s.min >= -5, "{s:?}");
        let text = summary(&d);
        assert!(text.contains("live:       no press ran"), "{text}");
        assert!(text.contains("the paper: 3 samples = 12 ms"), "{text}");
    }

    #[test]
    fn the_target_needs_every_live_snap_in_time_and_no_false_alarm() {
        let cfg = crate::fixtures::press_scenario();
        let mut d = measure(&cfg, 250 * 10, None).unwrap();
        let good = d.in_process.clone();
        d.live = Some(good.clone());
        assert_eq!(d.target_met(), Some(good.missed_snaps == 0));
        let mut late = good.clone();
        late.stop_delay_samples.as_mut().unwrap().max = 5;
        d.live = Some(late);
        assert_eq!(d.target_met(), Some(false));
        let mut alarm = good;
        alarm.false_alarm = 1;
        d.live = Some(alarm);
        assert_eq!(d.target_met(), Some(false));
    }
}
