//! The per-sample step functions do not touch the heap: counted with a
//! global allocator wrapper (single test in this binary, so no other thread
//! allocates meanwhile).

use motion::control::{Controller, ControllerConfig};
use motion::coupled::{CoupledDmp, CouplingParams};
use motion::plant::{Conditions, Knot, Perturbation, Plant};
use motion::{DT, MAX_JOINTS, paper2};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCS.fetch_add(1, Ordering::SeqCst);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steps_do_not_allocate() {
    let mut cd = CoupledDmp::new(paper2::paper_dmp(), CouplingParams::default());
    let mut ctrl = Controller::new(1, ControllerConfig::two_dof()).unwrap();
    let k = |t: f64, v: f64| Knot {
        t,
        value: [v; MAX_JOINTS],
    };
    let mut plant = Plant::new(1, Conditions::realistic(), 3)
        .unwrap()
        .with_perturbation(Perturbation::AccelProfile {
            knots: vec![k(1.0, 0.0), k(2.0, 1.0)],
        });
    let before = ALLOCS.load(Ordering::SeqCst);
    for _ in 0..2000 {
        let m = plant.measured();
        let r = cd.step(&m.y, DT);
        let u = ctrl.step(&r, &m, DT).unwrap();
        plant.step(&u.ydd_r, DT);
    }
    let after = ALLOCS.load(Ordering::SeqCst);
    assert_eq!(after - before, 0, "allocations in the step loop");
}
