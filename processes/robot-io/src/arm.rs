//! The built-in simulated arm: a double integrator per joint following the
//! commanded acceleration within velocity and acceleration limits, with a
//! simple joint-torque model.

use motion::rng::Rng;
use shared_types::{Joints, MAX_JOINTS};

/// Limits and model parameters of the simulated arm.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmParams {
    /// Number of joints.
    pub n: usize,
    /// Velocity limit per joint.
    pub max_velocity: Joints,
    /// Acceleration limit per joint.
    pub max_acceleration: Joints,
    /// Link inertia per joint (torque model).
    pub inertia: Joints,
    /// Viscous friction per joint (torque model).
    pub viscous_friction: Joints,
    /// Torque sensor noise (σ, Nm).
    pub torque_noise: f64,
    /// Seed of the torque noise.
    pub seed: u64,
}

/// The simulated arm's state.
#[derive(Debug, Clone)]
pub struct SimArm {
    params: ArmParams,
    q: Joints,
    qd: Joints,
    tau: Joints,
    rng: Rng,
}

impl SimArm {
    /// An arm at rest at `q0`.
    pub fn new(params: ArmParams, q0: Joints) -> Self {
        let rng = Rng::new(params.seed);
        Self {
            params,
            q: q0,
            qd: [0.0; MAX_JOINTS],
            tau: [0.0; MAX_JOINTS],
            rng,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &ArmParams {
        &self.params
    }

    /// Joint positions.
    pub fn q(&self) -> &Joints {
        &self.q
    }

    /// Joint velocities.
    pub fn qd(&self) -> &Joints {
        &self.qd
    }

    /// Joint torques of the last step.
    pub fn tau(&self) -> &Joints {
        &self.tau
    }

    /// Whether every joint is at rest (|q̇| below `eps`).
    pub fn at_rest(&self, eps: f64) -> bool {
        self.qd[..self.params.n].iter().all(|v| v.abs() < eps)
    }

    /// Clamps `accel` to the acceleration limit and to what keeps the
    /// velocity within its limit after a step of `dt`.
    pub fn limit(&self, accel: &Joints, dt: f64) -> Joints {
        let mut a = [0.0; MAX_JOINTS];
        for j in 0..self.params.n {
            let amax = self.params.max_acceleration[j];
            let vmax = self.params.max_velocity[j];
            let mut aj = accel[j].clamp(-amax, amax);
            let v_next = self.qd[j] + aj * dt;
            if v_next > vmax {
                aj = ((vmax - self.qd[j]) / dt).clamp(-amax, amax);
            } else if v_next < -vmax {
                aj = ((-vmax - self.qd[j]) / dt).clamp(-amax, amax);
            }
            a[j] = aj;
        }
        a
    }

    /// The acceleration that brings the arm to rest fastest within the
    /// acceleration limit (zero at rest): the safe-stop brake.
    pub fn brake(&self, dt: f64) -> Joints {
        let mut a = [0.0; MAX_JOINTS];
        for j in 0..self.params.n {
            let amax = self.params.max_acceleration[j];
            a[j] = (-self.qd[j] / dt).clamp(-amax, amax);
        }
        a
    }

    /// Advances one step of `dt` with the (already limited) acceleration
    /// `accel` by semi-implicit Euler, and updates the torques.
    pub fn step(&mut self, accel: &Joints, dt: f64) {
        let p = &self.params;
        for j in 0..p.n {
            self.qd[j] += accel[j] * dt;
            self.q[j] += self.qd[j] * dt;
            let noise = if p.torque_noise > 0.0 {
                p.torque_noise * self.rng.normal()
            } else {
                0.0
            };
            self.tau[j] = p.inertia[j] * accel[j] + p.viscous_friction[j] * self.qd[j] + noise;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> ArmParams {
        ArmParams {
            n: 2,
            max_velocity: [1.0; MAX_JOINTS],
            max_acceleration: [10.0; MAX_JOINTS],
            inertia: [0.5; MAX_JOINTS],
            viscous_friction: [0.0; MAX_JOINTS],
            torque_noise: 0.0,
            seed: 1,
        }
    }

    #[test]
    fn follows_acceleration_within_limits() {
        let mut arm = SimArm::new(params(), [0.0; MAX_JOINTS]);
        let dt = 0.004;
        let mut cmd = [0.0; MAX_JOINTS];
        cmd[0] = 100.0; // above the limit
        cmd[1] = -2.0;
        for _ in 0..500 {
            let a = arm.limit(&cmd, dt);
            assert!(a[0] <= 10.0 && a[1] >= -10.0);
            arm.step(&a, dt);
            assert!(arm.qd()[0] <= 1.0 + 1e-12);
        }
        assert!(
            (arm.qd()[0] - 1.0).abs() < 1e-12,
            "saturates at the velocity limit"
        );
        assert!((arm.qd()[1] + 1.0).abs() < 1e-12);
        assert_eq!(arm.tau()[0], 0.0, "no acceleration at the velocity limit");
    }

    #[test]
    fn brake_stops_within_the_acceleration_limit() {
        let mut arm = SimArm::new(params(), [0.0; MAX_JOINTS]);
        let dt = 0.004;
        let mut up = [0.0; MAX_JOINTS];
        up[0] = 10.0;
        for _ in 0..25 {
            let a = arm.limit(&up, dt);
            arm.step(&a, dt);
        }
        let v0 = arm.qd()[0];
        assert!((v0 - 1.0).abs() < 1e-9);
        let mut cycles = 0;
        while !arm.at_rest(1e-9) {
            let b = arm.brake(dt);
            assert!(b[0].abs() <= 10.0 + 1e-12);
            arm.step(&b, dt);
            cycles += 1;
            assert!(cycles < 100);
        }
        // v0 / amax = 0.1 s = 25 cycles
        assert_eq!(cycles, 25);
    }
}
