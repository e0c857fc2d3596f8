//! Repulsion (cutoff, formula, Newton's third law, cell list against brute force, walls),
//! placement (reproducible, no overlap, gaps, overcrowding) and health checks.

use membrane_proc::health::{HealthLimits, HealthProblem, check_capsule};
use membrane_proc::icosphere;
use membrane_proc::placement::{
    PlacementError, PlacementOptions, Rng, place_capsules, place_capsules_with,
};
use membrane_proc::repulsion::{
    Repulsion, RepulsionStats, RepulsionWorkspace, Walls, add_repulsion, add_repulsion_brute_force,
};
use nalgebra::Vector3;
use protocol::allocation_count::{self, CountingAllocator};
use protocol::scene::{Scene, parse_scene};

// ---------------------------------------------------------------------------------------------
// A per-thread allocation count (tests run on several threads).

#[global_allocator]
static COUNTER: CountingAllocator = CountingAllocator::new();

fn allocations() -> usize {
    allocation_count::this_thread()
}

// ---------------------------------------------------------------------------------------------
// Scenes and configurations.

/// The paper's channel (300 × 50 × 15, constriction z ∈ [100, 150) of width `d`), 38 capsules of
/// radius 4 in z ∈ [0, 100] with gap 1, plus `extra` override lines.
fn paper_scene(opening: usize, extra: &[&str]) -> Scene {
    let text = format!(
        r#"
[geometry]
length = 300
width = 50
height = 15
[geometry.constriction]
start = 100
length = 50
width = {opening}
[fluid]
tau = 1.0
body_force = [0.0, 0.0, 2.22e-6]
[capsules]
count = 38
radius = 4.0
capillary_number = 0.1
[capsules.placement]
region_z = [0.0, 100.0]
min_gap = 1.0
seed = 1
[run]
steps = 1
"#
    );
    let overrides: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    match parse_scene(&text, "test", "test", &overrides) {
        Ok(s) => s,
        Err(e) => panic!("test scene: {e}"),
    }
}

fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
    Vector3::new(x, y, z)
}

/// Open space: every axis periodic and large, no walls.
fn open_space() -> Walls {
    Walls::new([1000, 1000, 1000], [true, true, true], None)
}

fn run_both(
    rep: &Repulsion,
    walls: &Walls,
    x: &[Vector3<f64>],
    npc: usize,
) -> (
    Vec<Vector3<f64>>,
    RepulsionStats,
    Vec<Vector3<f64>>,
    RepulsionStats,
) {
    let mut ws = RepulsionWorkspace::new(x.len() / npc, npc);
    let mut fc = vec![Vector3::zeros(); x.len()];
    let sc = add_repulsion(rep, walls, x, npc, &mut ws, &mut fc).unwrap();
    let mut fb = vec![Vector3::zeros(); x.len()];
    let sb = add_repulsion_brute_force(rep, walls, x, npc, &mut fb).unwrap();
    (fc, sc, fb, sb)
}

fn assert_same(fc: &[Vector3<f64>], sc: &RepulsionStats, fb: &[Vector3<f64>], sb: &RepulsionStats) {
    let scale = fb.iter().map(|f| f.norm()).fold(0.0, f64::max);
    assert!(scale > 0.0, "configuration without any force");
    for (k, (a, b)) in fc.iter().zip(fb).enumerate() {
        assert!(
            (a - b).norm() <= 1e-12 * scale,
            "node {k}: cell list {a:?} vs brute force {b:?}"
        );
    }
    assert_eq!(sc.pairs, sb.pairs);
    assert_eq!(sc.wall_contacts, sb.wall_contacts);
    assert_eq!(sc.clamped, sb.clamped);
    assert!((sc.min_pair_distance - sb.min_pair_distance).abs() < 1e-12);
    assert_eq!(sc.min_wall_distance, sb.min_wall_distance);
}

// ---------------------------------------------------------------------------------------------
// Repulsion.

/// Two single-node "capsules" at distance d: F = ε̄[(1/d)² − 1] d̂ on one, the opposite on the
/// other, exactly zero from d = δ₀ on (a missing cutoff would attract at d = 1.2).
#[test]
fn node_repulsion_cutoff_and_formula() {
    let rep = Repulsion::new(2.0e-3, 1.0);
    let walls = open_space();
    let dir = v(1.0, 2.0, -2.0) / 3.0;
    for d in [0.15, 0.3, 0.5, 0.77, 0.99, 1.0, 1.01, 1.2, 1.9] {
        let x = [v(500.0, 500.0, 500.0), v(500.0, 500.0, 500.0) + dir * d];
        let mut ws = RepulsionWorkspace::new(2, 1);
        let mut f = vec![Vector3::zeros(); 2];
        let s = add_repulsion(&rep, &walls, &x, 1, &mut ws, &mut f).unwrap();
        if d < 1.0 {
            let expected = 2.0e-3 * (1.0 / (d * d) - 1.0);
            assert!((rep.magnitude(d) - expected).abs() < 1e-15);
            assert!(
                (f[1] - dir * expected).norm() < 1e-9 * expected,
                "d = {d}: {:?}",
                f[1]
            );
            assert!((f[0] + dir * expected).norm() < 1e-9 * expected);
            assert_eq!(s.pairs, 1);
            assert!((s.min_pair_distance - d).abs() < 1e-12);
        } else {
            assert_eq!(rep.magnitude(d), 0.0);
            assert_eq!(f[0], Vector3::zeros(), "d = {d}");
            assert_eq!(f[1], Vector3::zeros(), "d = {d}");
            assert_eq!(s.pairs, 0);
            assert_eq!(s.min_pair_distance, f64::INFINITY);
        }
    }
    // A range other than 1 enters through (1/δ₀)².
    let rep2 = Repulsion::new(1.0, 2.0);
    assert!((rep2.magnitude(1.0) - 0.75).abs() < 1e-15);
    assert_eq!(rep2.magnitude(2.0), 0.0);
    // Clamp: below min_distance the force stays at its value there.
    assert_eq!(rep.magnitude(0.01), rep.magnitude(rep.min_distance));
}

