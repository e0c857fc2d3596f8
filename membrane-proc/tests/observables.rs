//! Per-capsule observables (membrane_proc::observables): equivalent-ellipsoid semi-axes, Taylor
//! deformation and inclination of icosphere ellipsoids tilted in the shear plane, the exact
//! moments of a box, the volume centroid (not the node mean), convergence with mesh level,
//! invariance under translation and rotation, the mean velocity, the drifts and the errors.
//!
//! The subdivided icosphere keeps the icosahedron's rotation group, whose only invariant
//! symmetric 2-tensors are multiples of 𝟙: its second moment is exactly isotropic at every level.
//! A linear stretch diag(a, b, c) therefore gives an equivalent ellipsoid whose semi-axes are
//! exactly proportional to (a, b, c) (one common mesh factor, → 1 with level), so D and θ come
//! out to round-off, and the tolerances below are tight. The semi-axes themselves carry the
//! mesh error (the inscribed polyhedron is slightly smaller than the ellipsoid).

use std::f64::consts::{FRAC_PI_2, FRAC_PI_4, PI};

use membrane_proc::icosphere::icosphere;
use membrane_proc::observables::{CapsuleObservables, ObservablesError, capsule_observables};
use membrane_proc::volume::volume;
use nalgebra::{Rotation3, Unit, Vector3};

/// (flow, gradient) axis pairs: both handednesses of (flow, gradient, vorticity) and every
/// vorticity axis.
const AXES: [(usize, usize); 4] = [(0, 1), (2, 0), (1, 2), (0, 2)];

/// A capsule mesh: nodes and triangles.
struct Capsule {
    nodes: Vec<Vector3<f64>>,
    triangles: Vec<[u32; 3]>,
}

/// The level-`level` unit icosphere stretched to semi-axes `a` along the flow axis, `b` along the
/// gradient axis and `c` along the vorticity axis, then turned by `theta` in the shear plane
/// (from +flow towards +gradient) and moved by `shift`.
fn ellipsoid(
    level: u32,
    [a, b, c]: [f64; 3],
    (flow, gradient): (usize, usize),
    theta: f64,
    shift: [f64; 3],
) -> Capsule {
    let mesh = icosphere(level, 1.0).unwrap();
    let vorticity = 3 - flow - gradient;
    // Keep the map orientation-preserving (outward triangles) when (flow, gradient, vorticity)
    // is a left-handed permutation of (x, y, z).
    let handedness = if (gradient + 3 - flow) % 3 == 1 {
        1.0
    } else {
        -1.0
    };
    let (cos, sin) = (theta.cos(), theta.sin());
    let nodes = mesh
        .nodes
        .iter()
        .map(|p| {
            let (xf, xg) = (a * p.x, b * p.y);
            let mut q = Vector3::from(shift);
            q[flow] += cos * xf - sin * xg;
            q[gradient] += sin * xf + cos * xg;
            q[vorticity] += handedness * c * p.z;
            q
        })
        .collect();
    Capsule {
        nodes,
        triangles: mesh.triangles,
    }
}

fn observe(capsule: &Capsule, flow: usize, gradient: usize) -> CapsuleObservables {
    let still = vec![Vector3::zeros(); capsule.nodes.len()];
    capsule_observables(
        &capsule.nodes,
        &still,
        &capsule.triangles,
        1.0,
        1.0,
        flow,
        gradient,
    )
    .unwrap()
}

/// |θ₁ − θ₂| for two axis angles (modulo π).
fn axis_angle_difference(t1: f64, t2: f64) -> f64 {
    let d = (t1 - t2).rem_euclid(PI);
    d.min(PI - d)
}

fn distance(p: [f64; 3], q: [f64; 3]) -> f64 {
    (Vector3::from(p) - Vector3::from(q)).norm()
}

