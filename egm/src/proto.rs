//! The EGM base schema ("sensor interface V1.1", protobuf version 2,
//! `package abb.egm`), written by hand from `shared/docs/egm-facts.md` as
//! prost messages, without protoc.
//!
//! Every field is optional unless the schema marks it required; a decoder
//! treats every field as possibly absent (a required field that is absent
//! decodes as its default: prost does not enforce presence). Fields this
//! schema does not know (RobotWare 7 adds some at higher numbers) are
//! skipped on decode. Repeated scalars are encoded *unpacked* (one key per
//! value, `packed = "false"`), as proto2 does by default; both forms decode.
//!
//! [`Recycle`] clears a message for reuse without giving back its
//! allocations, so decoding the next datagram into it with
//! [`prost::Message::merge`] allocates nothing once the vectors have grown
//! to the datagram's sizes (see [`decode_reusing`]).

use prost::{Enumeration, Message};

/// The schema version this module was written against.
pub const SCHEMA_VERSION: &str = "EGM sensor interface V1.1 (base schema)";

/// `EgmHeader.MessageType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Enumeration)]
#[repr(i32)]
pub enum MessageType {
    /// Not set.
    MsgtypeUndefined = 0,
    /// A command (unused in joint guidance).
    MsgtypeCommand = 1,
    /// Data from the controller (every `EgmRobot`).
    MsgtypeData = 2,
    /// Position guidance from the sensor (every `EgmSensor`).
    MsgtypeCorrection = 3,
    /// Path correction from the sensor.
    MsgtypePathCorrection = 4,
}

/// `EgmMotorState.MotorStateType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Enumeration)]
#[repr(i32)]
pub enum MotorStateType {
    /// Not known.
    MotorsUndefined = 0,
    /// Motors on.
    MotorsOn = 1,
    /// Motors off.
    MotorsOff = 2,
}

/// `EgmMCIState.MCIStateType`: the state of the EGM motion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Enumeration)]
#[repr(i32)]
pub enum MciStateType {
    /// Not known.
    MciUndefined = 0,
    /// EGM ended with an error (a communication timeout among them).
    MciError = 1,
    /// EGM is not moving the robot.
    MciStopped = 2,
    /// EGM is moving the robot: the sensor's positions are followed.
    MciRunning = 3,
}

/// `EgmRapidCtrlExecState.RapidCtrlExecStateType`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Enumeration)]
#[repr(i32)]
pub enum RapidCtrlExecStateType {
    /// Not known.
    RapidUndefined = 0,
    /// The RAPID program is stopped.
    RapidStopped = 1,
    /// The RAPID program runs.
    RapidRunning = 2,
}

/// Sequence number, time stamp and type of every message.
#[derive(Clone, PartialEq, Message)]
pub struct EgmHeader {
    /// Sequence number (finds lost messages); wraps as a u32.
    #[prost(uint32, optional, tag = "1")]
    pub seqno: Option<u32>,
    /// Sender's time stamp (ms).
    #[prost(uint32, optional, tag = "2")]
    pub tm: Option<u32>,
    /// [`MessageType`].
    #[prost(enumeration = "MessageType", optional, tag = "3")]
    pub mtype: Option<i32>,
}

/// A Cartesian position (mm).
#[derive(Clone, PartialEq, Message)]
pub struct EgmCartesian {
    /// x (mm).
    #[prost(double, required, tag = "1")]
    pub x: f64,
    /// y (mm).
    #[prost(double, required, tag = "2")]
    pub y: f64,
    /// z (mm).
    #[prost(double, required, tag = "3")]
    pub z: f64,
}

/// A unit quaternion (u0 = w).
#[derive(Clone, PartialEq, Message)]
pub struct EgmQuaternion {
    /// w.
    #[prost(double, required, tag = "1")]
    pub u0: f64,
    /// x.
    #[prost(double, required, tag = "2")]
    pub u1: f64,
    /// y.
    #[prost(double, required, tag = "3")]
    pub u2: f64,
    /// z.
    #[prost(double, required, tag = "4")]
    pub u3: f64,
}

/// Euler angles (degrees).
#[derive(Clone, PartialEq, Message)]
pub struct EgmEuler {
    /// About x (degrees).
    #[prost(double, required, tag = "1")]
    pub x: f64,
    /// About y (degrees).
    #[prost(double, required, tag = "2")]
    pub y: f64,
    /// About z (degrees).
    #[prost(double, required, tag = "3")]
    pub z: f64,
}