/// Distance to a plane wall: the formula along +x at x = −0.5 + d, nothing at d ≥ δ₀.
#[test]
fn wall_repulsion_cutoff_and_formula() {
    let rep = Repulsion::new(1.0e-3, 1.0);
    let walls = Walls::new([50, 15, 300], [false, false, true], None);
    for d in [0.2, 0.6, 0.95, 1.0, 1.3] {
        let x = [v(-0.5 + d, 7.0, 20.0)];
        let mut ws = RepulsionWorkspace::new(1, 1);
        let mut f = vec![Vector3::zeros(); 1];
        let s = add_repulsion(&rep, &walls, &x, 1, &mut ws, &mut f).unwrap();
        if d < 1.0 {
            let expected = 1.0e-3 * (1.0 / (d * d) - 1.0);
            assert!(
                (f[0] - v(expected, 0.0, 0.0)).norm() < 1e-12 * expected,
                "d = {d}"
            );
            assert_eq!(s.wall_contacts, 1);
            assert!((s.min_wall_distance - d).abs() < 1e-12);
        } else {
            assert_eq!(f[0], Vector3::zeros(), "d = {d}");
            assert_eq!(s.wall_contacts, 0);
        }
    }
    // The far walls: x = W − 0.5 pushes along −x, y = H − 0.5 along −y.
    let x = [v(49.5 - 0.5, 14.5 - 0.25, 20.0)];
    let mut ws = RepulsionWorkspace::new(1, 1);
    let mut f = vec![Vector3::zeros(); 1];
    add_repulsion(&rep, &walls, &x, 1, &mut ws, &mut f).unwrap();
    let (fx, fy) = (1.0e-3 * (4.0 - 1.0), 1.0e-3 * (16.0 - 1.0));
    assert!((f[0] - v(-fx, -fy, 0.0)).norm() < 1e-12);
}

/// Random overlapping capsules: the capsule–capsule forces sum to zero (equal and opposite),
/// while individual forces are large.
#[test]
fn newtons_third_law() {
    let rep = Repulsion::new(1.0e-3, 1.0);
    let walls = open_space();
    let mesh = icosphere(2, 2.0).unwrap();
    let npc = mesh.nodes.len();
    let mut rng = Rng::new(7);
    let mut x = Vec::new();
    for _ in 0..6 {
        let c = v(
            rng.uniform(498.0, 502.0),
            rng.uniform(498.0, 502.0),
            rng.uniform(498.0, 502.0),
        );
        x.extend(mesh.nodes.iter().map(|p| p + c));
    }
    let mut ws = RepulsionWorkspace::new(6, npc);
    let mut f = vec![Vector3::zeros(); x.len()];
    let s = add_repulsion(&rep, &walls, &x, npc, &mut ws, &mut f).unwrap();
    assert!(s.pairs > 100, "{s:?}");
    let total: Vector3<f64> = f.iter().sum();
    let largest = f.iter().map(|f| f.norm()).fold(0.0, f64::max);
    assert!(largest > 1e-3);
    assert!(
        total.norm() < 1e-12 * largest * x.len() as f64,
        "Σ F = {total:?}"
    );
    // Per capsule the forces do not vanish: the test is not trivially satisfied.
    let first: Vector3<f64> = f[..npc].iter().sum();
    assert!(first.norm() > 1e-6);
}

