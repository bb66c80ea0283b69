//! The writer thread: encodes, writes, syncs and rolls over the part files
//! of a recording, so that the thread that drains the subscribers (and
//! sends the heartbeats) never waits for the disk.
//!
//! The drain thread copies each sample (fixed-size `Copy` structs) into a
//! bounded channel ([`Writer::try_send`]); when the channel is full it
//! drops the sample and counts it, per topic — it never blocks. The writer
//! thread writes what arrives and checkpoints (closes the chunk and syncs)
//! once per drain ([`Msg::Checkpoint`]), coalescing the checkpoints of
//! drains that arrived while it was syncing.
//!
//! Part files: a recording `BASE` is `BASE.mcap`, then `BASE-part2.mcap`,
//! `BASE-part3.mcap`, ... A part is finished (with its full summary) and the
//! next begun once it reaches [`PartLimits`], which bounds what the MCAP
//! writer keeps in memory per file (its chunk indexes).
//!
//! A full disk (ENOSPC or EDQUOT on a write, a sync or the reserve): the
//! part is cut back to its last checkpoint and closed there with a valid
//! end ([`McapLog::close_at_checkpoint`]); the writer reports
//! [`WriterState::DiskFull`] and counts, per topic, every sample it could
//! not keep (those cut off and those that arrive while the disk is full).
//! Every [`WriterConfig::probe_every`] it looks for space again and, when
//! there is some, records on in the next part file.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU8, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError, Sender, TrySendError};

use crate::mcap_log::{LogError, McapLog, N_TOPICS, PartLimits, RESERVE_BYTES};

/// A sample on its way to the recording (the shared encoding's sample).
pub use topic_json::Sample;

/// What the drain thread sends the writer.
// By value on purpose: the bounded channel's slots are allocated once, a
// boxed sample would be an allocation per sample.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, Copy)]
pub enum Msg {
    /// A sample to record.
    Sample(Sample),
    /// The end of one drain: close the chunk and sync.
    Checkpoint,
}

/// What the writer is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WriterState {
    /// Recording to a part file.
    Recording,
    /// The disk is full: the last part was closed at its last checkpoint;
    /// samples are counted as lost until space returns.
    DiskFull,
    /// Recording failed for another reason (the error was logged); samples
    /// are counted as lost for the rest of the run.
    Failed,
    /// Finished.
    Stopped,
}

impl WriterState {
    fn code(self) -> u8 {
        match self {
            WriterState::Recording => 0,
            WriterState::DiskFull => 1,
            WriterState::Failed => 2,
            WriterState::Stopped => 3,
        }
    }

    fn from_code(c: u8) -> Self {
        match c {
            0 => WriterState::Recording,
            1 => WriterState::DiskFull,
            2 => WriterState::Failed,
            _ => WriterState::Stopped,
        }
    }

    /// Its name in the heartbeat detail.
    pub fn as_str(self) -> &'static str {
        match self {
            WriterState::Recording => "recording",
            WriterState::DiskFull => "disk-full",
            WriterState::Failed => "record-failed",
            WriterState::Stopped => "stopped",
        }
    }
}

/// The writer's counters, shared with the drain thread (which reports them
/// in its heartbeats).
#[derive(Debug, Default)]
pub struct WriterStatus {
    state: AtomicU8,
    part: AtomicU32,
    parts_finished: AtomicU32,
    disk_full_episodes: AtomicU32,
    faults: AtomicU64,
    recorded: [AtomicU64; N_TOPICS],
    lost: [AtomicU64; N_TOPICS],
    bytes: AtomicU64,
    /// Set once recording failed for a reason other than a full disk.
    failed: std::sync::atomic::AtomicBool,
    /// The part file on disk now (`.part` while it is written).
    file: Mutex<PathBuf>,
    /// The last error (a failure, a full disk), for the status.
    note: Mutex<String>,
}

impl WriterStatus {
    /// The writer's state now.
    pub fn state(&self) -> WriterState {
        WriterState::from_code(self.state.load(Ordering::Relaxed))
    }

    /// The part being written (or last written), from 1 (0: none yet, the
    /// disk was full at the start).
    pub fn part(&self) -> u32 {
        self.part.load(Ordering::Relaxed)
    }

