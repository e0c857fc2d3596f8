//! Helfrich bending forces (SPEC.md §3): curvatures and energy of a sphere, zero force on a
//! sphere, relaxation of an ellipsoid and of a bump, agreement with −∇ of the discrete energy,
//! momentum balance and rigid-motion invariance. Run with `--nocapture` to see the measured
//! numbers per level.

use std::f64::consts::PI;

use membrane_proc::bending::{BendingWorkspace, add_bending_forces, curvatures, helfrich_energy};
use membrane_proc::{Mesh, icosphere};
use nalgebra::{Rotation3, Vector3};

const R: f64 = 4.0;
const KAPPA: f64 = 0.3;

fn sphere(level: u32) -> Mesh {
    match icosphere(level, R) {
        Ok(m) => m,
        Err(e) => panic!("icosphere({level}, {R}): {e}"),
    }
}

/// The level-`level` icosphere of radius R scaled by (1.2, 1, 0.85).
fn ellipsoid(level: u32) -> Mesh {
    let mut m = sphere(level);
    for p in &mut m.nodes {
        p.x *= 1.2;
        p.z *= 0.85;
    }
    m
}

fn forces(kappa: f64, m: &Mesh, ws: &mut BendingWorkspace) -> (Vec<Vector3<f64>>, f64) {
    let mut f = vec![Vector3::zeros(); m.nodes.len()];
    let e = add_bending_forces(kappa, &m.triangles, &m.nodes, ws, &mut f);
    (f, e)
}

fn energy(kappa: f64, m: &Mesh, x: &[Vector3<f64>], ws: &mut BendingWorkspace) -> f64 {
    helfrich_energy(kappa, &m.triangles, x, ws)
}

/// −∇E_b by central differences, step `h` (lattice units).
fn fd_forces(kappa: f64, m: &Mesh, h: f64) -> Vec<Vector3<f64>> {
    let mut ws = BendingWorkspace::new(m.nodes.len());
    let mut x = m.nodes.clone();
    let mut g = vec![Vector3::zeros(); x.len()];
    for i in 0..x.len() {
        for d in 0..3 {
            let x0 = x[i][d];
            x[i][d] = x0 + h;
            let ep = energy(kappa, m, &x, &mut ws);
            x[i][d] = x0 - h;
            let em = energy(kappa, m, &x, &mut ws);
            x[i][d] = x0;
            g[i][d] = -(ep - em) / (2.0 * h);
        }
    }
    g
}

fn dot_all(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p.dot(q)).sum()
}

fn norm_all(a: &[Vector3<f64>]) -> f64 {
    dot_all(a, a).sqrt()
}

/// H → 1/r and K → 1/r² at every node of the icosphere, the worst node converging as O(h²)
/// (error ÷ ≈4 per level; at level 1 every one-ring is symmetric and H is exact, so H's
/// convergence is checked from level 2); Σ A_mixed = mesh area and Σ K_i A_i = 4π
/// (Gauss–Bonnet) to rounding at every level.
#[test]
fn sphere_curvatures_converge() {
    let mut dev = Vec::new();
    for level in 1..=5 {
        let m = sphere(level);
        let mut ws = BendingWorkspace::new(m.nodes.len());
        let (h, k) = curvatures(&m.triangles, &m.nodes, &mut ws);
        let dh = h.iter().map(|h| (h * R - 1.0).abs()).fold(0.0, f64::max);
        let dk = k
            .iter()
            .map(|k| (k * R * R - 1.0).abs())
            .fold(0.0, f64::max);
        let area: f64 = ws.mixed_areas().iter().sum();
        let gauss_bonnet: f64 = ws
            .gaussian_curvature()
            .iter()
            .zip(ws.mixed_areas())
            .map(|(k, a)| k * a)
            .sum();
        println!(
            "level {level}: max |H r − 1| = {dh:.3e}, max |K r² − 1| = {dk:.3e}, \
             ΣA_mixed/A − 1 = {:.1e}, ΣKA − 4π = {:.1e}",
            area / m.area() - 1.0,
            gauss_bonnet - 4.0 * PI
        );
        assert!((area / m.area() - 1.0).abs() < 1e-12);
        assert!((gauss_bonnet - 4.0 * PI).abs() < 1e-10);
        dev.push((dh, dk));
    }
    for level in 2..5 {
        let ((h0, k0), (h1, k1)) = (dev[level - 1], dev[level]);
        assert!(h1 < h0 / 3.0, "H, level {}: {h1:e} after {h0:e}", level + 1);
        assert!(k1 < k0 / 3.0, "K, level {}: {k1:e} after {k0:e}", level + 1);
    }
    assert!(dev[0].1 < dev[1].1 * 5.0 && dev[0].1 > dev[1].1);
    assert!(
        dev.iter().all(|(dh, dk)| *dh < 2e-4 && *dk < 0.1),
        "{dev:?}"
    );
    assert!(dev[4].0 < 3e-6 && dev[4].1 < 5e-4, "level 5: {:?}", dev[4]);
}