/// Cell list against all pairs on random clouds: the paper's channel with capsules straddling
/// the periodic z ends (unwrapped coordinates, z < 0 and z > L) and nodes crowded around the
/// block edges, in and out of the solid; small periodic boxes (1 and 2 cells along an axis);
/// and a periodic x.
#[test]
fn cell_list_matches_brute_force() {
    let rep = Repulsion::new(1.0e-3, 1.0);
    let scene = paper_scene(10, &[]);
    let channel = Walls::from_scene(&scene).unwrap();
    for seed in 0..6u64 {
        let mut rng = Rng::new(seed);
        let npc = 7;
        let mut x = Vec::new();
        for k in 0..60 {
            // Cluster centres: near the periodic ends, the block corners, the walls, anywhere.
            let c = match k % 5 {
                0 => v(
                    rng.uniform(0.0, 49.0),
                    rng.uniform(0.0, 14.0),
                    rng.uniform(-1.5, 1.5),
                ),
                1 => v(
                    rng.uniform(0.0, 49.0),
                    rng.uniform(0.0, 14.0),
                    rng.uniform(298.0, 301.0),
                ),
                2 => v(
                    [19.5, 29.5][rng.below(2) as usize] + rng.uniform(-1.0, 1.0),
                    rng.uniform(-0.5, 14.5),
                    [99.5, 149.5][rng.below(2) as usize] + rng.uniform(-1.0, 1.0),
                ),
                3 => v(
                    rng.uniform(-0.8, 1.0),
                    rng.uniform(-0.8, 1.0),
                    rng.uniform(0.0, 300.0),
                ),
                _ => v(
                    rng.uniform(0.0, 49.0),
                    rng.uniform(0.0, 14.0),
                    rng.uniform(90.0, 160.0),
                ),
            };
            for _ in 0..npc {
                x.push(
                    c + v(
                        rng.uniform(-1.2, 1.2),
                        rng.uniform(-1.2, 1.2),
                        rng.uniform(-1.2, 1.2),
                    ),
                );
            }
        }
        // Shuffle, so that each cluster mixes nodes of many capsules (node k is in capsule k / 7).
        for k in (1..x.len()).rev() {
            let j = rng.below(k as u64 + 1) as usize;
            x.swap(k, j);
        }
        let (fc, sc, fb, sb) = run_both(&rep, &channel, &x, npc);
        assert!(
            sc.pairs > 50 && sc.wall_contacts > 50,
            "seed {seed}: {sc:?}"
        );
        // The wrap is exercised: some pair crosses the periodic z boundary.
        let crosses = (0..x.len()).any(|i| {
            (0..x.len()).any(|j| {
                i / npc != j / npc && (x[i].z - x[j].z).abs() > 150.0 && {
                    let mut d = x[i] - x[j];
                    d.z -= 300.0 * (d.z / 300.0).round();
                    d.norm() < 1.0
                }
            })
        });
        assert!(crosses, "seed {seed}: no pair across the periodic boundary");
        assert_same(&fc, &sc, &fb, &sb);
    }
    // Small periodic boxes: 2.5 → 2 cells, 1.5 → 1 cell, 7 → 7 cells; periodic x with walls in y.
    for (size, periodic, seed) in [
        ([3usize, 7, 2], [true, true, true], 11u64),
        ([1, 20, 9], [true, false, true], 12),
        ([6, 2, 30], [true, false, true], 13),
    ] {
        let walls = Walls::new(size, periodic, None);
        let mut rng = Rng::new(seed);
        let x: Vec<Vector3<f64>> = (0..400)
            .map(|_| {
                v(
                    rng.uniform(-3.0, size[0] as f64 + 3.0),
                    rng.uniform(-0.5, size[1] as f64 - 0.5),
                    rng.uniform(-3.0, size[2] as f64 + 3.0),
                )
            })
            .collect();
        let (fc, sc, fb, sb) = run_both(&rep, &walls, &x, 4);
        assert_same(&fc, &sc, &fb, &sb);
    }
}

/// Real (icosphere) capsules, so that the bounding-box culling is active: pairs touching across
/// the periodic z end (unwrapped coordinates beyond 0 and L, and one capsule wrapped node by
/// node), at the block edges and walls, and across a periodic x: cell list = brute force.
#[test]
fn culled_cell_list_matches_brute_force_across_periodic_ends_and_blocks() {
    let rep = Repulsion::new(1.0e-3, 1.0);
    let mesh = icosphere(2, 3.0).unwrap();
    let npc = mesh.nodes.len();
    let channel = Walls::from_scene(&paper_scene(10, &[]));
    let channel = channel.unwrap();
    let x_periodic = Walls::new([30, 15, 60], [true, false, true], None);
    for seed in 0..5u64 {
        let mut rng = Rng::new(100 + seed);
        let mut jitter = || {
            v(
                rng.uniform(-0.1, 0.1),
                rng.uniform(-0.1, 0.1),
                rng.uniform(-0.1, 0.1),
            )
        };
        // Gap of the unjittered pairs: 0.2 (centre distances 6.2), jitter ±0.1 per coordinate.
        let centres = [
            v(10.0, 7.0, 298.5),         // spans z ∈ [295.5, 301.5]
            v(10.0, 7.0, 304.7 - 300.0), // touches the first through z = 300
            v(16.2, 7.0, 298.5),         // touches the first
            v(30.0, 7.0, 0.2),           // wrapped node by node below
            v(30.0, 7.0, 6.4),
            v(16.0 + 3.2, 7.0, 99.5 - 3.2), // at the left block's entrance edge
            v(25.4, 7.0, 99.5 - 3.2),       // beside it, at the opening
            v(33.0, 11.0, 150.0),           // at the right block's exit edge and the ceiling
            v(39.2, 11.0, 150.0),
        ];
        let mut x = Vec::new();
        for (k, c) in centres.iter().enumerate() {
            let c = c + jitter();
            x.extend(mesh.nodes.iter().map(|p| {
                let mut q = p + c;
                if k == 3 {
                    q.z = q.z.rem_euclid(300.0);
                }
                q
            }));
        }
        let (fc, sc, fb, sb) = run_both(&rep, &channel, &x, npc);
        assert!(sc.pairs > 20 && sc.wall_contacts > 5, "seed {seed}: {sc:?}");
        assert_same(&fc, &sc, &fb, &sb);
        // Each touching pair contributes: every capsule feels a force.
        for k in 0..centres.len() {
            let f: f64 = fc[k * npc..(k + 1) * npc].iter().map(|f| f.norm()).sum();
            assert!(f > 0.0, "seed {seed}: capsule {k} feels nothing");
        }

        // Periodic x (30 wide): capsules touching across x = 0.
        let centres = [
            v(1.0, 7.0, 30.0),
            v(-5.2 + 30.0, 7.0, 30.0),
            v(1.0, 7.0, 36.2),
        ];
        let mut x = Vec::new();
        for c in &centres {
            let c = c + jitter();
            x.extend(mesh.nodes.iter().map(|p| p + c));
        }
        let (fc, sc, fb, sb) = run_both(&rep, &x_periodic, &x, npc);
        assert!(sc.pairs > 10, "seed {seed}: {sc:?}");
        assert_same(&fc, &sc, &fb, &sb);
    }
}

