//! Per-step sanity checks of a capsule mesh: cheap enough to run every time step, and each
//! problem names the capsule, the element (node or triangle) and the offending value.
//!
//! Checked, in this order (the first failing check is reported; within a check the worst
//! element):
//! 1. non-finite node coordinates (the simulation has blown up);
//! 2. the largest node displacement in one step, |X(t+1) − X(t)|, against a fraction of a lattice
//!    unit: the IBM kernel spans 4 nodes and explicit Euler advection is only accurate when a node
//!    moves much less than Δx per step;
//! 3. inverted triangles: the current normal (counter-clockwise corners, outward in the
//!    reference mesh) points inwards, i.e. towards the capsule centroid, **and** against the mean
//!    normal of the triangles around it (the second test keeps legitimately concave regions, such
//!    as the dimple of a parachute-shaped capsule, from being reported);
//! 4. degenerate triangles: area below a fraction of the triangle's reference area A₀;
//! 5. volume drift |V − V₀|/V₀ (the volume energy of SPEC §3 should hold it below 0.5 %);
//! 6. area drift |A − A₀|/A₀ (a blow-up detector: the membrane laws do not conserve area, and
//!    strongly deformed capsules legitimately grow by some per cent).
//!
//! Positions must be continuous in time (not wrapped into the periodic box between steps),
//! in lattice units.

use nalgebra::Vector3;

/// Thresholds of the health checks (lattice units where dimensional).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HealthLimits {
    /// Largest allowed |V − V₀|/V₀. Default 0.005 (0.5 %, SPEC §3).
    pub volume_drift: f64,
    /// Largest allowed |A − A₀|/A₀. Default 0.5 (50 %): a blow-up detector, not a physical
    /// limit — a sphere is the smallest surface for its volume, so every deformation grows the
    /// area (a Taylor deformation of 0.4 by about 11 %; a capsule in shear at Ca_E = 0.2, D ≈ 0.5,
    /// by more than 20 %, measured in `clogsim report shear`).
    pub area_drift: f64,
    /// A triangle is degenerate below this fraction of its reference area A₀. Default 0.1.
    pub min_triangle_area_fraction: f64,
    /// Largest allowed node displacement in one time step (lattice units). Default 0.1.
    pub max_step: f64,
}

impl Default for HealthLimits {
    fn default() -> Self {
        HealthLimits {
            volume_drift: 0.005,
            area_drift: 0.5,
            min_triangle_area_fraction: 0.1,
            max_step: 0.1,
        }
    }
}

/// The measured figures of a healthy capsule.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapsuleHealth {
    /// V: enclosed volume (lattice units³).
    pub volume: f64,
    /// (V − V₀)/V₀, signed.
    pub volume_drift: f64,
    /// A: membrane area (lattice units²).
    pub area: f64,
    /// (A − A₀)/A₀, signed.
    pub area_drift: f64,
    /// Largest node displacement in this step (lattice units) …
    pub max_step: f64,
    /// … and the node that made it.
    pub max_step_node: usize,
    /// Smallest ratio of a triangle's area to its reference area …
    pub min_area_ratio: f64,
    /// … and that triangle.
    pub min_area_triangle: usize,
    /// Mean of the node positions (lattice units).
    pub centroid: Vector3<f64>,
}

/// A capsule that failed a health check.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HealthProblem {
    /// A node coordinate is NaN or infinite.
    #[error("capsule {capsule}, node {node}: non-finite position ({}, {}, {})", position[0], position[1], position[2])]
    NonFinite {
        /// Capsule index.
        capsule: usize,
        /// Node index within the capsule.
        node: usize,
        /// The position.
        position: [f64; 3],
    },
    /// A node moved too far in one time step.
    #[error(
        "capsule {capsule}, node {node}: moved {step:.4} lattice units in one step (limit {limit}); the time step is too large for the flow or the forces have blown up"
    )]
    Step {
        /// Capsule index.
        capsule: usize,
        /// Node index within the capsule.
        node: usize,
        /// |X(t+1) − X(t)|.
        step: f64,
        /// The limit.
        limit: f64,
    },
    /// A triangle's normal points inwards, against its neighbours.
    #[error(
        "capsule {capsule}, triangle {triangle}: inverted (cosine {cosine:.3} between its normal and the surrounding surface's)"
    )]
    Inverted {
        /// Capsule index.
        capsule: usize,
        /// Triangle index.
        triangle: usize,
        /// Cosine between the triangle's unit normal and the mean unit normal around it (< 0).
        cosine: f64,
    },
    /// A triangle has (almost) collapsed.
    #[error(
        "capsule {capsule}, triangle {triangle}: degenerate, area {area:.3e} is {:.2} % of its reference area {reference:.3e} (limit {:.1} %)",
        100.0 * area / reference, 100.0 * limit
    )]
    Degenerate {
        /// Capsule index.
        capsule: usize,
        /// Triangle index.
        triangle: usize,
        /// Current area.
        area: f64,
        /// Reference area A₀ of the triangle.
        reference: f64,
        /// The limit fraction.
        limit: f64,
    },
    /// The enclosed volume drifted.
    #[error(
        "capsule {capsule}: volume {volume:.4} differs from V₀ = {reference:.4} by {:+.3} % (limit {:.3} %)",
        100.0 * drift, 100.0 * limit
    )]
    VolumeDrift {
        /// Capsule index.
        capsule: usize,
        /// V.
        volume: f64,
        /// V₀.
        reference: f64,
        /// (V − V₀)/V₀.
        drift: f64,
        /// The limit on |drift|.
        limit: f64,
    },
    /// The membrane area drifted.
    #[error(
        "capsule {capsule}: area {area:.4} differs from A₀ = {reference:.4} by {:+.3} % (limit {:.3} %)",
        100.0 * drift, 100.0 * limit
    )]
    AreaDrift {
        /// Capsule index.
        capsule: usize,
        /// A.
        area: f64,
        /// A₀.
        reference: f64,
        /// (A − A₀)/A₀.
        drift: f64,
        /// The limit on |drift|.
        limit: f64,
    },
    /// The inputs do not describe one mesh (a programming error).
    #[error("capsule {capsule}: inconsistent health-check input: {what}")]
    Inconsistent {
        /// Capsule index.
        capsule: usize,
        /// What does not fit.
        what: String,
    },
}

