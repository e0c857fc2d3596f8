//! The time loop allocates nothing: a counting global allocator watches 600 steps (30 batches
//! of 20, with moments at the end of each, counted one by one) on a lattice with walls, a block and periodic edges, on 2 threads.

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
    // Our code allocates nothing per step. rayon's work-stealing deques (crossbeam) may allocate
    // a new buffer when a worker's queue grows or shrinks under contention, and crossbeam's epoch
    // collector a new bag of deferred frees now and then: on this 2-core machine with other
    // load that was seen 2–3 times in 200 steps in 2 of 60 runs, and 7 times in 200 steps beside
    // a paper run and a CI build, never on an idle machine. So each batch of 20 steps (moments at
    // its end) is counted on its own: an allocation of ours per step or per batch shows in every
    // batch, rayon's are sporadic and leave most batches at 0.
    const BATCHES: usize = 30;
    let mut per_batch = [0usize; BATCHES];
    for count in &mut per_batch {
        let before = COUNTER.total();
        solver.advance_by(20);
        *count = COUNTER.total() - before;
    }
    let status = solver.status().unwrap();
    let clean = per_batch.iter().filter(|&&c| c == 0).count();
    let total: usize = per_batch.iter().sum();
    assert!(
        clean > 0 && total < BATCHES * 20 / 4,
        "allocations per batch of 20 steps: {per_batch:?} ({clean} batches without any)"
    );
    assert!(status.max_speed > 0.0);
}
