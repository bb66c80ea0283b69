//! What the launcher hands to a new instance of a process: a restart, or a
//! hot swap's successor. One typed value in one environment variable, so
//! the launcher knows no process's private variables and a process reads
//! what it was handed through [`crate::ProcessContext::handover`].
//!
//! Which parts a process takes is declared in its config section
//! (`handover = ["motion"]`, `["model"]`).

use serde::{Deserialize, Serialize};

/// The environment variable that carries a [`Handover`] (TOML).
pub const HANDOVER_ENV: &str = "SNAPCELL_HANDOVER";

/// Everything a new instance is handed.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Handover {
    /// Model generation of this instance (0 at start, +1 per hot swap).
    #[serde(default)]
    pub generation: u32,
    /// The model swapped in (`handover = ["model"]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model: Option<ModelHandover>,
    /// Where the task sequence stood (`handover = ["motion"]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub motion: Option<MotionHandover>,
}

/// A swapped-in model: its file and the text the launcher checked (so a
/// restart runs the same model even if the file changed or went away).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelHandover {
    /// Absolute path of the model file.
    pub path: String,
    /// Its text as checked.
    pub text: String,
}

/// The progress of the task sequence when the generator died.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MotionHandover {
    /// Index of the running primitive (config tasks first, then the queued).
    pub primitive: u32,
    /// Absolute paths of the DMP files queued at run time, in order.
    #[serde(default)]
    pub queued: Vec<String>,
}

impl Handover {
    /// Whether there is nothing to hand on.
    pub fn is_empty(&self) -> bool {
        *self == Handover::default()
    }

    /// The text for [`HANDOVER_ENV`].
    pub fn to_env(&self) -> String {
        toml::to_string(self).expect("a Handover always serialises")
    }

    /// Parses the text of [`HANDOVER_ENV`].
    pub fn from_env_text(text: &str) -> Result<Self, String> {
        toml::from_str(text).map_err(|e| format!("${HANDOVER_ENV}: {}", e.message()))
    }

    /// The hand-over of this process: from [`HANDOVER_ENV`], or empty.
    pub fn from_process_env() -> Result<Self, String> {
        match std::env::var(HANDOVER_ENV) {
            Ok(text) => Self::from_env_text(&text),
            Err(_) => Ok(Self::default()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_names_the_variable_on_bad_text() {
        let h = Handover {
            generation: 3,
            model: Some(ModelHandover {
                path: "/m.toml".into(),
                text: "a = 1\n\"quoted\"".into(),
            }),
            motion: Some(MotionHandover {
                primitive: 2,
                queued: vec!["/a.json".into()],
            }),
        };
        assert_eq!(Handover::from_env_text(&h.to_env()).unwrap(), h);
        assert!(Handover::default().is_empty());
        assert_eq!(
            Handover::from_env_text(&Handover::default().to_env()).unwrap(),
            Handover::default()
        );
        let e = Handover::from_env_text("generation = 'x'").unwrap_err();
        assert!(e.starts_with("$SNAPCELL_HANDOVER"), "{e}");
        let e = Handover::from_env_text("bogus = 1").unwrap_err();
        assert!(e.contains("bogus"), "{e}");
    }
}
