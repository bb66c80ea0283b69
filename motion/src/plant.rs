//! A simulated joint plant: per joint a double integrator following the
//! commanded acceleration ÿ_r (the robot's inner loop), semi-implicit Euler:
//! ẏ ← ẏ + ÿ_r·dt (+ process noise), perturbation overrides, y ← y + ẏ·dt.
//!
//! "Realistic conditions" of Paper II, all seeded and deterministic:
//! - `velocity_noise` σ_v: process noise, a white N(0, σ_v²) increment added
//!   to the velocity state every sample (the state-space sense of "process
//!   noise"; it is what the arm really does).
//! - `position_noise` σ_w: white N(0, σ_w²) measurement noise on positions.
//! - `slow_error` σ_b: a slowly varying position measurement error (the
//!   forward-kinematics error of the paper), a first-order Gauss–Markov
//!   process b ← φb + √(1−φ²)·σ_b·N(0,1), φ = exp(−dt/`slow_error_tau`),
//!   started from its stationary distribution, so its standard deviation is
//!   σ_b at all times and its correlation time is `slow_error_tau`.
//! - `delay_samples` d: the measurement (position and velocity) reaches the
//!   controller and the DMP d samples late: at sample k [`Plant::measured`]
//!   returns what the sensors saw at k − d (the initial measurement while
//!   k < d). The command acts immediately. With the zero-order hold of one
//!   sample and the backward-difference velocity this is a loop delay of
//!   d·dt plus about one sample, so d = 3 (12 ms) exceeds the ≈12 ms delay
//!   margin of the baseline gains and destabilises it, as in the paper.
//!
//! The measured velocity is the backward difference of consecutive measured
//! positions (as from encoders), so position noise is amplified by it; under
//! ideal conditions it equals the true velocity of the semi-implicit plant up
//! to rounding.
//!
//! Perturbations act like a human co-worker on the arm, see [`Perturbation`].
//! [`Plant::step`] does not allocate.
//!
//! Joint position limits ([`Plant::set_position_limits`], none unless set)
//! are the robot's own: after the perturbations, each joint's velocity
//! towards a limit is capped at [`stoppable_velocity`] of the distance left,
//! the fastest from which braking at the joint's acceleration limit still
//! comes to rest at the limit. A joint pushed towards a limit therefore
//! brakes within its acceleration limit and stops at it, never past it
//! (and the position is clamped to the limit against rounding). Far from
//! the limits nothing changes.

use crate::rng::Rng;
use crate::{Joints, MAX_JOINTS};

/// Longest supported measurement delay in samples (1 s at 250 Hz).
pub const MAX_DELAY: usize = 250;

/// Simulation conditions (noise and delay).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Conditions {
    /// Measurement delay d in samples (0..=MAX_DELAY).
    pub delay_samples: usize,
    /// σ of white position measurement noise (m or rad).
    pub position_noise: f64,
    /// σ of the slowly varying position measurement error (m or rad).
    pub slow_error: f64,
    /// Correlation time of the slowly varying error, s (> 0).
    pub slow_error_tau: f64,
    /// σ of the white velocity process noise per sample (m/s or rad/s).
    pub velocity_noise: f64,
}

impl Conditions {
    /// No noise, no delay.
    pub fn ideal() -> Self {
        Self {
            delay_samples: 0,
            position_noise: 0.0,
            slow_error: 0.0,
            slow_error_tau: 1.0,
            velocity_noise: 0.0,
        }
    }

    /// Paper II's realistic conditions: 1 mm white position noise, 1 mm
    /// slowly varying error (correlation time 1 s, our choice: the paper only
    /// says "slowly varying"), 1 mm/s velocity process noise, 3 samples
    /// (12 ms) delay.
    pub fn realistic() -> Self {
        Self {
            delay_samples: 3,
            position_noise: 1e-3,
            slow_error: 1e-3,
            slow_error_tau: 1.0,
            velocity_noise: 1e-3,
        }
    }