/// E_b = 2κ_b Σ H² A → 8πκ_b on the icosphere, from below (the polyhedron's area is smaller
/// than the sphere's), the error falling ≈4× per level; the same value from `helfrich_energy`
/// and from `add_bending_forces`.
#[test]
fn sphere_energy_tends_to_8_pi_kappa() {
    let mut last = f64::INFINITY;
    for level in 1..=5 {
        let m = sphere(level);
        let mut ws = BendingWorkspace::new(m.nodes.len());
        let e = energy(KAPPA, &m, &m.nodes, &mut ws);
        let (_, e_f) = forces(KAPPA, &m, &mut ws);
        let err = (e / (8.0 * PI * KAPPA) - 1.0).abs();
        println!(
            "level {level}: E_b/(8πκ_b) − 1 = {:.3e}",
            e / (8.0 * PI * KAPPA) - 1.0
        );
        assert!((e - e_f).abs() <= 1e-12 * e);
        assert!(e < 8.0 * PI * KAPPA);
        assert!(err < last / 3.5, "level {level}: {err} after {last}");
        last = err;
    }
    assert!(last < 5e-4, "level 5: {last}");
}

/// The bending force on a sphere is nearly zero. Per level: max |F_i| / (2κ_b A_i / r³), and
/// its two parts, max |2H(H² − K)| r³ and max |Δ_s H| r³ (and the area-weighted RMS of the
/// latter). The total falls with every level; the nonlinear part converges as O(h²), but
/// Δ_s H does not converge in the max norm: the O(h²) mesh-pattern error of H, differentiated
/// twice on the mesh scale, stays O(1) (≈ 3.5·10⁻³/r³ from level 2 on; its RMS falls slowly).
/// So the sphere's force bottoms out near 3.5·10⁻³ of the natural scale.
#[test]
fn sphere_force_vanishes() {
    let mut rows = Vec::new();
    for level in 1..=5 {
        let m = sphere(level);
        let mut ws = BendingWorkspace::new(m.nodes.len());
        let (f, _) = forces(KAPPA, &m, &mut ws);
        let rel = f
            .iter()
            .zip(ws.mixed_areas())
            .map(|(f, a)| f.norm() / (2.0 * KAPPA * a / R.powi(3)))
            .fold(0.0, f64::max);
        let r3 = R.powi(3);
        let nonlinear = ws
            .mean_curvature()
            .iter()
            .zip(ws.gaussian_curvature())
            .map(|(h, k)| (2.0 * h * (h * h - k) * r3).abs())
            .fold(0.0, f64::max);
        let lap = ws
            .laplacian_h()
            .iter()
            .map(|l| (l * r3).abs())
            .fold(0.0, f64::max);
        let lap_rms = (ws
            .laplacian_h()
            .iter()
            .zip(ws.mixed_areas())
            .map(|(l, a)| (l * r3).powi(2) * a)
            .sum::<f64>()
            / m.area())
        .sqrt();
        println!(
            "level {level}: max |F_i|/(2κ_b A_i/r³) = {rel:.3e}; max |2H(H²−K)| r³ = \
             {nonlinear:.3e}, max |Δ_s H| r³ = {lap:.3e} (RMS {lap_rms:.3e})"
        );
        rows.push((rel, nonlinear, lap, lap_rms));
    }
    for level in 1..5 {
        let (prev, next) = (rows[level - 1], rows[level]);
        assert!(
            next.0 < prev.0,
            "level {}: {next:?} after {prev:?}",
            level + 1
        );
        assert!(
            next.1 < prev.1 / 3.0,
            "level {}: {next:?} after {prev:?}",
            level + 1
        );
        assert!(
            next.3 < prev.3 || level == 1,
            "level {}: {next:?}",
            level + 1
        );
    }
    assert!(rows.iter().all(|r| r.2 < 5e-3), "{rows:?}");
    assert!(rows[2].0 < 0.02 && rows[4].0 < 6e-3, "{rows:?}");
}

