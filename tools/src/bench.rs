//! `snapcell bench`: the latency of the 250 Hz path on this machine,
//! honestly measured, against two baselines measured in the same run: the
//! raw iceoryx2 hop with the same wake-up, and the same three cores called
//! in one process. For a config on the EGM backend, also the robot link's
//! answer latency per load, against the EGM codec in one process
//! ([`crate::egm_bench`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use controller::Tracker;
use dmp_process::generator::{Generator, Mode};
use robot_io::core::RobotCore;
use runtime::clock::{monotonic_ns, sleep_until_ns};
use runtime::config::{CellConfig, Role};
use runtime::stats::Histogram;
use serde::{Deserialize, Serialize};
use shared_types::CellMode;

use crate::egm_bench::{self, RobotSource, SimController};
use crate::limit;
use crate::raw_hop;
use supervisor::report::{HopSegmentsUs, PercentilesUs, RobotLinkReport, RunReport};
use supervisor::{Supervisor, UpOptions};

/// A load put on the machine while the path is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Load {
    /// Nothing else.
    None,
    /// Two busy threads at normal priority: every core saturated.
    Cpu,
    /// The classifier stopped (SIGSTOP) for 2 s of every 3 s.
    ClassifierStall,
    /// The logger records every topic to CSV files, synced to disk 10 times a second.
    LoggerHeavy,
}

impl Load {
    /// Parses a load name.
    pub fn parse(s: &str) -> Result<Vec<Load>, String> {
        if s == "all" {
            return Ok(vec![
                Load::None,
                Load::Cpu,
                Load::ClassifierStall,
                Load::LoggerHeavy,
            ]);
        }
        s.split(',')
            .map(|w| match w.trim() {
                "none" => Ok(Load::None),
                "cpu" => Ok(Load::Cpu),
                "classifier-stall" => Ok(Load::ClassifierStall),
                "logger-heavy" => Ok(Load::LoggerHeavy),
                other => Err(format!(
                    "unknown load '{other}'; known: none, cpu, classifier-stall, logger-heavy, all"
                )),
            })
            .collect()
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Load::None => "none",
            Load::Cpu => "cpu",
            Load::ClassifierStall => "classifier-stall",
            Load::LoggerHeavy => "logger-heavy",
        }
    }
}

/// Options of a benchmark.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// The cell config to measure, loaded (from a file or the built-in default).
    pub config: CellConfig,
    /// What names the config in messages (a file, or the built-in default's
    /// name); its folder locates binaries given as relative paths.
    pub config_name: PathBuf,
    /// Duration of each load's run.
    pub duration: Duration,
    /// Loads, one run each, in order.
    pub loads: Vec<Load>,
    /// Busy-poll instead of sleeping on events.
    pub busy_poll: bool,
    /// Pin the path processes to the last CPU and the rest to the others.
    pub pin: bool,
    /// Cut the first hop and the raw hop into their segments
    /// (`cell.hop_trace`, [`raw_hop::RawHopOptions::hop_trace`]).
    pub hop_trace: bool,
    /// For an EGM config: who plays the robot (ignored for the simulated arm).
    pub robot: RobotSource,
    /// The executable whose `egm-robot` subcommand is the simulated
    /// controller; `None`: this one (`std::env::current_exe()`).
    pub egm_robot_exe: Option<PathBuf>,
}

/// One load's run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct LoadRun {
    /// The load.
    pub load: Load,
    /// The cell's report of the run (cycles, misses, jitter, hops, CPU, scheduling).
    pub report: RunReport,
    /// Change of the end-to-end p99 against the `none` run of the same bench (%).
    pub p99_change_percent: Option<f64>,
    /// End-to-end latency histogram: (bucket start µs, count).
    pub histogram_us: Vec<(f64, u64)>,
    /// For an EGM config: the robot of the run (the link's figures are the
    /// report's `robot_link`).
    #[serde(default)]
    pub egm_robot: Option<EgmRobotRun>,
    /// Each hop of the run against the limit (the cross-process event
    /// wake-up) and the raw iceoryx2 hop: robot-io→dmp, dmp→controller,
    /// controller→robot-io.
    #[serde(default)]
    pub hop_excess: Vec<HopExcess>,
}

/// One hop of the cell against the limit and the raw iceoryx2 hop.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct HopExcess {
    /// Which hop ("robot-io->dmp", ...).
    pub hop: String,
    /// The hop's p50 (µs).
    pub p50_us: f64,
    /// The hop's p99 (µs).
    pub p99_us: f64,
    /// Its p50 minus the event wake-up limit's one-way p50 (µs): what the
    /// sample path and the process's own work add to the kernel's wake-up.
    pub excess_p50_us: f64,
    /// Its p99 minus the limit's one-way p99 (µs).
    pub excess_p99_us: f64,
    /// Its p50 over the raw iceoryx2 hop's one-way p50.
    pub over_raw_p50: f64,
}

