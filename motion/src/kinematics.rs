//! Forward kinematics of the simulated 7-joint arm, for judging motions in
//! tool space (Paper I's scenarios: "ends within 2 mm of the target",
//! "clears the obstacle").
//!
//! The thesis computed in joint space and used the robot's forward
//! kinematics only to show and judge paths in Cartesian space; its YuMi's
//! parameters are not published there, so the simulated arm takes a
//! published 7-joint geometry of the same class: the Franka Emika Panda's
//! modified Denavit–Hartenberg parameters (Craig's convention), flange
//! included. Lengths in metres, angles in radians. Pure and
//! allocation-free.

/// One link in Craig's modified DH convention:
/// `T = RotX(alpha) · TransX(a) · RotZ(theta + q) · TransZ(d)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// Twist about the previous x axis (rad).
    pub alpha: f64,
    /// Length along the previous x axis (m).
    pub a: f64,
    /// Offset along the new z axis (m).
    pub d: f64,
}

/// The simulated arm: 7 revolute joints and the flange.
pub const ARM: [Link; 7] = [
    Link {
        alpha: 0.0,
        a: 0.0,
        d: 0.333,
    },
    Link {
        alpha: -core::f64::consts::FRAC_PI_2,
        a: 0.0,
        d: 0.0,
    },
    Link {
        alpha: core::f64::consts::FRAC_PI_2,
        a: 0.0,
        d: 0.316,
    },
    Link {
        alpha: core::f64::consts::FRAC_PI_2,
        a: 0.0825,
        d: 0.0,
    },
    Link {
        alpha: -core::f64::consts::FRAC_PI_2,
        a: -0.0825,
        d: 0.384,
    },
    Link {
        alpha: core::f64::consts::FRAC_PI_2,
        a: 0.0,
        d: 0.0,
    },
    Link {
        alpha: core::f64::consts::FRAC_PI_2,
        a: 0.088,
        d: 0.0,
    },
];

/// The flange (tool point) along the last joint's z axis (m).
pub const FLANGE: f64 = 0.107;

/// A homogeneous transform as a 3×3 rotation (row-major) and a translation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Rotation, row-major.
    pub r: [[f64; 3]; 3],
    /// Translation (m).
    pub p: [f64; 3],
}

impl Pose {
    /// The identity.
    pub const IDENTITY: Pose = Pose {
        r: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        p: [0.0; 3],
    };

    /// `self · other`.
    pub fn then(&self, other: &Pose) -> Pose {
        let mut r = [[0.0; 3]; 3];
        let mut p = self.p;
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = (0..3).map(|k| self.r[i][k] * other.r[k][j]).sum();
            }
            p[i] += (0..3).map(|k| self.r[i][k] * other.p[k]).sum::<f64>();
        }
        Pose { r, p }
    }

    /// One link's transform at joint angle `q`.
    pub fn link(l: &Link, q: f64) -> Pose {
        let (sa, ca) = l.alpha.sin_cos();
        let (st, ct) = q.sin_cos();
        Pose {
            r: [
                [ct, -st, 0.0],
                [st * ca, ct * ca, -sa],
                [st * sa, ct * sa, ca],
            ],
            p: [l.a, -sa * l.d, ca * l.d],
        }
    }
}

/// The flange's pose for joint angles `q` (the first 7 are used; missing
/// joints count as 0).
pub fn forward(q: &[f64]) -> Pose {
    let mut t = Pose::IDENTITY;
    for (i, l) in ARM.iter().enumerate() {
        t = t.then(&Pose::link(l, q.get(i).copied().unwrap_or(0.0)));
    }
    t.then(&Pose {
        r: Pose::IDENTITY.r,
        p: [0.0, 0.0, FLANGE],
    })
}

/// The tool point's position for joint angles `q` (m).
pub fn tool_position(q: &[f64]) -> [f64; 3] {
    forward(q).p
}

/// The tool position's Jacobian (3×7, by central differences of
/// [`tool_position`], step 1e-6 rad).
pub fn position_jacobian(q: &[f64; 7]) -> [[f64; 7]; 3] {
    let h = 1e-6;
    let mut j = [[0.0; 7]; 3];
    for c in 0..7 {
        let mut qp = *q;
        let mut qm = *q;
        qp[c] += h;
        qm[c] -= h;
        let (pp, pm) = (tool_position(&qp), tool_position(&qm));
        for r in 0..3 {
            j[r][c] = (pp[r] - pm[r]) / (2.0 * h);
        }
    }
    j
}

