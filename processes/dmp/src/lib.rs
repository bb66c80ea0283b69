//! dmp: answers every measured state with a motion reference.
//!
//! The core [`generator::Generator`] is pure: it maps a [`JointState`] to a
//! [`MotionReference`] with no IPC, clock or allocation.
//!
//! [`JointState`]: shared_types::JointState
//! [`MotionReference`]: shared_types::MotionReference

pub mod generator;
pub mod program;
pub mod resume;
pub mod sequencer;

use sequencer::Primitive;

/// Loads the DMP files of the task sequence (validated: a bad file stops
/// the process with a message naming the file and the field).
pub fn load_primitives(cfg: &runtime::CellConfig) -> Result<Vec<Primitive>, String> {
    let n = cfg.robot.joints as usize;
    cfg.dmp
        .tasks
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let mut dmp = motion::file::load_expecting(&t.file, n)
                .map_err(|e| format!("dmp.tasks[{i}] ('{}'): {e}", t.name))?;
            if let Some(g) = &t.goal {
                dmp.set_goal(g)
                    .map_err(|e| format!("dmp.tasks[{i}].goal: {e}"))?;
            }
            Ok(Primitive {
                name: t.name.clone(),
                dmp,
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
