//! The capsule set of the paper's scene: sizes, forces at rest and deformed, parallel =
//! serial (no-allocation: tests/no_allocation.rs).

use membrane_proc::CapsuleSet;
use membrane_proc::bending::{BendingWorkspace, add_bending_forces};
use membrane_proc::strain::{NeoHookean, add_strain_forces};
use membrane_proc::volume::add_volume_forces;
use nalgebra::Vector3;

fn paper_scene(count: usize) -> protocol::scene::Scene {
    protocol::scene::paper_scene(count, 2.25, 0.01, 1, 10).unwrap()
}

/// ×0.93 along x, ×1.1 along z and a 2.5 % seeded wobble: every force term non-zero.
fn deform(set: &mut CapsuleSet) {
    set.stretch([0.93, 1.0, 1.1], 0.025, 7);
}

#[test]
fn the_paper_set_has_the_papers_size_and_rests_at_rest() {
    let mut set = CapsuleSet::from_scene(&paper_scene(38), 2).unwrap();
    assert_eq!(set.count(), 38);
    assert_eq!(set.positions.len(), 24_396);
    assert_eq!(set.reference.triangles.len(), 1280);
    let s = set.compute_forces().unwrap();
    // Round-off only: positions up to z ≈ 100 carry ~1e-14 relative error.
    let scale = 0.0222 * set.reference.total_area * 38.0;
    assert!(
        s.strain.abs() < 1e-12 * scale && s.volume.abs() < 1e-20,
        "{s:?}"
    );
    assert_eq!(s.repulsion.pairs, 0, "placement keeps a gap ≥ δ₀");
    // At rest only the (small, discretisation-level) bending force of a sphere remains.
    let scale = set.kappa_b / 64.0;
    let max = set.forces.iter().map(|f| f.norm()).fold(0.0, f64::max);
    assert!(
        max < 0.05 * scale,
        "max force at rest {max} vs 2κ_b/r³ ≈ {scale}"
    );
}

#[test]
fn assembled_forces_equal_the_terms_and_balance() {
    let mut set = CapsuleSet::from_scene(&paper_scene(6), 2).unwrap();
    deform(&mut set);
    let s = set.compute_internal_forces();
    assert!(s.strain > 0.0 && s.volume > 0.0 && s.bending > 0.0);
    // Capsule 3 computed alone with the module functions gives the same forces.
    let npc = set.nodes_per_capsule;
    let x = &set.positions[3 * npc..4 * npc];
    let mut f = vec![Vector3::zeros(); npc];
    let ks = match set.law {
        membrane_proc::Law::NeoHookean(l) => l.shear_modulus,
        membrane_proc::Law::Skalak(l) => l.shear_modulus,
    };
    add_strain_forces(&NeoHookean { shear_modulus: ks }, &set.reference, x, &mut f);
    add_volume_forces(set.kappa_v, &set.reference, x, &mut f);
    let mut ws = BendingWorkspace::new(npc);
    add_bending_forces(set.kappa_b, &set.reference.triangles, x, &mut ws, &mut f);
    for (a, b) in f.iter().zip(&set.forces[3 * npc..4 * npc]) {
        assert!((a - b).norm() <= 1e-14 * a.norm().max(1e-300), "{a} vs {b}");
    }
    // Strain and volume forces are internal: the net force of each capsule is (nearly) zero;
    // bending adds a discretisation-level residual only.
    for capsule in set.forces.chunks(npc) {
        let net: Vector3<f64> = capsule.iter().sum();
        let total: f64 = capsule.iter().map(|f| f.norm()).sum();
        assert!(
            net.norm() < 1e-2 * total,
            "net {} of Σ|F| {total}",
            net.norm()
        );
    }
}
