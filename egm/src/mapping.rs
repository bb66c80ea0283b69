//! Pure mapping between EGM messages and the cell's values.
//!
//! - [`StateMapper::map`]: an `EgmRobot` → [`Feedback`]: the measured joint
//!   positions in the cell's units (degrees → radians; the 7th axis of a
//!   7-axis arm from the first external joint), the velocity derived from
//!   successive positions and the message clock (the base schema carries no
//!   measured velocity), and the [`ControllerStatus`].
//! - [`SensorEncoder::encode`]: the cell's joint target (position, optional
//!   velocity) → the `EgmSensor` answer (degrees, header with seqno, tm and
//!   type CORRECTION, optional speed reference), encoded into a reused buffer.
//! - [`controller_status`]: motor state + EGM (MCI) state + RAPID execution
//!   state → [`ControllerMode`] and whether the path may run (only motors on
//!   and EGM running).
//! - [`Integrator`]: the cell's acceleration command (`JointCommand.qdd`)
//!   integrated into the position (and velocity) reference EGM guides by.
//!
//! Nothing here allocates once the [`proto`](crate::proto) messages have
//! their capacity.

use shared_types::{JointState, Joints, MAX_JOINTS};

use crate::proto::{
    EgmHeader, EgmJoints, EgmPlanned, EgmRobot, EgmSensor, EgmSpeedRef, MciStateType, MessageType,
    MotorStateType, RapidCtrlExecStateType,
};

/// The robot joints an EGM joint array carries.
pub const ROBOT_JOINTS: usize = 6;

/// Degrees per radian.
const DEG_PER_RAD: f64 = 180.0 / std::f64::consts::PI;

/// A bad mapping input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MappingError {
    /// The cell's joint count is outside 1..=7.
    #[error("joint count {0} is outside 1..={MAX_JOINTS}")]
    JointCount(usize),
    /// The message carries fewer values in a joint array than the cell needs.
    #[error("EgmRobot {field} has {got} values, the cell needs {need}")]
    TooFewJoints {
        /// The field (`feedBack.joints` or `feedBack.externalJoints`).
        field: &'static str,
        /// Values present.
        got: usize,
        /// Values needed.
        need: usize,
    },
    /// A joint value is NaN or infinite.
    #[error("joint {joint} is not finite ({value})")]
    NonFinite {
        /// The cell's joint index.
        joint: usize,
        /// The value.
        value: f64,
    },
}

/// What the 7th axis of a 7-axis arm is (it travels as external joint 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SeventhAxis {
    /// Rotational (the YuMi's arm angle): degrees on the wire, radians in the cell.
    #[default]
    Rotational,
    /// Linear (a track): mm on the wire, m in the cell.
    Linear,
}

/// Which cell joint travels where, and in which unit.
///
/// Cell joints 0..6 are the robot joints 1..6 (`joints[0..6]`), rotational;
/// a 7th cell joint (index 6) is the first external joint. Note that on the
/// YuMi the controller's axis 7 sits physically between axes 2 and 3: the
/// cell's joint 6 is the controller's axis 7, whatever its place in the
/// kinematic chain.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct AxisMap {
    n: usize,
    seventh: SeventhAxis,
}

impl AxisMap {
    /// A map for `n_joints` (1..=7).
    pub fn new(n_joints: usize, seventh: SeventhAxis) -> Result<Self, MappingError> {
        if !(1..=MAX_JOINTS).contains(&n_joints) {
            return Err(MappingError::JointCount(n_joints));
        }
        Ok(Self {
            n: n_joints,
            seventh,
        })
    }

    /// The cell's joint count.
    pub fn n_joints(&self) -> usize {
        self.n
    }

    /// Robot joints on the wire (`joints` array length).
    pub fn robot_joints(&self) -> usize {
        self.n.min(ROBOT_JOINTS)
    }

    /// External joints on the wire (0 or 1).
    pub fn external_joints(&self) -> usize {
        self.n.saturating_sub(ROBOT_JOINTS)
    }

    /// Wire units per cell unit for the external joint.
    fn external_scale(&self) -> f64 {
        match self.seventh {
            SeventhAxis::Rotational => DEG_PER_RAD,
            SeventhAxis::Linear => 1000.0,
        }
    }

