//! Synthetic snap-fit presses with joint torques realistic enough to train
//! on (no recorded data set of the paper is public).
//!
//! The tool presses a switch down at 1.5 mm/s. Measured torque =
//! gravity of the links + joint friction (Coulomb with a Stribeck bump,
//! viscous, its level drifting, stick-slip) − Jᵀ·F of the contact force +
//! sensor noise. The contact force grows with the contact stiffness up to a
//! random snap threshold, falls within a few samples, rings and settles; the
//! part then sits and the force grows again until the press stops. Every
//! episode draws its own pose, stiffness, threshold, friction and noise, and
//! some carry hard negatives: a bump on the tool, a change of speed, or a
//! touch that never snaps. The simulator knows when each snap happens, so
//! the labels come for free.

use nalgebra::Vector3;

use motion::rng::Rng;

use crate::dataset::Episode;
use crate::kinematics::Arm;
use crate::physics::{
    Bump, COULOMB, Contact, FrictionParams, NOISE, Part, PartEvent, PartParams, PartRanges,
    STICK_SLIP_RATE, STRIBECK, Sensor, TOUCH_FORCE_SHARE, VISCOUS,
};
use crate::rnn::Vector;

pub use crate::physics::DT;

/// How far below the start of a press the contact begins (m).
pub const GAP: (f64, f64) = (0.0015, 0.003);

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct SynthConfig {
    /// Seed of everything random.
    pub seed: u64,
    /// Joints (6 or 7).
    pub joints: usize,
    /// Presses that snap (the paper recorded 50).
    pub snaps: usize,
    /// Presses that touch and never snap (hard negatives).
    pub touches: usize,
    /// Press speed (m/s).
    pub speed: f64,
}

impl Default for SynthConfig {
    fn default() -> Self {
        Self {
            seed: 1,
            joints: 7,
            snaps: 50,
            touches: 10,
            speed: 0.0015,
        }
    }
}

/// The episodes of a data set: `snaps` snapping presses, then `touches`
/// presses that do not snap, each drawn from its own seed stream.
pub fn dataset(cfg: &SynthConfig) -> Vec<Episode> {
    (0..cfg.snaps + cfg.touches)
        .map(|i| {
            let seed = cfg.seed.wrapping_mul(0x9E37_79B9).wrapping_add(i as u64);
            Press::random(cfg, seed, i < cfg.snaps).run()
        })
        .collect()
}

/// One press, fully parameterised: a kinematic arm moving the tool down
/// onto a [`Part`], its torques measured by a [`Sensor`]
/// ([`crate::physics`], the physics the live arm uses too).
#[derive(Debug, Clone)]
pub struct Press {
    arm: Arm,
    q: Vector,
    speed: f64,
    rng: Rng,
    part: PartParams,
    friction: FrictionParams,
    noise: f64,
    /// Hard negatives.
    bump: Option<Bump>,
    speed_change: Option<(f64, f64)>, // time (s), factor
}

impl Press {
    /// A press drawn at random from `seed`; `snaps` chooses a snapping press
    /// or a touch that does not snap.
    pub fn random(cfg: &SynthConfig, seed: u64, snaps: bool) -> Self {
        // The order of the draws is the data set's: keep it.
        let r = PartRanges::default();
        let mut rng = Rng::new(seed);
        let n = cfg.joints;
        let nominal: Vector = [0.0, 0.6, 0.0, -1.3, 0.0, 1.2, 0.0];
        let q = std::array::from_fn(|k| {
            if k < n {
                nominal[k] + rng.range(-0.25, 0.25)
            } else {
                0.0
            }
        });
        let side = rng.range(0.0, std::f64::consts::TAU);
        let tilt = rng.range(r.tilt.0, r.tilt.1);
        let dir = PartRanges::direction(side, tilt);
        let snap_force = rng.range(r.snap_force.0, r.snap_force.1);
        // A hand or a cable bumps the tool from the side.
        let bump = (rng.uniform() < r.bump_share).then(|| Bump::random(&mut rng, &r));
        let speed_change =
            (rng.uniform() < 0.3).then(|| (rng.range(0.5, 1.5), rng.range(0.5, 2.0)));
        let noise = rng.range(NOISE.0, NOISE.1);
        let coulomb = std::array::from_fn(|_| rng.range(COULOMB.0, COULOMB.1));
        let stribeck = std::array::from_fn(|_| rng.range(STRIBECK.0, STRIBECK.1));
        let viscous = std::array::from_fn(|_| rng.range(VISCOUS.0, VISCOUS.1));
        let gap = rng.range(GAP.0, GAP.1);
        let stiffness = rng.range(r.stiffness.0, r.stiffness.1);
        let drop_share = rng.range(r.drop_share.0, r.drop_share.1);
        let drop_samples = rng.range(r.drop_samples.0, r.drop_samples.1) as usize;
        let ring_hz = rng.range(r.ring_hz.0, r.ring_hz.1);
        let ring_tau = rng.range(r.ring_tau.0, r.ring_tau.1);
        let touch_force = snap_force * rng.range(TOUCH_FORCE_SHARE.0, TOUCH_FORCE_SHARE.1);
        let stick_slip_rate = rng.range(STICK_SLIP_RATE.0, STICK_SLIP_RATE.1);
        Self {
            arm: Arm::iiwa_like(n),
            q,
            speed: cfg.speed,
            part: PartParams {
                gap,
                stiffness,
                snap_force: if snaps { snap_force } else { f64::INFINITY },
                drop_share,
                drop_samples,
                ring_hz,
                ring_tau,
                dir,
                touch_force,
                clearance: 0.001,
                dt: DT,
            },
            friction: FrictionParams {
                coulomb,
                stribeck,
                viscous,
                stick_slip_rate,
            },
            noise,
            bump,
            speed_change,
            rng,
        }
    }

