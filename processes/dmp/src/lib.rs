//! dmp: answers every measured state with a motion reference.
//!
//! The core [`generator::Generator`] is pure: it maps a [`JointState`] to a
//! [`MotionReference`] with no IPC, clock or allocation.
//!
//! [`JointState`]: shared_types::JointState
//! [`MotionReference`]: shared_types::MotionReference

pub mod generator;
pub mod press;
pub mod program;
pub mod resume;
pub mod sequencer;

use press::{Action, PressSpec, RetractSpec};
use runtime::config::TaskKind;
use sequencer::{Primitive, Step};

/// Loads the steps of the task sequence: the DMP files of its `dmp` steps
/// (validated: a bad file stops the process with a message naming the
/// file and the field) and the parameters of its presses and retracts.
pub fn load_steps(cfg: &runtime::CellConfig) -> Result<Vec<Step>, String> {
    let n = cfg.robot.joints as usize;
    let tasks = &cfg.dmp.tasks;
    let action = |i: usize, key: &str, a: &Option<String>| -> Result<Action, String> {
        match a.as_deref() {
            None | Some("next") => Ok(Action::Next),
            Some("stop") => Ok(Action::Stop),
            Some(name) => tasks
                .iter()
                .position(|t| t.name == name)
                .map(Action::Goto)
                .ok_or_else(|| format!("dmp.tasks[{i}].{key}: no step is named '{name}'")),
        }
    };
    tasks
        .iter()
        .enumerate()
        .map(|(i, t)| {
            Ok(match t.kind {
                TaskKind::Dmp => {
                    let file = t.file.as_ref().ok_or_else(|| {
                        format!("dmp.tasks[{i}].file: a dmp step needs a DMP file")
                    })?;
                    let mut dmp = motion::file::load_expecting(file, n)
                        .map_err(|e| format!("dmp.tasks[{i}] ('{}'): {e}", t.name))?;
                    if let Some(g) = &t.goal {
                        dmp.set_goal(g)
                            .map_err(|e| format!("dmp.tasks[{i}].goal: {e}"))?;
                    }
                    Step::Dmp(Primitive {
                        name: t.name.clone(),
                        dmp,
                    })
                }
                TaskKind::Press => Step::Press {
                    name: t.name.clone(),
                    spec: PressSpec {
                        direction: t.press_direction(),
                        speed: t.speed_m_s(),
                        timeout_s: t.timeout(),
                        guard_nm: t.guard(),
                        blank_s: t.blank(),
                        on_snap: action(i, "on_snap", &t.on_snap)?,
                        on_timeout: action(i, "on_timeout", &t.on_timeout)?,
                        on_guard: action(i, "on_guard", &t.on_guard)?,
                    },
                },
                TaskKind::Retract => Step::Retract {
                    name: t.name.clone(),
                    spec: RetractSpec {
                        speed: t.speed_m_s(),
                    },
                },
            })
        })
        .collect()
}

/// The name of a primitive queued from a DMP file: its file stem, or for
/// the file of a library entry (`LIBRARY/NAME/dmp.json`) the entry's name.
pub fn dmp_name(path: &str) -> String {
    let p = std::path::Path::new(path);
    let of = |s: &std::ffi::OsStr| s.to_string_lossy().into_owned();
    if p.file_name()
        .is_some_and(|f| f == motion::library::DMP_FILE)
        && let Some(entry) = p.parent().and_then(std::path::Path::file_name)
    {
        return of(entry);
    }
    p.file_stem().map_or_else(|| path.to_string(), of)
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_library_entry_is_named_by_its_entry() {
        assert_eq!(super::dmp_name("/lib/place-A0/dmp.json"), "place-A0");
        assert_eq!(super::dmp_name("config/dmp/reach7.json"), "reach7");
    }
}
