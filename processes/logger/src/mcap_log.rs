//! Recording every topic to an MCAP file that Foxglove opens.
//!
//! Messages are JSON with a JSON Schema per topic (MCAP's well-known
//! `json` / `jsonschema` encodings), in zstd chunks. The file is written as
//! `NAME.mcap.part` and renamed to `NAME.mcap` only when it is complete, so
//! a file with the `.mcap` name is never half-written. Every
//! [`McapLog::checkpoint`] closes the open chunk and syncs it to disk: if
//! the logger dies, the `.part` file holds every chunk up to the last
//! checkpoint (readable without its summary, as MCAP readers do).
//!
//! Log times are the samples' own monotonic stamps moved to the wall clock
//! (one offset measured at start), so the timeline shows when each sample
//! was published, not when the logger, waking ten times a second, read it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use serde_json::{Value, json};
use shared_types::{JointCommand, JointState, MotionReference, SnapDetection};

/// The topics of a recording, in channel order.
pub const TOPICS: [&str; 4] = [
    "/joint_state",
    "/motion_reference",
    "/joint_command",
    "/snap_detection",
];

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// A file operation failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// What failed.
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    #[error("{path}: {source}")]
    Mcap {
        /// The file.
        path: String,
        /// What failed.
        source: mcap::McapError,
    },
}

/// An MCAP recording being written.
pub struct McapLog {
    writer: mcap::Writer<BufWriter<File>>,
    channels: [u16; 4],
    sequence: [u32; 4],
    part: PathBuf,
    path: PathBuf,
    wall_offset_ns: i128,
    messages: u64,
    /// The same open file as the writer's sink: `mcap::Writer` hands its
    /// sink back only when finished, and syncing goes through this handle.
    sync_handle: File,
}

fn joints(v: &[f64], n: u32) -> Value {
    json!(v[..(n as usize).min(v.len())])
}

fn trace(t: &shared_types::PathTrace) -> Value {
    json!({
        "state_tx_ns": t.state_tx_ns,
        "dmp_rx_ns": t.dmp_rx_ns,
        "dmp_tx_ns": t.dmp_tx_ns,
        "ctl_rx_ns": t.ctl_rx_ns,
        "ctl_tx_ns": t.ctl_tx_ns,
    })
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

/// The JSON message of a joint command.
pub fn encode_joint_command(c: &JointCommand) -> Value {
    json!({
        "state_seq": c.state_seq,
        "safe_stop": c.safe_stop != 0,
        "qdd": joints(&c.qdd, c.n_joints),
        "faults": c.faults,
        "trace": trace(&c.trace),
    })
}

/// The JSON message of a snap detection.
pub fn encode_snap_detection(d: &SnapDetection) -> Value {
    json!({
        "state_seq": d.state_seq,
        "stamp_ns": d.stamp_ns,
        "probability": d.probability,
        "decision": d.decision != 0,
        "model_generation": d.model_generation,
        "detections": d.detections,
        "detector": d.detector.as_str(),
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

fn schemas() -> [(&'static str, Vec<u8>); 4] {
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
                    "faults": int(), "trace": trace() }),
            ),
        ),
        (
            "snapcell.SnapDetection",
            schema(
                "snapcell.SnapDetection",
                json!({ "state_seq": int(), "stamp_ns": int(), "probability": num(),
                    "decision": boolean(), "model_generation": int(), "detections": int(),
                    "detector": text() }),
            ),
        ),
    ]
}

/// `wall − monotonic` now, in ns: adds to a monotonic stamp to date it.
pub fn wall_offset_ns() -> i128 {
    let wall = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i128);
    wall - i128::from(runtime::clock::monotonic_ns())
}

impl McapLog {
    /// Starts `DIR/NAME.mcap.part` (the directory is created if needed)
    /// with a `snapcell` metadata record holding `metadata` (instance,
    /// config, ...). `wall_offset_ns` dates the samples' monotonic stamps.
    pub fn create(
        dir: &Path,
        name: &str,
        metadata: BTreeMap<String, String>,
        wall_offset_ns: i128,
    ) -> Result<Self, LogError> {
        let path = dir.join(format!("{name}.mcap"));
        let part = dir.join(format!("{name}.mcap.part"));
        let io = |source| LogError::Io {
            path: part.display().to_string(),
            source,
        };
        let mc = |source| LogError::Mcap {
            path: part.display().to_string(),
            source,
        };
        std::fs::create_dir_all(dir).map_err(|source| LogError::Io {
            path: dir.display().to_string(),
            source,
        })?;
        if path.exists() {
            return Err(LogError::Io {
                path: path.display().to_string(),
                source: std::io::ErrorKind::AlreadyExists.into(),
            });
        }
        let file = File::create_new(&part).map_err(io)?;
        let sync_handle = file.try_clone().map_err(io)?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            // Compressed in the drain itself: no worker threads to schedule.
            .compression_threads(0)
            .library(concat!("snapcell-logger ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(mc)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "snapcell".into(),
                metadata,
            })
            .map_err(mc)?;
        let mut channels = [0u16; 4];
        for (i, (name, data)) in schemas().into_iter().enumerate() {
            let schema = writer.add_schema(name, "jsonschema", &data).map_err(mc)?;
            channels[i] = writer
                .add_channel(schema, TOPICS[i], "json", &BTreeMap::new())
                .map_err(mc)?;
        }
        Ok(Self {
            writer,
            channels,
            sequence: [0; 4],
            part,
            path,
            wall_offset_ns,
            messages: 0,
            sync_handle,
        })
    }

