//! The physics of a snap-fit press, sample by sample: one model used by the
//! training data generator ([`crate::synth`]), robot-io's simulated arm and
//! the in-process simulator.
//!
//! - [`Sensor`]: the measured joint torques from q, q̇ and the contact
//!   force: gravity of the links + joint friction (Coulomb with a Stribeck
//!   bump and a drifting level, viscous, stick-slip) − Jᵀ·F + sensor noise.
//! - [`Part`]: a snap-fit part's contact state machine: fed the tool's
//!   depth every sample, it answers the contact force (N) and its events
//!   (contact, snap with the sample of the transient's peak, release).
//! - [`Bump`]: a hand or a cable bumping the tool (a hard negative).
//! - [`Station`]: parts placed under the tool one after another, at a
//!   fixed top in the arm's base frame, each with its own random draws
//!   ([`PartRanges`]): what the live arm presses.
//!
//! Nothing here allocates; every random number comes from a seeded
//! [`Rng`] the caller owns, so a seed gives the same numbers everywhere.

use nalgebra::Vector3;

use motion::rng::Rng;

use crate::kinematics::Arm;
use crate::rnn::{MAX_CH, Vector};

/// Sample time (s), 250 Hz.
pub const DT: f64 = 0.004;

/// Coulomb friction per joint (Nm), the range of the draws.
pub const COULOMB: (f64, f64) = (0.3, 1.2);
/// Stribeck bump per joint (Nm).
pub const STRIBECK: (f64, f64) = (0.05, 0.3);
/// Viscous friction per joint (Nm s/rad).
pub const VISCOUS: (f64, f64) = (0.5, 2.0);
/// Stick-slip events per second (over all joints).
pub const STICK_SLIP_RATE: (f64, f64) = (0.2, 1.0);
/// Torque sensor noise σ (Nm).
pub const NOISE: (f64, f64) = (0.01, 0.03);
/// Height of a bump's direction (its z share), ± this.
pub const BUMP_ELEVATION: f64 = 0.3;
/// Share of a touch's (never reached) threshold at which the synthetic
/// press stops and holds ([`Contact::Held`]).
pub const TOUCH_FORCE_SHARE: (f64, f64) = (0.4, 0.9);

/// The friction parameters of one arm.
#[derive(Debug, Clone, PartialEq)]
pub struct FrictionParams {
    /// Coulomb level per joint (Nm).
    pub coulomb: Vector,
    /// Stribeck bump per joint (Nm), gone above about 2 mrad/s.
    pub stribeck: Vector,
    /// Viscous friction per joint (Nm s/rad).
    pub viscous: Vector,
    /// Stick-slip events per second.
    pub stick_slip_rate: f64,
}

impl FrictionParams {
    /// Drawn from `rng` within [`COULOMB`], [`STRIBECK`], [`VISCOUS`] and
    /// [`STICK_SLIP_RATE`], in this order (every channel drawn, used or not).
    pub fn random(rng: &mut Rng) -> Self {
        let coulomb = std::array::from_fn(|_| rng.range(COULOMB.0, COULOMB.1));
        let stribeck = std::array::from_fn(|_| rng.range(STRIBECK.0, STRIBECK.1));
        let viscous = std::array::from_fn(|_| rng.range(VISCOUS.0, VISCOUS.1));
        Self {
            coulomb,
            stribeck,
            viscous,
            stick_slip_rate: rng.range(STICK_SLIP_RATE.0, STICK_SLIP_RATE.1),
        }
    }
}

/// The joint torque sensor of an arm and the friction it feels, with the
/// friction's state (drift, direction held at rest, stick-slip build-up).
#[derive(Debug, Clone, PartialEq)]
pub struct Sensor {
    n: usize,
    friction: FrictionParams,
    noise: f64,
    drift: Vector,
    sticking: Vector,
    stick: Vector,
    stick_rate: Vector,
    reversing: [bool; MAX_CH],
}

/// The presliding displacement of a joint's friction (rad): reversing, the
/// friction turns over a few times this (a harmonic drive's presliding
/// regime is about 1e-4..1e-3 rad).
pub const PRESLIDING: f64 = 2e-4;

