//! `snapcell check --host`: what this machine gives the 250 Hz path.
//!
//! The shell ([`HostFacts::read`], [`run`]) reads the files and limits; the
//! core ([`judge`]) is a pure function of their text, so each verdict is
//! unit tested with sample texts. See `docs/tuning.md` for each item.

use std::fmt::Write as _;
use std::path::Path;
use std::process::ExitCode;

use runtime::config::{CellConfig, Role};

use crate::config_cmd::Source;

/// The roles on the 250 Hz path: their CPUs are the path's CPUs.
const PATH_ROLES: [Role; 3] = [Role::RobotIo, Role::Dmp, Role::Controller];

/// Locked memory that is "enough" without `unlimited` or `CAP_IPC_LOCK`:
/// `mlockall(MCL_CURRENT | MCL_FUTURE)` locks the binary, the heap and the
/// mapped iceoryx2 segments of a path process.
const MEMLOCK_ENOUGH: u64 = 512 << 20;

/// The largest uid that logind treats as a system user (`SYS_UID_MAX`):
/// `RemoveIPC=` leaves such users' IPC alone.
const SYS_UID_MAX: u32 = 999;

/// `CAP_IPC_LOCK`'s bit in `CapEff`.
const CAP_IPC_LOCK: u32 = 14;
/// `CAP_SYS_NICE`'s bit in `CapEff`.
const CAP_SYS_NICE: u32 = 23;

/// A resource limit as `getrlimit` gives it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Limit {
    /// `RLIM_INFINITY`.
    Unlimited,
    /// A finite soft limit.
    Value(u64),
}

impl std::fmt::Display for Limit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Limit::Unlimited => write!(f, "unlimited"),
            Limit::Value(v) => write!(f, "{v}"),
        }
    }
}

/// What the path asks of the host, from the config.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PathNeeds {
    /// The union of the path processes' `cpu_affinity`, sorted.
    pub cpus: Vec<usize>,
    /// The highest `fifo_priority` among them.
    pub fifo_priority: Option<u32>,
    /// Whether one of them asks for `lock_memory`.
    pub lock_memory: bool,
}

impl PathNeeds {
    /// The needs of the enabled robot-io, dmp and controller processes.
    pub fn of(cfg: &CellConfig) -> Self {
        let mut needs = PathNeeds::default();
        for p in cfg
            .processes
            .values()
            .filter(|p| p.enabled && PATH_ROLES.contains(&p.role))
        {
            needs.cpus.extend(&p.realtime.cpu_affinity);
            needs.fifo_priority = needs.fifo_priority.max(p.realtime.fifo_priority);
            needs.lock_memory |= p.realtime.lock_memory;
        }
        needs.cpus.sort_unstable();
        needs.cpus.dedup();
        needs
    }
}

/// The host's files and limits, as read; `None` where a file could not be read.
#[derive(Debug, Clone, Default)]
pub struct HostFacts {
    /// `/sys/kernel/realtime`.
    pub sys_realtime: Option<String>,
    /// `uname -v` (`/proc/sys/kernel/version`).
    pub kernel_version: Option<String>,
    /// `/proc/cmdline`.
    pub cmdline: Option<String>,
    /// `(irq, smp_affinity_list)` of each `/proc/irq/N`.
    pub irq_affinity: Vec<(String, String)>,
    /// `(cpu, scaling_governor)` per path CPU; `None`: no cpufreq.
    pub governors: Vec<(usize, Option<String>)>,
    /// `(path, text)` of logind.conf then its drop-ins, in the order logind reads them.
    pub logind_confs: Vec<(String, String)>,
    /// The effective uid.
    pub uid: u32,
    /// `RLIMIT_MEMLOCK` (soft), bytes.
    pub memlock: Option<Limit>,
    /// `RLIMIT_RTPRIO` (soft).
    pub rtprio: Option<Limit>,
    /// `/proc/self/status`.
    pub status: Option<String>,
    /// `(cpu, thread_siblings_list)` per path CPU.
    pub siblings: Vec<(usize, Option<String>)>,
    /// `/sys/class/dmi/id/sys_vendor`.
    pub sys_vendor: Option<String>,
    /// `/proc/cpuinfo`.
    pub cpuinfo: Option<String>,
    /// `/proc/stat`.
    pub stat: Option<String>,
}

fn read(path: impl AsRef<Path>) -> Option<String> {
    std::fs::read_to_string(path).ok()
}

fn limit(resource: libc::__rlimit_resource_t) -> Option<Limit> {
    let mut r = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes into the struct we own.
    if unsafe { libc::getrlimit(resource, &mut r) } != 0 {
        return None;
    }
    Some(if r.rlim_cur == libc::RLIM_INFINITY {
        Limit::Unlimited
    } else {
        Limit::Value(r.rlim_cur)
    })
}

