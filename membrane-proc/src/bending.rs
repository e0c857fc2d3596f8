//! Helfrich bending forces by discrete differential geometry (SPEC.md §3, bending paragraph).
//!
//! The force density on the membrane is the strong form of the variation of the Helfrich energy
//! E_b = 2κ_b ∫ H² dA (no spontaneous curvature):
//!
//! f_b = 2κ_b [2H(H² − K) + Δ_s H] n,
//!
//! with mean curvature H, Gaussian curvature K, Laplace–Beltrami operator Δ_s and outward unit
//! normal n. Sign convention: Δ_s x = −2H n, so a sphere of radius r has H = 1/r > 0 and
//! K = 1/r², hence H² = K, Δ_s H = 0 and no bending force.
//!
//! Discretisation (Meyer, Desbrun, Schröder & Barr 2003; Guckenberger et al. 2016, "method C"):
//!
//! - cotangent Laplace–Beltrami operator
//!   (Δ_s f)_i = 1/(2A_i) Σ_j (cot α_ij + cot β_ij)(f_j − f_i);
//! - mixed Voronoi areas A_i = A_mixed,i: Voronoi areas in non-obtuse triangles, A_T/2 at an
//!   obtuse corner and A_T/4 at the two other corners of an obtuse triangle T;
//! - mean curvature H_i = −½ (Δ_s x)_i · n_i, with n_i the area-weighted vertex normal (outward
//!   for counter-clockwise triangles seen from outside);
//! - Gaussian curvature by angle deficit, K_i = (2π − Σ_T θ_i,T)/A_i;
//! - Δ_s H by the same cotangent operator applied to the nodal H_i.
//!
//! The nodal force is F_i = f_b,i A_i (lattice units: force = κ_b / length, with κ_b an energy).
//! All routines work on a [`BendingWorkspace`] allocated once, and allocate nothing per call.

use std::f64::consts::PI;

use nalgebra::Vector3;

/// Reusable per-node scratch arrays for the bending routines, allocated once for a mesh of a
/// given node count (the routines resize it, allocating, only if the node count changes).
///
/// After a call to [`add_bending_forces`] every array holds the values of that configuration;
/// after [`helfrich_energy`] or [`curvatures`] all but the Laplacian of H do.
#[derive(Debug, Clone, Default)]
pub struct BendingWorkspace {
    /// (Δ_s x)_i = −2H_i n_i: cotangent Laplacian of the positions (1/length).
    mean_curvature_normal: Vec<Vector3<f64>>,
    /// n_i: unit area-weighted vertex normals (outward).
    normals: Vec<Vector3<f64>>,
    /// A_mixed,i: mixed Voronoi areas (length²).
    mixed_areas: Vec<f64>,
    /// Π_T (cot θ_i,T + i): product of the complex numbers whose arguments are the triangle
    /// angles at each node, as (re, im); its argument is Σ_T θ_i,T modulo 2π.
    corner_products: Vec<[f64; 2]>,
    /// How often the argument of `corner_products` passed π: Σ_T θ_i,T = arg + 2π·turns.
    corner_turns: Vec<u32>,
    /// H_i: mean curvature (1/length).
    mean_curvature: Vec<f64>,
    /// K_i: Gaussian curvature (1/length²).
    gaussian_curvature: Vec<f64>,
    /// (Δ_s H)_i: Laplace–Beltrami of the mean curvature (1/length³).
    laplacian_h: Vec<f64>,
    /// cot θ_k of the three corners of each triangle, as [`compute_geometry`] found them
    /// (`None`: a degenerate triangle, skipped); [`compute_laplacian_h`] reuses them.
    triangle_cotangents: Vec<Option<[f64; 3]>>,
}

impl BendingWorkspace {
    /// A workspace for a mesh of `node_count` nodes.
    pub fn new(node_count: usize) -> Self {
        Self {
            mean_curvature_normal: vec![Vector3::zeros(); node_count],
            normals: vec![Vector3::zeros(); node_count],
            mixed_areas: vec![0.0; node_count],
            corner_products: vec![[1.0, 0.0]; node_count],
            corner_turns: vec![0; node_count],
            mean_curvature: vec![0.0; node_count],
            gaussian_curvature: vec![0.0; node_count],
            laplacian_h: vec![0.0; node_count],
            triangle_cotangents: Vec::new(),
        }
    }

    /// Number of nodes the workspace holds.
    pub fn node_count(&self) -> usize {
        self.mixed_areas.len()
    }

