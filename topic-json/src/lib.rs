//! The cell's topics as JSON messages with a JSON Schema each (MCAP's and
//! Foxglove's well-known `json` / `jsonschema` encodings).
//!
//! One encoding for everything that shows the topics outside shared
//! memory: the logger's MCAP recordings and the Foxglove live bridge call
//! the same functions, so a Foxglove layout made on a recording works live
//! (same topics, schema names, schemas and fields).
//!
//! Each message holds only the sample's `n_joints` joints. A message's
//! time is [`Sample::stamp_ns`]: the sample's own monotonic stamp (when it
//! was published), which the logger and the bridge move to the wall clock
//! with one offset each ([`wall_offset_ns`]).

use serde_json::{Value, json};
use shared_types::{
    JointCommand, JointState, MotionReference, PathTrace, PressResult, SnapDetection, SnapTruth,
};

pub use cell_config::topics::{N_TOPICS, PERIODIC, TOPICS, index};

/// The message encoding of every topic.
pub const MESSAGE_ENCODING: &str = "json";

/// The schema encoding of every topic.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// A sample of one of the cell's topics (fixed-size, `Copy`: it crosses
/// a bounded channel by value, with no allocation).
#[derive(Debug, Clone, Copy)]
#[allow(clippy::large_enum_variant)]
pub enum Sample {
    /// `/joint_state`.
    State(JointState),
    /// `/motion_reference`.
    Reference(MotionReference),
    /// `/joint_command`.
    Command(JointCommand),
    /// `/snap_detection`.
    Detection(SnapDetection),
    /// `/snap_truth`.
    Truth(SnapTruth),
    /// `/press_result`.
    Press(PressResult),
}

impl Sample {
    /// Its topic's index in [`TOPICS`].
    pub fn topic(&self) -> usize {
        match self {
            Sample::State(_) => 0,
            Sample::Reference(_) => 1,
            Sample::Command(_) => 2,
            Sample::Detection(_) => 3,
            Sample::Truth(_) => 4,
            Sample::Press(_) => 5,
        }
    }

    /// The monotonic stamp that dates it (0: none): a state's and a
    /// detection's own stamp, dmp's send of a reference, the controller's
    /// send of a command, an event's stamp.
    pub fn stamp_ns(&self) -> u64 {
        match self {
            Sample::State(s) => s.stamp_ns,
            Sample::Reference(r) => r.trace.dmp_tx_ns,
            Sample::Command(c) => c.trace.ctl_tx_ns,
            Sample::Detection(d) => d.stamp_ns,
            Sample::Truth(t) => t.stamp_ns,
            Sample::Press(p) => p.stamp_ns,
        }
    }

    /// The cycle it belongs to: a state's `seq`, the `state_seq` of an
    /// answer or an event (a press result: the state it stopped at).
    pub fn cycle(&self) -> u64 {
        match self {
            Sample::State(s) => s.seq,
            Sample::Reference(r) => r.state_seq,
            Sample::Command(c) => c.state_seq,
            Sample::Detection(d) => d.state_seq,
            Sample::Truth(t) => t.state_seq,
            Sample::Press(p) => p.stop_seq,
        }
    }

    /// Its JSON message.
    pub fn encode(&self) -> Value {
        match self {
            Sample::State(x) => encode_joint_state(x),
            Sample::Reference(x) => encode_motion_reference(x),
            Sample::Command(x) => encode_joint_command(x),
            Sample::Detection(x) => encode_snap_detection(x),
            Sample::Truth(x) => encode_snap_truth(x),
            Sample::Press(x) => encode_press_result(x),
        }
    }
}

fn joints(v: &[f64], n: u32) -> Value {
    json!(v[..(n as usize).min(v.len())])
}

fn trace(t: &PathTrace) -> Value {
    json!({
        "state_tx_ns": t.state_tx_ns,
        "dmp_rx_ns": t.dmp_rx_ns,
        "dmp_tx_ns": t.dmp_tx_ns,
        "ctl_rx_ns": t.ctl_rx_ns,
        "ctl_tx_ns": t.ctl_tx_ns,
    })
}

/// The path's latency of a command in µs: from robot-io's publication of
/// the state to the controller's send of its answer (`ctl_tx_ns −
/// state_tx_ns`); `None` when a stamp is missing or out of order.
pub fn path_latency_us(t: &PathTrace) -> Option<f64> {
    (t.state_tx_ns != 0 && t.ctl_tx_ns >= t.state_tx_ns)
        .then(|| (t.ctl_tx_ns - t.state_tx_ns) as f64 / 1000.0)
}

/// The JSON message of a joint state (only its `n_joints` joints).
pub fn encode_joint_state(s: &JointState) -> Value {
    json!({
        "seq": s.seq,
        "stamp_ns": s.stamp_ns,
        "sim_time": s.sim_time,
        "mode": s.robot_mode().map_or("unknown".to_string(), |m| m.to_string()),
        "q": joints(&s.q, s.n_joints),
        "qd": joints(&s.qd, s.n_joints),
        "tau": joints(&s.tau, s.n_joints),
    })
}