    /// Reads the cell's joint values (radians / m) from a joint array and an
    /// external joint array (degrees / mm).
    pub fn from_wire(
        &self,
        joints: &[f64],
        external: &[f64],
        out: &mut Joints,
    ) -> Result<(), MappingError> {
        let nr = self.robot_joints();
        if joints.len() < nr {
            return Err(MappingError::TooFewJoints {
                field: "feedBack.joints",
                got: joints.len(),
                need: nr,
            });
        }
        let ne = self.external_joints();
        if external.len() < ne {
            return Err(MappingError::TooFewJoints {
                field: "feedBack.externalJoints",
                got: external.len(),
                need: ne,
            });
        }
        *out = [0.0; MAX_JOINTS];
        for i in 0..nr {
            out[i] = joints[i] / DEG_PER_RAD;
        }
        for e in 0..ne {
            out[ROBOT_JOINTS + e] = external[e] / self.external_scale();
        }
        for i in 0..self.n {
            if !out[i].is_finite() {
                return Err(MappingError::NonFinite {
                    joint: i,
                    value: out[i],
                });
            }
        }
        Ok(())
    }

    /// Writes the cell's joint values (radians / m) as a joint array and an
    /// external joint array (degrees / mm), reusing their capacity.
    pub fn to_wire(
        &self,
        q: &Joints,
        joints: &mut Vec<f64>,
        external: &mut Vec<f64>,
    ) -> Result<(), MappingError> {
        for i in 0..self.n {
            if !q[i].is_finite() {
                return Err(MappingError::NonFinite {
                    joint: i,
                    value: q[i],
                });
            }
        }
        joints.clear();
        joints.extend(q[..self.robot_joints()].iter().map(|v| v * DEG_PER_RAD));
        external.clear();
        let s = self.external_scale();
        external.extend(q[ROBOT_JOINTS.min(self.n)..self.n].iter().map(|v| v * s));
        Ok(())
    }
}

/// The controller's state as the cell sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControllerMode {
    /// Motors off: the robot stands on its brakes.
    MotorsOff,
    /// A state the controller did not report (or reported as undefined):
    /// the cell does not know that EGM runs.
    Idle,
    /// Motors on and EGM running: the robot follows the cell's positions.
    Running,
    /// Motors on, EGM stopped (not started yet, finished, or the RAPID
    /// program stopped it).
    Stopped,
    /// EGM ended with an error (a communication timeout among them).
    Error,
}

impl ControllerMode {
    /// A short lower-case name for reports and logs.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::MotorsOff => "motors-off",
            Self::Idle => "idle",
            Self::Running => "running",
            Self::Stopped => "stopped",
            Self::Error => "error",
        }
    }
}

impl std::fmt::Display for ControllerMode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Motor, EGM and RAPID state of one `EgmRobot`, and what follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ControllerStatus {
    /// The mode.
    pub mode: ControllerMode,
    /// Whether the cell may run its path: motors on and EGM running.
    pub path_may_run: bool,
    /// Motor state (undefined when absent or unknown).
    pub motors: MotorStateType,
    /// EGM state (undefined when absent or unknown).
    pub mci: MciStateType,
    /// RAPID execution state (undefined when absent or unknown).
    pub rapid: RapidCtrlExecStateType,
    /// `mciConvergenceMet`, when sent.
    pub convergence_met: Option<bool>,
}

/// The mode of a motor state and an EGM state. In this order: motors off →
/// `MotorsOff`; EGM error → `Error`; EGM stopped → `Stopped`; motors on and
/// EGM running → `Running`; anything else (a state undefined or absent) →
/// `Idle`. The RAPID state does not enter: EGM runs only inside a running
/// program's `EGMRunJoint`, and the EGM state says so.
pub fn mode_of(motors: MotorStateType, mci: MciStateType) -> ControllerMode {
    match (motors, mci) {
        (MotorStateType::MotorsOff, _) => ControllerMode::MotorsOff,
        (_, MciStateType::MciError) => ControllerMode::Error,
        (_, MciStateType::MciStopped) => ControllerMode::Stopped,
        (MotorStateType::MotorsOn, MciStateType::MciRunning) => ControllerMode::Running,
        _ => ControllerMode::Idle,
    }
}

