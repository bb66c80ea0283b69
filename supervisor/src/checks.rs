//! The shell's half of a command: parse the line and read and check the
//! files it names, so the core gets a [`Request`] it can decide on.
//!
//! Files are read through one handle (regular files only, with a size
//! limit), so a FIFO or a huge file cannot stall the launcher.

use std::path::Path;

use runtime::config::{CellConfig, Role};
use shared_types::CommandKind;

use crate::commands::{self, CellCommand};
use crate::core::{Core, Request, SwappedModel};

/// The largest model file `ctl swap` reads (a 7-channel model is about 3 KiB).
const MAX_MODEL_FILE: u64 = 1 << 20;

/// The largest DMP file `ctl dmp run` reads (a 7-joint DMP with 50 basis
/// functions is about 10 KiB).
const MAX_DMP_FILE: u64 = 1 << 20;

/// Reads a regular file of at most `limit` bytes through one handle (so it
/// cannot be swapped for a FIFO or a huge file between check and read).
pub fn read_small_file(path: &Path, limit: u64, what: &str) -> Result<String, String> {
    use std::io::Read;
    use std::os::unix::fs::OpenOptionsExt;
    // Non-blocking, so that opening a FIFO cannot hang the launcher.
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(|e| e.to_string())?;
    let m = f.metadata().map_err(|e| e.to_string())?;
    if !m.is_file() {
        return Err("not a regular file".into());
    }
    if m.len() > limit {
        return Err(format!(
            "{} bytes, more than {what} has ({limit} at most)",
            m.len()
        ));
    }
    let mut text = String::new();
    f.take(limit)
        .read_to_string(&mut text)
        .map_err(|e| e.to_string())?;
    Ok(text)
}

fn absolute(file: &str) -> String {
    std::path::absolute(file)
        .map(|p| p.display().to_string())
        .unwrap_or(file.to_string())
}

/// What it takes to turn a command line into a [`Request`].
#[derive(Debug)]
pub enum Plan {
    /// Nothing to read: the request as it stands.
    Now(Request),
    /// A file to read and check first (off the supervision thread: a file
    /// system may stall a read for as long as it likes).
    Read(FileJob),
}

/// A file a command names, to be read and checked.
#[derive(Debug, Clone)]
pub enum FileJob {
    /// `dmp run FILE`.
    Dmp {
        /// The file as the client named it.
        file: String,
        /// Where the arm is, when the primitive will start from there (its
        /// path is checked against the arm's limits from there).
        from: Option<shared_types::Joints>,
    },
    /// `demo start NAME ...`: the library must not have NAME, and a hand
    /// file must read.
    Demo {
        /// What it asks for.
        spec: Box<robot_io::lead::DemoSpec>,
        /// Its arguments, for robot-io.
        text: String,
        /// The DMP file of the newest primitive that ran: the corrected
        /// DMP's parent when it is a library entry and none is given.
        ran: Option<String>,
    },
    /// `record start [NAME]`: `logger.directory` must be set and hold no
    /// file of the name.
    Record {
        /// The name asked for (none: one for the instance and the time).
        name: Option<String>,
    },
    /// `swap PROCESS FILE`.
    Model {
        /// The process to swap.
        target: String,
        /// Its role.
        role: Role,
        /// The file as the client named it.
        file: String,
    },
}

/// The environment variable that delays every read of a file a client
/// names by that many milliseconds (fault injection: a stalled file system).
pub const READ_DELAY_ENV: &str = "SNAPCELL_CLIENT_FILE_DELAY_MS";

impl FileJob {
    /// The file it reads (as named).
    pub fn file(&self) -> &str {
        match self {
            FileJob::Dmp { file, .. } | FileJob::Model { file, .. } => file,
            FileJob::Demo { spec, .. } => match &spec.hand {
                robot_io::lead::HandSpec::File(f) => f,
                robot_io::lead::HandSpec::Operator(_) => "the DMP library",
            },
            FileJob::Record { .. } => "the logger's directory",
        }
    }