/// κ_b = 0 adds nothing and returns 0.
#[test]
fn zero_modulus_adds_nothing() {
    let m = ellipsoid(2);
    let mut ws = BendingWorkspace::new(m.nodes.len());
    let before: Vec<Vector3<f64>> = (0..m.nodes.len())
        .map(|i| Vector3::new(i as f64, -1.0, 0.5))
        .collect();
    let mut f = before.clone();
    let e = add_bending_forces(0.0, &m.triangles, &m.nodes, &mut ws, &mut f);
    assert_eq!(e, 0.0);
    assert_eq!(f, before);
    assert_eq!(helfrich_energy(0.0, &m.triangles, &m.nodes, &mut ws), 0.0);
}

/// Forces add to what is there.
#[test]
fn forces_accumulate() {
    let m = ellipsoid(2);
    let mut ws = BendingWorkspace::new(m.nodes.len());
    let (f, _) = forces(KAPPA, &m, &mut ws);
    let offset = Vector3::new(1.0, 2.0, 3.0);
    let mut g = vec![offset; m.nodes.len()];
    add_bending_forces(KAPPA, &m.triangles, &m.nodes, &mut ws, &mut g);
    for (f, g) in f.iter().zip(&g) {
        assert!((g - offset - f).norm() < 1e-12);
    }
}

/// On the ellipsoid 1.2 × 1 × 0.85 (level 3) a small step x ← x + εF lowers E_b, by about the
/// first-order amount ε Σ |F|² once the step is small; the long-axis tips are pulled inward and
/// the short-axis tips (the flattest points: H minimal so Δ_s H > 0, and H² > K) pushed outward.
/// Steps with a largest displacement ≥ 3·10⁻³ r overshoot the stiff mesh-scale bending modes and
/// raise E_b (printed): the explicit-step stability limit, not a sign error.
#[test]
fn force_relaxes_an_ellipsoid() {
    let m = ellipsoid(3);
    let mut ws = BendingWorkspace::new(m.nodes.len());
    let (f, e0) = forces(KAPPA, &m, &mut ws);
    let fmax = f.iter().map(|f| f.norm()).fold(0.0, f64::max);
    for step in [1e-2, 3e-3, 1e-3, 1e-4, 1e-5, 1e-6] {
        let eps = step * R / fmax;
        let x: Vec<Vector3<f64>> = m.nodes.iter().zip(&f).map(|(x, f)| x + eps * f).collect();
        let e1 = energy(KAPPA, &m, &x, &mut ws);
        let predicted = -eps * dot_all(&f, &f);
        println!(
            "max step {step:.0e} r: ΔE_b = {:.4e}, −ε Σ|F|² = {predicted:.4e}, ratio {:.4}",
            e1 - e0,
            (e1 - e0) / predicted
        );
        let ratio = (e1 - e0) / predicted;
        if step <= 1e-3 {
            assert!(e1 < e0, "step {step}: {e1} ≥ {e0}");
        }
        if step <= 1e-6 {
            assert!((ratio - 1.0).abs() < 0.03, "step {step}: ratio {ratio}");
        }
    }
    let tip_x = m.nodes.iter().map(|p| p.x.abs()).fold(0.0, f64::max);
    let tip_z = m.nodes.iter().map(|p| p.z.abs()).fold(0.0, f64::max);
    let mut tips = (0, 0);
    for (p, f) in m.nodes.iter().zip(&f) {
        if p.x.abs() > tip_x - 1e-9 {
            println!("long-axis tip {p:?}: F = {f:?}");
            assert!(f.x * p.x.signum() < 0.0, "tip {p:?} not pulled in: {f:?}");
            tips.0 += 1;
        }
        if p.z.abs() > tip_z - 1e-9 {
            println!("short-axis tip {p:?}: F = {f:?}");
            assert!(f.z * p.z.signum() > 0.0, "tip {p:?} not pushed out: {f:?}");
            tips.1 += 1;
        }
    }
    assert!(tips.0 == 2 && tips.1 == 2, "{tips:?}");
}