/// Semi-axes (a, b, c) as flow, gradient, vorticity; tilts across (−π/2, π/2] and beyond; all
/// axis pairs. D = (L − B)/(L + B) of the two in-plane semi-axes (also when the vorticity
/// semi-axis is the largest or the smallest), θ the tilt (plus π/2 when the gradient semi-axis is
/// the longer in-plane one), centroid = shift. Measured at level 4: |ΔD| ≤ 2.4e-15, |Δθ| ≤ 4.9e-15,
/// |Δc| ≤ 3.6e-15 (shift ≈ 300); the tolerances (1e-12, 1e-12, 1e-11) leave a factor ≥ 200. The
/// semi-axes are the stretch's times one common factor, 1 − 7.2e-4 at level 4 (tolerance 1.5e-3). A wrong D such as
/// (L² − B²)/(L² + B²) or one from the largest and smallest of all three semi-axes misses by
/// at least 0.08 here.
#[test]
fn tilted_ellipsoid_gives_its_deformation_inclination_and_centroid() {
    let shift = [12.25, -3.5, 301.75];
    let shapes: [[f64; 3]; 4] = [
        [5.0, 3.0, 4.0], // c between: D from a and b
        [5.0, 3.0, 6.0], // c largest: must be excluded, not taken as L
        [5.0, 3.0, 1.5], // c smallest: must be excluded, not taken as B
        [3.0, 5.0, 4.0], // the longer in-plane semi-axis along the gradient
    ];
    let thetas = [-1.4, -FRAC_PI_4, -0.3, 0.0, 0.2, 0.6, 1.2, FRAC_PI_2];
    let (mut worst_d, mut worst_theta, mut worst_c) = (0.0f64, 0.0f64, 0.0f64);
    for axes in AXES {
        for shape in shapes {
            let [a, b, _] = shape;
            let expected_d = (a - b).abs() / (a + b);
            for theta in thetas {
                let capsule = ellipsoid(4, shape, axes, theta, shift);
                let obs = observe(&capsule, axes.0, axes.1);
                let expected_theta = if a >= b { theta } else { theta + FRAC_PI_2 };
                let dd = (obs.taylor_deformation - expected_d).abs();
                let dt = axis_angle_difference(obs.inclination, expected_theta);
                let dc = distance(obs.centroid, shift);
                assert!(
                    obs.inclination > -FRAC_PI_2 && obs.inclination <= FRAC_PI_2,
                    "{obs:?}"
                );
                assert!(
                    dd < 1e-12,
                    "axes {axes:?} shape {shape:?} θ {theta}: D {} vs {expected_d}",
                    obs.taylor_deformation
                );
                assert!(
                    dt < 1e-12,
                    "axes {axes:?} shape {shape:?} θ {theta}: θ {} vs {expected_theta}",
                    obs.inclination
                );
                assert!(dc < 1e-11, "axes {axes:?}: centroid {:?}", obs.centroid);
                worst_d = worst_d.max(dd);
                worst_theta = worst_theta.max(dt);
                worst_c = worst_c.max(dc);

                // Semi-axes: the stretch's, sorted, up to the level-4 mesh factor (≈ 0.9994).
                let mut sorted = shape;
                sorted.sort_by(|x, y| y.total_cmp(x));
                for k in 0..3 {
                    let ratio = obs.semi_axes[k] / sorted[k];
                    assert!(
                        (ratio - 1.0).abs() < 1.5e-3,
                        "semi-axes {:?} vs {sorted:?}",
                        obs.semi_axes
                    );
                    let first = obs.semi_axes[0] / sorted[0];
                    assert!((ratio - first).abs() < 1e-12, "not one common mesh factor");
                }
            }
        }
    }
    println!("worst |ΔD| {worst_d:.1e}, |Δθ| {worst_theta:.1e}, |Δc| {worst_c:.1e}");
}

/// The sign convention of θ: a major axis along (+flow, +gradient) has θ = +π/4, along
/// (+flow, −gradient) θ = −π/4, whatever the handedness of (flow, gradient, vorticity).
#[test]
fn inclination_is_positive_towards_plus_gradient() {
    for (flow, gradient) in AXES {
        for (theta, expected) in [(FRAC_PI_4, FRAC_PI_4), (-FRAC_PI_4, -FRAC_PI_4)] {
            let capsule = ellipsoid(3, [6.0, 3.0, 4.0], (flow, gradient), theta, [0.0; 3]);
            let obs = observe(&capsule, flow, gradient);
            assert!((obs.inclination - expected).abs() < 1e-12, "{obs:?}");
            let e = obs.principal_axes[0];
            // The major axis has equal flow and ±gradient components.
            assert!((e[flow].abs() - e[gradient].abs()).abs() < 1e-12);
            assert!((e[flow] * e[gradient]).signum() == expected.signum());
        }
    }
}