/// The JSON message of a motion reference.
pub fn encode_motion_reference(r: &MotionReference) -> Value {
    json!({
        "state_seq": r.state_seq,
        "status": r.motion_status().map_or("unknown".to_string(), |m| m.to_string()),
        "primitive": r.primitive,
        "phase": r.phase,
        "tau": r.tau,
        "tau_a": r.tau_a,
        "y": joints(&r.y, r.n_joints),
        "yd": joints(&r.yd, r.n_joints),
        "ydd": joints(&r.ydd, r.n_joints),
        "faults": r.faults,
        "trace": trace(&r.trace),
    })
}

/// The JSON message of a joint command, with the path's latency of the
/// cycle ([`path_latency_us`], `null` without one).
pub fn encode_joint_command(c: &JointCommand) -> Value {
    json!({
        "state_seq": c.state_seq,
        "safe_stop": c.safe_stop != 0,
        "qdd": joints(&c.qdd, c.n_joints),
        "faults": c.faults,
        "trace": trace(&c.trace),
        "latency_us": path_latency_us(&c.trace),
    })
}

/// The JSON message of a snap detection (`probability` is the detector's
/// ŷ₁, the probability of a snap).
pub fn encode_snap_detection(d: &SnapDetection) -> Value {
    json!({
        "state_seq": d.state_seq,
        "stamp_ns": d.stamp_ns,
        "probability": d.probability,
        "threshold": d.threshold,
        "decision": d.decision != 0,
        "model_generation": d.model_generation,
        "detections": d.detections,
        "detector": d.detector.as_str(),
    })
}

/// The name of a [`SnapTruth`] event: `contact`, `snap`, `released`
/// (`unknown(N)` for a code this build does not know).
pub fn truth_event_name(event: u32) -> String {
    match event {
        SnapTruth::CONTACT => "contact".into(),
        SnapTruth::SNAP => "snap".into(),
        SnapTruth::RELEASED => "released".into(),
        other => format!("unknown({other})"),
    }
}

/// The JSON message of a ground-truth event of the simulated part. A part
/// that never snaps (infinite `snap_force`) has `snap_force: null`.
pub fn encode_snap_truth(t: &SnapTruth) -> Value {
    json!({
        "part": t.part,
        "event": truth_event_name(t.event),
        "state_seq": t.state_seq,
        "sim_time": t.sim_time,
        "force": t.force,
        "snap_force": t.snap_force.is_finite().then_some(t.snap_force),
        "stamp_ns": t.stamp_ns,
    })
}

/// The JSON message of a press step's end.
pub fn encode_press_result(p: &PressResult) -> Value {
    json!({
        "index": p.index,
        "outcome": p.outcome_name(),
        "start_seq": p.start_seq,
        "stop_seq": p.stop_seq,
        "stop_time": p.stop_time,
        "detection_seq": p.detection_seq,
        "generation": p.generation,
        "step": p.step,
        "guard_joint": p.guard_joint,
        "guard_torque": p.guard_torque,
        "stamp_ns": p.stamp_ns,
    })
}

fn array() -> Value {
    json!({ "type": "array", "items": { "type": "number" } })
}

fn schema(title: &str, properties: Value) -> Vec<u8> {
    let required: Vec<&String> = properties
        .as_object()
        .map_or(Vec::new(), |o| o.keys().collect());
    serde_json::to_vec(&json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "type": "object",
        "properties": properties,
        "required": required,
    }))
    .expect("a JSON value serialises")
}