/// Seconds and microseconds since 1970.
#[derive(Clone, PartialEq, Message)]
pub struct EgmClock {
    /// Seconds.
    #[prost(uint64, required, tag = "1")]
    pub sec: u64,
    /// Microseconds.
    #[prost(uint64, required, tag = "2")]
    pub usec: u64,
}

/// A pose: position and orientation (`euler` wins over `orient` when both are sent).
#[derive(Clone, PartialEq, Message)]
pub struct EgmPose {
    /// Position (mm).
    #[prost(message, optional, tag = "1")]
    pub pos: Option<EgmCartesian>,
    /// Orientation as a quaternion.
    #[prost(message, optional, tag = "2")]
    pub orient: Option<EgmQuaternion>,
    /// Orientation as Euler angles (degrees).
    #[prost(message, optional, tag = "3")]
    pub euler: Option<EgmEuler>,
}

/// A Cartesian speed (6 values: mm/s, deg/s).
#[derive(Clone, PartialEq, Message)]
pub struct EgmCartesianSpeed {
    /// The values.
    #[prost(double, repeated, packed = "false", tag = "1")]
    pub value: Vec<f64>,
}

/// Joint values (6 robot joints, degrees; speeds in deg/s).
#[derive(Clone, PartialEq, Message)]
pub struct EgmJoints {
    /// The values.
    #[prost(double, repeated, packed = "false", tag = "1")]
    pub joints: Vec<f64>,
}

/// External joint values (degrees, or mm for linear axes).
#[derive(Clone, PartialEq, Message)]
pub struct EgmExternalJoints {
    /// The values.
    #[prost(double, repeated, packed = "false", tag = "1")]
    pub joints: Vec<f64>,
}

/// A planned (controller → PC) or guided (PC → controller) position.
#[derive(Clone, PartialEq, Message)]
pub struct EgmPlanned {
    /// Robot joints (degrees).
    #[prost(message, optional, tag = "1")]
    pub joints: Option<EgmJoints>,
    /// Cartesian pose.
    #[prost(message, optional, tag = "2")]
    pub cartesian: Option<EgmPose>,
    /// External joints (the 7th axis of a 7-axis arm among them).
    #[prost(message, optional, tag = "3")]
    pub external_joints: Option<EgmJoints>,
    /// Time.
    #[prost(message, optional, tag = "4")]
    pub time: Option<EgmClock>,
}

/// A speed reference (joint guidance: deg/s).
#[derive(Clone, PartialEq, Message)]
pub struct EgmSpeedRef {
    /// Robot joint speeds (deg/s).
    #[prost(message, optional, tag = "1")]
    pub joints: Option<EgmJoints>,
    /// Cartesian speeds.
    #[prost(message, optional, tag = "2")]
    pub cartesians: Option<EgmCartesianSpeed>,
    /// External joint speeds.
    #[prost(message, optional, tag = "3")]
    pub external_joints: Option<EgmJoints>,
}

/// A path correction (path correction mode).
#[derive(Clone, PartialEq, Message)]
pub struct EgmPathCorr {
    /// The correction (mm).
    #[prost(message, required, tag = "1")]
    pub pos: EgmCartesian,
    /// Its age (ms).
    #[prost(uint32, required, tag = "2")]
    pub age: u32,
}

/// What the controller measured.
#[derive(Clone, PartialEq, Message)]
pub struct EgmFeedBack {
    /// Measured robot joints (degrees).
    #[prost(message, optional, tag = "1")]
    pub joints: Option<EgmJoints>,
    /// Measured Cartesian pose.
    #[prost(message, optional, tag = "2")]
    pub cartesian: Option<EgmPose>,
    /// Measured external joints.
    #[prost(message, optional, tag = "3")]
    pub external_joints: Option<EgmJoints>,
    /// When it was measured.
    #[prost(message, optional, tag = "4")]
    pub time: Option<EgmClock>,
}

/// Motors on or off.
#[derive(Clone, PartialEq, Message)]
pub struct EgmMotorState {
    /// [`MotorStateType`].
    #[prost(enumeration = "MotorStateType", required, tag = "1")]
    pub state: i32,
}

/// The EGM (motion control interface) state.
#[derive(Clone, PartialEq, Message)]
pub struct EgmMciState {
    /// [`MciStateType`].
    #[prost(enumeration = "MciStateType", required, tag = "1")]
    pub state: i32,
}