    /// H_i, mean curvature per node (1/length; 1/r on a sphere of radius r).
    pub fn mean_curvature(&self) -> &[f64] {
        &self.mean_curvature
    }

    /// K_i, Gaussian curvature per node by angle deficit (1/length²; 1/r² on a sphere).
    pub fn gaussian_curvature(&self) -> &[f64] {
        &self.gaussian_curvature
    }

    /// A_mixed,i, mixed Voronoi area per node (length²); they sum to the mesh area.
    pub fn mixed_areas(&self) -> &[f64] {
        &self.mixed_areas
    }

    /// n_i, unit area-weighted vertex normal per node (outward).
    pub fn normals(&self) -> &[Vector3<f64>] {
        &self.normals
    }

    /// (Δ_s x)_i = −2H_i n_i, the cotangent Laplacian of the positions (1/length).
    pub fn mean_curvature_normal(&self) -> &[Vector3<f64>] {
        &self.mean_curvature_normal
    }

    /// (Δ_s H)_i, Laplace–Beltrami of the mean curvature (1/length³); filled by
    /// [`add_bending_forces`] only.
    pub fn laplacian_h(&self) -> &[f64] {
        &self.laplacian_h
    }

    /// Sizes the workspace for `node_count` nodes and `triangle_count` triangles (allocating
    /// only when a count changes: the first call on a mesh, then never).
    fn ensure(&mut self, node_count: usize, triangle_count: usize) {
        if self.node_count() != node_count {
            *self = Self::new(node_count);
        }
        if self.triangle_cotangents.len() != triangle_count {
            self.triangle_cotangents = vec![None; triangle_count];
        }
    }
}

/// Corner cotangents and the normal (p1 − p0) × (p2 − p0), of length 2A_T, of the triangle
/// (p0, p1, p2); `None` for a degenerate (zero-area) triangle. cot θ_k = (u·v)/|u × v| with u, v
/// the edges leaving corner k.
#[inline]
fn corner_cotangents(p: &[Vector3<f64>; 3]) -> Option<TriangleCorners> {
    let cross = (p[1] - p[0]).cross(&(p[2] - p[0]));
    let twice_area = cross.norm();
    if twice_area.is_nan() || twice_area <= 0.0 {
        return None;
    }
    let mut dots = [0.0; 3];
    for (k, dot) in dots.iter_mut().enumerate() {
        let u = p[(k + 1) % 3] - p[k];
        let v = p[(k + 2) % 3] - p[k];
        *dot = u.dot(&v);
    }
    let cot = divide3(dots, twice_area);
    Some(TriangleCorners {
        cot,
        twice_area,
        cross,
    })
}

/// `[a₀/d, a₁/d, a₂/d]`, each quotient correctly rounded as by `/` (so bit for bit the scalar
/// result): on x86-64 the first two in one SSE2 division, which halves the division latency
/// that follows the square root of every triangle's area.
#[inline(always)]
fn divide3(a: [f64; 3], d: f64) -> [f64; 3] {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_div_pd, _mm_set_pd, _mm_set1_pd, _mm_storeu_pd};
        let mut pair = [0.0; 2];
        // SAFETY: SSE2 is part of the x86-64 baseline; the store writes the two f64 of `pair`.
        unsafe {
            let q = _mm_div_pd(_mm_set_pd(a[1], a[0]), _mm_set1_pd(d));
            _mm_storeu_pd(pair.as_mut_ptr(), q);
        }
        [pair[0], pair[1], a[2] / d]
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        [a[0] / d, a[1] / d, a[2] / d]
    }
}

/// Per-corner quantities of one triangle.
struct TriangleCorners {
    /// cot θ_k.
    cot: [f64; 3],
    /// 2A_T = |(p1 − p0) × (p2 − p0)|.
    twice_area: f64,
    /// (p1 − p0) × (p2 − p0).
    cross: Vector3<f64>,
}

/// Adds the corner angle θ ∈ (0, π) with cot θ = `cot` to a node's angle sum, kept as the
/// complex product Π (cot θ + i) — arg(cot θ + i) = θ, so the arguments add — and the number of
/// times its argument passed π. One complex multiplication per corner instead of an atan2: the
/// angle sums cost a fifth of the membrane's time with two atan2 per triangle.
///
/// Each factor has |cot θ + i| = 1/sin θ ≥ 1, so the product cannot underflow (and overflows
/// only for angles below 10⁻⁴⁵ or so). The argument φ ∈ (−π, π] grows by θ < π per factor, so it
/// passes π exactly when the imaginary part goes from ≥ 0 to < 0.
#[inline]
fn turn_by_corner(product: &mut [f64; 2], turns: &mut u32, cot: f64) {
    let [re, im] = *product;
    let turned = [re * cot - im, re + im * cot];
    if im >= 0.0 && turned[1] < 0.0 {
        *turns += 1;
    }
    *product = turned;
}