/// Every topic's schema name and JSON Schema (as bytes), in [`TOPICS`]
/// order.
pub fn schemas() -> [(&'static str, Vec<u8>); N_TOPICS] {
    let int = || json!({ "type": "integer" });
    let num = || json!({ "type": "number" });
    let text = || json!({ "type": "string" });
    let boolean = || json!({ "type": "boolean" });
    let trace = || {
        json!({ "type": "object", "properties": {
            "state_tx_ns": int(), "dmp_rx_ns": int(), "dmp_tx_ns": int(),
            "ctl_rx_ns": int(), "ctl_tx_ns": int() } })
    };
    [
        (
            "snapcell.JointState",
            schema(
                "snapcell.JointState",
                json!({ "seq": int(), "stamp_ns": int(), "sim_time": num(), "mode": text(),
                    "q": array(), "qd": array(), "tau": array() }),
            ),
        ),
        (
            "snapcell.MotionReference",
            schema(
                "snapcell.MotionReference",
                json!({ "state_seq": int(), "status": text(), "primitive": int(),
                    "phase": num(), "tau": num(), "tau_a": num(), "y": array(),
                    "yd": array(), "ydd": array(), "faults": int(), "trace": trace() }),
            ),
        ),
        (
            "snapcell.JointCommand",
            schema(
                "snapcell.JointCommand",
                json!({ "state_seq": int(), "safe_stop": boolean(), "qdd": array(),
                    "faults": int(), "trace": trace(),
                    "latency_us": { "type": ["number", "null"] } }),
            ),
        ),
        (
            "snapcell.SnapDetection",
            schema(
                "snapcell.SnapDetection",
                json!({ "state_seq": int(), "stamp_ns": int(), "probability": num(),
                    "threshold": num(), "decision": boolean(), "model_generation": int(),
                    "detections": int(), "detector": text() }),
            ),
        ),
        (
            "snapcell.SnapTruth",
            schema(
                "snapcell.SnapTruth",
                json!({ "part": int(), "event": text(), "state_seq": int(),
                    "sim_time": num(), "force": num(),
                    "snap_force": { "type": ["number", "null"] }, "stamp_ns": int() }),
            ),
        ),
        (
            "snapcell.PressResult",
            schema(
                "snapcell.PressResult",
                json!({ "index": int(), "outcome": text(), "start_seq": int(),
                    "stop_seq": int(), "stop_time": num(), "detection_seq": int(),
                    "generation": int(), "step": int(), "guard_joint": int(),
                    "guard_torque": num(), "stamp_ns": int() }),
            ),
        ),
    ]
}

/// `wall − monotonic` now, in ns: adds to a monotonic stamp to date it.
pub fn wall_offset_ns(monotonic_now_ns: u64) -> i128 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    wall - i128::from(monotonic_now_ns)
}

/// A monotonic stamp moved to the wall clock (ns since the epoch, never
/// negative).
pub fn wall_time_ns(stamp_ns: u64, wall_offset_ns: i128) -> u64 {
    (i128::from(stamp_ns) + wall_offset_ns).max(0) as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples() -> [Sample; N_TOPICS] {
        let mut s = JointState::zeroed(2);
        s.seq = 3;
        s.q[0] = 0.3;
        s.q[5] = 99.0; // beyond n_joints: not encoded
        let c = JointCommand {
            state_seq: 3,
            n_joints: 2,
            safe_stop: 0,
            qdd: [0.0; shared_types::MAX_JOINTS],
            faults: 0,
            trace: PathTrace {
                state_tx_ns: 1_000_000,
                ctl_tx_ns: 1_050_000,
                ..PathTrace::default()
            },
        };
        [
            Sample::State(s),
            Sample::Reference(MotionReference::new(3, 2)),
            Sample::Command(c),
            Sample::Detection(SnapDetection::default()),
            Sample::Truth(SnapTruth {
                snap_force: f64::INFINITY,
                ..SnapTruth::default()
            }),
            Sample::Press(PressResult::default()),
        ]
    }

    #[test]
    fn every_message_has_exactly_its_schema_fields_all_required() {
        let schemas = schemas();
        for (i, sample) in samples().iter().enumerate() {
            assert_eq!(sample.topic(), i);
            assert_eq!(index(TOPICS[i]), Some(i));
            let (name, data) = &schemas[i];
            let s: Value = serde_json::from_slice(data).unwrap();
            assert_eq!(s["title"], *name);
            let mut keys: Vec<&String> = s["properties"].as_object().unwrap().keys().collect();
            let msg = sample.encode();
            let mut fields: Vec<&String> = msg.as_object().unwrap().keys().collect();
            keys.sort();
            fields.sort();
            assert_eq!(keys, fields, "{name}");
            assert_eq!(s["required"].as_array().unwrap().len(), fields.len());
        }
        assert_eq!(index("/nothing"), None);
    }

    #[test]
    fn a_state_has_its_joints_only_and_a_command_its_latency() {
        let [state, _, command, _, truth, _] = samples();
        let v = state.encode();
        assert_eq!(v["seq"], 3);
        assert_eq!(v["q"].as_array().unwrap().len(), 2);
        assert_eq!(v["q"][0].as_f64(), Some(0.3));
        assert_eq!(v["mode"], "idle");
        assert_eq!(command.encode()["latency_us"].as_f64(), Some(50.0));
        assert_eq!(truth.encode()["snap_force"], Value::Null, "never snaps");
        let mut t = PathTrace::default();
        assert_eq!(path_latency_us(&t), None, "no stamps");
        t.state_tx_ns = 10;
        t.ctl_tx_ns = 5;
        assert_eq!(path_latency_us(&t), None, "out of order");
        assert_eq!(truth_event_name(9), "unknown(9)");
    }

    #[test]
    fn wall_times_never_go_negative() {
        assert_eq!(wall_time_ns(5, 10), 15);
        assert_eq!(wall_time_ns(5, -10), 0);
        let off = wall_offset_ns(0);
        assert!(off > 1_600_000_000_000_000_000, "{off}");
    }
}
