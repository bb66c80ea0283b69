//! The cell PC's per-datagram work allocates nothing once warm: decoding an
//! `EgmRobot` into the recycled message, the link's checks, the mapping and
//! encoding the `EgmSensor` answer (counted by a global allocator, on this
//! thread only).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use egm::codec::CodecPath;
use egm::controller::{Controller, ControllerConfig};
use egm::mapping::{AxisMap, SeventhAxis};

struct Counting;

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
    static COUNT: Cell<u64> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            COUNT.with(|n| n.set(n.get() + 1));
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.with(|c| c.get()) {
            COUNT.with(|n| n.set(n.get() + 1));
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn counted<R>(f: impl FnOnce() -> R) -> (R, u64) {
    COUNT.with(|n| n.set(0));
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, COUNT.with(|n| n.get()))
}

#[test]
fn the_receive_and_answer_path_allocates_nothing_per_datagram() {
    // the allocator counts: a Vec allocates
    let (_, n) = counted(|| Vec::<u8>::with_capacity(8));
    assert_eq!(n, 1);

    let mut c = Controller::new(ControllerConfig::default()).unwrap();
    let mut out = Vec::new();
    for k in 0..1000 {
        c.tick(k * egm::CYCLE_NS, &mut out);
    }
    let grams: Vec<Vec<u8>> = out.into_iter().map(|o| o.bytes).collect();
    assert_eq!(grams.len(), 1000);
    let from = "127.0.0.1:6511".parse().unwrap();
    let mut path = CodecPath::new(AxisMap::new(7, SeventhAxis::Rotational).unwrap(), from);
    let q = [0.1; 7];
    let qd = [0.01; 7];
    // warm up: the recycled message grows to the datagrams' shape
    for (i, g) in grams[..10].iter().enumerate() {
        assert!(path.receive(i as u64, g).is_some());
        path.answer(0, &q, Some(&qd));
        path.answer(0, &q, None);
    }
    let ((applied, bytes), n) = counted(|| {
        let mut applied = 0;
        let mut bytes = 0;
        for (i, g) in grams[10..].iter().enumerate() {
            // with a duplicate and an old one in between: judged, not applied
            if path.receive(i as u64 + 10, g).is_some() {
                applied += 1;
            }
            path.receive(i as u64 + 10, g);
            path.receive(i as u64 + 10, &grams[0]);
            bytes += path.answer(i as u32, &q, (i % 2 == 0).then_some(&qd)).len();
        }
        (applied, bytes)
    });
    assert_eq!(applied, 990);
    assert!(bytes > 990 * 100);
    assert_eq!(n, 0, "allocations on the per-datagram path");
    let c = path.link().counters();
    // seqno 0 again: a duplicate while it is inside the 64-seqno window
    // (newest 10..=63: 54 times), then late (936 times)
    assert_eq!(
        (c.applied, c.duplicated, c.reordered),
        (1000, 990 + 54, 936)
    );
}
