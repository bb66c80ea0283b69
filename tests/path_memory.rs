//! The path's memory in the live cell (issue 12, item 3): after start-up,
//! the 250 Hz thread of robot-io, dmp and controller allocates nothing
//! (besides iceoryx2's own, counted apart) and takes no major page fault;
//! where its memory is locked, no minor one either. Not timed: counts.

use std::time::Duration;

use snapcell_e2e::*;
use supervisor::report::RunReport;

const PATH: [&str; 3] = ["robot-io", "dmp", "controller"];

fn check(report: &RunReport, what: &str) {
    assert!(report.running_cycles > 0, "{what}: the path never ran");
    for name in PATH {
        let p = report
            .processes
            .iter()
            .find(|p| p.name == name)
            .unwrap_or_else(|| panic!("{what}: no process '{name}' in the report"));
        let m = p
            .memory
            .unwrap_or_else(|| panic!("{what}: {name} reported no memory watch"));
        println!("{what}: {name}: {m:?} ({})", p.scheduling);
        // Not vacuous: the watch was armed after the start-up, the
        // allocator counted its probe allocation, and cycles ran since.
        assert!(m.watched, "{what}: {name}: the watch was never armed");
        assert!(m.counting, "{what}: {name}: the allocator does not count");
        assert!(m.cycle_thread != 0, "{what}: {name}: no cycle thread");
        assert!(
            m.cycles_watched >= 250,
            "{what}: {name}: only {} cycles watched",
            m.cycles_watched
        );
        assert!(m.stack_prefaulted, "{what}: {name}: stack not pre-faulted");
        assert_eq!(
            (m.allocs, m.alloc_bytes),
            (0, 0),
            "{what}: {name} allocated on its 250 Hz thread after start-up \
             (run with SNAPCELL_ALLOC_TRACE=5 to see where)"
        );
        assert_eq!(m.major_faults, Some(0), "{what}: {name}: major faults");
        match m.minor_faults {
            Some(n) if m.locked => {
                assert_eq!(n, 0, "{what}: {name}: minor faults with memory locked");
            }
            Some(n) => println!("{what}: {name}: memory not locked here: {n} minor faults"),
            None => panic!("{what}: {name}: the launcher never read its faults"),
        }
    }
}

fn run(cell: &mut Cell, what: &str) {
    cell.wait_running(Duration::from_secs(20));
    assert!(
        cell.wait_exit(Duration::from_secs(60)).success(),
        "{}",
        cell.stderr()
    );
    check(&cell.report(), what);
}

#[test]
fn the_default_cell_s_path_allocates_nothing_after_start_up() {
    let inst = unique_instance("mem-default");
    let mut cell = Cell::start(&inst, DEFAULT_CONFIG, Some("6s"));
    run(&mut cell, "default cell");
}

#[test]
fn a_task_sequence_s_path_allocates_nothing_after_start_up() {
    let inst = unique_instance("mem-paper2");
    let mut cell = Cell::start_file(
        &inst,
        &repo_file("config/scenarios/paper2.toml"),
        Some("6s"),
    );
    run(&mut cell, "paper2");
}

/// The press task: approach, press through the Jacobian until the snap
/// (the detector's decisions read by dmp), retract, the next part; every
/// kind of step starts and ends after the watch is armed.
#[test]
fn the_press_task_s_path_allocates_nothing_after_start_up() {
    let inst = unique_instance("mem-press");
    let mut cell = Cell::start_file(
        &inst,
        &repo_file("config/scenarios/press.toml"),
        Some("12s"),
    );
    cell.wait_running(Duration::from_secs(20));
    assert!(
        cell.wait_exit(Duration::from_secs(60)).success(),
        "{}",
        cell.stderr()
    );
    let report = cell.report();
    let p = report.press_summary.as_ref().expect("presses ran");
    assert!(p.snap >= 1 && p.guard + p.snap >= 3, "{p:?}");
    check(&report, "press");
}