/// The [`ControllerStatus`] of a message (absent or unknown codes are undefined).
pub fn controller_status(robot: &EgmRobot) -> ControllerStatus {
    let motors = robot
        .motor_state
        .as_ref()
        .and_then(|m| MotorStateType::try_from(m.state).ok())
        .unwrap_or(MotorStateType::MotorsUndefined);
    let mci = robot
        .mci_state
        .as_ref()
        .and_then(|m| MciStateType::try_from(m.state).ok())
        .unwrap_or(MciStateType::MciUndefined);
    let rapid = robot
        .rapid_exec_state
        .as_ref()
        .and_then(|m| RapidCtrlExecStateType::try_from(m.state).ok())
        .unwrap_or(RapidCtrlExecStateType::RapidUndefined);
    let mode = mode_of(motors, mci);
    ControllerStatus {
        mode,
        path_may_run: mode == ControllerMode::Running,
        motors,
        mci,
        rapid,
        convergence_met: robot.mci_convergence_met,
    }
}

/// Where a [`Feedback`]'s time came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeSource {
    /// `feedBack.time` (µs resolution).
    FeedbackClock,
    /// `header.tm` (ms resolution).
    HeaderTm,
    /// Neither: the nominal 4 ms per sequence number.
    Nominal,
}

/// One `EgmRobot` in the cell's units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feedback {
    /// `header.seqno`, when sent.
    pub seqno: Option<u32>,
    /// The message's time (µs): `feedBack.time`, else `header.tm`, else
    /// nominal; see `time_source`.
    pub time_us: u64,
    /// Where `time_us` came from.
    pub time_source: TimeSource,
    /// Joint count.
    pub n_joints: usize,
    /// Measured positions (rad, or m for a linear 7th axis).
    pub q: Joints,
    /// Velocity derived from this and the previous message's positions and
    /// times (0 for the first message after a reset and when the time did
    /// not advance).
    pub qd: Joints,
    /// Whether `qd` is a finite difference (false: set to 0, see `qd`).
    pub qd_derived: bool,
    /// The controller's planned position (`planned.joints` and
    /// `planned.externalJoints`, in the cell's units), when it sends one
    /// with enough joints.
    pub planned: Option<Joints>,
    /// The controller's state.
    pub status: ControllerStatus,
}

impl Feedback {
    /// Writes joint count, positions and velocities into `state` (seq,
    /// stamp, mode and time are the caller's). `tau` is set to 0: the base
    /// schema has no joint torques, so a consumer must know the cell has no
    /// torque input rather than read these zeros as torques.
    pub fn write_into(&self, state: &mut JointState) {
        state.n_joints = self.n_joints as u32;
        state.q = self.q;
        state.qd = self.qd;
        state.tau = [0.0; MAX_JOINTS];
    }
}

/// Successive `EgmRobot`s → [`Feedback`]s (it remembers the previous
/// position and time to derive the velocity). Call it only for the messages
/// the [`link`](crate::link) applies, in order.
#[derive(Debug, Clone)]
pub struct StateMapper {
    map: AxisMap,
    prev: Option<(u64, Joints, Option<u32>)>,
    /// A message more than this after the previous one gives velocity 0
    /// instead of a difference across the gap (µs).
    max_gap_us: u64,
}

impl StateMapper {
    /// A mapper for `map`; velocities are differences over gaps up to
    /// `max_gap_us` (a longer gap: velocity 0 for that message).
    pub fn new(map: AxisMap, max_gap_us: u64) -> Self {
        Self {
            map,
            prev: None,
            max_gap_us,
        }
    }

    /// The axis map.
    pub fn axis_map(&self) -> &AxisMap {
        &self.map
    }

    /// Forgets the previous message: the next velocity is 0.
    pub fn reset(&mut self) {
        self.prev = None;
    }

    /// Whether [`map`](Self::map) would take the message (joint counts,
    /// finite values), without changing the mapper.
    pub fn check(&self, robot: &EgmRobot) -> Result<(), MappingError> {
        self.positions(robot).map(|_| ())
    }

