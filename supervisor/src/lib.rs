//! The supervisor behind `snapcell up`: starts the cell's processes, watches
//! and restarts them, serves the command channel, and shuts the cell down.

pub mod canary;
pub mod checks;
pub mod child;
pub mod commands;
pub mod core;
pub mod files;
pub mod intruders;
pub mod misses;
pub mod policy;
pub mod report;
pub mod shell;
pub mod up;

pub use shell::Supervisor;
pub use up::{UpError, UpOptions, up, up_config};
