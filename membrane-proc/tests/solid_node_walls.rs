//! Wall repulsion measured from the solid lattice nodes (`wall_repulsion = "solid-nodes"`):
//! forces against the energy they derive from, a value worked out by hand, the corrugation
//! along a block face, and the scene field.

use membrane_proc::placement::Rng;
use membrane_proc::repulsion::{Repulsion, RepulsionWorkspace, Walls, add_repulsion};
use nalgebra::Vector3;
use protocol::scene::{ConstrictionBlocks, WallRepulsion, parse_scene};

/// The box of the tests: 20 × 15 × 84 nodes, z periodic, a constriction of width D = 10 over
/// z ∈ [44, 54) (left = 5: solid block nodes x ∈ [0, 4] and [15, 19]).
const SIZE: [usize; 3] = [20, 15, 84];
const PERIODIC: [bool; 3] = [false, false, true];
const CONSTRICTION: (usize, usize, usize) = (44, 10, 10);
const STRENGTH: f64 = 1.0e-3;

fn walls() -> Walls {
    let (start, length, d) = CONSTRICTION;
    let blocks = ConstrictionBlocks::new(SIZE[0], start, length, d);
    Walls::new(SIZE, PERIODIC, Some(blocks))
}

fn solid_node_law() -> Repulsion {
    Repulsion::new(STRENGTH, 1.0).with_wall(WallRepulsion::SolidNodes)
}

/// The solid nodes of the test box, written out independently of `Walls`: beyond the outermost
/// fluid nodes in x and y, and the two blocks.
fn is_solid(i: i64, j: i64, k: i64) -> bool {
    let (start, length, d) = CONSTRICTION;
    let left = ((SIZE[0] - d) / 2) as i64;
    let k = k.rem_euclid(SIZE[2] as i64);
    i < 0
        || i >= SIZE[0] as i64
        || j < 0
        || j >= SIZE[1] as i64
        || ((start as i64..(start + length) as i64).contains(&k)
            && (i < left || i >= left + d as i64))
}

/// E(p) = Σ_q U(|p − q|) over every solid node within δ₀ = 1, U(d) = ε̄ (1/d + d − 2), by a
/// search over a generous cube of lattice points.
fn energy(p: Vector3<f64>) -> f64 {
    let mut e = 0.0;
    for k in (p.z.floor() as i64 - 2)..=(p.z.floor() as i64 + 3) {
        for j in (p.y.floor() as i64 - 2)..=(p.y.floor() as i64 + 3) {
            for i in (p.x.floor() as i64 - 2)..=(p.x.floor() as i64 + 3) {
                let d = (p - Vector3::new(i as f64, j as f64, k as f64)).norm();
                if d < 1.0 && is_solid(i, j, k) {
                    e += STRENGTH * (1.0 / d + d - 2.0);
                }
            }
        }
    }
    e
}

fn force(rep: &Repulsion, p: Vector3<f64>) -> Vector3<f64> {
    let mut ws = RepulsionWorkspace::new(1, 1);
    let mut f = vec![Vector3::zeros(); 1];
    add_repulsion(rep, &walls(), &[p], 1, &mut ws, &mut f).unwrap();
    f[0]
}

/// F = −∇E by central differences at seeded random points near a block face, a block edge,
/// the channel walls and the opening's side faces, wherever the nearest solid node is more
/// than the clamp distance away.
#[test]
fn force_is_minus_gradient_of_energy() {
    let rep = solid_node_law();
    let mut rng = Rng::new(20261222);
    // Boxes [lo, hi] that straddle the first layer of solid nodes, where the law acts.
    let regions = [
        ([0.0, 2.0, 42.0], [14.0, 13.0, 43.99]), // in front of the block faces (z = 43.5)
        ([3.5, 1.0, 42.5], [5.9, 14.0, 44.9]), // around the left block's edge at x = 4.5, z = 43.5
        ([5.0, 1.0, 45.0], [5.99, 14.0, 52.0]), // beside the opening's left face x = 4.5
        ([1.0, -0.4, 10.0], [18.0, 0.49, 30.0]), // over the bottom wall y = −0.5
        ([18.5, 3.0, 10.0], [19.45, 12.0, 30.0]), // beside the wall x = 19.5
    ];
    let h = 1e-6;
    let mut checked = 0;
    for (lo, hi) in regions {
        for _ in 0..400 {
            let p = Vector3::new(
                rng.uniform(lo[0], hi[0]),
                rng.uniform(lo[1], hi[1]),
                rng.uniform(lo[2], hi[2]),
            );
            // Past the first solid layer the law pushes out through the surface instead.
            if walls().distance(&p, 1.0).is_some_and(|(d, _)| d < -0.5) {
                continue;
            }
            // Stay clear of the clamp, where the force is capped.
            let nearest = (-1..=1)
                .flat_map(|a| (-1..=1).flat_map(move |b| (-1..=1).map(move |c| (a, b, c))))
                .filter_map(|(a, b, c)| {
                    let q = Vector3::new(
                        p.x.round() + a as f64,
                        p.y.round() + b as f64,
                        p.z.round() + c as f64,
                    );
                    is_solid(q.x as i64, q.y as i64, q.z as i64).then(|| (p - q).norm())
                })
                .fold(f64::INFINITY, f64::min);
            if nearest < 0.15 {
                continue;
            }
            let mut grad = Vector3::zeros();
            for a in 0..3 {
                let mut e = Vector3::zeros();
                e[a] = h;
                grad[a] = (energy(p + e) - energy(p - e)) / (2.0 * h);
            }
            let f = force(&rep, p);
            let scale = f.norm().max(grad.norm()).max(1e-12);
            assert!(
                (f + grad).norm() <= 1e-6 * scale + 1e-12,
                "p = {p:?}: F = {f:?}, −∇E = {:?}",
                -grad
            );
            if f.norm() > 0.0 {
                checked += 1;
            }
        }
    }
    assert!(checked > 400, "only {checked} points felt a force");
}

