//! The canary's evidence: a miss is excused only when the host really took
//! the path's CPU in its window, and a miss the cell caused is never
//! excused.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use snapcell_e2e::{Cell, DEFAULT_CONFIG, signal, unique_instance};

/// Runs `f` on a thread pinned to `cpu` at SCHED_FIFO 99, or returns
/// `None` when the OS refuses the priority (the test cannot take a CPU
/// from the path then).
fn on_cpu_at_top_priority(
    cpu: usize,
    f: impl FnOnce() + Send + 'static,
) -> Option<std::thread::JoinHandle<()>> {
    let (ok_tx, ok_rx) = std::sync::mpsc::channel();
    let h = std::thread::spawn(move || {
        // SAFETY: a zeroed cpu_set_t is valid; plain syscalls on this thread.
        let granted = unsafe {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            let pinned = libc::sched_setaffinity(0, core::mem::size_of_val(&set), &set) == 0;
            let param = libc::sched_param { sched_priority: 99 };
            pinned && libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0
        };
        ok_tx.send(granted).unwrap();
        if granted {
            f();
        }
    });
    if ok_rx.recv().unwrap() {
        Some(h)
    } else {
        h.join().unwrap();
        None
    }
}

/// Spins the calling thread until `until`.
fn spin_until(until: Instant) {
    while Instant::now() < until {
        std::hint::spin_loop();
    }
}

#[test]
fn a_miss_the_host_did_not_cause_is_the_cells() {
    // The controller is stopped for 100 ms: its CPU is free the whole time
    // (the canary wakes on time), so the misses of the stop are the cell's.
    let mut cell = Cell::start(&unique_instance("canary-own"), DEFAULT_CONFIG, Some("4s"));
    cell.wait_running(Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(1000));
    let controller = cell.pid_of("controller");
    signal(controller, libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(100));
    signal(controller, libc::SIGCONT);
    assert!(cell.wait_exit(Duration::from_secs(15)).success());
    let r = cell.report();
    let j = &r.misses_judged;
    println!("{} misses: {j:?}", r.misses);
    assert_eq!(j.excused + j.unexcused, r.misses);
    assert_eq!(j.unrecorded, 0, "every miss reached the launcher");
    assert_eq!(j.list.len() as u64, r.misses);
    // The stop's misses: the longest run of consecutive states.
    let mut best: &[snapcell_e2e::MissReport] = &[];
    let mut from = 0;
    for i in 1..=j.list.len() {
        if i == j.list.len() || j.list[i].state_seq != j.list[i - 1].state_seq + 1 {
            if i - from > best.len() {
                best = &j.list[from..i];
            }
            from = i;
        }
    }
    assert!(
        best.len() >= 5,
        "a 100 ms stop costs many cycles' commands: {j:?}"
    );
    // A host stall may overlap some of them (each excused one is backed by a
    // stall the canary saw in its window: once in CI a burst of six stalls
    // of 0.5-3.6 ms came 8-34 ms into the stop); it cannot explain a stop of
    // 100 ms: most of its misses stay the cell's.
    let excused = best.iter().filter(|m| m.excused_by.is_some()).count();
    assert!(
        excused * 3 <= best.len(),
        "the canary excused misses the host did not cause: {best:?}\ncanary: {:?}",
        r.canary
    );
    let c = r.canary.expect("the canary ran");
    assert_eq!(c.cpus, vec![1], "it watched the path's CPU");
    assert!(c.wakeups > 3000, "1 kHz for 4 s: {}", c.wakeups);
    assert_eq!(c.dropped, 0);
}

#[test]
fn a_cpu_taken_from_the_path_excuses_the_misses_it_causes() {
    let mut cell = Cell::start(&unique_instance("canary-host"), DEFAULT_CONFIG, Some("4s"));
    cell.wait_running(Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(500));
    // For one second, something above the whole cell takes CPU 1 for 2.6 ms
    // right after each reference dmp publishes: the state is out, its
    // command is due while CPU 1 is taken. (A hog on its own clock, 2.6 ms
    // of every 3, let the path answer in the gaps once robot-io waited
    // precisely: 0 misses in one run. A listener of the state is woken only
    // after the command is in, since robot-io wakes dmp first (notes §49).)
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let instance = cell.instance.clone();
    let hog = on_cpu_at_top_priority(1, move || {
        let node =
            runtime::CellNode::new(&instance, &format!("recorder-hog-{}", std::process::id()))
                .expect("hog node");
        let states = node
            .subscriber(shared_types::services::MOTION_REFERENCE)
            .expect("hog subscriber");
        let end = Instant::now() + Duration::from_secs(1);
        while Instant::now() < end && !s.load(Ordering::Relaxed) {
            if states.wait_wakeup(Duration::from_millis(10)) && states.latest().is_some() {
                spin_until(Instant::now() + Duration::from_micros(2600));
            }
        }
    });
    let Some(hog) = hog else {
        println!("SCHED_FIFO refused: the test cannot take a CPU from the path here");
        return;
    };
    hog.join().unwrap();
    stop.store(true, Ordering::Relaxed);
    assert!(cell.wait_exit(Duration::from_secs(15)).success());
    let r = cell.report();
    let j = &r.misses_judged;
    println!("{} misses: {j:?}\ncanary: {:?}", r.misses, r.canary);
    assert!(r.misses > 0, "taking CPU 1 cost the path commands");
    let c = r.canary.as_ref().expect("the canary ran");
    assert!(c.stalls > 100, "the canary saw CPU 1 taken: {c:?}");
    for m in &j.list {
        let s = m.excused_by.unwrap_or_else(|| {
            panic!(
                "miss of state {} at {:.1} ms not excused",
                m.state_seq, m.t_ms
            )
        });
        assert_eq!(s.cpu, 1);
        assert!(s.late_ms >= 0.5);
        assert!(s.slept_ms <= m.t_ms + 2.0 && s.wake_ms >= m.t_ms);
    }
    assert_eq!(j.excused, r.misses);
    cell.assert_no_misses(&r);
}
