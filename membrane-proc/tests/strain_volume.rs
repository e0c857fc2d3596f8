//! FEM strain forces and the volume penalty (SPEC.md §3): forces are the exact negative gradient
//! of the energies, vanish at rest, carry no net force or torque, are frame-indifferent, and match
//! the analytic sphere inflation and the small-strain moduli of both laws.

use membrane_proc::Mesh;
use membrane_proc::icosphere::icosphere;
use membrane_proc::reference::{Reference, ReferenceError};
use membrane_proc::strain::{
    NeoHookean, Skalak, StrainLaw, add_strain_forces, triangle_invariants,
};
use membrane_proc::volume::{add_volume_forces, volume};
use nalgebra::{Rotation3, Unit, Vector3};

const R: f64 = 4.0;
const KS: f64 = 0.0222;
const KV: f64 = 0.7;

/// splitmix64: a tiny seeded generator, so the tests are reproducible without the rand crate.
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [−1, 1).
    fn symmetric(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    fn vector(&mut self) -> Vector3<f64> {
        Vector3::new(self.symmetric(), self.symmetric(), self.symmetric())
    }
}

fn mean_edge(mesh: &Mesh) -> f64 {
    let mut sum = 0.0;
    for &[a, b, c] in &mesh.triangles {
        let p = |i: u32| mesh.nodes[i as usize];
        sum += (p(b) - p(a)).norm() + (p(c) - p(b)).norm() + (p(a) - p(c)).norm();
    }
    sum / (3 * mesh.triangles.len()) as f64
}

/// A level-`level` sphere of radius R, stretched anisotropically (×1.25, ×0.85, ×1.1 along x, y, z)
/// and then shaken by random displacements of up to 10 % of the mean edge per component.
fn deformed(level: u32, seed: u64) -> (Reference, Vec<Vector3<f64>>) {
    let mesh = icosphere(level, R).unwrap();
    let reference = Reference::new(&mesh).unwrap();
    let h = mean_edge(&mesh);
    let mut rng = SplitMix(seed);
    let positions = mesh
        .nodes
        .iter()
        .map(|p| Vector3::new(1.25 * p.x, 0.85 * p.y, 1.1 * p.z) + rng.vector() * (0.1 * h))
        .collect();
    (reference, positions)
}

fn strain(
    law: &dyn StrainLaw,
    reference: &Reference,
    x: &[Vector3<f64>],
) -> (f64, Vec<Vector3<f64>>) {
    let mut f = vec![Vector3::zeros(); x.len()];
    let e = add_strain_forces(law, reference, x, &mut f);
    (e, f)
}

fn vol(reference: &Reference, x: &[Vector3<f64>]) -> (f64, Vec<Vector3<f64>>) {
    let mut f = vec![Vector3::zeros(); x.len()];
    let e = add_volume_forces(KV, reference, x, &mut f);
    (e, f)
}

fn max_norm(f: &[Vector3<f64>]) -> f64 {
    f.iter().map(|v| v.norm()).fold(0.0, f64::max)
}

/// max_i |a_i − b_i| / max_i |b_i|.
fn relative_difference(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    let diff = a
        .iter()
        .zip(b)
        .map(|(p, q)| (p - q).norm())
        .fold(0.0, f64::max);
    diff / max_norm(b)
}

/// −∇E by central differences with step `step`, coordinate by coordinate.
fn finite_difference_forces(
    energy: &dyn Fn(&[Vector3<f64>]) -> f64,
    x: &[Vector3<f64>],
    step: f64,
) -> Vec<Vector3<f64>> {
    let mut y = x.to_vec();
    let mut out = vec![Vector3::zeros(); x.len()];
    for i in 0..x.len() {
        for k in 0..3 {
            y[i][k] = x[i][k] + step;
            let plus = energy(&y);
            y[i][k] = x[i][k] - step;
            let minus = energy(&y);
            y[i][k] = x[i][k];
            out[i][k] = -(plus - minus) / (2.0 * step);
        }
    }
    out
}

fn laws() -> Vec<Box<dyn StrainLaw>> {
    vec![
        Box::new(NeoHookean { shear_modulus: KS }),
        Box::new(Skalak {
            shear_modulus: KS,
            c: 1.0,
        }),
        Box::new(Skalak {
            shear_modulus: KS,
            c: 10.0,
        }),
    ]
}

