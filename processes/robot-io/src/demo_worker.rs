//! The lead-through worker: robot-io's thread off the 250 Hz path (normal
//! priority, every CPU) that reads a hand file, plans the operator model's
//! hand, stores a finished recording in the DMP library, forms the
//! corrected DMP from it and the arm's run before it (Paper I), and frees
//! the buffers the 250 Hz thread is done with. Buffers travel both ways by
//! move through bounded crossbeam channels (allocated once), so the 250 Hz
//! thread never allocates, frees or touches a file for a demonstration.

use crossbeam_channel::{Receiver, Sender, TrySendError};
use shared_types::FixedStr;

use crate::lead::{CorrectSpec, DemoSpec, Formed, HandSpec, Recording, parse_hand_csv};
use motion::library::{Demonstration, Library};
use shared_types::CorrectionState;

/// The largest hand file read (a 7-joint hand of 600 s is about 3 MB).
pub const MAX_HAND_FILE: u64 = 16 << 20;

/// A job for the worker.
#[derive(Debug)]
pub enum Job {
    /// Prepare the hand of a `demo start` (its arguments); `path` is the
    /// last run for the operator model (its buffer comes back).
    Prepare {
        /// The arguments of `demo start`.
        text: FixedStr<512>,
        /// The last run's path (operator model only).
        path: Option<Vec<f64>>,
    },
    /// Store a finished recording and form its corrected DMP (the buffers
    /// come back).
    Store {
        /// The recording.
        recording: Recording,
        /// The arguments of its `demo start`.
        text: FixedStr<512>,
        /// The arm's last run before the demonstration (row-major), or why
        /// there is none.
        run: Result<Vec<f64>, &'static str>,
    },
    /// Free a buffer.
    Free(Vec<f64>),
}

/// What the worker hands back.
// By value, not boxed: a box would be freed on the 250 Hz thread.
#[allow(clippy::large_enum_variant)]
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
    /// A recording was stored (the file) or not (why); its buffers back.
    Stored {
        /// The recording buffer.
        buf: Vec<f64>,
        /// The run's buffer (if one was sent).
        run: Option<Vec<f64>>,
        /// The file, or why not.
        result: Result<FixedStr<256>, FixedStr<256>>,
        /// The corrected DMP.
        formed: Formed,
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
                        Job::Store {
                            recording,
                            text,
                            run,
                        } => store(recording, text.as_str(), run, n, dt, &instance, &library),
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

#[allow(clippy::too_many_arguments)]
fn store(
    recording: Recording,
    text: &str,
    run: Result<Vec<f64>, &'static str>,
    n: usize,
    dt: f64,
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
    let created_at = motion::file::rfc3339_utc(now);
    let demo = Demonstration {
        name: name.as_str().to_string(),
        dims: n,
        rows,
        mark_row,
        created_at: created_at.clone(),
        source: format!(
            "lead-through in cell '{instance}' (demo start {text}; ended: {ended:?}; hand held at the arm's limits in {limited_cycles} cycles)"
        ),
    };
    let lib = library
        .clone()
        .and_then(|dir| Library::open(&dir).map_err(|e| e.to_string()));
    let result = lib
        .as_ref()
        .map_err(|e| e.clone())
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
    // The launcher checked the arguments; they are parsed again for the
    // correction's options.
    let words: Vec<&str> = text.split_whitespace().collect();
    let formed = match (&result, &lib, DemoSpec::parse(&words)) {
        (Err(_), _, _) => Formed::not_asked("the demonstration was not stored"),
        (_, _, Err(e)) => Formed::not_formed(&format!("demo start's arguments: {e}")),
        (_, _, Ok(spec)) if !spec.correct.enabled => Formed::not_asked("--no-correct"),
        (Ok(_), Ok(lib), Ok(spec)) => {
            // A panic in the solver or the fit must not take the buffers
            // with it (the 250 Hz thread waits for them back).
            let formed = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                form(
                    lib,
                    &demo,
                    &run,
                    &spec.correct,
                    n,
                    dt,
                    instance,
                    &created_at,
                )
            }))
            .unwrap_or_else(|_| Err("the correction panicked (a bug): see robot-io's log".into()));
            match formed {
                Ok(f) => f,
                Err(why) => {
                    tracing::warn!("demonstration '{}': no corrected DMP: {why}", demo.name);
                    Formed::not_formed(&why)
                }
            }
        }
        (Ok(_), Err(_), Ok(_)) => Formed::not_asked("the library did not open"),
    };
    Reply::Stored {
        buf: demo.rows,
        run: run.ok(),
        result,
        formed,
    }
}