impl HostFacts {
    /// Reads this machine's facts for the path CPUs `cpus`.
    pub fn read(cpus: &[usize]) -> Self {
        let mut irq_affinity = Vec::new();
        if let Ok(dir) = std::fs::read_dir("/proc/irq") {
            for e in dir.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if let Some(text) = read(e.path().join("smp_affinity_list")) {
                    irq_affinity.push((name, text));
                }
            }
        }
        irq_affinity.sort_by_key(|(n, _)| n.parse::<u64>().unwrap_or(u64::MAX));
        let mut logind_confs = Vec::new();
        if let Some(t) = read("/etc/systemd/logind.conf") {
            logind_confs.push(("/etc/systemd/logind.conf".to_string(), t));
        }
        // Drop-ins of all folders, sorted by file name (systemd.unit(5)).
        let mut drop_ins = Vec::new();
        for d in [
            "/usr/lib/systemd/logind.conf.d",
            "/run/systemd/logind.conf.d",
            "/etc/systemd/logind.conf.d",
        ] {
            for e in std::fs::read_dir(d).into_iter().flatten().flatten() {
                let p = e.path();
                if p.extension().is_some_and(|x| x == "conf") {
                    drop_ins.push((e.file_name(), p));
                }
            }
        }
        drop_ins.sort();
        for (_, p) in drop_ins {
            if let Some(t) = read(&p) {
                logind_confs.push((p.display().to_string(), t));
            }
        }
        let cpu = |n: usize, f: &str| read(format!("/sys/devices/system/cpu/cpu{n}/{f}"));
        HostFacts {
            sys_realtime: read("/sys/kernel/realtime"),
            kernel_version: read("/proc/sys/kernel/version"),
            cmdline: read("/proc/cmdline"),
            irq_affinity,
            governors: cpus
                .iter()
                .map(|&n| (n, cpu(n, "cpufreq/scaling_governor")))
                .collect(),
            logind_confs,
            // SAFETY: geteuid cannot fail.
            uid: unsafe { libc::geteuid() },
            memlock: limit(libc::RLIMIT_MEMLOCK),
            rtprio: limit(libc::RLIMIT_RTPRIO),
            status: read("/proc/self/status"),
            siblings: cpus
                .iter()
                .map(|&n| (n, cpu(n, "topology/thread_siblings_list")))
                .collect(),
            sys_vendor: read("/sys/class/dmi/id/sys_vendor"),
            cpuinfo: read("/proc/cpuinfo"),
            stat: read("/proc/stat"),
        }
    }
}

/// A verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// The machine has it.
    Ok,
    /// The machine lacks it.
    Missing,
    /// Could not be told from what was readable.
    Unknown,
}

impl Status {
    fn word(self) -> &'static str {
        match self {
            Status::Ok => "OK",
            Status::Missing => "MISSING",
            Status::Unknown => "UNKNOWN",
        }
    }
}

/// One line of the report.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Item {
    /// What is checked.
    pub name: &'static str,
    /// Whether the figures in docs/benchmarks.md need it (else advice).
    pub required: bool,
    /// The verdict.
    pub status: Status,
    /// The value found.
    pub found: String,
    /// How to fix it (shown unless OK).
    pub fix: String,
}

fn item(name: &'static str, required: bool, status: Status, found: String, fix: &str) -> Item {
    Item {
        name,
        required,
        status,
        found,
        fix: fix.to_string(),
    }
}

/// Parses a kernel CPU list (`0-3,5,7-8`); `None` if it is not one.
pub fn parse_cpu_list(text: &str) -> Option<Vec<usize>> {
    let text = text.trim();
    let mut cpus = Vec::new();
    if text.is_empty() {
        return Some(cpus);
    }
    for part in text.split(',') {
        match part.split_once('-') {
            Some((a, b)) => {
                let (a, b): (usize, usize) = (a.parse().ok()?, b.parse().ok()?);
                if b < a {
                    return None;
                }
                cpus.extend(a..=b);
            }
            None => cpus.push(part.parse().ok()?),
        }
    }
    Some(cpus)
}

/// The value of `key=` on the kernel command line (the last one wins).
fn cmdline_value<'a>(cmdline: &'a str, key: &str) -> Option<&'a str> {
    cmdline
        .split_whitespace()
        .take_while(|w| *w != "--")
        .filter_map(|w| w.strip_prefix(key)?.strip_prefix('='))
        .last()
}

/// The CPUs of `isolcpus=`, whose list may begin with flags (`domain,managed_irq,2-3`).
fn isolcpus_cpus(value: &str) -> Option<Vec<usize>> {
    let list: Vec<&str> = value
        .split(',')
        .filter(|p| p.chars().next().is_some_and(|c| c.is_ascii_digit()))
        .collect();
    parse_cpu_list(&list.join(","))
}

fn fmt_cpus(cpus: &[usize]) -> String {
    let v: Vec<String> = cpus.iter().map(usize::to_string).collect();
    v.join(",")
}