/// A sphere with one node lifted outward by 5 % of r: that node is pushed back (F·n < 0) and E_b
/// rose.
#[test]
fn bump_is_pushed_back() {
    let mut m = sphere(3);
    let mut ws = BendingWorkspace::new(m.nodes.len());
    let e_sphere = energy(KAPPA, &m, &m.nodes, &mut ws);
    let i = 100;
    let n = m.nodes[i].normalize();
    m.nodes[i] += 0.05 * R * n;
    let (f, e) = forces(KAPPA, &m, &mut ws);
    println!(
        "bump: E_b/E_sphere = {:.4}, F_i·n = {:.4e}",
        e / e_sphere,
        f[i].dot(&n)
    );
    assert!(e > e_sphere);
    assert!(f[i].dot(&n) < 0.0);
}

struct Agreement {
    /// cos(F, −∇E) over all 3N components.
    cos: f64,
    /// |F + ∇E| / |∇E|.
    rel: f64,
    /// cos of the normal components F·n and −∇E·n.
    cos_n: f64,
    /// |tangential part of ∇E| / |∇E|.
    tangential: f64,
    /// Σ F·(−∇E) / Σ |∇E|²: F's work along the true descent direction, relative.
    work: f64,
    /// |F| / |∇E|.
    ratio: f64,
}

fn agreement(m: &Mesh) -> Agreement {
    let mut ws = BendingWorkspace::new(m.nodes.len());
    let (f, _) = forces(KAPPA, m, &mut ws);
    let normals = ws.normals().to_vec();
    let g = fd_forces(KAPPA, m, 1e-5 * R);
    let diff: Vec<Vector3<f64>> = f.iter().zip(&g).map(|(f, g)| f - g).collect();
    let gn: Vec<f64> = g.iter().zip(&normals).map(|(g, n)| g.dot(n)).collect();
    let fnorm: Vec<f64> = f.iter().zip(&normals).map(|(f, n)| f.dot(n)).collect();
    let cos_n = gn.iter().zip(&fnorm).map(|(a, b)| a * b).sum::<f64>()
        / (gn.iter().map(|a| a * a).sum::<f64>() * fnorm.iter().map(|a| a * a).sum::<f64>()).sqrt();
    let tangential = g
        .iter()
        .zip(&normals)
        .map(|(g, n)| (g - g.dot(n) * n).norm_squared())
        .sum::<f64>()
        .sqrt()
        / norm_all(&g);
    Agreement {
        cos: dot_all(&f, &g) / (norm_all(&f) * norm_all(&g)),
        rel: norm_all(&diff) / norm_all(&g),
        cos_n,
        tangential,
        work: dot_all(&f, &g) / dot_all(&g, &g),
        ratio: norm_all(&f) / norm_all(&g),
    }
}

fn print_agreement(level: u32, a: &Agreement) {
    println!(
        "level {level}: cos(F, −∇E) = {:.4}, |F + ∇E|/|∇E| = {:.4}, normal parts cos = {:.4}, \
         |(∇E)_t|/|∇E| = {:.4}, ΣF·(−∇E)/Σ|∇E|² = {:.4}, |F|/|∇E| = {:.4}",
        a.cos, a.rel, a.cos_n, a.tangential, a.work, a.ratio
    );
}

