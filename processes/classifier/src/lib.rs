//! classifier: snap-fit detection from joint torques, off the 250 Hz path.
//!
//! Two detectors: the customary criterion, a threshold on the torque rate
//! |dτ/dt| of any joint, and the recurrent network of Paper III (crate
//! `snapfit`), loaded from a model file. The launcher hot-swaps a new
//! model by starting a classifier with [`MODEL_ENV`] and
//! [`GENERATION_ENV`] next to the running one.

pub mod detector;
pub mod program;
pub mod torque_rate;

/// A model file that overrides `classifier.model` (set on a hot swap).
pub const MODEL_ENV: &str = "SNAPCELL_CLASSIFIER_MODEL";
/// The text of that file as the launcher checked it: a classifier started
/// or restarted after a swap runs exactly this, even if the file changed.
pub const MODEL_TEXT_ENV: &str = "SNAPCELL_CLASSIFIER_MODEL_TOML";
/// The model generation this classifier publishes (0 at start, +1 per swap).
pub const GENERATION_ENV: &str = "SNAPCELL_MODEL_GENERATION";