impl Sensor {
    /// A sensor on `n` joints with `friction`, noise σ `noise` (Nm), and
    /// the friction's direction per joint to start with (−1..1; 0 at rest).
    pub fn new(n: usize, friction: FrictionParams, noise: f64, sticking: Vector) -> Self {
        Self {
            n,
            friction,
            noise,
            drift: [0.0; MAX_CH],
            sticking,
            stick: [0.0; MAX_CH],
            stick_rate: [0.0; MAX_CH],
            reversing: [false; MAX_CH],
        }
    }

    /// The friction parameters.
    pub fn friction(&self) -> &FrictionParams {
        &self.friction
    }

    /// The measured joint torques of one sample of `dt`: the arm at `q`
    /// moving at `qd`, a force `f` (N, base frame) pushing on the tool.
    /// Friction follows the direction of motion while a joint moves and
    /// holds what it had at rest (stiction); its level drifts; stick-slip
    /// builds torque on a sticking joint, then lets go.
    pub fn measure(
        &mut self,
        arm: &Arm,
        q: &Vector,
        qd: &Vector,
        f: &Vector3<f64>,
        dt: f64,
        rng: &mut Rng,
    ) -> Vector {
        let g = arm.gravity_torque(q);
        let c = arm.contact_torque(q, f);
        let p = &self.friction;
        let n = self.n;
        let mut tau = [0.0; MAX_CH];
        for j in 0..n {
            self.drift[j] = 0.999 * self.drift[j] + 0.002 * rng.normal();
            if qd[j].abs() > 1e-4 {
                let target = (qd[j] / 2e-4).tanh();
                // A reversal (or a breakaway from no direction) goes
                // through presliding: the friction turns over the
                // displacement, not within a few samples (Dahl). A motion
                // that keeps its direction, as every synthetic press does,
                // never gets here.
                if !self.reversing[j] && self.sticking[j] * target <= 0.0 {
                    self.reversing[j] = true;
                }
                if self.reversing[j] {
                    let share = (qd[j].abs() * dt / PRESLIDING).min(1.0);
                    self.sticking[j] += share * (target - self.sticking[j]);
                    if (target - self.sticking[j]).abs() < 0.1 {
                        self.reversing[j] = false;
                    }
                } else {
                    self.sticking[j] += 0.5 * (target - self.sticking[j]);
                }
            }
            let sgn = self.sticking[j];
            let stribeck = p.stribeck[j] * (-(qd[j] / 2e-3).powi(2)).exp();
            let friction =
                (p.coulomb[j] * (1.0 + self.drift[j]) + stribeck) * sgn + p.viscous[j] * qd[j];
            if self.stick_rate[j] == 0.0 && rng.uniform() < p.stick_slip_rate * dt / n as f64 {
                self.stick_rate[j] = rng.range(0.1, 0.6) * sgn.signum(); // Nm/s
            }
            self.stick[j] += self.stick_rate[j] * dt;
            if self.stick[j].abs() > 0.05 && rng.uniform() < 0.02 {
                self.stick[j] = 0.0;
                self.stick_rate[j] = 0.0;
            }
            tau[j] = g[j] + friction + self.stick[j] + c[j] + self.noise * rng.normal();
        }
        tau
    }
}

/// A bump on the tool: a force rising and falling as a half sine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bump {
    /// Start (s, on the caller's clock).
    pub start: f64,
    /// Samples it lasts.
    pub samples: usize,
    /// Peak force (N, base frame).
    pub force: Vector3<f64>,
}

impl Bump {
    /// Drawn from `rng`: a direction mostly sideways (its z share within
    /// ±[`BUMP_ELEVATION`]), then the start, the length and the peak within
    /// the ranges of `r`.
    pub fn random(rng: &mut Rng, r: &PartRanges) -> Self {
        let a = rng.range(0.0, std::f64::consts::TAU);
        let e = rng.range(-BUMP_ELEVATION, BUMP_ELEVATION);
        let d = Vector3::new(
            a.cos() * (1.0 - e * e).sqrt(),
            a.sin() * (1.0 - e * e).sqrt(),
            e,
        );
        Self {
            start: rng.range(r.bump_start.0, r.bump_start.1),
            samples: rng.range(r.bump_samples.0, r.bump_samples.1) as usize,
            force: d * rng.range(r.bump_force.0, r.bump_force.1),
        }
    }