/// F = −∇E by central finite differences (step 1e-6·r) for neo-Hookean, Skalak C = 1 and C = 10
/// and the volume penalty, on two randomly deformed level-2 meshes: max |F_fd − F| / max |F|
/// ≤ 1e-6 for the whole force vector. Catches any wrong sign, factor, transpose or node
/// assignment in the force formulas.
#[test]
fn forces_are_the_negative_energy_gradient() {
    let step = 1e-6 * R;
    for seed in [1, 2] {
        let (reference, x) = deformed(2, seed);
        for law in laws() {
            let (_, f) = strain(law.as_ref(), &reference, &x);
            let fd = finite_difference_forces(&|y| strain(law.as_ref(), &reference, y).0, &x, step);
            let err = relative_difference(&fd, &f);
            println!("{} seed {seed}: FD relative error {err:.2e}", law.name());
            assert!(err <= 1e-6, "{}: FD relative error {err:e}", law.name());
        }
        let (e, f) = vol(&reference, &x);
        assert!(e > 0.0, "the deformed mesh must have changed volume");
        let fd = finite_difference_forces(&|y| vol(&reference, y).0, &x, step);
        let err = relative_difference(&fd, &f);
        println!("volume seed {seed}: FD relative error {err:.2e}");
        assert!(err <= 1e-6, "volume: FD relative error {err:e}");
    }
}

/// The laws' own derivatives agree with central differences of their energy densities, at
/// random invariants in the physically reachable range (I₂ > −1).
#[test]
fn law_derivatives_match_energy_densities() {
    let mut rng = SplitMix(7);
    for law in laws() {
        for _ in 0..100 {
            let i1 = 0.5 * (rng.symmetric() + 1.0);
            let i2 = 0.6 * rng.symmetric();
            let h = 1e-6;
            let d1 = (law.energy_density(i1 + h, i2) - law.energy_density(i1 - h, i2)) / (2.0 * h);
            let d2 = (law.energy_density(i1, i2 + h) - law.energy_density(i1, i2 - h)) / (2.0 * h);
            let (w1, w2) = law.derivatives(i1, i2);
            let scale = w1.abs().max(w2.abs());
            assert!(
                (d1 - w1).abs() <= 1e-8 * scale,
                "{}: ∂w/∂I₁ {w1} vs {d1}",
                law.name()
            );
            assert!(
                (d2 - w2).abs() <= 1e-8 * scale,
                "{}: ∂w/∂I₂ {w2} vs {d2}",
                law.name()
            );
        }
        assert_eq!(law.energy_density(0.0, 0.0), 0.0, "{}", law.name());
    }
}

/// In the reference state every triangle has I₁ = I₂ = 0, the strain energy and the volume energy
/// are zero and so are all forces (to rounding: |E| ≤ 1e-13 κ_s A₀, |F| ≤ 1e-12 κ_s r), for all laws, also with the capsule
/// moved far from the origin (as in the channel, z ≈ 300).
#[test]
fn reference_state_is_stress_free() {
    let mesh = icosphere(3, R).unwrap();
    let reference = Reference::new(&mesh).unwrap();
    let shift = Vector3::new(25.0, 7.5, 300.0);
    for x in [
        mesh.nodes.clone(),
        mesh.nodes.iter().map(|p| p + shift).collect::<Vec<_>>(),
    ] {
        for t in 0..reference.triangles.len() {
            let (i1, i2) = triangle_invariants(&reference, &x, t);
            assert!(
                i1.abs() < 1e-12 && i2.abs() < 1e-12,
                "triangle {t}: {i1} {i2}"
            );
        }
        for law in laws() {
            let (e, f) = strain(law.as_ref(), &reference, &x);
            assert!(
                e.abs() < 1e-13 * KS * reference.total_area,
                "{}: E = {e}",
                law.name()
            );
            let fmax = max_norm(&f);
            assert!(fmax < 1e-12 * KS * R, "{}: max |F| = {fmax:e}", law.name());
        }
        let (e, f) = vol(&reference, &x);
        assert!(e.abs() < 1e-20, "E_v = {e}");
        let fmax = max_norm(&f);
        assert!(fmax < 1e-13 * KV * R * R, "volume: max |F| = {fmax:e}");
    }
}

fn net_force_and_torque(x: &[Vector3<f64>], f: &[Vector3<f64>]) -> (f64, f64) {
    let fmax = max_norm(f);
    let total: Vector3<f64> = f.iter().sum();
    let torque: Vector3<f64> = x.iter().zip(f).map(|(p, q)| p.cross(q)).sum();
    let xmax = max_norm(x);
    (total.norm() / fmax, torque.norm() / (fmax * xmax))
}

