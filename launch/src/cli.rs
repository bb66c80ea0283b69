//! The command line: clap's definitions of every `snapcell` command.

use std::path::PathBuf;
use std::time::Duration;

use clap::{Args, Parser, Subcommand};
use runtime::config::Role;

/// `snapcell`: run, inspect and command a cell.
#[derive(Parser)]
#[command(
    name = "snapcell",
    version,
    about = "A runtime for robot assembly cells"
)]
pub struct Cli {
    /// The command.
    #[command(subcommand)]
    pub command: Cmd,
}

/// The commands.
#[derive(Subcommand)]
pub enum Cmd {
    /// Start the cell and supervise it until Ctrl-C, `snapcell ctl stop` or --duration.
    ///
    /// Exit status: 0 after a stop, 2 for a bad config or usage, 3 when a
    /// critical process failed for good (the cell ended in safe stop), 1
    /// for any other failure.
    Up(UpArgs),
    /// Run the cell's cores in one process, faster than real time, deterministic for a seed.
    ///
    /// `snapcell sim paper2 ...` runs Paper II's scenario; `snapcell sim --config cell.toml`
    /// runs any cell config (its dmp tasks, conditions and perturbations).
    Sim(SimArgs),
    /// Measure the 250 Hz path on this machine against the raw iceoryx2 hop
    /// and the same cores in one process; report JSON and a latency plot.
    Bench(BenchArgs),
    /// (internal) The echo side of the raw-hop baseline.
    #[command(hide = true)]
    BenchPong {
        /// Service name prefix.
        #[arg(long)]
        service: String,
        /// Busy-poll instead of waiting on events.
        #[arg(long)]
        busy: bool,
        /// Echo the wait's stamps (the bench's `--hop-trace`).
        #[arg(long)]
        hop_trace: bool,
    },
    /// (internal) The echo side of the bench's event wake-up limit.
    #[command(hide = true)]
    BenchWakePong {
        /// The inherited socket's descriptor.
        #[arg(long)]
        fd: i32,
    },
    /// The DMP library (Paper I): fit a DMP to a demonstration, roll one
    /// out, list, show and remove entries, form one from a recorded run.
    ///
    /// Exit status: 0 on success, 2 for a bad input (the file, row and
    /// column named) or a name that exists (nothing stored), 1 for any other
    /// failure.
    Dmp {
        /// What to do.
        #[command(subcommand)]
        cmd: DmpCmd,
    },
    /// Train a snap-fit detector (Paper III's RNN) and write its model file.
    ///
    /// Trains on recorded presses (--data, CSV) or on synthetic ones. Without
    /// --window, the paper's search chooses n_pre and n_post.
    Train(TrainArgs),
    /// Training data from recordings: `dataset from-mcap REC.mcap --out
    /// presses.csv` cuts the presses of a recording into the CSV `snapcell
    /// train --data` reads.
    ///
    /// Exit status: 0 on success, 2 for a bad input (the file and the row
    /// or seq named; nothing written), 1 for any other failure.
    Dataset {
        /// What to do.
        #[command(subcommand)]
        cmd: DatasetCmd,
    },
    /// Label the snaps of a recording's presses in the terminal and write
    /// the labels file `dataset from-mcap --labels` reads.
    ///
    /// One press at a time: its joint torques with a cursor; mark the
    /// snap's peak (Space) or no snap (n). After --suggest-after labels by
    /// hand the model suggests the rest (a accepts, r rejects). The labels
    /// file is written atomically at every change and loaded again to go
    /// on. Exit status: 0, 2 for a bad input (the file and where named), 1
    /// for no terminal or a labels file that could not be written.
    Label(LabelArgs),
    /// Validate a config and print the start order (without CONFIG: the built-in default cell).
    ///
    /// With --host: report what this machine gives the config's 250 Hz path
    /// (PREEMPT_RT, CPU isolation, IRQs, governor, RemoveIPC, limits,
    /// capabilities, SMT, virtualisation), one OK / MISSING / UNKNOWN line
    /// each; exit 1 when a required item is not OK (docs/tuning.md).
    Check {
        /// The cell config; without it, the built-in default cell.
        config: Option<PathBuf>,
        /// Check the host instead of the config's files.
        #[arg(long)]
        host: bool,
    },
    /// The built-in configs.
    Config {
        /// What to print.
        #[command(subcommand)]
        what: ConfigCmd,
    },
    /// The terminal console of a running cell: processes, the 250 Hz path,
    /// the snap-fit detector, and a command line (q quits).
    Console {
        /// Instance name.
        #[arg(long, default_value = "default")]
        instance: String,
    },
    /// Show the processes of a running cell.
    Status {
        /// Instance name.
        #[arg(long, default_value = "default")]
        instance: String,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Hot-swap the classifier of a running cell onto a new model file;
    /// returns when the new generation has taken over (or the swap failed).
    Swap {
        /// Instance name.
        #[arg(long, default_value = "default")]
        instance: String,
        /// The model file (from `snapcell train`).
        model: PathBuf,
        /// How long to wait for the new generation to take over (the cell
        /// itself gives up after its `ready_timeout_ms` and says so sooner).
        #[arg(long, default_value = "60s", value_parser = parse_duration)]
        timeout: Duration,
    },
    /// Send a command to a running cell (`status`, `stop`, `perturb`, `dmp
    /// run FILE`, `swap classifier MODEL`, `restart NAME`, `demo ...`,
    /// `record start [NAME]`, `record stop`).
    Ctl {
        /// Instance name.
        #[arg(long, default_value = "default")]
        instance: String,
        /// The command and its arguments (a negative number is an
        /// argument too: `perturb move -0.5 1 3`; so is an option of the
        /// command: `demo start d1 --hand h.csv`).
        #[arg(
            required = true,
            num_args = 1..,
            allow_hyphen_values = true,
            trailing_var_arg = true
        )]
        words: Vec<String>,
    },
    /// A simulated ABB robot controller speaking EGM (joint mode) on UDP:
    /// an `EgmRobot` to --sensor every 4 ms, following the answers through
    /// its servo model, with an EGM communication timeout and scheduled
    /// faults (architecture note §35).
    ///
    /// Exit status: 0 after --duration, 2 for a bad argument or fault
    /// spec, 1 when a socket fails.
    EgmRobot(EgmRobotArgs),
    /// (internal) Run the built-in program of ROLE in this process; the
    /// launcher starts a process whose config section names no `binary` so.
    /// Every argument after ROLE is the program's, `--help` too.
    #[command(hide = true, disable_help_flag = true)]
    Process {
        /// The role whose program runs.
        #[arg(value_parser = built_in_role)]
        role: Role,
        /// The program's own arguments (`--name NAME`, `--config FILE`, `--instance NAME`).
        #[arg(trailing_var_arg = true, allow_hyphen_values = true)]
        args: Vec<String>,
    },
}