/// The limit rows: what the kernel does at best with the path's
/// scheduling, measured in the same bench run as the raw hop
/// ([`crate::limit`]).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Limit {
    /// The scheduling they ran with (robot-io's, as granted; the same as
    /// `baseline_scheduling`).
    pub scheduling: String,
    /// A bare timer loop at the path's period (`clock_nanosleep`
    /// TIMER_ABSTIME): how late each wake-up is, as `cyclictest` measures.
    pub timer_wake_us: PercentilesUs,
    /// What the event wake-up goes over.
    pub event_primitive: String,
    /// A cross-process wake-up without iceoryx2's sample path, one way:
    /// the sender's stamp → the woken receiver's clock.
    pub event_wake_us: PercentilesUs,
    /// Its round trip.
    pub event_round_trip_us: PercentilesUs,
}

/// The robot of one run over EGM.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EgmRobotRun {
    /// Who played it.
    pub source: RobotSource,
    /// The scheduling the OS gave the simulated controller (empty: external).
    pub scheduling: String,
    /// The simulated controller's own counts at its end (empty: external).
    pub said: String,
    /// Whether the report's `robot_link` is robot-io's final statistics
    /// (`false`: the last ones it published during the run, at most 50
    /// cycles before its end, because the final ones carried no link).
    pub link_final: bool,
}

/// The bench over EGM: the link, the codec in one process, the target.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EgmBench {
    /// Where robot-io listened.
    pub listen: String,
    /// Who played the robot.
    pub robot: RobotSource,
    /// The EGM codec in one process, paced like the cell: decode, judge
    /// and map an `EgmRobot`, encode the `EgmSensor` answer.
    pub in_process_codec_us: PercentilesUs,
    /// The target for the answer latency's p99 under every load (µs).
    pub answer_p99_target_us: f64,
    /// The largest answer p99 of the runs (µs).
    pub answer_p99_worst_us: f64,
}

/// The cost the runtime adds, as ratios.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Ratios {
    /// Each hop's p50 over the raw hop's one-way p50 (robot-io→dmp, dmp→controller, controller→robot-io).
    pub hop_p50_over_raw: [f64; 3],
    /// The largest of them.
    pub max_hop_p50_over_raw: f64,
    /// End-to-end p99 as a share of the cycle (%), the first run.
    pub e2e_p99_share_of_cycle_percent: f64,
    /// End-to-end p50 over the in-process p50 of the same cores.
    pub e2e_p50_over_in_process: f64,
}

/// Whether the targets are met.
#[derive(Debug, Clone, Copy, Default, Serialize, Deserialize)]
pub struct Targets {
    /// Added cost per hop under 1.5× the raw hop.
    pub hop_under_1_5x_raw: bool,
    /// End-to-end p99 under 5 % of the cycle.
    pub e2e_p99_under_5_percent: bool,
    /// Under every load the p99 changed by less than 20 % (when `none` ran).
    pub loads_p99_change_under_20_percent: Option<bool>,
    /// No run missed a deadline.
    pub zero_misses: bool,
    /// Over EGM: the answer latency's p99 under 0.5 ms in every run.
    #[serde(default)]
    pub egm_answer_p99_under_0_5_ms: Option<bool>,
    /// With press steps: every live snap stopped within n_post + 1 samples
    /// after the true snap, no false alarm, none missed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub snaps_stopped_within_n_post_plus_1: Option<bool>,
}

/// The machine the numbers come from.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Machine {
    /// CPUs online.
    pub cpus: usize,
    /// CPU model.
    pub cpu_model: String,
    /// Kernel release.
    pub kernel: String,
}

/// The benchmark report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BenchReport {
    /// Unix time of the start.
    pub started_unix_s: u64,
    /// The machine.
    pub machine: Machine,
    /// Duration of each run (s).
    pub duration_s: f64,
    /// Busy-polling mode.
    pub busy_poll: bool,
    /// CPU pinning asked for.
    pub pinned: bool,
    /// Nominal cycle (µs).
    pub cycle_us: f64,
    /// One run per load.
    pub runs: Vec<LoadRun>,
    /// Scheduling of the raw-hop baseline (robot-io's, as granted).
    pub baseline_scheduling: String,
    /// The raw iceoryx2 hop (same sample, same wake-up), one way.
    pub raw_hop_us: PercentilesUs,
    /// The raw hop's round trip.
    pub raw_round_trip_us: PercentilesUs,
    /// The raw hop's one-way histogram: (bucket start µs, count).
    pub raw_histogram_us: Vec<(f64, u64)>,
    /// The three cores in one process: state → command.
    pub in_process_us: PercentilesUs,
    /// Ratios.
    pub ratios: Ratios,
    /// Targets.
    pub targets: Targets,
    /// Over EGM (`robot.backend = "egm"`): the link's part.
    #[serde(default)]
    pub egm: Option<EgmBench>,
    /// The limit rows (timer and event wake-ups with the path's scheduling).
    #[serde(default)]
    pub limit: Option<Limit>,
    /// For a config with press steps: the detection latency from the true
    /// snap to the press's stop, live and in one process.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub detection: Option<crate::detection_bench::DetectionBench>,
    /// With `--hop-trace`: the raw hop's one way in the segments of the
    /// cell's first hop (each run's `report.hop_segments_us`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub raw_hop_segments_us: Option<HopSegmentsUs>,
}

