//! Enclosed volume of a capsule and the volume-conservation penalty (SPEC.md §3):
//! E_v = (κ_v/2)(V − V₀)²/V₀, all in lattice units.

use nalgebra::Vector3;

use crate::reference::Reference;

/// The volume V = Σ_t x₀·(x₁×x₂)/6 enclosed by a closed triangle mesh (lattice units³), by the
/// divergence theorem; positive for triangles counter-clockwise seen from outside.
///
/// For a closed mesh V does not depend on the origin, so the positions are taken relative to the
/// first node of the first triangle: a capsule far from the origin (z ≈ 300) loses no digits.
///
/// # Panics
/// If a triangle names a node outside `positions`.
pub fn volume(triangles: &[[u32; 3]], positions: &[Vector3<f64>]) -> f64 {
    let o = origin(triangles, positions);
    triangles
        .iter()
        .map(|&[a, b, c]| {
            (positions[a as usize] - o)
                .dot(&(positions[b as usize] - o).cross(&(positions[c as usize] - o)))
        })
        .sum::<f64>()
        / 6.0
}

/// A node of the mesh, used as the origin for the volume sums (zero for an empty mesh).
fn origin(triangles: &[[u32; 3]], positions: &[Vector3<f64>]) -> Vector3<f64> {
    triangles
        .first()
        .map_or_else(Vector3::zeros, |t| positions[t[0] as usize])
}

/// Adds the volume-conservation forces F_i = −∂E_v/∂x_i of
/// E_v = (κ_v/2)(V − V₀)²/V₀ to `forces`; returns E_v.
///
/// `kappa_v` is κ_v (lattice energy per lattice unit³), V₀ is `reference.volume` and V the current
/// [`volume`]. The gradient is exact: ∂V/∂x₀ = (x₁×x₂)/6 and cyclically for every triangle, so
/// F_i = −κ_v (V − V₀)/V₀ · ∂V/∂x_i (positions taken relative to a mesh node, see [`volume`]),
/// which pushes outward when the capsule has shrunk. On a closed
/// mesh the forces sum to zero and carry no torque. V₀ must be positive (a closed,
/// outward-oriented reference mesh); otherwise the result is not finite. No allocation.
///
/// # Panics
/// If `positions` or `forces` is shorter than `reference.node_count`.
pub fn add_volume_forces(
    kappa_v: f64,
    reference: &Reference,
    positions: &[Vector3<f64>],
    forces: &mut [Vector3<f64>],
) -> f64 {
    reference.assert_fits("add_volume_forces", positions.len(), forces.len());
    let v0 = reference.volume;
    let dv = volume(&reference.triangles, positions) - v0;
    // −dE_v/dV, with the 1/6 of ∂V/∂x folded in.
    let s = -kappa_v * dv / v0 / 6.0;
    // Relative to a mesh node, like `volume`: on a closed mesh Σ_t ∂V_t/∂x_i does not depend on
    // the origin, and near the capsule it loses no digits.
    let o = origin(&reference.triangles, positions);
    for &[a, b, c] in &reference.triangles {
        let (x0, x1, x2) = (
            positions[a as usize] - o,
            positions[b as usize] - o,
            positions[c as usize] - o,
        );
        forces[a as usize] += x1.cross(&x2) * s;
        forces[b as usize] += x2.cross(&x0) * s;
        forces[c as usize] += x0.cross(&x1) * s;
    }
    0.5 * kappa_v * dv * dv / v0
}