fn cmdline_item(
    name: &'static str,
    key: &str,
    facts: &HostFacts,
    cpus: &[usize],
    fix: &str,
) -> Item {
    let Some(cmdline) = &facts.cmdline else {
        return item(
            name,
            false,
            Status::Unknown,
            "/proc/cmdline unreadable".into(),
            fix,
        );
    };
    let Some(value) = cmdline_value(cmdline, key) else {
        return item(
            name,
            false,
            Status::Missing,
            format!("no {key}= on the kernel command line"),
            fix,
        );
    };
    let listed = if key == "isolcpus" {
        isolcpus_cpus(value)
    } else {
        parse_cpu_list(value)
    };
    let found = format!("{key}={value}");
    match listed {
        None => item(
            name,
            false,
            Status::Unknown,
            format!("{found} (not a CPU list)"),
            fix,
        ),
        Some(l) if cpus.iter().all(|c| l.contains(c)) => item(name, false, Status::Ok, found, fix),
        Some(_) => item(
            name,
            false,
            Status::Missing,
            format!("{found}, without CPU {}", fmt_cpus(cpus)),
            fix,
        ),
    }
}

/// The effective capability set from `/proc/self/status`.
fn cap_eff(status: &str) -> Option<u64> {
    let hex = status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))?
        .trim();
    u64::from_str_radix(hex, 16).ok()
}

/// `RemoveIPC=` as logind reads it: the last assignment in `[Login]`
/// across logind.conf and its drop-ins; `None`: not set (default yes).
fn remove_ipc(confs: &[(String, String)]) -> Option<(String, String)> {
    let mut last = None;
    for (path, text) in confs {
        let mut in_login = false;
        for line in text.lines() {
            let line = line.trim();
            if line.starts_with('[') {
                in_login = line == "[Login]";
            } else if in_login
                && !line.starts_with('#')
                && !line.starts_with(';')
                && let Some((k, v)) = line.split_once('=')
                && k.trim() == "RemoveIPC"
            {
                last = Some((v.trim().to_string(), path.clone()));
            }
        }
    }
    last
}

fn is_false(v: &str) -> bool {
    matches!(
        v.to_ascii_lowercase().as_str(),
        "no" | "false" | "0" | "off"
    )
}

/// The hypervisor's name from `sys_vendor`, if it names one.
fn hypervisor_vendor(vendor: &str) -> Option<&str> {
    let v = vendor.trim();
    const VMS: [&str; 8] = [
        "QEMU",
        "KVM",
        "VMware",
        "Xen",
        "innotek",
        "Microsoft Corporation",
        "Amazon EC2",
        "Google",
    ];
    VMS.iter().any(|k| v.contains(k)).then_some(v)
}

/// Steal time of `cpu` in `/proc/stat`, in USER_HZ ticks (the 8th number).
fn steal_ticks(stat: &str, cpu: usize) -> Option<u64> {
    let tag = format!("cpu{cpu}");
    let line = stat
        .lines()
        .find(|l| l.split_whitespace().next() == Some(tag.as_str()))?;
    line.split_whitespace().nth(8)?.parse().ok()
}