    /// Part files finished with a valid end (complete or cut).
    pub fn parts_finished(&self) -> u32 {
        self.parts_finished.load(Ordering::Relaxed)
    }

    /// Times the disk was found full.
    pub fn disk_full_episodes(&self) -> u32 {
        self.disk_full_episodes.load(Ordering::Relaxed)
    }

    /// Errors of writing, syncing, finishing (each logged).
    pub fn faults(&self) -> u64 {
        self.faults.load(Ordering::Relaxed)
    }

    /// Samples per topic safely in part files (up to their checkpoints).
    pub fn recorded(&self) -> [u64; N_TOPICS] {
        std::array::from_fn(|i| self.recorded[i].load(Ordering::Relaxed))
    }

    /// Bytes of the part files up to their checkpoints (finished parts
    /// whole).
    pub fn bytes(&self) -> u64 {
        self.bytes.load(Ordering::Relaxed)
    }

    /// The part file being written (`.part`) or last finished.
    pub fn file(&self) -> PathBuf {
        self.file.lock().map(|f| f.clone()).unwrap_or_default()
    }

    /// The last error the writer met (empty: none).
    pub fn note(&self) -> String {
        self.note.lock().map(|n| n.clone()).unwrap_or_default()
    }

    /// Whether recording failed (for a reason other than a full disk) at
    /// some point: the recording is incomplete even once stopped.
    pub fn failed(&self) -> bool {
        self.failed.load(Ordering::Relaxed)
    }

    fn set_failed(&self) {
        self.failed.store(true, Ordering::Relaxed);
        self.set_state(WriterState::Failed);
    }

    fn set_file(&self, p: &Path) {
        if let Ok(mut f) = self.file.lock() {
            *f = p.to_path_buf();
        }
    }

    fn set_note(&self, n: String) {
        if let Ok(mut x) = self.note.lock() {
            *x = n;
        }
    }

    /// Samples per topic the writer received but could not keep: cut off
    /// after the last checkpoint, or arrived while the disk was full (or
    /// after recording failed).
    pub fn lost(&self) -> [u64; N_TOPICS] {
        std::array::from_fn(|i| self.lost[i].load(Ordering::Relaxed))
    }

    fn set_state(&self, s: WriterState) {
        self.state.store(s.code(), Ordering::Relaxed);
    }
}

/// How the writer names, rolls over and resumes part files.
#[derive(Debug, Clone)]
pub struct WriterConfig {
    /// The recording's folder.
    pub dir: PathBuf,
    /// The first part's name (without `.mcap`).
    pub base: String,
    /// The `snapcell` metadata record of every part.
    pub metadata: BTreeMap<String, String>,
    /// Dates the samples' monotonic stamps.
    pub wall_offset_ns: i128,
    /// When a part is finished and the next begun.
    pub limits: PartLimits,
    /// Sleep before every sync (`SNAPCELL_LOGGER_SYNC_DELAY_MS`, tests).
    pub sync_delay: Duration,
    /// How often a full disk is looked at for space again.
    pub probe_every: Duration,
    /// Messages in flight between the drain and the writer.
    pub capacity: usize,
}

/// The name of part `n` (from 1) of recording `base`.
pub fn part_name(base: &str, n: u32) -> String {
    if n <= 1 {
        base.to_string()
    } else {
        format!("{base}-part{n}")
    }
}

/// Free bytes for an unprivileged writer in the file system of `dir`.
fn free_bytes(dir: &Path) -> Option<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(dir.as_os_str().as_bytes()).ok()?;
    // SAFETY: a zeroed statvfs is a valid out-parameter; `c` is a valid
    // NUL-terminated path.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let r = unsafe { libc::statvfs(c.as_ptr(), &mut st) };
    (r == 0).then(|| st.f_bavail as u64 * st.f_frsize as u64)
}

/// The drain thread's end of the writer.
pub struct Writer {
    tx: Option<Sender<Msg>>,
    status: Arc<WriterStatus>,
    thread: Option<JoinHandle<()>>,
}