    fn positions(&self, robot: &EgmRobot) -> Result<Joints, MappingError> {
        let fb = robot.feed_back.as_ref();
        let joints = fb
            .and_then(|f| f.joints.as_ref())
            .map_or(&[][..], |j| &j.joints[..]);
        let ext = fb
            .and_then(|f| f.external_joints.as_ref())
            .map_or(&[][..], |j| &j.joints[..]);
        let mut q = [0.0; MAX_JOINTS];
        self.map.from_wire(joints, ext, &mut q)?;
        Ok(q)
    }

    /// Maps one message. An error leaves the mapper's memory as it was.
    pub fn map(&mut self, robot: &EgmRobot) -> Result<Feedback, MappingError> {
        let q = self.positions(robot)?;
        let fb = robot.feed_back.as_ref();
        let header = robot.header.as_ref();
        let seqno = header.and_then(|h| h.seqno);
        let clock = fb
            .and_then(|f| f.time.as_ref())
            .filter(|c| c.sec != 0 || c.usec != 0);
        let (time_us, time_source) = if let Some(c) = clock {
            (
                c.sec.wrapping_mul(1_000_000).wrapping_add(c.usec),
                TimeSource::FeedbackClock,
            )
        } else if let Some(tm) = header.and_then(|h| h.tm) {
            (u64::from(tm) * 1000, TimeSource::HeaderTm)
        } else {
            let prev_t = self.prev.map_or(0, |p| p.0);
            let steps = match (seqno, self.prev.and_then(|p| p.2)) {
                (Some(s), Some(p)) => u64::from(s.wrapping_sub(p).max(1)),
                _ => 1,
            };
            (prev_t + steps * 4000, TimeSource::Nominal)
        };
        let mut qd = [0.0; MAX_JOINTS];
        let mut qd_derived = false;
        if let Some((t0, q0, _)) = self.prev {
            // header.tm is a u32 of ms: it wraps after 49.7 days.
            let dt_us = if time_source == TimeSource::HeaderTm {
                u64::from(((time_us / 1000) as u32).wrapping_sub((t0 / 1000) as u32)) * 1000
            } else {
                time_us.wrapping_sub(t0)
            };
            if dt_us > 0 && dt_us <= self.max_gap_us {
                let dt = dt_us as f64 * 1e-6;
                for i in 0..self.map.n {
                    qd[i] = (q[i] - q0[i]) / dt;
                }
                qd_derived = true;
            }
        }
        self.prev = Some((time_us, q, seqno));
        let planned = robot.planned.as_ref().and_then(|p| {
            let j = p.joints.as_ref().map_or(&[][..], |j| &j.joints[..]);
            let e = p
                .external_joints
                .as_ref()
                .map_or(&[][..], |j| &j.joints[..]);
            let mut out = [0.0; MAX_JOINTS];
            self.map.from_wire(j, e, &mut out).ok().map(|_| out)
        });
        Ok(Feedback {
            planned,
            seqno,
            time_us,
            time_source,
            n_joints: self.map.n,
            q,
            qd,
            qd_derived,
            status: controller_status(robot),
        })
    }
}

/// Builds and encodes `EgmSensor` answers into reused storage (no
/// allocation per answer).
#[derive(Debug, Clone)]
pub struct SensorEncoder {
    map: AxisMap,
    msg: EgmSensor,
    /// The speed reference's storage while none is sent.
    speed_spare: Option<EgmSpeedRef>,
    buf: Vec<u8>,
    seqno: u32,
}

impl SensorEncoder {
    /// An encoder for `map`; the first answer has seqno `first_seqno`.
    pub fn new(map: AxisMap, first_seqno: u32) -> Self {
        let joints = |n: usize| {
            Some(EgmJoints {
                joints: Vec::with_capacity(n),
            })
        };
        let ext = map.external_joints();
        let msg = EgmSensor {
            header: Some(EgmHeader::default()),
            planned: Some(EgmPlanned {
                joints: joints(ROBOT_JOINTS),
                cartesian: None,
                external_joints: if ext > 0 { joints(ext) } else { None },
                time: None,
            }),
            speed_ref: None,
        };
        let speed_spare = Some(EgmSpeedRef {
            joints: joints(ROBOT_JOINTS),
            cartesians: None,
            external_joints: if ext > 0 { joints(ext) } else { None },
        });
        Self {
            map,
            msg,
            speed_spare,
            buf: Vec::with_capacity(256),
            seqno: first_seqno,
        }
    }