/// A sphere: D = 0 (to round-off, by symmetry) at every level; V, A and the semi-axes converge to
/// 4πr³/3, 4πr² and r from below, the error falling ≈ 4× per level. Measured: volume error
/// 1.27e-1, 3.38e-2, 8.61e-3, 2.16e-3, 5.41e-4 at levels 1–5; the equivalent radius is off by a
/// third of that (a polyhedron inscribed with radial shortfall ε̄ loses 3ε̄ of V and ε̄ of
/// √(5λ/V)), which a wrong factor in a = √(5λ/V) would not give; |D| ≤ 8e-16.
#[test]
fn sphere_is_undeformed_and_converges_with_level() {
    let r: f64 = 4.0;
    let exact_v = 4.0 / 3.0 * PI * r.powi(3);
    let exact_a = 4.0 * PI * r * r;
    let mut last = f64::INFINITY;
    for level in 1..=5 {
        let capsule = ellipsoid(level, [r; 3], (0, 1), 0.0, [1.0, 2.0, 3.0]);
        let obs = capsule_observables(
            &capsule.nodes,
            &capsule.nodes,
            &capsule.triangles,
            exact_v,
            exact_a,
            0,
            1,
        )
        .unwrap();
        assert!(obs.taylor_deformation < 1e-12, "level {level}: {obs:?}");
        let ev = -obs.volume_drift;
        let ea = -obs.area_drift;
        assert!(ev > 0.0 && ea > 0.0, "level {level}: inscribed polyhedron");
        for s in obs.semi_axes {
            let err = (r - s) / r;
            assert!(err > 0.25 * ev && err < 0.4 * ev, "level {level}: {s}");
        }
        if level > 1 {
            assert!(
                ev < last / 3.5,
                "level {level}: volume error {ev} after {last}"
            );
        }
        println!(
            "level {level}: D {:.1e}, volume error {ev:.2e}, area error {ea:.2e}, radius error {:.2e}",
            obs.taylor_deformation,
            (r - obs.semi_axes[0]) / r
        );
        if level == 4 {
            assert!(ev < 3e-3, "level 4 volume error {ev}");
        }
        last = ev;
        // The same V as the volume penalty's and Mesh::volume / Mesh::area.
        let v = volume(&capsule.triangles, &capsule.nodes);
        assert!((obs.volume - v).abs() < 1e-12 * v);
        let mesh = icosphere(level, r).unwrap();
        assert!((obs.volume - mesh.volume()).abs() < 1e-11 * v);
        assert!((obs.area - mesh.area()).abs() < 1e-11 * exact_a);
    }
}

