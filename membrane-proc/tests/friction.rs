//! Contact friction (`[capsules.friction]`, beyond the paper) on whole capsules: it is zero
//! until a contact slides, opposes the sliding, conserves momentum between capsules, acts only
//! tangentially at a wall, is capped by μ|F_n|, and its scene field is checked.

use membrane_proc::CapsuleSet;
use membrane_proc::friction::{Friction, FrictionStats};
use membrane_proc::repulsion::WALL_CONTACT;
use nalgebra::Vector3;
use protocol::scene::{Scene, parse_scene};

/// A 40 × 20 × 40 box (z periodic) with capsules of radius 4 at `centres`; `capsules` is put at
/// the end of the `[capsules]` table (e.g. a `[capsules.friction]` table).
fn scene(centres: &str, count: usize, capsules: &str) -> Result<Scene, String> {
    let text = format!(
        r#"name = "t"
[geometry]
length = 40
width = 40
height = 20
[fluid]
tau = 1.0
body_force = [0.0, 0.0, 1e-6]
[capsules.placement]
centres = {centres}
min_gap = 0.0
[run]
steps = 10
[capsules]
count = {count}
radius = 4.0
capillary_number = 0.01
{capsules}
"#
    );
    parse_scene(&text, "test.toml", "t", &[]).map_err(|e| e.to_string())
}

const FRICTION: &str = "[capsules.friction]\ncoefficient = 0.5";
/// μ and the default k_t = 16 ε̄/δ₀³ at ε̄ = 1e-3, δ₀ = 1.
const MU: f64 = 0.5;
const K_T: f64 = 16.0e-3;

/// Forces of the set with friction minus those of the same set without, after both moved by
/// `shift` applied to capsule `moved` (rigid translation) `steps` times, evaluating each time;
/// and the friction state after the last evaluation (its contacts).
fn friction_forces(
    centres: &str,
    count: usize,
    moved: usize,
    shift: Vector3<f64>,
    steps: usize,
) -> (Vec<Vector3<f64>>, usize, FrictionStats, Friction) {
    let with = scene(centres, count, FRICTION).unwrap();
    let without = scene(centres, count, "").unwrap();
    let mut a = CapsuleSet::from_scene(&with, 1).unwrap();
    let mut b = CapsuleSet::from_scene(&without, 1).unwrap();
    assert!(a.friction.is_some() && b.friction.is_none());
    let npc = a.nodes_per_capsule;
    let mut stats = FrictionStats::default();
    for step in 0..=steps {
        let sa = a.compute_forces().unwrap();
        b.compute_forces().unwrap();
        stats = sa.friction;
        if step == 0 {
            // New contacts have not slid: no friction at all, bit for bit.
            assert_eq!(a.forces, b.forces);
            assert!(sa.friction.contacts > 0);
        }
        if step < steps {
            for set in [&mut a, &mut b] {
                for p in &mut set.positions[moved * npc..(moved + 1) * npc] {
                    *p += shift;
                }
            }
        }
    }
    let d = a.forces.iter().zip(&b.forces).map(|(x, y)| x - y).collect();
    let friction = a.friction.take().unwrap();
    (d, npc, stats, friction)
}

#[test]
fn sliding_capsules_feel_equal_and_opposite_friction_against_the_motion() {
    // Two capsules side by side along x, membranes 0.6 apart, far from every wall; capsule 0
    // slides along z past capsule 1 by 0.001 per evaluation.
    let (d, npc, stats, friction) = friction_forces(
        "[[15.0, 10.0, 20.0], [23.6, 10.0, 20.0]]",
        2,
        0,
        Vector3::new(0.0, 0.0, 0.001),
        3,
    );
    let on = |k: usize| d[k * npc..(k + 1) * npc].iter().sum::<Vector3<f64>>();
    let (f0, f1) = (on(0), on(1));
    assert!(f0.z < 0.0 && f1.z > 0.0, "{f0:?} {f1:?}");
    // Newton's third law: the pair forces cancel to round-off.
    assert!((f0 + f1).norm() < 1e-12 * f0.norm(), "{f0:?} {f1:?}");
    // Each contact's spring holds at most the slide, ξ ≤ 0.003, and at most μ|F_n|.
    let contacts = &friction.contacts;
    assert_eq!(contacts.len(), stats.contacts);
    assert!(contacts.iter().all(|c| c.other < WALL_CONTACT));
    let bound: f64 = contacts
        .iter()
        .map(|c| (K_T * 0.003).min(MU * c.normal_force))
        .sum();
    assert!(
        -f0.z <= bound * (1.0 + 1e-9) && -f0.z > 0.3 * bound,
        "Σ F_z = {} against {bound}",
        f0.z
    );
    // Contacts near the edge of the range (F_n → 0) slide, those pressed harder stick.
    assert!(
        stats.sliding > 0 && stats.sliding < stats.contacts,
        "{stats:?}"
    );
}