    /// Its force at time `t` (s, on the clock of [`Bump::start`]) with
    /// samples of `dt`; `None` outside the bump.
    pub fn force_at(&self, t: f64, dt: f64) -> Option<Vector3<f64>> {
        let s = (t - self.start) / (self.samples as f64 * dt);
        (0.0..1.0)
            .contains(&s)
            .then(|| self.force * (std::f64::consts::PI * s).sin())
    }
}

/// The ranges a part's random draws come from (defaults: the synthetic
/// data's).
#[derive(Debug, Clone, PartialEq)]
pub struct PartRanges {
    /// Each part's top lies this far above the nominal top (m; negative:
    /// below). Live parts only: the synthetic press draws its gap instead.
    pub height_jitter: (f64, f64),
    /// Force at which the part snaps (N).
    pub snap_force: (f64, f64),
    /// Contact stiffness before the snap (N/m).
    pub stiffness: (f64, f64),
    /// Share of the force lost at the snap.
    pub drop_share: (f64, f64),
    /// Samples the drop takes, drawn in [lo, hi) and truncated.
    pub drop_samples: (f64, f64),
    /// Ringing after the snap: frequency (Hz).
    pub ring_hz: (f64, f64),
    /// Ringing after the snap: decay time (s).
    pub ring_tau: (f64, f64),
    /// Sideways tilt of the contact force (its horizontal share).
    pub tilt: (f64, f64),
    /// Share of parts that never snap (touches, hard negatives).
    pub touch_share: f64,
    /// Share of parts with a bump on the tool (hard negatives).
    pub bump_share: f64,
    /// A bump's start (s; live: after the tool came near the part).
    pub bump_start: (f64, f64),
    /// A bump's length (samples, truncated).
    pub bump_samples: (f64, f64),
    /// A bump's peak force (N).
    pub bump_force: (f64, f64),
}

impl Default for PartRanges {
    fn default() -> Self {
        Self {
            height_jitter: (-0.00075, 0.00075),
            snap_force: (2.5, 4.5),
            stiffness: (2000.0, 5000.0),
            drop_share: (0.55, 0.75),
            drop_samples: (5.0, 9.0),
            ring_hz: (25.0, 50.0),
            ring_tau: (0.01, 0.03),
            tilt: (0.0, 0.15),
            touch_share: 10.0 / 60.0,
            bump_share: 0.4,
            bump_start: (0.3, 1.5),
            bump_samples: (15.0, 40.0),
            bump_force: (0.5, 2.0),
        }
    }
}

impl PartRanges {
    /// The direction of the contact force from a draw of its azimuth and
    /// tilt (mostly up, a little sideways).
    pub fn direction(side: f64, tilt: f64) -> Vector3<f64> {
        Vector3::new(tilt * side.cos(), tilt * side.sin(), 1.0).normalize()
    }

    /// A live part's draws, from `rng` in a fixed order: whether it snaps,
    /// the force's direction, threshold, stiffness, drop, ring, height,
    /// and whether (and which) bump comes with it.
    pub fn draw(&self, rng: &mut Rng, dt: f64, clearance: f64) -> (PartParams, Option<Bump>) {
        let snaps = rng.uniform() >= self.touch_share;
        let side = rng.range(0.0, std::f64::consts::TAU);
        let tilt = rng.range(self.tilt.0, self.tilt.1);
        let snap_force = rng.range(self.snap_force.0, self.snap_force.1);
        let p = PartParams {
            gap: -rng.range(self.height_jitter.0, self.height_jitter.1),
            stiffness: rng.range(self.stiffness.0, self.stiffness.1),
            snap_force: if snaps { snap_force } else { f64::INFINITY },
            drop_share: rng.range(self.drop_share.0, self.drop_share.1),
            drop_samples: (rng.range(self.drop_samples.0, self.drop_samples.1) as usize).max(1),
            ring_hz: rng.range(self.ring_hz.0, self.ring_hz.1),
            ring_tau: rng.range(self.ring_tau.0, self.ring_tau.1),
            dir: Self::direction(side, tilt),
            touch_force: f64::INFINITY,
            clearance,
            dt,
        };
        let bump = (rng.uniform() < self.bump_share).then(|| Bump::random(rng, self));
        (p, bump)
    }
}

