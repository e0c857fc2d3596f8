//! Force evaluations allocate nothing: a counting global allocator watches 20 evaluations of all
//! membrane forces of the paper's 38 capsules on 2 threads, without and with contact friction
//! (alone in this test binary, so that no other test's allocations are counted).

use membrane_proc::CapsuleSet;
use protocol::allocation_count::CountingAllocator;

#[global_allocator]
static COUNTER: CountingAllocator = CountingAllocator::new();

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
        let before = COUNTER.total();
        for _ in 0..20 {
            s.compute_forces().unwrap();
        }
        COUNTER.total() - before
    });
    assert_eq!(counted, 0, "{counted} allocations in 20 force evaluations");

    // With contact friction, capsules sliding past each other (springs loaded, opened and
    // forgotten): still nothing once the springs' table has its room.
    let mut scene = paper_scene(38);
    if let Some(c) = scene.capsules.as_mut() {
        c.friction = Some(protocol::scene::Friction::with_coefficient(0.5));
    }
    let mut set = CapsuleSet::from_scene(&scene, 2).unwrap();
    deform(&mut set);
    let npc = set.nodes_per_capsule;
    let counted = set.in_pool(|s| {
        s.compute_forces().unwrap();
        let before = COUNTER.total();
        let mut slid = 0;
        for _ in 0..20 {
            let summary = s.compute_forces().unwrap();
            slid += summary.friction.contacts;
            for (k, capsule) in s.positions.chunks_mut(npc).enumerate() {
                for p in capsule {
                    p.z += 0.01 * (k % 3) as f64;
                }
            }
        }
        assert!(slid > 0, "friction contacts were evaluated");
        COUNTER.total() - before
    });
    assert_eq!(
        counted, 0,
        "{counted} allocations in 20 force evaluations with friction"
    );
}
