//! classifier: snap-fit detection from joint torques, off the 250 Hz path.
//!
//! The first detector is the customary criterion the RNN of Paper III is
//! compared with: a threshold on the torque rate |dτ/dt| of any joint.

pub mod torque_rate;
