//! Snap-fit detection from joint torques (Paper III of the thesis): the
//! 7-unit recurrent network, its model file, live detection over a stream
//! of joint states, the labelled windows, training by Adam on a weighted
//! cross-entropy, the paper's search for the window, and synthetic presses
//! to train on.
//!
//! Everything here is pure: no IPC, no clock; files only in
//! [`model::Model::load`] and [`model::Model::save`].

pub mod dataset;
pub mod detector;
pub mod kinematics;
pub mod labels;
pub mod metrics;
pub mod model;
pub mod physics;
pub mod rnn;
pub mod search;
pub mod suggest;
pub mod synth;
pub mod train;
