//! The lead-through worker: robot-io's thread off the 250 Hz path (normal
//! priority, every CPU) that reads a hand file, plans the operator model's
//! hand, stores a finished recording in the DMP library, and frees the
//! buffers the 250 Hz thread is done with. Buffers travel both ways by
//! move through bounded crossbeam channels (allocated once), so the 250 Hz
//! thread never allocates, frees or touches a file for a demonstration.

use crossbeam_channel::{Receiver, Sender, TrySendError};
use shared_types::FixedStr;

use crate::lead::{DemoSpec, HandSpec, Recording, parse_hand_csv};
use motion::library::{Demonstration, Library};

/// The largest hand file read (a 7-joint hand of 600 s is about 3 MB).
pub const MAX_HAND_FILE: u64 = 16 << 20;

/// A job for the worker.
#[derive(Debug)]
pub enum Job {
    /// Prepare the hand of a `demo start` (its arguments); `path` is the
    /// last run for the operator model (its buffer comes back).
    Prepare {
        /// The arguments of `demo start`.
        text: FixedStr<256>,
        /// The last run's path (operator model only).
        path: Option<Vec<f64>>,
    },
    /// Store a finished recording (its buffer comes back).
    Store {
        /// The recording.
        recording: Recording,
        /// The arguments of its `demo start`.
        text: FixedStr<256>,
    },
    /// Free a buffer.
    Free(Vec<f64>),
}

/// What the worker hands back.
#[derive(Debug)]
pub enum Reply {
    /// The hand's rows and its own mark.
    Hand {
        /// Positions, row-major.
        rows: Vec<f64>,
        /// The row at which the hand presses the mark.
        mark_row: Option<usize>,
    },
    /// The hand could not be prepared.
    HandFailed(FixedStr<256>),
    /// The path buffer, back.
    PathBuffer(Vec<f64>),
    /// A recording was stored (the file) or not (why); its buffer back.
    Stored {
        /// The recording buffer.
        buf: Vec<f64>,
        /// The file, or why not.
        result: Result<FixedStr<256>, FixedStr<256>>,
    },
}

/// The worker's ends of the channels, for the 250 Hz thread.
pub struct Worker {
    jobs: Sender<Job>,
    replies: Receiver<Reply>,
}

impl Worker {
    /// Starts the worker for `n` joints, `max_rows` rows, sample time `dt`,
    /// cell instance `instance`, arm position limits `limits`.
    pub fn spawn(
        n: usize,
        max_rows: usize,
        dt: f64,
        instance: String,
        limits: (shared_types::Joints, shared_types::Joints),
        library: Result<std::path::PathBuf, String>,
    ) -> Self {
        let (jobs, job_rx) = crossbeam_channel::bounded::<Job>(8);
        let (reply_tx, replies) = crossbeam_channel::bounded::<Reply>(8);
        std::thread::Builder::new()
            .name("demo-worker".into())
            .spawn(move || {
                runtime::log_output::leave_the_path();
                for job in job_rx {
                    let reply = match job {
                        Job::Prepare { text, path } => {
                            let (r, back) = prepare(text.as_str(), path, n, max_rows, dt, &limits);
                            if let Some(b) = back {
                                let _ = reply_tx.send(Reply::PathBuffer(b));
                            }
                            r
                        }
                        Job::Store { recording, text } => {
                            store(recording, text.as_str(), n, &instance, &library)
                        }
                        Job::Free(v) => {
                            drop(v);
                            continue;
                        }
                    };
                    if reply_tx.send(reply).is_err() {
                        break;
                    }
                }
            })
            .expect("spawn the demo worker thread");
        Self { jobs, replies }
    }

    /// Hands a job over without waiting; a full queue gives it back (by
    /// value, so that its buffers are not freed on the caller's thread).
    #[allow(clippy::result_large_err)]
    pub fn try_send(&self, job: Job) -> Result<(), Job> {
        self.jobs.try_send(job).map_err(|e| match e {
            TrySendError::Full(j) | TrySendError::Disconnected(j) => j,
        })
    }

