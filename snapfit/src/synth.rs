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
use crate::rnn::{MAX_CH, Vector};

/// Sample time (s), 250 Hz.
pub const DT: f64 = 0.004;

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

/// One press, fully parameterised.
#[derive(Debug, Clone)]
pub struct Press {
    arm: Arm,
    q: Vector,
    speed: f64,
    rng: Rng,
    /// Contact starts this far below the start (m).
    gap: f64,
    /// Contact stiffness (N/m).
    stiffness: f64,
    /// Force at which the part snaps (N); infinite for a touch.
    snap_force: f64,
    /// Share of the force lost at the snap.
    drop_share: f64,
    /// Samples the drop takes.
    drop_samples: usize,
    /// Ringing after the snap: frequency (Hz) and decay time (s).
    ring_hz: f64,
    ring_tau: f64,
    /// Direction of the contact force (mostly up, a little sideways).
    dir: Vector3<f64>,
    /// Friction per joint: Coulomb, Stribeck bump, viscous.
    coulomb: Vector,
    stribeck: Vector,
    viscous: Vector,
    noise: f64,
    /// Hard negatives.
    bump: Option<(f64, usize, Vector3<f64>)>, // start (s), samples, peak force (a hand: slow)
    speed_change: Option<(f64, f64)>, // time (s), factor
    touch_force: f64,                 // a touch stops the press here
    stick_slip_rate: f64,             // events per second
}