/// The RAPID program's execution state.
#[derive(Clone, PartialEq, Message)]
pub struct EgmRapidCtrlExecState {
    /// [`RapidCtrlExecStateType`].
    #[prost(enumeration = "RapidCtrlExecStateType", required, tag = "1")]
    pub state: i32,
}

/// Test signals.
#[derive(Clone, PartialEq, Message)]
pub struct EgmTestSignals {
    /// The values.
    #[prost(double, repeated, packed = "false", tag = "1")]
    pub signals: Vec<f64>,
}

/// A measured force (6 values); RobotWare 7 changes this field.
#[derive(Clone, PartialEq, Message)]
pub struct EgmMeasuredForce {
    /// The values.
    #[prost(double, repeated, packed = "false", tag = "1")]
    pub force: Vec<f64>,
}

/// Controller → PC, once per EGM cycle.
#[derive(Clone, PartialEq, Message)]
pub struct EgmRobot {
    /// Header.
    #[prost(message, optional, tag = "1")]
    pub header: Option<EgmHeader>,
    /// The measurement.
    #[prost(message, optional, tag = "2")]
    pub feed_back: Option<EgmFeedBack>,
    /// The controller's planned position.
    #[prost(message, optional, tag = "3")]
    pub planned: Option<EgmPlanned>,
    /// Motors on or off.
    #[prost(message, optional, tag = "4")]
    pub motor_state: Option<EgmMotorState>,
    /// EGM state.
    #[prost(message, optional, tag = "5")]
    pub mci_state: Option<EgmMciState>,
    /// Whether the EGM motion's convergence criterion is met.
    #[prost(bool, optional, tag = "6")]
    pub mci_convergence_met: Option<bool>,
    /// Test signals.
    #[prost(message, optional, tag = "7")]
    pub test_signals: Option<EgmTestSignals>,
    /// RAPID execution state.
    #[prost(message, optional, tag = "8")]
    pub rapid_exec_state: Option<EgmRapidCtrlExecState>,
    /// Measured force.
    #[prost(message, optional, tag = "9")]
    pub measured_force: Option<EgmMeasuredForce>,
}

/// PC → controller, the answer to each [`EgmRobot`] (position guidance).
#[derive(Clone, PartialEq, Message)]
pub struct EgmSensor {
    /// Header.
    #[prost(message, optional, tag = "1")]
    pub header: Option<EgmHeader>,
    /// The position reference.
    #[prost(message, optional, tag = "2")]
    pub planned: Option<EgmPlanned>,
    /// The speed reference.
    #[prost(message, optional, tag = "3")]
    pub speed_ref: Option<EgmSpeedRef>,
}

/// PC → controller in path correction mode.
#[derive(Clone, PartialEq, Message)]
pub struct EgmSensorPathCorr {
    /// Header.
    #[prost(message, optional, tag = "1")]
    pub header: Option<EgmHeader>,
    /// The correction.
    #[prost(message, optional, tag = "2")]
    pub path_corr: Option<EgmPathCorr>,
}

/// Clears a message for reuse, keeping the capacity of its vectors and its
/// nested messages (a nested message stays `Some`, with its fields cleared).
///
/// After `recycle`, "absent" and "present with default values" look the
/// same: a recycled nested message with no values in it means the field was
/// not sent. Every consumer in this crate reads values (joint counts,
/// non-zero clocks, enum codes whose 0 is "undefined"), never presence of a
/// nested message alone.
pub trait Recycle {
    /// Clears every value, keeps every allocation.
    fn recycle(&mut self);
}

impl<T: Recycle> Recycle for Option<T> {
    fn recycle(&mut self) {
        if let Some(m) = self {
            m.recycle();
        }
    }
}

macro_rules! recycle_plain {
    ($($t:ty),+) => {$(
        impl Recycle for $t {
            fn recycle(&mut self) {
                *self = Default::default();
            }
        }
    )+};
}
recycle_plain!(
    EgmHeader,
    EgmCartesian,
    EgmQuaternion,
    EgmEuler,
    EgmClock,
    EgmMotorState,
    EgmMciState,
    EgmRapidCtrlExecState
);