/// A rectangular box with half-lengths h (one face split into a fan around an extra centre node,
/// so the node mean is not the centre): exact volume 8·hx·hy·hz, area, centroid at the centre
/// (the node mean is h_z/9 off), and second moments V h_k²/3, i.e. equivalent semi-axes
/// √(5/3)·h_k; turned in the shear plane by θ: D and θ of that ellipsoid.
#[test]
fn box_has_exact_moments_and_its_volume_centroid() {
    let h = [3.0, 1.0, 2.0];
    let corners: Vec<Vector3<f64>> = (0..8)
        .map(|i| {
            Vector3::new(
                if i & 1 == 0 { -h[0] } else { h[0] },
                if i & 2 == 0 { -h[1] } else { h[1] },
                if i & 4 == 0 { -h[2] } else { h[2] },
            )
        })
        .collect();
    let mut nodes = corners.clone();
    nodes.push(Vector3::new(0.0, 0.0, h[2])); // node 8: centre of the +z face
    let quads = [
        [0, 2, 3, 1], // −z
        [0, 1, 5, 4], // −y
        [2, 6, 7, 3], // +y
        [0, 4, 6, 2], // −x
        [1, 3, 7, 5], // +x
    ];
    let mut triangles: Vec<[u32; 3]> = Vec::new();
    for [a, b, c, d] in quads {
        triangles.push([a, b, c]);
        triangles.push([a, c, d]);
    }
    for [a, b] in [[4, 5], [5, 7], [7, 6], [6, 4]] {
        triangles.push([8, a, b]); // +z fan
    }
    // Orient every triangle outwards (the box is convex about the origin).
    for t in &mut triangles {
        let [a, b, c] = t.map(|v| nodes[v as usize]);
        if (b - a).cross(&(c - a)).dot(&(a + b + c)) < 0.0 {
            t.swap(1, 2);
        }
    }
    let v_exact = 8.0 * h[0] * h[1] * h[2];
    let a_exact = 8.0 * (h[0] * h[1] + h[1] * h[2] + h[0] * h[2]);
    let shift = Vector3::new(-7.0, 40.5, 150.25);
    let theta = 0.35;
    // Flow x, gradient z, vorticity y: the box's long axis x, then z (2), then y (1).
    let rotation =
        Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.0, -1.0, 0.0)), theta);
    let placed: Vec<Vector3<f64>> = nodes.iter().map(|p| rotation * p + shift).collect();
    let still = vec![[0.0; 3]; placed.len()];
    let obs = capsule_observables(&placed, &still, &triangles, v_exact, a_exact, 0, 2).unwrap();

    assert!(obs.volume_drift.abs() < 1e-14, "{obs:?}");
    assert!(obs.area_drift.abs() < 1e-14, "{obs:?}");
    assert!(distance(obs.centroid, shift.into()) < 1e-12, "{obs:?}");
    let node_mean = placed.iter().sum::<Vector3<f64>>() / placed.len() as f64;
    assert!(
        ((node_mean - shift).norm() - h[2] / 9.0).abs() < 1e-12,
        "the test needs a node mean off the centroid"
    );
    let expected = [h[0], h[2], h[1]].map(|hk| (5.0f64 / 3.0).sqrt() * hk);
    for k in 0..3 {
        assert!(
            (obs.semi_axes[k] - expected[k]).abs() < 1e-12,
            "{:?} vs {expected:?}",
            obs.semi_axes
        );
    }
    // The rotation about −y turns +x towards +z by θ.
    assert!((obs.inclination - theta).abs() < 1e-12, "{obs:?}");
    assert!((obs.taylor_deformation - (h[0] - h[2]) / (h[0] + h[2])).abs() < 1e-12);
}

/// Moving the capsule changes its centroid by the shift and nothing else.
#[test]
fn translation_changes_only_the_centroid() {
    let a = ellipsoid(3, [5.0, 3.5, 4.0], (2, 0), 0.4, [0.0; 3]);
    let shift = [123.375, -56.75, 300.5];
    let b = ellipsoid(3, [5.0, 3.5, 4.0], (2, 0), 0.4, shift);
    let (oa, ob) = (observe(&a, 2, 0), observe(&b, 2, 0));
    assert!(distance(oa.centroid, [0.0; 3]) < 1e-13);
    assert!(distance(ob.centroid, shift) < 1e-11);
    let rel = |x: f64, y: f64| (x - y).abs() / x.abs().max(1e-300);
    assert!(rel(oa.volume, ob.volume) < 1e-12);
    assert!(rel(oa.area, ob.area) < 1e-12);
    for k in 0..3 {
        assert!(rel(oa.semi_axes[k], ob.semi_axes[k]) < 1e-11);
    }
    assert!((oa.taylor_deformation - ob.taylor_deformation).abs() < 1e-12);
    assert!((oa.inclination - ob.inclination).abs() < 1e-12);
}