/// One point worked out by hand: 0.1 in front of the left block's face (z = 43.4, the first
/// solid layer at z = 44), a quarter node right of the solid column x = 2, on a row y = 7.
/// Within δ₀ = 1 are (2, 7, 44) at √(0.25² + 0.6²) = 0.65 and (3, 7, 44) at √(0.75² + 0.6²) =
/// 0.9605; every other solid node is farther.
#[test]
fn value_worked_by_hand() {
    let p = Vector3::new(2.25, 7.0, 43.4);
    let mut expected = Vector3::zeros();
    for q in [Vector3::new(2.0, 7.0, 44.0), Vector3::new(3.0, 7.0, 44.0)] {
        let r = p - q;
        let d = r.norm();
        expected += r / d * STRENGTH * (1.0 / (d * d) - 1.0);
    }
    // Written out: (2,7,44) gives 1e-3·(1/0.4225 − 1) = 1.3669e-3 along (0.25, 0, −0.6)/0.65;
    // (3,7,44) gives 1e-3·(1/0.9225 − 1) = 8.401e-5 along (−0.75, 0, −0.6)/0.9605.
    let by_hand = Vector3::new(
        1.3669e-3 * 0.25 / 0.65 - 8.401e-5 * 0.75 / 0.9605,
        0.0,
        -1.3669e-3 * 0.6 / 0.65 - 8.401e-5 * 0.6 / 0.9605,
    );
    assert!((expected - by_hand).norm() < 1e-4 * expected.norm());
    let f = force(&solid_node_law(), p);
    assert!(
        (f - expected).norm() < 1e-12,
        "F = {f:?}, expected {expected:?}"
    );
    // The surface law at the same point: 0.1 from the face, straight back along −z.
    let surface = force(&Repulsion::new(STRENGTH, 1.0), p);
    let along = STRENGTH * (1.0 / 0.01 - 1.0);
    assert!((surface - Vector3::new(0.0, 0.0, -along)).norm() < 1e-12 * along);
}

/// Along a block face the solid-node law is corrugated with period 1: at a fixed height the
/// tangential force vanishes over a solid column and midway between two, and between them
/// pushes away from the nearer column; the surface law has no tangential force at all.
#[test]
fn corrugated_along_a_block_face() {
    let rep = solid_node_law();
    let z = 43.45; // 0.05 in front of the face, 0.55 from the first solid layer
    let mut profile = Vec::new();
    for step in 0..=40 {
        let x = 1.0 + step as f64 * 0.05; // x ∈ [1, 3], columns at 1, 2, 3
        let f = force(&rep, Vector3::new(x, 7.3, z));
        profile.push((x, f.x));
        assert!(f.z < 0.0, "x = {x}: the face must push upstream, F = {f:?}");
    }
    for (x, fx) in &profile {
        let phase = x - x.floor();
        let expected_sign = if phase.abs() < 1e-9 || (phase - 0.5).abs() < 1e-9 {
            0.0
        } else if phase < 0.5 {
            1.0 // right of a column: pushed further right
        } else {
            -1.0
        };
        if expected_sign == 0.0 {
            assert!(fx.abs() < 1e-15, "x = {x}: F_x = {fx}");
        } else {
            assert!(fx * expected_sign > 1e-6, "x = {x}: F_x = {fx}");
        }
        // Period 1.
        if let Some((_, g)) = profile.iter().find(|(x2, _)| (x2 - x - 1.0).abs() < 1e-9) {
            assert!((fx - g).abs() < 1e-15, "x = {x}: {fx} vs {g}");
        }
    }
    // Against the normal push the tangential force is large: max |F_x| / |F_z| over the period.
    let ratio = profile
        .iter()
        .map(|(x, fx)| fx.abs() / force(&rep, Vector3::new(*x, 7.3, z)).z.abs())
        .fold(0.0, f64::max);
    assert!(ratio > 0.3, "max |F_x|/|F_z| = {ratio}");
    let smooth = force(&Repulsion::new(STRENGTH, 1.0), Vector3::new(1.3, 7.3, z));
    assert_eq!(smooth.x, 0.0);
}

/// The default stays the surface law, and the scene field reads both spellings and rejects
/// others with a message naming the field and the choices.
#[test]
fn scene_field() {
    let base = |extra: &str| {
        format!(
            r#"name = "t"
[geometry]
length = 84
width = 20
height = 15
[fluid]
tau = 1.0
body_force = [0.0, 0.0, 1e-6]
[capsules]
count = 1
radius = 4.0
capillary_number = 0.01
{extra}
[capsules.placement]
centres = [[10.0, 7.0, 20.0]]
[run]
steps = 10
"#
        )
    };
    let default = parse_scene(&base(""), "test.toml", "t", &[]).unwrap();
    assert_eq!(
        default.capsules.as_ref().unwrap().wall_repulsion,
        WallRepulsion::Surface
    );
    let solid = parse_scene(
        &base(r#"wall_repulsion = "solid-nodes""#),
        "test.toml",
        "t",
        &[],
    )
    .unwrap();
    assert_eq!(
        solid.capsules.as_ref().unwrap().wall_repulsion,
        WallRepulsion::SolidNodes
    );
    let err = parse_scene(&base(r#"wall_repulsion = "nodes""#), "test.toml", "t", &[])
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("wall_repulsion") && err.contains("solid-nodes"),
        "{err}"
    );
}