    /// The seqno the next answer gets.
    pub fn next_seqno(&self) -> u32 {
        self.seqno
    }

    /// Fills the message with the target `q` (rad / m) and, when given, the
    /// speed reference `qd` (rad/s / m/s), header seqno (then incremented,
    /// wrapping), `tm_ms` and type CORRECTION, and encodes it. An arm of up
    /// to 6 joints sends no external joints; without `qd` no speed
    /// reference is sent. A non-finite value is refused and nothing changes.
    pub fn encode(
        &mut self,
        tm_ms: u32,
        q: &Joints,
        qd: Option<&Joints>,
    ) -> Result<&[u8], MappingError> {
        let n = self.map.n_joints();
        if let Some(i) = (0..n).find(|&i| !q[i].is_finite()) {
            return Err(MappingError::NonFinite {
                joint: i,
                value: q[i],
            });
        }
        if let Some(v) = qd
            && let Some(i) = (0..n).find(|&i| !v[i].is_finite())
        {
            return Err(MappingError::NonFinite {
                joint: i,
                value: v[i],
            });
        }
        let mut none = Vec::new(); // never grows: the map has no external joint then
        let planned = self.msg.planned.as_mut().expect("built in new");
        let pj = &mut planned.joints.as_mut().expect("built in new").joints;
        let pe = planned
            .external_joints
            .as_mut()
            .map_or(&mut none, |e| &mut e.joints);
        self.map.to_wire(q, pj, pe)?;
        match qd {
            Some(v) => {
                if self.msg.speed_ref.is_none() {
                    self.msg.speed_ref = self.speed_spare.take();
                }
                let sr = self.msg.speed_ref.as_mut().expect("storage kept");
                let sj = &mut sr.joints.as_mut().expect("built in new").joints;
                let se = sr
                    .external_joints
                    .as_mut()
                    .map_or(&mut none, |e| &mut e.joints);
                self.map.to_wire(v, sj, se)?;
            }
            None => {
                if self.msg.speed_ref.is_some() {
                    self.speed_spare = self.msg.speed_ref.take();
                }
            }
        }
        let h = self.msg.header.as_mut().expect("built in new");
        h.seqno = Some(self.seqno);
        h.tm = Some(tm_ms);
        h.mtype = Some(MessageType::MsgtypeCorrection as i32);
        self.seqno = self.seqno.wrapping_add(1);
        self.buf.clear();
        prost::Message::encode(&self.msg, &mut self.buf).expect("a Vec grows");
        Ok(&self.buf)
    }

    /// The message of the last [`encode`](Self::encode).
    pub fn message(&self) -> &EgmSensor {
        &self.msg
    }

    /// The bytes of the last [`encode`](Self::encode).
    pub fn bytes(&self) -> &[u8] {
        &self.buf
    }
}

/// Integrates the cell's acceleration command into the position and
/// velocity reference that EGM guides by (semi-implicit Euler: velocity
/// first, then position with the new velocity), from the reference itself,
/// never from the noisy measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Integrator {
    /// Reference position (rad / m).
    pub q: Joints,
    /// Reference velocity (rad/s / m/s).
    pub qd: Joints,
    n: usize,
}

impl Integrator {
    /// A reference at rest at `q` for `n` joints.
    pub fn at_rest(q: Joints, n: usize) -> Self {
        Self {
            q,
            qd: [0.0; MAX_JOINTS],
            n: n.min(MAX_JOINTS),
        }
    }

    /// One step of `dt` s with acceleration `qdd`.
    pub fn step(&mut self, qdd: &Joints, dt: f64) {
        for i in 0..self.n {
            self.qd[i] += qdd[i] * dt;
            self.q[i] += self.qd[i] * dt;
        }
    }