/// Uniform node velocity: exactly that velocity (not just to round-off); a shear field
/// u = γ̇ (x_g − c_g) x̂_f averages to zero on the symmetric mesh; [f64; 3] and Vector3 inputs agree.
#[test]
fn mean_velocity_of_a_uniform_and_a_shear_field() {
    let capsule = ellipsoid(3, [4.0, 4.0, 4.0], (0, 1), 0.0, [10.0, 20.0, 30.0]);
    for u in [[0.01, -0.02, 0.003], [0.1, 0.1, 0.1], [1e-7, 0.0, -3.3e-5]] {
        let velocities = vec![u; capsule.nodes.len()];
        let obs = capsule_observables(
            &capsule.nodes,
            &velocities,
            &capsule.triangles,
            1.0,
            1.0,
            0,
            1,
        )
        .unwrap();
        assert_eq!(obs.velocity, u);
    }
    let shear: Vec<[f64; 3]> = capsule
        .nodes
        .iter()
        .map(|p| [0.02 * (p.y - 20.0), 0.0, 0.0])
        .collect();
    let obs =
        capsule_observables(&capsule.nodes, &shear, &capsule.triangles, 1.0, 1.0, 0, 1).unwrap();
    assert!(Vector3::from(obs.velocity).norm() < 1e-15, "{obs:?}");
    let as_arrays: Vec<[f64; 3]> = capsule.nodes.iter().map(|p| (*p).into()).collect();
    let obs2 = capsule_observables(&as_arrays, &shear, &capsule.triangles, 1.0, 1.0, 0, 1).unwrap();
    assert_eq!(obs, obs2);
}

/// A rigid rotation by φ about the vorticity axis (turning +flow towards +gradient), about any
/// point, changes θ by φ (modulo π) and leaves D, V, A and the semi-axes; a rotation about an
/// arbitrary axis leaves V, A and the semi-axes.
#[test]
fn rigid_rotations() {
    let theta0 = 0.3;
    for (flow, gradient) in AXES {
        let vorticity = 3 - flow - gradient;
        let capsule = ellipsoid(
            3,
            [5.0, 3.0, 4.0],
            (flow, gradient),
            theta0,
            [4.0, -2.0, 9.0],
        );
        let base = observe(&capsule, flow, gradient);
        // +vorticity when (flow, gradient, vorticity) is right-handed, −vorticity otherwise.
        let mut axis = Vector3::zeros();
        let mut f = Vector3::zeros();
        let mut g = Vector3::zeros();
        f[flow] = 1.0;
        g[gradient] = 1.0;
        axis[vorticity] = f.cross(&g)[vorticity];
        let pivot = Vector3::new(-3.0, 7.0, 1.5);
        for phi in [0.1, 0.5, 1.0, 1.3, 2.0, -0.9] {
            let rot = Rotation3::from_axis_angle(&Unit::new_normalize(axis), phi);
            let turned = Capsule {
                nodes: capsule
                    .nodes
                    .iter()
                    .map(|p| rot * (p - pivot) + pivot)
                    .collect(),
                triangles: capsule.triangles.clone(),
            };
            let obs = observe(&turned, flow, gradient);
            assert!(
                axis_angle_difference(obs.inclination, theta0 + phi) < 1e-12,
                "axes ({flow}, {gradient}) φ {phi}: θ {}",
                obs.inclination
            );
            assert!((obs.taylor_deformation - base.taylor_deformation).abs() < 1e-12);
            let c = rot * (Vector3::from(base.centroid) - pivot) + pivot;
            assert!(distance(obs.centroid, c.into()) < 1e-12);
        }
        let rot =
            Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(1.0, -2.0, 0.7)), 0.8);
        let turned: Vec<Vector3<f64>> = capsule.nodes.iter().map(|p| rot * p).collect();
        let still = vec![[0.0; 3]; turned.len()];
        let obs = capsule_observables(
            &turned,
            &still,
            &capsule.triangles,
            1.0,
            1.0,
            flow,
            gradient,
        )
        .unwrap();
        assert!((obs.volume - base.volume).abs() < 1e-12 * base.volume);
        assert!((obs.area - base.area).abs() < 1e-12 * base.area);
        for k in 0..3 {
            assert!((obs.semi_axes[k] - base.semi_axes[k]).abs() < 1e-12 * base.semi_axes[k]);
        }
    }
}

