//! The node–boundary part of the repulsion: each node against the walls and blocks within δ₀,
//! with d measured from the nearest surface point or (module `solid_nodes`) from the solid
//! lattice nodes.

use nalgebra::Vector3;
use protocol::scene::WallRepulsion;

use super::{
    Contact, ContactSink, Repulsion, RepulsionStats, WALL_CONTACT, Walls, finite, solid_nodes,
};

/// Node–boundary part for the given nodes (non-finite nodes are skipped), with d measured as
/// `rep.wall` says.
///
/// `first`: flat index of `positions[0]` (for the recorded contacts).
pub(super) fn add_wall_repulsion(
    rep: &Repulsion,
    walls: &Walls,
    first: usize,
    positions: &[Vector3<f64>],
    forces: &mut [Vector3<f64>],
    stats: &mut RepulsionStats,
    sink: &mut impl ContactSink,
) {
    match rep.wall {
        WallRepulsion::Surface => {
            add_surface_repulsion(rep, walls, first, positions, forces, stats, sink)
        }
        WallRepulsion::SolidNodes => {
            solid_nodes::add_solid_node_repulsion(rep, walls, positions, forces, stats)
        }
    }
}

/// Node–boundary part with d the distance to the nearest surface point of each boundary.
fn add_surface_repulsion(
    rep: &Repulsion,
    walls: &Walls,
    first: usize,
    positions: &[Vector3<f64>],
    forces: &mut [Vector3<f64>],
    stats: &mut RepulsionStats,
    sink: &mut impl ContactSink,
) {
    for (k, (p, f)) in positions.iter().zip(forces.iter_mut()).enumerate() {
        if !finite(p) {
            continue;
        }
        walls.indexed_contacts(p, rep.range, |boundary, d, n| {
            stats.wall_contacts += 1;
            stats.min_wall_distance = stats.min_wall_distance.min(d);
            if d < rep.min_distance {
                stats.clamped += 1;
            }
            let magnitude = rep.magnitude(d);
            *f += n * magnitude;
            sink.record(Contact {
                node: (first + k) as u32,
                other: WALL_CONTACT + boundary as u32,
                normal: [n.x, n.y, n.z],
                normal_force: magnitude,
            });
        });
    }
}
