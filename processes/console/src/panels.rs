//! The console's text panels: the task step, how the last press ended
//! (with its delay from the simulator's true snap where there is one), and
//! the recording. Pure: built from the samples, rendered by [`crate::tui`].

use std::collections::VecDeque;

use shared_types::{CellStatus, PressResult, SnapTruth, StepKind, TaskStep};

/// True snaps kept for matching with the press results.
const TRUTHS: usize = 16;

/// States after a press's stop in which its true snap may still lie (a
/// detection inside the positive window may come a few states before the
/// snap's peak, whose truth robot-io publishes when the drop starts).
const LATE_SNAP: u64 = 25;

/// The last press and the truth to judge it by.
#[derive(Debug, Clone, Default)]
pub struct Presses {
    snaps: VecDeque<u64>,
    /// Whether any ground truth came (a simulated part under the tool).
    truth: bool,
    last: Option<PressResult>,
    last_snap: Option<u64>,
    /// Press results taken.
    pub count: u64,
}

impl Presses {
    /// Takes an event of the simulated part.
    pub fn on_truth(&mut self, t: &SnapTruth) {
        self.truth = true;
        if t.event != SnapTruth::SNAP {
            return;
        }
        if self.snaps.len() == TRUTHS {
            self.snaps.pop_front();
        }
        self.snaps.push_back(t.state_seq);
        // A true snap that comes after the press it ended.
        if let Some(r) = &self.last
            && self.last_snap.is_none()
            && (r.start_seq..=r.stop_seq + LATE_SNAP).contains(&t.state_seq)
        {
            self.last_snap = Some(t.state_seq);
        }
    }

    /// Takes how a press ended.
    pub fn on_result(&mut self, r: &PressResult) {
        self.count += 1;
        self.last = Some(*r);
        self.last_snap = self
            .snaps
            .iter()
            .copied()
            .find(|&s| (r.start_seq..=r.stop_seq + LATE_SNAP).contains(&s));
    }

    /// The last press's result.
    pub fn last(&self) -> Option<&PressResult> {
        self.last.as_ref()
    }

    /// The last press: `press #18: snap after 3.42 s, stopped 2 samples
    /// after the true snap (detected at +1), generation 1`; `dt` converts
    /// samples to seconds.
    pub fn line(&self, dt: f64) -> String {
        let Some(r) = &self.last else {
            return "last press: none yet".into();
        };
        let secs = r.stop_seq.saturating_sub(r.start_seq) as f64 * dt;
        let mut s = format!(
            "last press #{}: {} after {secs:.2} s",
            r.index + 1,
            r.outcome_name()
        );
        let delay = |to: u64, from: u64| to as i64 - from as i64;
        match (r.outcome, self.last_snap) {
            (PressResult::SNAP, Some(t)) => s.push_str(&format!(
                ", stopped {:+} samples from the true snap (detected at {:+}), generation {}",
                delay(r.stop_seq, t),
                delay(r.detection_seq, t),
                r.generation
            )),
            (PressResult::SNAP, None) if self.truth => s.push_str(&format!(
                ", generation {}: a false alarm (the part did not snap)",
                r.generation
            )),
            (PressResult::SNAP, None) => s.push_str(&format!(
                ", generation {} (no ground truth: delay unknown)",
                r.generation
            )),
            (PressResult::GUARD, snap) => {
                s.push_str(&format!(
                    " (joint {} changed {:.2} Nm)",
                    r.guard_joint + 1,
                    r.guard_torque
                ));
                if let Some(t) = snap {
                    s.push_str(&format!(
                        "; the part snapped {} samples before: missed",
                        delay(r.stop_seq, t)
                    ));
                } else if self.truth {
                    s.push_str("; the part did not snap");
                }
            }
            _ => {}
        }
        s
    }
}

/// The task step line: `step 1/2 'press' (press) · press #18 running`.
pub fn step_line(step: Option<&TaskStep>) -> String {
    let Some(t) = step else {
        return "task: no step (dmp runs no task list)".into();
    };
    let kind = t
        .step_kind()
        .map_or_else(|| format!("unknown({})", t.kind), |k| k.to_string());
    let mut s = format!(
        "{} {}/{} '{}' ({kind})",
        if t.done != 0 {
            "task done at step"
        } else {
            "step"
        },
        t.index + 1,
        t.count,
        t.name.as_str()
    );
    if t.done == 0 && t.step_kind() == Some(StepKind::Press) {
        s.push_str(&format!(" · press #{} running", t.presses + 1));
    }
    s.push_str(&format!(" · {} presses ended", t.presses));
    s
}

