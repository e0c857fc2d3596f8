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

impl Walls {
    /// Whether the lattice node with integer coordinates `q` (any periodic image) is solid:
    /// beyond the outermost fluid node on a bounded axis, or inside a constriction block.
    pub(super) fn is_solid_node(&self, q: [i64; 3]) -> bool {
        let p = [q[0] as f64, q[1] as f64, q[2] as f64];
        for (a, x) in p.iter().enumerate() {
            if !self.periodic[a] && (*x < 0.0 || *x > self.size[a] - 1.0) {
                return true;
            }
        }
        self.blocks.iter().any(|b| {
            (0..3).all(|a| {
                let x = if b.lo[a].is_finite() && b.hi[a].is_finite() {
                    let centre = 0.5 * (b.lo[a] + b.hi[a]);
                    centre + self.wrap(a, p[a] - centre)
                } else {
                    p[a]
                };
                x > b.lo[a] && x < b.hi[a]
            })
        })
    }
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
                    let r = Vector3::new(p.x - i as f64, p.y - j as f64, p.z - k as f64);
                    let d2 = r.norm_squared();
                    if d2 >= reach2 || !walls.is_solid_node([i, j, k]) {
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