    /// The name the file gets when it is finished.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    fn write(&mut self, topic: usize, stamp_ns: u64, message: &Value) -> Result<(), LogError> {
        let stamp = if stamp_ns == 0 {
            runtime::clock::monotonic_ns()
        } else {
            stamp_ns
        };
        let time = (i128::from(stamp) + self.wall_offset_ns).max(0) as u64;
        self.sequence[topic] = self.sequence[topic].wrapping_add(1);
        let data = serde_json::to_vec(message).expect("a JSON value serialises");
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id: self.channels[topic],
                    sequence: self.sequence[topic],
                    log_time: time,
                    publish_time: time,
                },
                &data,
            )
            .map_err(|source| LogError::Mcap {
                path: self.part.display().to_string(),
                source,
            })?;
        self.messages += 1;
        Ok(())
    }

    /// Records a joint state, dated by its stamp.
    pub fn joint_state(&mut self, s: &JointState) -> Result<(), LogError> {
        self.write(0, s.stamp_ns, &encode_joint_state(s))
    }

    /// Records a motion reference, dated by dmp's send.
    pub fn motion_reference(&mut self, r: &MotionReference) -> Result<(), LogError> {
        self.write(1, r.trace.dmp_tx_ns, &encode_motion_reference(r))
    }

    /// Records a joint command, dated by the controller's send.
    pub fn joint_command(&mut self, c: &JointCommand) -> Result<(), LogError> {
        self.write(2, c.trace.ctl_tx_ns, &encode_joint_command(c))
    }

    /// Records a snap detection, dated by its stamp.
    pub fn snap_detection(&mut self, d: &SnapDetection) -> Result<(), LogError> {
        self.write(3, d.stamp_ns, &encode_snap_detection(d))
    }

    /// Closes the open chunk and syncs the file: what was recorded so far
    /// survives a crash of the logger.
    pub fn checkpoint(&mut self) -> Result<(), LogError> {
        self.writer
            .flush()
            .map_err(|source| self.mcap_error(source))?;
        self.sync_handle
            .sync_data()
            .map_err(|source| self.io_error(source))
    }

    /// Writes the summary, syncs, and renames the file to its `.mcap` name;
    /// returns that path.
    pub fn finish(mut self) -> Result<PathBuf, LogError> {
        self.writer
            .finish()
            .map_err(|source| self.mcap_error(source))?;
        self.sync_handle
            .sync_all()
            .map_err(|source| self.io_error(source))?;
        // A link never replaces an existing file (a rename would).
        std::fs::hard_link(&self.part, &self.path).map_err(|source| LogError::Io {
            path: self.path.display().to_string(),
            source,
        })?;
        std::fs::remove_file(&self.part).map_err(|source| self.io_error(source))?;
        if let Some(dir) = self.path.parent()
            && let Ok(d) = File::open(dir)
        {
            let _ = d.sync_all();
        }
        Ok(self.path.clone())
    }

    fn io_error(&self, source: std::io::Error) -> LogError {
        LogError::Io {
            path: self.part.display().to_string(),
            source,
        }
    }

    fn mcap_error(&self, source: mcap::McapError) -> LogError {
        LogError::Mcap {
            path: self.part.display().to_string(),
            source,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(seq: u64) -> JointState {
        let mut s = JointState::zeroed(2);
        s.seq = seq;
        s.stamp_ns = 1_000_000 * seq;
        s.q[0] = 0.1 * seq as f64;
        s.q[5] = 99.0; // beyond n_joints: not recorded
        s
    }

    #[test]
    fn a_state_is_encoded_with_its_joints_only() {
        let v = encode_joint_state(&state(3));
        assert_eq!(v["seq"], 3);
        assert_eq!(v["q"].as_array().unwrap().len(), 2);
        assert_eq!(v["q"][0].as_f64().unwrap(), 0.1 * 3.0);
        assert_eq!(v["mode"], "idle");
    }

    #[test]
    fn a_recording_is_part_until_finished_and_never_overwrites() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = McapLog::create(dir.path(), "run", BTreeMap::new(), 5).unwrap();
        assert!(dir.path().join("run.mcap.part").is_file());
        assert!(!dir.path().join("run.mcap").exists());
        for seq in 1..=10 {
            log.joint_state(&state(seq)).unwrap();
        }
        log.checkpoint().unwrap();
        // A second recording of the same name is refused, not truncated.
        match McapLog::create(dir.path(), "run", BTreeMap::new(), 0) {
            Err(LogError::Io { source, path }) => {
                assert_eq!(source.kind(), std::io::ErrorKind::AlreadyExists);
                assert!(path.ends_with("run.mcap.part"), "{path}");
            }
            other => panic!("expected AlreadyExists, got {:?}", other.map(|_| ())),
        }
        assert_eq!(log.messages(), 10);
        // Nor is a name whose finished file exists.
        std::fs::write(dir.path().join("old.mcap"), b"finished").unwrap();
        assert!(McapLog::create(dir.path(), "old", BTreeMap::new(), 0).is_err());
        assert!(!dir.path().join("old.mcap.part").exists());
        assert_eq!(
            std::fs::read(dir.path().join("old.mcap")).unwrap(),
            b"finished"
        );
        let path = log.finish().unwrap();
        assert_eq!(path, dir.path().join("run.mcap"));
        assert!(!dir.path().join("run.mcap.part").exists());

        let bytes = std::fs::read(&path).unwrap();
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .collect();
        assert_eq!(msgs.len(), 10);
        assert_eq!(msgs[2].channel.topic, "/joint_state");
        assert_eq!(msgs[2].log_time, 3_000_000 + 5, "stamp + wall offset");
        let v: Value = serde_json::from_slice(&msgs[2].data).unwrap();
        assert_eq!(v["seq"], 3);
    }
}