    /// Reads and checks the file: the request for the core.
    pub fn run(self, cfg: &CellConfig) -> Request {
        if let Some(ms) = std::env::var(READ_DELAY_ENV)
            .ok()
            .and_then(|v| v.trim().parse::<u64>().ok())
        {
            std::thread::sleep(std::time::Duration::from_millis(ms));
        }
        let r =
            match self {
                FileJob::Dmp { file, from } => {
                    dmp_file(&file, from.as_ref(), cfg).map(|file| Request::DmpRun { file })
                }
                FileJob::Model { target, role, file } => {
                    model_file(&file, cfg, role).map(|model| Request::Swap { target, model })
                }
                FileJob::Demo { spec, text, ran } => demo_check(&spec, &text, ran.as_deref(), cfg)
                    .map(|(text, hand)| Request::DemoStart {
                        name: spec.name.clone(),
                        text,
                        hand,
                    }),
                FileJob::Record { name } => record_check(name.as_deref(), cfg)
                    .map(|(name, file)| Request::RecordStart { name, file }),
            };
        r.unwrap_or_else(Request::Refused)
    }
}

/// How to get the request of command `line` as `core` stands: at once, or
/// by reading a file first.
/// `arm` is the arm's newest measured position.
pub fn plan(line: &str, core: &Core, arm: Option<&shared_types::Joints>) -> Plan {
    match commands::parse(line) {
        Err(e) => Plan::Now(Request::Refused(e)),
        Ok(CellCommand::DmpRun { file }) => Plan::Read(FileJob::Dmp {
            file,
            from: arm.copied().filter(|_| core.starts_from_the_arm()),
        }),
        Ok(CellCommand::Swap { process, file }) => match core.swap_target(&process) {
            Ok((i, _)) => Plan::Read(FileJob::Model {
                target: process,
                role: core.procs()[i].cfg.role,
                file,
            }),
            Err(e) => Plan::Now(Request::Refused(e)),
        },
        Ok(CellCommand::Status) => Plan::Now(Request::Status),
        Ok(CellCommand::Stop) => Plan::Now(Request::Stop),
        Ok(CellCommand::PerturbStop { seconds, joints }) => Plan::Now(Request::Perturb {
            kind: CommandKind::PerturbStop,
            seconds,
            velocity: 0.0,
            joints,
        }),
        Ok(CellCommand::PerturbMove {
            velocity,
            seconds,
            joints,
        }) => Plan::Now(Request::Perturb {
            kind: CommandKind::PerturbMove,
            seconds,
            velocity,
            joints,
        }),
        Ok(CellCommand::Restart { process }) => Plan::Now(Request::Restart { target: process }),
        Ok(CellCommand::DemoStart { spec, text }) => Plan::Read(FileJob::Demo {
            spec,
            text,
            ran: core.ran_file().map(str::to_string),
        }),
        Ok(CellCommand::DemoMark) => Plan::Now(Request::DemoMark),
        Ok(CellCommand::DemoStop) => Plan::Now(Request::DemoStop),
        Ok(CellCommand::RecordStart { name }) => Plan::Read(FileJob::Record { name }),
        Ok(CellCommand::RecordStop) => Plan::Now(Request::RecordStop),
    }
}

/// Checks a `record start`: the config has `[logger] directory`, and no
/// file of the recording's name is there (`NAME.mcap`, `NAME.mcap.part`):
/// a recording never replaces one. Without a name, one is made of the
/// instance and the UTC time (`-2`, `-3`, ... when that is taken). Gives
/// the name and its file.
pub fn record_check(name: Option<&str>, cfg: &CellConfig) -> Result<(String, String), String> {
    let Some(dir) = &cfg.logger.directory else {
        return Err(
            "the cell config has no [logger] directory: the logger has nowhere to record (set [logger] directory = \"rec\")".into(),
        );
    };
    let dir = std::path::absolute(dir).unwrap_or(dir.clone());
    let taken = |n: &str| {
        [format!("{n}.mcap"), format!("{n}.mcap.part")]
            .into_iter()
            .map(|f| dir.join(f))
            .find(|p| p.symlink_metadata().is_ok())
    };
    let name = match name {
        Some(n) => {
            shared_types::Recording::check_name(n)?;
            if let Some(p) = taken(n) {
                return Err(format!(
                    "{} exists: a recording never replaces a file; choose another name",
                    p.display()
                ));
            }
            n.to_string()
        }
        None => {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs() as i64);
            let base = format!(
                "{}-{}",
                cfg.cell.instance,
                motion::file::rfc3339_utc(now).replace(':', "-")
            );
            (1..100)
                .map(|k| {
                    if k == 1 {
                        base.clone()
                    } else {
                        format!("{base}-{k}")
                    }
                })
                .find(|n| taken(n).is_none())
                .ok_or_else(|| format!("{base}: 99 recordings of that name exist"))?
        }
    };
    let file = dir.join(format!("{name}.mcap")).display().to_string();
    Ok((name, file))
}

