//! The supervisor behind `snapcell up`: starts the cell's processes, watches
//! and restarts them, serves the command channel, and shuts the cell down.

pub mod checks;
pub mod child;
pub mod commands;
pub mod core;
pub mod files;
pub mod policy;
pub mod report;
pub mod shell;

pub use shell::{Supervisor, UpError, UpOptions, up, up_config};