/// Block faces and edges and the channel walls push into the fluid; beyond δ₀ nothing.
#[test]
fn wall_forces_point_into_the_fluid_and_vanish_beyond_range() {
    let rep = Repulsion::new(1.0e-3, 1.0);
    let scene = paper_scene(10, &[]);
    let walls = Walls::from_scene(&scene).unwrap();
    let force = |p: Vector3<f64>| {
        let mut ws = RepulsionWorkspace::new(1, 1);
        let mut f = vec![Vector3::zeros(); 1];
        add_repulsion(&rep, &walls, &[p], 1, &mut ws, &mut f).unwrap();
        f[0]
    };
    let m = |d: f64| 1.0e-3 * (1.0 / (d * d) - 1.0);
    // Left block x ∈ [−0.5, 19.5], right block x ∈ [29.5, 49.5], z ∈ [99.5, 149.5].
    // Opening face of the left block: +x.
    assert!((force(v(19.8, 7.0, 120.0)) - v(m(0.3), 0.0, 0.0)).norm() < 1e-12);
    // Opening face of the right block: −x.
    assert!((force(v(29.1, 7.0, 120.0)) - v(-m(0.4), 0.0, 0.0)).norm() < 1e-12);
    // Entrance face (upstream): −z; exit face: +z.
    assert!((force(v(10.0, 7.0, 99.1)) - v(0.0, 0.0, -m(0.4))).norm() < 1e-12);
    assert!((force(v(40.0, 7.0, 150.2)) - v(0.0, 0.0, m(0.7))).norm() < 1e-12);
    // Entrance edge of the left block: along (0.3, 0, −0.4)/0.5 at distance 0.5.
    assert!((force(v(19.8, 7.0, 99.1)) - v(0.6, 0.0, -0.8) * m(0.5)).norm() < 1e-12);
    // Beyond the edge's range along the diagonal, though within δ₀ of each face's plane.
    assert_eq!(force(v(20.3, 7.0, 98.7)), Vector3::zeros());
    // Inside the solid (penetrated) near the entrance face: pushed out upstream, clamped.
    let inside = force(v(10.0, 7.0, 99.7));
    assert!(
        (inside - v(0.0, 0.0, -rep.magnitude(0.0))).norm() < 1e-12,
        "{inside:?}"
    );
    // Concave corner of a block and the floor y = −0.5: both push.
    assert!((force(v(10.0, -0.2, 99.0)) - v(0.0, m(0.3), -m(0.5))).norm() < 1e-12);

    // Random points: zero when no boundary is within δ₀, else a push into the fluid along every
    // boundary normal within range.
    let mut rng = Rng::new(3);
    let (mut near, mut far) = (0, 0);
    for _ in 0..20_000 {
        let p = v(
            rng.uniform(-0.4, 49.4),
            rng.uniform(-0.4, 14.4),
            rng.uniform(95.0, 155.0),
        );
        let solid = (99.5..=149.5).contains(&p.z) && !(19.5..=29.5).contains(&p.x);
        if solid {
            continue;
        }
        let f = force(p);
        let mut contacts = 0;
        walls.contacts(&p, 1.0, |d, n| {
            contacts += 1;
            assert!(d > 0.0 && d < 1.0);
            assert!(f.dot(&n) > 0.0, "p = {p:?}: F = {f:?} against n = {n:?}");
        });
        if contacts == 0 {
            far += 1;
            assert_eq!(f, Vector3::zeros(), "p = {p:?}");
            assert!(walls.distance(&p, 1.0).is_none());
        } else {
            near += 1;
            let (d, _) = walls.distance(&p, 1.0).unwrap();
            assert!(d < 1.0);
        }
    }
    assert!(near > 1000 && far > 1000, "near {near}, far {far}");
}

/// One capsule far from the walls: no pairs, no contacts, no force (a self-interaction or a
/// missing cutoff would show); two well separated capsules likewise.
#[test]
fn capsule_far_from_walls_feels_nothing() {
    let rep = Repulsion::new(1.0e-3, 1.0);
    let scene = paper_scene(10, &[]);
    let walls = Walls::from_scene(&scene).unwrap();
    let mesh = icosphere(3, 4.0).unwrap();
    let npc = mesh.nodes.len();
    let one: Vec<Vector3<f64>> = mesh.nodes.iter().map(|p| p + v(24.5, 7.0, 50.0)).collect();
    let mut ws = RepulsionWorkspace::new(2, npc);
    let mut f = vec![Vector3::zeros(); npc];
    let s = add_repulsion(&rep, &walls, &one, npc, &mut ws, &mut f).unwrap();
    assert_eq!((s.pairs, s.wall_contacts, s.clamped), (0, 0, 0));
    assert!(f.iter().all(|f| *f == Vector3::zeros()));

    let mut two = one.clone();
    two.extend(mesh.nodes.iter().map(|p| p + v(24.5, 7.0, 59.2)));
    let mut f = vec![Vector3::zeros(); 2 * npc];
    let s = add_repulsion(&rep, &walls, &two, npc, &mut ws, &mut f).unwrap();
    assert_eq!((s.pairs, s.wall_contacts), (0, 0));
    assert!(f.iter().all(|f| *f == Vector3::zeros()));
    // Their bounding boxes are 1.2 apart: no node even enters the cell list.
    assert_eq!(ws.candidates(), 0);
    // Moved to a gap of 0.6: now they touch.
    for p in &mut two[npc..] {
        p.z -= 0.6;
    }
    let s = add_repulsion(&rep, &walls, &two, npc, &mut ws, &mut f).unwrap();
    assert!(
        s.pairs > 0 && s.min_pair_distance < 1.0 && s.min_pair_distance > 0.5,
        "{s:?}"
    );
}