/// On a deformed shape the strain and volume forces sum to zero and carry no torque:
/// |Σ F_i| ≤ 1e-12 max |F| and |Σ x_i × F_i| ≤ 1e-12 max |x| max |F|, with the capsule near the origin and
/// far from it (torques about the origin then test the in-plane balance of every triangle).
#[test]
fn no_net_force_or_torque() {
    let (reference, x0) = deformed(3, 11);
    let shift = Vector3::new(25.0, 7.5, 300.0);
    for x in [x0.clone(), x0.iter().map(|p| p + shift).collect::<Vec<_>>()] {
        for law in laws() {
            let (_, f) = strain(law.as_ref(), &reference, &x);
            let (force, torque) = net_force_and_torque(&x, &f);
            println!(
                "{}: net force {force:.1e}, net torque {torque:.1e}",
                law.name()
            );
            assert!(force < 1e-12 && torque < 1e-12, "{}", law.name());
        }
        let (_, f) = vol(&reference, &x);
        let (force, torque) = net_force_and_torque(&x, &f);
        println!("volume: net force {force:.1e}, net torque {torque:.1e}");
        assert!(force < 1e-12 && torque < 1e-12, "volume");
    }
}

/// Energies are invariant and forces rotate with the mesh under a rigid motion of the deformed
/// shape (random rotation plus translation): |ΔE| ≤ 1e-12 E and max |F' − Q F| ≤ 1e-12 max |F|.
#[test]
fn frame_indifference() {
    let (reference, x) = deformed(2, 5);
    let mut rng = SplitMix(99);
    for _ in 0..3 {
        let axis = Unit::new_normalize(rng.vector());
        let q = Rotation3::from_axis_angle(&axis, 3.0 * rng.symmetric());
        let shift = rng.vector() * 20.0;
        let y: Vec<_> = x.iter().map(|p| q * p + shift).collect();
        let check =
            |name: &str, (e, f): (f64, Vec<Vector3<f64>>), (e2, f2): (f64, Vec<Vector3<f64>>)| {
                let rotated: Vec<_> = f.iter().map(|v| q * v).collect();
                let de = (e2 - e).abs() / e;
                let df = relative_difference(&f2, &rotated);
                assert!(
                    de < 1e-12 && df < 1e-12,
                    "{name}: energy {de:e}, forces {df:e}"
                );
            };
        for law in laws() {
            check(
                law.name(),
                strain(law.as_ref(), &reference, &x),
                strain(law.as_ref(), &reference, &y),
            );
        }
        check("volume", vol(&reference, &x), vol(&reference, &y));
    }
}

/// Closed forms for an isotropic stretch λ (λ₁ = λ₂ = λ, I₁ = 2λ² − 2, I₂ = λ⁴ − 1), written out
/// independently of the library: w(λ) and dw/dλ.
fn isotropic(law: &str, c: f64, lambda: f64) -> (f64, f64) {
    let l2 = lambda * lambda;
    match law {
        "neo-Hookean" => (
            0.5 * KS * (2.0 * l2 - 3.0 + 1.0 / (l2 * l2)),
            2.0 * KS * (lambda - lambda.powi(-5)),
        ),
        _ => {
            let (i1, i2) = (2.0 * l2 - 2.0, l2 * l2 - 1.0);
            (
                0.25 * KS * (i1 * i1 + 2.0 * i1 - 2.0 * i2 + c * i2 * i2),
                KS * (2.0 * lambda * (l2 - 1.0) + 2.0 * c * lambda * l2 * (l2 * l2 - 1.0)),
            )
        }
    }
}

