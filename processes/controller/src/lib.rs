//! controller: answers every motion reference with a joint command.
//!
//! The law itself is [`motion::control::Controller`]; this crate's core,
//! [`Tracker`], maps wire samples to it and turns every rejected input into
//! a command that asks robot-io for a safe stop, never a non-finite value.

pub mod program;

use motion::control::{ControlFault, Controller, ControllerConfig};
use motion::coupled::Reference;
use motion::plant::Measurement;
use runtime::config::CellConfig;
use shared_types::{JointCommand, JointState, MAX_JOINTS, MotionReference};

/// The controller core: wire samples in, a command out.
#[derive(Debug, Clone)]
pub struct Tracker {
    controller: Controller,
    dt: f64,
    last_fault: Option<ControlFault>,
}

/// The law and gains the config asks for ([`ControllerConfig::from_config`]).
pub fn controller_config(cfg: &CellConfig) -> ControllerConfig {
    ControllerConfig::from_config(cfg)
}

impl Tracker {
    /// A tracker for the cell described by `cfg`.
    pub fn new(cfg: &CellConfig) -> Result<Self, String> {
        let controller = Controller::new(cfg.robot.joints as usize, controller_config(cfg))
            .map_err(|e| format!("config key 'controller': {e}"))?;
        Ok(Self {
            controller,
            dt: cfg.dt(),
            last_fault: None,
        })
    }

    /// Faults so far.
    pub fn faults(&self) -> u64 {
        self.controller.faults()
    }

    /// The last fault, if any.
    pub fn last_fault(&self) -> Option<ControlFault> {
        self.last_fault
    }

    /// The command answering `state` given `reference` (which must answer
    /// the same state). A rejected input yields a zero command flagged
    /// `safe_stop`, so robot-io brakes the arm.
    pub fn step(&mut self, reference: &MotionReference, state: &JointState) -> JointCommand {
        let n = state.n_joints as usize;
        let mut cmd = JointCommand {
            state_seq: reference.state_seq,
            n_joints: state.n_joints,
            safe_stop: 0,
            qdd: [0.0; MAX_JOINTS],
            faults: 0,
            trace: reference.trace,
        };
        let r = Reference {
            n: reference.n_joints as usize,
            y_c: reference.y,
            yd_c: reference.yd,
            ydd_c: reference.ydd,
            phase: reference.phase,
            tau_a: reference.tau_a,
            measurement_fault: false,
        };
        let m = Measurement {
            y: state.q,
            yd: state.qd,
        };
        // A reference dmp marked as a fault, or one for another arm, is not
        // tracked: the arm is stopped instead.
        let bad_joints = !(1..=MAX_JOINTS).contains(&n)
            || reference.n_joints != state.n_joints
            || reference.motion_status() == Some(shared_types::MotionStatus::Fault);
        match (bad_joints, self.controller.step(&r, &m, self.dt)) {
            (false, Ok(c)) => cmd.qdd = c.ydd_r,
            (_, Err(f)) => {
                self.last_fault = Some(f);
                cmd.safe_stop = 1;
            }
            (true, Ok(_)) => cmd.safe_stop = 1,
        }
        cmd.faults = self.controller.faults();
        cmd
    }

    /// Forgets the filter state (after a safe stop, before resuming).
    pub fn reset(&mut self) {
        self.controller.reset();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config() -> CellConfig {
        CellConfig::parse(include_str!("../../../config/cell.toml"), "cell.toml").unwrap()
    }

    #[test]
    fn tracks_and_never_passes_a_nan() {
        let cfg = config();
        let mut t = Tracker::new(&cfg).unwrap();
        let mut s = JointState::zeroed(cfg.robot.joints);
        s.seq = 7;
        let mut r = MotionReference::new(7, cfg.robot.joints);
        r.y[0] = 0.01;
        let c = t.step(&r, &s);
        assert_eq!(c.state_seq, 7);
        assert_eq!(c.safe_stop, 0);
        assert!((c.qdd[0] - 25.0 * 0.01).abs() < 1e-12, "k_p (y_c - y_a)");
        r.ydd[2] = f64::NAN;
        let c = t.step(&r, &s);
        assert_eq!(c.safe_stop, 1);
        assert!(c.qdd.iter().all(|v| *v == 0.0));
        assert_eq!(t.faults(), 1);
        assert!(c.is_valid());
        // a reference dmp flagged as a fault stops the arm
        r.ydd[2] = 0.0;
        r.status = shared_types::MotionStatus::Fault.code();
        assert_eq!(t.step(&r, &s).safe_stop, 1);
    }
}
