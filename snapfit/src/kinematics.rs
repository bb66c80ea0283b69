//! Forward kinematics, Jacobians and gravity torques of a 7-joint arm
//! (Denavit–Hartenberg parameters of a KUKA LBR iiwa class arm; a 6-joint
//! cell uses the first six joints with the tool on the sixth flange).

use nalgebra::{Matrix3, Matrix4, Vector3};

use crate::rnn::{MAX_CH, Vector};

/// Standard gravity (m/s²).
pub const G: f64 = 9.81;

/// The arm: DH rows (d, α) with a = 0, link masses and the tool.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    /// Joints in use (6 or 7).
    pub n: usize,
    /// Link offsets d (m).
    pub d: [f64; MAX_CH],
    /// Link twists α (rad).
    pub alpha: [f64; MAX_CH],
    /// Link masses (kg), centred between the joint origins.
    pub mass: [f64; MAX_CH],
    /// Tool length beyond the last flange (m).
    pub tool: f64,
    /// Tool and held part (kg).
    pub tool_mass: f64,
}

impl Arm {
    /// A 7-joint (or 6-joint) arm of iiwa-like size.
    pub fn iiwa_like(n: usize) -> Self {
        use std::f64::consts::FRAC_PI_2 as H;
        assert!(n == 6 || n == 7, "6 or 7 joints, not {n}");
        Self {
            n,
            d: [0.36, 0.0, 0.42, 0.0, 0.40, 0.0, 0.126],
            alpha: [-H, H, H, -H, -H, H, 0.0],
            mass: [4.0, 4.0, 3.0, 2.7, 1.7, 1.8, 0.3],
            tool: if n == 7 { 0.15 } else { 0.276 },
            tool_mass: 1.0,
        }
    }

    /// Joint frame origins o₀..o_n, their z axes, and the tool point.
    fn frames(
        &self,
        q: &Vector,
    ) -> (
        [Vector3<f64>; MAX_CH + 1],
        [Vector3<f64>; MAX_CH + 1],
        Vector3<f64>,
    ) {
        let mut t = Matrix4::identity();
        let mut o = [Vector3::zeros(); MAX_CH + 1];
        let mut z = [Vector3::z(); MAX_CH + 1];
        for i in 0..self.n {
            let (st, ct) = q[i].sin_cos();
            let (sa, ca) = self.alpha[i].sin_cos();
            #[rustfmt::skip]
            let a = Matrix4::new(
                ct, -st * ca,  st * sa, 0.0,
                st,  ct * ca, -ct * sa, 0.0,
                0.0,      sa,       ca, self.d[i],
                0.0,     0.0,      0.0, 1.0,
            );
            t *= a;
            o[i + 1] = t.fixed_view::<3, 1>(0, 3).into_owned();
            z[i + 1] = t.fixed_view::<3, 1>(0, 2).into_owned();
        }
        let tool = o[self.n] + z[self.n] * self.tool;
        (o, z, tool)
    }

    /// The tool point (m).
    pub fn tool_position(&self, q: &Vector) -> Vector3<f64> {
        self.frames(q).2
    }

    /// Jᵀ f for a force `f` at the point `p` moved by joints 0..`upto`.
    fn jt_force(
        o: &[Vector3<f64>],
        z: &[Vector3<f64>],
        upto: usize,
        p: &Vector3<f64>,
        f: &Vector3<f64>,
    ) -> Vector {
        let mut tau = [0.0; MAX_CH];
        for k in 0..upto {
            tau[k] = z[k].cross(&(p - o[k])).dot(f);
        }
        tau
    }

    /// Joint torques that hold the arm against gravity.
    pub fn gravity_torque(&self, q: &Vector) -> Vector {
        let (o, z, tool) = self.frames(q);
        let mut tau = [0.0; MAX_CH];
        for i in 0..self.n {
            let com = (o[i] + o[i + 1]) * 0.5;
            let up = Vector3::new(0.0, 0.0, self.mass[i] * G);
            let t = Self::jt_force(&o, &z, i + 1, &com, &up);
            for k in 0..self.n {
                tau[k] += t[k];
            }
        }
        let up = Vector3::new(0.0, 0.0, self.tool_mass * G);
        let t = Self::jt_force(&o, &z, self.n, &tool, &up);
        for k in 0..self.n {
            tau[k] += t[k];
        }
        tau
    }

