//! Short-range repulsion between capsules and between capsules and the solid boundaries
//! (SPEC.md §3).
//!
//! For a node at distance d from another capsule's node, or from a wall, closer than the range
//! δ₀ (lattice units, default 1):
//!
//! F = ε̄ [(1/d)² − (1/δ₀)²] d̂,  d < δ₀;  F = 0 otherwise,
//!
//! with ε̄ the strength (units of force × length², lattice units; at d = δ₀/2 the force is
//! 3ε̄/δ₀²) and d̂ the unit vector from the other node (or from the nearest boundary point) towards the
//! node. The force vanishes continuously at d = δ₀. Node–node forces are equal and opposite
//! (Newton's third law); wall forces act on the node only (the wall is rigid).
//!
//! Nodes of the same capsule never repel each other (the membrane model holds a capsule
//! together). Along periodic axes distances use the minimum image. Node–node pairs are found
//! without an all-pairs loop, in preallocated buffers of a [`RepulsionWorkspace`] (no allocation
//! per call):
//! 1. each capsule's bounding box and bounding sphere; capsules whose boxes lie more than δ₀
//!    apart cannot interact (a single capsule skips the node–node part entirely);
//! 2. candidate nodes: those inside the part of their capsule's box within δ₀ of a partner's box
//!    and within R + δ₀ of the partner's centre — typically a few per cent of all nodes;
//! 3. a cell list of the candidates (cells at least δ₀ wide over their bounding box, wrapping
//!    along a periodic axis when they span it), each pair visited once through a forward half
//!    stencil, cell pairs holding nodes of one capsule only skipped whole.
//!
//! The wall part tests a capsule's nodes only when its bounding box comes within δ₀ of a
//! boundary. For the paper's 38 capsules (24 396 nodes) packed in the inlet a call takes about
//! 0.2–0.4 ms on one core, against ~5 ms for one fluid step of the 300×50×15 channel.
//!
//! # Boundaries and the half-node convention
//!
//! The fluid occupies lattice nodes 0 … W−1 along x, 0 … H−1 along y, 0 … L−1 along z. With
//! half-way bounce-back every wall lies half a node outside the outermost fluid node, so the
//! channel walls are the planes x = −0.5, x = W − 0.5, y = −0.5, y = H − 0.5 (and z = −0.5,
//! z = L − 0.5 if z is not periodic; no wall on a periodic axis). The constriction's solid nodes
//! are z ∈ [start, start + length), x < left or x ≥ left + D, with left = (W − D)/2 and the
//! full height; their solid surfaces are again half a node outside the solid nodes, so the two
//! blocks are the axis-aligned boxes
//!
//! x ∈ [−0.5, left − 0.5] and x ∈ [left + D − 0.5, W − 0.5],  z ∈ [start − 0.5, start + length − 0.5],
//!
//! unbounded in y (they fill the full height). The distance of a node to a block is the
//! distance to the nearest point of the box, so faces and edges are both handled, and the
//! normal turns smoothly around an edge. Block faces that are buried in a channel wall (the
//! outer x faces) never push. A node that has penetrated a boundary (signed distance ≤ 0) is
//! pushed back along the normal of the nearest fluid-facing face.
//!
//! With `capsules.wall_repulsion = "solid-nodes"` the boundaries push instead from each solid
//! lattice node within δ₀, the paper's wording (module `solid_nodes`): a corrugated wall whose
//! repulsion reaches only δ₀ − ½ into the fluid.
//!
//! Very small distances are clamped to [`Repulsion::min_distance`] before the force is
//! evaluated, so that overlapping or penetrating nodes get a large but finite push; such
//! contacts are counted in [`RepulsionStats::clamped`] (none must occur in a healthy run).

use nalgebra::Vector3;
use protocol::scene::{Capsules, WallRepulsion};

mod boundary_forces;
mod pairs;
mod solid_nodes;
mod walls;
mod workspace;

use boundary_forces::add_wall_repulsion;
use pairs::{add_pair_repulsion, pair};
pub use walls::{Block, Walls};
pub use workspace::RepulsionWorkspace;

/// [`Contact::other`] at and above this value: a wall or block (boundary `other − WALL_CONTACT`
/// in [`Walls::contacts`]'s order), not a node.
pub const WALL_CONTACT: u32 = u32::MAX - 64;

/// One contact of a repulsion evaluation (recorded by [`add_repulsion_recording`] for the
/// friction pass, [`crate::friction`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Flat index of the node the normal points to (for a pair, the smaller index).
    pub node: u32,
    /// Flat index of the other node, or [`WALL_CONTACT`] + boundary index.
    pub other: u32,
    /// n̂: unit normal from the other side towards `node`.
    pub normal: [f64; 3],
    /// |F_n|: the repulsion's force at this contact (lattice units).
    pub normal_force: f64,
}

/// Where the repulsion puts its contacts: nowhere (the plain evaluation) or a list.
trait ContactSink {
    fn record(&mut self, contact: Contact);
}