/// Uniform inflation of the sphere to radius λr (λ = 1.2). The energy equals A₀ w(λ) with A₀ the
/// mesh's reference area (to 1e-12). The total radial force Σ F_i·n̂_i equals −dE/dR =
/// −(A₀/r) dw/dλ exactly (to 1e-12, every level: Euler's identity for a uniform scaling), and
/// approaches the continuum −4πr dw/dλ with the error falling ≥ 3.5× per level (levels 1..4).
/// Node by node the forces are exactly F_i = −T ∂A/∂x_i (to 1e-12), T = w'(λ)/(2λ) the isotropic
/// membrane tension and A the current area, computed independently from the geometry; and the
/// radial part obeys the Laplace law node by node, −F_i·n̂_i = (2T/λr)·A_i^Vor with A_i^Vor the
/// node's current Voronoi (circumcentric) area (to 1e-12). Printed diagnostics: the per-node
/// deviation from the Laplace law with barycentric areas (A_i = ⅓ of the node's triangle areas),
/// which does not converge on the irregular icosphere, and the tangential part of the forces.
#[test]
fn inflated_sphere_matches_the_analytic_tension() {
    let lambda = 1.2;
    let named: [(Box<dyn StrainLaw>, f64); 3] = [
        (Box::new(NeoHookean { shear_modulus: KS }), 0.0),
        (
            Box::new(Skalak {
                shear_modulus: KS,
                c: 1.0,
            }),
            1.0,
        ),
        (
            Box::new(Skalak {
                shear_modulus: KS,
                c: 10.0,
            }),
            10.0,
        ),
    ];
    for (law, c) in &named {
        let (w, dw) = isotropic(law.name(), *c, lambda);
        let continuum = -4.0 * std::f64::consts::PI * R * dw;
        let mut last = f64::INFINITY;
        for level in 1..=4 {
            let mesh = icosphere(level, R).unwrap();
            let reference = Reference::new(&mesh).unwrap();
            let x: Vec<_> = mesh.nodes.iter().map(|p| p * lambda).collect();
            let (e, f) = strain(law.as_ref(), &reference, &x);
            let a0 = reference.total_area;
            assert!(
                (e - a0 * w).abs() <= 1e-12 * a0 * w,
                "{} level {level}: E {e} vs {}",
                law.name(),
                a0 * w
            );
            let radial: f64 = f
                .iter()
                .zip(&x)
                .map(|(fi, xi)| fi.dot(&xi.normalize()))
                .sum();
            let exact = -(a0 / R) * dw;
            assert!(
                (radial - exact).abs() <= 1e-12 * exact.abs(),
                "{} level {level}: {radial} vs {exact}",
                law.name()
            );
            let err = (radial / continuum - 1.0).abs();
            // Node by node: in a state of isotropic tension T = w'(λ)/(2λ) the forces are exactly
            // F_i = −T ∂A/∂x_i, with ∂A_t/∂x₀ = ½ n̂_t × (x₂ − x₁) (cyclic) the current area gradient.
            let tension = dw / (2.0 * lambda);
            let mut area_gradient = vec![Vector3::zeros(); x.len()];
            let mut node_area = vec![0.0; x.len()];
            let mut voronoi = vec![0.0; x.len()];
            for (t, &[a, b, c]) in reference.triangles.iter().enumerate() {
                let (p, q, s) = (x[a as usize], x[b as usize], x[c as usize]);
                let n = (q - p).cross(&(s - p)).normalize();
                area_gradient[a as usize] += n.cross(&(s - q)) * 0.5;
                area_gradient[b as usize] += n.cross(&(p - s)) * 0.5;
                area_gradient[c as usize] += n.cross(&(q - p)) * 0.5;
                for n in [a, b, c] {
                    node_area[n as usize] += reference.area[t] / 3.0;
                }
                // Voronoi (circumcentric) share of each corner, (|PQ|² cot R + |PR|² cot Q)/8.
                let cot = |o: Vector3<f64>, u: Vector3<f64>, v: Vector3<f64>| {
                    let (e1, e2) = (u - o, v - o);
                    e1.dot(&e2) / e1.cross(&e2).norm()
                };
                let (cp, cq, cs) = (cot(p, q, s), cot(q, s, p), cot(s, p, q));
                assert!(
                    cp > 0.0 && cq > 0.0 && cs > 0.0,
                    "icosphere triangles are acute"
                );
                voronoi[a as usize] +=
                    ((p - q).norm_squared() * cs + (p - s).norm_squared() * cq) / 8.0;
                voronoi[b as usize] +=
                    ((q - s).norm_squared() * cp + (q - p).norm_squared() * cs) / 8.0;
                voronoi[c as usize] +=
                    ((s - p).norm_squared() * cq + (s - q).norm_squared() * cp) / 8.0;
            }
            let expected: Vec<_> = area_gradient.iter().map(|g| -g * tension).collect();
            let node_exact = relative_difference(&f, &expected);
            assert!(
                node_exact < 1e-12,
                "{} level {level}: F ≠ −T∇A ({node_exact:e})",
                law.name()
            );
            // The Laplace law node by node: the radial force is the pressure jump 2T/R times the
            // node's current Voronoi area, exactly (all nodes on one sphere).
            let laplace_voronoi = f
                .iter()
                .zip(&x)
                .zip(&voronoi)
                .map(|((fi, xi), ai)| {
                    (-fi.dot(&xi.normalize()) / (2.0 * tension / (lambda * R) * ai) - 1.0).abs()
                })
                .fold(0.0, f64::max);
            assert!(
                laplace_voronoi < 1e-12,
                "{} level {level}: Laplace law with Voronoi areas {laplace_voronoi:e}",
                law.name()
            );
            // Diagnostics: the Laplace law (2T/R)·λ²A_i = w'·A_i/r with A_i a third of the node's
            // reference triangle area, and the tangential part of the nodal forces.
            let mut laplace: f64 = 0.0;
            let mut tangential: f64 = 0.0;
            for ((fi, xi), ai) in f.iter().zip(&x).zip(&node_area) {
                let n = xi.normalize();
                let fr = fi.dot(&n);
                laplace = laplace.max((-fr / (dw * ai / R) - 1.0).abs());
                tangential = tangential.max((fi - n * fr).norm() / fr.abs());
            }
            println!(
                "{} level {level}: Σ F·n̂ vs continuum −4πr w' {err:.3e}; F = −T∇A to {node_exact:.1e}; \
                 Laplace law, Voronoi areas {laplace_voronoi:.1e}; \
                 worst node vs Laplace law {laplace:.3e}; worst tangential/radial {tangential:.3e}",
                law.name()
            );
            assert!(radial < 0.0, "an inflated membrane pulls inward");
            assert!(
                err < last / 3.5,
                "{} level {level}: error {err:e} after {last:e}",
                law.name()
            );
            last = err;
        }
        assert!(last < 2e-3);
    }
}

