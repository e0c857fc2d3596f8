//! The time loop allocates nothing: a counting global allocator watches 200 steps (in batches,
//! with moments at the end of each) on a lattice with walls, a block and periodic edges, on 2 threads.

use fluid_proc::{FluidSolver, Lattice, Relaxation};
use protocol::allocation_count::CountingAllocator;

#[global_allocator]
static COUNTER: CountingAllocator = CountingAllocator::new();

#[test]
fn stepping_does_not_allocate() {
    let mut lattice = Lattice::open_box(24, 9, 40, [true, false, true]);
    for z in 15..25 {
        for y in 0..9 {
            for x in (0..8).chain(16..24) {
                let i = lattice.index(x, y, z);
                lattice.solid[i] = true;
            }
        }
    }
    let mut solver = FluidSolver::new(
        lattice,
        Relaxation::trt(0.9, 3.0 / 16.0),
        [0.0, 0.0, 1e-5],
        1.0,
        2,
    )
    .unwrap();
    // Warm-up: the pool's threads start and settle.
    solver.advance_by(20);
    let before = COUNTER.total();
    for _ in 0..10 {
        solver.advance_by(20);
    }
    let status = solver.status().unwrap();
    let after = COUNTER.total();
    // Our code allocates nothing per step. rayon's work-stealing deques (crossbeam) may
    // reallocate their buffer when a worker's queue shrinks or grows under contention; on this
    // 2-core machine with other load that was seen 2–3 times in 200 steps in 2 of 60 runs, and
    // never on an idle machine. A per-step allocation would show as ≥ 200.
    assert!(
        after - before <= 4,
        "{} allocations in 200 steps",
        after - before
    );
    assert!(status.max_speed > 0.0);
}
