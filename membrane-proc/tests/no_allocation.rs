//! Force evaluations allocate nothing: a counting global allocator watches 20 evaluations of all
//! membrane forces of the paper's 38 capsules on 2 threads (alone in this test binary, so that
//! no other test's allocations are counted).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use membrane_proc::CapsuleSet;

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

fn paper_scene(count: usize) -> protocol::scene::Scene {
    protocol::scene::paper_scene(count, 2.25, 0.01, 1, 10).unwrap()
}

/// ×0.93 along x, ×1.1 along z and a 2.5 % seeded wobble: every force term non-zero.
fn deform(set: &mut CapsuleSet) {
    set.stretch([0.93, 1.0, 1.1], 0.025, 7);
}

#[test]
fn force_evaluations_allocate_nothing() {
    let mut set = CapsuleSet::from_scene(&paper_scene(38), 2).unwrap();
    deform(&mut set);
    let counted = set.in_pool(|s| {
        s.compute_forces().unwrap();
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for _ in 0..20 {
            s.compute_forces().unwrap();
        }
        ALLOCATIONS.load(Ordering::Relaxed) - before
    });
    assert_eq!(counted, 0, "{counted} allocations in 20 force evaluations");
}
