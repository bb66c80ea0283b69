//! `motion`: the pure computational core of snapcell's motion path.
//!
//! Everything here is deterministic and free of IPC, clocks and I/O (except
//! the explicit files: [`file::load`]/[`file::DmpFile::save`], [`csv`] and
//! the [`library`]). The per-sample step
//! functions ([`coupled::CoupledDmp::step`], [`control::Controller::step`],
//! [`plant::Plant::step`]) do not allocate: they work on fixed arrays of
//! [`MAX_JOINTS`] values with a runtime joint count `n` in `1..=MAX_JOINTS`.
//!
//! Modules:
//! - [`dmp`]: DMP parameters, fitting by locally weighted regression, rollout.
//! - [`coupled`]: step-by-step DMP execution with temporal coupling (Paper II).
//! - [`control`]: the 2DOF control law and the high-gain baseline, with limits.
//! - [`plant`]: a simulated joint plant (double integrator) with delay, noise
//!   and scripted human-like perturbations.
//! - [`paper1`]: Paper I's scenarios A and B in tool space (targets, obstacle, judging).
//! - [`paper2`]: the Paper II 1-DoF simulation scenario.
//! - [`mod@file`]: DMP files (JSON) with validation and atomic save.
//! - [`kinematics`]: forward kinematics of the simulated 7-joint arm (tool space).
//! - [`csv`]: trajectory CSV (a header of names, one row per 4 ms sample).
//! - [`library`]: the DMP library on disk (named DMPs with their history,
//!   and demonstrations), atomic and never overwriting.
//! - [`margin`]: delay margin of the PD loop around a double integrator.
//! - [`operator`]: the built-in operator model, a scripted hand for lead-through.
//! - [`rng`]: a tiny seeded PRNG (xoshiro256** + Box–Muller).
//! - [`mod@config`]: the coupling and the controller built from a cell config.

// Numerical loops index several parallel fixed-size per-joint arrays by the
// joint index; iterator chains would obscure the equations.
#![allow(clippy::needless_range_loop)]
#![warn(missing_docs)]

// The cell config bounds joint counts by its own copy of the bound.
const _: () = assert!(MAX_JOINTS == cell_config::MAX_JOINTS);

pub mod config;
pub mod control;
pub mod coupled;
pub mod csv;
pub mod dmp;
pub mod file;
pub mod kinematics;
pub mod library;
pub mod margin;
pub mod operator;
pub mod paper1;
pub mod paper2;
pub mod plant;
pub mod preflight;
pub mod rng;

/// Maximum number of joints handled by one primitive (a 7-joint arm).
pub const MAX_JOINTS: usize = 7;

/// A fixed-size per-joint vector; only the first `n` entries are meaningful,
/// the rest are kept at zero.
pub type Joints = [f64; MAX_JOINTS];

/// Sample time used throughout the thesis (250 Hz), in seconds.
pub const DT: f64 = 0.004;
