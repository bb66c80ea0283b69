//! The snapcell process SDK.
//!
//! What a user needs to write a process of the cell (their own detector, say):
//! [`ipc`] ports with safe QoS, the event-driven cycle loop with heartbeat and
//! readiness in [`process`], termination handling in [`signals`], real-time
//! options in [`rt`], the cell config in [`config`], log output that never
//! blocks in [`log_output`], and the clock and latency statistics the 250 Hz
//! path uses. Where a cell's files live and who may own them is
//! [`cell_dir`]; one launcher per instance is [`instance_lock`]; whom a
//! consumer takes samples from is [`trust`].

pub mod cell_dir;
pub mod cleanup;
pub mod clock;
/// The cell config: the `cell-config` crate (no IPC), re-exported so that
/// `runtime::config::X` paths keep working.
pub use cell_config as config;
pub mod handover;
pub mod instance_lock;
pub mod ipc;
pub mod log_output;
pub mod path_memory;
pub mod process;
pub mod rt;
pub mod signals;
pub mod stats;
pub mod testing;
pub mod trust;

pub use config::CellConfig;
pub use ipc::{CellNode, IpcError, Pub, Sub};
pub use process::{Flow, HopStamps, ProcessContext, ProcessError, Wake};