    /// True if there is neither noise nor delay.
    pub fn is_ideal(&self) -> bool {
        self.delay_samples == 0
            && self.position_noise == 0.0
            && self.slow_error == 0.0
            && self.velocity_noise == 0.0
    }
}

/// A knot of a piecewise-linear per-joint profile.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Knot {
    /// Time, s.
    pub t: f64,
    /// Value per joint.
    pub value: Joints,
}

/// How a perturbation acts on the joints during its time window.
///
/// A window `[t0, t1)` applies to the plant step that ends at time t with
/// t0 ≤ t < t1 (comparisons with a 1 ns tolerance), so [2.0, 3.0) at 4 ms
/// holds for exactly 250 samples.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Perturbation {
    /// The arm is held: ẏ = 0 on the joints in `joints` (bit mask, bit j =
    /// joint j).
    Stop {
        /// Start, s.
        t0: f64,
        /// End, s.
        t1: f64,
        /// Joint mask.
        joints: u8,
    },
    /// The arm is pushed: ẏ = `velocity` on the masked joints.
    Move {
        /// Start, s.
        t0: f64,
        /// End, s.
        t1: f64,
        /// Imposed velocity per joint.
        velocity: Joints,
        /// Joint mask.
        joints: u8,
    },
    /// Imposed velocity, piecewise linear between knots (sorted by time),
    /// active from the first to the last knot on the masked joints.
    VelocityProfile {
        /// Knots.
        knots: Vec<Knot>,
        /// Joint mask.
        joints: u8,
    },
    /// Disturbance acceleration (a force over the effective mass), piecewise
    /// linear between knots and added to ÿ_r, zero outside the knots.
    AccelProfile {
        /// Knots.
        knots: Vec<Knot>,
    },
}

/// Joint mask selecting all joints.
pub const ALL_JOINTS: u8 = 0x7f;

const EPS_T: f64 = 1e-9;

fn in_window(t: f64, t0: f64, t1: f64) -> bool {
    t >= t0 - EPS_T && t < t1 - EPS_T
}

fn interp(knots: &[Knot], t: f64) -> Option<Joints> {
    let first = knots.first()?;
    let last = knots.last()?;
    if t < first.t - EPS_T || t > last.t + EPS_T {
        return None;
    }
    for w in knots.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        if t <= b.t {
            let span = b.t - a.t;
            let s = if span > 0.0 {
                ((t - a.t) / span).clamp(0.0, 1.0)
            } else {
                1.0
            };
            return Some(std::array::from_fn(|j| {
                a.value[j] + s * (b.value[j] - a.value[j])
            }));
        }
    }
    Some(last.value)
}

/// What the controller sees of one sample.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct Measurement {
    /// Measured position.
    pub y: Joints,
    /// Measured velocity.
    pub yd: Joints,
}

/// Joint position limits and the deceleration with which a joint is
/// stopped at them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionLimits {
    /// Lowest position per joint.
    pub min: Joints,
    /// Highest position per joint.
    pub max: Joints,
    /// Deceleration per joint (> 0) of the stop at a limit: the joint's
    /// acceleration limit.
    pub brake: Joints,
}

/// The fastest velocity a joint may have for one step of `dt` towards a
/// limit `distance` away such that braking at `brake` afterwards (one step
/// of `brake·dt` less per step, as the safe-stop brake does) comes to rest
/// at the limit at the latest: the largest `v` with
/// `dt·Σₖ max(v − k·brake·dt, 0) ≤ distance`. Following it step by step
/// slows the joint by exactly `brake·dt` per step. 0 for no distance left.
pub fn stoppable_velocity(distance: f64, brake: f64, dt: f64) -> f64 {
    if distance.is_nan() || distance <= 0.0 {
        return 0.0;
    }
    let step = brake * dt; // velocity given up per step
    let u = distance / (step * dt); // the distance in units of brake·dt²
    if !u.is_finite() {
        return f64::INFINITY;
    }
    // m whole steps of `step`, then f of one: v = (m + f)·step covers
    // (m + 1)(m/2 + f)·step·dt; m is the largest with m(m + 1)/2 <= u.
    let mut m = ((1.0 + 8.0 * u).sqrt() - 1.0) / 2.0;
    m = m.floor();
    while m > 0.0 && m * (m + 1.0) / 2.0 > u {
        m -= 1.0;
    }
    while (m + 1.0) * (m + 2.0) / 2.0 <= u {
        m += 1.0;
    }
    let f = (u / (m + 1.0) - m / 2.0).clamp(0.0, 1.0);
    (m + f) * step
}

