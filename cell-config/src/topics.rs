//! The names of the cell's recorded topics: the vocabulary a config uses
//! to name them (`[foxglove] topics`, `rate_hz`), and the channel order of
//! the logger's MCAP files and of the Foxglove bridge
//! (`topic_json::TOPICS` re-exports this list).

/// Topics the cell records and bridges.
pub const N_TOPICS: usize = 6;

/// The cell's topics, in channel order.
pub const TOPICS: [&str; N_TOPICS] = [
    "/joint_state",
    "/motion_reference",
    "/joint_command",
    "/snap_detection",
    "/snap_truth",
    "/press_result",
];

/// The topics published once per cycle (a state and its answers), which
/// may be decimated; the others are rare events, always sent whole.
pub const PERIODIC: [bool; N_TOPICS] = [true, true, true, true, false, false];

/// The index of `topic` in [`TOPICS`].
pub fn index(topic: &str) -> Option<usize> {
    TOPICS.iter().position(|t| *t == topic)
}