/// Judges the facts against the path's needs: one item per line of the
/// report, in a fixed order.
pub fn judge(facts: &HostFacts, needs: &PathNeeds) -> Vec<Item> {
    let cpus = &needs.cpus;
    let mut items = Vec::new();

    // PREEMPT_RT.
    let fix = "boot a PREEMPT_RT kernel (Debian/Ubuntu: linux-image-rt-amd64 / Ubuntu Pro realtime kernel; mainline >= 6.12: CONFIG_PREEMPT_RT=y)";
    let rt_flag = facts.sys_realtime.as_deref().map(str::trim) == Some("1");
    let rt_uname = facts
        .kernel_version
        .as_deref()
        .is_some_and(|v| v.contains("PREEMPT_RT"));
    items.push(match (&facts.sys_realtime, &facts.kernel_version) {
        _ if rt_flag || rt_uname => item(
            "PREEMPT_RT kernel",
            false,
            Status::Ok,
            facts
                .kernel_version
                .as_deref()
                .unwrap_or("/sys/kernel/realtime = 1")
                .trim()
                .to_string(),
            fix,
        ),
        (None, None) => item(
            "PREEMPT_RT kernel",
            false,
            Status::Unknown,
            "uname -v unreadable".into(),
            fix,
        ),
        (_, v) => item(
            "PREEMPT_RT kernel",
            false,
            Status::Missing,
            format!(
                "uname -v '{}', no /sys/kernel/realtime",
                v.as_deref().unwrap_or("?").trim()
            ),
            fix,
        ),
    });

    // Isolation of the path's CPUs.
    if cpus.is_empty() {
        for name in [
            "isolcpus",
            "nohz_full",
            "rcu_nocbs",
            "IRQ affinity",
            "CPU governor",
            "SMT siblings",
        ] {
            items.push(item(
                name,
                false,
                Status::Unknown,
                "the path is not pinned (no cpu_affinity on robot-io, dmp, controller)".into(),
                "give the path processes realtime.cpu_affinity in the config",
            ));
        }
    } else {
        let list = fmt_cpus(cpus);
        items.push(cmdline_item(
            "isolcpus",
            "isolcpus",
            facts,
            cpus,
            &format!("kernel parameter isolcpus=managed_irq,domain,{list} (GRUB_CMDLINE_LINUX, update-grub, reboot)"),
        ));
        items.push(cmdline_item(
            "nohz_full",
            "nohz_full",
            facts,
            cpus,
            &format!("kernel parameter nohz_full={list}"),
        ));
        items.push(cmdline_item(
            "rcu_nocbs",
            "rcu_nocbs",
            facts,
            cpus,
            &format!("kernel parameter rcu_nocbs={list}"),
        ));

        // IRQs that may land on the path's CPUs.
        let fix = format!(
            "IRQBALANCE_BANNED_CPULIST={list} in /etc/default/irqbalance (or echo the other CPUs into /proc/irq/N/smp_affinity_list), or isolcpus=managed_irq,{list}"
        );
        items.push(if facts.irq_affinity.is_empty() {
            item(
                "IRQ affinity",
                false,
                Status::Unknown,
                "/proc/irq unreadable".into(),
                &fix,
            )
        } else {
            let mut on_path = Vec::new();
            let mut unparsed = 0;
            for (irq, text) in &facts.irq_affinity {
                match parse_cpu_list(text) {
                    Some(l) if l.iter().any(|c| cpus.contains(c)) => on_path.push(irq.as_str()),
                    Some(_) => {}
                    None => unparsed += 1,
                }
            }
            let total = facts.irq_affinity.len();
            let mut found = format!("{} of {total} IRQs may land on CPU {list}", on_path.len());
            if !on_path.is_empty() {
                let shown: Vec<&str> = on_path.iter().take(8).copied().collect();
                let _ = write!(
                    found,
                    " (IRQ {}{})",
                    shown.join(","),
                    if on_path.len() > 8 { ",..." } else { "" }
                );
            }
            if unparsed > 0 {
                let _ = write!(found, ", {unparsed} unreadable");
            }
            let status = if !on_path.is_empty() {
                Status::Missing
            } else if unparsed > 0 {
                Status::Unknown
            } else {
                Status::Ok
            };
            item("IRQ affinity", false, status, found, &fix)
        });

        // Frequency governor.
        let mut found = Vec::new();
        let mut status = Status::Ok;
        for (cpu, g) in &facts.governors {
            match g.as_deref().map(str::trim) {
                None => found.push(format!("cpu{cpu}: no cpufreq (a VM or a fixed clock)")),
                Some("performance") => found.push(format!("cpu{cpu}: performance")),
                Some(other) => {
                    status = Status::Missing;
                    found.push(format!("cpu{cpu}: {other}"));
                }
            }
        }
        items.push(item(
            "CPU governor",
            false,
            status,
            found.join(", "),
            "cpupower frequency-set -g performance (or tuned-adm profile realtime / latency-performance); and deep C-states off in the BIOS",
        ));
    }

    // logind RemoveIPC.
    let fix = "RemoveIPC=no under [Login] in /etc/systemd/logind.conf.d/snapcell.conf, then systemctl restart systemd-logind; or run the cell as a system user (deploy/snapcell.service)";
    items.push(match remove_ipc(&facts.logind_confs) {
        Some((v, path)) if is_false(&v) => item(
            "logind RemoveIPC",
            true,
            Status::Ok,
            format!("RemoveIPC={v} ({path})"),
            fix,
        ),
        set => {
            let found = match set {
                Some((v, path)) => format!("RemoveIPC={v} ({path})"),
                None => "RemoveIPC not set (logind's default: yes)".into(),
            };
            if facts.uid <= SYS_UID_MAX {
                item(
                    "logind RemoveIPC",
                    true,
                    Status::Ok,
                    format!(
                        "{found}; uid {} is a system user, logind leaves its IPC alone",
                        facts.uid
                    ),
                    fix,
                )
            } else {
                item(
                    "logind RemoveIPC",
                    true,
                    Status::Missing,
                    format!(
                        "{found}; uid {}: the cell's shared memory is deleted at its last logout",
                        facts.uid
                    ),
                    fix,
                )
            }
        }
    });

    let caps = facts.status.as_deref().and_then(cap_eff);
    let has_cap = |bit: u32| caps.map(|c| c & (1 << bit) != 0);

    // Memory locking.
    let fix = "LimitMEMLOCK=infinity in the unit, or '@snapcell - memlock unlimited' in /etc/security/limits.d/snapcell.conf, or setcap cap_ipc_lock+ep on snapcell";
    let mem_found = format!(
        "RLIMIT_MEMLOCK {}, CAP_IPC_LOCK {}",
        facts.memlock.map_or("unreadable".into(), |l| match l {
            Limit::Value(v) => format!("{} KiB", v / 1024),
            Limit::Unlimited => "unlimited".into(),
        }),
        match has_cap(CAP_IPC_LOCK) {
            Some(true) => "effective",
            Some(false) => "absent",
            None => "unknown",
        }
    );
    let mem_ok = has_cap(CAP_IPC_LOCK) == Some(true)
        || matches!(facts.memlock, Some(Limit::Unlimited))
        || matches!(facts.memlock, Some(Limit::Value(v)) if v >= MEMLOCK_ENOUGH);
    let mem_status = if mem_ok {
        Status::Ok
    } else if facts.memlock.is_none() && caps.is_none() {
        Status::Unknown
    } else {
        Status::Missing
    };
    items.push(item(
        "memory locking",
        needs.lock_memory,
        mem_status,
        mem_found,
        fix,
    ));

    // Real-time priority.
    let want = needs.fifo_priority.unwrap_or(1);
    let fix = "LimitRTPRIO=99 in the unit (or AmbientCapabilities=CAP_SYS_NICE), or '@snapcell - rtprio 99' in /etc/security/limits.d/snapcell.conf, or setcap cap_sys_nice+ep on snapcell";
    let rt_found = format!(
        "RLIMIT_RTPRIO {}, CAP_SYS_NICE {}; the path asks SCHED_FIFO {}",
        facts.rtprio.map_or("unreadable".into(), |l| l.to_string()),
        match has_cap(CAP_SYS_NICE) {
            Some(true) => "effective",
            Some(false) => "absent",
            None => "unknown",
        },
        needs.fifo_priority.map_or("none".into(), |p| p.to_string())
    );
    let rt_ok = has_cap(CAP_SYS_NICE) == Some(true)
        || matches!(facts.rtprio, Some(Limit::Unlimited))
        || matches!(facts.rtprio, Some(Limit::Value(v)) if v >= u64::from(want));
    let rt_status = if rt_ok {
        Status::Ok
    } else if facts.rtprio.is_none() && caps.is_none() {
        Status::Unknown
    } else {
        Status::Missing
    };
    items.push(item(
        "real-time priority",
        needs.fifo_priority.is_some(),
        rt_status,
        rt_found,
        fix,
    ));

    // SMT siblings.
    if !cpus.is_empty() {
        let isolated = facts
            .cmdline
            .as_deref()
            .and_then(|c| cmdline_value(c, "isolcpus"))
            .and_then(isolcpus_cpus)
            .unwrap_or_default();
        let mut found = Vec::new();
        let mut status = Status::Ok;
        for (cpu, s) in &facts.siblings {
            match s.as_deref().and_then(parse_cpu_list) {
                None => {
                    if status == Status::Ok {
                        status = Status::Unknown;
                    }
                    found.push(format!("cpu{cpu}: topology unreadable"));
                }
                Some(l) => {
                    let others: Vec<usize> = l.into_iter().filter(|c| c != cpu).collect();
                    if others.is_empty() {
                        found.push(format!("cpu{cpu}: no sibling"));
                    } else if others
                        .iter()
                        .all(|c| isolated.contains(c) || cpus.contains(c))
                    {
                        found.push(format!(
                            "cpu{cpu}: sibling {} isolated too",
                            fmt_cpus(&others)
                        ));
                    } else {
                        status = Status::Missing;
                        found.push(format!(
                            "cpu{cpu}: shares its core with {}",
                            fmt_cpus(&others)
                        ));
                    }
                }
            }
        }
        items.push(item(
            "SMT siblings",
            false,
            status,
            found.join(", "),
            "isolate the sibling too (isolcpus) or turn SMT off (kernel parameter nosmt, or echo off > /sys/devices/system/cpu/smt/control)",
        ));
    }

    // A virtual machine.
    let vendor_vm = facts.sys_vendor.as_deref().and_then(hypervisor_vendor);
    let flag_vm = facts.cpuinfo.as_deref().map(|c| {
        c.lines()
            .filter(|l| l.starts_with("flags"))
            .any(|l| l.split_whitespace().any(|w| w == "hypervisor"))
    });
    let steal: Vec<String> = facts
        .stat
        .as_deref()
        .map(|s| {
            cpus.iter()
                .filter_map(|&c| {
                    steal_ticks(s, c)
                        .map(|t| format!("cpu{c} steal {:.1} s since boot", t as f64 / 100.0))
                })
                .collect()
        })
        .unwrap_or_default();
    let fix = "run the cell on bare metal (a hypervisor's steal and vCPU wake-ups add ms-scale stalls: docs/benchmarks.md)";
    let mut found = match (vendor_vm, flag_vm) {
        (Some(v), _) => format!("virtual machine (sys_vendor '{v}')"),
        (None, Some(true)) => "virtual machine (cpuinfo flag 'hypervisor')".to_string(),
        (None, Some(false)) => format!(
            "bare metal (sys_vendor '{}')",
            facts.sys_vendor.as_deref().unwrap_or("?").trim()
        ),
        (None, None) => "/proc/cpuinfo unreadable".to_string(),
    };
    if !steal.is_empty() {
        let _ = write!(found, "; {}", steal.join(", "));
    }
    let status = match (vendor_vm, flag_vm) {
        (Some(_), _) | (None, Some(true)) => Status::Missing,
        (None, Some(false)) => Status::Ok,
        (None, None) => Status::Unknown,
    };
    items.push(item("bare metal", false, status, found, fix));
    items
}