impl HealthProblem {
    /// The capsule concerned.
    pub fn capsule(&self) -> usize {
        match self {
            HealthProblem::NonFinite { capsule, .. }
            | HealthProblem::Step { capsule, .. }
            | HealthProblem::Inverted { capsule, .. }
            | HealthProblem::Degenerate { capsule, .. }
            | HealthProblem::VolumeDrift { capsule, .. }
            | HealthProblem::AreaDrift { capsule, .. }
            | HealthProblem::Inconsistent { capsule, .. } => *capsule,
        }
    }
}

/// Triangles per chunk of the area pass of [`check_capsule`] (a multiple of the SIMD width).
const TRIANGLE_CHUNK: usize = 8;

#[inline]
fn corners(t: &[u32; 3], x: &[Vector3<f64>]) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    (x[t[0] as usize], x[t[1] as usize], x[t[2] as usize])
}

/// Twice the area vector (b − a) × (c − a) of triangle `t`.
#[inline]
fn area_vector(t: &[u32; 3], x: &[Vector3<f64>]) -> Vector3<f64> {
    let (a, b, c) = corners(t, x);
    (b - a).cross(&(c - a))
}

/// Checks one capsule after a time step.
///
/// `triangles`: the mesh, counter-clockwise seen from outside in the reference state;
/// `reference_volume` V₀, `reference_area` A₀ and `reference_triangle_areas` (one A₀ per
/// triangle) of the reference shape; `previous` and `current`: node positions before and after the
/// step (the same on the first step). Returns the measured figures, or the first problem found.
#[allow(clippy::too_many_arguments)]
pub fn check_capsule(
    capsule: usize,
    triangles: &[[u32; 3]],
    reference_volume: f64,
    reference_area: f64,
    reference_triangle_areas: &[f64],
    previous: &[Vector3<f64>],
    current: &[Vector3<f64>],
    limits: &HealthLimits,
) -> Result<CapsuleHealth, HealthProblem> {
    let inconsistent = |what: String| HealthProblem::Inconsistent { capsule, what };
    if previous.len() != current.len() {
        return Err(inconsistent(format!(
            "{} previous positions but {} current ones",
            previous.len(),
            current.len()
        )));
    }
    if reference_triangle_areas.len() != triangles.len() {
        return Err(inconsistent(format!(
            "{} reference triangle areas for {} triangles",
            reference_triangle_areas.len(),
            triangles.len()
        )));
    }
    if current.is_empty() || triangles.is_empty() {
        return Err(inconsistent("empty mesh".to_owned()));
    }
    if let Some((k, t)) = triangles
        .iter()
        .enumerate()
        .find(|(_, t)| t.iter().any(|&v| v as usize >= current.len()))
    {
        return Err(inconsistent(format!(
            "triangle {k} = {t:?} names a node beyond the {} nodes",
            current.len()
        )));
    }
    let positive = |v: f64| v.is_finite() && v > 0.0;
    if !positive(reference_volume) || !positive(reference_area) {
        return Err(inconsistent(format!(
            "reference volume {reference_volume} and area {reference_area} must be finite and > 0"
        )));
    }

    // 1. Non-finite values.
    for (node, p) in current.iter().enumerate() {
        if !p.iter().all(|c| c.is_finite()) {
            return Err(HealthProblem::NonFinite {
                capsule,
                node,
                position: [p.x, p.y, p.z],
            });
        }
    }

    // 2. Largest step.
    let (mut max_step, mut max_step_node) = (0.0f64, 0usize);
    for (node, (p, q)) in previous.iter().zip(current).enumerate() {
        let s = (q - p).norm();
        if s > max_step || s.is_nan() {
            (max_step, max_step_node) = (s, node);
            if s.is_nan() {
                break;
            }
        }
    }
    if max_step > limits.max_step || max_step.is_nan() {
        return Err(HealthProblem::Step {
            capsule,
            node: max_step_node,
            step: max_step,
            limit: limits.max_step,
        });
    }

    let centroid = current.iter().sum::<Vector3<f64>>() / current.len() as f64;

    // 3. Inverted triangles (centroid pre-screen, confirmed against the surrounding surface);
    // 4. collected with the area ratios; volume and area summed on the way. Triangles go in
    // chunks so that the square roots and divisions run as packed SIMD instructions; the sums
    // and the minimum still take the triangles in order, so the figures are those of a plain
    // loop, bit for bit.
    let mut volume6 = 0.0;
    let mut area2 = 0.0;
    let (mut min_ratio, mut min_triangle) = (f64::INFINITY, 0usize);
    let mut worst_inverted: Option<(usize, f64)> = None;
    for (chunk, (tris, refs)) in triangles
        .chunks(TRIANGLE_CHUNK)
        .zip(reference_triangle_areas.chunks(TRIANGLE_CHUNK))
        .enumerate()
    {
        let first = chunk * TRIANGLE_CHUNK;
        // |n|² per triangle (n = twice the area vector), then |n| and |n|/(2A₀); padding lanes
        // hold 1 so that they divide and take roots harmlessly.
        let mut twice = [1.0f64; TRIANGLE_CHUNK];
        let mut reference = [1.0f64; TRIANGLE_CHUNK];
        reference[..refs.len()].copy_from_slice(refs);
        for (j, t) in tris.iter().enumerate() {
            let (a, b, c) = corners(t, current);
            let n = (b - a).cross(&(c - a));
            let (ra, rb, rc) = (a - centroid, b - centroid, c - centroid);
            volume6 += ra.dot(&rb.cross(&rc));
            twice[j] = n.norm_squared();
            // The sign of n·(r_a + r_b + r_c) is that of n·(centroid of T − capsule centroid).
            let outward = n.dot(&(ra + rb + rc));
            let k = first + j;
            if outward < 0.0
                && let Some(cosine) = surrounding_cosine(k, t, n, triangles, current)
                && cosine < 0.0
                && worst_inverted.is_none_or(|(_, w)| cosine < w)
            {
                worst_inverted = Some((k, cosine));
            }
        }
        let mut ratio = [0.0f64; TRIANGLE_CHUNK];
        for ((r, w), a0) in ratio.iter_mut().zip(twice.iter_mut()).zip(&reference) {
            *w = w.sqrt();
            *r = 0.5 * *w / a0;
        }
        for (j, (&w, &r)) in twice.iter().zip(&ratio).take(tris.len()).enumerate() {
            area2 += w;
            if r < min_ratio || r.is_nan() {
                (min_ratio, min_triangle) = (r, first + j);
            }
        }
    }
    if let Some((triangle, cosine)) = worst_inverted {
        return Err(HealthProblem::Inverted {
            capsule,
            triangle,
            cosine,
        });
    }
    if min_ratio < limits.min_triangle_area_fraction || min_ratio.is_nan() {
        return Err(HealthProblem::Degenerate {
            capsule,
            triangle: min_triangle,
            area: min_ratio * reference_triangle_areas[min_triangle],
            reference: reference_triangle_areas[min_triangle],
            limit: limits.min_triangle_area_fraction,
        });
    }

    // 5., 6. Volume and area.
    let volume = volume6 / 6.0;
    let area = 0.5 * area2;
    let volume_drift = (volume - reference_volume) / reference_volume;
    if volume_drift.abs() > limits.volume_drift || volume_drift.is_nan() {
        return Err(HealthProblem::VolumeDrift {
            capsule,
            volume,
            reference: reference_volume,
            drift: volume_drift,
            limit: limits.volume_drift,
        });
    }
    let area_drift = (area - reference_area) / reference_area;
    if area_drift.abs() > limits.area_drift || area_drift.is_nan() {
        return Err(HealthProblem::AreaDrift {
            capsule,
            area,
            reference: reference_area,
            drift: area_drift,
            limit: limits.area_drift,
        });
    }
    Ok(CapsuleHealth {
        volume,
        volume_drift,
        area,
        area_drift,
        max_step,
        max_step_node,
        min_area_ratio: min_ratio,
        min_area_triangle: min_triangle,
        centroid,
    })
}

/// Cosine between triangle `k`'s normal `n` and the sum of the unit normals of the triangles
/// sharing a node with it (its one-ring); `None` for a degenerate triangle or when it has no
/// neighbours. Costs one pass over the mesh, so it runs only for triangles that fail the cheap
/// centroid test.
fn surrounding_cosine(
    k: usize,
    t: &[u32; 3],
    n: Vector3<f64>,
    triangles: &[[u32; 3]],
    x: &[Vector3<f64>],
) -> Option<f64> {
    let norm = n.norm();
    if norm == 0.0 {
        return None;
    }
    let mut around = Vector3::zeros();
    for (j, u) in triangles.iter().enumerate() {
        if j != k && u.iter().any(|v| t.contains(v)) {
            let m = area_vector(u, x);
            let mn = m.norm();
            if mn > 0.0 {
                around += m / mn;
            }
        }
    }
    let an = around.norm();
    (an > 0.0).then(|| n.dot(&around) / (norm * an))
}