/// The angle deficit 2π − Σ_T θ_i,T (radians) of a node from its corner product and turns (see
/// [`turn_by_corner`]): 2π(1 − turns) − arg(product). A nearly flat node (turns = 1) gets its
/// small deficit as −arg directly, without the cancellation of 2π − Σθ.
#[inline]
fn angle_deficit(product: [f64; 2], turns: u32) -> f64 {
    // `+ 0.0` turns a −0 imaginary part into +0: atan2 then gives +π on the negative real axis,
    // as `turn_by_corner` counts it (not yet a turn).
    let argument = (product[1] + 0.0).atan2(product[0]);
    2.0 * PI * (1.0 - f64::from(turns)) - argument
}

#[inline]
fn corners(triangle: &[u32; 3], positions: &[Vector3<f64>]) -> ([usize; 3], [Vector3<f64>; 3]) {
    let idx = [
        triangle[0] as usize,
        triangle[1] as usize,
        triangle[2] as usize,
    ];
    (
        idx,
        [positions[idx[0]], positions[idx[1]], positions[idx[2]]],
    )
}

/// Fills normals, mixed areas, angle sums, Δ_s x, H and K of the workspace.
fn compute_geometry(triangles: &[[u32; 3]], positions: &[Vector3<f64>], ws: &mut BendingWorkspace) {
    ws.ensure(positions.len(), triangles.len());
    ws.mean_curvature_normal.fill(Vector3::zeros());
    ws.normals.fill(Vector3::zeros());
    ws.mixed_areas.fill(0.0);
    ws.corner_products.fill([1.0, 0.0]);
    ws.corner_turns.fill(0);

    for (triangle, cached) in triangles.iter().zip(&mut ws.triangle_cotangents) {
        let (idx, p) = corners(triangle, positions);
        let found = corner_cotangents(&p);
        *cached = found.as_ref().map(|c| c.cot);
        let Some(TriangleCorners {
            cot,
            twice_area,
            cross,
        }) = found
        else {
            continue;
        };
        let area = 0.5 * twice_area;
        let obtuse = (0..3).find(|&k| cot[k] < 0.0);
        for k in 0..3 {
            let (i, j) = ((k + 1) % 3, (k + 2) % 3);
            // Edge (i, j) lies opposite corner k.
            let edge = p[j] - p[i];
            ws.mean_curvature_normal[idx[i]] += cot[k] * edge;
            ws.mean_curvature_normal[idx[j]] -= cot[k] * edge;
            if obtuse.is_none() {
                let voronoi = 0.125 * cot[k] * edge.norm_squared();
                ws.mixed_areas[idx[i]] += voronoi;
                ws.mixed_areas[idx[j]] += voronoi;
            }
            ws.normals[idx[k]] += cross;
            turn_by_corner(
                &mut ws.corner_products[idx[k]],
                &mut ws.corner_turns[idx[k]],
                cot[k],
            );
        }
        if let Some(o) = obtuse {
            for (k, &node) in idx.iter().enumerate() {
                ws.mixed_areas[node] += if k == o { 0.5 * area } else { 0.25 * area };
            }
        }
    }

    for i in 0..positions.len() {
        let a = ws.mixed_areas[i];
        let norm = ws.normals[i].norm();
        if a > 0.0 && norm > 0.0 {
            ws.normals[i] /= norm;
            ws.mean_curvature_normal[i] /= 2.0 * a;
            ws.mean_curvature[i] = -0.5 * ws.mean_curvature_normal[i].dot(&ws.normals[i]);
            ws.gaussian_curvature[i] = angle_deficit(ws.corner_products[i], ws.corner_turns[i]) / a;
        } else {
            // A node in no (non-degenerate) triangle carries no curvature.
            ws.normals[i] = Vector3::zeros();
            ws.mean_curvature_normal[i] = Vector3::zeros();
            ws.mean_curvature[i] = 0.0;
            ws.gaussian_curvature[i] = 0.0;
        }
    }
}

