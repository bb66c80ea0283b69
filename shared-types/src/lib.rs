//! The snapcell wire contract.
//!
//! Every sample that crosses a process boundary is defined here exactly once:
//! `#[repr(C)]`, fixed size, [`ZeroCopySend`](iceoryx2::prelude::ZeroCopySend)
//! with an explicit, versioned type name. Service names and the QoS of every
//! service live beside them in [`services`], so no process can open a service
//! with settings that differ from another's.

pub mod fixed_str;
pub mod samples;
pub mod services;

pub use fixed_str::FixedStr;
pub use samples::*;
pub use services::{Qos, ServiceKind, Topic};

/// The largest number of joints a sample can carry. A cell configures 6 or 7
/// (or fewer for tests); the joint count travels in every sample.
pub const MAX_JOINTS: usize = 7;

// The config crate (which has no IPC) checks joint and process counts
// against its own copies of these bounds: they must agree.
const _: () = assert!(MAX_JOINTS == cell_config::MAX_JOINTS);
const _: () = assert!(MAX_PROCESSES == cell_config::MAX_PROCESSES);

/// The largest number of supervised processes a [`CellStatus`] can describe.
pub const MAX_PROCESSES: usize = 16;