/// The request of command `line` in the cell `cfg` as `core` stands,
/// reading the files it names on this thread (tests, tools).
pub fn request(
    line: &str,
    cfg: &CellConfig,
    core: &Core,
    arm: Option<&shared_types::Joints>,
) -> Request {
    match plan(line, core, arm) {
        Plan::Now(r) => r,
        Plan::Read(job) => job.run(cfg),
    }
}

/// Whether `dmp run ARG` names a file (a path with a `/`, or a name ending
/// in `.json`) rather than a library entry.
pub fn names_a_file(arg: &str) -> bool {
    arg.contains('/') || arg.ends_with(".json")
}

/// The DMP file of library entry `name` in the cell's library (`library.dir`
/// of the config, unless `SNAPCELL_LIBRARY` is set; else the XDG default),
/// checked to be there and a DMP.
fn library_dmp(name: &str, cfg: &CellConfig) -> Result<String, String> {
    use motion::library::{self, DEMO_META, DMP_FILE};
    library::check_name(name).map_err(|e| e.to_string())?;
    let dir = library::resolve_dir(None, cfg.library.dir.as_deref()).map_err(|e| e.to_string())?;
    let dir = std::path::absolute(&dir).unwrap_or(dir);
    let entry = dir.join(name);
    if !entry.join(DMP_FILE).exists() {
        if entry.join(DEMO_META).exists() {
            return Err(format!(
                "library entry '{name}' ({}) is a demonstration, not a dmp: fit or correct a DMP from it first",
                entry.display()
            ));
        }
        return Err(format!(
            "no library entry '{name}' in {} (a file is named with a '/' or '.json')",
            dir.display()
        ));
    }
    Ok(entry.join(DMP_FILE).display().to_string())
}

/// Checks a DMP file for `dmp run`: its field named if it is bad, so the
/// running primitive is never touched. A library entry's name is its file.
fn dmp_file(
    file: &str,
    from: Option<&shared_types::Joints>,
    cfg: &CellConfig,
) -> Result<String, String> {
    let abs = if names_a_file(file) {
        absolute(file)
    } else {
        library_dmp(file, cfg)?
    };
    if abs.len() > 256 {
        return Err(format!("path '{abs}' is longer than 256 bytes"));
    }
    let text = read_small_file(Path::new(&abs), MAX_DMP_FILE, "a DMP file")
        .map_err(|e| format!("dmp file '{abs}': {e}"))?;
    let dmp = motion::file::parse_expecting(&text, &abs, cfg.robot.joints as usize)
        .map_err(|e| e.to_string())?;
    goal_within_limits(dmp.goal(), cfg).map_err(|e| format!("dmp file '{abs}': {e}"))?;
    if let Some(q) = from {
        path_within_limits(&dmp, q, cfg).map_err(|e| format!("dmp file '{abs}': {e}"))?;
    }
    Ok(abs)
}

/// A primitive started from `q` (where the generator starts it: at its own
/// start when the arm is that close, else where the arm is) must keep to
/// what robot-io's gate accepts: a path it would refuse puts the arm into
/// safe stop with the primitive never done (`motion::preflight`).
fn path_within_limits(
    dmp: &motion::dmp::Dmp,
    q: &shared_types::Joints,
    cfg: &CellConfig,
) -> Result<(), String> {
    let n = dmp.n_joints();
    let mut d = dmp.clone();
    let far = dmp_process::sequencer::start_from(&mut d, q);
    let (min, max) = cfg.robot.position_limits();
    let acc =
        runtime::config::RobotSection::per_joint(&cfg.robot.max_acceleration, cfg.robot.joints);
    match motion::preflight::first_breach(&d, &min, &max, &acc, cfg.dt()) {
        None => Ok(()),
        Some(b) if far => Err(format!(
            "run from where the arm is ([{}]), its path would be refused by robot-io: {b} (the arm would go into safe stop with the primitive never done); take the arm nearer the DMP's start ([{}]) first",
            fmt_joints(&q[..n]),
            fmt_joints(&dmp.start()[..n])
        )),
        Some(b) => Err(format!(
            "its path would be refused by robot-io even from its own start: {b} (the arm would go into safe stop with the primitive never done)"
        )),
    }
}