impl ContactSink for () {
    #[inline(always)]
    fn record(&mut self, _: Contact) {}
}

impl ContactSink for Vec<Contact> {
    #[inline]
    fn record(&mut self, contact: Contact) {
        self.push(contact);
    }
}

/// Default [`Repulsion::min_distance`] as a fraction of the range δ₀.
pub const DEFAULT_MIN_DISTANCE_FRACTION: f64 = 0.1;

/// A scene whose geometry cannot be turned into repulsive boundaries.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RepulsionError {
    /// The constriction's opening width could not be derived (an unvalidated scene).
    #[error("{field} = {value}: {allowed}")]
    Geometry {
        /// Dotted path of the scene field.
        field: String,
        /// Offending value.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// Inconsistent array lengths passed to [`add_repulsion`].
    #[error(
        "repulsion input: {positions} positions, {forces} forces and {nodes_per_capsule} nodes per capsule do not fit together (forces must match positions, positions must be a whole number of capsules, and fewer than 2³² − 64)"
    )]
    Lengths {
        /// Number of positions.
        positions: usize,
        /// Number of force slots.
        forces: usize,
        /// Nodes per capsule.
        nodes_per_capsule: usize,
    },
}

/// The repulsion law F = ε̄ [(1/d)² − (1/δ₀)²] d̂ for d < δ₀.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Repulsion {
    /// ε̄: strength (lattice units of force × length²).
    pub strength: f64,
    /// δ₀: range (lattice units); the force is zero at d ≥ δ₀.
    pub range: f64,
    /// Distances below this (lattice units) are evaluated as this distance: caps the force of
    /// overlapping nodes at ε̄ [(1/d_min)² − (1/δ₀)²]. Default δ₀ · [`DEFAULT_MIN_DISTANCE_FRACTION`].
    pub min_distance: f64,
    /// What d is measured from at the solid boundaries: the nearest surface point (default) or
    /// each solid lattice node (see [`WallRepulsion`]).
    pub wall: WallRepulsion,
}

impl Repulsion {
    /// The law with strength ε̄ and range δ₀, and the default distance clamp.
    pub fn new(strength: f64, range: f64) -> Repulsion {
        Repulsion {
            strength,
            range,
            min_distance: DEFAULT_MIN_DISTANCE_FRACTION * range,
            wall: WallRepulsion::Surface,
        }
    }

    /// The same law with d measured from `wall` at the solid boundaries.
    pub fn with_wall(self, wall: WallRepulsion) -> Repulsion {
        Repulsion { wall, ..self }
    }

    /// The law of a scene's capsules (`repulsion_strength`, `repulsion_range`,
    /// `wall_repulsion`).
    pub fn from_capsules(capsules: &Capsules) -> Repulsion {
        Repulsion::new(capsules.repulsion_strength, capsules.repulsion_range)
            .with_wall(capsules.wall_repulsion)
    }

    /// |F| at distance d: ε̄ [(1/d)² − (1/δ₀)²] for d < δ₀ (d clamped below at `min_distance`),
    /// otherwise 0.
    pub fn magnitude(&self, d: f64) -> f64 {
        if d < self.range {
            let d = d.max(self.min_distance);
            self.strength * (1.0 / (d * d) - 1.0 / (self.range * self.range))
        } else {
            0.0
        }
    }
}

/// What one repulsion evaluation found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RepulsionStats {
    /// Node pairs of different capsules closer than δ₀ (each pair once).
    pub pairs: usize,
    /// Smallest node–node distance among those pairs (lattice units); ∞ if none.
    pub min_pair_distance: f64,
    /// Node–boundary contacts closer than δ₀ (a node near a corner counts once per boundary).
    pub wall_contacts: usize,
    /// Smallest signed node–boundary distance among those contacts (negative: a node inside the
    /// solid); ∞ if none.
    pub min_wall_distance: f64,
    /// Contacts (pairs or wall contacts) closer than `min_distance`, whose force was capped:
    /// overlapping or penetrating nodes.
    pub clamped: usize,
    /// Nodes with a non-finite coordinate, left out of the repulsion.
    pub non_finite: usize,
}

impl Default for RepulsionStats {
    fn default() -> Self {
        RepulsionStats {
            pairs: 0,
            min_pair_distance: f64::INFINITY,
            wall_contacts: 0,
            min_wall_distance: f64::INFINITY,
            clamped: 0,
            non_finite: 0,
        }
    }
}

