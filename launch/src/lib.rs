//! The `snapcell` command and the supervisor of the cell.

pub mod bench;
pub mod child;
pub mod commands;
pub mod fixtures;
pub mod plot;
pub mod policy;
pub mod raw_hop;
pub mod report;
pub mod sim;
pub mod supervisor;
pub mod train;
