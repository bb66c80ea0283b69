//! logger: records every topic and counts what it receives and drops.
//!
//! The counts are exact: a gap in a topic's sequence numbers is a drop
//! (counted by its subscribers, `runtime::ipc::Sub::count_gaps`).
//! With `logger.directory` it records every sample to MCAP
//! ([`mcap_log`]).

pub mod mcap_log;
pub mod program;
pub mod writer;