/// The report's text: one line per item, then a summary line.
pub fn render(items: &[Item], needs: &PathNeeds) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "host check for the 250 Hz path (CPUs {}; SCHED_FIFO {}):",
        if needs.cpus.is_empty() {
            "not pinned".to_string()
        } else {
            fmt_cpus(&needs.cpus)
        },
        needs.fifo_priority.map_or("none".into(), |p| p.to_string())
    );
    for i in items {
        let _ = write!(
            out,
            "{:<7}  {:<18} {:<8}  {}",
            i.status.word(),
            i.name,
            if i.required { "required" } else { "advice" },
            i.found
        );
        if i.status != Status::Ok {
            let _ = write!(out, "\n{:<37}fix: {}", "", i.fix);
        }
        out.push('\n');
    }
    let failed: Vec<&str> = items
        .iter()
        .filter(|i| i.required && i.status != Status::Ok)
        .map(|i| i.name)
        .collect();
    let advice = items
        .iter()
        .filter(|i| !i.required && i.status != Status::Ok)
        .count();
    if failed.is_empty() {
        let _ = writeln!(
            out,
            "all required items OK (what docs/benchmarks.md's figures were measured with); {advice} advice item(s) not OK (docs/tuning.md)"
        );
    } else {
        let _ = writeln!(
            out,
            "required for the 250 Hz figures but not OK: {}; {advice} advice item(s) not OK (docs/tuning.md)",
            failed.join(", ")
        );
    }
    out
}