/// The recording line: the one being written, or the last one and how to
/// start one.
pub fn recording_line(status: Option<&CellStatus>, key: char) -> String {
    let Some(s) = status else {
        return "recording: unknown (no cell status yet)".into();
    };
    if let Some(r) = s.recordings.active() {
        return format!(
            "● REC '{}': {}, {} messages, {} bytes · {key} stops it",
            r.name.as_str(),
            r.state_name(),
            r.messages,
            r.bytes
        );
    }
    match s.recordings.list().last() {
        Some(r) => format!(
            "not recording · last '{}': {}, {} messages, {}{} · {key} starts one",
            r.name.as_str(),
            r.state_name(),
            r.messages,
            r.file.as_str(),
            if r.reason.is_empty() {
                String::new()
            } else {
                format!(": {}", r.reason.as_str())
            }
        ),
        None => format!("not recording · {key} starts a recording"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::{FixedStr, Recording, RecordingState};

    fn result(outcome: u32, start: u64, stop: u64) -> PressResult {
        PressResult {
            index: 17,
            outcome,
            start_seq: start,
            stop_seq: stop,
            detection_seq: stop - 1,
            generation: 1,
            guard_joint: 1,
            guard_torque: 6.1234,
            ..PressResult::default()
        }
    }

    fn truth(event: u32, seq: u64) -> SnapTruth {
        SnapTruth {
            event,
            state_seq: seq,
            ..SnapTruth::default()
        }
    }

    #[test]
    fn a_press_is_judged_by_the_true_snap_inside_it() {
        let mut p = Presses::default();
        assert_eq!(p.line(0.004), "last press: none yet");
        // Without truth: the delay is unknown.
        p.on_result(&result(PressResult::SNAP, 1000, 1500));
        assert_eq!(
            p.line(0.004),
            "last press #18: snap after 2.00 s, generation 1 (no ground truth: delay unknown)"
        );
        // A snap before this press does not count; the one inside does.
        p.on_truth(&truth(SnapTruth::CONTACT, 1200));
        p.on_truth(&truth(SnapTruth::SNAP, 900));
        p.on_truth(&truth(SnapTruth::SNAP, 1497));
        p.on_result(&result(PressResult::SNAP, 1000, 1500));
        assert_eq!(
            p.line(0.004),
            "last press #18: snap after 2.00 s, stopped +3 samples from the true snap (detected at +2), generation 1"
        );
        // A detection ahead of the peak: the truth comes after the result.
        p.on_result(&result(PressResult::SNAP, 2000, 2500));
        assert!(p.line(0.004).contains("false alarm"), "{}", p.line(0.004));
        p.on_truth(&truth(SnapTruth::SNAP, 2502));
        assert!(
            p.line(0.004)
                .contains("stopped -2 samples from the true snap (detected at -3)"),
            "{}",
            p.line(0.004)
        );
        // A guard: a touch, and a snap the detector missed.
        p.on_result(&result(PressResult::GUARD, 3000, 4000));
        assert_eq!(
            p.line(0.004),
            "last press #18: guard after 4.00 s (joint 2 changed 6.12 Nm); the part did not snap"
        );
        p.on_truth(&truth(SnapTruth::SNAP, 3800));
        p.on_result(&result(PressResult::GUARD, 3000, 4000));
        assert!(
            p.line(0.004)
                .ends_with("the part snapped 200 samples before: missed")
        );
        p.on_result(&result(PressResult::TIMEOUT, 5000, 7000));
        assert_eq!(p.line(0.004), "last press #18: timeout after 8.00 s");
        assert_eq!(p.count, 6);
    }

    #[test]
    fn the_step_and_the_recording_lines() {
        assert_eq!(step_line(None), "task: no step (dmp runs no task list)");
        let mut t = TaskStep {
            index: 0,
            count: 2,
            kind: StepKind::Press.code(),
            presses: 17,
            name: FixedStr::new("press"),
            ..TaskStep::default()
        };
        assert_eq!(
            step_line(Some(&t)),
            "step 1/2 'press' (press) · press #18 running · 17 presses ended"
        );
        t.index = 1;
        t.kind = StepKind::Retract.code();
        t.name = FixedStr::new("retract");
        t.presses = 18;
        assert_eq!(
            step_line(Some(&t)),
            "step 2/2 'retract' (retract) · 18 presses ended"
        );
        t.done = 1;
        assert!(step_line(Some(&t)).starts_with("task done at step 2/2 'retract'"));

        assert!(recording_line(None, 'R').contains("no cell status"));
        let mut s = CellStatus::default();
        assert_eq!(
            recording_line(Some(&s), 'R'),
            "not recording · R starts a recording"
        );
        s.recordings.push(Recording {
            name: FixedStr::new("r1"),
            file: FixedStr::new("/rec/r1.mcap.part"),
            state: RecordingState::Recording.code(),
            messages: 1200,
            bytes: 56_000,
            ..Recording::default()
        });
        assert_eq!(
            recording_line(Some(&s), 'R'),
            "● REC 'r1': recording, 1200 messages, 56000 bytes · R stops it"
        );
        let r = s.recordings.get_mut("r1").unwrap();
        r.state = RecordingState::Done.code();
        r.file = FixedStr::new("/rec/r1.mcap");
        assert_eq!(
            recording_line(Some(&s), 'R'),
            "not recording · last 'r1': done, 1200 messages, /rec/r1.mcap · R starts one"
        );
    }
}