/// CPUs online (not limited by this thread's affinity, which the baseline changes).
fn cpus_online() -> usize {
    // SAFETY: plain sysconf query.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    usize::try_from(n).unwrap_or(1).max(1)
}

fn machine() -> Machine {
    let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split(':').nth(1))
                .map(|m| m.trim().to_string())
        })
        .unwrap_or_default();
    let kernel = std::fs::read_to_string("/proc/sys/kernel/osrelease")
        .map(|s| s.trim().to_string())
        .unwrap_or_default();
    Machine {
        cpus: cpus_online(),
        cpu_model,
        kernel,
    }
}

/// The three cores called in one process, paced like the cell: the time
/// from a state to its command (robot-io core → dmp core → controller core).
pub fn in_process(cfg: &CellConfig, cycles: usize) -> Result<Histogram, String> {
    let prims = if cfg.dmp.mode == runtime::config::DmpMode::Tasks {
        dmp_process::load_steps(cfg)?
    } else {
        Vec::new()
    };
    let mut robot = RobotCore::from_config(cfg)?;
    let mut generator = Generator::new(Mode::from_config(cfg, prims));
    let mut tracker = Tracker::new(cfg)?;
    let mut h = Histogram::new();
    let period = cfg.period_ns();
    let mut due = monotonic_ns() + period;
    for _ in 0..cycles {
        sleep_until_ns(due);
        due += period;
        let t0 = monotonic_ns();
        let state = robot.begin_cycle(CellMode::Running);
        let reference = generator.step(&state);
        let command = tracker.step(&reference, &state);
        let t1 = monotonic_ns();
        robot.end_cycle(robot.outcome(&command), CellMode::Running);
        h.record(t1 - t0);
    }
    Ok(h)
}

fn configure(cfg: &mut CellConfig, opts: &BenchOptions, load: Load, dir: &Path) {
    cfg.cell.busy_poll = opts.busy_poll;
    cfg.cell.hop_trace |= opts.hop_trace;
    if opts.busy_poll {
        // Spinners under SCHED_FIFO would starve each other (the config refuses it).
        for p in cfg.processes.values_mut() {
            p.realtime.fifo_priority = None;
        }
    }
    if opts.pin {
        let last = cpus_online().saturating_sub(1);
        for p in cfg.processes.values_mut() {
            // The 250 Hz path, found by role (not by the processes' names).
            p.realtime.cpu_affinity =
                if matches!(p.role, Role::RobotIo | Role::Dmp | Role::Controller) {
                    vec![last]
                } else {
                    (0..last.max(1)).collect()
                };
        }
    }
    cfg.logger.directory = (load == Load::LoggerHeavy).then(|| dir.join("log"));
    if load == Load::ClassifierStall {
        // The load is a stopped classifier, not a killed one: 2 s of silence
        // must stay below the time after which a hung process is killed.
        let hung = cfg.cell.hung_timeout_ms();
        cfg.cell.hung_timeout_ms = Some(hung.max(5_000));
    }
}

/// Prepares and starts the cell of `cfg` as `instance` for `duration` (a
/// failed start is aborted: nothing is left running).
pub(crate) fn start_cell(
    cfg: CellConfig,
    config_name: &Path,
    instance: &str,
    duration: Duration,
) -> Result<Supervisor, String> {
    let up = UpOptions {
        config: config_name.to_path_buf(),
        instance: Some(instance.to_string()),
        duration: Some(duration),
        report: None,
    };
    let mut sup = Supervisor::prepare_config(cfg, &up).map_err(|e| e.to_string())?;
    if let Err(e) = sup.start() {
        sup.abort();
        return Err(e.to_string());
    }
    Ok(sup)
}

