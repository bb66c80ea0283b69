//! The tools of the `snapcell` command beside the cell itself: the
//! in-process simulator, the benchmark (and its raw iceoryx2 hop), plots,
//! training the snap-fit detector, and the shipped DMP fixtures.

pub mod bench;
pub mod detection_bench;
pub mod egm_bench;
pub mod fixtures;
pub mod limit;
pub mod paper1;
pub mod plot;
pub mod press_sim;
pub mod raw_hop;
pub mod sim;
pub mod soak;
pub mod train;
