//! Handing the task sequence's progress to a restarted dmp.
//!
//! dmp is critical: when it dies the arm goes into safe stop and the
//! launcher restarts it. The launcher watches `MotionReference` (which
//! primitive runs) and remembers the primitives queued by `snapcell ctl dmp
//! run`; it hands both to the new dmp ([`Resume`], the motion part of the
//! SDK's hand-over). The new dmp then
//! carries on with the primitive that was running, from where the arm is,
//! instead of starting the sequence anew (which would drive a finished arm
//! back to the first goal).

use runtime::config::DmpMode;

use crate::generator::Mode;
use crate::sequencer::{Primitive, Step};

/// Where a task sequence stood when its dmp died: the launcher's
/// hand-over (`handover = ["motion"]` in the dmp's config section).
pub use runtime::handover::MotionHandover as Resume;

/// The generator's mode at start: hold, the sine jog, or the task
/// sequence of the config, and with `resume` the sequence its predecessor
/// ran (config tasks, then the queued files), at the primitive it ran.
///
/// A config task that fails to load is an error (the config was checked,
/// so the file changed). A queued file that fails to load ends the list
/// there (the ones after it are not run either, so indices keep their
/// meaning); the error is returned beside the mode, to be logged.
pub fn initial_mode(
    cfg: &runtime::CellConfig,
    resume: Option<&Resume>,
) -> Result<(Mode, Option<String>), String> {
    let tasks = if cfg.dmp.mode == DmpMode::Tasks {
        crate::load_steps(cfg)?
    } else {
        Vec::new()
    };
    let mut primitives = tasks;
    let mut warning = None;
    if let Some(r) = resume {
        let n = cfg.robot.joints as usize;
        for path in &r.queued {
            match motion::file::load_expecting(path, n) {
                Ok(dmp) => primitives.push(Step::Dmp(Primitive {
                    name: crate::dmp_name(path),
                    dmp,
                })),
                Err(e) => {
                    warning = Some(format!(
                        "resuming: {e}; the primitives queued from it on are dropped"
                    ));
                    break;
                }
            }
        }
    }
    if let Some(r) = resume
        && r.primitive as usize >= primitives.len()
    {
        // Only a list cut short by a bad queued file ends before the
        // running primitive: never drive the arm back to an earlier goal.
        let why = format!(
            "resuming: primitive {} of {} is gone; holding where the arm is",
            r.primitive + 1,
            primitives.len()
        );
        return Ok((
            Mode::Hold,
            Some(warning.map_or(why.clone(), |w| format!("{w}; {why}"))),
        ));
    }
    if primitives.is_empty() {
        return Ok((Mode::from_config(cfg, Vec::new()), warning));
    }
    let mut seq = crate::generator::sequencer(cfg, primitives);
    if let Some(r) = resume {
        seq.resume_at(r.primitive as usize);
    }
    Ok((Mode::Tasks(Box::new(seq)), warning))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::generator::Generator;
    use shared_types::{JointState, RobotMode};

    const REACH7: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config/dmp/reach7.json");

    fn config(mode: &str, tasks: &str) -> runtime::CellConfig {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../config/cell.toml"
        ))
        .unwrap()
        .replace(
            "mode = \"hold\"",
            &format!("mode = \"{mode}\"\ntasks = [{tasks}]"),
        );
        runtime::CellConfig::parse(&text, "cell.toml").unwrap()
    }

    fn state(seq: u64, q: [f64; 7]) -> JointState {
        let mut s = JointState::zeroed(7);
        s.seq = seq;
        s.q[..7].copy_from_slice(&q);
        s.mode = RobotMode::Running.code();
        s
    }

    const HOME: [f64; 7] = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7];
    const GOAL: [f64; 7] = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];

    #[test]
    fn the_mode_is_the_configs() {
        let sine = config("sine", "");
        match Mode::from_config(&sine, Vec::new()) {
            Mode::Sine { amplitude, period } => {
                assert_eq!(period, sine.dmp.sine_period_s);
                assert_eq!(amplitude[..7], [sine.dmp.sine_amplitude[0]; 7]);
            }
            other => panic!("{other:?}"),
        }
        assert!(matches!(
            Mode::from_config(&config("hold", ""), Vec::new()),
            Mode::Hold
        ));
        let tasks = config(
            "tasks",
            &format!("{{ name = \"there\", file = \"{REACH7}\" }}"),
        );
        // Without primitives (none loaded) a task sequence holds.
        assert!(matches!(Mode::from_config(&tasks, Vec::new()), Mode::Hold));
        let prims = crate::load_steps(&tasks).unwrap();
        match Mode::from_config(&tasks, prims) {
            Mode::Tasks(seq) => assert_eq!(seq.len(), 1),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn a_resumed_sequence_starts_at_its_primitive_from_where_the_arm_is() {
        let tasks = format!(
            "{{ name = \"there\", file = \"{REACH7}\" }}, {{ name = \"back\", file = \"{REACH7}\", goal = {HOME:?} }}"
        );
        let cfg = config("tasks", &tasks);
        // Fresh: the first primitive ("there") from the home pose.
        let (mode, _) = initial_mode(&cfg, None).unwrap();
        let mut g = Generator::new(mode);
        let r = g.step(&state(1, HOME));
        assert_eq!((r.primitive, g.progress().unwrap().1), (0, "there"));
        // Resumed at 1 with the arm at the first goal: "back", starting there.
        let resume = Resume {
            primitive: 1,
            queued: vec![],
        };
        let (mode, warning) = initial_mode(&cfg, Some(&resume)).unwrap();
        assert!(warning.is_none());
        let mut g = Generator::new(mode);
        let r = g.step(&state(1, GOAL));
        assert_eq!((r.primitive, g.progress().unwrap().1), (1, "back"));
        for j in 0..7 {
            assert!((r.y[j] - GOAL[j]).abs() < 1e-3, "no jump on joint {j}");
        }
        // A finished sequence (Done reports the last primitive) resumes at
        // its last primitive from the arm at its goal: it holds there (4.6 τ
        // to done).
        let resume = Resume {
            primitive: 1,
            queued: vec![],
        };
        let (mode, _) = initial_mode(&cfg, Some(&resume)).unwrap();
        let mut g = Generator::new(mode);
        for k in 1..1400 {
            let last = g.step(&state(k, HOME));
            assert_eq!(last.primitive, 1);
            for j in 0..7 {
                assert!((last.y[j] - HOME[j]).abs() < 1e-9, "joint {j} moved");
            }
        }
        assert!(g.is_done());
    }

    #[test]
    fn queued_primitives_are_reloaded_and_a_bad_one_ends_the_list() {
        let cfg = config("hold", "");
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad.json");
        std::fs::write(&bad, "{ truncated").unwrap();
        let resume = Resume {
            primitive: 1,
            queued: vec![
                REACH7.into(),
                REACH7.into(),
                bad.display().to_string(),
                REACH7.into(),
            ],
        };
        let (mode, warning) = initial_mode(&cfg, Some(&resume)).unwrap();
        let w = warning.expect("the bad file is reported");
        assert!(w.contains("bad.json"), "{w}");
        let mut g = Generator::new(mode);
        g.step(&state(1, GOAL));
        let (i, name, n) = g.progress().unwrap();
        assert_eq!((i, name, n), (1, "reach7", 2));
        // A list cut before the running primitive holds, never goes back.
        let past = Resume {
            primitive: 3,
            ..resume.clone()
        };
        let (mode, warning) = initial_mode(&cfg, Some(&past)).unwrap();
        assert!(matches!(mode, Mode::Hold));
        let w = warning.unwrap();
        assert!(
            w.contains("bad.json") && w.contains("primitive 4 of 2 is gone"),
            "{w}"
        );
        // Without a resume, or with nothing to resume, hold stays hold.
        let (mode, _) = initial_mode(&cfg, None).unwrap();
        assert!(matches!(mode, Mode::Hold));
        let (mode, _) = initial_mode(&cfg, Some(&Resume::default())).unwrap();
        assert!(matches!(mode, Mode::Hold));
    }
}
