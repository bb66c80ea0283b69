//! Paper I's two scenarios on the simulated 7-joint arm, in tool space.
//!
//! - **Scenario A, inadequate precision**: a placement DMP whose end misses
//!   the hole (it overshoots or falls short along y by 1.5–4 cm and stops
//!   1 cm above the case, "stuck on its way to the target"); the operator
//!   leads the arm back along the faulty path to a point of its approach
//!   and on above the hole and down into it.
//! - **Scenario B, new obstacle**: a DMP that lowers the tool too early, so
//!   its path crosses a box (a button already placed in the middle case);
//!   the operator leads it back to before the box, up over it, and on into
//!   the hole (extending the motion to finish the peg-in-hole task).
//!
//! An [`Attempt`] holds what a seed draws: the deficient demonstration (in
//! joint space, for the DMP the cell runs first), the target, the obstacle,
//! where the operator turns back, and the corrective path the operator's
//! hand follows from there. [`judge`] tells a run's success the way the
//! issue states it: the run ends within 2 mm of the target in tool space
//! and (B) the tool never enters the box. Pure and deterministic for a
//! seed; the paths come from Cartesian minimum-jerk segments turned into
//! joint paths by continuation of [`kinematics::solve_position`].

use crate::kinematics::{self, Aabb};
use crate::rng::Rng;

/// The start pose of both scenarios (the default cell's, tool at
/// (0.357, 0, 0.725) m).
pub const START: [f64; 7] = [0.0, -0.5, 0.0, -1.8, 0.0, 1.3, 0.7];

/// Success radius about the target in tool space (m).
pub const SUCCESS_RADIUS: f64 = 0.002;

/// The operator's hand speed along a corrective path (m/s).
pub const HAND_SPEED: f64 = 0.12;

/// The taught motion's speed (m/s).
pub const TAUGHT_SPEED: f64 = 0.2;

/// Which scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scenario {
    /// A placement that misses.
    A,
    /// A path that would collide.
    B,
}

impl Scenario {
    /// "A" or "B".
    pub fn as_str(self) -> &'static str {
        match self {
            Scenario::A => "A",
            Scenario::B => "B",
        }
    }
}

/// One seeded attempt of a scenario.
#[derive(Debug, Clone)]
pub struct Attempt {
    /// The scenario.
    pub scenario: Scenario,
    /// The seed it was drawn from.
    pub seed: u64,
    /// The deficient demonstration (joint space, one row per 4 ms): the
    /// DMP fitted to it makes the deficient trajectory.
    pub deficient_demo: Vec<[f64; 7]>,
    /// Where the tool must end (m, base frame).
    pub target: [f64; 3],
    /// The box the tool must not enter (scenario B).
    pub obstacle: Option<Aabb>,
    /// How far along the deficient run the operator leads the arm back to
    /// (a fraction of its samples, from its start).
    pub turn_fraction: f64,
    /// The Cartesian waypoints of the corrective motion after the turn
    /// point (the last one is `target`).
    pub corrective_waypoints: Vec<[f64; 3]>,
}

/// Why a path could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PathError {
    /// The inverse kinematics did not reach a waypoint.
    #[error("the arm cannot reach ({x:.3}, {y:.3}, {z:.3}) m: {error_mm:.2} mm short")]
    Unreachable {
        /// The point.
        x: f64,
        /// The point.
        y: f64,
        /// The point.
        z: f64,
        /// How far off the best solution stayed (mm).
        error_mm: f64,
    },
    /// A path needs at least two waypoints.
    #[error("a path needs at least two waypoints")]
    TooShort,
}

/// Samples of a minimum-jerk segment of `duration` s at `dt`:
/// s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ (excluding τ = 0).
fn min_jerk(duration: f64, dt: f64) -> impl Iterator<Item = f64> {
    let n = (duration / dt).ceil().max(1.0) as usize;
    (1..=n).map(move |k| {
        let t = k as f64 / n as f64;
        t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)
    })
}