/// Forms and stores the corrected DMP of the stored demonstration `demo`:
/// its run (the deficient trajectory) as entry `spec.run`, then the DMP
/// fitted to the merged trajectory as `spec.dmp` (Paper I; the same core
/// as `snapcell dmp correct`).
#[allow(clippy::too_many_arguments)]
fn form(
    lib: &Library,
    demo: &Demonstration,
    run: &Result<Vec<f64>, &'static str>,
    spec: &CorrectSpec,
    n: usize,
    dt: f64,
    instance: &str,
    created_at: &str,
) -> Result<Formed, String> {
    let Some(split) = demo.mark_row else {
        return Err(format!(
            "no mark was pressed in '{}', so there is no corrective part (`snapcell dmp correct --corrective {} --split ROW` forms one)",
            demo.name, demo.name
        ));
    };
    let run = run
        .as_ref()
        .map_err(|why| format!("no run to correct: {why}"))?;
    let parent = spec.parent.as_deref().unwrap_or("not known");
    let run_entry = Demonstration {
        name: spec.run.clone(),
        dims: n,
        rows: run.clone(),
        mark_row: None,
        created_at: created_at.to_string(),
        source: format!(
            "the arm's last run before demonstration '{}' in cell '{instance}' (the DMP that ran: {parent}); the deficient trajectory of its correction",
            demo.name
        ),
    };
    lib.save_demonstration(&run_entry)
        .map_err(|e| format!("the run was not stored: {e}"))?;
    let problem = correction::Problem {
        dims: n,
        deficient: run,
        corrective: &demo.rows,
        split,
        lambda: spec.lambda,
        retain_until: spec.retain_until,
    };
    let outcome = correction::correct(&problem, correction::Solver::Auto).map_err(|e| {
        format!(
            "correcting run '{}' by demonstration '{}': {e}",
            spec.run, demo.name
        )
    })?;
    let dmp = correction::fit_merged(&outcome.merged, n, dt).map_err(|e| {
        format!(
            "fitting the DMP of run '{}' corrected by '{}': {e}",
            spec.run, demo.name
        )
    })?;
    let r = &outcome.report;
    let run_rows = run.len() / n.max(1);
    let history = correction::History {
        description: format!(
            "corrected in cell '{instance}': {} of {} rows of the run '{}' kept, then demonstration '{}' from its mark (row {split}), lambda {}",
            r.retained_until, run_rows, spec.run, demo.name, r.lambda
        ),
        created_at: created_at.to_string(),
        parent: spec.parent.clone(),
        demonstrations: vec![spec.run.clone(), demo.name.clone()],
    };
    let file = correction::corrected_file(&dmp, r, &spec.dmp, history);
    let path = lib
        .save_dmp(&spec.dmp, &file)
        .map_err(|e| format!("the corrected DMP was not stored: {e}"))?;
    let text = format!(
        "M {} of {}, {} in {:.2} ms, deviation {:.4}, second difference {:.2e}, end residuals {:.0e}/{:.0e}; {}",
        r.retained_until,
        run_rows,
        r.solver,
        r.solve_ms,
        r.deviation,
        r.second_difference,
        r.end_point_residual,
        r.end_direction_residual,
        path.display()
    );
    tracing::info!(
        "demonstration '{}': corrected DMP '{}' stored (parent {parent}; {text})",
        demo.name,
        spec.dmp
    );
    Ok(Formed {
        state: CorrectionState::Formed,
        dmp: FixedStr::new(&spec.dmp),
        retained_until: Some(r.retained_until),
        text: fixed(&text),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::lead::Ended;

    /// A 1-joint reach 0 → 1 rad (2 s) and a demonstration that goes back
    /// to 0.6 and on to 0.8: the mark at its turn.
    fn run_and_demo() -> (Vec<f64>, Vec<f64>, usize) {
        let s = |k: usize, n: usize| {
            let x = k as f64 / n as f64;
            10.0 * x.powi(3) - 15.0 * x.powi(4) + 6.0 * x.powi(5)
        };
        let run: Vec<f64> = (0..=500).map(|k| s(k, 500)).collect();
        let mut demo: Vec<f64> = (0..=250).map(|k| 1.0 - 0.4 * s(k, 250)).collect();
        let turn = demo.len() - 1;
        demo.extend((1..=250).map(|k| 0.6 + 0.2 * s(k, 250)));
        (run, demo, turn)
    }

    fn recording(name: &str, rows: Vec<f64>, mark_row: Option<usize>) -> Recording {
        Recording {
            name: FixedStr::new(name),
            rows,
            mark_row,
            ended: Ended::Stopped,
            limited_cycles: 0,
        }
    }

    fn stored(r: Reply) -> (Vec<f64>, Option<Vec<f64>>, Result<String, String>, Formed) {
        match r {
            Reply::Stored {
                buf,
                run,
                result,
                formed,
            } => (
                buf,
                run,
                result.map(|p| p.to_string()).map_err(|e| e.to_string()),
                formed,
            ),
            r => panic!("{r:?}"),
        }
    }

    #[test]
    fn a_stored_demonstration_with_a_mark_becomes_a_corrected_dmp_with_its_history() {
        let dir = tempfile::tempdir().unwrap();
        let lib_dir = Ok(dir.path().to_path_buf());
        let (run, demo, turn) = run_and_demo();
        let (given_run, given_demo) = (run.clone(), demo.clone());
        let (run_cap, demo_cap) = (given_run.capacity(), given_demo.capacity());
        let text = "fix --hand /h.csv --parent place --lambda 2";
        let reply = store(
            recording("fix", given_demo, Some(turn)),
            text,
            Ok(given_run),
            1,
            0.004,
            "t",
            &lib_dir,
        );
        let (buf, back, result, formed) = stored(reply);
        // Both buffers come back whole, for the next demonstration.
        assert_eq!(
            (buf.capacity(), back.unwrap().capacity()),
            (demo_cap, run_cap)
        );
        assert!(result.unwrap().ends_with("fix"));
        assert_eq!(formed.state, CorrectionState::Formed, "{}", formed.text);
        assert_eq!(formed.dmp.as_str(), "fix-dmp");
        let lib = Library::open(dir.path()).unwrap();
        let file = lib.dmp("fix-dmp").unwrap();
        assert_eq!(file.parent.as_deref(), Some("place"));
        assert_eq!(file.demonstrations, ["fix-run", "fix"]);
        assert_eq!(file.lambda, Some(2.0));
        assert_eq!(file.retained_until, formed.retained_until);
        // M is the run's sample nearest to where the corrective part starts (0.6 rad).
        let m = formed.retained_until.unwrap();
        assert!((run[m - 1] - 0.6).abs() < 0.01, "M {m}: {}", run[m - 1]);
        let kept = lib.demonstration("fix-run").unwrap();
        assert_eq!((kept.rows, kept.mark_row), (run, None));
        assert!(
            formed.text.as_str().starts_with(&format!("M {m} of 501")),
            "{}",
            formed.text
        );
    }

    #[test]
    fn without_a_mark_a_run_or_a_free_name_there_is_no_corrected_dmp_and_the_demonstration_is_kept()
    {
        let dir = tempfile::tempdir().unwrap();
        let lib_dir = Ok(dir.path().to_path_buf());
        let lib = Library::open(dir.path()).unwrap();
        let (run, demo, turn) = run_and_demo();
        let case = |name: &str, mark, run: Result<Vec<f64>, &'static str>, extra: &str| {
            let text = format!("{name} --hand /h.csv{extra}");
            stored(store(
                recording(name, demo.clone(), mark),
                &text,
                run,
                1,
                0.004,
                "t",
                &lib_dir,
            ))
        };
        let (_, _, result, f) = case("a", None, Ok(run.clone()), "");
        assert!(result.is_ok());
        assert_eq!(f.state, CorrectionState::NotFormed);
        assert!(
            f.text.as_str().contains("no mark was pressed in 'a'"),
            "{}",
            f.text
        );
        assert!(!lib.contains("a-run") && !lib.contains("a-dmp"));
        let (_, back, _, f) = case("b", Some(turn), Err("the arm has not run a path"), "");
        assert!(back.is_none());
        assert!(
            f.text
                .as_str()
                .contains("no run to correct: the arm has not run"),
            "{}",
            f.text
        );
        let (_, _, _, f) = case("c", Some(turn), Ok(run.clone()), " --no-correct");
        assert_eq!(f.state, CorrectionState::None);
        assert!(lib.contains("c") && !lib.contains("c-run"));
        // The corrected DMP's name taken meanwhile: the demonstration and
        // its run are kept, the DMP is not formed, the entry is not touched.
        lib.save_demonstration(&Demonstration {
            name: "d-dmp".into(),
            dims: 1,
            rows: vec![0.0; 3],
            mark_row: None,
            created_at: "2026-01-01T00:00:00Z".into(),
            source: "in the way".into(),
        })
        .unwrap();
        let (_, _, result, f) = case("d", Some(turn), Ok(run.clone()), "");
        assert!(result.is_ok());
        assert_eq!(f.state, CorrectionState::NotFormed);
        assert!(
            f.text.as_str().contains("the corrected DMP was not stored"),
            "{}",
            f.text
        );
        assert!(lib.contains("d") && lib.contains("d-run"));
        assert_eq!(lib.demonstration("d-dmp").unwrap().source, "in the way");
        // Every demonstration was stored.
        for n in ["a", "b", "c", "d"] {
            assert!(lib.demonstration(n).is_ok(), "{n}");
        }
    }
}