/// One part's drawn parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartParams {
    /// Contact starts at this depth (m; the depth is the caller's: below
    /// the start of a synthetic press, below the nominal top live).
    pub gap: f64,
    /// Contact stiffness (N/m).
    pub stiffness: f64,
    /// Force at which the part snaps (N); infinite for a touch.
    pub snap_force: f64,
    /// Share of the force lost at the snap.
    pub drop_share: f64,
    /// Samples the drop takes (≥ 1).
    pub drop_samples: usize,
    /// Ringing after the snap: frequency (Hz).
    pub ring_hz: f64,
    /// Ringing after the snap: decay time (s).
    pub ring_tau: f64,
    /// Direction of the contact force (unit; mostly up).
    pub dir: Vector3<f64>,
    /// A touch (a part that never snaps) is held from this force on: the
    /// synthetic press stops there ([`Contact::Held`]); infinite: never.
    pub touch_force: f64,
    /// After contact, the tool this far above the part's top has left it
    /// (m): [`PartEvent::Released`].
    pub clearance: f64,
    /// Sample time (s).
    pub dt: f64,
}

/// Where the contact is (samples counted from the part's first).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Contact {
    /// The tool has not touched the part.
    Approach,
    /// The force grows with the penetration.
    Loading,
    /// The part gives way: the force falls from `from` since sample `at`.
    Dropping {
        /// The snap's first sample.
        at: usize,
        /// The force then (N).
        from: f64,
    },
    /// Snapped and settled: the part sits, stiffer, since sample `since`.
    Seated {
        /// The first seated sample.
        since: usize,
    },
    /// A touch at its holding force since sample `since` (see
    /// [`PartParams::touch_force`]); the force still follows the depth.
    Held {
        /// The first held sample.
        since: usize,
    },
    /// The tool has left the part: no force.
    Released,
}

/// What a sample of a part brought.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PartEvent {
    /// The tool touched the part.
    Contact,
    /// The part gave way at this sample; the transient's peak (the label,
    /// the centre of the paper's positive window) comes `peak_in` samples
    /// later.
    Snap {
        /// Samples from this one to the peak.
        peak_in: usize,
    },
    /// The tool has left the part.
    Released,
}

/// A part's answer to one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartSample {
    /// Contact force (N, along [`PartParams::dir`]).
    pub force: f64,
    /// What happened, if anything.
    pub event: Option<PartEvent>,
}

/// A snap-fit part under the tool, stepped once per sample.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    p: PartParams,
    state: Contact,
    k: usize,
    retract_from: f64,
}

impl Part {
    /// A part not yet touched.
    pub fn new(p: PartParams) -> Self {
        Self {
            p,
            state: Contact::Approach,
            k: 0,
            retract_from: 0.0,
        }
    }

    /// Its parameters.
    pub fn params(&self) -> &PartParams {
        &self.p
    }

    /// Where the contact is.
    pub fn state(&self) -> Contact {
        self.state
    }

    /// Samples stepped.
    pub fn samples(&self) -> usize {
        self.k
    }