fn run_load(opts: &BenchOptions, load: Load, index: usize) -> Result<LoadRun, String> {
    let mut cfg = opts.config.clone();
    let dir = tempfile::tempdir().map_err(|e| format!("temp dir: {e}"))?;
    configure(&mut cfg, opts, load, dir.path());
    // Over EGM the robot is the clock: its port must be free, and the
    // simulated controller runs before the cell starts, so that its
    // messages are there from robot-io's first cycle on.
    let link = egm_bench::Link::of(&cfg)?;
    let mut robot: Option<SimController> = None;
    if let Some(l) = &link {
        l.check_port_free()?;
        if opts.robot == RobotSource::Simulated {
            let (cpus, prio) = egm_bench::controller_scheduling(&cfg);
            robot = Some(SimController::start(
                opts.egm_robot_exe.as_deref(),
                l,
                opts.duration,
                &cpus,
                prio,
                dir.path(),
            )?);
        }
    }
    let robot_scheduling = robot
        .as_ref()
        .map(SimController::scheduling)
        .unwrap_or_default();
    let instance = format!("bench-{}-{index}", std::process::id());
    let mut sup = match start_cell(cfg, &opts.config_name, &instance, opts.duration) {
        Ok(s) => s,
        Err(e) => {
            let why = robot
                .as_mut()
                .and_then(|r| r.check_alive().err())
                .map_or_else(String::new, |d| format!("; {d}"));
            return Err(format!("{e}{why}"));
        }
    };
    let stop = Arc::new(AtomicBool::new(false));
    let spinners: Vec<_> = if load == Load::Cpu {
        (0..machine().cpus)
            .map(|_| {
                let stop = stop.clone();
                std::thread::spawn(move || {
                    let mut x = 0u64;
                    while !stop.load(Ordering::Relaxed) {
                        x = x.wrapping_mul(6364136223846793005).wrapping_add(1);
                        core::hint::black_box(x);
                    }
                })
            })
            .collect()
    } else {
        Vec::new()
    };
    let t0 = Instant::now();
    let mut stopped: Option<i32> = None;
    let mut link_seen: Option<shared_types::RobotLink> = None;
    let mut failure: Option<String> = None;
    sup.supervise_while(Some(opts.duration), |sup| {
        if load == Load::ClassifierStall {
            // 2 s of every 3 s stopped, starting 0.5 s into the run.
            let phase = t0.elapsed().as_secs_f64() % 3.0;
            let want_stopped = (0.5..2.5).contains(&phase);
            let classifier = sup.core().with_role(Role::Classifier).and_then(|p| p.pid);
            match (want_stopped, stopped, classifier) {
                (true, None, Some(pid)) => {
                    // SAFETY: plain syscall on a child of this process.
                    unsafe { libc::kill(pid, libc::SIGSTOP) };
                    stopped = Some(pid);
                }
                (false, Some(pid), _) => {
                    // SAFETY: as above.
                    unsafe { libc::kill(pid, libc::SIGCONT) };
                    stopped = None;
                }
                _ => {}
            }
        }
        let l = link.as_ref()?;
        if let Some(s) = sup.cycle_stats()
            && (s.link.robot_clocked != 0 || s.link.received > 0)
        {
            link_seen = Some(s.link);
        }
        let why = robot
            .as_mut()
            .and_then(|r| r.check_alive().err())
            .or_else(|| {
                (t0.elapsed() >= egm_bench::FIRST_MESSAGE_WITHIN
                    && link_seen.is_none_or(|k| k.received == 0))
                .then(|| no_robot_message(l, opts.robot, egm_bench::FIRST_MESSAGE_WITHIN))
            });
        failure = failure.take().or(why.clone());
        why
    });
    if let Some(pid) = stopped {
        // SAFETY: as above.
        unsafe { libc::kill(pid, libc::SIGCONT) };
    }
    stop.store(true, Ordering::Relaxed);
    for s in spinners {
        let _ = s.join();
    }
    sup.shutdown();
    let mut report = sup.report();
    let said = robot.map(SimController::stop).unwrap_or_default();
    if let Some(f) = failure {
        return Err(format!("load '{}': {f}", load.name()));
    }
    let egm_robot = if let Some(l) = &link {
        let link_final = report.robot_link.is_some();
        if !link_final {
            report.robot_link = link_seen.as_ref().and_then(RobotLinkReport::from_link);
        }
        match &report.robot_link {
            None => {
                return Err(format!(
                    "load '{}': {}",
                    load.name(),
                    no_robot_message(l, opts.robot, opts.duration)
                ));
            }
            Some(k) if k.received == 0 => {
                return Err(format!(
                    "load '{}': {}",
                    load.name(),
                    no_robot_message(l, opts.robot, opts.duration)
                ));
            }
            Some(k) if report.running_cycles == 0 => {
                return Err(format!(
                    "load '{}': over EGM the cell never ran its path ({} EgmRobot datagrams \
                     received, the robot's mode at the end '{}': motors off or EGM not \
                     running on the controller?){}",
                    load.name(),
                    k.received,
                    k.mode,
                    if said.is_empty() {
                        String::new()
                    } else {
                        format!("; {said}")
                    }
                ));
            }
            Some(_) => {}
        }
        Some(EgmRobotRun {
            source: opts.robot,
            scheduling: robot_scheduling,
            said,
            link_final,
        })
    } else {
        None
    };
    let histogram_us = sup
        .latency_histogram()
        .map(|h| {
            h.counts
                .iter()
                .enumerate()
                .filter(|(_, c)| **c > 0)
                .map(|(i, c)| ((i as u64 * h.bucket_ns) as f64 / 1e3, u64::from(*c)))
                .chain((h.overflow > 0).then_some((
                    (h.counts.len() as u64 * h.bucket_ns) as f64 / 1e3,
                    h.overflow,
                )))
                .collect()
        })
        .unwrap_or_default();
    Ok(LoadRun {
        load,
        report,
        p99_change_percent: None,
        histogram_us,
        egm_robot,
        hop_excess: Vec::new(),
    })
}

