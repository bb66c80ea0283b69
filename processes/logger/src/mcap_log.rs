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
use std::io::{BufWriter, Seek};
use std::os::fd::AsRawFd;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use serde_json::Value;
use shared_types::{
    JointCommand, JointState, MotionReference, PressResult, SnapDetection, SnapTruth,
};
use topic_json::{MESSAGE_ENCODING, SCHEMA_ENCODING, Sample, schemas};

/// The topics of a recording (every topic of the cell), in channel order,
/// and their JSON encoding: one crate for the recordings and the Foxglove
/// bridge.
pub use topic_json::{
    N_TOPICS, TOPICS, encode_joint_command, encode_joint_state, encode_motion_reference,
    encode_press_result, encode_snap_detection, encode_snap_truth, truth_event_name,
};

/// `wall − monotonic` now, in ns: adds to a monotonic stamp to date it.
pub fn wall_offset_ns() -> i128 {
    topic_json::wall_offset_ns(runtime::clock::monotonic_ns())
}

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

/// How long a part file stays open: it is finished and the next begun at
/// whichever limit comes first.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PartLimits {
    /// Bytes on disk (at a checkpoint).
    pub max_bytes: u64,
    /// Age since the part was started.
    pub max_age: std::time::Duration,
}

/// Bytes kept allocated past the end of a part file at every checkpoint
/// (`fallocate`, the file's size unchanged), so that on a full disk the
/// file can still be given a valid end where its last checkpoint was.
pub const RESERVE_BYTES: u64 = 64 * 1024;

/// What a part file holds up to its last checkpoint (what survives a cut).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Extent {
    /// File length.
    len: u64,
    /// Messages per topic.
    counts: [u64; N_TOPICS],
    /// First and last log time.
    bounds: Option<(u64, u64)>,
    /// Chunks written.
    chunks: u32,
}

/// An MCAP recording being written.
pub struct McapLog {
    /// `None` once finished or cut.
    writer: Option<mcap::Writer<BufWriter<File>>>,
    schema_ids: [u16; N_TOPICS],
    channels: [u16; N_TOPICS],
    sequence: [u32; N_TOPICS],
    part: PathBuf,
    path: PathBuf,
    wall_offset_ns: i128,
    /// Up to the last checkpoint, and everything written so far.
    good: Extent,
    now: Extent,
    /// The metadata record (offset, length), for the summary of a cut.
    metadata_at: (u64, u64),
    started: std::time::Instant,
    sync_delay: std::time::Duration,
    /// False once `fallocate` said the file system cannot reserve.
    reserve: bool,
    /// The same open file as the writer's sink: `mcap::Writer` hands its
    /// sink back only when finished, and syncing goes through this handle.
    sync_handle: File,
}