/// Wrong lengths are an error, not a panic.
#[test]
fn inconsistent_lengths_are_reported() {
    let rep = Repulsion::new(1.0e-3, 1.0);
    let walls = open_space();
    let x = vec![Vector3::zeros(); 10];
    let mut ws = RepulsionWorkspace::new(2, 5);
    let mut f = vec![Vector3::zeros(); 9];
    assert!(add_repulsion(&rep, &walls, &x, 5, &mut ws, &mut f).is_err());
    let mut f = vec![Vector3::zeros(); 10];
    assert!(add_repulsion(&rep, &walls, &x, 3, &mut ws, &mut f).is_err());
    assert!(add_repulsion(&rep, &walls, &x, 0, &mut ws, &mut f).is_err());
}

/// The paper's 38 capsules (642 nodes each) at their placement, then squeezed together
/// (z × 0.9 about the region's centre): cell list = brute force, a warmed-up call allocates
/// nothing, and the timing of both is printed.
#[test]
fn paper_configuration_cell_list_timing_and_no_allocation() {
    let scene = paper_scene(10, &[]);
    let rep = Repulsion::from_capsules(scene.capsules.as_ref().unwrap());
    let walls = Walls::from_scene(&scene).unwrap();
    let centres = place_capsules(&scene).unwrap();
    let mesh = icosphere(3, 4.0).unwrap();
    let npc = mesh.nodes.len();
    let mut x: Vec<Vector3<f64>> = Vec::new();
    for c in &centres {
        let c = v(c.x, c.y, 50.0 + 0.88 * (c.z - 50.0));
        x.extend(mesh.nodes.iter().map(|p| p + c));
    }
    let mut ws = RepulsionWorkspace::new(centres.len(), npc);
    let mut f = vec![Vector3::zeros(); x.len()];
    let s = add_repulsion(&rep, &walls, &x, npc, &mut ws, &mut f).unwrap();
    let before = allocations();
    let t = std::time::Instant::now();
    let calls = 20;
    for _ in 0..calls {
        f.iter_mut().for_each(|f| *f = Vector3::zeros());
        add_repulsion(&rep, &walls, &x, npc, &mut ws, &mut f).unwrap();
    }
    let cell = t.elapsed().as_secs_f64() / calls as f64;
    assert_eq!(
        allocations(),
        before,
        "add_repulsion allocated once warmed up"
    );
    let t = std::time::Instant::now();
    let mut fb = vec![Vector3::zeros(); x.len()];
    let sb = add_repulsion_brute_force(&rep, &walls, &x, npc, &mut fb).unwrap();
    let brute = t.elapsed().as_secs_f64();
    println!(
        "38 capsules × {npc} nodes (squeezed): {} pairs, min distance {:.3}, {} wall contacts; cell list {:.3} ms/call, brute force {:.0} ms",
        s.pairs,
        s.min_pair_distance,
        s.wall_contacts,
        cell * 1e3,
        brute * 1e3
    );
    assert!(s.pairs > 0);
    assert_same(&f, &s, &fb, &sb);
}

// ---------------------------------------------------------------------------------------------
// Placement.

fn centre_distance(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let mut d = a - b;
    d.z -= 300.0 * (d.z / 300.0).round();
    d.norm()
}

/// Independent check of the gaps: to each other (centre distance ≥ 2r + gap), to the walls, to
/// the region's ends and to the blocks (distance in the x–z plane to the block rectangles).
fn assert_gaps(scene: &Scene, centres: &[Vector3<f64>]) {
    let caps = scene.capsules.as_ref().unwrap();
    let (r, g) = (caps.radius, caps.placement.min_gap);
    let [z0, z1] = caps.placement.region_z.unwrap();
    let geo = &scene.geometry;
    let (w, h) = (geo.width as f64, geo.height as f64);
    for (i, c) in centres.iter().enumerate() {
        assert!(
            c.x - r - g >= -0.5 - 1e-12 && c.x + r + g <= w - 0.5 + 1e-12,
            "{c:?}"
        );
        assert!(
            c.y - r - g >= -0.5 - 1e-12 && c.y + r + g <= h - 0.5 + 1e-12,
            "{c:?}"
        );
        assert!(c.z - r >= z0 && c.z + r <= z1, "{c:?}");
        if let Some(k) = &geo.constriction {
            let d = k.width.unwrap() as f64;
            let left = (w - d) / 2.0;
            let (bz0, bz1) = (k.start as f64 - 0.5, (k.start + k.length) as f64 - 0.5);
            for (bx0, bx1) in [(-0.5, left - 0.5), (left + d - 0.5, w - 0.5)] {
                let dx = (bx0 - c.x).max(c.x - bx1).max(0.0);
                let dz = (bz0 - c.z).max(c.z - bz1).max(0.0);
                assert!(
                    (dx * dx + dz * dz).sqrt() >= r + g - 1e-12,
                    "{c:?} too close to a block"
                );
            }
        }
        for o in &centres[..i] {
            assert!(
                centre_distance(c, o) >= 2.0 * r + g - 1e-12,
                "{c:?} overlaps {o:?}"
            );
        }
    }
}

