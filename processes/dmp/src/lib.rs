//! dmp: answers every measured state with a motion reference.
//!
//! The core [`generator::Generator`] is pure: it maps a [`JointState`] to a
//! [`MotionReference`] with no IPC, clock or allocation.
//!
//! [`JointState`]: shared_types::JointState
//! [`MotionReference`]: shared_types::MotionReference

pub mod generator;
