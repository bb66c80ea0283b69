//! ABB Externally Guided Motion (EGM) for snapcell: the protocol, the
//! cell PC's side of the link, and a simulated EGM controller.
//!
//! - [`proto`]: the base schema ("sensor interface V1.1", protobuf v2) as
//!   hand-written prost messages; unknown fields are skipped.
//! - [`mapping`] (pure): `EgmRobot` → the cell's joint state values and
//!   robot mode, the cell's joint command → `EgmSensor`.
//! - [`link`] (pure, allocation-free per datagram): the receiving side's
//!   checks (foreign sender, malformed, duplicated, reordered, lost, silence).
//! - [`controller`] (pure, explicit clock): a simulated ABB controller with
//!   a servo model and a fault-injection schedule ([`faults`]).
//! - [`sim_robot`]: the controller behind a UDP socket on its own 4 ms clock.
//! - [`codec`]: the same per-datagram work without the socket (benches).
//! - [`sensor`]: the cell PC's UDP endpoint (link checks, decoding and
//!   answering), which the tests use and robot-io's EGM backend can.
//!
//! Design note: `docs/architecture-notes.md` §35.

pub mod codec;
pub mod controller;
pub mod faults;
pub mod link;
pub mod mapping;
pub mod proto;
pub mod sensor;
pub mod sim_robot;

/// The EGM cycle: one `EgmRobot` every 4 ms.
pub const CYCLE_NS: u64 = 4_000_000;