fn no_robot_message(l: &egm_bench::Link, robot: RobotSource, within: Duration) -> String {
    let who = match robot {
        RobotSource::Simulated => {
            "the simulated controller (`snapcell egm-robot`) the bench started"
        }
        RobotSource::External => {
            "the external controller (is its EGM motion running, and its UDP device sending to this PC's address and robot.egm.port?)"
        }
    };
    format!(
        "no EgmRobot datagram arrived on UDP {} within {:.1} s of the cell's start from {who}",
        l.listen,
        within.as_secs_f64()
    )
}

/// Runs the benchmark.
pub fn run(opts: &BenchOptions) -> Result<BenchReport, String> {
    let started_unix_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let cfg = &opts.config;
    let cycle_us = cfg.period_ns() as f64 / 1e3;
    // A taken EGM port fails the bench at once, not after the baselines.
    let link = egm_bench::Link::of(cfg)?;
    if let Some(l) = &link {
        l.check_port_free()?;
    }
    // Baselines first, on a quiet machine, with the scheduling the path
    // processes ask for (robot-io's), which the pong process inherits.
    let samples = ((opts.duration.as_secs_f64() * 250.0) as usize).clamp(200, 2500);
    let rt = cfg
        .process_with_role(Role::RobotIo)
        .map(|(_, p)| p.realtime.clone())
        .unwrap_or_default();
    let grant = runtime::rt::apply(&runtime::config::RealtimeConfig {
        lock_memory: false,
        fifo_priority: rt.fifo_priority.filter(|_| !opts.busy_poll),
        ..rt
    });
    let raw = raw_hop::measure(&raw_hop::RawHopOptions {
        samples,
        busy: opts.busy_poll,
        hop_trace: opts.hop_trace,
        ..raw_hop::RawHopOptions::default()
    });
    // The limit rows, back to back with the raw hop, with its scheduling.
    let timer = limit::timer_wake(Duration::from_nanos(cfg.period_ns()), samples);
    let wake = limit::event_wake(&limit::EventWakeOptions {
        samples,
        pace: Duration::from_nanos(cfg.period_ns()),
        ..limit::EventWakeOptions::default()
    });
    restore_normal_scheduling();
    let raw = raw?;
    let wake = wake?;
    let limit = Limit {
        scheduling: grant.summary(),
        timer_wake_us: timer.percentiles().into(),
        event_primitive: limit::EVENT_PRIMITIVE.to_string(),
        event_wake_us: wake.one_way,
        event_round_trip_us: wake.round_trip,
    };
    let inproc: PercentilesUs = in_process(cfg, samples.min(1000))?.percentiles().into();
    let codec: Option<PercentilesUs> = match &link {
        Some(_) => Some(
            egm_bench::in_process_codec(
                cfg.robot.joints as usize,
                samples.min(1000),
                cfg.period_ns(),
            )?
            .percentiles()
            .into(),
        ),
        None => None,
    };
    let mut runs = Vec::new();
    for (i, load) in opts.loads.iter().enumerate() {
        tracing::info!("bench: load '{}' for {:?}", load.name(), opts.duration);
        runs.push(run_load(opts, *load, i)?);
    }
    let none_p99 = runs
        .iter()
        .find(|r| r.load == Load::None)
        .map(|r| r.report.state_to_command_us.p99);
    for r in &mut runs {
        if let Some(base) = none_p99
            && base > 0.0
        {
            r.p99_change_percent = Some(100.0 * (r.report.state_to_command_us.p99 - base) / base);
        }
    }
    let raw_p50 = raw.one_way.p50.max(1e-3);
    for r in &mut runs {
        r.hop_excess = hop_excess(&r.report.hops_us, &limit, raw_p50);
    }
    let first = &runs.first().ok_or("no load to run")?.report;
    let hops = [
        first.hops_us.robot_io_to_dmp.p50 / raw_p50,
        first.hops_us.dmp_to_controller.p50 / raw_p50,
        first.hops_us.controller_to_robot_io.p50 / raw_p50,
    ];
    let ratios = Ratios {
        hop_p50_over_raw: hops,
        max_hop_p50_over_raw: hops.iter().copied().fold(0.0, f64::max),
        e2e_p99_share_of_cycle_percent: 100.0 * first.state_to_command_us.p99 / cycle_us,
        e2e_p50_over_in_process: first.state_to_command_us.p50 / inproc.p50.max(1e-3),
    };
    let stressed: Vec<&LoadRun> = runs
        .iter()
        .filter(|r| matches!(r.load, Load::ClassifierStall | Load::LoggerHeavy))
        .collect();
    let targets = Targets {
        hop_under_1_5x_raw: ratios.max_hop_p50_over_raw < 1.5,
        e2e_p99_under_5_percent: ratios.e2e_p99_share_of_cycle_percent < 5.0,
        loads_p99_change_under_20_percent: (none_p99.is_some() && !stressed.is_empty()).then(
            || {
                stressed
                    .iter()
                    .all(|r| r.p99_change_percent.is_some_and(|c| c < 20.0))
            },
        ),
        zero_misses: runs.iter().all(|r| r.report.misses == 0),
        egm_answer_p99_under_0_5_ms: None,
        snaps_stopped_within_n_post_plus_1: None,
    };
    let mut targets = targets;
    let egm = match (&link, codec) {
        (Some(l), Some(codec)) => {
            let worst = runs
                .iter()
                .filter_map(|r| r.report.robot_link.as_ref())
                .map(|k| k.answer_latency_us.p99)
                .fold(0.0, f64::max);
            targets.egm_answer_p99_under_0_5_ms = Some(
                runs.iter()
                    .all(|r| r.report.robot_link.as_ref().is_some_and(|k| k.answers > 0))
                    && worst < egm_bench::ANSWER_P99_TARGET_US,
            );
            Some(EgmBench {
                listen: l.listen.to_string(),
                robot: opts.robot,
                in_process_codec_us: codec,
                answer_p99_target_us: egm_bench::ANSWER_P99_TARGET_US,
                answer_p99_worst_us: worst,
            })
        }
        _ => None,
    };
    // The press task's detection latency: the first run live, and the
    // same task in one process over 200 s of cycles (about 60 presses).
    let detection = if crate::detection_bench::has_presses(cfg) {
        let cycles = cfg.cell.rate_hz as usize * 200;
        let d = crate::detection_bench::measure(cfg, cycles, Some(first))?;
        targets.snaps_stopped_within_n_post_plus_1 = d.target_met();
        Some(d)
    } else {
        None
    };
    Ok(BenchReport {
        baseline_scheduling: grant.summary(),
        started_unix_s,
        machine: machine(),
        duration_s: opts.duration.as_secs_f64(),
        busy_poll: opts.busy_poll,
        pinned: opts.pin,
        cycle_us,
        runs,
        raw_hop_us: raw.one_way,
        raw_round_trip_us: raw.round_trip,
        raw_histogram_us: rebin_10us(&raw.one_way_hist),
        in_process_us: inproc,
        ratios,
        targets,
        egm,
        limit: Some(limit),
        detection,
        raw_hop_segments_us: raw.segments,
    })
}