/// A Cartesian path through `waypoints`, each segment a minimum-jerk
/// motion at `speed` (m/s) on average (at least 0.4 s), sampled at `dt`.
/// Includes the first waypoint.
pub fn cartesian_path(waypoints: &[[f64; 3]], speed: f64, dt: f64) -> Vec<[f64; 3]> {
    let mut out = Vec::new();
    let Some(first) = waypoints.first() else {
        return out;
    };
    out.push(*first);
    for w in waypoints.windows(2) {
        let (a, b) = (w[0], w[1]);
        let d = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
        let duration = (kinematics::norm3(d) / speed).max(0.4);
        out.extend(
            min_jerk(duration, dt).map(|s| [a[0] + s * d[0], a[1] + s * d[1], a[2] + s * d[2]]),
        );
    }
    out
}

/// The joint path that moves the tool along `path`, starting from `seed`
/// (each sample's inverse kinematics starts from the previous sample, so
/// the joint path is as smooth as the tool's).
pub fn joint_path(seed: &[f64; 7], path: &[[f64; 3]]) -> Result<Vec<[f64; 7]>, PathError> {
    let mut q = *seed;
    let mut out = Vec::with_capacity(path.len());
    for p in path {
        let (next, err) = kinematics::solve_position(&q, *p, 30);
        if err > 1e-7 {
            return Err(PathError::Unreachable {
                x: p[0],
                y: p[1],
                z: p[2],
                error_mm: err * 1e3,
            });
        }
        q = next;
        out.push(q);
    }
    Ok(out)
}

fn uniform(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    rng.range(lo, hi)
}

/// Draws attempt `seed` of `scenario`.
pub fn attempt(scenario: Scenario, seed: u64) -> Result<Attempt, PathError> {
    let mut rng = Rng::new(seed ^ if scenario == Scenario::A { 0xA } else { 0xB });
    let start = kinematics::tool_position(&START);
    // The hole, jittered by ±2 cm.
    let target = [
        0.45 + uniform(&mut rng, -0.02, 0.02),
        -0.30 + uniform(&mut rng, -0.02, 0.02),
        0.30 + uniform(&mut rng, -0.02, 0.02),
    ];
    let above = |p: [f64; 3], h: f64| [p[0], p[1], p[2] + h];
    let (taught, obstacle, turn_fraction, corrective) = match scenario {
        Scenario::A => {
            // The taught placement misses along y by 1.5–4 cm, either way,
            // and stops 1 cm above the case.
            let miss =
                uniform(&mut rng, 0.015, 0.04) * if rng.uniform() < 0.5 { -1.0 } else { 1.0 };
            let wrong = [target[0], target[1] + miss, target[2]];
            let taught = vec![start, above(wrong, 0.08), above(wrong, 0.01)];
            let turn = uniform(&mut rng, 0.45, 0.65);
            (taught, None, turn, vec![above(target, 0.06), target])
        }
        Scenario::B => {
            // A box between start and hole; the taught path goes straight
            // down towards a point 4 cm above the hole and crosses it.
            let mid = [
                0.5 * (start[0] + target[0]) + uniform(&mut rng, -0.01, 0.01),
                0.5 * (start[1] + target[1]) + uniform(&mut rng, -0.01, 0.01),
            ];
            let top = 0.5 * (start[2] + target[2]) + uniform(&mut rng, 0.01, 0.03);
            let half = 0.03;
            let obstacle = Aabb {
                min: [mid[0] - half, mid[1] - half, top - 0.15],
                max: [mid[0] + half, mid[1] + half, top],
            };
            let taught = vec![start, above(target, 0.04)];
            let clear = top + 0.05;
            // Back to a point before the box, then up over it, across, and
            // into the hole.
            let turn = uniform(&mut rng, 0.2, 0.3);
            let corrective = vec![
                [mid[0], mid[1], clear],
                [target[0], target[1], clear],
                target,
            ];
            (taught, Some(obstacle), turn, corrective)
        }
    };
    let deficient_demo = joint_path(&START, &cartesian_path(&taught, TAUGHT_SPEED, crate::DT))?;
    Ok(Attempt {
        scenario,
        seed,
        deficient_demo,
        target,
        obstacle,
        turn_fraction,
        corrective_waypoints: corrective,
    })
}