/// Exit status: 0 when every required item is OK, else 1.
pub fn exit_code(items: &[Item]) -> u8 {
    u8::from(items.iter().any(|i| i.required && i.status != Status::Ok))
}

/// `snapcell check --host [CONFIG]`.
pub fn run(source: &Source) -> ExitCode {
    let cfg = match source.load() {
        Ok(c) => c,
        Err(e) => return crate::usage(&e.to_string()),
    };
    let needs = PathNeeds::of(&cfg);
    let facts = HostFacts::read(&needs.cpus);
    let items = judge(&facts, &needs);
    print!("{}", render(&items, &needs));
    ExitCode::from(exit_code(&items))
}

#[cfg(test)]
mod tests {
    use super::*;

    const THIS_VM_CMDLINE: &str = "mitigations=auto console=ttyS0 quiet reboot=k panic=1 rdinit=/process_api -- --firecracker-init --addr 0.0.0.0:2024";
    const CPUINFO_VM: &str = "processor\t: 0\nflags\t\t: fpu vme de pse hypervisor lahf_lm\n\nprocessor\t: 1\nflags\t\t: fpu vme hypervisor\n";
    const CPUINFO_METAL: &str = "processor\t: 0\nflags\t\t: fpu vme de pse lahf_lm\n";
    const STAT: &str = "cpu  534829 338898 61571 69891 6024 0 630 3843 0 0\ncpu0 271458 167107 28047 36352 2852 0 240 1932 0 0\ncpu1 263370 171790 33523 33538 3172 0 390 1911 0 0\nintr 1 2 3\n";
    /// CapEff of root (all bits).
    const STATUS_ROOT: &str =
        "Name:\tsnapcell\nCapInh:\t0000000000000000\nCapEff:\t000001fffeffffff\n";
    /// CapEff with only cap_sys_nice (bit 23) and cap_ipc_lock (bit 14).
    const STATUS_CAPS: &str = "CapEff:\t0000000000804000\n";
    const STATUS_NONE: &str = "CapEff:\t0000000000000000\n";

    fn needs() -> PathNeeds {
        PathNeeds {
            cpus: vec![1],
            fifo_priority: Some(61),
            lock_memory: false,
        }
    }

    /// This VM as read on 2026-12-22.
    fn this_vm() -> HostFacts {
        HostFacts {
            sys_realtime: None,
            kernel_version: Some("#1 SMP PREEMPT_DYNAMIC @0\n".into()),
            cmdline: Some(THIS_VM_CMDLINE.into()),
            irq_affinity: (0..19)
                .map(|n| (n.to_string(), "0-1\n".to_string()))
                .collect(),
            governors: vec![(1, None)],
            logind_confs: vec![(
                "/etc/systemd/logind.conf".into(),
                "[Login]\n#RemoveIPC=yes\n".into(),
            )],
            uid: 0,
            memlock: Some(Limit::Value(8192 * 1024)),
            rtprio: Some(Limit::Value(0)),
            status: Some(STATUS_ROOT.into()),
            siblings: vec![(1, Some("1\n".into()))],
            sys_vendor: None,
            cpuinfo: Some(CPUINFO_VM.into()),
            stat: Some(STAT.into()),
        }
    }

