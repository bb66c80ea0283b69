//! Preflight of a primitive: would the arm's gate refuse its path?
//!
//! robot-io refuses a command that takes a joint past its position limit or
//! faster towards it than the arm could still stop ([`stoppable_velocity`]
//! with the joint's acceleration limit), and a refused command puts the arm
//! into safe stop: the primitive then never ends. [`first_breach`] rolls the
//! DMP out (its reference, as the generator produces it with no coupling
//! error) and names the first sample the gate would refuse, so that `dmp
//! run` can refuse the primitive before the arm moves. The controller
//! tracks the reference closely but not exactly, so a path that passes here
//! with little margin can still be refused live; one that fails here would
//! be.

use crate::MAX_JOINTS;
use crate::dmp::Dmp;
use crate::plant::stoppable_velocity;

/// The first sample of a primitive's path the gate would refuse.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathBreach {
    /// Time from the primitive's start (s).
    pub t: f64,
    /// The joint.
    pub joint: usize,
    /// Its reference position there (rad).
    pub position: f64,
    /// Its reference velocity there (rad/s).
    pub velocity: f64,
    /// The limit it passes or can no longer stop before (rad).
    pub limit: f64,
}

impl std::fmt::Display for PathBreach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "at t = {:.2} s joint {} would be at {:.4} rad moving {:.3} rad/s, past or unable to stop before its limit {} rad",
            self.t, self.joint, self.position, self.velocity, self.limit
        )
    }
}

/// Rolls `dmp` out from its start at `dt` for 1.5 times its nominal
/// duration (3τ: the fit takes τ as a third of the demonstration) and gives the first
/// sample outside `[min, max]` or approaching a limit faster than
/// `max_acceleration` can stop it.
pub fn first_breach(
    dmp: &Dmp,
    min: &[f64; MAX_JOINTS],
    max: &[f64; MAX_JOINTS],
    max_acceleration: &[f64; MAX_JOINTS],
    dt: f64,
) -> Option<PathBreach> {
    let n = dmp.n_joints();
    let steps = (4.5 * dmp.tau() / dt).ceil() as usize + 1;
    for (k, s) in dmp.rollout(steps, dt).iter().enumerate() {
        for j in 0..n {
            let (y, v) = (s.y[j], s.yd[j]);
            let up = stoppable_velocity(max[j] - y, max_acceleration[j], dt);
            let down = stoppable_velocity(y - min[j], max_acceleration[j], dt);
            let limit = if y > max[j] || (v > 0.0 && v > up) {
                max[j]
            } else if y < min[j] || (v < 0.0 && -v > down) {
                min[j]
            } else {
                continue;
            };
            return Some(PathBreach {
                t: k as f64 * dt,
                joint: j,
                position: y,
                velocity: v,
                limit,
            });
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dmp::DmpParams;

    fn reach(from: f64, to: f64) -> Dmp {
        // A minimum-jerk reach of 2 s on one joint.
        let rows: Vec<f64> = (0..=500)
            .map(|k| {
                let s = k as f64 / 500.0;
                from + (to - from) * (10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5))
            })
            .collect();
        Dmp::fit(&rows, 1, 0.004, DmpParams::default()).unwrap()
    }

    #[test]
    fn a_path_within_the_limits_passes_and_one_past_them_is_named() {
        let (min, max, acc) = ([-1.0; MAX_JOINTS], [1.0; MAX_JOINTS], [10.0; MAX_JOINTS]);
        assert_eq!(
            first_breach(&reach(0.0, 0.8), &min, &max, &acc, 0.004),
            None
        );
        // Its goal past the limit: named at the limit's joint, going up.
        let b = first_breach(&reach(0.0, 1.2), &min, &max, &acc, 0.004).unwrap();
        assert_eq!((b.joint, b.limit), (0, 1.0));
        assert!(b.position <= 1.0 + 1e-9 && b.velocity > 0.0, "{b}");
        assert!(
            b.to_string()
                .contains("unable to stop before its limit 1 rad"),
            "{b}"
        );
        // Within the limits but too fast to stop before one: a limit close
        // to the goal with a weak brake.
        let weak = [0.5; MAX_JOINTS];
        let b = first_breach(&reach(0.0, 0.95), &min, &max, &weak, 0.004).unwrap();
        assert!(
            b.position < 0.95 && b.velocity > 0.0 && b.limit == 1.0,
            "{b}"
        );
        // Moved to start elsewhere (as the generator does when the arm is far
        // from y0): the same DMP's path changes, and is checked from there.
        let mut d = reach(0.0, 0.5);
        d.set_start(&[0.2]).unwrap();
        assert_eq!(first_breach(&d, &min, &max, &acc, 0.004), None);
        d.set_start(&[-1.5]).unwrap();
        let b = first_breach(&d, &min, &max, &acc, 0.004).unwrap();
        assert_eq!((b.t, b.limit), (0.0, -1.0));
    }
}