/// One flat triangle in the x-y plane.
fn flat_triangle() -> (Reference, Vec<Vector3<f64>>) {
    let mesh = Mesh {
        nodes: vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1.0, 0.1, 0.0),
            Vector3::new(0.3, 0.9, 0.0),
        ],
        triangles: vec![[0, 1, 2]],
    };
    let reference = Reference::new(&mesh).unwrap();
    (reference, mesh.nodes)
}

/// Small simple in-plane shear x' = x + γy of one flat triangle: I₁ = γ², I₂ = 0, and both laws give
/// w = κ_s γ²/2 to leading order (the same small-deformation shear modulus κ_s = G_s). Exactly,
/// w_NH = κ_s γ²/2 and w_Sk = κ_s(γ²/2 + γ⁴/4), so the energies differ by κ_s γ⁴/4: relative γ²/2.
/// Checked for γ = 0.2 … 0.01: I₁ = γ², I₂ = 0 (1e-14), E_NH = A₀κ_sγ²/2 (1e-9 relative) and
/// E_Sk − E_NH = A₀κ_sγ⁴/4 (1e-6 relative).
#[test]
fn small_shear_gives_the_same_shear_modulus() {
    let (reference, x) = flat_triangle();
    let a0 = reference.total_area;
    let nh = NeoHookean { shear_modulus: KS };
    for c in [1.0, 10.0] {
        let sk = Skalak {
            shear_modulus: KS,
            c,
        };
        for gamma in [0.2, 0.1, 0.03, 0.01] {
            let y: Vec<_> = x
                .iter()
                .map(|p| Vector3::new(p.x + gamma * p.y, p.y, p.z))
                .collect();
            let (i1, i2) = triangle_invariants(&reference, &y, 0);
            assert!(
                (i1 - gamma * gamma).abs() < 1e-14 && i2.abs() < 1e-14,
                "{i1} {i2}"
            );
            let (e_nh, _) = strain(&nh, &reference, &y);
            let (e_sk, _) = strain(&sk, &reference, &y);
            let shear = a0 * KS * gamma * gamma / 2.0;
            assert!(
                (e_nh / shear - 1.0).abs() < 1e-9,
                "neo-Hookean {e_nh} vs {shear}"
            );
            let rel = e_sk / e_nh - 1.0;
            let quartic = (e_sk - e_nh) / (a0 * KS * gamma.powi(4) / 4.0) - 1.0;
            println!(
                "γ = {gamma}, C = {c}: (E_Sk − E_NH)/E_NH = {rel:.6e} (γ²/2 = {:.6e}), \
                 (E_Sk − E_NH)/(A₀κ_sγ⁴/4) − 1 = {quartic:.1e}",
                gamma * gamma / 2.0
            );
            assert!(quartic.abs() < 1e-6, "γ {gamma}: {rel:e}");
        }
    }
}