/// The generators against published values (SplitMix64 from seed 0: 0xE220A8397B1DCDAF,
/// 0x6E789E6AA1B965F4, …) and basic properties of the uniform draws.
#[test]
fn generators_are_the_published_ones() {
    let mut sm = membrane_proc::placement::SplitMix64::new(0);
    assert_eq!(sm.next_u64(), 0xE220_A839_7B1D_CDAF);
    assert_eq!(sm.next_u64(), 0x6E78_9E6A_A1B9_65F4);
    let (mut a, mut b) = (Rng::new(42), Rng::new(42));
    let mut sum = 0.0;
    for _ in 0..100_000 {
        let u = a.next_f64();
        assert_eq!(u, b.next_f64());
        assert!((0.0..1.0).contains(&u));
        sum += u;
    }
    assert!((sum / 100_000.0 - 0.5).abs() < 0.005);
    assert_ne!(Rng::new(1).next_u64(), Rng::new(2).next_u64());
    assert!((0..1000).all(|_| a.below(7) < 7));
}

/// The paper's inlet: all 38 capsules of radius 4 fit into z ∈ [0, 100] with gap 1; the same
/// seed gives the same arrangement, another seed another one.
#[test]
fn placement_is_reproducible_and_respects_gaps() {
    let scene = paper_scene(10, &[]);
    let a = place_capsules(&scene).unwrap();
    let b = place_capsules(&scene).unwrap();
    assert_eq!(a.len(), 38);
    assert_eq!(a, b);
    assert_gaps(&scene, &a);
    let other = place_capsules(&paper_scene(10, &["capsules.placement.seed=2"])).unwrap();
    assert_eq!(other.len(), 38);
    assert!(a.iter().zip(&other).all(|(p, q)| (p - q).norm() > 1e-9));
    // The whole volume is used: spread over the region and across the width.
    let zs: Vec<f64> = a.iter().map(|c| c.z).collect();
    let xs: Vec<f64> = a.iter().map(|c| c.x).collect();
    assert!(zs.iter().cloned().fold(f64::INFINITY, f64::min) < 15.0);
    assert!(zs.iter().cloned().fold(0.0, f64::max) > 85.0);
    assert!(xs.iter().cloned().fold(f64::INFINITY, f64::min) < 12.0);
    assert!(xs.iter().cloned().fold(0.0, f64::max) > 37.0);
}

/// A region over the constriction (D = 18): capsules keep the gap to the block faces and edges;
/// a region spanning the whole periodic length keeps the gap across the periodic boundary.
#[test]
fn placement_keeps_clear_of_blocks_and_periodic_images() {
    let mut in_opening = 0;
    for seed in 0..5 {
        let scene = paper_scene(
            18,
            &[
                "capsules.count=12",
                "capsules.placement.region_z=[80.0, 170.0]",
                &format!("capsules.placement.seed={seed}"),
            ],
        );
        let c = place_capsules(&scene).unwrap();
        assert_eq!(c.len(), 12);
        assert_gaps(&scene, &c);
        in_opening += c.iter().filter(|c| (99.5..=149.5).contains(&c.z)).count();
        let whole = paper_scene(
            18,
            &[
                "capsules.count=60",
                "capsules.placement.region_z=[0.0, 300.0]",
                "capsules.placement.min_gap=2.0",
                &format!("capsules.placement.seed={seed}"),
            ],
        );
        let c = place_capsules(&whole).unwrap();
        assert_gaps(&whole, &c);
    }
    // Some capsules actually sit in the opening, between the blocks.
    assert!(in_opening > 0);
}

/// Too many capsules: a clear error with the count that fitted.
#[test]
fn overcrowded_placement_reports_how_many_fit() {
    let scene = paper_scene(10, &["capsules.count=80"]);
    let options = PlacementOptions {
        attempts_per_capsule: 5_000,
        restarts: 3,
    };
    let err = place_capsules_with(&scene, &options).unwrap_err();
    let PlacementError::Overcrowded {
        placed,
        count,
        attempts,
        arrangements,
        ..
    } = err
    else {
        panic!("unexpected error {err}");
    };
    assert_eq!(count, 80);
    assert_eq!(arrangements, 4);
    assert!((38..80).contains(&placed), "placed {placed}");
    assert!(attempts >= 4 * 5_000);
    let text = err.to_string();
    assert!(
        text.starts_with(&format!(
            "only {placed} of 80 capsules of radius 4 fit in region z ∈ [0, 100] with gap 1 after"
        )),
        "{text}"
    );
    assert!(
        text.contains("enlarge the region or reduce count/gap"),
        "{text}"
    );
    // A gap that leaves no room across the height.
    let err = place_capsules(&paper_scene(10, &["capsules.placement.min_gap=3.6"])).unwrap_err();
    assert!(
        matches!(err, PlacementError::NoRoom { axis: "y", .. }),
        "{err}"
    );
}

/// How many of the paper's 38 capsules fit, over a few seeds, with the default budget; printed.
#[test]
fn paper_inlet_capacity() {
    let scene = paper_scene(10, &["capsules.count=60"]);
    let options = PlacementOptions {
        attempts_per_capsule: 20_000,
        restarts: 0,
    };
    let mut counts = Vec::new();
    for seed in 0..8 {
        let mut s = scene.clone();
        if let Some(c) = s.capsules.as_mut() {
            c.placement.seed = Some(seed);
        }
        match place_capsules_with(&s, &options) {
            Err(PlacementError::Overcrowded { placed, .. }) => counts.push(placed),
            other => panic!("{other:?}"),
        }
    }
    println!("RSA capacity of z ∈ [0, 100], r = 4, gap 1 (one arrangement each): {counts:?}");
    assert!(counts.iter().all(|&n| n >= 38), "{counts:?}");
}

// ---------------------------------------------------------------------------------------------
// Health.

struct Capsule {
    triangles: Vec<[u32; 3]>,
    nodes: Vec<Vector3<f64>>,
    volume: f64,
    area: f64,
    triangle_areas: Vec<f64>,
}