/// Fills (Δ_s H)_i in the workspace from H_i, the mixed areas and the corner cotangents of
/// the same positions (needs [`compute_geometry`] first: it leaves them in the workspace).
fn compute_laplacian_h(triangles: &[[u32; 3]], ws: &mut BendingWorkspace) {
    ws.laplacian_h.fill(0.0);
    for (triangle, cached) in triangles.iter().zip(&ws.triangle_cotangents) {
        let Some(cot) = cached else {
            continue;
        };
        let idx = triangle.map(|v| v as usize);
        for k in 0..3 {
            let (i, j) = (idx[(k + 1) % 3], idx[(k + 2) % 3]);
            let flux = cot[k] * (ws.mean_curvature[j] - ws.mean_curvature[i]);
            ws.laplacian_h[i] += flux;
            ws.laplacian_h[j] -= flux;
        }
    }
    for (lap, &a) in ws.laplacian_h.iter_mut().zip(&ws.mixed_areas) {
        *lap = if a > 0.0 { *lap / (2.0 * a) } else { 0.0 };
    }
}

fn energy_from_workspace(kappa_b: f64, ws: &BendingWorkspace) -> f64 {
    2.0 * kappa_b
        * ws.mean_curvature
            .iter()
            .zip(&ws.mixed_areas)
            .map(|(h, a)| h * h * a)
            .sum::<f64>()
}

/// Adds the Helfrich bending forces F_i = 2κ_b [2H_i(H_i² − K_i) + (Δ_s H)_i] n_i A_mixed,i
/// (lattice units) to `forces`, and returns the discrete Helfrich energy E_b = 2κ_b Σ_i H_i² A_i.
///
/// `kappa_b` is the bending modulus κ_b (an energy); κ_b = 0 returns 0 at once, computing nothing
/// and leaving `forces` untouched. `triangles` must be oriented counter-clockwise seen from
/// outside; `positions` are the node positions x_i. The force acts on the membrane nodes and
/// relaxes bending energy (a sphere gets ≈ 0, a bump is pushed back). `ws` is resized
/// (allocating) only if its node count differs from `positions.len()`.
///
/// # Panics
/// If `forces.len() != positions.len()` or a triangle refers to a node out of range.
pub fn add_bending_forces(
    kappa_b: f64,
    triangles: &[[u32; 3]],
    positions: &[Vector3<f64>],
    ws: &mut BendingWorkspace,
    forces: &mut [Vector3<f64>],
) -> f64 {
    if kappa_b == 0.0 {
        return 0.0;
    }
    assert_eq!(
        forces.len(),
        positions.len(),
        "bending: one force per node expected"
    );
    compute_geometry(triangles, positions, ws);
    compute_laplacian_h(triangles, ws);
    for (i, force) in forces.iter_mut().enumerate() {
        let h = ws.mean_curvature[i];
        let density =
            2.0 * kappa_b * (2.0 * h * (h * h - ws.gaussian_curvature[i]) + ws.laplacian_h[i]);
        *force += (density * ws.mixed_areas[i]) * ws.normals[i];
    }
    energy_from_workspace(kappa_b, ws)
}

/// Discrete Helfrich energy E_b = 2κ_b Σ_i H_i² A_mixed,i (no forces; 8πκ_b for a sphere in the
/// continuum limit). κ_b = 0 returns 0 at once.
///
/// # Panics
/// If a triangle refers to a node out of range.
pub fn helfrich_energy(
    kappa_b: f64,
    triangles: &[[u32; 3]],
    positions: &[Vector3<f64>],
    ws: &mut BendingWorkspace,
) -> f64 {
    if kappa_b == 0.0 {
        return 0.0;
    }
    compute_geometry(triangles, positions, ws);
    energy_from_workspace(kappa_b, ws)
}

/// Per-node mean curvature H_i (1/length) and Gaussian curvature K_i (1/length²), computed into
/// the workspace and returned as `(H, K)` slices of it (for diagnostics and tests). The workspace
/// then also holds mixed areas, normals and Δ_s x.
///
/// # Panics
/// If a triangle refers to a node out of range.
pub fn curvatures<'a>(
    triangles: &[[u32; 3]],
    positions: &[Vector3<f64>],
    ws: &'a mut BendingWorkspace,
) -> (&'a [f64], &'a [f64]) {
    compute_geometry(triangles, positions, ws);
    (&ws.mean_curvature, &ws.gaussian_curvature)
}
