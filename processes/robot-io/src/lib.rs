//! robot-io: the clock of the cell and the owner of the arm.
//!
//! The pure core lives here: the robot backend seam ([`backend`]: the
//! lifecycle, read and write, the clock source; notes §36) with the
//! simulated arm as one backend ([`arm`]), the cycle's pace by the
//! backend's clock ([`pace`]), the gate that
//! decides what reaches the arm each cycle and brings it to a safe stop
//! ([`gate`]), the launcher's status as robot-io goes by it
//! ([`status_watch`]), the cycle statistics ([`cycle_stats`]), and
//! lead-through, the arm led by a hand while a demonstration is recorded
//! ([`lead`], its worker thread [`demo_worker`]), and the simulated
//! snap-fit part's ground truth on its way out ([`truth`]). The
//! binary wires them to the 4 ms clock and the shared-memory ports.

pub mod arm;
pub mod backend;
pub mod core;
pub mod cycle_stats;
pub mod demo_worker;
pub mod egm_arm;
pub mod gate;
pub mod lead;
pub mod pace;
pub mod program;
pub mod status_watch;
pub mod truth;
