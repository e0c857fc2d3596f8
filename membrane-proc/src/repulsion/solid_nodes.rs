//! Wall repulsion measured from the solid lattice nodes (`capsules.wall_repulsion =
//! "solid-nodes"`, SPEC.md §3, the paper's wording: "d_ij is … the distance between particle i
//! and the solid node j on the wall").
//!
//! A capsule node at p feels, from every solid lattice node q with |p − q| < δ₀,
//!
//! F = ε̄ [(1/d)² − (1/δ₀)²] d̂,  d = |p − q|,  d̂ = (p − q)/d,
//!
//! the same law as between capsule nodes, and the forces of all such q add up. It is the force
//! −∇E of the energy E = Σ_q U(|p − q|), U(d) = ε̄ (1/d + d/δ₀² − 2/δ₀) for d < δ₀ (U(δ₀) = 0).
//!
//! Solid nodes sit at integer coordinates: beyond the outermost fluid node on a bounded axis
//! (x < 0 or x > W − 1, …) and inside the constriction blocks. The first layer lies half a node
//! beyond the half-way bounce-back surface, so the repulsion reaches δ₀ − ½ into the fluid
//! (½ for δ₀ = 1), and along a wall it is corrugated with the lattice period Δx = 1: a node
//! pressed against a face is pushed towards the points midway between solid nodes, which
//! resists sliding along the face (the smooth surface law does not).
//!
//! A node that has gone past the first layer of solid nodes (more than ½ inside the solid,
//! where the pushes of the solid nodes around it cancel) is pushed back out through the nearest
//! fluid-facing face with the clamped force ε̄ [(1/d_min)² − (1/δ₀)²], and counted in
//! [`RepulsionStats::clamped`].

use nalgebra::Vector3;

use super::{Repulsion, RepulsionStats, Walls, finite};

/// Depth inside the solid (lattice units) of the first layer of solid nodes.
const FIRST_SOLID_LAYER_DEPTH: f64 = 0.5;

/// Whether the lattice node at `q` (integer coordinates, any periodic image) is solid: beyond a
/// channel wall or inside a constriction block. Lattice nodes never lie on the half-way
/// surfaces, so the sign of the signed surface distance decides (the smallest positive range
/// lets every boundary the node is outside of return at once).
fn is_solid_node(walls: &Walls, q: &Vector3<f64>) -> bool {
    walls
        .distance(q, f64::MIN_POSITIVE)
        .is_some_and(|(d, _)| d < 0.0)
}

/// Adds the solid-node wall repulsion of every finite node in `positions` to `forces`.
///
/// Statistics: [`RepulsionStats::wall_contacts`] counts node–solid-node pairs closer than δ₀;
/// [`RepulsionStats::min_wall_distance`] stays the signed distance to the solid *surface* (the
/// geometric gap, as with the surface law), over the nodes within δ₀ of it.
pub(super) fn add_solid_node_repulsion(
    rep: &Repulsion,
    walls: &Walls,
    positions: &[Vector3<f64>],
    forces: &mut [Vector3<f64>],
    stats: &mut RepulsionStats,
) {
    let reach = rep.range;
    let reach2 = reach * reach;
    for (p, f) in positions.iter().zip(forces.iter_mut()) {
        if !finite(p) {
            continue;
        }
        // A solid node within δ₀ lies in the solid, so the surface is within δ₀ too: nodes
        // farther from every surface are skipped after a few comparisons.
        let Some((surface, normal)) = walls.distance(p, reach) else {
            continue;
        };
        stats.min_wall_distance = stats.min_wall_distance.min(surface);
        if surface < -FIRST_SOLID_LAYER_DEPTH {
            stats.wall_contacts += 1;
            stats.clamped += 1;
            *f += normal * rep.magnitude(rep.min_distance);
            continue;
        }
        let lo = [
            (p.x - reach).ceil() as i64,
            (p.y - reach).ceil() as i64,
            (p.z - reach).ceil() as i64,
        ];
        let hi = [
            (p.x + reach).floor() as i64,
            (p.y + reach).floor() as i64,
            (p.z + reach).floor() as i64,
        ];
        for k in lo[2]..=hi[2] {
            for j in lo[1]..=hi[1] {
                for i in lo[0]..=hi[0] {
                    let q = Vector3::new(i as f64, j as f64, k as f64);
                    let r = p - q;
                    let d2 = r.norm_squared();
                    if d2 >= reach2 || !is_solid_node(walls, &q) {
                        continue;
                    }
                    let d = d2.sqrt();
                    stats.wall_contacts += 1;
                    if d < rep.min_distance {
                        stats.clamped += 1;
                    }
                    if d > 0.0 {
                        *f += r * (rep.magnitude(d) / d);
                    }
                }
            }
        }
    }
}