    /// One sample with the tool at `depth` (m, increasing downwards; the
    /// contact starts at [`PartParams::gap`]): the contact force and what
    /// happened. Before the snap the force is the stiffness times the
    /// penetration; at the threshold it falls by the drop share within the
    /// drop's samples, rings and settles; the seated part is three times
    /// as stiff. The force never pulls.
    pub fn step(&mut self, depth: f64) -> PartSample {
        let p = self.p;
        let k = self.k;
        self.k += 1;
        if self.state == Contact::Released {
            return PartSample {
                force: 0.0,
                event: None,
            };
        }
        if self.state != Contact::Approach && depth < p.gap - p.clearance {
            self.state = Contact::Released;
            return PartSample {
                force: 0.0,
                event: Some(PartEvent::Released),
            };
        }
        let penetration = (depth - p.gap).max(0.0);
        let force = match self.state {
            Contact::Approach | Contact::Loading | Contact::Held { .. } => {
                p.stiffness * penetration
            }
            Contact::Dropping { at, from } => {
                let s = ((k - at) as f64 / p.drop_samples as f64).min(1.0);
                let ease = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
                from * (1.0 - p.drop_share * ease) + self.ring(k, at)
            }
            Contact::Seated { since } => {
                let since_snap = since - p.drop_samples;
                let base = p.snap_force * (1.0 - p.drop_share);
                (base + 3.0 * p.stiffness * (depth - self.retract_from) + self.ring(k, since_snap))
                    .max(0.0)
            }
            Contact::Released => 0.0,
        };
        let mut event = None;
        self.state = match self.state {
            Contact::Approach if penetration > 0.0 => {
                event = Some(PartEvent::Contact);
                Contact::Loading
            }
            Contact::Loading if force >= p.snap_force => {
                event = Some(PartEvent::Snap {
                    peak_in: self.peak_index(k) - k,
                });
                Contact::Dropping { at: k, from: force }
            }
            Contact::Loading if force >= p.touch_force && p.snap_force.is_infinite() => {
                Contact::Held { since: k }
            }
            Contact::Dropping { at, .. } if k >= at + p.drop_samples => {
                self.retract_from = depth;
                Contact::Seated { since: k }
            }
            s => s,
        };
        PartSample { force, event }
    }

    /// The ringing added to the force after the snap at sample `at`.
    fn ring(&self, k: usize, at: usize) -> f64 {
        let p = &self.p;
        let s = (k as f64 - (at + p.drop_samples) as f64) * p.dt;
        if s < 0.0 {
            return 0.0;
        }
        -0.25
            * p.drop_share
            * p.snap_force
            * (-s / p.ring_tau).exp()
            * (std::f64::consts::TAU * p.ring_hz * s).sin()
    }

    /// The sample (after a snap starting at `at`) where the force is
    /// farthest below its value at the snap: the transient's peak (the
    /// drop ends at at + drop_samples; the ring can push a little beyond).
    fn peak_index(&self, at: usize) -> usize {
        let p = &self.p;
        let drop = |k: usize| {
            let s = ((k - at) as f64 / p.drop_samples as f64).min(1.0);
            let ease = 0.5 - 0.5 * (std::f64::consts::PI * s).cos();
            p.drop_share * ease * p.snap_force - self.ring(k, at)
        };
        (at..at + p.drop_samples + 10)
            .max_by(|&a, &b| drop(a).total_cmp(&drop(b)))
            .expect("a non-empty range")
    }
}

/// Where the parts are and what they are drawn from.
#[derive(Debug, Clone, PartialEq)]
pub struct StationConfig {
    /// The nominal top of a part in the arm's base frame (m).
    pub top: Vector3<f64>,
    /// The tool touches a part only within this horizontal distance of
    /// the top (m).
    pub radius: f64,
    /// After contact, the tool this far above the part's top has left it
    /// (m); the next part is placed.
    pub clearance: f64,
    /// The draws of each part.
    pub ranges: PartRanges,
    /// Sample time (s).
    pub dt: f64,
}

/// The tool this close above a part's top (m), inside the radius and
/// moving down, starts the part's bump clock ([`PartRanges::bump_start`]):
/// the synthetic presses start 1.5–3 mm above the contact.
pub const APPROACH: f64 = 0.003;

/// The tool moving down faster than this (m/s) is pressing.
const DOWN_SPEED: f64 = 0.0005;

/// The depth a tool beside the part (outside the radius) is taken at (m):
/// far above it.
const BESIDE: f64 = -1.0;

/// A station event: what a part did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StationEvent {
    /// Which part (0 = the first).
    pub part: u32,
    /// What happened.
    pub event: PartEvent,
    /// The contact force at the event's sample (N).
    pub force: f64,
    /// The part's snap threshold (N; infinite for a touch).
    pub snap_force: f64,
}

/// The station's answer to one sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StationSample {
    /// The force on the tool (N, base frame): the part's and a bump's.
    pub force: Vector3<f64>,
    /// What a part did, if anything.
    pub event: Option<StationEvent>,
}

