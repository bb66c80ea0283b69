//! classifier: snap-fit detection from joint torques, off the 250 Hz path.
//!
//! Two detectors: the customary criterion, a threshold on the torque rate
//! |dτ/dt| of any joint, and the recurrent network of Paper III (crate
//! `snapfit`), loaded from a model file. The launcher hot-swaps a new
//! model by starting a classifier next to the running one and handing it
//! the model and its generation (`runtime::handover`). A backend without
//! torques (ABB EGM) gets no decisions: the status says "no torque input"
//! ([`classify`]).

pub mod classify;
pub mod detector;
pub mod program;
pub mod torque_rate;