/// Small isotropic dilation of one flat triangle, stretch 1 + ε: K_est = 2w/α², α = ΔA/A₀, tends to
/// the area-dilation modulus K = 3κ_s (neo-Hookean) and κ_s(1 + 2C) (Skalak: 3κ_s for C = 1, 21κ_s
/// for C = 10), to within 10 ε relative, and matches the laws' `area_modulus()`.
#[test]
fn area_dilation_moduli() {
    let (reference, x) = flat_triangle();
    let a0 = reference.total_area;
    let nh = NeoHookean { shear_modulus: KS };
    let sk1 = Skalak {
        shear_modulus: KS,
        c: 1.0,
    };
    let sk10 = Skalak {
        shear_modulus: KS,
        c: 10.0,
    };
    let cases: [(&dyn StrainLaw, f64, f64); 3] = [
        (&nh, 3.0 * KS, nh.area_modulus()),
        (&sk1, 3.0 * KS, sk1.area_modulus()),
        (&sk10, 21.0 * KS, sk10.area_modulus()),
    ];
    for (law, k, k_law) in cases {
        assert!((k_law - k).abs() < 1e-15, "{}", law.name());
        for eps in [1e-3, 1e-4] {
            let y: Vec<_> = x.iter().map(|p| p * (1.0 + eps)).collect();
            let (e, _) = strain(law, &reference, &y);
            let alpha = (1.0 + eps) * (1.0 + eps) - 1.0;
            let k_est = 2.0 * e / a0 / (alpha * alpha);
            println!("{} ε = {eps:e}: K = {:.6} κ_s", law.name(), k_est / KS);
            assert!(
                (k_est / k - 1.0).abs() < 10.0 * eps,
                "{}: K {k_est} vs {k}",
                law.name()
            );
        }
    }
}

/// Volume: the level-4 icosphere's V₀ agrees with `Mesh::volume`, and a uniform scaling by s gives
/// V = s³V₀ and E_v = (κ_v/2)(s³ − 1)²V₀, with inward forces when inflated.
#[test]
fn volume_of_a_scaled_sphere() {
    let mesh = icosphere(4, R).unwrap();
    let reference = Reference::new(&mesh).unwrap();
    assert!((reference.volume - mesh.volume()).abs() < 1e-12 * mesh.volume());
    let s: f64 = 1.05;
    let x: Vec<_> = mesh
        .nodes
        .iter()
        .map(|p| p * s + Vector3::new(0.0, 0.0, 300.0))
        .collect();
    let v = volume(&reference.triangles, &x);
    assert!((v / (s.powi(3) * reference.volume) - 1.0).abs() < 1e-12);
    let (e, f) = vol(&reference, &x);
    let expected = 0.5 * KV * (s.powi(3) - 1.0).powi(2) * reference.volume;
    assert!((e / expected - 1.0).abs() < 1e-10, "{e} vs {expected}");
    let centre = Vector3::new(0.0, 0.0, 300.0);
    assert!(
        f.iter()
            .zip(&x)
            .all(|(fi, xi)| fi.dot(&(xi - centre)) < 0.0)
    );
}

/// Degenerate triangles and bad indices are errors naming the triangle.
#[test]
fn bad_meshes_are_errors() {
    let nodes = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(2.0, 0.0, 0.0),
    ];
    let mesh = Mesh {
        nodes: nodes.clone(),
        triangles: vec![[0, 1, 2], [0, 1, 3]],
    };
    match Reference::new(&mesh) {
        Err(ReferenceError::Degenerate { triangle, area, .. }) => {
            assert_eq!(triangle, 1);
            assert_eq!(area, 0.0);
        }
        other => panic!("expected a degenerate triangle, got {other:?}"),
    }
    let message = Reference::new(&mesh).unwrap_err().to_string();
    assert!(message.contains("triangle 1"), "{message}");
    let mesh = Mesh {
        nodes,
        triangles: vec![[0, 1, 2], [0, 1, 4]],
    };
    assert_eq!(
        Reference::new(&mesh),
        Err(ReferenceError::NodeIndex {
            triangle: 1,
            node: 4,
            node_count: 4
        })
    );
}