/// The strong-form force against −∇E_b of the discrete energy by central differences (step
/// 10⁻⁵ r) on the ellipsoid. The strong form is the discretised continuum variation, not the
/// exact gradient of the discrete energy (which also has tangential, mesh-quality components),
/// so they agree up to discretisation error, which falls with refinement: measured at level 2
/// cos = 0.9957, |F + ∇E|/|∇E| = 0.110, work ratio 1.049; at level 3 cos = 0.9985, 0.056,
/// 1.007. Asserted at level 3 with about 2× margin: cos > 0.995, relative difference < 0.1,
/// work ratio within 3 %, |F|/|∇E| within 5 %; and level 3 closer than level 2. A factor-2
/// slip in either term, a dropped term or a wrong sign fails these.
#[test]
fn force_matches_minus_gradient_of_energy() {
    let a2 = agreement(&ellipsoid(2));
    print_agreement(2, &a2);
    let a3 = agreement(&ellipsoid(3));
    print_agreement(3, &a3);
    assert!(
        a3.cos > 0.995 && a3.cos_n > 0.995,
        "cos {} {}",
        a3.cos,
        a3.cos_n
    );
    assert!(a3.rel < 0.1, "relative difference {}", a3.rel);
    assert!((a3.work - 1.0).abs() < 0.03, "work ratio {}", a3.work);
    assert!((a3.ratio - 1.0).abs() < 0.05, "norm ratio {}", a3.ratio);
    assert!(a3.rel < a2.rel && a3.cos > a2.cos);
}

/// The same comparison at level 4 (slow in debug builds; run with `--ignored`).
#[test]
#[ignore]
fn force_matches_minus_gradient_of_energy_level_4() {
    let a4 = agreement(&ellipsoid(4));
    print_agreement(4, &a4);
    assert!(a4.cos > 0.995 && a4.rel < 0.1, "{} {}", a4.cos, a4.rel);
}

/// An asymmetric closed shape: the ellipsoid made egg-shaped along x (x ← x (1 + 0.25 z/r)) and
/// with a smooth bump on one side. The plain ellipsoid is centrally symmetric, so Σ F_i = 0 there
/// by symmetry alone and would test nothing.
fn egg(level: u32) -> Mesh {
    let mut m = ellipsoid(level);
    let dir = Vector3::new(0.3, 0.8, 0.5).normalize();
    for p in &mut m.nodes {
        p.x *= 1.0 + 0.25 * p.z / R;
        let c = p.normalize().dot(&dir);
        if c > 0.7 {
            *p *= 1.0 + 0.15 * ((c - 0.7) / 0.3).powi(2);
        }
    }
    m
}

/// Σ F_i ≈ 0 on deformed closed shapes (measured relative to Σ |F_i|). The strong form does
/// not conserve momentum exactly (F_i ∥ n_i, and n_i varies), so on the egg it is a
/// discretisation error, measured 2.9·10⁻³, 5.9·10⁻⁴, 1.8·10⁻⁴ at levels 2, 3, 4 (O(h²));
/// asserted below 5·10⁻³, 10⁻³, 3·10⁻⁴. On the symmetric ellipsoid it is rounding.
#[test]
fn total_force_nearly_vanishes() {
    let mut rows = Vec::new();
    for level in 2..=4 {
        for (name, m) in [("ellipsoid", ellipsoid(level)), ("egg", egg(level))] {
            let mut ws = BendingWorkspace::new(m.nodes.len());
            let (f, _) = forces(KAPPA, &m, &mut ws);
            let total: Vector3<f64> = f.iter().sum();
            let abs: f64 = f.iter().map(|f| f.norm()).sum();
            let rel = total.norm() / abs;
            println!("{name} level {level}: |ΣF|/Σ|F| = {rel:.3e}");
            rows.push((name, level, rel));
        }
    }
    for &(name, level, rel) in &rows {
        match name {
            "ellipsoid" => assert!(rel < 1e-12, "{name} {level}: {rel}"),
            _ => assert!(
                rel < [5e-3, 1e-3, 3e-4][level as usize - 2],
                "{name} {level}: {rel}"
            ),
        }
    }
}