impl Writer {
    /// Starts the writer thread on the first part, `first` (created by the
    /// caller, so a recording that cannot start is reported at once), or
    /// with none when the disk was full: then it looks for space and
    /// starts part 1 (named `cfg.base`) when there is some.
    pub fn start(cfg: WriterConfig, mut first: Option<McapLog>) -> std::io::Result<Self> {
        let (tx, rx) = crossbeam_channel::bounded(cfg.capacity.max(1));
        let status = Arc::new(WriterStatus::default());
        match &mut first {
            Some(f) => {
                status.part.store(1, Ordering::Relaxed);
                status.set_file(f.part_path());
                f.set_sync_delay(cfg.sync_delay);
            }
            None => {
                tracing::warn!(
                    "disk full: cannot start {}; looking for space every {} ms",
                    cfg.base,
                    cfg.probe_every.as_millis()
                );
                status.faults.store(1, Ordering::Relaxed);
                status.disk_full_episodes.store(1, Ordering::Relaxed);
                status.set_note(format!("disk full: cannot start {}", cfg.base));
                status.set_state(WriterState::DiskFull);
            }
        }
        let mut t = Thread {
            rec: first,
            status: status.clone(),
            done: [0; N_TOPICS],
            done_bytes: 0,
            next_probe: Instant::now(),
            cfg,
        };
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || t.run(&rx))?;
        Ok(Self {
            tx: Some(tx),
            status,
            thread: Some(thread),
        })
    }

    /// Hands `msg` to the writer without ever blocking; `false` when the
    /// channel is full (or the writer is gone): the caller drops and counts.
    pub fn try_send(&self, msg: Msg) -> bool {
        match &self.tx {
            Some(tx) => match tx.try_send(msg) {
                Ok(()) => true,
                Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) => false,
            },
            None => false,
        }
    }

    /// The writer's counters.
    pub fn status(&self) -> &WriterStatus {
        &self.status
    }

    /// Closes the channel: the writer writes what is queued, finishes the
    /// part and stops ([`Writer::is_done`]).
    pub fn close(&mut self) {
        self.tx = None;
    }

    /// Whether the writer thread has stopped.
    pub fn is_done(&self) -> bool {
        self.thread.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// [`Writer::close`], then waits for the writer to stop.
    pub fn finish(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take()
            && t.join().is_err()
        {
            tracing::error!("the MCAP writer thread panicked");
            self.status.faults.fetch_add(1, Ordering::Relaxed);
            self.status
                .set_note("the MCAP writer thread panicked".into());
            self.status.set_failed();
        }
    }
}

impl Drop for Writer {
    fn drop(&mut self) {
        self.finish();
    }
}

struct Thread {
    rec: Option<McapLog>,
    status: Arc<WriterStatus>,
    /// Per topic, what finished parts hold.
    done: [u64; N_TOPICS],
    /// Bytes of the finished parts.
    done_bytes: u64,
    next_probe: Instant,
    cfg: WriterConfig,
}