/// Snap-fit parts under the tool, one after another: when the tool has
/// left a part it touched, the next one (new draws) is placed.
#[derive(Debug, Clone, PartialEq)]
pub struct Station {
    cfg: StationConfig,
    rng: Rng,
    dt: f64,
    index: u32,
    part: Part,
    bump: Option<Bump>,
    armed_at: Option<usize>,
    last_z: Option<f64>,
    clear: bool,
}

impl Station {
    /// The first part placed; every draw from `seed`.
    pub fn new(cfg: StationConfig, seed: u64) -> Self {
        let dt = cfg.dt;
        let mut rng = Rng::new(seed);
        let (p, bump) = cfg.ranges.draw(&mut rng, dt, cfg.clearance);
        Self {
            cfg,
            rng,
            dt,
            index: 0,
            part: Part::new(p),
            bump,
            armed_at: None,
            last_z: None,
            clear: false,
        }
    }

    /// The part under the tool now.
    pub fn part(&self) -> &Part {
        &self.part
    }

    /// Its index (0 = the first).
    pub fn index(&self) -> u32 {
        self.index
    }

    /// Its bump, if it has one.
    pub fn bump(&self) -> Option<&Bump> {
        self.bump.as_ref()
    }

    /// The configuration.
    pub fn config(&self) -> &StationConfig {
        &self.cfg
    }