    /// The next reply, if one is there.
    pub fn try_recv(&self) -> Option<Reply> {
        self.replies.try_recv().ok()
    }
}

fn fixed(s: &str) -> FixedStr<256> {
    FixedStr::new(s)
}

fn prepare(
    text: &str,
    path: Option<Vec<f64>>,
    n: usize,
    max_rows: usize,
    dt: f64,
    limits: &(shared_types::Joints, shared_types::Joints),
) -> (Reply, Option<Vec<f64>>) {
    let words: Vec<&str> = text.split_whitespace().collect();
    let spec = match DemoSpec::parse(&words) {
        Ok(s) => s,
        Err(e) => return (Reply::HandFailed(fixed(&e)), path),
    };
    let r = match &spec.hand {
        HandSpec::File(file) => read_hand(file, n, max_rows, limits)
            .map(|h| (h.rows, spec.mark_at.or(h.mark_row))),
        HandSpec::Operator(p) => match path.as_deref() {
            None => Err("the operator model needs the last run's path".into()),
            Some(run) => motion::operator::plan(run, n, p, dt, max_rows)
                .map_err(|e| e.to_string())
                .and_then(|h| {
                    // Every row within the joint limits.
                    for (i, row) in h.rows.chunks(n).enumerate() {
                        for j in 0..n {
                            if !(limits.0[j]..=limits.1[j]).contains(&row[j]) {
                                return Err(format!(
                                    "the operator's hand row {i}, joint {j}: {} rad is outside the joint's position limits [{}, {}]",
                                    row[j], limits.0[j], limits.1[j]
                                ));
                            }
                        }
                    }
                    Ok((h.rows, spec.mark_at.or(Some(h.turn_row))))
                }),
        },
    };
    let reply = match r {
        Ok((rows, mark_row)) => Reply::Hand { rows, mark_row },
        Err(e) => Reply::HandFailed(fixed(&e)),
    };
    (reply, path)
}

/// Reads and parses a hand file (the launcher checked it before; it is
/// read again here, and may have changed).
pub fn read_hand(
    file: &str,
    n: usize,
    max_rows: usize,
    limits: &(shared_types::Joints, shared_types::Joints),
) -> Result<crate::lead::HandRows, String> {
    use std::io::Read;
    let f = std::fs::File::open(file).map_err(|e| format!("hand file '{file}': {e}"))?;
    let mut text = String::new();
    f.take(MAX_HAND_FILE)
        .read_to_string(&mut text)
        .map_err(|e| format!("hand file '{file}': {e}"))?;
    parse_hand_csv(&text, file, n, (&limits.0, &limits.1), max_rows)
}

fn store(
    recording: Recording,
    text: &str,
    n: usize,
    instance: &str,
    library: &Result<std::path::PathBuf, String>,
) -> Reply {
    let Recording {
        name,
        rows,
        mark_row,
        ended,
        limited_cycles,
    } = recording;
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs() as i64);
    let demo = Demonstration {
        name: name.as_str().to_string(),
        dims: n,
        rows,
        mark_row,
        created_at: motion::file::rfc3339_utc(now),
        source: format!(
            "lead-through in cell '{instance}' (demo start {text}; ended: {ended:?}; hand held at the arm's limits in {limited_cycles} cycles)"
        ),
    };
    let result = library
        .clone()
        .and_then(|dir| Library::open(&dir).map_err(|e| e.to_string()))
        .and_then(|lib| lib.save_demonstration(&demo).map_err(|e| e.to_string()))
        .map(|p| fixed(&p.display().to_string()))
        .map_err(|e| fixed(&format!("not stored: {e}")));
    match &result {
        Ok(p) => tracing::info!(
            "demonstration '{}' stored: {} rows, mark {:?}, {p}",
            demo.name,
            demo.rows.len() / n.max(1),
            demo.mark_row
        ),
        Err(e) => tracing::error!("demonstration '{}' {e}", demo.name),
    }
    Reply::Stored {
        buf: demo.rows,
        result,
    }
}