impl Recycle for EgmJoints {
    fn recycle(&mut self) {
        self.joints.clear();
    }
}
impl Recycle for EgmExternalJoints {
    fn recycle(&mut self) {
        self.joints.clear();
    }
}
impl Recycle for EgmCartesianSpeed {
    fn recycle(&mut self) {
        self.value.clear();
    }
}
impl Recycle for EgmTestSignals {
    fn recycle(&mut self) {
        self.signals.clear();
    }
}
impl Recycle for EgmMeasuredForce {
    fn recycle(&mut self) {
        self.force.clear();
    }
}
impl Recycle for EgmPose {
    fn recycle(&mut self) {
        self.pos.recycle();
        self.orient.recycle();
        self.euler.recycle();
    }
}
impl Recycle for EgmPlanned {
    fn recycle(&mut self) {
        self.joints.recycle();
        self.cartesian.recycle();
        self.external_joints.recycle();
        self.time.recycle();
    }
}
impl Recycle for EgmFeedBack {
    fn recycle(&mut self) {
        self.joints.recycle();
        self.cartesian.recycle();
        self.external_joints.recycle();
        self.time.recycle();
    }
}
impl Recycle for EgmSpeedRef {
    fn recycle(&mut self) {
        self.joints.recycle();
        self.cartesians.recycle();
        self.external_joints.recycle();
    }
}
impl Recycle for EgmRobot {
    fn recycle(&mut self) {
        self.header.recycle();
        self.feed_back.recycle();
        self.planned.recycle();
        self.motor_state.recycle();
        self.mci_state.recycle();
        self.mci_convergence_met = None;
        self.test_signals.recycle();
        self.rapid_exec_state.recycle();
        self.measured_force.recycle();
    }
}
impl Recycle for EgmSensor {
    fn recycle(&mut self) {
        self.header.recycle();
        self.planned.recycle();
        self.speed_ref.recycle();
    }
}