/// Translating the mesh leaves the forces unchanged; rotating it rotates them.
#[test]
fn rigid_motion_invariance() {
    let m = ellipsoid(3);
    let mut ws = BendingWorkspace::new(m.nodes.len());
    let (f, e) = forces(KAPPA, &m, &mut ws);
    let fmax = f.iter().map(|f| f.norm()).fold(0.0, f64::max);
    let rot = Rotation3::from_euler_angles(0.3, -1.1, 2.0);
    let shift = Vector3::new(17.5, -3.25, 40.0);
    let mut moved = m.clone();
    for p in &mut moved.nodes {
        *p = rot * *p + shift;
    }
    let (g, e2) = forces(KAPPA, &moved, &mut ws);
    let dev = f
        .iter()
        .zip(&g)
        .map(|(f, g)| (rot * f - g).norm())
        .fold(0.0, f64::max);
    println!(
        "rigid motion: max |R F − F'|/max|F| = {:.2e}, ΔE/E = {:.1e}",
        dev / fmax,
        e2 / e - 1.0
    );
    assert!(dev < 1e-9 * fmax);
    assert!((e2 - e).abs() < 1e-12 * e);
}

/// Scale invariance: E_b = 2κ_b ∫H² dA is unchanged by x ← λx, so the forces do no work on a
/// dilation, Σ F_i·(x_i − c) = 0 (the discrete energy is exactly scale invariant; the strong form
/// up to discretisation error). This balances 2H(H² − K) against Δ_s H, which the ellipsoid's
/// force (dominated by Δ_s H) checks only weakly. Measured relative to Σ|F_i||x_i − c|:
/// ellipsoid 4.0·10⁻², 8.6·10⁻³, 2.0·10⁻³ and egg 1.8·10⁻², 3.0·10⁻³, 6.1·10⁻⁴ at levels
/// 2, 3, 4 (O(h²)), while the nonlinear term alone does 2–7·10⁻² of work: asserted below
/// 2·10⁻² at level 3 and 5·10⁻³ at level 4, falling with level, so halving or doubling the
/// nonlinear term fails.
#[test]
fn forces_do_no_work_on_a_dilation() {
    let mut rows = Vec::new();
    for level in 2..=4 {
        for (name, m) in [("ellipsoid", ellipsoid(level)), ("egg", egg(level))] {
            let mut ws = BendingWorkspace::new(m.nodes.len());
            let (f, _) = forces(KAPPA, &m, &mut ws);
            let c: Vector3<f64> = m.nodes.iter().sum::<Vector3<f64>>() / m.nodes.len() as f64;
            let work: f64 = f.iter().zip(&m.nodes).map(|(f, x)| f.dot(&(x - c))).sum();
            let scale: f64 = f
                .iter()
                .zip(&m.nodes)
                .map(|(f, x)| f.norm() * (x - c).norm())
                .sum();
            let nonlinear: f64 = (0..m.nodes.len())
                .map(|i| {
                    let (h, k) = (ws.mean_curvature()[i], ws.gaussian_curvature()[i]);
                    (2.0 * KAPPA * 2.0 * h * (h * h - k) * ws.mixed_areas()[i])
                        * ws.normals()[i].dot(&(m.nodes[i] - c))
                })
                .sum();
            println!(
                "{name} level {level}: ΣF·(x−c)/Σ|F||x−c| = {:.3e} (nonlinear term's share {:.3e})",
                work / scale,
                nonlinear / scale
            );
            rows.push((name, level, (work / scale).abs(), (nonlinear / scale).abs()));
        }
    }
    for pair in rows.windows(3) {
        let (a, b) = (pair[0], pair[2]);
        assert!(a.0 == b.0 && b.2 < a.2, "{a:?} → {b:?}");
    }
    for &(name, level, work, nonlinear) in &rows {
        match level {
            3 => assert!(work < 2e-2, "{name} {level}: {work}"),
            4 => assert!(
                work < 5e-3 && nonlinear > 5.0 * work,
                "{name} {level}: {work}"
            ),
            _ => {}
        }
    }
}