impl Press {
    /// A press drawn at random from `seed`; `snaps` chooses a snapping press
    /// or a touch that does not snap.
    pub fn random(cfg: &SynthConfig, seed: u64, snaps: bool) -> Self {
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
        let tilt = rng.range(0.0, 0.15);
        let dir = Vector3::new(tilt * side.cos(), tilt * side.sin(), 1.0).normalize();
        let snap_force = rng.range(2.5, 4.5);
        let bump = (rng.uniform() < 0.4).then(|| {
            let a = rng.range(0.0, std::f64::consts::TAU);
            // A hand or a cable bumps the tool from the side.
            let e = rng.range(-0.3, 0.3);
            let d = Vector3::new(
                a.cos() * (1.0 - e * e).sqrt(),
                a.sin() * (1.0 - e * e).sqrt(),
                e,
            );
            (
                rng.range(0.3, 1.5),
                rng.range(15.0, 40.0) as usize,
                d * rng.range(0.5, 2.0),
            )
        });
        let speed_change =
            (rng.uniform() < 0.3).then(|| (rng.range(0.5, 1.5), rng.range(0.5, 2.0)));
        let noise = rng.range(0.01, 0.03);
        let coulomb = std::array::from_fn(|_| rng.range(0.3, 1.2));
        let stribeck = std::array::from_fn(|_| rng.range(0.05, 0.3));
        let viscous = std::array::from_fn(|_| rng.range(0.5, 2.0));
        Self {
            arm: Arm::iiwa_like(n),
            q,
            speed: cfg.speed,
            gap: rng.range(0.0015, 0.003),
            stiffness: rng.range(2000.0, 5000.0),
            snap_force: if snaps { snap_force } else { f64::INFINITY },
            drop_share: rng.range(0.55, 0.75),
            drop_samples: rng.range(5.0, 9.0) as usize,
            ring_hz: rng.range(25.0, 50.0),
            ring_tau: rng.range(0.01, 0.03),
            dir,
            coulomb,
            stribeck,
            viscous,
            noise,
            bump,
            speed_change,
            touch_force: snap_force * rng.range(0.4, 0.9),
            stick_slip_rate: rng.range(0.2, 1.0),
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
        let mut state = Contact::Approach;
        let mut snap_peak = None;
        let mut drift: Vector = [0.0; MAX_CH];
        let mut stick: Vector = [0.0; MAX_CH]; // stick-slip build-up per joint
        let mut stick_rate: Vector = [0.0; MAX_CH];
        let mut k = 0usize;
        let mut speed_now = self.speed;
        let mut retract_from = 0.0;
        // Friction direction per joint, held at rest; the press was already
        // moving when the recording starts.
        let qd0 = self
            .arm
            .joint_velocity(&self.q, &Vector3::new(0.0, 0.0, -self.speed));
        let mut sticking: Vector = qd0.map(|v| (v / 2e-4).tanh());
        loop {
            let t = k as f64 * DT;
            if let Some((ts, f)) = self.speed_change
                && (t - ts).abs() < DT / 2.0
            {
                speed_now *= f;
            }
            // Press speed (down), with the stop at the end.
            let v_down = match state {
                Contact::Seated { since } if k > since + 75 => {
                    speed_now * (1.0 - (k - since - 75) as f64 / 25.0).max(0.0)
                }
                // A touch: the press stops and holds against the part.
                Contact::Held { since } => speed_now * (1.0 - (k - since) as f64 / 25.0).max(0.0),
                _ => speed_now,
            };
            depth_total += v_down * DT;
            let penetration = (depth_total - self.gap).max(0.0);
            let force = match state {
                Contact::Approach | Contact::Loading | Contact::Held { .. } => {
                    self.stiffness * penetration
                }
                Contact::Dropping { at, from } => {
                    let s = ((k - at) as f64 / self.drop_samples as f64).min(1.0);
                    let ease = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
                    from * (1.0 - self.drop_share * ease) + self.ring(k, at)
                }
                Contact::Seated { since } => {
                    let since_snap = since - self.drop_samples;
                    let base = self.snap_force * (1.0 - self.drop_share);
                    base + 3.0 * self.stiffness * (depth_total - retract_from)
                        + self.ring(k, since_snap)
                }
            };
            // State changes.
            state = match state {
                Contact::Approach if penetration > 0.0 => Contact::Loading,
                Contact::Loading if force >= self.snap_force => {
                    Contact::Dropping { at: k, from: force }
                }
                Contact::Loading if force >= self.touch_force && self.snap_force.is_infinite() => {
                    Contact::Held { since: k }
                }
                Contact::Dropping { at, .. } if k >= at + self.drop_samples => {
                    retract_from = depth_total;
                    Contact::Seated { since: k }
                }
                s => s,
            };
            if let Contact::Dropping { at, .. } = state
                && k == at
            {
                snap_peak = Some(at);
            }
            let mut f = self.dir * force;
            if let Some((ts, len, fb)) = self.bump {
                let s = (t - ts) / (len as f64 * DT);
                if (0.0..1.0).contains(&s) {
                    f += fb * (std::f64::consts::PI * s).sin();
                }
            }
            // Arm motion and torques.
            let qd = self
                .arm
                .joint_velocity(&self.q, &Vector3::new(0.0, 0.0, -v_down));
            let g = self.arm.gravity_torque(&self.q);
            let c = self.arm.contact_torque(&self.q, &f);
            let mut tau = [0.0; MAX_CH];
            for j in 0..n {
                drift[j] = 0.999 * drift[j] + 0.002 * self.rng.normal();
                // Friction follows the direction of motion while a joint
                // moves; at rest it holds what it had (stiction).
                if qd[j].abs() > 1e-4 {
                    sticking[j] += 0.5 * ((qd[j] / 2e-4).tanh() - sticking[j]);
                }
                let sgn = sticking[j];
                let stribeck = self.stribeck[j] * (-(qd[j] / 2e-3).powi(2)).exp();
                let friction =
                    (self.coulomb[j] * (1.0 + drift[j]) + stribeck) * sgn + self.viscous[j] * qd[j];
                // Stick-slip: torque builds while a joint sticks, then slips.
                if stick_rate[j] == 0.0 && self.rng.uniform() < self.stick_slip_rate * DT / n as f64
                {
                    stick_rate[j] = self.rng.range(0.1, 0.6) * sgn.signum(); // Nm/s
                }
                stick[j] += stick_rate[j] * DT;
                if stick[j].abs() > 0.05 && self.rng.uniform() < 0.02 {
                    stick[j] = 0.0;
                    stick_rate[j] = 0.0;
                }
                tau[j] = g[j] + friction + stick[j] + c[j] + self.noise * self.rng.normal();
            }
            tau_out.push(tau);
            for j in 0..n {
                self.q[j] += qd[j] * DT;
            }
            k += 1;
            let done = match state {
                Contact::Seated { since } => k > since + 100,
                Contact::Held { since } => k > since + 150,
                _ => false,
            };
            if done || k > 4000 {
                break;
            }
        }
        // The peak: the sample of the largest noise-free change, found from
        // the force profile (the drop ends at at + drop_samples; the ring can
        // push a little beyond it).
        let snap = snap_peak.map(|at| self.peak_index(at));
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

    /// The ringing added to the force after the snap at sample `at`.
    fn ring(&self, k: usize, at: usize) -> f64 {
        let s = (k as f64 - (at + self.drop_samples) as f64) * DT;
        if s < 0.0 {
            return 0.0;
        }
        -0.25
            * self.drop_share
            * self.snap_force
            * (-s / self.ring_tau).exp()
            * (std::f64::consts::TAU * self.ring_hz * s).sin()
    }

    /// The sample (after a snap starting at `at`) where the force is
    /// farthest below its value at the snap: the transient's peak.
    fn peak_index(&self, at: usize) -> usize {
        let drop = |k: usize| {
            let s = ((k - at) as f64 / self.drop_samples as f64).min(1.0);
            let ease = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
            self.drop_share * ease * self.snap_force - self.ring(k, at)
        };
        (at..at + self.drop_samples + 10)
            .max_by(|&a, &b| drop(a).total_cmp(&drop(b)))
            .expect("a non-empty range")
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Contact {
    Approach,
    Loading,
    Dropping { at: usize, from: f64 },
    Seated { since: usize },
    Held { since: usize },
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
