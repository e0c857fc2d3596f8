//! The lattice of a scene: the constriction blocks are solid exactly where SPEC.md §1 puts them,
//! written out here by hand for the paper channel (W = 50, D/d = 1.25 with r = 4: D = 10, so
//! solid x ∈ [0, 20) and [30, 50), z ∈ [100, 150), every y).

use fluid_proc::Lattice;
use protocol::scene::paper_scene;

#[test]
fn the_paper_blocks_are_solid_and_nothing_else() {
    let scene = paper_scene(38, 1.25, 0.1, 1, 10).unwrap();
    let l = Lattice::from_scene(&scene);
    let expected = |x: usize, z: usize| (100..150).contains(&z) && !(20..30).contains(&x);
    let mut solid = 0;
    for z in 0..300 {
        for y in 0..15 {
            for x in 0..50 {
                let s = l.solid[l.index(x, y, z)];
                assert_eq!(s, expected(x, z), "node ({x}, {y}, {z})");
                solid += usize::from(s);
            }
        }
    }
    assert_eq!(solid, 40 * 15 * 50);
}

#[test]
fn an_opening_as_wide_as_the_channel_leaves_no_solid_node() {
    let scene = paper_scene(38, 6.25, 0.1, 1, 10).unwrap();
    let l = Lattice::from_scene(&scene);
    assert!(!l.solid.iter().any(|&s| s));
}
