//! Times each membrane force term separately for the paper's 38 capsules, one thread
//! (a tuning aid: which term dominates `clogsim bench membrane`).
use std::time::Instant;

use membrane_proc::CapsuleSet;
use membrane_proc::bending::{BendingWorkspace, add_bending_forces};
use membrane_proc::strain::{NeoHookean, add_strain_forces};
use membrane_proc::volume::add_volume_forces;
use nalgebra::Vector3;

fn main() {
    let scene = protocol::scene::paper_scene(38, 2.25, 0.01, 1, 1).expect("scene");
    let mut set = CapsuleSet::from_scene(&scene, 1).expect("set");
    set.stretch([0.93, 1.0, 1.1], 0.025, 7);
    let npc = set.nodes_per_capsule;
    let law = NeoHookean {
        shear_modulus: 0.0222,
    };
    let mut f = vec![Vector3::zeros(); npc];
    let mut ws = BendingWorkspace::new(npc);
    let reps = 20;
    let time = |name: &str, body: &mut dyn FnMut()| {
        body();
        let t = Instant::now();
        for _ in 0..reps {
            body();
        }
        let ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
        println!(
            "{name:>8}: {ms:.3} ms for 38 capsules ({:.1} ns/triangle)",
            ms * 1e6 / (38.0 * 1280.0)
        );
    };
    let (pos, reference, kb) = (set.positions.clone(), set.reference.clone(), set.kappa_b);
    time("strain", &mut || {
        for c in pos.chunks(npc) {
            add_strain_forces(&law, &reference, c, &mut f);
        }
    });
    time("volume", &mut || {
        for c in pos.chunks(npc) {
            add_volume_forces(1.0, &reference, c, &mut f);
        }
    });
    time("bending", &mut || {
        for c in pos.chunks(npc) {
            add_bending_forces(kb, &reference.triangles, c, &mut ws, &mut f);
        }
    });
}