impl Attempt {
    /// The corrective path the operator leads the arm along from the joint
    /// configuration `from` (where retracing ended) to the target, at
    /// [`HAND_SPEED`] (one row per 4 ms; the first row is `from`).
    pub fn corrective_path(&self, from: &[f64; 7]) -> Result<Vec<[f64; 7]>, PathError> {
        let mut waypoints = vec![kinematics::tool_position(from)];
        waypoints.extend_from_slice(&self.corrective_waypoints);
        joint_path(from, &cartesian_path(&waypoints, HAND_SPEED, crate::DT))
    }
}

/// How a run did against its attempt.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Distance of the run's last tool position from the target (m).
    pub end_error: f64,
    /// Smallest distance of the tool from the obstacle over the run (m;
    /// infinite without one).
    pub clearance: f64,
    /// Ends within [`SUCCESS_RADIUS`] and never enters the obstacle.
    pub success: bool,
}

/// Judges a run (its joint positions, one row per cycle) against `attempt`.
pub fn judge(attempt: &Attempt, run: &[[f64; 7]]) -> Verdict {
    let end = run
        .last()
        .map_or([f64::NAN; 3], |q| kinematics::tool_position(q));
    let t = attempt.target;
    let end_error = kinematics::norm3([end[0] - t[0], end[1] - t[1], end[2] - t[2]]);
    let clearance = attempt.obstacle.map_or(f64::INFINITY, |b| {
        run.iter()
            .map(|q| b.distance(kinematics::tool_position(q)))
            .fold(f64::INFINITY, f64::min)
    });
    Verdict {
        end_error,
        clearance,
        success: end_error <= SUCCESS_RADIUS && clearance > 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attempts_are_reachable_and_the_deficient_ones_fail() {
        for scenario in [Scenario::A, Scenario::B] {
            for seed in 0..10 {
                let a = attempt(scenario, seed).unwrap();
                assert!(a.deficient_demo.len() > 500, "{}", a.deficient_demo.len());
                // The deficient demonstration itself fails the task.
                let v = judge(&a, &a.deficient_demo);
                assert!(!v.success, "{scenario:?} {seed}: {v:?}");
                match scenario {
                    Scenario::A => assert!(v.end_error > 0.015, "{v:?}"),
                    Scenario::B => assert_eq!(v.clearance, 0.0, "the taught path crosses the box"),
                }
                // Joint steps stay small (a smooth path, no IK flips).
                for w in a.deficient_demo.windows(2) {
                    for j in 0..7 {
                        assert!(
                            (w[1][j] - w[0][j]).abs() < 0.01,
                            "{scenario:?} {seed} joint {j}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn the_corrective_path_from_the_turn_point_succeeds() {
        for scenario in [Scenario::A, Scenario::B] {
            for seed in 0..10 {
                let a = attempt(scenario, seed).unwrap();
                let k = (a.turn_fraction * a.deficient_demo.len() as f64) as usize;
                let from = a.deficient_demo[k];
                let c = a.corrective_path(&from).unwrap();
                assert_eq!(c[0], from);
                // The retained part of the deficient run, then the correction.
                let mut run = a.deficient_demo[..k].to_vec();
                run.extend_from_slice(&c);
                let v = judge(&a, &run);
                assert!(v.success, "{scenario:?} {seed}: {v:?}");
                if scenario == Scenario::B {
                    assert!(v.clearance > 0.02, "{v:?}");
                }
            }
        }
    }

    #[test]
    fn an_attempt_is_the_same_for_its_seed() {
        let (a, b) = (
            attempt(Scenario::B, 7).unwrap(),
            attempt(Scenario::B, 7).unwrap(),
        );
        assert_eq!(a.deficient_demo, b.deficient_demo);
        assert_eq!(a.target, b.target);
        assert_ne!(attempt(Scenario::B, 8).unwrap().target, a.target);
    }
}