/// True (noise-free, undelayed) plant state.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct TrueState {
    /// Time since start, s.
    pub t: f64,
    /// Position.
    pub y: Joints,
    /// Velocity.
    pub yd: Joints,
}

/// Invalid plant configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantError {
    /// Joint count outside `1..=MAX_JOINTS`.
    #[error("joint count {0} is not in 1..={MAX_JOINTS}")]
    JointCount(usize),
    /// Delay beyond [`MAX_DELAY`].
    #[error("delay of {0} samples exceeds {MAX_DELAY}")]
    Delay(usize),
    /// A noise level or time constant is negative or not finite.
    #[error("condition '{name}' is invalid: {value}")]
    Condition {
        /// Field name.
        name: &'static str,
        /// Value.
        value: f64,
    },
}

/// The simulated plant.
#[derive(Debug, Clone)]
pub struct Plant {
    n: usize,
    cond: Conditions,
    rng: Rng,
    state: TrueState,
    slow: Joints,
    last_meas_y: Joints,
    ring: Box<[Measurement; MAX_DELAY + 1]>,
    head: usize,
    pushed: usize,
    perturbations: Vec<Perturbation>,
    limits: Option<PositionLimits>,
}

impl Plant {
    /// A plant with `n` joints at rest at 0, given conditions and seed.
    pub fn new(n: usize, conditions: Conditions, seed: u64) -> Result<Self, PlantError> {
        if !(1..=MAX_JOINTS).contains(&n) {
            return Err(PlantError::JointCount(n));
        }
        if conditions.delay_samples > MAX_DELAY {
            return Err(PlantError::Delay(conditions.delay_samples));
        }
        for (name, value) in [
            ("position_noise", conditions.position_noise),
            ("slow_error", conditions.slow_error),
            ("velocity_noise", conditions.velocity_noise),
        ] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(PlantError::Condition { name, value });
            }
        }
        if !(conditions.slow_error_tau.is_finite() && conditions.slow_error_tau > 0.0) {
            return Err(PlantError::Condition {
                name: "slow_error_tau",
                value: conditions.slow_error_tau,
            });
        }
        let mut p = Self {
            n,
            cond: conditions,
            rng: Rng::new(seed),
            state: TrueState::default(),
            slow: [0.0; MAX_JOINTS],
            last_meas_y: [0.0; MAX_JOINTS],
            ring: Box::new([Measurement::default(); MAX_DELAY + 1]),
            head: 0,
            pushed: 0,
            perturbations: Vec::new(),
            limits: None,
        };
        p.reset(&[0.0; MAX_JOINTS]);
        Ok(p)
    }

    /// Adds a perturbation (builder style).
    pub fn with_perturbation(mut self, p: Perturbation) -> Self {
        self.perturbations.push(p);
        self
    }

    /// Adds a perturbation.
    pub fn add_perturbation(&mut self, p: Perturbation) {
        self.perturbations.push(p);
    }

    /// Sets the joints' position limits (see the module's documentation).
    pub fn set_position_limits(&mut self, limits: PositionLimits) {
        self.limits = Some(limits);
    }

    /// The position limits, if set.
    pub fn position_limits(&self) -> Option<&PositionLimits> {
        self.limits.as_ref()
    }

    /// Puts the arm at rest at `y0` at time 0 and restarts the measurement
    /// history (the noise stream continues).
    pub fn reset(&mut self, y0: &Joints) {
        let mut y = [0.0; MAX_JOINTS];
        y[..self.n].copy_from_slice(&y0[..self.n]);
        self.state = TrueState {
            t: 0.0,
            y,
            yd: [0.0; MAX_JOINTS],
        };
        for j in 0..self.n {
            self.slow[j] = self.cond.slow_error * self.rng.normal();
        }
        let mut m = Measurement::default();
        for j in 0..self.n {
            m.y[j] = y[j] + self.slow[j] + self.cond.position_noise * self.rng.normal();
        }
        self.last_meas_y = m.y;
        self.head = 0;
        self.pushed = 1;
        self.ring[0] = m;
    }

    /// Advances the plant by `dt` with commanded accelerations `accel`.
    /// Non-finite commands are treated as 0 (the caller's safe stop decides
    /// what to do; the plant never becomes non-finite from them).
    pub fn step(&mut self, accel: &Joints, dt: f64) {
        let n = self.n;
        let t_new = self.state.t + dt;
        let mut a = [0.0; MAX_JOINTS];
        for j in 0..n {
            a[j] = if accel[j].is_finite() { accel[j] } else { 0.0 };
        }
        for p in &self.perturbations {
            if let Perturbation::AccelProfile { knots } = p
                && let Some(v) = interp(knots, t_new)
            {
                for j in 0..n {
                    a[j] += v[j];
                }
            }
        }
        for j in 0..n {
            let w = self.rng.normal();
            self.state.yd[j] += a[j] * dt + self.cond.velocity_noise * w;
        }
        for p in &self.perturbations {
            let (vel, mask) = match p {
                Perturbation::Stop { t0, t1, joints } if in_window(t_new, *t0, *t1) => {
                    ([0.0; MAX_JOINTS], *joints)
                }
                Perturbation::Move {
                    t0,
                    t1,
                    velocity,
                    joints,
                } if in_window(t_new, *t0, *t1) => (*velocity, *joints),
                Perturbation::VelocityProfile { knots, joints } => match interp(knots, t_new) {
                    Some(v) => (v, *joints),
                    None => continue,
                },
                _ => continue,
            };
            for j in 0..n {
                if mask & (1 << j) != 0 {
                    self.state.yd[j] = vel[j];
                }
            }
        }
        if let Some(l) = &self.limits {
            for j in 0..n {
                let y = self.state.y[j];
                let up = stoppable_velocity(l.max[j] - y, l.brake[j], dt);
                let down = stoppable_velocity(y - l.min[j], l.brake[j], dt);
                self.state.yd[j] = self.state.yd[j].min(up).max(-down);
            }
        }
        for j in 0..n {
            self.state.y[j] += self.state.yd[j] * dt;
        }
        if let Some(l) = &self.limits {
            for j in 0..n {
                self.state.y[j] = self.state.y[j].clamp(l.min[j], l.max[j]);
            }
        }
        self.state.t = t_new;
        let phi = (-dt / self.cond.slow_error_tau).exp();
        let kick = (1.0 - phi * phi).max(0.0).sqrt() * self.cond.slow_error;
        let mut m = Measurement::default();
        for j in 0..n {
            self.slow[j] = phi * self.slow[j] + kick * self.rng.normal();
            m.y[j] = self.state.y[j] + self.slow[j] + self.cond.position_noise * self.rng.normal();
            m.yd[j] = (m.y[j] - self.last_meas_y[j]) / dt;
        }
        self.last_meas_y = m.y;
        self.head = (self.head + 1) % (MAX_DELAY + 1);
        self.ring[self.head] = m;
        self.pushed = (self.pushed + 1).min(MAX_DELAY + 1);
    }

    /// What the controller sees now: the measurement of `delay_samples`
    /// samples ago (the oldest one while fewer exist).
    pub fn measured(&self) -> Measurement {
        let d = self.cond.delay_samples.min(self.pushed - 1);
        self.ring[(self.head + MAX_DELAY + 1 - d) % (MAX_DELAY + 1)]
    }

    /// The true state.
    pub fn true_state(&self) -> &TrueState {
        &self.state
    }
    /// Number of joints.
    pub fn n_joints(&self) -> usize {
        self.n
    }
    /// Conditions.
    pub fn conditions(&self) -> &Conditions {
        &self.cond
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The distance braking at `brake` covers from moving at `v` for one
    /// step (the sum the cap is defined by).
    fn distance_to_rest(v: f64, brake: f64, dt: f64) -> f64 {
        let mut d = 0.0;
        let mut v = v;
        while v > 0.0 {
            d += v * dt;
            v -= brake * dt;
        }
        d
    }

    #[test]
    fn stoppable_velocity_is_the_fastest_that_still_stops_in_time() {
        let (brake, dt) = (10.0, 0.004);
        assert_eq!(stoppable_velocity(0.0, brake, dt), 0.0);
        assert_eq!(stoppable_velocity(-1.0, brake, dt), 0.0);
        assert_eq!(stoppable_velocity(f64::NAN, brake, dt), 0.0);
        // Whole steps: 3 steps of 0.04 rad/s cover (3 + 2 + 1)·0.04·dt.
        let d = 6.0 * 0.04 * dt;
        assert!((stoppable_velocity(d, brake, dt) - 0.12).abs() < 1e-12);
        for i in 1..2000 {
            let d = i as f64 * 1.7e-4;
            let v = stoppable_velocity(d, brake, dt);
            assert!(
                distance_to_rest(v, brake, dt) <= d * (1.0 + 1e-9),
                "d = {d}"
            );
            assert!(
                distance_to_rest(v * 1.001 + 1e-9, brake, dt) > d,
                "d = {d}: a faster joint would pass"
            );
        }
    }

    fn limited(n: usize) -> Plant {
        let mut p = Plant::new(n, Conditions::ideal(), 1).unwrap();
        p.set_position_limits(PositionLimits {
            min: [-1.0; MAX_JOINTS],
            max: [0.5; MAX_JOINTS],
            brake: [10.0; MAX_JOINTS],
        });
        p
    }

    #[test]
    fn a_push_towards_a_limit_brakes_within_the_limit_and_stops_at_it() {
        let dt = 0.004;
        for push in [1.5, 1e30, f64::MAX] {
            let mut p = limited(2).with_perturbation(Perturbation::Move {
                t0: 0.0,
                t1: 2.0,
                velocity: [push, -push, 0.0, 0.0, 0.0, 0.0, 0.0],
                joints: 0b11,
            });
            let mut last = *p.true_state();
            for k in 0..500 {
                p.step(&[0.0; MAX_JOINTS], dt);
                let s = *p.true_state();
                for j in 0..2 {
                    assert!(
                        (-1.0..=0.5).contains(&s.y[j]),
                        "push {push}, step {k}: {:?}",
                        s.y
                    );
                    assert!(s.yd[j].is_finite());
                }
                if k > 0 {
                    // After the first step (the push's own jump), the arm's
                    // braking never exceeds its acceleration limit.
                    for j in 0..2 {
                        let a = (s.yd[j] - last.yd[j]).abs() / dt;
                        assert!(a <= 10.0 * (1.0 + 1e-9), "push {push}, step {k}: {a}");
                    }
                }
                last = s;
            }
            // Pushed for 2 s: at rest at the limits.
            let s = p.true_state();
            assert_eq!((s.y[0], s.yd[0]), (0.5, 0.0), "push {push}");
            assert_eq!((s.y[1], s.yd[1]), (-1.0, 0.0), "push {push}");
        }
    }

    #[test]
    fn a_push_at_moderate_speed_is_unchanged_far_from_the_limits() {
        let push = Perturbation::Move {
            t0: 0.0,
            t1: 0.2,
            velocity: [0.5; MAX_JOINTS],
            joints: 0b1,
        };
        let mut free = Plant::new(1, Conditions::ideal(), 1)
            .unwrap()
            .with_perturbation(push.clone());
        let mut bounded = limited(1).with_perturbation(push);
        for _ in 0..50 {
            free.step(&[0.0; MAX_JOINTS], 0.004);
            bounded.step(&[0.0; MAX_JOINTS], 0.004);
            assert_eq!(free.true_state(), bounded.true_state());
        }
        assert!((bounded.true_state().y[0] - 0.1).abs() < 1e-9);
    }
}