    /// Runs the press to its end: 0.4 s after the snap (the press stops
    /// 0.3 s after it), or for a touch 0.6 s after the force reached its
    /// level and the press stopped.
    pub fn run(mut self) -> Episode {
        let n = self.arm.n;
        let mut tau_out = Vec::new();
        let mut depth_total = 0.0; // how far the tool went down (m)
        let mut part = Part::new(self.part);
        let mut snap = None;
        let mut k = 0usize;
        let mut speed_now = self.speed;
        // Friction direction per joint, held at rest; the press was already
        // moving when the recording starts.
        let qd0 = self
            .arm
            .joint_velocity(&self.q, &Vector3::new(0.0, 0.0, -self.speed));
        let mut sensor = Sensor::new(
            n,
            self.friction.clone(),
            self.noise,
            qd0.map(|v| (v / 2e-4).tanh()),
        );
        loop {
            let t = k as f64 * DT;
            if let Some((ts, f)) = self.speed_change
                && (t - ts).abs() < DT / 2.0
            {
                speed_now *= f;
            }
            // Press speed (down), with the stop at the end.
            let v_down = match part.state() {
                Contact::Seated { since } if k > since + 75 => {
                    speed_now * (1.0 - (k - since - 75) as f64 / 25.0).max(0.0)
                }
                // A touch: the press stops and holds against the part.
                Contact::Held { since } => speed_now * (1.0 - (k - since) as f64 / 25.0).max(0.0),
                _ => speed_now,
            };
            depth_total += v_down * DT;
            let s = part.step(depth_total);
            if let Some(PartEvent::Snap { peak_in }) = s.event {
                // The label: the transient's peak.
                snap = Some(k + peak_in);
            }
            let mut f = self.part.dir * s.force;
            if let Some(b) = &self.bump
                && let Some(fb) = b.force_at(t, DT)
            {
                f += fb;
            }
            // Arm motion and torques.
            let qd = self
                .arm
                .joint_velocity(&self.q, &Vector3::new(0.0, 0.0, -v_down));
            let tau = sensor.measure(&self.arm, &self.q, &qd, &f, DT, &mut self.rng);
            tau_out.push(tau);
            for j in 0..n {
                self.q[j] += qd[j] * DT;
            }
            k += 1;
            let done = match part.state() {
                Contact::Seated { since } => k > since + 100,
                Contact::Held { since } => k > since + 150,
                _ => false,
            };
            if done || k > 4000 {
                break;
            }
        }
        Episode {
            n,
            tau: tau_out,
            snap,
            kind: match (
                snap.is_some(),
                self.bump.is_some(),
                self.speed_change.is_some(),
            ) {
                (true, false, false) => "snap",
                (true, true, _) => "snap+bump",
                (true, false, true) => "snap+speed",
                (false, ..) => "touch",
            }
            .into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> SynthConfig {
        SynthConfig {
            snaps: 12,
            touches: 4,
            ..SynthConfig::default()
        }
    }

    #[test]
    fn the_same_seed_gives_the_same_data() {
        assert_eq!(dataset(&small()), dataset(&small()));
        let other = dataset(&SynthConfig { seed: 2, ..small() });
        assert_ne!(other[0].tau, dataset(&small())[0].tau);
    }

    #[test]
    fn snaps_look_like_the_papers_recording() {
        let eps = dataset(&SynthConfig {
            snaps: 40,
            touches: 0,
            ..SynthConfig::default()
        });
        let mut rises = Vec::new();
        for e in &eps {
            let peak = e.snap.expect("every press snaps");
            assert!(peak > 250, "a few seconds of press before the snap: {peak}");
            assert!(e.tau.len() > peak + 50, "the press goes on after the snap");
            // The largest joint-torque change across the transient (8
            // samples before the peak to the peak).
            let before = e.tau[peak - 8];
            let rise = (0..7)
                .map(|j| (e.tau[peak][j] - before[j]).abs())
                .fold(0.0, f64::max);
            rises.push(rise);
            // Gravity dominates the level: tens of Nm on the shoulder.
            assert!(e.tau[0][1].abs() > 5.0);
        }
        rises.sort_by(f64::total_cmp);
        let median = rises[rises.len() / 2];
        assert!(
            (0.8..3.0).contains(&median),
            "median rise {median} Nm (paper: about 1.5)"
        );
    }

    #[test]
    fn touches_never_snap_and_end_at_rest() {
        let eps = dataset(&SynthConfig {
            snaps: 0,
            touches: 6,
            ..SynthConfig::default()
        });
        for e in &eps {
            assert_eq!(e.snap, None);
            assert_eq!(e.kind, "touch");
            assert!(e.tau.len() < 4000, "a touch ends: {}", e.tau.len());
        }
    }

    #[test]
    fn six_joint_presses_use_six_channels() {
        let eps = dataset(&SynthConfig {
            joints: 6,
            snaps: 2,
            touches: 1,
            ..SynthConfig::default()
        });
        for e in &eps {
            assert_eq!(e.n, 6);
            assert!(e.tau.iter().all(|x| x[6] == 0.0));
        }
    }
}