/// Drifts against V₀ and A₀: a volume-preserving stretch (a·b·c = r³) of the level-3 sphere
/// keeps V exactly (a linear map scales every tetrahedron by its determinant) and grows A.
#[test]
fn drifts_against_the_reference() {
    let r: f64 = 4.0;
    let sphere = ellipsoid(3, [r; 3], (0, 1), 0.0, [0.0; 3]);
    let v0 = volume(&sphere.triangles, &sphere.nodes);
    let a0 = icosphere(3, r).unwrap().area();
    let s = 1.3f64;
    let stretched = ellipsoid(
        3,
        [r * s, r / s.sqrt(), r / s.sqrt()],
        (0, 1),
        0.2,
        [5.0; 3],
    );
    let still = vec![[0.0; 3]; stretched.nodes.len()];
    let obs =
        capsule_observables(&stretched.nodes, &still, &stretched.triangles, v0, a0, 0, 1).unwrap();
    assert!(obs.volume_drift.abs() < 1e-13, "{obs:?}");
    assert!(obs.area_drift > 0.01, "{obs:?}");
    let area = stretched
        .triangles
        .iter()
        .map(|&[a, b, c]| {
            let [p, q, w] = [a, b, c].map(|i| stretched.nodes[i as usize]);
            (q - p).cross(&(w - p)).norm() / 2.0
        })
        .sum::<f64>();
    assert!((obs.area_drift - (area - a0) / a0).abs() < 1e-13);
    // Shrunk by 1 % in every direction: V drift (0.99³ − 1), A drift (0.99² − 1).
    let shrunk: Vec<Vector3<f64>> = sphere.nodes.iter().map(|p| p * 0.99).collect();
    let obs = capsule_observables(&shrunk, &still, &sphere.triangles, v0, a0, 0, 1).unwrap();
    assert!((obs.volume_drift - (0.99f64.powi(3) - 1.0)).abs() < 1e-13);
    assert!((obs.area_drift - (0.99f64.powi(2) - 1.0)).abs() < 1e-13);
}

/// Bad input is an error naming the problem, never a panic.
#[test]
fn bad_input_is_an_error() {
    let c = ellipsoid(2, [4.0; 3], (0, 1), 0.0, [0.0; 3]);
    let u = vec![[0.0; 3]; c.nodes.len()];
    let run = |nodes: &[Vector3<f64>], u: &[[f64; 3]], t: &[[u32; 3]], v0, a0, f, g| {
        capsule_observables(nodes, u, t, v0, a0, f, g)
    };
    assert!(matches!(
        run(&c.nodes, &u, &c.triangles, 1.0, 1.0, 0, 0),
        Err(ObservablesError::Axes { .. })
    ));
    assert!(matches!(
        run(&c.nodes, &u, &c.triangles, 1.0, 1.0, 3, 1),
        Err(ObservablesError::Axes { .. })
    ));
    assert!(matches!(
        run(&c.nodes, &u[1..], &c.triangles, 1.0, 1.0, 0, 1),
        Err(ObservablesError::Lengths { .. })
    ));
    assert!(matches!(
        run(&[], &[], &c.triangles, 1.0, 1.0, 0, 1),
        Err(ObservablesError::Empty { .. })
    ));
    assert!(matches!(
        run(&c.nodes, &u, &[], 1.0, 1.0, 0, 1),
        Err(ObservablesError::Empty { .. })
    ));
    let mut bad = c.triangles.clone();
    bad[7][1] = c.nodes.len() as u32;
    let e = run(&c.nodes, &u, &bad, 1.0, 1.0, 0, 1).unwrap_err();
    assert!(
        matches!(e, ObservablesError::NodeIndex { triangle: 7, .. }),
        "{e}"
    );
    assert!(e.to_string().contains("triangle 7"), "{e}");
    for (v0, a0) in [
        (0.0, 1.0),
        (1.0, -1.0),
        (f64::NAN, 1.0),
        (1.0, f64::INFINITY),
    ] {
        assert!(matches!(
            run(&c.nodes, &u, &c.triangles, v0, a0, 0, 1),
            Err(ObservablesError::Reference { .. })
        ));
    }
    // Inverted orientation: negative volume.
    let inverted: Vec<[u32; 3]> = c.triangles.iter().map(|&[a, b, d]| [a, d, b]).collect();
    assert!(matches!(
        run(&c.nodes, &u, &inverted, 1.0, 1.0, 0, 1),
        Err(ObservablesError::Volume { .. })
    ));
    let mut nan = c.nodes.clone();
    nan[3].y = f64::NAN;
    assert!(matches!(
        run(&nan, &u, &c.triangles, 1.0, 1.0, 0, 1),
        Err(ObservablesError::Volume { .. })
    ));
    assert!(CapsuleObservables::absent().is_absent());
    assert!(!observe(&c, 0, 1).is_absent());
}