/// With `--hop-trace`: the first hop of each run and the raw hop in their
/// segments, mean / p50 / p99 (µs), and each run's mean excess over the
/// raw hop per segment (empty without it).
pub fn segments_summary(r: &BenchReport) -> String {
    let traced: Vec<(&str, HopSegmentsUs)> = r
        .runs
        .iter()
        .filter_map(|run| run.report.hop_segments_us.map(|g| (run.load.name(), g)))
        .collect();
    let Some(raw) = r.raw_hop_segments_us else {
        return String::new();
    };
    let mut out = String::from(
        "first hop in segments, mean / p50 / p99 (µs); the raw hop's; the run's mean minus the raw hop's\n",
    );
    out.push_str(&format!("{:<9} {:>20}", "segment", "raw hop"));
    for (load, _) in &traced {
        out.push_str(&format!(" {:>20} {:>7}", *load, "excess"));
    }
    out.push('\n');
    let cell =
        |s: &supervisor::report::SegmentUs| format!("{:.1} / {:.1} / {:.1}", s.mean, s.p50, s.p99);
    let mut total_raw = 0.0;
    let mut totals = vec![0.0; traced.len()];
    for (i, (name, raw_s)) in raw.named().into_iter().enumerate() {
        out.push_str(&format!("{name:<9} {:>20}", cell(&raw_s)));
        total_raw += raw_s.mean;
        for (j, (_, g)) in traced.iter().enumerate() {
            let s = g.named()[i].1;
            totals[j] += s.mean;
            out.push_str(&format!(" {:>20} {:>+7.1}", cell(&s), s.mean - raw_s.mean));
        }
        out.push('\n');
    }
    out.push_str(&format!("{:<9} {:>20}", "sum", format!("{total_raw:.1}")));
    for t in &totals {
        out.push_str(&format!(
            " {:>20} {:>+7.1}",
            format!("{t:.1}"),
            t - total_raw
        ));
    }
    out.push('\n');
    out
}

/// The three hops of a run against the limit and the raw hop.
pub fn hop_excess(hops: &supervisor::report::Hops, limit: &Limit, raw_p50: f64) -> Vec<HopExcess> {
    let w = &limit.event_wake_us;
    [
        ("robot-io->dmp", &hops.robot_io_to_dmp),
        ("dmp->controller", &hops.dmp_to_controller),
        ("controller->robot-io", &hops.controller_to_robot_io),
    ]
    .into_iter()
    .map(|(hop, h)| HopExcess {
        hop: hop.to_string(),
        p50_us: h.p50,
        p99_us: h.p99,
        excess_p50_us: h.p50 - w.p50,
        excess_p99_us: h.p99 - w.p99,
        over_raw_p50: h.p50 / raw_p50.max(1e-3),
    })
    .collect()
}

