//! The motion cores built from a cell config: one constructor each, used
//! by the live processes, the simulator and the bench alike.
//!
//! They live here, beside the types they build, because the config crate
//! is pure (no IPC), so the math core may depend on it.

use cell_config::{CellConfig, ControlLaw, DmpSection, RobotSection};

use crate::control::{ControllerConfig, Law};
use crate::coupled::CouplingParams;

impl From<ControlLaw> for Law {
    fn from(law: ControlLaw) -> Self {
        match law {
            ControlLaw::TwoDof => Law::TwoDof,
            ControlLaw::Baseline => Law::Baseline,
        }
    }
}

impl CouplingParams {
    /// The temporal coupling of `[dmp]` (`alpha_e`, `k_c`, `k_t`).
    pub fn from_config(dmp: &DmpSection) -> Self {
        Self {
            alpha_e: dmp.alpha_e,
            k_c: dmp.k_c,
            k_t: dmp.k_t,
        }
    }
}

impl ControllerConfig {
    /// The law and gains of `[controller]` (the law's defaults where a gain
    /// is not set), limited by the slowest joint of `[robot]`.
    pub fn from_config(cfg: &CellConfig) -> Self {
        let c = &cfg.controller;
        let mut k = ControllerConfig::for_law(c.law.into());
        if let Some(kp) = c.kp {
            k.kp = kp;
        }
        if let Some(kv) = c.kv {
            k.kv = kv;
        }
        k.velocity_filter_hz = (c.velocity_filter_hz > 0.0).then_some(c.velocity_filter_hz);
        let n = cfg.robot.joints;
        let min = |v: &[f64]| {
            RobotSection::per_joint(v, n)[..n as usize]
                .iter()
                .fold(f64::INFINITY, |m, x| m.min(*x))
        };
        k.accel_limit = min(&cfg.robot.max_acceleration);
        k.velocity_limit = min(&cfg.robot.max_velocity);
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CELL: &str = r#"
[cell]
[robot]
joints = 2
max_velocity = [1.5, 0.5]
max_acceleration = [10.0]
[dmp]
alpha_e = 4.0
k_c = 100.0
k_t = 2.0
[controller]
law = "baseline"
kv = 100.0
velocity_filter_hz = 0.0
[processes.a]
binary = "a"
"#;

    #[test]
    fn cores_take_the_configured_values() {
        let cfg = CellConfig::parse(CELL, "t.toml").unwrap();
        let c = CouplingParams::from_config(&cfg.dmp);
        assert_eq!((c.alpha_e, c.k_c, c.k_t), (4.0, 100.0, 2.0));
        let k = ControllerConfig::from_config(&cfg);
        assert_eq!(k.law, Law::Baseline);
        assert_eq!(k.kp, ControllerConfig::for_law(Law::Baseline).kp);
        assert_eq!(k.kv, 100.0);
        assert_eq!(k.velocity_filter_hz, None);
        assert_eq!((k.accel_limit, k.velocity_limit), (10.0, 0.5));
        let d = CouplingParams::from_config(&DmpSection::default());
        assert_eq!(d, CouplingParams::default());
    }
}