    /// One sample with the tool point at `tool` (m, base frame; the arm's
    /// true position): the force on the tool and what the part did. A
    /// released part is replaced by the next one, which takes the next
    /// sample.
    pub fn step(&mut self, tool: &Vector3<f64>) -> StationSample {
        let c = &self.cfg;
        let (dx, dy) = (tool.x - c.top.x, tool.y - c.top.y);
        let inside = dx * dx + dy * dy <= c.radius * c.radius;
        let mut depth = if inside { c.top.z - tool.z } else { BESIDE };
        // A part is placed as the tool clears the last one: it can be
        // touched only once the tool has been above its top.
        if !self.clear {
            if depth <= self.part.params().gap {
                self.clear = true;
            } else {
                depth = BESIDE;
            }
        }
        let k = self.part.samples();
        // The bump clock starts when the tool, moving down, comes near.
        let down = self
            .last_z
            .is_some_and(|z| (z - tool.z) > DOWN_SPEED * self.dt);
        self.last_z = Some(tool.z);
        if self.armed_at.is_none() && inside && down && depth > self.part.params().gap - APPROACH {
            self.armed_at = Some(k);
        }
        let s = self.part.step(depth);
        let p = *self.part.params();
        let mut force = p.dir * s.force;
        if let (Some(b), Some(k0)) = (&self.bump, self.armed_at)
            && let Some(fb) = b.force_at((k - k0) as f64 * self.dt, self.dt)
        {
            force += fb;
        }
        let event = s.event.map(|event| StationEvent {
            part: self.index,
            event,
            force: s.force,
            snap_force: p.snap_force,
        });
        if s.event == Some(PartEvent::Released) {
            let (p, bump) = self
                .cfg
                .ranges
                .draw(&mut self.rng, self.dt, self.cfg.clearance);
            self.part = Part::new(p);
            self.bump = bump;
            self.index += 1;
            self.armed_at = None;
            self.clear = false;
        }
        StationSample { force, event }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn part(snap_force: f64) -> PartParams {
        PartParams {
            gap: 0.002,
            stiffness: 3000.0,
            snap_force,
            drop_share: 0.6,
            drop_samples: 6,
            ring_hz: 30.0,
            ring_tau: 0.02,
            dir: Vector3::z(),
            touch_force: f64::INFINITY,
            clearance: 0.001,
            dt: DT,
        }
    }

    /// Steps `p` down at 1.5 mm/s for `samples`, then up at 6 mm/s for
    /// `up`: the forces and the events with their samples.
    fn press(p: &mut Part, samples: usize, up: usize) -> (Vec<f64>, Vec<(usize, PartEvent)>) {
        let mut depth = 0.0;
        let mut forces = Vec::new();
        let mut events = Vec::new();
        for k in 0..samples + up {
            depth += if k < samples { 0.0015 } else { -0.006 } * DT;
            let s = p.step(depth);
            forces.push(s.force);
            if let Some(e) = s.event {
                events.push((k, e));
            }
        }
        (forces, events)
    }

    #[test]
    fn a_part_snaps_at_its_threshold_and_is_released_when_the_tool_has_left() {
        let mut p = Part::new(part(3.0));
        let (f, ev) = press(&mut p, 1500, 500);
        assert_eq!(ev.len(), 3, "{ev:?}");
        // Contact at 2 mm: 1.333 s at 1.5 mm/s, sample 333.
        assert_eq!(ev[0], (333, PartEvent::Contact));
        // 3 N at 3000 N/m is 1 mm further: 167 samples later.
        let (at, PartEvent::Snap { peak_in }) = ev[1] else {
            panic!("{ev:?}")
        };
        assert!((499..=501).contains(&at), "snap at {at}");
        assert!(f[at] >= 3.0 && f[at - 1] < 3.0, "{} {}", f[at - 1], f[at]);
        // The peak: the drop's end or a little beyond (the ring).
        assert!((5..=10).contains(&peak_in), "peak {peak_in} after the snap");
        let low = (at..at + 16)
            .min_by(|&a, &b| f[a].total_cmp(&f[b]))
            .unwrap();
        assert!(low.abs_diff(at + peak_in) <= 1, "{low} vs {}", at + peak_in);
        assert!(f[at + 6] < 3.0 * 0.5, "lost the drop share: {}", f[at + 6]);
        // Seated: stiffer, and the force never pulls while the tool rises.
        assert!(f[1499] > f[at + 20]);
        assert!(f[1500..].iter().all(|&x| x >= 0.0));
        assert_eq!(ev[2].1, PartEvent::Released);
        // Released once the tool is 1 mm above the top (gap 2 mm): the
        // retract from 9 mm takes (9 − 1) mm / 6 mm/s.
        let expected = 1500 + ((0.009 - 0.001) / 0.006 / DT) as usize;
        assert!(ev[2].0.abs_diff(expected) <= 2, "{} vs {expected}", ev[2].0);
        assert_eq!(p.state(), Contact::Released);
    }

    #[test]
    fn a_touch_never_snaps() {
        let mut p = Part::new(part(f64::INFINITY));
        let (f, ev) = press(&mut p, 1000, 800);
        assert_eq!(
            ev.iter().map(|e| e.1).collect::<Vec<_>>(),
            [PartEvent::Contact, PartEvent::Released]
        );
        // 4 mm into it at 3000 N/m.
        assert!((f[999] - 12.0).abs() < 0.01, "{}", f[999]);
    }

    fn station(seed: u64) -> Station {
        let cfg = StationConfig {
            top: Vector3::new(0.5, 0.0, 0.2),
            radius: 0.01,
            clearance: 0.001,
            ranges: PartRanges {
                touch_share: 0.3,
                bump_share: 0.5,
                ..PartRanges::default()
            },
            dt: DT,
        };
        Station::new(cfg, seed)
    }

    /// Presses `parts` parts: the tool down from 3 mm above the top at 1.5
    /// mm/s until 1.5 mm after the snap (or 5 mm below the top), then up
    /// until released: per part its parameters and its events.
    fn run(st: &mut Station, parts: usize) -> Vec<(PartParams, Vec<PartEvent>)> {
        let mut out = Vec::new();
        let mut z;
        for _ in 0..parts {
            // From the press height, 3 mm above the nominal top.
            z = 0.203;
            let p = *st.part().params();
            let index = st.index();
            let mut events = Vec::new();
            let mut down = true;
            let mut snapped_at = None;
            while st.index() == index {
                z += if down { -0.0015 } else { 0.006 } * DT;
                let s = st.step(&Vector3::new(0.5, 0.001, z));
                if let Some(e) = s.event {
                    assert_eq!(e.part, index);
                    events.push(e.event);
                    if matches!(e.event, PartEvent::Snap { .. }) {
                        snapped_at = Some(z);
                    }
                }
                if snapped_at.is_some_and(|s| s - z > 0.0015) || z < 0.195 {
                    down = false;
                }
                assert!(z < 0.21, "part {index} never released");
            }
            out.push((p, events));
        }
        out
    }

    #[test]
    fn the_station_places_part_after_part_each_drawn_anew_and_the_seed_repeats_them() {
        let mut st = station(5);
        let parts = run(&mut st, 30);
        let snaps = parts.iter().filter(|p| p.0.snap_force.is_finite()).count();
        assert!((12..=27).contains(&snaps), "{snaps} of 30 parts snap");
        for (p, ev) in &parts {
            let want: &[fn(&PartEvent) -> bool] = if p.snap_force.is_finite() {
                &[
                    |e| *e == PartEvent::Contact,
                    |e| matches!(e, PartEvent::Snap { .. }),
                    |e| *e == PartEvent::Released,
                ]
            } else {
                &[|e| *e == PartEvent::Contact, |e| *e == PartEvent::Released]
            };
            assert_eq!(ev.len(), want.len(), "{ev:?}");
            assert!(ev.iter().zip(want).all(|(e, w)| w(e)), "{ev:?}");
            assert!((2.5..4.5).contains(&p.snap_force) || p.snap_force.is_infinite());
            assert!((2000.0..5000.0).contains(&p.stiffness));
            assert!((-0.00075..0.00075).contains(&p.gap));
        }
        // Every part its own draws.
        for w in parts.windows(2) {
            assert_ne!(w[0].0.stiffness, w[1].0.stiffness);
        }
        // The same seed, the same parts; another seed, others.
        let again = run(&mut station(5), 30);
        assert_eq!(again, parts);
        let other = run(&mut station(6), 3);
        assert_ne!(other[0].0, parts[0].0);
    }

    #[test]
    fn a_bump_starts_when_the_tool_comes_near_and_a_tool_beside_the_part_never_touches_it() {
        // Find a part with a bump; measure when its force appears.
        let mut st = station(11);
        while st.bump().is_none() {
            let i = st.index();
            // Touch and leave.
            let mut z = 0.2;
            while st.index() == i {
                z -= 0.0001;
                st.step(&Vector3::new(0.5, 0.0, z));
                if st.part().state() != Contact::Approach {
                    z = 0.21;
                }
            }
        }
        let b = *st.bump().unwrap();
        // At rest 10 mm above, then down at 1.5 mm/s.
        let mut z = 0.21;
        for _ in 0..100 {
            assert_eq!(st.step(&Vector3::new(0.5, 0.0, z)).force, Vector3::zeros());
        }
        let gap = st.part().params().gap;
        let mut first = None;
        for k in 0..2000usize {
            z -= 0.0015 * DT;
            let s = st.step(&Vector3::new(0.5, 0.0, z));
            if first.is_none() && s.force.norm() > 0.0 && st.part().state() == Contact::Approach {
                first = Some(k);
            }
        }
        // Armed 3 mm above the part's top (10 − 3 mm + gap down), then
        // the bump's start.
        let armed = ((0.01 - APPROACH + gap) / 0.0015 / DT) as usize;
        let expected = armed + (b.start / DT) as usize;
        let first = first.expect("the bump came before the contact");
        assert!(first.abs_diff(expected) <= 3, "{first} vs {expected}");
        // A part placed while the tool is still below its top (its top
        // higher than the last one's) is touched only from above.
        let mut st = station(3);
        for k in 0..300 {
            let s = st.step(&Vector3::new(0.5, 0.0, 0.199 + k as f64 * 1e-6));
            assert_eq!(s.event, None, "sample {k}");
        }
        let mut s = st.step(&Vector3::new(0.5, 0.0, 0.21));
        for k in 0..20_000 {
            s = st.step(&Vector3::new(0.5, 0.0, 0.21 - k as f64 * 1e-6));
            if s.event.is_some() {
                break;
            }
        }
        assert_eq!(s.event.map(|e| e.event), Some(PartEvent::Contact));
        // Beside the part: no contact however low.
        let mut st = station(3);
        for k in 0..1000 {
            let s = st.step(&Vector3::new(0.52, 0.0, 0.2 - k as f64 * 1e-5));
            assert_eq!(s.event, None);
        }
    }
}