/// `snapcell up`.
#[derive(Args)]
pub struct UpArgs {
    /// The cell config; without it, the built-in default cell (`snapcell config default`).
    pub config: Option<PathBuf>,
    /// Instance name (overrides cell.instance): separates cells on one machine.
    #[arg(long)]
    pub instance: Option<String>,
    /// Accepted for scripts and ignored: the launcher never opens a terminal
    /// UI, with or without it; it logs to stderr. The UI is `snapcell console`,
    /// run beside a running cell.
    #[arg(long)]
    pub headless: bool,
    /// Stop after this long, e.g. 10s, 500ms, 2m.
    #[arg(long, value_parser = parse_duration)]
    pub duration: Option<Duration>,
    /// Write a JSON report of the run here.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// `snapcell sim`.
#[derive(Args)]
pub struct SimArgs {
    /// Built-in scenario: `paper2`.
    pub scenario: Option<String>,
    /// A cell config to simulate instead of a built-in scenario.
    #[arg(long, conflicts_with = "scenario")]
    pub config: Option<PathBuf>,
    /// paper2: control law, `twodof` or `baseline`.
    #[arg(long, default_value = "twodof")]
    pub controller: String,
    /// paper2: `none`, `stop` (the arm is held 2–3 s) or `move` (pushed at 0.15 m/s).
    #[arg(long, default_value = "none")]
    pub perturbation: String,
    /// paper2: realistic conditions (1 mm noise, 1 mm slow error, 1 mm/s velocity noise, 12 ms delay).
    #[arg(long)]
    pub noise: bool,
    /// paper2: measurement delay in samples of 4 ms (overrides the default of the conditions).
    #[arg(long)]
    pub delay_samples: Option<u32>,
    /// paper2: seed of the arm's noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Cycles to simulate (paper2: 2N = 2100).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Joint to record.
    #[arg(long, default_value_t = 0)]
    pub joint: usize,
    /// CSV of every cycle: t, y_a, y_c, y_u, ydd_r, ydd_c, ydd_u, e, tau_a, y_m.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// JSON summary: peak |ydd_r|, final |y_a - g|, diverged, max tau_a/tau.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// SVG of the paper's two-panel figure (positions; accelerations).
    #[arg(long)]
    pub plot: Option<PathBuf>,
}

/// `snapcell bench`.
#[derive(Args)]
pub struct BenchArgs {
    /// The cell config to measure; without it, the built-in default cell.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Duration of each load's run, e.g. 30s.
    #[arg(long, default_value = "30s", value_parser = parse_duration)]
    pub duration: Duration,
    /// Load(s), comma-separated: none, cpu, classifier-stall, logger-heavy, or all.
    #[arg(long, default_value = "none")]
    pub load: String,
    /// Busy-poll instead of sleeping on events (a whole core per process).
    #[arg(long)]
    pub busy_poll: bool,
    /// Pin the path processes to the last CPU, the others to the rest.
    #[arg(long)]
    pub pin: bool,
    /// Cut the first hop (robot-io -> dmp) and the raw iceoryx2 hop into
    /// their segments with stamps inside the cycles (`cell.hop_trace`):
    /// each run's `hop_segments_us`, the raw hop's `segments`.
    #[arg(long)]
    pub hop_trace: bool,
    /// For a config on the EGM backend: `simulated` (the bench starts
    /// `snapcell egm-robot` beside the path for each run) or `external`
    /// (a real controller, or one you run: the bench starts none).
    #[arg(long, default_value = "simulated")]
    pub robot: String,
    /// Write the report here.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Write the latency histogram (SVG) here.
    #[arg(long)]
    pub plot: Option<PathBuf>,
    /// A soak instead of the latency runs: the cell for this long (e.g. 1h)
    /// with the classifier killed and stopped in turn, the logger
    /// recording and a console attaching and leaving; reports misses,
    /// restarts and each process's memory growth.
    #[arg(long, value_parser = parse_duration, conflicts_with_all = ["load", "plot", "busy_poll", "pin"])]
    pub soak: Option<Duration>,
    /// During a soak, a fault every this long.
    #[arg(long, default_value = "3m", value_parser = parse_duration, requires = "soak")]
    pub fault_every: Duration,
}

/// `snapcell egm-robot`.
#[derive(Args)]
pub struct EgmRobotArgs {
    /// Where the cell PC (the EGM sensor) listens, e.g. 127.0.0.1:6510.
    #[arg(long)]
    pub sensor: std::net::SocketAddr,
    /// The controller's own address (port 0: any free port).
    #[arg(long, default_value = "0.0.0.0:0")]
    pub bind: std::net::SocketAddr,
    /// Where the `foreign` fault's copies come from (default: --bind's
    /// address, another port; e.g. 127.0.0.2:0 to play another host on
    /// loopback).
    #[arg(long)]
    pub foreign_bind: Option<std::net::SocketAddr>,
    /// Joints: up to 6 robot joints, a 7th as external joint 1.
    #[arg(long, default_value_t = 7, value_parser = clap::value_parser!(u8).range(1..=7))]
    pub joints: u8,
    /// Fault schedule, e.g. 'drop@#500+3, dup@2s, reorder@#800..#804,
    /// corrupt@#900, delay=10ms@3s+20ms, motors-off@4s..5s, foreign@#1000,
    /// deaf@6s+1.5s, restart@8s, hold@motion+2s..3s' (hold: the arm is held
    /// still, motors on and EGM running, as by a co-worker; a window
    /// 'motion+T..T' counts from the motion's start, the first answer with
    /// a speed reference; the syntax: architecture note §35).
    #[arg(long, default_value = "")]
    pub faults: String,
    /// A TOML file whose `faults` key (a spec or an array of specs) adds to --faults.
    #[arg(long, value_name = "FILE")]
    pub faults_file: Option<PathBuf>,
    /// Seed of the measurement noise and of the faults' probabilities.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Stop after this long (e.g. 30s); without it, until Ctrl-C.
    #[arg(long, value_parser = parse_duration)]
    pub duration: Option<Duration>,
    /// EGM communication timeout: no answer for this long ends the EGM motion.
    #[arg(long, default_value = "1s", value_parser = parse_duration)]
    pub comm_timeout: Duration,
    /// Servo model: transport delay in cycles of 4 ms (0..=32).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u32).range(0..=32))]
    pub servo_delay: u32,
    /// Servo model: time constant of the first-order lag.
    #[arg(long, default_value = "20ms", value_parser = parse_duration)]
    pub servo_lag: Duration,
    /// Measurement noise on the feedback (sigma, degrees).
    #[arg(long, default_value_t = 0.0)]
    pub noise: f64,
    /// Start position, one value per joint in degrees (e.g. 0,-30,0,60,0,45,0;
    /// a list that starts negative as --start=-10,30); default all 0.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub start: Vec<f64>,
}

/// `snapcell dataset ...`.
#[derive(Subcommand)]
pub enum DatasetCmd {
    /// Cut the presses of an MCAP recording into training presses: one
    /// episode per /press_result, from its start_seq to its stop_seq and
    /// --tail states more, the joint torques of /joint_state; the snap
    /// labelled from the recording's /snap_truth (the simulator's ground
    /// truth) or from --labels (which win where both are).
    FromMcap(FromMcapArgs),
}

/// `snapcell dataset from-mcap`.
#[derive(Args)]
pub struct FromMcapArgs {
    /// The recording (.mcap, or a .mcap.part a killed logger left).
    pub recording: PathBuf,
    /// Labels file (`# snapcell labels v1`: press,start_seq,end_seq,snap_seq).
    #[arg(long)]
    pub labels: Option<PathBuf>,
    /// The presses CSV to write (atomically; `snapcell train --data` reads it).
    #[arg(long)]
    pub out: PathBuf,
    /// Joint states after a press's stop_seq that its episode keeps (the
    /// detector's n_post after a snap that stopped it).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(0..=100_000))]
    pub tail: u32,
}

/// `snapcell label`.
#[derive(Args)]
pub struct LabelArgs {
    /// The recording (.mcap, or a .mcap.part a killed logger left).
    pub recording: PathBuf,
    /// The labels file (`# snapcell labels v1`), written atomically at every
    /// change; an existing one is loaded to go on labelling. Default:
    /// NAME.labels.csv beside the recording NAME.mcap.
    #[arg(long, value_name = "FILE")]
    pub labels: Option<PathBuf>,
    /// The model whose suggestions to show (a `snapcell train` model file).
    /// Default: the --config's `[classifier] model`.
    #[arg(long, value_name = "MODEL_TOML")]
    pub model: Option<PathBuf>,
    /// The cell config whose `[classifier] model` suggests (without
    /// --model). Default: the built-in default cell, which names none.
    #[arg(long, value_name = "CELL_TOML")]
    pub config: Option<PathBuf>,
    /// Labels by hand (loaded ones count) before the first suggestion.
    #[arg(long, default_value_t = 3, value_name = "N")]
    pub suggest_after: usize,
    /// No suggestions.
    #[arg(long)]
    pub no_suggest: bool,
    /// Joint states after a press's stop_seq that its episode keeps (as
    /// `dataset from-mcap --tail`).
    #[arg(long, default_value_t = 50, value_parser = clap::value_parser!(u32).range(0..=100_000))]
    pub tail: u32,
    /// Write the session's summary (counts, time and keys per press, the
    /// agreement with the ground truth) as JSON here on exit.
    #[arg(long, value_name = "FILE")]
    pub summary: Option<PathBuf>,
}

/// `snapcell train`.
#[derive(Args)]
pub struct TrainArgs {
    /// Write the model file here (atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Recorded presses: CSV '# snapcell presses v1', header episode,snap,tau0,...
    #[arg(long)]
    pub data: Option<PathBuf>,
    /// Synthetic presses that snap (without --data).
    #[arg(long, default_value_t = 200)]
    pub snaps: usize,
    /// Synthetic presses that touch and never snap (hard negatives).
    #[arg(long, default_value_t = 40)]
    pub touches: usize,
    /// Joints of the synthetic arm (6 or 7).
    #[arg(long, default_value_t = 7)]
    pub joints: usize,
    /// Seed of the synthetic presses and of the initial weights.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The window as N_PRE,N_POST (e.g. 5,3); without it, the paper's search.
    #[arg(long)]
    pub window: Option<String>,
    /// Epochs of Adam per model.
    #[arg(long, default_value_t = 250)]
    pub epochs: usize,
    /// Sample rate of the --data presses (Hz); the model fits only a cell at this rate.
    #[arg(long, default_value_t = 250)]
    pub rate_hz: u32,
    /// Write the presses trained on as CSV (the --data format) here.
    #[arg(long)]
    pub export: Option<PathBuf>,
    /// Write a JSON report (every model tried, live result) here.
    #[arg(long)]
    pub report: Option<PathBuf>,
}

/// Where the DMP library is (every `snapcell dmp` command).
#[derive(Args, Clone, Debug)]
pub struct LibraryArgs {
    /// The library directory. Without it: $SNAPCELL_LIBRARY, else the
    /// --config's `library.dir`, else $XDG_DATA_HOME/snapcell/library, else
    /// ~/.local/share/snapcell/library.
    #[arg(long, value_name = "DIR")]
    pub library: Option<PathBuf>,
    /// A cell config whose `library.dir` to use (after --library and
    /// $SNAPCELL_LIBRARY).
    #[arg(long, value_name = "CELL_TOML")]
    pub config: Option<PathBuf>,
}

/// `snapcell dmp ...`.
#[derive(Subcommand)]
pub enum DmpCmd {
    /// Fit a DMP to a demonstration and store it in the library as NAME.
    ///
    /// --demo is a trajectory CSV (a header of column names, one row per
    /// 4 ms sample, 1 to 7 columns, at least 3 rows), or the name of a
    /// demonstration in the library (a value without '/' that does not end
    /// in .csv), which the DMP then names in its history.
    Fit(FitArgs),
    /// Roll a library DMP out and write the trajectory as CSV (columns q0..).
    Rollout(RolloutArgs),
    /// List the library's entries.
    List {
        /// The library.
        #[command(flatten)]
        lib: LibraryArgs,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Show an entry: a DMP's parameters and history (parent chain,
    /// demonstrations, lambda, M, created_at, description), or a
    /// demonstration's.
    Show {
        /// The entry.
        name: String,
        /// The library.
        #[command(flatten)]
        lib: LibraryArgs,
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
    /// Remove an entry. A DMP that names it as parent keeps the name; `show`
    /// then says the parent is gone.
    Rm {
        /// The entry.
        name: String,
        /// The library.
        #[command(flatten)]
        lib: LibraryArgs,
    },
    /// Form a DMP from the trajectory the arm actually took in a recorded
    /// run (Paper II's second scenario: a co-worker's modification becomes
    /// the new default) and store it as NAME.
    ///
    /// RUN is an MCAP recording of the logger (the measured joint positions
    /// `q` of /joint_state while the arm ran) or a CSV of `snapcell sim
    /// --out` (its `y_a` column, the arm's true position).
    FromRun(FromRunArgs),
    /// Correct the last part of a DMP's trajectory by a demonstration
    /// (Paper I): keep the deficient trajectory up to the sample nearest to
    /// where the corrective part starts (M), smooth it into that part
    /// (min ‖y_dr − y_m‖ + λ‖Δ²y_m‖ with the end point and direction of
    /// the corrective part), append the corrective part, write the result
    /// and, with --name, store the DMP fitted to it.
    ///
    /// --deficient and --corrective are trajectory CSVs (the same columns)
    /// or names of demonstrations in the library.
    Correct(CorrectArgs),
}

/// `snapcell dmp correct`.
#[derive(Args)]
pub struct CorrectArgs {
    /// The deficient trajectory y_d (the DMP's run): CSV or demonstration name.
    #[arg(long)]
    pub deficient: String,
    /// The corrective demonstration: CSV or demonstration name.
    #[arg(long)]
    pub corrective: String,
    /// The row of the corrective demonstration where the retained
    /// corrective part y_cr starts (the mark); default: the demonstration's
    /// own mark when it is a library entry.
    #[arg(long)]
    pub split: Option<usize>,
    /// λ, the weight of the smoothness term.
    #[arg(long, default_value_t = correction::DEFAULT_LAMBDA)]
    pub lambda: f64,
    /// Keep this many deficient rows instead of the automatic M.
    #[arg(long, value_name = "M")]
    pub retain_until: Option<usize>,
    /// The solver: auto (the fast path, clarabel if it fails its checks),
    /// fast or clarabel.
    #[arg(long, default_value = "auto", value_parser = ["auto", "fast", "clarabel"])]
    pub solver: String,
    /// Where to write y_m followed by y_cr (CSV, the same columns).
    #[arg(long)]
    pub out: PathBuf,
    /// Where to write the report (JSON).
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Store the DMP fitted to the result under this name.
    #[arg(long)]
    pub name: Option<String>,
    /// The DMP that made the deficient trajectory (the new one's parent).
    #[arg(long)]
    pub parent: Option<String>,
    /// Free text stored with the DMP.
    #[arg(long)]
    pub description: Option<String>,
    /// The library.
    #[command(flatten)]
    pub lib: LibraryArgs,
}

/// `snapcell dmp fit`.
#[derive(Args)]
pub struct FitArgs {
    /// The demonstration: a trajectory CSV or a library demonstration's name.
    #[arg(long)]
    pub demo: String,
    /// The new entry's name ([A-Za-z0-9._-], at most 64, not starting with
    /// '.' or '-', not ending in .json); an existing name is refused.
    #[arg(long)]
    pub name: String,
    /// Free text stored with it (default: where it came from).
    #[arg(long)]
    pub description: Option<String>,
    /// Basis functions per joint.
    #[arg(long, default_value_t = 15, value_parser = clap::value_parser!(u16).range(2..=50))]
    pub basis: u16,
    /// The library.
    #[command(flatten)]
    pub lib: LibraryArgs,
}

/// `snapcell dmp rollout`.
#[derive(Args)]
pub struct RolloutArgs {
    /// The DMP.
    pub name: String,
    /// The trajectory CSV to write (atomically).
    #[arg(long)]
    pub out: PathBuf,
    /// Samples of 4 ms (default: the length of the demonstration it was
    /// fitted to, 3 tau / 4 ms).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..=10_000_000))]
    pub steps: Option<u32>,
    /// The library.
    #[command(flatten)]
    pub lib: LibraryArgs,
}

/// `snapcell dmp from-run`.
#[derive(Args)]
pub struct FromRunArgs {
    /// The recording (.mcap, or a .mcap.part a killed logger left) or sim CSV.
    pub run: PathBuf,
    /// The new entry's name (an existing name is refused).
    #[arg(long)]
    pub name: String,
    /// Start of the part to take, s of the run (the arm's time; a sim CSV's t).
    #[arg(long, value_name = "S")]
    pub from: Option<f64>,
    /// End of the part to take, s of the run.
    #[arg(long, value_name = "S")]
    pub to: Option<f64>,
    /// The DMP that ran (the new one's parent), when the recording does not
    /// say (it says for a config task that is a library entry).
    #[arg(long)]
    pub parent: Option<String>,
    /// Free text stored with it (default: where it came from).
    #[arg(long)]
    pub description: Option<String>,
    /// Basis functions per joint.
    #[arg(long, default_value_t = 15, value_parser = clap::value_parser!(u16).range(2..=50))]
    pub basis: u16,
    /// The library.
    #[command(flatten)]
    pub lib: LibraryArgs,
}

/// `snapcell config ...`.
#[derive(Subcommand)]
pub enum ConfigCmd {
    /// Print the built-in default cell's config (config/cell.toml), to start one's own from.
    Default,
}

/// Parses the ROLE of `snapcell process`: a role with a built-in program.
fn built_in_role(s: &str) -> Result<Role, String> {
    Role::built_in(s).ok_or_else(|| {
        let names: Vec<&str> = Role::BUILT_IN.iter().map(|r| r.as_str()).collect();
        format!(
            "'{s}' has no built-in program; one of: {}",
            names.join(", ")
        )
    })
}

/// Parses a duration: a number and a unit (ms, s, m or min, h; none is s).
pub fn parse_duration(s: &str) -> Result<Duration, String> {
    let s = s.trim();
    let split = s
        .find(|c: char| !(c.is_ascii_digit() || c == '.'))
        .unwrap_or(s.len());
    let (num, unit) = s.split_at(split);
    let v: f64 = num
        .parse()
        .map_err(|_| format!("'{s}' is not a duration (e.g. 10s, 500ms, 2m)"))?;
    let secs = match unit {
        "ms" => v / 1000.0,
        "s" | "" => v,
        "m" | "min" => v * 60.0,
        "h" => v * 3600.0,
        _ => return Err(format!("'{s}': unknown unit '{unit}' (use ms, s, m or h)")),
    };
    if !(secs.is_finite() && secs > 0.0) {
        return Err(format!("'{s}' must be a positive duration"));
    }
    Ok(Duration::from_secs_f64(secs))
}