/// Joint angles near `seed` that put the tool at `target` (damped least
/// squares on the position only; the redundant directions stay near the
/// seed). Returns the angles and the remaining distance (m).
pub fn solve_position(seed: &[f64; 7], target: [f64; 3], iterations: usize) -> ([f64; 7], f64) {
    let mut q = *seed;
    let damping = 1e-4;
    for _ in 0..iterations {
        let p = tool_position(&q);
        let e = [target[0] - p[0], target[1] - p[1], target[2] - p[2]];
        if norm3(e) < 1e-10 {
            break;
        }
        let j = position_jacobian(&q);
        // dq = Jᵀ (J Jᵀ + δ I)⁻¹ e
        let mut a = [[0.0; 3]; 3];
        for r in 0..3 {
            for c in 0..3 {
                a[r][c] = (0..7).map(|k| j[r][k] * j[c][k]).sum::<f64>();
            }
            a[r][r] += damping;
        }
        let y = solve3(a, e);
        for (k, qk) in q.iter_mut().enumerate() {
            *qk += (0..3).map(|r| j[r][k] * y[r]).sum::<f64>();
        }
    }
    let p = tool_position(&q);
    (
        q,
        norm3([target[0] - p[0], target[1] - p[1], target[2] - p[2]]),
    )
}

/// Euclidean length of a 3-vector.
pub fn norm3(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

/// Solves the 3×3 system `a x = b` (Cramer's rule; `a` well conditioned).
fn solve3(a: [[f64; 3]; 3], b: [f64; 3]) -> [f64; 3] {
    let det = |m: [[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(a);
    let mut x = [0.0; 3];
    for (c, xc) in x.iter_mut().enumerate() {
        let mut m = a;
        for r in 0..3 {
            m[r][c] = b[r];
        }
        *xc = det(m) / d;
    }
    x
}

/// An axis-aligned box in the base frame (an obstacle in the tool's
/// workspace).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// The lower corner (m).
    pub min: [f64; 3],
    /// The upper corner (m).
    pub max: [f64; 3],
}

impl Aabb {
    /// The distance from `p` to the box (0 inside).
    pub fn distance(&self, p: [f64; 3]) -> f64 {
        let mut d = [0.0; 3];
        for i in 0..3 {
            d[i] = (self.min[i] - p[i]).max(0.0).max(p[i] - self.max[i]);
        }
        norm3(d)
    }

    /// Whether `p` is inside (or on) the box.
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|i| p[i] >= self.min[i] && p[i] <= self.max[i])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_zero_pose_is_the_published_one() {
        // Panda at q = 0: the flange 0.088 m ahead and 0.333 + 0.316 +
        // 0.384 − 0.107 = 0.926 m up (the last links point down).
        let p = tool_position(&[0.0; 7]);
        assert!((p[0] - 0.088).abs() < 1e-12, "{p:?}");
        assert!(p[1].abs() < 1e-12, "{p:?}");
        assert!((p[2] - 0.926).abs() < 1e-12, "{p:?}");
    }

    #[test]
    fn the_rotation_stays_orthonormal_and_the_first_joint_turns_about_z() {
        let q = [0.3, -0.4, 0.2, -2.0, 0.1, 1.8, 0.7];
        let t = forward(&q);
        for i in 0..3 {
            for j in 0..3 {
                let dot: f64 = (0..3).map(|k| t.r[i][k] * t.r[j][k]).sum();
                assert!((dot - f64::from(u8::from(i == j))).abs() < 1e-12);
            }
        }
        // Turning joint 1 turns the tool point about the base z axis.
        let mut q2 = q;
        q2[0] += 0.5;
        let (a, b) = (tool_position(&q), tool_position(&q2));
        assert!((a[2] - b[2]).abs() < 1e-12);
        let (ra, rb) = (a[0].hypot(a[1]), b[0].hypot(b[1]));
        assert!((ra - rb).abs() < 1e-12);
        let turn = b[1].atan2(b[0]) - a[1].atan2(a[0]);
        assert!((turn - 0.5).abs() < 1e-12, "{turn}");
    }

    #[test]
    fn the_solver_reaches_a_nearby_point() {
        let seed = [0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8];
        let mut target = tool_position(&seed);
        target[1] += 0.05;
        target[2] -= 0.03;
        let (q, err) = solve_position(&seed, target, 50);
        assert!(err < 1e-9, "{err}");
        assert!(q.iter().zip(&seed).all(|(a, b)| (a - b).abs() < 0.5));
    }

    #[test]
    fn a_box_tells_inside_from_outside() {
        let b = Aabb {
            min: [0.4, -0.05, 0.0],
            max: [0.5, 0.05, 0.2],
        };
        assert!(b.contains([0.45, 0.0, 0.1]));
        assert_eq!(b.distance([0.45, 0.0, 0.1]), 0.0);
        assert!((b.distance([0.45, 0.0, 0.3]) - 0.1).abs() < 1e-12);
        assert!(!b.contains([0.39, 0.0, 0.1]));
    }
}