/// Area ½|(b − a) × (c − a)| of every triangle of `m` at its nodes.
fn triangle_areas(m: &membrane_proc::Mesh) -> Vec<f64> {
    m.triangles
        .iter()
        .map(|t| {
            let (a, b, c) = (
                m.nodes[t[0] as usize],
                m.nodes[t[1] as usize],
                m.nodes[t[2] as usize],
            );
            0.5 * (b - a).cross(&(c - a)).norm()
        })
        .collect()
}

fn sphere() -> Capsule {
    let m = icosphere(3, 4.0).unwrap();
    let triangle_areas = triangle_areas(&m);
    let centre = v(20.0, 7.0, 30.0);
    Capsule {
        volume: m.volume(),
        area: m.area(),
        triangle_areas,
        nodes: m.nodes.iter().map(|p| p + centre).collect(),
        triangles: m.triangles,
    }
}

fn check(
    c: &Capsule,
    capsule: usize,
    triangles: &[[u32; 3]],
    previous: &[Vector3<f64>],
    current: &[Vector3<f64>],
    limits: &HealthLimits,
) -> Result<membrane_proc::health::CapsuleHealth, HealthProblem> {
    check_capsule(
        capsule,
        triangles,
        c.volume,
        c.area,
        &c.triangle_areas,
        previous,
        current,
        limits,
    )
}

#[test]
fn healthy_sphere_passes_with_its_figures() {
    let c = sphere();
    let moved: Vec<Vector3<f64>> = c.nodes.iter().map(|p| p + v(0.0, 0.03, 0.04)).collect();
    let h = check(
        &c,
        0,
        &c.triangles,
        &c.nodes,
        &moved,
        &HealthLimits::default(),
    )
    .unwrap();
    assert!(
        h.volume_drift.abs() < 1e-12 && h.area_drift.abs() < 1e-12,
        "{h:?}"
    );
    assert!((h.max_step - 0.05).abs() < 1e-12);
    assert!((h.min_area_ratio - 1.0).abs() < 1e-12);
    assert!((h.centroid - v(20.0, 7.03, 30.04)).norm() < 1e-9);
}

/// A triangle whose corners are listed clockwise (its normal points inwards) is reported by
/// capsule and index; so is a geometric flip, a node dragged across the opposite edge.
#[test]
fn inverted_triangle_is_reported() {
    let c = sphere();
    let limits = HealthLimits::default();
    let mut tri = c.triangles.clone();
    tri[417].swap(1, 2);
    match check(&c, 3, &tri, &c.nodes, &c.nodes, &limits) {
        Err(HealthProblem::Inverted {
            capsule: 3,
            triangle: 417,
            cosine,
        }) => assert!(cosine < -0.9),
        other => panic!("{other:?}"),
    }
    // Geometric flip of triangle 900: corner a moved to b + c − a.
    let [a, b, cc] = c.triangles[900];
    let mut x = c.nodes.clone();
    x[a as usize] = x[b as usize] + x[cc as usize] - x[a as usize];
    let problem = check(&c, 5, &c.triangles, &x, &x, &limits).unwrap_err();
    match problem {
        HealthProblem::Inverted {
            capsule: 5,
            triangle,
            ..
        } => assert!(c.triangles[triangle].contains(&a), "triangle {triangle}"),
        other => panic!("{other}"),
    }
    assert!(
        problem.to_string().starts_with("capsule 5, triangle "),
        "{problem}"
    );
}

/// A cup-shaped capsule (flattened to z/4, then bent: z → z − 0.2 ρ², a volume-preserving shear) is
/// concave; part of its surface faces the centroid, yet nothing is inverted.
#[test]
fn concave_capsule_is_not_inverted() {
    let c = sphere();
    let centre = v(20.0, 7.0, 30.0);
    let cup: Vec<Vector3<f64>> = c
        .nodes
        .iter()
        .map(|p| {
            let q = p - centre;
            let z = 0.25 * q.z;
            centre + v(q.x, q.y, z - 0.2 * (q.x * q.x + q.y * q.y))
        })
        .collect();
    let centroid = cup.iter().sum::<Vector3<f64>>() / cup.len() as f64;
    let facing_centroid = c
        .triangles
        .iter()
        .filter(|t| {
            let (a, b, d) = (cup[t[0] as usize], cup[t[1] as usize], cup[t[2] as usize]);
            (b - a).cross(&(d - a)).dot(&((a + b + d) / 3.0 - centroid)) < 0.0
        })
        .count();
    assert!(
        facing_centroid > 20,
        "the cup is not concave enough: {facing_centroid}"
    );
    let limits = HealthLimits {
        volume_drift: 10.0,
        area_drift: 10.0,
        min_triangle_area_fraction: 0.0,
        max_step: 1.0,
    };
    let h = check(&c, 0, &c.triangles, &cup, &cup, &limits);
    assert!(h.is_ok(), "{h:?}");
}

#[test]
fn non_finite_position_is_reported() {
    let c = sphere();
    let mut x = c.nodes.clone();
    x[17].y = f64::NAN;
    match check(&c, 2, &c.triangles, &c.nodes, &x, &HealthLimits::default()) {
        Err(
            p @ HealthProblem::NonFinite {
                capsule: 2,
                node: 17,
                ..
            },
        ) => {
            assert!(p.to_string().contains("capsule 2, node 17"), "{p}")
        }
        other => panic!("{other:?}"),
    }
    x[17].y = f64::INFINITY;
    assert!(matches!(
        check(&c, 2, &c.triangles, &c.nodes, &x, &HealthLimits::default()),
        Err(HealthProblem::NonFinite { node: 17, .. })
    ));
}