    /// Joint torques that balance a force `f` (N) pushing on the tool: the
    /// motors feel −Jᵀ f.
    pub fn contact_torque(&self, q: &Vector, f: &Vector3<f64>) -> Vector {
        let (o, z, tool) = self.frames(q);
        Self::jt_force(&o, &z, self.n, &tool, f).map(|t| -t)
    }

    /// Joint velocities that move the tool at `v` (m/s): damped least
    /// squares q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ v.
    pub fn joint_velocity(&self, q: &Vector, v: &Vector3<f64>) -> Vector {
        let (o, z, tool) = self.frames(q);
        // Allocation-free: dmp's press step calls this on the 250 Hz path.
        let mut cols = [Vector3::zeros(); MAX_CH];
        for (k, c) in cols.iter_mut().enumerate().take(self.n) {
            *c = z[k].cross(&(tool - o[k]));
        }
        let mut jjt = Matrix3::from_diagonal_element(1e-6);
        for c in &cols[..self.n] {
            jjt += c * c.transpose();
        }
        let y = jjt.try_inverse().expect("damped, hence invertible") * v;
        let mut qd = [0.0; MAX_CH];
        for (k, c) in cols[..self.n].iter().enumerate() {
            qd[k] = c.dot(&y);
        }
        qd
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const POSE: Vector = [0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0];

    #[test]
    fn stretched_up_the_tool_is_on_the_base_axis() {
        let arm = Arm::iiwa_like(7);
        let p = arm.tool_position(&[0.0; MAX_CH]);
        assert!(p.x.abs() < 1e-12 && p.y.abs() < 1e-12);
        assert!((p.z - (0.36 + 0.42 + 0.40 + 0.126 + 0.15)).abs() < 1e-12);
        // Straight up, gravity loads no joint.
        assert!(
            arm.gravity_torque(&[0.0; MAX_CH])
                .iter()
                .all(|t| t.abs() < 1e-9)
        );
    }

    #[test]
    fn gravity_torque_is_the_gradient_of_potential_energy() {
        let arm = Arm::iiwa_like(7);
        let potential = |q: &Vector| {
            let (o, _, tool) = arm.frames(q);
            let links: f64 = (0..7)
                .map(|i| arm.mass[i] * G * (o[i].z + o[i + 1].z) * 0.5)
                .sum();
            links + arm.tool_mass * G * tool.z
        };
        let tau = arm.gravity_torque(&POSE);
        for k in 0..7 {
            let (mut a, mut b) = (POSE, POSE);
            a[k] += 1e-6;
            b[k] -= 1e-6;
            let numeric = (potential(&a) - potential(&b)) / 2e-6;
            assert!(
                (numeric - tau[k]).abs() < 1e-5,
                "joint {k}: {numeric} vs {}",
                tau[k]
            );
        }
        assert!(
            tau[1].abs() > 5.0,
            "the shoulder carries the arm: {}",
            tau[1]
        );
    }

    #[test]
    fn joint_velocity_moves_the_tool_as_asked() {
        for n in [6, 7] {
            let arm = Arm::iiwa_like(n);
            let v = Vector3::new(0.0, 0.0, -0.0015);
            let qd = arm.joint_velocity(&POSE, &v);
            let dt = 1e-3;
            let q2: Vector = std::array::from_fn(|k| POSE[k] + qd[k] * dt);
            let moved = (arm.tool_position(&q2) - arm.tool_position(&POSE)) / dt;
            assert!((moved - v).norm() < 1e-6, "{n} joints: {moved:?}");
            // Virtual work: τ·q̇ = −f·v for the contact torque.
            let f = Vector3::new(0.5, -0.2, 8.0);
            let tau = arm.contact_torque(&POSE, &f);
            let power: f64 = (0..n).map(|k| tau[k] * qd[k]).sum();
            assert!(
                (power + f.dot(&v)).abs() < 1e-6,
                "{n}: {power} vs {}",
                f.dot(&v)
            );
        }
    }
}