fn fmt_joints(v: &[f64]) -> String {
    v.iter()
        .map(|x| format!("{x:.3}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Checks a `demo start`: the name is free in the cell's DMP library (and,
/// unless `--no-correct`, the names of its run's entry and its corrected
/// DMP, and a `--parent` is a DMP there), and a hand file reads as a hand
/// of this arm (every row, within the limits and `robot.demo_max_s`; its
/// `--mark-at` row inside it). Gives robot-io's arguments (with `--parent`
/// added when the DMP that ran last is a library entry and none is given)
/// and what the hand is, for the answer.
fn demo_check(
    spec: &robot_io::lead::DemoSpec,
    text: &str,
    ran: Option<&str>,
    cfg: &CellConfig,
) -> Result<(String, String), String> {
    let dir = motion::library::resolve_dir(None, cfg.library.dir.as_deref())
        .map_err(|e| e.to_string())?;
    let lib = motion::library::Library::open(&dir).map_err(|e| e.to_string())?;
    let c = &spec.correct;
    let mut names = vec![(spec.name.as_str(), "a demonstration never replaces one")];
    if c.enabled {
        names.push((
            c.run.as_str(),
            "it would keep the run the demonstration corrects; or give --no-correct",
        ));
        names.push((c.dmp.as_str(), "it would be the corrected DMP (a corrected DMP never replaces one); give --dmp NAME, or --no-correct"));
    }
    for (name, why) in names {
        if lib.contains(name) {
            return Err(format!(
                "the DMP library {} already has an entry '{name}' ({why}): choose another name",
                dir.display(),
            ));
        }
    }
    let mut text = text.to_string();
    let mut parent = c.parent.clone();
    if c.enabled {
        match &c.parent {
            Some(p) => {
                lib.dmp(p).map_err(|e| format!("--parent {p}: {e}"))?;
            }
            None => {
                // The entry that ran, if it is still a DMP of the library.
                parent = ran
                    .and_then(|f| lib.entry_of(Path::new(f)))
                    .filter(|p| lib.dmp(p).is_ok());
                if let Some(p) = &parent {
                    text.push_str(" --parent ");
                    text.push_str(p);
                }
            }
        }
    }
    let hand = demo_hand(spec, cfg)?;
    let what = if c.enabled {
        format!(
            "{hand}; on its end the cell forms the corrected DMP '{}' (parent {}, lambda {})",
            c.dmp,
            parent.as_deref().unwrap_or("not known"),
            c.lambda
        )
    } else {
        hand
    };
    Ok((text, what))
}

/// Checks the hand of a `demo start`; what it is, for the answer.
fn demo_hand(spec: &robot_io::lead::DemoSpec, cfg: &CellConfig) -> Result<String, String> {
    use robot_io::lead::HandSpec;
    let max_rows = (cfg.robot.demo_max_s * f64::from(cfg.cell.rate_hz)).ceil() as usize;
    match &spec.hand {
        HandSpec::File(file) => {
            let abs = absolute(file);
            let text = read_small_file(
                Path::new(&abs),
                robot_io::demo_worker::MAX_HAND_FILE,
                "a hand file",
            )
            .map_err(|e| format!("hand file {abs}: {e}"))?;
            let (min, max) = cfg.robot.position_limits();
            let hand = robot_io::lead::parse_hand_csv(
                &text,
                &abs,
                cfg.robot.joints as usize,
                (&min, &max),
                max_rows,
            )?;
            if let Some(m) = spec.mark_at
                && m >= hand.len()
            {
                return Err(format!(
                    "--mark-at {m} is out of range: hand file {abs} has rows 0..={}",
                    hand.len() - 1
                ));
            }
            Ok(format!("hand file {abs}, {} rows", hand.len()))
        }
        HandSpec::Operator(p) => {
            let n = cfg.robot.joints as usize;
            if p.target.len() != n {
                return Err(format!(
                    "--target has {} values, the arm has {n} joints",
                    p.target.len()
                ));
            }
            if let Some(v) = p.via.iter().find(|v| v.len() != n) {
                return Err(format!(
                    "--via has {} values, the arm has {n} joints",
                    v.len()
                ));
            }
            let (min, max) = cfg.robot.position_limits();
            let points =
                std::iter::once(("--target", &p.target)).chain(p.via.iter().map(|v| ("--via", v)));
            for (what, point) in points {
                for j in 0..n {
                    if !(min[j]..=max[j]).contains(&point[j]) {
                        return Err(format!(
                            "{what} value {j} = {} rad is outside the joint's position limits [{}, {}]",
                            point[j], min[j], max[j]
                        ));
                    }
                }
            }
            Ok(format!(
                "the operator model (retraces the last run to {:.0} % of its length, then on to the target at {} rad/s, seed {})",
                p.back_to * 100.0,
                p.speed,
                p.seed
            ))
        }
    }
}

/// A primitive's goal must lie within the arm's position limits: the arm
/// would be stopped at the limit short of it, and the commands that drive
/// it there refused.
fn goal_within_limits(goal: &[f64], cfg: &CellConfig) -> Result<(), String> {
    let (min, max) = cfg.robot.position_limits();
    for j in 0..cfg.robot.joints as usize {
        if !(min[j]..=max[j]).contains(&goal[j]) {
            return Err(format!(
                "goal[{j}] = {} rad is outside the joint's position limits [{}, {}] (robot.position_min, robot.position_max)",
                goal[j], min[j], max[j]
            ));
        }
    }
    Ok(())
}

/// Reads and checks the model file of a swap: a classifier's must load for
/// this arm and rate; another role's is handed on as it is.
fn model_file(file: &str, cfg: &CellConfig, role: Role) -> Result<SwappedModel, String> {
    let abs = absolute(file);
    let text = read_small_file(Path::new(&abs), MAX_MODEL_FILE, "a model")
        .map_err(|e| format!("model file '{abs}': {e}"))?;
    if role == Role::Classifier {
        let model =
            snapfit::model::Model::parse(&text).map_err(|e| format!("model file {abs}: {e}"))?;
        classifier::detector::check_fits(
            &model,
            Path::new(&abs),
            cfg.robot.joints as usize,
            cfg.cell.rate_hz,
        )?;
    }
    Ok(SwappedModel { path: abs, text })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The default cell with its DMP library in a temporary directory (kept
    /// while the first value lives), and the 7-joint reach DMP.
    fn cell_with_library() -> (
        tempfile::TempDir,
        CellConfig,
        motion::library::Library,
        motion::file::DmpFile,
    ) {
        let lib_dir = tempfile::tempdir().unwrap();
        let text = format!(
            "{}\n[library]\ndir = \"{}\"\n",
            include_str!("../../config/cell.toml").replace("[library]\n", ""),
            lib_dir.path().display()
        );
        let cfg = CellConfig::parse(&text, "cell.toml").unwrap();
        let lib = motion::library::Library::open(lib_dir.path()).unwrap();
        let reach = motion::file::parse_file(
            include_str!("../../config/dmp/reach7.json"),
            "reach7.json",
            Some(7),
        )
        .unwrap();
        (lib_dir, cfg, lib, reach)
    }

    #[test]
    fn dmp_run_takes_a_library_entry_by_name() {
        let (_lib_dir, cfg, lib, reach) = cell_with_library();
        lib.save_dmp("reach", &reach).unwrap();
        let want = lib.dmp_path("reach").display().to_string();
        assert_eq!(dmp_file("reach", None, &cfg), Ok(want));
        let e = dmp_file("nope", None, &cfg).unwrap_err();
        assert!(e.starts_with("no library entry 'nope' in "), "{e}");
        let e = dmp_file("bad name", None, &cfg).unwrap_err();
        assert!(e.contains("library entry name 'bad name'"), "{e}");
        lib.save_demonstration(&motion::library::Demonstration {
            name: "demo".into(),
            dims: 7,
            rows: vec![0.0; 70],
            mark_row: None,
            created_at: "2026-01-01T00:00:00Z".into(),
            source: "test".into(),
        })
        .unwrap();
        let e = dmp_file("demo", None, &cfg).unwrap_err();
        assert!(e.contains("is a demonstration, not a dmp"), "{e}");
        // A path or a .json name is a file, as before.
        assert!(names_a_file("config/dmp/reach7.json") && names_a_file("x.json"));
        assert!(!names_a_file("reach7"));
        let e = dmp_file("reach.json", None, &cfg).unwrap_err();
        assert!(e.starts_with("dmp file '"), "{e}");
        // A library entry with a wrong joint count is refused like a file.
        let one = motion::file::parse_file(
            include_str!("../../config/dmp/paper2.json"),
            "paper2.json",
            None,
        )
        .unwrap();
        lib.save_dmp("one-joint", &one).unwrap();
        let e = dmp_file("one-joint", None, &cfg).unwrap_err();
        assert!(e.contains("1 joints, expected 7"), "{e}");
    }

    #[test]
    fn a_demo_start_names_the_dmp_that_ran_as_the_corrected_dmps_parent() {
        let (_lib_dir, cfg, lib, reach) = cell_with_library();
        lib.save_dmp("place", &reach).unwrap();
        let ran = lib.dmp_path("place").display().to_string();
        let job = |args: &str, ran: Option<&str>| {
            let words: Vec<&str> = args.split_whitespace().collect();
            FileJob::Demo {
                spec: Box::new(robot_io::lead::DemoSpec::parse(&words).unwrap()),
                text: args.to_string(),
                ran: ran.map(str::to_string),
            }
            .run(&cfg)
        };
        let op = "fix --operator --target 0,0,0,-1.5,0,1.5,0.7";
        // The entry that ran last becomes the parent robot-io is told of.
        match job(op, Some(&ran)) {
            Request::DemoStart { name, text, hand } => {
                assert_eq!(name, "fix");
                assert_eq!(text, format!("{op} --parent place"));
                assert!(
                    hand.contains("the corrected DMP 'fix-dmp' (parent place, lambda 1)"),
                    "{hand}"
                );
            }
            r => panic!("{r:?}"),
        }
        // A file outside the library, or no run: no parent; a given one wins.
        for ran in [None, Some("/elsewhere/place/dmp.json")] {
            match job(op, ran) {
                Request::DemoStart { text, hand, .. } => {
                    assert_eq!(text, op);
                    assert!(hand.contains("(parent not known"), "{hand}");
                }
                r => panic!("{r:?}"),
            }
        }
        let given = format!("{op} --parent place");
        match job(&given, Some("/elsewhere/x/dmp.json")) {
            Request::DemoStart { text, .. } => assert_eq!(text, given),
            r => panic!("{r:?}"),
        }
        match job(&format!("{op} --no-correct"), Some(&ran)) {
            Request::DemoStart { text, hand, .. } => {
                assert_eq!(text, format!("{op} --no-correct"));
                assert!(!hand.contains("corrected"), "{hand}");
            }
            r => panic!("{r:?}"),
        }
        // A parent that is not a DMP of the library, and names taken.
        let refused = |r: Request, why: &str| match r {
            Request::Refused(e) => assert!(e.contains(why), "{e}"),
            r => panic!("{r:?}"),
        };
        refused(
            job(&format!("{op} --parent nope"), None),
            "--parent nope: no library entry 'nope'",
        );
        lib.save_dmp("fix-dmp", &reach).unwrap();
        refused(
            job(op, None),
            "already has an entry 'fix-dmp' (it would be the corrected DMP",
        );
        match job(&format!("{op} --dmp fix2"), None) {
            Request::DemoStart { hand, .. } => assert!(hand.contains("'fix2'"), "{hand}"),
            r => panic!("{r:?}"),
        }
        lib.save_dmp("fix-run", &reach).unwrap();
        refused(
            job(&format!("{op} --dmp fix2"), None),
            "already has an entry 'fix-run'",
        );
        assert!(matches!(
            job(&format!("{op} --no-correct"), None),
            Request::DemoStart { .. }
        ));
    }

    #[test]
    fn a_primitive_whose_path_robot_io_would_refuse_from_where_the_arm_is_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = CellConfig::parse(include_str!("../../config/cell.toml"), "cell.toml").unwrap();
        // A reach of joint 0 from 0 to 1 rad in 2 s, the others still.
        let rows: Vec<f64> = (0..=500)
            .flat_map(|k| {
                let s = k as f64 / 500.0;
                let y = 10.0 * s.powi(3) - 15.0 * s.powi(4) + 6.0 * s.powi(5);
                [y, 0.0, 0.0, -1.5, 0.0, 1.5, 0.7]
            })
            .collect();
        let dmp =
            motion::dmp::Dmp::fit(&rows, 7, 0.004, motion::dmp::DmpParams::default()).unwrap();
        let file = dir.path().join("reach.json");
        let doc =
            motion::file::DmpFile::from_dmp(&dmp, "reach", "test", "2026-01-01T00:00:00Z", None);
        std::fs::write(&file, doc.to_json(&file).unwrap()).unwrap();
        let f = file.to_str().unwrap();
        let at = |j0: f64| {
            let mut q = [0.0; shared_types::MAX_JOINTS];
            q[..7].copy_from_slice(&[j0, 0.0, 0.0, -1.5, 0.0, 1.5, 0.7]);
            q
        };
        // From its start, from near it, and with no position known: taken.
        for q in [Some(at(0.0)), Some(at(0.005)), Some(at(-0.5)), None] {
            assert!(dmp_file(f, q.as_ref(), &cfg).is_ok(), "{q:?}");
        }
        // From joint 0 near its upper limit (2.9 rad) the generator starts
        // the primitive there: the reach back down starts moving up, towards
        // the limit, faster than the arm can stop.
        let e = dmp_file(f, Some(&at(2.85)), &cfg).unwrap_err();
        assert!(
            e.contains("its path would be refused by robot-io: at t = ")
                && e.contains("joint 0")
                && e.contains("its limit 2.9 rad")
                && e.contains("take the arm nearer the DMP's start ([0.000, 0.000, 0.000, -1.500"),
            "{e}"
        );
    }

    #[test]
    fn a_recording_needs_a_directory_and_a_name_no_file_has() {
        let base = include_str!("../../config/cell.toml");
        let cfg = CellConfig::parse(base, "cell.toml").unwrap();
        let e = record_check(Some("r1"), &cfg).unwrap_err();
        assert!(e.contains("no [logger] directory"), "{e}");
        let dir = tempfile::tempdir().unwrap();
        let text = base.replace(
            "[logger]\n",
            &format!("[logger]\ndirectory = \"{}\"\n", dir.path().display()),
        );
        let mut cfg = CellConfig::parse(&text, "cell.toml").unwrap();
        cfg.cell.instance = "rc".into();
        let (name, file) = record_check(Some("r1"), &cfg).unwrap();
        assert_eq!(name, "r1");
        assert_eq!(file, dir.path().join("r1.mcap").display().to_string());
        // A finished file or one being written: never replaced.
        std::fs::write(dir.path().join("r1.mcap"), b"x").unwrap();
        std::fs::write(dir.path().join("r2.mcap.part"), b"x").unwrap();
        for n in ["r1", "r2"] {
            let e = record_check(Some(n), &cfg).unwrap_err();
            assert!(
                e.contains("exists: a recording never replaces a file"),
                "{e}"
            );
        }
        let e = record_check(Some("a/b"), &cfg).unwrap_err();
        assert!(e.contains("has '/'"), "{e}");
        // Without a name: the instance and the time, made unique.
        let (a, _) = record_check(None, &cfg).unwrap();
        assert!(a.starts_with("rc-20") && a.ends_with('Z'), "{a}");
        assert_eq!(shared_types::Recording::check_name(&a), Ok(()));
        std::fs::write(dir.path().join(format!("{a}.mcap")), b"x").unwrap();
        let (b, _) = record_check(None, &cfg).unwrap();
        assert!(b == format!("{a}-2") || b > a, "{a} then {b}");
    }

    #[test]
    fn a_dmp_goal_outside_the_position_limits_is_refused_naming_joint_value_and_range() {
        let cfg = CellConfig::parse(include_str!("../../config/cell.toml"), "cell.toml").unwrap();
        let mut goal = [0.4, -0.2, -0.3, -1.4, 0.25, 1.0, 0.9];
        assert_eq!(goal_within_limits(&goal, &cfg), Ok(()));
        goal[5] = 3.1;
        assert_eq!(
            goal_within_limits(&goal, &cfg),
            Err("goal[5] = 3.1 rad is outside the joint's position limits [-2.9, 2.9] (robot.position_min, robot.position_max)".into())
        );
    }
}