impl Thread {
    fn run(&mut self, rx: &Receiver<Msg>) {
        let wait = self.cfg.probe_every.max(Duration::from_millis(10));
        loop {
            let mut checkpoint = false;
            match rx.recv_timeout(wait) {
                Ok(m) => {
                    checkpoint |= self.take(m);
                    // What queued up meanwhile (drains that came while the
                    // last sync took long) goes into one checkpoint.
                    let mut n = 1;
                    while n < self.cfg.capacity {
                        match rx.try_recv() {
                            Ok(m) => checkpoint |= self.take(m),
                            Err(_) => break,
                        }
                        n += 1;
                    }
                    checkpoint |= n >= self.cfg.capacity;
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            if checkpoint && let Some(rec) = &mut self.rec {
                match rec.checkpoint() {
                    Ok(()) => self.publish_recorded(),
                    Err(e) => self.fail(e),
                }
            }
            self.roll_over_or_probe();
        }
        self.close();
    }

    /// Records one message; true for a checkpoint.
    fn take(&mut self, m: Msg) -> bool {
        let s = match m {
            Msg::Checkpoint => return true,
            Msg::Sample(s) => s,
        };
        let Some(rec) = &mut self.rec else {
            self.status.lost[s.topic()].fetch_add(1, Ordering::Relaxed);
            return false;
        };
        let r = rec.sample(&s);
        if let Err(e) = r {
            self.fail(e);
            self.status.lost[s.topic()].fetch_add(1, Ordering::Relaxed);
        }
        false
    }

    fn publish_recorded(&self) {
        let now = self
            .rec
            .as_ref()
            .map_or([0; N_TOPICS], McapLog::checkpointed);
        for (i, r) in self.status.recorded.iter().enumerate() {
            r.store(self.done[i] + now[i], Ordering::Relaxed);
        }
        let bytes = self.rec.as_ref().map_or(0, McapLog::checkpointed_bytes);
        self.status
            .bytes
            .store(self.done_bytes + bytes, Ordering::Relaxed);
    }

    /// A part was finished (or closed at its checkpoint) as `path`.
    fn part_done(&mut self, path: &Path) {
        self.done_bytes += std::fs::metadata(path).map_or(0, |m| m.len());
        self.status.set_file(path);
    }

    /// A write, sync or finish failed: closes the part at its last
    /// checkpoint and counts what it cannot keep.
    fn fail(&mut self, e: LogError) {
        let Some(mut rec) = self.rec.take() else {
            return;
        };
        self.status.faults.fetch_add(1, Ordering::Relaxed);
        let full = e.is_disk_full();
        let kept = rec.checkpointed();
        let written = rec.written();
        for i in 0..N_TOPICS {
            self.done[i] += kept[i];
            self.status.lost[i].fetch_add(written[i] - kept[i], Ordering::Relaxed);
        }
        let bytes = rec.checkpointed_bytes();
        self.status.set_note(if full {
            format!("disk full: {e}")
        } else {
            e.to_string()
        });
        match rec.close_at_checkpoint() {
            Ok(path) => {
                self.part_done(&path);
                self.status.parts_finished.fetch_add(1, Ordering::Relaxed);
                tracing::error!(
                    "recording: {e}; {} closed at its last checkpoint ({bytes} bytes, {} messages)",
                    path.display(),
                    kept.iter().sum::<u64>()
                );
            }
            Err(e2) => {
                self.done_bytes += bytes;
                tracing::error!(
                    "recording: {e}; closing at the last checkpoint ({bytes} bytes) failed too: {e2}; the .part file is readable up to it"
                );
                self.status.set_note(format!(
                    "{e}; closing at the last checkpoint failed too: {e2}; the .part file is readable up to it"
                ));
            }
        }
        if full {
            self.status
                .disk_full_episodes
                .fetch_add(1, Ordering::Relaxed);
            self.status.set_state(WriterState::DiskFull);
            self.next_probe = Instant::now() + self.cfg.probe_every;
            tracing::warn!(
                "disk full: not recording; counting what is lost, looking for space every {} ms",
                self.cfg.probe_every.as_millis()
            );
        } else {
            self.status.set_failed();
            tracing::error!("recording failed: counting only from now on");
        }
        self.publish_recorded();
    }

    fn roll_over_or_probe(&mut self) {
        if let Some(rec) = &mut self.rec {
            if !rec.is_full(&self.cfg.limits) {
                return;
            }
            let kept = rec.checkpointed();
            match rec.finish() {
                Ok(path) => {
                    self.part_done(&path);
                    tracing::info!(
                        "part {} finished: {} ({} messages)",
                        self.status.part(),
                        path.display(),
                        kept.iter().sum::<u64>()
                    );
                    self.status.parts_finished.fetch_add(1, Ordering::Relaxed);
                    for (d, k) in self.done.iter_mut().zip(kept) {
                        *d += k;
                    }
                    self.rec = None;
                    if let Err(e) = self.next_part() {
                        self.status.faults.fetch_add(1, Ordering::Relaxed);
                        self.no_next_part(e);
                    }
                }
                Err(e) => self.fail(e),
            }
            self.publish_recorded();
        } else if self.status.state() == WriterState::DiskFull && Instant::now() >= self.next_probe
        {
            self.next_probe = Instant::now() + self.cfg.probe_every;
            // Room for a part's start, its reserve and some chunks.
            let need = 4 * RESERVE_BYTES;
            if free_bytes(&self.cfg.dir).is_some_and(|f| f >= need) {
                match self.next_part() {
                    Ok(path) => tracing::info!(
                        "space again: recording on in {} (part {})",
                        path.display(),
                        self.status.part()
                    ),
                    Err(e) => tracing::debug!("still no space: {e}"),
                }
            }
        }
    }

    /// A part could not be started after a finished one.
    fn no_next_part(&mut self, e: LogError) {
        self.status.set_note(if e.is_disk_full() {
            format!("disk full: cannot start the next part: {e}")
        } else {
            format!("cannot start the next part: {e}")
        });
        if e.is_disk_full() {
            self.status
                .disk_full_episodes
                .fetch_add(1, Ordering::Relaxed);
            self.status.set_state(WriterState::DiskFull);
            self.next_probe = Instant::now() + self.cfg.probe_every;
            tracing::warn!("disk full: cannot start the next part: {e}; looking for space");
        } else {
            self.status.set_failed();
            tracing::error!("cannot start the next part: {e}; counting only from now on");
        }
    }

    /// Starts the next part file and syncs its start (so that a full disk
    /// shows now, not at its first chunk); a part that could not start is
    /// removed.
    fn next_part(&mut self) -> Result<PathBuf, LogError> {
        let n = self.status.part() + 1;
        let name = part_name(&self.cfg.base, n);
        let mut rec = McapLog::create(
            &self.cfg.dir,
            &name,
            self.cfg.metadata.clone(),
            self.cfg.wall_offset_ns,
        )?;
        rec.set_sync_delay(self.cfg.sync_delay);
        if let Err(e) = rec.checkpoint() {
            rec.discard();
            return Err(e);
        }
        let path = rec.path().to_path_buf();
        self.status.set_file(rec.part_path());
        self.rec = Some(rec);
        self.status.part.store(n, Ordering::Relaxed);
        self.status.set_state(WriterState::Recording);
        Ok(path)
    }

    fn close(&mut self) {
        if let Some(mut rec) = self.rec.take() {
            let kept = rec.written();
            match rec.finish() {
                Ok(path) => {
                    self.part_done(&path);
                    for (d, k) in self.done.iter_mut().zip(kept) {
                        *d += k;
                    }
                    self.status.parts_finished.fetch_add(1, Ordering::Relaxed);
                    tracing::info!(
                        "recorded {} messages to {}",
                        kept.iter().sum::<u64>(),
                        path.display()
                    );
                }
                Err(e) => {
                    self.rec = Some(rec);
                    self.fail(e);
                }
            }
        }
        for (i, r) in self.status.recorded.iter().enumerate() {
            r.store(self.done[i], Ordering::Relaxed);
        }
        self.status.bytes.store(self.done_bytes, Ordering::Relaxed);
        self.status.set_state(WriterState::Stopped);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::JointState;

    fn state(seq: u64) -> Sample {
        let mut s = JointState::zeroed(7);
        s.seq = seq;
        s.stamp_ns = 1_000_000 * seq;
        // Incompressible enough that parts fill up.
        for j in 0..7 {
            s.q[j] = (seq as f64 * 0.37 + j as f64).sin();
            s.tau[j] = (seq as f64 * 1.91 + j as f64).cos();
        }
        Sample::State(s)
    }

    fn config(dir: &Path, max_bytes: u64) -> WriterConfig {
        WriterConfig {
            dir: dir.to_path_buf(),
            base: "rec".into(),
            metadata: BTreeMap::new(),
            wall_offset_ns: 0,
            limits: PartLimits {
                max_bytes,
                max_age: Duration::from_secs(3600),
            },
            sync_delay: Duration::ZERO,
            probe_every: Duration::from_millis(50),
            capacity: 4000,
        }
    }

    /// Sends states `seqs` as drains of 25 with a checkpoint after each;
    /// blocks when the writer is behind (tests only: the drain never does).
    fn feed(w: &Writer, seqs: std::ops::RangeInclusive<u64>) {
        let tx = w.tx.as_ref().unwrap();
        for s in seqs {
            tx.send(Msg::Sample(state(s))).unwrap();
            if s % 25 == 0 {
                tx.send(Msg::Checkpoint).unwrap();
                // Drains come 100 ms apart: the writer is done with one
                // before the next.
                wait_for("the writer takes the drain", || tx.is_empty());
            }
        }
        tx.send(Msg::Checkpoint).unwrap();
    }

    fn seqs_of(path: &Path) -> (Vec<u64>, Option<mcap::Summary>) {
        let bytes = std::fs::read(path).unwrap();
        let seqs = mcap::MessageStream::new(&bytes)
            .unwrap()
            .map(|m| {
                let m = m.unwrap();
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                v["seq"].as_u64().unwrap()
            })
            .collect();
        (seqs, mcap::Summary::read(&bytes).unwrap())
    }

    fn parts(dir: &Path) -> Vec<PathBuf> {
        let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.file_name().unwrap() != "filler")
            .collect();
        // rec.mcap, rec-part2.mcap, ..., rec-part10.mcap: by part number.
        v.sort_by_key(|p| {
            let n = p.file_name().unwrap().to_string_lossy().to_string();
            n.split("-part")
                .nth(1)
                .and_then(|x| x.trim_end_matches(".mcap").parse::<u32>().ok())
                .unwrap_or(1)
        });
        v
    }

    #[test]
    fn parts_roll_over_at_their_size_and_together_hold_every_sample_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = config(dir.path(), 16 * 1024);
        let first = McapLog::create(dir.path(), "rec", BTreeMap::new(), 0).unwrap();
        let mut w = Writer::start(cfg, Some(first)).unwrap();
        feed(&w, 1..=6000);
        w.finish();
        let st = w.status();
        assert_eq!(st.state(), WriterState::Stopped);
        assert_eq!(st.recorded(), [6000, 0, 0, 0, 0, 0]);
        assert_eq!(st.lost(), [0; N_TOPICS]);
        assert_eq!(st.faults(), 0);
        let found = parts(dir.path());
        assert!(found.len() >= 4, "{found:?}");
        let on_disk: u64 = found
            .iter()
            .map(|p| std::fs::metadata(p).unwrap().len())
            .sum();
        assert_eq!(st.bytes(), on_disk, "bytes: the finished parts whole");
        assert_eq!(st.file(), *found.last().unwrap(), "the last part, finished");
        assert!(!st.failed() && st.note().is_empty());
        assert_eq!(st.parts_finished() as usize, found.len());
        assert_eq!(st.part() as usize, found.len());
        let mut all = Vec::new();
        for (i, p) in found.iter().enumerate() {
            let name = p.file_name().unwrap().to_string_lossy().to_string();
            assert_eq!(name, format!("{}.mcap", part_name("rec", i as u32 + 1)));
            let (seqs, summary) = seqs_of(p);
            let summary = summary.expect("every part finished with its summary");
            assert_eq!(summary.stats.unwrap().message_count, seqs.len() as u64);
            assert!(!summary.chunk_indexes.is_empty());
            // A part is finished at the first checkpoint past the limit:
            // at most one drain's worth bigger.
            let len = std::fs::metadata(p).unwrap().len();
            if i + 1 < found.len() {
                assert!((16 * 1024..24 * 1024).contains(&len), "{name}: {len}");
            }
            all.extend(seqs);
        }
        assert_eq!(all, (1..=6000).collect::<Vec<u64>>());
    }

    /// A tmpfs of `size` at a fresh folder, unmounted on drop.
    pub(crate) struct Tmpfs(pub PathBuf, #[allow(dead_code)] tempfile::TempDir);

    impl Tmpfs {
        pub(crate) fn mount(size: &str) -> Result<Self, String> {
            let t = tempfile::tempdir().map_err(|e| e.to_string())?;
            let dir = t.path().join("mnt");
            std::fs::create_dir(&dir).map_err(|e| e.to_string())?;
            let out = std::process::Command::new("mount")
                .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
                .arg(&dir)
                .output()
                .map_err(|e| format!("mount: {e}"))?;
            if !out.status.success() {
                return Err(String::from_utf8_lossy(&out.stderr).trim().to_string());
            }
            Ok(Self(dir, t))
        }
    }

    impl Drop for Tmpfs {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount").arg(&self.0).status();
        }
    }

    fn wait_for(what: &str, f: impl Fn() -> bool) {
        let t = Instant::now();
        while !f() {
            assert!(t.elapsed() < Duration::from_secs(10), "{what}");
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    #[test]
    fn a_full_disk_closes_the_part_at_its_checkpoint_and_space_again_starts_the_next() {
        let fs = match Tmpfs::mount("1m") {
            Ok(fs) => fs,
            Err(why) => {
                println!("skipped: cannot mount a tmpfs ({why})");
                return;
            }
        };
        let dir = fs.0.clone();
        // Leaves ~200 KiB: a few thousand states fill it.
        std::fs::write(dir.join("filler"), vec![1u8; 800 * 1024]).unwrap();
        let first = McapLog::create(&dir, "rec", BTreeMap::new(), 0).unwrap();
        let mut w = Writer::start(config(&dir, 64 << 20), Some(first)).unwrap();
        let mut next = 1;
        while w.status().state() != WriterState::DiskFull {
            assert!(next < 100_000, "the disk never filled");
            feed(&w, next..=next + 99);
            next += 100;
        }
        let st = w.status();
        assert_eq!(st.disk_full_episodes(), 1);
        assert_eq!(st.faults(), 1);
        assert_eq!(st.parts_finished(), 1);
        let (seqs, summary) = seqs_of(&dir.join("rec.mcap"));
        assert!(summary.is_some(), "the cut file has a valid end");
        let kept = seqs.len() as u64;
        assert!(kept > 500, "{kept}");
        assert_eq!(seqs, (1..=kept).collect::<Vec<u64>>());
        assert_eq!(st.recorded()[0], kept);
        // Still full: what comes is counted as lost, not recorded.
        feed(&w, next..=next + 99);
        next += 100;
        wait_for("counted", || st.recorded()[0] + st.lost()[0] == next - 1);
        assert_eq!(st.state(), WriterState::DiskFull);
        assert!(!dir.join("rec-part2.mcap.part").exists());
        // Space again: the next part within a probe or two.
        std::fs::remove_file(dir.join("filler")).unwrap();
        wait_for("recording again", || st.state() == WriterState::Recording);
        assert_eq!(st.part(), 2);
        let resumed = next;
        feed(&w, next..=next + 499);
        next += 500;
        w.finish();
        let st = w.status();
        assert_eq!(
            st.lost()[0] + st.recorded()[0],
            next - 1,
            "every sample is one or the other"
        );
        let (seqs2, summary2) = seqs_of(&dir.join("rec-part2.mcap"));
        assert!(summary2.is_some());
        assert_eq!(seqs2, (resumed..next).collect::<Vec<u64>>());
        assert_eq!(st.recorded()[0], kept + 500);
        assert_eq!(st.lost()[0], resumed - 1 - kept);
    }

    #[test]
    fn a_full_disk_at_the_start_is_waited_out() {
        let fs = match Tmpfs::mount("256k") {
            Ok(fs) => fs,
            Err(why) => {
                println!("skipped: cannot mount a tmpfs ({why})");
                return;
            }
        };
        let dir = fs.0.join("rec");
        std::fs::create_dir(&dir).unwrap();
        // Fills the disk to the last byte.
        let mut f = std::fs::File::create(fs.0.join("filler")).unwrap();
        let chunk = vec![3u8; 4096];
        while std::io::Write::write_all(&mut f, &chunk).is_ok() {}
        drop(f);
        let e = McapLog::create(&dir, "rec", BTreeMap::new(), 0)
            .err()
            .expect("no room for a start");
        assert!(e.is_disk_full(), "{e}");
        assert_eq!(
            std::fs::read_dir(&dir).unwrap().count(),
            0,
            "nothing left behind"
        );

        let mut w = Writer::start(config(&dir, 64 << 20), None).unwrap();
        let st = w.status();
        assert_eq!(st.state(), WriterState::DiskFull);
        assert_eq!((st.part(), st.disk_full_episodes(), st.faults()), (0, 1, 1));
        feed(&w, 1..=100);
        wait_for("counted as lost", || st.lost()[0] == 100);
        std::fs::remove_file(fs.0.join("filler")).unwrap();
        wait_for("recording", || st.state() == WriterState::Recording);
        assert_eq!(st.part(), 1);
        feed(&w, 101..=300);
        w.finish();
        let (seqs, summary) = seqs_of(&dir.join("rec.mcap"));
        assert!(summary.is_some());
        assert_eq!(seqs, (101..=300).collect::<Vec<u64>>());
        assert_eq!(w.status().recorded()[0], 200);
    }
}