/// Decodes `bytes` into `msg`, reusing its allocations ([`Recycle`] first,
/// then [`Message::merge`]). A well-formed datagram allocates nothing once
/// `msg` has seen one of the same shape; a malformed one returns prost's
/// error (which allocates: the fault path only) and leaves `msg` partly
/// filled, so the caller must not use it then.
pub fn decode_reusing<M: Message + Recycle>(
    msg: &mut M,
    bytes: &[u8],
) -> Result<(), prost::DecodeError> {
    msg.recycle();
    msg.merge(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joints(v: &[f64]) -> Option<EgmJoints> {
        Some(EgmJoints { joints: v.to_vec() })
    }

    fn sample_robot() -> EgmRobot {
        EgmRobot {
            header: Some(EgmHeader {
                seqno: Some(4_000_000_000),
                tm: Some(123_456),
                mtype: Some(MessageType::MsgtypeData as i32),
            }),
            feed_back: Some(EgmFeedBack {
                joints: joints(&[1.0, -2.5, 30.0, 45.0, -90.0, 180.0]),
                cartesian: Some(EgmPose {
                    pos: Some(EgmCartesian {
                        x: 300.0,
                        y: -1.5,
                        z: 725.0,
                    }),
                    orient: Some(EgmQuaternion {
                        u0: 1.0,
                        u1: 0.0,
                        u2: 0.0,
                        u3: 0.0,
                    }),
                    euler: None,
                }),
                external_joints: joints(&[12.5]),
                time: Some(EgmClock {
                    sec: 1_765_000_000,
                    usec: 4_032,
                }),
            }),
            planned: Some(EgmPlanned {
                joints: joints(&[1.1, -2.4, 30.0, 45.0, -90.0, 180.0]),
                cartesian: None,
                external_joints: joints(&[12.0]),
                time: None,
            }),
            motor_state: Some(EgmMotorState {
                state: MotorStateType::MotorsOn as i32,
            }),
            mci_state: Some(EgmMciState {
                state: MciStateType::MciRunning as i32,
            }),
            mci_convergence_met: Some(true),
            test_signals: Some(EgmTestSignals {
                signals: vec![0.5, 0.25],
            }),
            rapid_exec_state: Some(EgmRapidCtrlExecState {
                state: RapidCtrlExecStateType::RapidRunning as i32,
            }),
            measured_force: Some(EgmMeasuredForce {
                force: vec![1.0, 2.0, 3.0, 0.1, 0.2, 0.3],
            }),
        }
    }

    fn sample_sensor() -> EgmSensor {
        EgmSensor {
            header: Some(EgmHeader {
                seqno: Some(7),
                tm: Some(28),
                mtype: Some(MessageType::MsgtypeCorrection as i32),
            }),
            planned: Some(EgmPlanned {
                joints: joints(&[0.0, 10.0, 20.0, 30.0, 40.0, 50.0]),
                cartesian: None,
                external_joints: joints(&[-5.0]),
                time: None,
            }),
            speed_ref: Some(EgmSpeedRef {
                joints: joints(&[0.0, 1.0, 2.0, 3.0, 4.0, 5.0]),
                cartesians: None,
                external_joints: joints(&[0.5]),
            }),
        }
    }

    #[test]
    fn robot_and_sensor_round_trip() {
        let robot = sample_robot();
        let bytes = robot.encode_to_vec();
        assert_eq!(EgmRobot::decode(bytes.as_slice()).unwrap(), robot);
        let sensor = sample_sensor();
        let bytes = sensor.encode_to_vec();
        assert_eq!(EgmSensor::decode(bytes.as_slice()).unwrap(), sensor);
        let pc = EgmSensorPathCorr {
            header: Some(EgmHeader {
                seqno: Some(1),
                tm: None,
                mtype: Some(MessageType::MsgtypePathCorrection as i32),
            }),
            path_corr: Some(EgmPathCorr {
                pos: EgmCartesian {
                    x: 0.5,
                    y: 0.0,
                    z: -0.5,
                },
                age: 12,
            }),
        };
        let bytes = pc.encode_to_vec();
        assert_eq!(EgmSensorPathCorr::decode(bytes.as_slice()).unwrap(), pc);
    }

    #[test]
    fn an_empty_message_decodes_with_every_field_absent() {
        let r = EgmRobot::decode(&[][..]).unwrap();
        assert!(r.header.is_none() && r.feed_back.is_none() && r.motor_state.is_none());
        assert_eq!(r, EgmRobot::default());
    }

    /// Protobuf wire format by hand: key = (field << 3) | wire type; 0 varint,
    /// 1 fixed64, 2 length-delimited.
    fn key(field: u32, wt: u8) -> u8 {
        assert!(field < 16, "a one-byte key");
        ((field << 3) as u8) | wt
    }
    fn push_key(field: u32, wt: u8, out: &mut Vec<u8>) {
        varint(u64::from(field << 3 | u32::from(wt)), out);
    }
    fn varint(mut v: u64, out: &mut Vec<u8>) {
        while v >= 0x80 {
            out.push((v as u8) | 0x80);
            v >>= 7;
        }
        out.push(v as u8);
    }
    fn len_delim(field: u32, body: &[u8], out: &mut Vec<u8>) {
        push_key(field, 2, out);
        varint(body.len() as u64, out);
        out.extend_from_slice(body);
    }
    fn double(field: u32, v: f64, out: &mut Vec<u8>) {
        push_key(field, 1, out);
        out.extend_from_slice(&v.to_le_bytes());
    }

    /// An EgmRobot written byte by byte from the field table of the facts
    /// file, independent of prost's derive: header {seqno 300, tm 1200,
    /// mtype DATA}, feedBack {joints [10, -20] unpacked, externalJoints [5]
    /// packed, time {sec 2, usec 500}}, motorState ON, mciState RUNNING,
    /// rapidExecState RUNNING, mciConvergenceMet true.
    #[test]
    fn decodes_hand_written_wire_bytes() {
        let mut header = Vec::new();
        header.push(key(1, 0));
        varint(300, &mut header); // 0xAC 0x02
        header.push(key(2, 0));
        varint(1200, &mut header);
        header.push(key(3, 0));
        varint(2, &mut header);
        assert_eq!(&header[..3], &[0x08, 0xAC, 0x02]);

        let mut joints = Vec::new();
        double(1, 10.0, &mut joints);
        double(1, -20.0, &mut joints);
        let mut ext = Vec::new();
        // packed form: one length-delimited field of 8-byte values
        let mut packed = Vec::new();
        packed.extend_from_slice(&5.0f64.to_le_bytes());
        len_delim(1, &packed, &mut ext);
        let mut clock = Vec::new();
        clock.push(key(1, 0));
        varint(2, &mut clock);
        clock.push(key(2, 0));
        varint(500, &mut clock);
        let mut fb = Vec::new();
        len_delim(1, &joints, &mut fb);
        len_delim(3, &ext, &mut fb);
        len_delim(4, &clock, &mut fb);

        let mut msg = Vec::new();
        len_delim(1, &header, &mut msg);
        len_delim(2, &fb, &mut msg);
        len_delim(4, &[key(1, 0), 1], &mut msg);
        len_delim(5, &[key(1, 0), 3], &mut msg);
        msg.extend_from_slice(&[key(6, 0), 1]);
        len_delim(8, &[key(1, 0), 2], &mut msg);

        let r = EgmRobot::decode(msg.as_slice()).unwrap();
        let h = r.header.as_ref().unwrap();
        assert_eq!(h.seqno, Some(300));
        assert_eq!(h.tm, Some(1200));
        assert_eq!(h.mtype, Some(MessageType::MsgtypeData as i32));
        let f = r.feed_back.as_ref().unwrap();
        assert_eq!(f.joints.as_ref().unwrap().joints, vec![10.0, -20.0]);
        assert_eq!(f.external_joints.as_ref().unwrap().joints, vec![5.0]);
        assert_eq!(f.time.as_ref().map(|t| (t.sec, t.usec)), Some((2, 500)));
        assert_eq!(
            r.motor_state.unwrap().state,
            MotorStateType::MotorsOn as i32
        );
        assert_eq!(r.mci_state.unwrap().state, MciStateType::MciRunning as i32);
        assert_eq!(r.mci_convergence_met, Some(true));
        assert_eq!(
            r.rapid_exec_state.unwrap().state,
            RapidCtrlExecStateType::RapidRunning as i32
        );
    }

    /// What prost writes is the proto2 wire format: an EgmSensor with
    /// header {seqno 1} and planned.joints [1.5] is exactly these bytes
    /// (repeated doubles unpacked).
    #[test]
    fn encodes_the_proto2_wire_format() {
        let s = EgmSensor {
            header: Some(EgmHeader {
                seqno: Some(1),
                tm: None,
                mtype: None,
            }),
            planned: Some(EgmPlanned {
                joints: Some(EgmJoints { joints: vec![1.5] }),
                ..Default::default()
            }),
            speed_ref: None,
        };
        let mut want = vec![0x0A, 0x02, 0x08, 0x01, 0x12, 0x0B, 0x0A, 0x09, 0x09];
        want.extend_from_slice(&1.5f64.to_le_bytes());
        assert_eq!(s.encode_to_vec(), want);
    }

    /// Fields this schema does not know, at the top level and nested, of
    /// every wire type, are skipped.
    #[test]
    fn unknown_fields_are_ignored() {
        let robot = sample_robot();
        let mut bytes = robot.encode_to_vec();
        // top level: field 20 varint, field 21 fixed64, field 22 bytes, field 23 fixed32
        push_key(20, 0, &mut bytes);
        varint(u64::MAX, &mut bytes);
        double(21, 3.25, &mut bytes);
        len_delim(22, b"robotware 7 extension", &mut bytes);
        push_key(23, 5, &mut bytes);
        bytes.extend_from_slice(&[1, 2, 3, 4]);
        // an unknown field inside a header placed first (a later header merges)
        let mut hdr = Vec::new();
        hdr.push(key(9, 0));
        varint(77, &mut hdr);
        let mut prefixed = Vec::new();
        len_delim(1, &hdr, &mut prefixed);
        prefixed.extend_from_slice(&bytes);
        let decoded = EgmRobot::decode(prefixed.as_slice()).unwrap();
        assert_eq!(decoded, robot);
    }

    #[test]
    fn recycled_decode_equals_fresh_decode() {
        let full = sample_robot().encode_to_vec();
        let mut small = sample_robot();
        small.feed_back.as_mut().unwrap().external_joints = None;
        small.test_signals = None;
        small.mci_convergence_met = None;
        let small_bytes = small.encode_to_vec();
        let mut m = EgmRobot::default();
        decode_reusing(&mut m, &full).unwrap();
        assert_eq!(m, sample_robot());
        decode_reusing(&mut m, &small_bytes).unwrap();
        // absent nested message → recycled (empty) one: the values agree
        assert_eq!(m.header, small.header);
        let f = m.feed_back.as_ref().unwrap();
        assert!(f.external_joints.as_ref().unwrap().joints.is_empty());
        assert!(m.test_signals.as_ref().unwrap().signals.is_empty());
        assert_eq!(m.mci_convergence_met, None);
        assert_eq!(
            f.joints.as_ref().unwrap().joints,
            small
                .feed_back
                .as_ref()
                .unwrap()
                .joints
                .as_ref()
                .unwrap()
                .joints
        );
    }

    #[test]
    fn truncated_or_invalid_bytes_are_errors() {
        let bytes = sample_robot().encode_to_vec();
        assert!(EgmRobot::decode(&bytes[..bytes.len() - 3]).is_err());
        let mut bad = bytes.clone();
        bad[0] = 0x0F; // field 1 with the invalid wire type 7
        assert!(EgmRobot::decode(bad.as_slice()).is_err());
    }
}