impl LogError {
    /// Whether the disk (or the user's quota) is full: ENOSPC or EDQUOT.
    pub fn is_disk_full(&self) -> bool {
        let io = match self {
            LogError::Io { source, .. } => Some(source),
            LogError::Mcap {
                source: mcap::McapError::Io(e),
                ..
            } => Some(e),
            LogError::Mcap { .. } => None,
        };
        io.and_then(std::io::Error::raw_os_error)
            .is_some_and(|e| e == libc::ENOSPC || e == libc::EDQUOT)
    }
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
        // A start that fails (a full disk) leaves no file behind.
        Self::start(file, part.clone(), path, metadata, wall_offset_ns).inspect_err(|_| {
            let _ = std::fs::remove_file(&part);
        })
    }

    fn start(
        file: File,
        part: PathBuf,
        path: PathBuf,
        metadata: BTreeMap<String, String>,
        wall_offset_ns: i128,
    ) -> Result<Self, LogError> {
        let io = |source| LogError::Io {
            path: part.display().to_string(),
            source,
        };
        let mc = |source| LogError::Mcap {
            path: part.display().to_string(),
            source,
        };
        let mut sync_handle = file.try_clone().map_err(io)?;
        let mut writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            // A chunk ends at a checkpoint only: what a checkpoint syncs is
            // whole chunks, and a cut knows how many there are.
            .chunk_size(None)
            // Compressed on the writer thread itself: no workers to schedule.
            .compression_threads(0)
            .library(concat!("snapcell-logger ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .map_err(mc)?;
        writer.flush().map_err(mc)?;
        let meta_start = sync_handle.stream_position().map_err(io)?;
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "snapcell".into(),
                metadata,
            })
            .map_err(mc)?;
        writer.flush().map_err(mc)?;
        let meta_end = sync_handle.stream_position().map_err(io)?;
        let mut channels = [0u16; N_TOPICS];
        let mut schema_ids = [0u16; N_TOPICS];
        for (i, (name, data)) in schemas().into_iter().enumerate() {
            schema_ids[i] = writer
                .add_schema(name, SCHEMA_ENCODING, &data)
                .map_err(mc)?;
            channels[i] = writer
                .add_channel(schema_ids[i], TOPICS[i], MESSAGE_ENCODING, &BTreeMap::new())
                .map_err(mc)?;
        }
        // The file's start (header, metadata, schemas, channels) is where a
        // cut before the first checkpoint puts its end.
        writer.flush().map_err(mc)?;
        let start = Extent {
            len: sync_handle.stream_position().map_err(io)?,
            ..Extent::default()
        };
        Ok(Self {
            writer: Some(writer),
            schema_ids,
            channels,
            sequence: [0; N_TOPICS],
            part,
            path,
            wall_offset_ns,
            good: start,
            now: start,
            metadata_at: (meta_start, meta_end - meta_start),
            started: std::time::Instant::now(),
            sync_delay: std::time::Duration::ZERO,
            reserve: true,
            sync_handle,
        })
    }

    /// Sleeps `delay` before every sync (a slow disk, injected for tests).
    pub fn set_sync_delay(&mut self, delay: std::time::Duration) {
        self.sync_delay = delay;
    }

    /// The name the file gets when it is finished.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.now.counts.iter().sum()
    }

    /// Messages per topic (in [`TOPICS`] order) up to the last checkpoint.
    pub fn checkpointed(&self) -> [u64; N_TOPICS] {
        self.good.counts
    }

    /// Messages per topic written so far (some perhaps after the last
    /// checkpoint).
    pub fn written(&self) -> [u64; N_TOPICS] {
        self.now.counts
    }

    /// Removes a part that could not start (nothing of it is kept).
    pub fn discard(mut self) {
        if let Some(w) = self.writer.take() {
            let (_file, _) = w.into_inner().into_parts();
        }
        let _ = std::fs::remove_file(&self.part);
    }

    /// Bytes of the file up to its last checkpoint.
    pub fn checkpointed_bytes(&self) -> u64 {
        self.good.len
    }

    /// Whether the part has reached one of `limits` (at its last checkpoint).
    pub fn is_full(&self, limits: &PartLimits) -> bool {
        self.good.len >= limits.max_bytes || self.started.elapsed() >= limits.max_age
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>, LogError> {
        let path = self.part.display().to_string();
        self.writer.as_mut().ok_or(LogError::Mcap {
            path,
            source: mcap::McapError::AttemptedWriteAfterFailure,
        })
    }

    fn write(&mut self, topic: usize, stamp_ns: u64, message: &Value) -> Result<(), LogError> {
        let stamp = if stamp_ns == 0 {
            runtime::clock::monotonic_ns()
        } else {
            stamp_ns
        };
        let time = topic_json::wall_time_ns(stamp, self.wall_offset_ns);
        self.sequence[topic] = self.sequence[topic].wrapping_add(1);
        let data = serde_json::to_vec(message).expect("a JSON value serialises");
        let header = mcap::records::MessageHeader {
            channel_id: self.channels[topic],
            sequence: self.sequence[topic],
            log_time: time,
            publish_time: time,
        };
        let path = self.part.display().to_string();
        self.writer()?
            .write_to_known_channel(&header, &data)
            .map_err(|source| LogError::Mcap { path, source })?;
        self.now.counts[topic] += 1;
        self.now.bounds = Some(match self.now.bounds {
            None => (time, time),
            Some((a, b)) => (a.min(time), b.max(time)),
        });
        Ok(())
    }

    /// Records a sample, dated by its stamp ([`Sample::stamp_ns`]).
    pub fn sample(&mut self, s: &Sample) -> Result<(), LogError> {
        self.write(s.topic(), s.stamp_ns(), &s.encode())
    }

    /// Records a joint state, dated by its stamp.
    pub fn joint_state(&mut self, s: &JointState) -> Result<(), LogError> {
        self.sample(&Sample::State(*s))
    }

    /// Records a motion reference, dated by dmp's send.
    pub fn motion_reference(&mut self, r: &MotionReference) -> Result<(), LogError> {
        self.sample(&Sample::Reference(*r))
    }

    /// Records a joint command, dated by the controller's send.
    pub fn joint_command(&mut self, c: &JointCommand) -> Result<(), LogError> {
        self.sample(&Sample::Command(*c))
    }

    /// Records a snap detection, dated by its stamp.
    pub fn snap_detection(&mut self, d: &SnapDetection) -> Result<(), LogError> {
        self.sample(&Sample::Detection(*d))
    }

    /// Records a ground-truth event of the simulated part, dated by its
    /// stamp.
    pub fn snap_truth(&mut self, t: &SnapTruth) -> Result<(), LogError> {
        self.sample(&Sample::Truth(*t))
    }

    /// Records how a press step ended, dated by its stamp.
    pub fn press_result(&mut self, p: &PressResult) -> Result<(), LogError> {
        self.sample(&Sample::Press(*p))
    }

    /// The file being written now (`NAME.mcap.part`).
    pub fn part_path(&self) -> &Path {
        &self.part
    }

    /// Closes the open chunk and syncs the file: what was recorded so far
    /// survives a crash of the logger, and is what a cut keeps
    /// ([`McapLog::close_at_checkpoint`]). Then keeps [`RESERVE_BYTES`]
    /// allocated past the end; an error there (ENOSPC) says the disk is
    /// full before a write fails, with everything so far synced.
    pub fn checkpoint(&mut self) -> Result<(), LogError> {
        let path = self.part.display().to_string();
        self.writer()?
            .flush()
            .map_err(|source| LogError::Mcap { path, source })?;
        let len = self
            .sync_handle
            .stream_position()
            .map_err(|e| self.io_error(e))?;
        if !self.sync_delay.is_zero() {
            std::thread::sleep(self.sync_delay);
        }
        self.sync_handle
            .sync_data()
            .map_err(|source| self.io_error(source))?;
        if self.now.counts != self.good.counts {
            self.now.chunks += 1;
        }
        self.now.len = len;
        self.good = self.now;
        self.keep_reserve(len)
    }

    fn keep_reserve(&mut self, from: u64) -> Result<(), LogError> {
        if !self.reserve {
            return Ok(());
        }
        // SAFETY: plain syscall on an open descriptor.
        let r = unsafe {
            libc::fallocate(
                self.sync_handle.as_raw_fd(),
                libc::FALLOC_FL_KEEP_SIZE,
                from as libc::off_t,
                RESERVE_BYTES as libc::off_t,
            )
        };
        if r == 0 {
            return Ok(());
        }
        let e = std::io::Error::last_os_error();
        match e.raw_os_error() {
            Some(libc::EOPNOTSUPP | libc::ENOSYS | libc::EINVAL) => {
                self.reserve = false;
                Ok(())
            }
            _ => Err(self.io_error(e)),
        }
    }

    /// Writes the summary, syncs, and renames the file to its `.mcap` name;
    /// returns that path. On an error the file is as it was at its last
    /// checkpoint plus whatever was written after it: give it an end with
    /// [`McapLog::close_at_checkpoint`].
    pub fn finish(&mut self) -> Result<PathBuf, LogError> {
        let path = self.part.display().to_string();
        self.writer()?
            .finish()
            .map_err(|source| LogError::Mcap { path, source })?;
        if let Some(w) = self.writer.take() {
            let (_file, _) = w.into_inner().into_parts();
        }
        let len = self
            .sync_handle
            .stream_position()
            .map_err(|e| self.io_error(e))?;
        // Gives back the reserve (blocks allocated past the end).
        self.sync_handle
            .set_len(len)
            .map_err(|source| self.io_error(source))?;
        self.sync_handle
            .sync_all()
            .map_err(|source| self.io_error(source))?;
        self.rename()
    }

    /// Cuts the file back to its last checkpoint and gives it a valid end
    /// there (a summary of schemas, channels, statistics and the metadata
    /// index, without chunk indexes, so readers read the chunks in order),
    /// then syncs and renames it to its `.mcap` name. For a file whose
    /// write or sync failed (a full disk): the end goes where the cut-off
    /// data or the reserve was, so it needs no space the file did not
    /// have. If even that fails the file is cut back to the checkpoint and
    /// stays `.part` (readable as a crashed logger's file is).
    pub fn close_at_checkpoint(&mut self) -> Result<PathBuf, LogError> {
        if let Some(w) = self.writer.take() {
            // Nothing buffered after the checkpoint is written: the
            // sink's buffer is dropped, not flushed.
            let (_file, _) = w.into_inner().into_parts();
        }
        let at = self.good.len;
        let end = self.end_records(at);
        let r = self
            .sync_handle
            .write_all_at(&end, at)
            .and_then(|()| self.sync_handle.set_len(at + end.len() as u64))
            .and_then(|()| self.sync_handle.sync_all());
        if let Err(e) = r {
            let _ = self.sync_handle.set_len(at);
            let _ = self.sync_handle.sync_all();
            return Err(self.io_error(e));
        }
        self.rename()
    }

    /// DataEnd, a summary of what the file holds up to `at` and the
    /// footer, as the bytes that follow `at`.
    fn end_records(&self, at: u64) -> Vec<u8> {
        fn record(out: &mut Vec<u8>, op: u8, body: &[u8]) {
            out.push(op);
            out.extend_from_slice(&(body.len() as u64).to_le_bytes());
            out.extend_from_slice(body);
        }
        fn text(out: &mut Vec<u8>, s: &[u8]) {
            out.extend_from_slice(&(s.len() as u32).to_le_bytes());
            out.extend_from_slice(s);
        }
        use mcap::records::op;
        let g = &self.good;
        let mut out = Vec::new();
        record(&mut out, op::DATA_END, &0u32.to_le_bytes());
        let summary_start = at + out.len() as u64;
        for (i, (name, data)) in schemas().into_iter().enumerate() {
            let mut b = self.schema_ids[i].to_le_bytes().to_vec();
            text(&mut b, name.as_bytes());
            text(&mut b, SCHEMA_ENCODING.as_bytes());
            text(&mut b, &data);
            record(&mut out, op::SCHEMA, &b);
        }
        for (i, topic) in TOPICS.iter().enumerate() {
            let mut b = self.channels[i].to_le_bytes().to_vec();
            b.extend_from_slice(&self.schema_ids[i].to_le_bytes());
            text(&mut b, topic.as_bytes());
            text(&mut b, MESSAGE_ENCODING.as_bytes());
            b.extend_from_slice(&0u32.to_le_bytes()); // no channel metadata
            record(&mut out, op::CHANNEL, &b);
        }
        let (first, last) = g.bounds.unwrap_or((0, 0));
        let mut b = Vec::new();
        b.extend_from_slice(&g.counts.iter().sum::<u64>().to_le_bytes());
        b.extend_from_slice(&(N_TOPICS as u16).to_le_bytes()); // schemas
        b.extend_from_slice(&(N_TOPICS as u32).to_le_bytes()); // channels
        b.extend_from_slice(&0u32.to_le_bytes()); // attachments
        b.extend_from_slice(&1u32.to_le_bytes()); // metadata
        b.extend_from_slice(&g.chunks.to_le_bytes());
        b.extend_from_slice(&first.to_le_bytes());
        b.extend_from_slice(&last.to_le_bytes());
        b.extend_from_slice(&(N_TOPICS as u32 * 10).to_le_bytes()); // N × (u16 + u64)
        for (i, n) in g.counts.iter().enumerate() {
            b.extend_from_slice(&self.channels[i].to_le_bytes());
            b.extend_from_slice(&n.to_le_bytes());
        }
        record(&mut out, op::STATISTICS, &b);
        let mut b = Vec::new();
        b.extend_from_slice(&self.metadata_at.0.to_le_bytes());
        b.extend_from_slice(&self.metadata_at.1.to_le_bytes());
        text(&mut b, b"snapcell");
        record(&mut out, op::METADATA_INDEX, &b);
        let mut b = summary_start.to_le_bytes().to_vec();
        b.extend_from_slice(&0u64.to_le_bytes()); // no summary offsets
        b.extend_from_slice(&0u32.to_le_bytes()); // no CRC
        record(&mut out, op::FOOTER, &b);
        out.extend_from_slice(mcap::MAGIC);
        out
    }

    fn rename(&self) -> Result<PathBuf, LogError> {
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
        // The reserve past the end was given back.
        let len = std::fs::metadata(&path).unwrap().len();
        let blocks = std::os::unix::fs::MetadataExt::blocks(&std::fs::metadata(&path).unwrap());
        assert!(
            blocks * 512 < len + RESERVE_BYTES,
            "{blocks} blocks for {len} bytes"
        );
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

    fn read_all(bytes: &[u8]) -> Vec<u64> {
        mcap::MessageStream::new(bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                let v: Value = serde_json::from_slice(&m.data).unwrap();
                v["seq"].as_u64().unwrap()
            })
            .collect()
    }

    #[test]
    fn a_cut_keeps_every_checkpointed_message_and_gives_the_file_a_valid_end() {
        let dir = tempfile::tempdir().unwrap();
        let meta = BTreeMap::from([("instance".to_string(), "x".to_string())]);
        let mut log = McapLog::create(dir.path(), "cut", meta, 0).unwrap();
        for seq in 1..=10 {
            log.joint_state(&state(seq)).unwrap();
        }
        log.checkpoint().unwrap();
        for seq in 11..=20 {
            log.joint_state(&state(seq)).unwrap();
        }
        log.checkpoint().unwrap();
        let kept = log.checkpointed_bytes();
        // Written after the last checkpoint, even on disk (a whole chunk):
        // cut off, as if the sync had failed.
        for seq in 21..=25 {
            log.joint_state(&state(seq)).unwrap();
        }
        log.writer.as_mut().unwrap().flush().unwrap();
        assert!(log.sync_handle.stream_position().unwrap() > kept);
        assert_eq!(log.checkpointed(), [20, 0, 0, 0, 0, 0]);
        assert_eq!(log.written(), [25, 0, 0, 0, 0, 0]);
        let path = log.close_at_checkpoint().unwrap();
        assert_eq!(path, dir.path().join("cut.mcap"));
        assert!(!dir.path().join("cut.mcap.part").exists());

        let bytes = std::fs::read(&path).unwrap();
        assert!(bytes.len() as u64 > kept && (bytes.len() as u64) < kept + 4096);
        assert_eq!(read_all(&bytes), (1..=20).collect::<Vec<u64>>());
        let summary = mcap::Summary::read(&bytes).unwrap().expect("a summary");
        let stats = summary.stats.unwrap();
        assert_eq!(stats.message_count, 20);
        assert_eq!(stats.chunk_count, 2);
        assert_eq!(stats.message_start_time, 1_000_000);
        assert_eq!(stats.message_end_time, 20_000_000);
        assert_eq!(stats.channel_message_counts[&log.channels[0]], 20);
        assert_eq!(stats.channel_message_counts[&log.channels[3]], 0);
        assert_eq!(summary.channels.len(), N_TOPICS);
        assert_eq!(summary.schemas.len(), N_TOPICS);
        assert!(summary.chunk_indexes.is_empty(), "read in order, unindexed");
        let topics: Vec<&str> = TOPICS.to_vec();
        for ch in summary.channels.values() {
            assert!(topics.contains(&ch.topic.as_str()));
            assert_eq!(ch.schema.as_ref().unwrap().encoding, "jsonschema");
        }
        // The metadata index points at the metadata record.
        assert_eq!(summary.metadata_indexes.len(), 1);
        let mi = &summary.metadata_indexes[0];
        assert_eq!(mi.name, "snapcell");
        let meta = mcap::read::metadata(&bytes, mi).unwrap();
        assert_eq!(meta.metadata["instance"], "x");
    }

    #[test]
    fn a_cut_before_any_checkpoint_leaves_a_valid_empty_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = McapLog::create(dir.path(), "empty", BTreeMap::new(), 0).unwrap();
        log.joint_state(&state(1)).unwrap();
        let path = log.close_at_checkpoint().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(read_all(&bytes).is_empty());
        let stats = mcap::Summary::read(&bytes).unwrap().unwrap().stats.unwrap();
        assert_eq!(stats.message_count, 0);
    }

    #[test]
    fn ground_truth_and_press_results_are_recorded_with_their_schemas() {
        let dir = tempfile::tempdir().unwrap();
        let mut log = McapLog::create(dir.path(), "events", BTreeMap::new(), 0).unwrap();
        let snap = SnapTruth {
            part: 2,
            event: SnapTruth::SNAP,
            state_seq: 1234,
            sim_time: 4.932,
            force: 17.5,
            snap_force: 17.0,
            stamp_ns: 5_000,
        };
        let touch = SnapTruth {
            event: SnapTruth::CONTACT,
            snap_force: f64::INFINITY,
            stamp_ns: 4_000,
            ..snap
        };
        let press = PressResult {
            index: 3,
            outcome: PressResult::SNAP,
            start_seq: 1100,
            stop_seq: 1240,
            stop_time: 4.96,
            detection_seq: 1238,
            generation: 1,
            step: 2,
            stamp_ns: 6_000,
            ..PressResult::default()
        };
        log.snap_truth(&touch).unwrap();
        log.snap_truth(&snap).unwrap();
        log.press_result(&press).unwrap();
        let path = log.finish().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| m.unwrap())
            .collect();
        assert_eq!(msgs.len(), 3);
        let body = |i: usize| serde_json::from_slice::<Value>(&msgs[i].data).unwrap();
        assert_eq!(msgs[0].channel.topic, "/snap_truth");
        assert_eq!(body(0)["event"], "contact");
        assert_eq!(body(0)["snap_force"], Value::Null, "never snaps");
        assert_eq!(body(1)["event"], "snap");
        assert_eq!(body(1)["state_seq"], 1234);
        assert_eq!(body(1)["snap_force"], 17.0);
        assert_eq!(msgs[2].channel.topic, "/press_result");
        let p = body(2);
        assert_eq!(
            (
                p["outcome"].as_str(),
                p["start_seq"].as_u64(),
                p["stop_seq"].as_u64()
            ),
            (Some("snap"), Some(1100), Some(1240))
        );
        // Every field of a message is in its schema, and required.
        for (i, title) in [(1, "snapcell.SnapTruth"), (2, "snapcell.PressResult")] {
            let schema = msgs[i].channel.schema.as_ref().unwrap();
            assert_eq!(
                (schema.name.as_str(), schema.encoding.as_str()),
                (title, "jsonschema")
            );
            let s: Value = serde_json::from_slice(&schema.data).unwrap();
            let mut keys: Vec<&String> = s["properties"].as_object().unwrap().keys().collect();
            let b = body(i);
            let mut fields: Vec<&String> = b.as_object().unwrap().keys().collect();
            keys.sort();
            fields.sort();
            assert_eq!(keys, fields, "{title}");
            assert_eq!(s["required"].as_array().unwrap().len(), fields.len());
        }
        assert_eq!(truth_event_name(9), "unknown(9)");
    }

    #[test]
    fn disk_full_errors_are_told_apart() {
        let full = |errno| LogError::Io {
            path: "f".into(),
            source: std::io::Error::from_raw_os_error(errno),
        };
        assert!(full(libc::ENOSPC).is_disk_full());
        assert!(full(libc::EDQUOT).is_disk_full());
        assert!(!full(libc::EIO).is_disk_full());
        let wrapped = LogError::Mcap {
            path: "f".into(),
            source: mcap::McapError::Io(std::io::Error::from_raw_os_error(libc::ENOSPC)),
        };
        assert!(wrapped.is_disk_full());
    }
}