fn restore_normal_scheduling() {
    let param = libc::sched_param { sched_priority: 0 };
    let cpus = cpus_online();
    // SAFETY: valid parameters for the calling thread; a zeroed cpu_set_t is empty.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_OTHER, &param);
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        for c in 0..cpus {
            libc::CPU_SET(c, &mut set);
        }
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set);
    }
}

/// Re-bins (lower ns, upper ns, count) buckets into 10 µs buckets, as the
/// end-to-end histogram has: (bucket start µs, count).
fn rebin_10us(buckets: &[(u64, u64, u64)]) -> Vec<(f64, u64)> {
    let mut out: Vec<(f64, u64)> = Vec::new();
    for &(lo, _, c) in buckets {
        let start = (lo / 10_000 * 10) as f64;
        match out.last_mut() {
            Some((s, n)) if *s == start => *n += c,
            _ => out.push((start, c)),
        }
    }
    out
}

/// Draws the latency histograms (end to end per load, and the raw hop) as SVG.
pub fn plot(report: &BenchReport, path: &Path) -> Result<(), String> {
    use plotters::prelude::*;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (1000, 600)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let mut series: Vec<(String, Vec<(f64, f64)>)> = Vec::new();
        let norm = |h: &[(f64, u64)]| -> Vec<(f64, f64)> {
            let total: u64 = h.iter().map(|(_, c)| c).sum();
            h.iter()
                .map(|(x, c)| (*x, 100.0 * *c as f64 / total.max(1) as f64))
                .collect()
        };
        for r in &report.runs {
            series.push((
                format!("end to end, load {}", r.load.name()),
                norm(&r.histogram_us),
            ));
        }
        series.push((
            "raw iceoryx2 hop (one way)".into(),
            norm(&report.raw_histogram_us),
        ));
        let x_max = series
            .iter()
            .flat_map(|(_, s)| s.iter().map(|(x, _)| *x))
            .fold(100.0, f64::max)
            .min(4000.0)
            * 1.05;
        let y_max = series
            .iter()
            .flat_map(|(_, s)| s.iter().map(|(_, y)| *y))
            .fold(1.0, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!(
                    "snapcell bench: latency of the 250 Hz path ({} CPUs, {})",
                    report.machine.cpus, report.machine.kernel
                ),
                ("sans-serif", 20),
            )
            .margin(15)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..x_max, 0.0..y_max)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("latency [µs]")
            .y_desc("share of samples [%] per 10 µs")
            .draw()
            .map_err(|e| e.to_string())?;
        let colours = [BLUE, RED, GREEN, MAGENTA, BLACK, CYAN];
        for (i, (name, s)) in series.iter().enumerate() {
            let c = colours[i % colours.len()];
            chart
                .draw_series(LineSeries::new(s.iter().copied(), c.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(|e| e.to_string())?;
        root.present().map_err(|e| e.to_string())?;
    }
    supervisor::report::write_atomic(path, svg.as_bytes())
        .map_err(|e| format!("{}: {e}", path.display()))
}

/// A human-readable summary of the report.
pub fn summary(r: &BenchReport) -> String {
    let mut out = format!(
        "machine: {} CPUs, {}, Linux {}; {} per load{}{}\n",
        r.machine.cpus,
        r.machine.cpu_model,
        r.machine.kernel,
        humantime(r.duration_s),
        if r.busy_poll { ", busy-polling" } else { "" },
        if r.pinned { ", pinned" } else { "" }
    );
    out.push_str(&format!(
        "raw iceoryx2 hop, one way ({}): p50 {:.0} µs p99 {:.0} µs; three cores in one process: p50 {:.1} µs p99 {:.1} µs\n",
        r.baseline_scheduling, r.raw_hop_us.p50, r.raw_hop_us.p99, r.in_process_us.p50, r.in_process_us.p99
    ));
    if let Some(l) = &r.limit {
        out.push_str(&format!(
            "limit ({}): timer wake-up late p50 {:.0} µs p99 {:.0} µs; cross-process event wake-up, one way ({}): p50 {:.0} µs p99 {:.0} µs\n",
            l.scheduling,
            l.timer_wake_us.p50,
            l.timer_wake_us.p99,
            l.event_primitive,
            l.event_wake_us.p50,
            l.event_wake_us.p99
        ));
    }
    out.push_str("load              cycles  misses overruns  e2e p50   p99  p99.9    max   hops p50 (µs)     p99 Δ\n");
    for run in &r.runs {
        let p = &run.report;
        out.push_str(&format!(
            "{:<16} {:>7} {:>7} {:>8} {:>8.0} {:>5.0} {:>6.0} {:>6.0}   {:>4.0} {:>4.0} {:>4.0}  {}\n",
            run.load.name(),
            p.running_cycles,
            p.misses,
            p.overruns.count,
            p.state_to_command_us.p50,
            p.state_to_command_us.p99,
            p.state_to_command_us.p999,
            p.state_to_command_us.max,
            p.hops_us.robot_io_to_dmp.p50,
            p.hops_us.dmp_to_controller.p50,
            p.hops_us.controller_to_robot_io.p50,
            run.p99_change_percent
                .map_or_else(|| "-".to_string(), |c| format!("{c:+.0} %"))
        ));
    }
    if r.limit.is_some() {
        out.push_str(
            "hop over the limit: p50 / p99 (µs), + excess over the event wake-up's p50 / p99, x the raw iceoryx2 hop's p50\n",
        );
        for run in &r.runs {
            let cells: Vec<String> = run
                .hop_excess
                .iter()
                .map(|h| {
                    format!(
                        "{} {:.0}/{:.0} ({:+.0}/{:+.0}, {:.2}x)",
                        h.hop, h.p50_us, h.p99_us, h.excess_p50_us, h.excess_p99_us, h.over_raw_p50
                    )
                })
                .collect();
            out.push_str(&format!("{:<16} {}\n", run.load.name(), cells.join("  ")));
        }
    }
    out.push_str(&segments_summary(r));
    let t = &r.targets;
    let mark = |ok: bool| if ok { "met" } else { "NOT met" };
    if let Some(e) = &r.egm {
        out.push_str(&egm_summary(r, e, mark));
    }
    if let Some(d) = &r.detection {
        out.push_str(&crate::detection_bench::summary(d));
    }
    out.push_str(&format!(
        "per hop over the raw hop: {:.2}x / {:.2}x / {:.2}x (target < 1.5x: {})\n",
        r.ratios.hop_p50_over_raw[0],
        r.ratios.hop_p50_over_raw[1],
        r.ratios.hop_p50_over_raw[2],
        mark(t.hop_under_1_5x_raw)
    ));
    out.push_str(&format!(
        "end-to-end p99 = {:.1} % of the {:.0} µs cycle (target < 5 %: {}); end-to-end p50 = {:.0}x the in-process cores\n",
        r.ratios.e2e_p99_share_of_cycle_percent,
        r.cycle_us,
        mark(t.e2e_p99_under_5_percent),
        r.ratios.e2e_p50_over_in_process
    ));
    if let Some(ok) = t.loads_p99_change_under_20_percent {
        out.push_str(&format!(
            "p99 under classifier-stall / logger-heavy within 20 %: {}\n",
            mark(ok)
        ));
    }
    let (excused, unexcused) = r.runs.iter().fold((0, 0), |(e, u), run| {
        let j = &run.report.misses_judged;
        (e + j.excused, u + j.unexcused)
    });
    out.push_str(&format!(
        "deadline misses: {}\n",
        if t.zero_misses {
            "none".to_string()
        } else {
            format!("SOME: {unexcused} the cell's, {excused} excused by host stalls the canary saw")
        }
    ));
    out
}

/// The EGM part of the summary: per load, the link's counters and the
/// answer latency, the target, and the codec in one process.
fn egm_summary(r: &BenchReport, e: &EgmBench, mark: impl Fn(bool) -> &'static str) -> String {
    let robot = match e.robot {
        RobotSource::Simulated => {
            let sched = r
                .runs
                .iter()
                .find_map(|run| run.egm_robot.as_ref().map(|g| g.scheduling.clone()))
                .unwrap_or_default();
            format!("the simulated controller `snapcell egm-robot` ({sched})")
        }
        RobotSource::External => "an external controller".to_string(),
    };
    let mut out = format!(
        "over EGM: robot-io on UDP {} answering {robot}; answer = an EgmRobot's arrival (kernel stamp) -> its EgmSensor's send\n",
        e.listen
    );
    out.push_str("load             received answers   lost reord  dup  bad late cycles silences  answer p50   p99  p99.9    max (µs)\n");
    for run in &r.runs {
        let Some(k) = &run.report.robot_link else {
            out.push_str(&format!("{:<16} (no link statistics)\n", run.load.name()));
            continue;
        };
        let a = &k.answer_latency_us;
        out.push_str(&format!(
            "{:<16} {:>8} {:>7} {:>6} {:>5} {:>4} {:>4} {:>11} {:>8} {:>11.0} {:>5.0} {:>6.0} {:>6.0}\n",
            run.load.name(),
            k.received,
            k.answers,
            k.lost,
            k.reordered,
            k.duplicated,
            k.malformed,
            k.read_timeouts,
            k.silences,
            a.p50,
            a.p99,
            a.p999,
            a.max
        ));
    }
    if let Some(ok) = r.targets.egm_answer_p99_under_0_5_ms {
        out.push_str(&format!(
            "EGM answer p99 < {:.1} ms: {} (worst p99 {:.0} µs)\n",
            e.answer_p99_target_us / 1e3,
            mark(ok),
            e.answer_p99_worst_us
        ));
    }
    out.push_str(&format!(
        "EGM codec in one process (decode+judge+map an EgmRobot, encode the EgmSensor): p50 {:.1} µs p99 {:.1} µs; \
         the three cores in one process above run the simulated arm (RobotCore::from_config), not the EGM link\n",
        e.in_process_codec_us.p50, e.in_process_codec_us.p99
    ));
    out
}

fn humantime(s: f64) -> String {
    format!("{s:.0} s")
}