#[test]
fn at_a_wall_friction_is_tangential_and_follows_the_law_contact_by_contact() {
    for (shift, steps) in [(0.01, 2), (0.2, 10)] {
        // One capsule 0.5 above the floor (y = −0.5), sliding along z.
        let (d, _, stats, friction) = friction_forces(
            "[[20.0, 4.0, 20.0]]",
            1,
            0,
            Vector3::new(0.0, 0.0, shift),
            steps,
        );
        // The floor's normal is exactly y: the friction has no y component at all.
        assert!(d.iter().all(|f| f.y == 0.0));
        // Each contact: F_z = −min(k_t · slide, μ |F_n|), F_n unchanged by a slide along z.
        let slide = shift * steps as f64;
        let mut expected = vec![0.0; d.len()];
        for c in &friction.contacts {
            assert!(c.other >= WALL_CONTACT && c.normal == [0.0, 1.0, 0.0]);
            expected[c.node as usize] -= (K_T * slide).min(MU * c.normal_force);
        }
        for (f, e) in d.iter().zip(&expected) {
            assert!(
                (f.z - e).abs() <= 1e-9 * e.abs() + 1e-18 && f.x.abs() < 1e-18,
                "{f:?} vs {e}"
            );
        }
        let sliding = friction
            .contacts
            .iter()
            .filter(|c| K_T * slide > MU * c.normal_force)
            .count();
        assert_eq!(stats.sliding, sliding, "{stats:?}");
        if shift > 0.1 {
            assert_eq!(
                stats.sliding, stats.contacts,
                "a long slide reaches every cap"
            );
        }
    }
}

#[test]
fn pressing_straight_onto_a_wall_gives_no_friction() {
    // The slide is along the floor's normal: nothing tangential to load a spring.
    let (d, _, stats, _) = friction_forces(
        "[[20.0, 4.0, 20.0]]",
        1,
        0,
        Vector3::new(0.0, -0.05, 0.0),
        2,
    );
    assert!(stats.contacts > 0);
    assert!(
        d.iter().all(|f| *f == Vector3::zeros()),
        "{:?}",
        d.iter().find(|f| **f != Vector3::zeros())
    );
}

#[test]
fn friction_can_be_kept_to_the_walls_or_to_the_capsules() {
    let slide = |centres: &str, count: usize, kind: &str| {
        let with = scene(
            centres,
            count,
            &format!("{FRICTION}\ncontacts = \"{kind}\""),
        )
        .unwrap();
        let without = scene(centres, count, "").unwrap();
        let (mut a, mut b) = (
            CapsuleSet::from_scene(&with, 1).unwrap(),
            CapsuleSet::from_scene(&without, 1).unwrap(),
        );
        let npc = a.nodes_per_capsule;
        let mut evaluated = 0;
        for _ in 0..3 {
            evaluated += a.compute_forces().unwrap().friction.contacts;
            b.compute_forces().unwrap();
            for set in [&mut a, &mut b] {
                for p in &mut set.positions[..npc] {
                    p.z += 0.01;
                }
            }
        }
        (a.forces == b.forces, evaluated)
    };
    let floor = "[[20.0, 4.0, 20.0]]";
    let pair = "[[15.0, 10.0, 20.0], [23.6, 10.0, 20.0]]";
    assert_eq!(
        slide(floor, 1, "capsules"),
        (true, 0),
        "no capsule pair: nothing"
    );
    assert_eq!(
        slide(pair, 2, "walls"),
        (true, 0),
        "no wall contact: nothing"
    );
    let (same, n) = slide(floor, 1, "walls");
    assert!(!same && n > 0);
    let (same, n) = slide(pair, 2, "capsules");
    assert!(!same && n > 0);
    let e = scene(floor, 1, &format!("{FRICTION}\ncontacts = \"blocks\"")).unwrap_err();
    assert!(e.contains("contacts") && e.contains("walls"), "{e}");
}