    /// A hold: velocity 0, the position stays (never a jump).
    pub fn hold(&mut self) {
        self.qd = [0.0; MAX_JOINTS];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::proto::{EgmClock, EgmFeedBack, EgmMciState, EgmMotorState, EgmRapidCtrlExecState};
    use prost::Message;

    fn robot(seqno: u32, usec: u64, joints: &[f64], ext: &[f64]) -> EgmRobot {
        EgmRobot {
            header: Some(EgmHeader {
                seqno: Some(seqno),
                tm: Some((usec / 1000) as u32),
                mtype: Some(MessageType::MsgtypeData as i32),
            }),
            feed_back: Some(EgmFeedBack {
                joints: Some(EgmJoints {
                    joints: joints.to_vec(),
                }),
                cartesian: None,
                external_joints: Some(EgmJoints {
                    joints: ext.to_vec(),
                }),
                time: Some(EgmClock {
                    sec: 1_700_000_000 + usec / 1_000_000,
                    usec: usec % 1_000_000,
                }),
            }),
            motor_state: Some(EgmMotorState {
                state: MotorStateType::MotorsOn as i32,
            }),
            mci_state: Some(EgmMciState {
                state: MciStateType::MciRunning as i32,
            }),
            rapid_exec_state: Some(EgmRapidCtrlExecState {
                state: RapidCtrlExecStateType::RapidRunning as i32,
            }),
            ..Default::default()
        }
    }

    #[test]
    fn seven_axes_in_radians_with_the_seventh_from_the_external_joints() {
        let map = AxisMap::new(7, SeventhAxis::Rotational).unwrap();
        let mut m = StateMapper::new(map, 100_000);
        let f = m
            .map(&robot(
                1,
                0,
                &[90.0, -45.0, 0.0, 180.0, 30.0, -30.0],
                &[60.0],
            ))
            .unwrap();
        let pi = std::f64::consts::PI;
        let want = [pi / 2.0, -pi / 4.0, 0.0, pi, pi / 6.0, -pi / 6.0, pi / 3.0];
        for i in 0..7 {
            assert!((f.q[i] - want[i]).abs() < 1e-15, "joint {i}");
        }
        assert_eq!(f.n_joints, 7);
        assert!(!f.qd_derived);
        assert_eq!(f.qd, [0.0; 7]);
        assert!(f.status.path_may_run);
        // 6 axes: the external joints are not read
        let mut m6 = StateMapper::new(AxisMap::new(6, SeventhAxis::Rotational).unwrap(), 100_000);
        let f6 = m6.map(&robot(1, 0, &[90.0; 6], &[])).unwrap();
        assert_eq!(f6.q[6], 0.0);
        // 7 axes without the external joint: refused, naming the field
        let e = m.map(&robot(2, 4000, &[0.0; 6], &[])).unwrap_err();
        assert_eq!(
            e,
            MappingError::TooFewJoints {
                field: "feedBack.externalJoints",
                got: 0,
                need: 1
            }
        );
        assert!(
            e.to_string()
                .contains("feedBack.externalJoints has 0 values")
        );
        // a linear 7th axis: mm → m
        let mut ml = StateMapper::new(AxisMap::new(7, SeventhAxis::Linear).unwrap(), 100_000);
        let fl = ml.map(&robot(1, 0, &[0.0; 6], &[1250.0])).unwrap();
        assert!((fl.q[6] - 1.25).abs() < 1e-15);
    }

    #[test]
    fn velocity_is_derived_from_positions_and_the_message_clock() {
        let map = AxisMap::new(7, SeventhAxis::Rotational).unwrap();
        let mut m = StateMapper::new(map, 100_000);
        m.map(&robot(10, 1_000_000, &[0.0; 6], &[0.0])).unwrap();
        // 4.032 ms later joint 0 moved 1 degree, the 7th axis -2 degrees
        let f = m
            .map(&robot(
                11,
                1_004_032,
                &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                &[-2.0],
            ))
            .unwrap();
        assert!(f.qd_derived);
        assert_eq!(f.time_source, TimeSource::FeedbackClock);
        let want = 1.0f64.to_radians() / 0.004032;
        assert!((f.qd[0] - want).abs() < 1e-9, "{} vs {want}", f.qd[0]);
        assert!((f.qd[6] + 2.0 * want).abs() < 1e-9);
        // a lost message: the difference spans the real 8 ms
        let f = m
            .map(&robot(
                13,
                1_012_032,
                &[3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                &[-2.0],
            ))
            .unwrap();
        assert!((f.qd[0] - 2.0f64.to_radians() / 0.008).abs() < 1e-9);
        // a gap longer than max_gap: velocity 0
        let f = m
            .map(&robot(
                14,
                1_200_000,
                &[4.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                &[-2.0],
            ))
            .unwrap();
        assert!(!f.qd_derived);
        assert_eq!(f.qd[0], 0.0);
    }

    #[test]
    fn velocity_without_the_feedback_clock_uses_tm_then_nominal() {
        let map = AxisMap::new(1, SeventhAxis::Rotational).unwrap();
        let mut m = StateMapper::new(map, 100_000);
        let mut a = robot(1, 0, &[0.0; 6], &[]);
        a.feed_back.as_mut().unwrap().time = None;
        a.header.as_mut().unwrap().tm = Some(u32::MAX - 1); // tm wraps in between
        let mut b = robot(2, 0, &[1.0; 6], &[]);
        b.feed_back.as_mut().unwrap().time = None;
        b.header.as_mut().unwrap().tm = Some(2);
        m.map(&a).unwrap();
        let f = m.map(&b).unwrap();
        assert_eq!(f.time_source, TimeSource::HeaderTm);
        assert!((f.qd[0] - 1.0f64.to_radians() / 0.004).abs() < 1e-9);
        let mut c = robot(4, 0, &[3.0; 6], &[]);
        c.feed_back.as_mut().unwrap().time = None;
        c.header.as_mut().unwrap().tm = None;
        m.reset();
        let mut c0 = c.clone();
        c0.header.as_mut().unwrap().seqno = Some(2);
        c0.feed_back
            .as_mut()
            .unwrap()
            .joints
            .as_mut()
            .unwrap()
            .joints = vec![1.0; 6];
        m.map(&c0).unwrap();
        let f = m.map(&c).unwrap(); // two seqnos later: 8 ms nominal
        assert_eq!(f.time_source, TimeSource::Nominal);
        assert!((f.qd[0] - 2.0f64.to_radians() / 0.008).abs() < 1e-9);
    }

    #[test]
    fn non_finite_feedback_is_refused_and_not_remembered() {
        let map = AxisMap::new(6, SeventhAxis::Rotational).unwrap();
        let mut m = StateMapper::new(map, 100_000);
        m.map(&robot(1, 0, &[0.0; 6], &[])).unwrap();
        let e = m
            .map(&robot(2, 4000, &[0.0, f64::NAN, 0.0, 0.0, 0.0, 0.0], &[]))
            .unwrap_err();
        assert!(matches!(e, MappingError::NonFinite { joint: 1, .. }));
        let f = m.map(&robot(3, 8000, &[1.0; 6], &[])).unwrap();
        assert!((f.qd[0] - 1.0f64.to_radians() / 0.008).abs() < 1e-9);
        assert!(AxisMap::new(0, SeventhAxis::Rotational).is_err());
        assert!(AxisMap::new(8, SeventhAxis::Rotational).is_err());
    }

    #[test]
    fn modes_and_when_the_path_may_run() {
        use ControllerMode as C;
        use MciStateType::*;
        use MotorStateType::*;
        let cases = [
            (MotorsOn, MciRunning, C::Running),
            (MotorsOff, MciRunning, C::MotorsOff),
            (MotorsOff, MciError, C::MotorsOff),
            (MotorsOn, MciError, C::Error),
            (MotorsUndefined, MciError, C::Error),
            (MotorsOn, MciStopped, C::Stopped),
            (MotorsOn, MciUndefined, C::Idle),
            (MotorsUndefined, MciRunning, C::Idle),
            (MotorsUndefined, MciUndefined, C::Idle),
        ];
        for (motors, mci, want) in cases {
            assert_eq!(mode_of(motors, mci), want, "{motors:?} {mci:?}");
        }
        let mut r = robot(1, 0, &[0.0; 6], &[]);
        assert!(controller_status(&r).path_may_run);
        r.motor_state = None;
        let s = controller_status(&r);
        assert_eq!((s.mode, s.path_may_run), (C::Idle, false));
        r.motor_state = Some(EgmMotorState { state: 99 }); // a code this build does not know
        assert_eq!(controller_status(&r).motors, MotorsUndefined);
        r.motor_state = Some(EgmMotorState {
            state: MotorsOff as i32,
        });
        assert!(!controller_status(&r).path_may_run);
        assert_eq!(
            controller_status(&r).rapid,
            RapidCtrlExecStateType::RapidRunning
        );
    }

    #[test]
    fn a_command_becomes_an_egm_sensor_in_degrees() {
        let map = AxisMap::new(7, SeventhAxis::Rotational).unwrap();
        let mut enc = SensorEncoder::new(map, u32::MAX);
        let pi = std::f64::consts::PI;
        let q = [pi / 2.0, 0.0, -pi, 0.1, 0.2, 0.3, pi / 4.0];
        let qd = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, -1.0];
        let bytes = enc.encode(1234, &q, Some(&qd)).unwrap().to_vec();
        let s = EgmSensor::decode(bytes.as_slice()).unwrap();
        let h = s.header.unwrap();
        assert_eq!(h.seqno, Some(u32::MAX));
        assert_eq!(h.tm, Some(1234));
        assert_eq!(h.mtype, Some(MessageType::MsgtypeCorrection as i32));
        let p = s.planned.unwrap();
        let j = p.joints.unwrap().joints;
        assert_eq!(j.len(), 6);
        assert!((j[0] - 90.0).abs() < 1e-12 && (j[2] + 180.0).abs() < 1e-12);
        assert_eq!(p.external_joints.unwrap().joints.len(), 1);
        let sr = s.speed_ref.unwrap();
        assert!((sr.joints.unwrap().joints[0] - 0.5f64.to_degrees()).abs() < 1e-12);
        assert!((sr.external_joints.unwrap().joints[0] + 1.0f64.to_degrees()).abs() < 1e-12);
        // seqno wraps; without qd no speed reference goes out
        let bytes = enc.encode(1238, &q, None).unwrap().to_vec();
        let s = EgmSensor::decode(bytes.as_slice()).unwrap();
        assert_eq!(s.header.unwrap().seqno, Some(0));
        assert!(s.speed_ref.is_none());
        // a 6-axis arm sends no external joints
        let mut e6 = SensorEncoder::new(AxisMap::new(6, SeventhAxis::Rotational).unwrap(), 0);
        let bytes = e6.encode(0, &q, Some(&qd)).unwrap().to_vec();
        let s = EgmSensor::decode(bytes.as_slice()).unwrap();
        assert!(s.planned.unwrap().external_joints.is_none());
        assert!(s.speed_ref.unwrap().external_joints.is_none());
        // non-finite targets are refused, nothing changes
        let mut bad = q;
        bad[3] = f64::INFINITY;
        assert!(matches!(
            enc.encode(0, &bad, None),
            Err(MappingError::NonFinite { joint: 3, .. })
        ));
    }

    #[test]
    fn the_integrator_integrates_and_holds_without_a_jump() {
        let mut it = Integrator::at_rest([1.0; MAX_JOINTS], 2);
        let mut qdd = [0.0; MAX_JOINTS];
        qdd[0] = 2.0;
        for _ in 0..250 {
            it.step(&qdd, 0.004);
        }
        assert!((it.qd[0] - 2.0).abs() < 1e-12);
        // semi-implicit Euler: q = 1 + a dt² n(n+1)/2
        assert!((it.q[0] - (1.0 + 2.0 * 0.004 * 0.004 * 250.0 * 251.0 / 2.0)).abs() < 1e-12);
        assert_eq!(it.q[1], 1.0);
        assert_eq!(it.q[2], 1.0); // beyond n: untouched
        let q = it.q;
        it.hold();
        it.step(&[0.0; MAX_JOINTS], 0.004);
        assert_eq!(it.q, q);
    }
}