    /// A tuned cell PC.
    fn tuned() -> HostFacts {
        HostFacts {
            sys_realtime: Some("1\n".into()),
            kernel_version: Some("#1 SMP PREEMPT_RT Debian 6.1.119-1".into()),
            cmdline: Some("BOOT_IMAGE=/vmlinuz root=/dev/sda1 isolcpus=managed_irq,domain,2-3 nohz_full=2-3 rcu_nocbs=2-3 nosmt".into()),
            irq_affinity: vec![("0".into(), "0-1".into()), ("24".into(), "0,1".into())],
            governors: vec![(2, Some("performance\n".into())), (3, Some("performance\n".into()))],
            logind_confs: vec![
                ("/etc/systemd/logind.conf".into(), "[Login]\nRemoveIPC=yes\n".into()),
                ("/etc/systemd/logind.conf.d/snapcell.conf".into(), "[Login]\nRemoveIPC=no\n".into()),
            ],
            uid: 1000,
            memlock: Some(Limit::Unlimited),
            rtprio: Some(Limit::Value(99)),
            status: Some(STATUS_NONE.into()),
            siblings: vec![(2, Some("2".into())), (3, Some("3".into()))],
            sys_vendor: Some("Dell Inc.\n".into()),
            cpuinfo: Some(CPUINFO_METAL.into()),
            stat: Some(STAT.into()),
        }
    }