#[test]
fn too_large_step_is_reported() {
    let c = sphere();
    let mut x: Vec<Vector3<f64>> = c.nodes.iter().map(|p| p + v(0.0, 0.0, 0.05)).collect();
    x[123] += v(0.0, 0.12, 0.0);
    match check(&c, 4, &c.triangles, &c.nodes, &x, &HealthLimits::default()) {
        Err(HealthProblem::Step {
            capsule: 4,
            node: 123,
            step,
            limit,
        }) => {
            assert!((step - (0.05f64.powi(2) + 0.12f64.powi(2)).sqrt()).abs() < 1e-12);
            assert_eq!(limit, 0.1);
        }
        other => panic!("{other:?}"),
    }
    // A step just below the limit passes.
    let y: Vec<Vector3<f64>> = c.nodes.iter().map(|p| p + v(0.0, 0.0, 0.099)).collect();
    assert!(check(&c, 4, &c.triangles, &c.nodes, &y, &HealthLimits::default()).is_ok());
}

#[test]
fn volume_and_area_drift_and_degenerate_triangles_are_reported() {
    let c = sphere();
    let centre = v(20.0, 7.0, 30.0);
    let limits = HealthLimits::default();
    // +1 % radius: +3 % volume.
    let big: Vec<Vector3<f64>> = c
        .nodes
        .iter()
        .map(|p| centre + (p - centre) * 1.01)
        .collect();
    match check(&c, 6, &c.triangles, &big, &big, &limits) {
        Err(
            p @ HealthProblem::VolumeDrift {
                capsule: 6, drift, ..
            },
        ) => {
            assert!((drift - (1.01f64.powi(3) - 1.0)).abs() < 1e-9);
            assert!(p.to_string().starts_with("capsule 6: volume"), "{p}");
        }
        other => panic!("{other:?}"),
    }
    // +0.1 % radius: +0.3 % volume, within 0.5 %.
    let ok: Vec<Vector3<f64>> = c
        .nodes
        .iter()
        .map(|p| centre + (p - centre) * 1.001)
        .collect();
    assert!(check(&c, 6, &c.triangles, &ok, &ok, &limits).is_ok());
    // Area: +25 % radius with a tolerant volume limit gives +56 % area (limit 50 %).
    let big: Vec<Vector3<f64>> = c
        .nodes
        .iter()
        .map(|p| centre + (p - centre) * 1.25)
        .collect();
    let tolerant = HealthLimits {
        volume_drift: 1.0,
        ..limits
    };
    assert!(matches!(
        check(&c, 7, &c.triangles, &big, &big, &tolerant),
        Err(HealthProblem::AreaDrift { capsule: 7, .. })
    ));
    // Degenerate: triangle 640 now has 1/20 of its reference area.
    let mut shrunk = Capsule {
        triangles: c.triangles.clone(),
        nodes: c.nodes.clone(),
        volume: c.volume,
        area: c.area,
        triangle_areas: c.triangle_areas.clone(),
    };
    shrunk.triangle_areas[640] *= 20.0;
    match check(&shrunk, 8, &c.triangles, &c.nodes, &c.nodes, &limits) {
        Err(HealthProblem::Degenerate {
            capsule: 8,
            triangle: 640,
            ..
        }) => {}
        other => panic!("{other:?}"),
    }
    // Inconsistent input is an error, not a panic.
    assert!(matches!(
        check(&c, 9, &c.triangles, &c.nodes[..10], &c.nodes, &limits),
        Err(HealthProblem::Inconsistent { capsule: 9, .. })
    ));
}

/// The figures are those of a plain per-triangle loop, bit for bit, whether or not the triangle
/// count fills the last chunk of the area pass: level 0 (20 triangles, a partial last chunk)
/// and level 3 (1 280). A seeded wobble makes every triangle different, and the last
/// triangle's reference area is doubled, so the smallest area ratio is found in the last chunk.
#[test]
fn health_figures_equal_a_plain_loop_bit_for_bit() {
    for level in [0, 3] {
        let mut wobbled = icosphere(level, 4.0).unwrap();
        let mut rng = Rng::new(11);
        for p in &mut wobbled.nodes {
            let mut w = || 1.0 + 0.04 * (rng.next_f64() - 0.5);
            *p = v(p.x * w(), p.y * w(), p.z * w());
        }
        let areas = triangle_areas(&wobbled);
        let mut reference = areas.clone();
        let last = reference.len() - 1;
        reference[last] *= 2.0;
        // |n| = 2A exactly (halving and doubling are exact).
        let (mut area2, mut min_ratio, mut min_triangle) = (0.0, f64::INFINITY, 0);
        for (k, (area, a0)) in areas.iter().zip(&reference).enumerate() {
            let twice = 2.0 * area;
            area2 += twice;
            let ratio = 0.5 * twice / a0;
            if ratio < min_ratio {
                (min_ratio, min_triangle) = (ratio, k);
            }
        }
        let x = &wobbled.nodes;
        let h = check_capsule(
            0,
            &wobbled.triangles,
            wobbled.volume(),
            wobbled.area(),
            &reference,
            x,
            x,
            &HealthLimits::default(),
        )
        .unwrap();
        assert_eq!(min_triangle, last, "level {level}");
        assert_eq!(h.min_area_triangle, last, "level {level}");
        assert_eq!(
            h.min_area_ratio.to_bits(),
            min_ratio.to_bits(),
            "level {level}"
        );
        assert_eq!(h.area.to_bits(), (0.5 * area2).to_bits(), "level {level}");
        assert!(
            (h.min_area_ratio - 0.5).abs() < 1e-15,
            "level {level}: {h:?}"
        );
    }
}