#[test]
fn springs_follow_the_capsules_that_stay_when_one_leaves() {
    // Capsules 0 and 2 on the floor, 1 in the open; capsule 0 leaves after one slide: the
    // springs of capsule 2 (renumbered) keep their load, bit for bit against a set that never
    // had capsule 0.
    let three = "[[8.0, 4.0, 20.0], [20.0, 10.0, 20.0], [32.0, 4.0, 20.0]]";
    let two = "[[20.0, 10.0, 20.0], [32.0, 4.0, 20.0]]";
    let mut a = CapsuleSet::from_scene(&scene(three, 3, FRICTION).unwrap(), 1).unwrap();
    let mut b = CapsuleSet::from_scene(&scene(two, 2, FRICTION).unwrap(), 1).unwrap();
    let npc = a.nodes_per_capsule;
    for _ in 0..2 {
        a.compute_forces().unwrap();
        b.compute_forces().unwrap();
        for p in &mut a.positions[2 * npc..] {
            p.z += 0.01;
        }
        for p in &mut b.positions[npc..] {
            p.z += 0.01;
        }
    }
    a.retain_capsules(&[false, true, true]);
    assert_eq!(a.positions, b.positions);
    a.compute_forces().unwrap();
    b.compute_forces().unwrap();
    assert_eq!(a.forces, b.forces);
    assert!(a.forces[npc..].iter().any(|f| f.z < 0.0));
}

#[test]
fn the_scene_field_is_checked() {
    let one = "[[20.0, 10.0, 20.0]]";
    let s = scene(
        one,
        1,
        "[capsules.friction]\ncoefficient = 0.3\nstiffness = 0.002",
    )
    .unwrap();
    let f = s.capsules.as_ref().unwrap().friction.unwrap();
    assert_eq!((f.coefficient, f.stiffness), (0.3, Some(0.002)));
    assert_eq!(f.stiffness_for(1e-3, 1.0), 0.002);
    assert_eq!(
        s.capsules.as_ref().unwrap().friction.unwrap().coefficient,
        0.3
    );
    let default = scene(one, 1, FRICTION)
        .unwrap()
        .capsules
        .unwrap()
        .friction
        .unwrap();
    assert_eq!(default.stiffness_for(1e-3, 1.0), K_T);
    // Absent: no friction, and the scene serialises without the table (old scenes hash alike).
    let plain = scene(one, 1, "").unwrap();
    assert!(plain.capsules.as_ref().unwrap().friction.is_none());
    assert!(!protocol::scene::scene_to_toml(&plain).contains("friction"));
    assert!(
        CapsuleSet::from_scene(&plain, 1)
            .unwrap()
            .friction
            .is_none()
    );
    // μ = 0 is friction off.
    let zero = scene(one, 1, "[capsules.friction]\ncoefficient = 0.0").unwrap();
    assert!(CapsuleSet::from_scene(&zero, 1).unwrap().friction.is_none());
    for (bad, field) in [
        (
            "[capsules.friction]\ncoefficient = -0.1",
            "capsules.friction.coefficient",
        ),
        (
            "[capsules.friction]\ncoefficient = 0.5\nstiffness = 0.0",
            "capsules.friction.stiffness",
        ),
        ("[capsules.friction]\ncoefficent = 0.5", "coefficent"),
        (
            "wall_repulsion = \"solid-nodes\"\n[capsules.friction]\ncoefficient = 0.5",
            "capsules.friction",
        ),
    ] {
        let e = scene(one, 1, bad).unwrap_err();
        assert!(e.contains(field), "{bad}: {e}");
    }
}