    fn find<'a>(items: &'a [Item], name: &str) -> &'a Item {
        items.iter().find(|i| i.name == name).unwrap()
    }

    #[test]
    fn cpu_lists() {
        assert_eq!(
            parse_cpu_list("0-3,5,7-8\n"),
            Some(vec![0, 1, 2, 3, 5, 7, 8])
        );
        assert_eq!(parse_cpu_list("1"), Some(vec![1]));
        assert_eq!(parse_cpu_list(""), Some(vec![]));
        assert_eq!(parse_cpu_list("3-1"), None);
        assert_eq!(parse_cpu_list("all"), None);
        assert_eq!(isolcpus_cpus("managed_irq,domain,2-3"), Some(vec![2, 3]));
        assert_eq!(isolcpus_cpus("1,3"), Some(vec![1, 3]));
    }

    #[test]
    fn this_vm_is_judged_as_it_is() {
        let items = judge(&this_vm(), &needs());
        let status = |n| find(&items, n).status;
        assert_eq!(status("PREEMPT_RT kernel"), Status::Missing);
        assert_eq!(status("isolcpus"), Status::Missing);
        assert_eq!(status("nohz_full"), Status::Missing);
        assert_eq!(status("rcu_nocbs"), Status::Missing);
        let irq = find(&items, "IRQ affinity");
        assert_eq!(irq.status, Status::Missing);
        assert!(
            irq.found.starts_with("19 of 19 IRQs may land on CPU 1"),
            "{}",
            irq.found
        );
        assert_eq!(status("CPU governor"), Status::Ok);
        // Root: a system user for logind, and every capability.
        assert_eq!(status("logind RemoveIPC"), Status::Ok);
        assert_eq!(status("memory locking"), Status::Ok);
        assert_eq!(status("real-time priority"), Status::Ok);
        assert_eq!(status("SMT siblings"), Status::Ok);
        let vm = find(&items, "bare metal");
        assert_eq!(vm.status, Status::Missing);
        assert!(vm.found.contains("cpu1 steal 19.1 s"), "{}", vm.found);
        // Only advice is missing: exit 0.
        assert_eq!(exit_code(&items), 0);
        assert_eq!(items.len(), 11);
        let text = render(&items, &needs());
        assert!(text.contains("all required items OK"), "{text}");
        assert_eq!(text.matches("fix: ").count(), 6, "{text}");
    }

    #[test]
    fn a_tuned_pc_is_all_ok() {
        let n = PathNeeds {
            cpus: vec![2, 3],
            fifo_priority: Some(61),
            lock_memory: true,
        };
        let items = judge(&tuned(), &n);
        for i in &items {
            assert_eq!(i.status, Status::Ok, "{i:?}");
        }
        assert_eq!(exit_code(&items), 0);
        assert!(
            find(&items, "isolcpus")
                .found
                .contains("isolcpus=managed_irq,domain,2-3")
        );
        assert_eq!(
            find(&items, "IRQ affinity").found,
            "0 of 2 IRQs may land on CPU 2,3"
        );
    }

    #[test]
    fn a_user_without_privileges_fails_the_required_items() {
        let mut f = this_vm();
        f.uid = 1000;
        f.status = Some(STATUS_NONE.into());
        let n = PathNeeds {
            lock_memory: true,
            ..needs()
        };
        let items = judge(&f, &n);
        let ipc = find(&items, "logind RemoveIPC");
        assert_eq!(ipc.status, Status::Missing);
        assert!(ipc.found.contains("default: yes"), "{}", ipc.found);
        assert_eq!(find(&items, "memory locking").status, Status::Missing);
        let rt = find(&items, "real-time priority");
        assert_eq!(rt.status, Status::Missing);
        assert!(
            rt.found
                .contains("RLIMIT_RTPRIO 0, CAP_SYS_NICE absent; the path asks SCHED_FIFO 61"),
            "{}",
            rt.found
        );
        assert_eq!(exit_code(&items), 1);
        let text = render(&items, &n);
        assert!(
            text.contains("required for the 250 Hz figures but not OK: logind RemoveIPC, memory locking, real-time priority"),
            "{text}"
        );
    }

    #[test]
    fn capabilities_alone_grant_priority_and_locking() {
        let mut f = this_vm();
        f.uid = 1000;
        f.status = Some(STATUS_CAPS.into());
        f.memlock = Some(Limit::Value(64 * 1024));
        let items = judge(
            &f,
            &PathNeeds {
                lock_memory: true,
                ..needs()
            },
        );
        assert_eq!(find(&items, "memory locking").status, Status::Ok);
        assert_eq!(find(&items, "real-time priority").status, Status::Ok);
        // RLIMIT_RTPRIO below the asked priority is not enough without the capability.
        f.status = Some(STATUS_NONE.into());
        f.rtprio = Some(Limit::Value(60));
        let items = judge(&f, &needs());
        assert_eq!(find(&items, "real-time priority").status, Status::Missing);
        f.rtprio = Some(Limit::Value(61));
        let items = judge(&f, &needs());
        assert_eq!(find(&items, "real-time priority").status, Status::Ok);
    }

    #[test]
    fn remove_ipc_follows_logind_reading_order() {
        let confs = |a: &str, b: &str| {
            vec![
                ("/etc/systemd/logind.conf".to_string(), a.to_string()),
                (
                    "/etc/systemd/logind.conf.d/x.conf".to_string(),
                    b.to_string(),
                ),
            ]
        };
        assert_eq!(remove_ipc(&confs("[Login]\n#RemoveIPC=no\n", "")), None);
        assert_eq!(
            remove_ipc(&confs(
                "[Login]\nRemoveIPC=no\n",
                "[Login]\nRemoveIPC=yes\n"
            ))
            .unwrap()
            .0,
            "yes"
        );
        let (v, path) = remove_ipc(&confs(
            "[Login]\nRemoveIPC=yes\n",
            "[Login]\n RemoveIPC = no\n",
        ))
        .unwrap();
        assert_eq!(
            (v.as_str(), path.as_str()),
            ("no", "/etc/systemd/logind.conf.d/x.conf")
        );
        // Outside [Login] it is not logind's.
        assert_eq!(remove_ipc(&confs("[Other]\nRemoveIPC=no\n", "")), None);
    }

    #[test]
    fn partial_isolation_and_shared_cores_are_missing() {
        let mut f = tuned();
        f.cmdline = Some("isolcpus=2 nohz_full=2-3 rcu_nocbs=0-7".into());
        f.siblings = vec![(2, Some("2,6".into())), (3, Some("3,7".into()))];
        f.irq_affinity = vec![("1".into(), "0-3".into()), ("9".into(), "0".into())];
        f.governors = vec![(2, Some("powersave".into())), (3, None)];
        let n = PathNeeds {
            cpus: vec![2, 3],
            ..needs()
        };
        let items = judge(&f, &n);
        let iso = find(&items, "isolcpus");
        assert_eq!(iso.status, Status::Missing);
        assert_eq!(iso.found, "isolcpus=2, without CPU 2,3");
        assert_eq!(find(&items, "nohz_full").status, Status::Ok);
        assert_eq!(find(&items, "rcu_nocbs").status, Status::Ok);
        assert_eq!(
            find(&items, "IRQ affinity").found,
            "1 of 2 IRQs may land on CPU 2,3 (IRQ 1)"
        );
        let gov = find(&items, "CPU governor");
        assert_eq!(gov.status, Status::Missing);
        assert_eq!(
            gov.found,
            "cpu2: powersave, cpu3: no cpufreq (a VM or a fixed clock)"
        );
        let smt = find(&items, "SMT siblings");
        assert_eq!(smt.status, Status::Missing);
        assert_eq!(
            smt.found,
            "cpu2: shares its core with 6, cpu3: shares its core with 7"
        );
        // Advice only: still exit 0.
        assert_eq!(exit_code(&items), 0);
    }

    #[test]
    fn unreadable_files_are_unknown_and_unpinned_paths_say_so() {
        let f = HostFacts {
            uid: 1000,
            ..HostFacts::default()
        };
        let items = judge(
            &f,
            &PathNeeds {
                cpus: vec![],
                ..needs()
            },
        );
        assert_eq!(find(&items, "PREEMPT_RT kernel").status, Status::Unknown);
        assert_eq!(find(&items, "real-time priority").status, Status::Unknown);
        assert_eq!(find(&items, "bare metal").status, Status::Unknown);
        assert!(find(&items, "isolcpus").found.contains("not pinned"));
        // A required item unknown is not OK.
        assert_eq!(exit_code(&items), 1);
    }

    #[test]
    fn the_default_config_asks_cpu_1_fifo_61_and_locked_memory() {
        let cfg = Source::BuiltIn.load().unwrap();
        assert_eq!(
            PathNeeds::of(&cfg),
            PathNeeds {
                cpus: vec![1],
                fifo_priority: Some(61),
                lock_memory: true,
            }
        );
    }

    #[test]
    fn kernel_args_after_the_double_dash_are_init_s() {
        assert_eq!(
            cmdline_value("a=1 isolcpus=1 -- isolcpus=3", "isolcpus"),
            Some("1")
        );
        assert_eq!(cmdline_value("a=1 -- isolcpus=3", "isolcpus"), None);
        assert_eq!(cmdline_value("isolcpusx=3", "isolcpus"), None);
    }
}