/// Mixed areas on a "pillow" (one triangle and its reverse, a closed degenerate surface): an
/// obtuse triangle gives A/2 at the obtuse corner and A/4 at the others (each twice), an
/// equilateral one A/3 per corner (Voronoi),.
#[test]
fn mixed_areas_of_obtuse_and_acute_triangles() {
    let cases = [
        (
            [
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(4.0, 0.0, 0.0),
                Vector3::new(2.0, 0.5, 0.0),
            ],
            [0.5, 0.5, 1.0],
        ),
        (
            [
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(2.0, 0.0, 0.0),
                Vector3::new(1.0, 3f64.sqrt(), 0.0),
            ],
            [2.0 * 3f64.sqrt() / 3.0; 3],
        ),
    ];
    for (x, expected) in cases {
        let triangles = [[0, 1, 2], [0, 2, 1]];
        let mut ws = BendingWorkspace::new(3);
        let _ = curvatures(&triangles, &x, &mut ws);
        for i in 0..3 {
            assert!(
                (ws.mixed_areas()[i] - expected[i]).abs() < 1e-12,
                "{:?} vs {expected:?}",
                ws.mixed_areas()
            );
        }
    }
}

/// The angle deficit K_i A_i = 2π − Σ_T θ_i,T at the centre of a fan of `n` triangles whose rim
/// alternates between heights +`h` and −`h` (a pleated disc; a cone for `alternate = false`),
/// against the angles summed here with acos: from a sharp cone (Σθ → 0) through flat (2π) to a
/// deep pleat (Σθ → nπ, several turns of the angle sum past 2π).
#[test]
fn angle_deficit_of_cones_and_pleats_of_any_depth() {
    let n = 8;
    let fan = |h: f64, alternate: bool| {
        let mut nodes = vec![Vector3::zeros()];
        for k in 0..n {
            let a = 2.0 * PI * k as f64 / n as f64;
            let z = if alternate && k % 2 == 1 { -h } else { h };
            nodes.push(Vector3::new(a.cos(), a.sin(), z));
        }
        let triangles: Vec<[u32; 3]> = (0..n as u32)
            .map(|k| [0, 1 + k, 1 + (k + 1) % n as u32])
            .collect();
        (nodes, triangles)
    };
    let mut ws = BendingWorkspace::new(0);
    let mut seen = (f64::INFINITY, f64::NEG_INFINITY);
    for (alternate, heights) in [
        (false, [-300.0, -3.0, -0.3, 0.0, 0.3, 3.0, 300.0]),
        (true, [0.01, 0.3, 1.0, 3.0, 10.0, 30.0, 300.0]),
    ] {
        for h in heights {
            let (nodes, triangles) = fan(h, alternate);
            let angle_sum: f64 = triangles
                .iter()
                .map(|t| {
                    let (u, v) = (
                        nodes[t[1] as usize] - nodes[0],
                        nodes[t[2] as usize] - nodes[0],
                    );
                    (u.dot(&v) / (u.norm() * v.norm())).clamp(-1.0, 1.0).acos()
                })
                .sum();
            let (_, k) = curvatures(&triangles, &nodes, &mut ws);
            let deficit = k[0] * ws.mixed_areas()[0];
            let expected = 2.0 * PI - angle_sum;
            assert!(
                (deficit - expected).abs() < 1e-9 * (1.0 + expected.abs()),
                "h = {h}, pleated = {alternate}: deficit {deficit}, Σθ gives {expected}"
            );
            seen = (seen.0.min(angle_sum), seen.1.max(angle_sum));
        }
    }
    // The cases cover a sharp cone and a pleat whose angle sum passes 2π more than twice.
    assert!(
        seen.0 < 0.1 && seen.1 > 6.0 * PI,
        "angle sums covered: {seen:?}"
    );
}