/// Whether every coordinate of `p` is finite (nodes that are not take no part in the repulsion).
#[inline]
fn finite(p: &Vector3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// Adds the repulsion forces to `forces`: node–node between different capsules (cell list) and
/// node–boundary for every node within δ₀ of a wall or block.
///
/// `positions` holds all capsules' nodes concatenated, `nodes_per_capsule` nodes each (node k
/// belongs to capsule k / `nodes_per_capsule`); positions along periodic axes may be unwrapped
/// (each capsule should be contiguous, or the bounding-box culling loses its effect). `forces`
/// (same length) is added to, not overwritten. With a single capsule the node–node part is
/// skipped entirely; so are the wall tests of a capsule whose bounding box lies δ₀ clear of
/// every boundary.
pub fn add_repulsion(
    rep: &Repulsion,
    walls: &Walls,
    positions: &[Vector3<f64>],
    nodes_per_capsule: usize,
    ws: &mut RepulsionWorkspace,
    forces: &mut [Vector3<f64>],
) -> Result<RepulsionStats, RepulsionError> {
    add_repulsion_recording(rep, walls, positions, nodes_per_capsule, ws, forces, None)
}

/// [`add_repulsion`], with `contacts` also appending every contact (node pair or node–boundary
/// closer than δ₀, with its normal and force) to it, in the order the forces were added. Only
/// the surface law records wall contacts (`capsules.friction` requires it). Without `contacts`
/// nothing is recorded, at no cost.
pub fn add_repulsion_recording(
    rep: &Repulsion,
    walls: &Walls,
    positions: &[Vector3<f64>],
    nodes_per_capsule: usize,
    ws: &mut RepulsionWorkspace,
    forces: &mut [Vector3<f64>],
    contacts: Option<&mut Vec<Contact>>,
) -> Result<RepulsionStats, RepulsionError> {
    match contacts {
        Some(list) => {
            add_repulsion_into(rep, walls, positions, nodes_per_capsule, ws, forces, list)
        }
        None => add_repulsion_into(
            rep,
            walls,
            positions,
            nodes_per_capsule,
            ws,
            forces,
            &mut (),
        ),
    }
}

fn add_repulsion_into(
    rep: &Repulsion,
    walls: &Walls,
    positions: &[Vector3<f64>],
    nodes_per_capsule: usize,
    ws: &mut RepulsionWorkspace,
    forces: &mut [Vector3<f64>],
    sink: &mut impl ContactSink,
) -> Result<RepulsionStats, RepulsionError> {
    check_lengths(positions, nodes_per_capsule, forces)?;
    let mut stats = RepulsionStats::default();
    let capsules = positions.len() / nodes_per_capsule;

    // Bounding boxes of the capsules.
    ws.box_lo.clear();
    ws.box_hi.clear();
    for nodes in positions.chunks_exact(nodes_per_capsule) {
        let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
        for p in nodes {
            if finite(p) {
                for a in 0..3 {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
            } else {
                stats.non_finite += 1;
            }
        }
        ws.box_lo.push(lo);
        ws.box_hi.push(hi);
    }

    // Walls, capsule by capsule: the box test skips capsules in the open.
    for k in 0..capsules {
        if walls.box_is_clear(&ws.box_lo[k], &ws.box_hi[k], rep.range) {
            continue;
        }
        let range = k * nodes_per_capsule..(k + 1) * nodes_per_capsule;
        add_wall_repulsion(
            rep,
            walls,
            range.start,
            &positions[range.clone()],
            &mut forces[range],
            &mut stats,
            sink,
        );
    }

    if capsules > 1 {
        add_pair_repulsion(
            rep,
            walls,
            positions,
            nodes_per_capsule,
            ws,
            forces,
            &mut stats,
            sink,
        );
    }
    Ok(stats)
}

/// The O(N²) reference of [`add_repulsion`] (every node against every boundary, every pair of
/// nodes of different capsules), for tests.
pub fn add_repulsion_brute_force(
    rep: &Repulsion,
    walls: &Walls,
    positions: &[Vector3<f64>],
    nodes_per_capsule: usize,
    forces: &mut [Vector3<f64>],
) -> Result<RepulsionStats, RepulsionError> {
    check_lengths(positions, nodes_per_capsule, forces)?;
    let mut stats = RepulsionStats {
        non_finite: positions.iter().filter(|p| !finite(p)).count(),
        ..RepulsionStats::default()
    };
    add_wall_repulsion(rep, walls, 0, positions, forces, &mut stats, &mut ());
    for i in 0..positions.len() {
        if !finite(&positions[i]) {
            continue;
        }
        for j in (i + 1)..positions.len() {
            if i / nodes_per_capsule == j / nodes_per_capsule || !finite(&positions[j]) {
                continue;
            }
            let r = positions[i] - positions[j];
            let r = [walls.wrap(0, r.x), walls.wrap(1, r.y), walls.wrap(2, r.z)];
            pair(rep, i, j, r, forces, &mut stats, &mut ());
        }
    }
    Ok(stats)
}

fn check_lengths(
    positions: &[Vector3<f64>],
    nodes_per_capsule: usize,
    forces: &[Vector3<f64>],
) -> Result<(), RepulsionError> {
    if forces.len() != positions.len()
        || nodes_per_capsule == 0
        || positions.len() % nodes_per_capsule != 0
        || positions.len() >= WALL_CONTACT as usize
    {
        return Err(RepulsionError::Lengths {
            positions: positions.len(),
            forces: forces.len(),
            nodes_per_capsule,
        });
    }
    Ok(())
}
