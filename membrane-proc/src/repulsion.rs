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
use protocol::scene::{Axis, Capsules, Scene, WallRepulsion, opening_width};

mod solid_nodes;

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

/// A plane wall: the fluid lies where `sign · (p[axis] − position) > 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Plane {
    axis: usize,
    position: f64,
    sign: f64,
}

/// A solid axis-aligned box (a constriction block), lattice units; infinite bounds are allowed
/// (the blocks fill the full height). `open[a][0]` / `open[a][1]`: whether the low / high face
/// along axis a faces the fluid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    /// Lower corner.
    pub lo: [f64; 3],
    /// Upper corner.
    pub hi: [f64; 3],
    /// Fluid-facing faces: `open[axis][0]` low face, `open[axis][1]` high face.
    pub open: [[bool; 2]; 3],
}

/// The solid boundaries of a scene: channel walls on the non-periodic axes and the constriction
/// blocks, plus the periodicity of the box (for minimum images).
#[derive(Debug, Clone, PartialEq)]
pub struct Walls {
    /// Box size [W, H, L] in lattice units.
    size: [f64; 3],
    /// Periodic axes [x, y, z].
    periodic: [bool; 3],
    planes: Vec<Plane>,
    blocks: Vec<Block>,
}

impl Walls {
    /// The boundaries of `scene`'s geometry (see the module documentation for the positions).
    pub fn from_scene(scene: &Scene) -> Result<Walls, RepulsionError> {
        let g = &scene.geometry;
        let periodic = [
            g.periodic.contains(&Axis::X),
            g.periodic.contains(&Axis::Y),
            g.periodic.contains(&Axis::Z),
        ];
        let opening = opening_width(scene).map_err(|p| RepulsionError::Geometry {
            field: p.field,
            value: p.value,
            allowed: p.allowed,
        })?;
        let constriction = match (&g.constriction, opening) {
            (Some(c), Some(d)) => Some((c.start, c.length, d)),
            _ => None,
        };
        Ok(Walls::new(
            [g.width, g.height, g.length],
            periodic,
            constriction,
        ))
    }

    /// Boundaries of a W × H × L box (`size` = [W, H, L] nodes) with the given periodic axes and
    /// an optional constriction `(start, length, D)`: solid nodes z ∈ [start, start + length),
    /// x outside the centred opening of width D, full height.
    pub fn new(
        size: [usize; 3],
        periodic: [bool; 3],
        constriction: Option<(usize, usize, usize)>,
    ) -> Walls {
        let sizef = [size[0] as f64, size[1] as f64, size[2] as f64];
        let mut planes = Vec::with_capacity(6);
        for axis in 0..3 {
            if !periodic[axis] {
                planes.push(Plane {
                    axis,
                    position: -0.5,
                    sign: 1.0,
                });
                planes.push(Plane {
                    axis,
                    position: sizef[axis] - 0.5,
                    sign: -1.0,
                });
            }
        }
        let mut blocks = Vec::with_capacity(2);
        if let Some((start, length, d)) = constriction
            && d < size[0]
            && length > 0
        {
            let left = (size[0] - d) as f64 / 2.0;
            let (zlo, zhi, zopen) = if periodic[2] && length >= size[2] {
                (f64::NEG_INFINITY, f64::INFINITY, [false, false])
            } else {
                (
                    start as f64 - 0.5,
                    (start + length) as f64 - 0.5,
                    [true, true],
                )
            };
            let y = (f64::NEG_INFINITY, f64::INFINITY);
            blocks.push(Block {
                lo: [-0.5, y.0, zlo],
                hi: [left - 0.5, y.1, zhi],
                open: [[false, true], [false, false], zopen],
            });
            blocks.push(Block {
                lo: [left + d as f64 - 0.5, y.0, zlo],
                hi: [sizef[0] - 0.5, y.1, zhi],
                open: [[true, false], [false, false], zopen],
            });
        }
        Walls {
            size: sizef,
            periodic,
            planes,
            blocks,
        }
    }

    /// Box size [W, H, L] (lattice units).
    pub fn size(&self) -> [f64; 3] {
        self.size
    }

    /// Periodic axes [x, y, z].
    pub fn periodic(&self) -> [bool; 3] {
        self.periodic
    }

    /// The constriction blocks (empty without a constriction).
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }

    /// Calls `contact(d, n)` for every boundary (each channel wall, each block) whose signed
    /// distance d from `p` is below `range`; n is the unit normal pointing from the boundary into
    /// the fluid. d ≤ 0 means `p` lies in the solid (then n points out of it through the nearest
    /// fluid-facing face). Boundaries farther than `range` cost a few comparisons.
    pub fn contacts(
        &self,
        p: &Vector3<f64>,
        range: f64,
        mut contact: impl FnMut(f64, Vector3<f64>),
    ) {
        self.indexed_contacts(p, range, |_, d, n| contact(d, n));
    }

    /// [`Walls::contacts`] with the index of each boundary (channel walls first, then the
    /// blocks; fixed for a scene).
    pub fn indexed_contacts(
        &self,
        p: &Vector3<f64>,
        range: f64,
        mut contact: impl FnMut(usize, f64, Vector3<f64>),
    ) {
        for (k, plane) in self.planes.iter().enumerate() {
            let d = plane.sign * (p[plane.axis] - plane.position);
            if d < range {
                let mut n = Vector3::zeros();
                n[plane.axis] = plane.sign;
                contact(k, d, n);
            }
        }
        for (k, block) in self.blocks.iter().enumerate() {
            if let Some((d, n)) = self.block_distance(block, p, range) {
                contact(self.planes.len() + k, d, n);
            }
        }
    }

    /// Minimum image of a displacement `v` (each periodic axis wrapped to half the period).
    pub fn minimum_image(&self, v: Vector3<f64>) -> Vector3<f64> {
        Vector3::new(self.wrap(0, v.x), self.wrap(1, v.y), self.wrap(2, v.z))
    }

    /// The nearest boundary closer than `range` to `p`: its signed distance (negative inside the
    /// solid) and the unit normal pointing into the fluid. `None` if every boundary is at least
    /// `range` away (pass `f64::INFINITY` for the nearest boundary at any distance).
    pub fn distance(&self, p: &Vector3<f64>, range: f64) -> Option<(f64, Vector3<f64>)> {
        let mut best: Option<(f64, Vector3<f64>)> = None;
        self.contacts(p, range, |d, n| {
            if best.is_none_or(|(b, _)| d < b) {
                best = Some((d, n));
            }
        });
        best
    }

    /// Minimum-image displacement component along `axis` (unchanged on a bounded axis).
    /// Antisymmetric: wrap(−d) = −wrap(d), so pair forces stay exactly equal and opposite.
    #[inline]
    fn wrap(&self, axis: usize, d: f64) -> f64 {
        if self.periodic[axis] {
            min_image(d, self.size[axis])
        } else {
            d
        }
    }

    /// Whether the box [lo, hi] (e.g. a capsule's bounding box) lies at least `range` from every
    /// boundary, so that none of the nodes inside it can touch one. Conservative: `false` may
    /// also mean "not sure".
    pub fn box_is_clear(&self, lo: &[f64; 3], hi: &[f64; 3], range: f64) -> bool {
        for plane in &self.planes {
            let a = plane.axis;
            let nearest = if plane.sign > 0.0 { lo[a] } else { hi[a] };
            if plane.sign * (nearest - plane.position) < range {
                return false;
            }
        }
        'blocks: for block in &self.blocks {
            for a in 0..3 {
                if block.lo[a].is_finite() && block.hi[a].is_finite() {
                    let gap = if self.periodic[a] {
                        let d = min_image(
                            0.5 * (lo[a] + hi[a]) - 0.5 * (block.lo[a] + block.hi[a]),
                            self.size[a],
                        );
                        d.abs() - 0.5 * (hi[a] - lo[a]) - 0.5 * (block.hi[a] - block.lo[a])
                    } else {
                        (block.lo[a] - hi[a]).max(lo[a] - block.hi[a])
                    };
                    if gap >= range {
                        continue 'blocks;
                    }
                }
            }
            return false;
        }
        true
    }

    /// Signed distance of `p` to `block` and the normal into the fluid, if below `range`.
    fn block_distance(
        &self,
        block: &Block,
        p: &Vector3<f64>,
        range: f64,
    ) -> Option<(f64, Vector3<f64>)> {
        // Minimum image of p relative to the block centre along periodic, bounded axes: this
        // minimises each axis' outside distance independently, hence the Euclidean distance.
        let mut q = [p.x, p.y, p.z];
        let mut outside = [0.0f64; 3];
        for a in 0..3 {
            if block.lo[a].is_finite() && block.hi[a].is_finite() {
                let centre = 0.5 * (block.lo[a] + block.hi[a]);
                q[a] = centre + self.wrap(a, q[a] - centre);
            }
            let o = if q[a] < block.lo[a] {
                q[a] - block.lo[a]
            } else if q[a] > block.hi[a] {
                q[a] - block.hi[a]
            } else {
                0.0
            };
            if o.abs() >= range {
                return None;
            }
            outside[a] = o;
        }
        let o = Vector3::new(outside[0], outside[1], outside[2]);
        let d2 = o.norm_squared();
        if d2 > 0.0 {
            let d = d2.sqrt();
            return (d < range).then(|| (d, o / d));
        }
        // Inside (or on the surface): leave through the nearest fluid-facing face.
        let mut best: Option<(f64, Vector3<f64>)> = None;
        for a in 0..3 {
            for (side, depth, sign) in [(0, q[a] - block.lo[a], -1.0), (1, block.hi[a] - q[a], 1.0)]
            {
                if block.open[a][side] && best.is_none_or(|(b, _)| -depth > b) {
                    let mut n = Vector3::zeros();
                    n[a] = sign;
                    best = Some((-depth, n));
                }
            }
        }
        best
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

/// Minimum image of a displacement `d` on a circle of length `l` (fast path without a libm call
/// for |d| ≤ 1.5 l); antisymmetric in d.
#[inline]
fn min_image(d: f64, l: f64) -> f64 {
    let half = 0.5 * l;
    if d > half {
        if d <= 3.0 * half {
            d - l
        } else {
            d - l * (d / l).round()
        }
    } else if d < -half {
        if d >= -3.0 * half {
            d + l
        } else {
            d - l * (d / l).round()
        }
    } else {
        d
    }
}

/// A coordinate wrapped into [0, l] (l itself only through rounding) without a libm call for
/// −l ≤ x < 2l.
#[inline]
fn wrap_coordinate(x: f64, l: f64) -> f64 {
    if (0.0..l).contains(&x) {
        x
    } else if (-l..0.0).contains(&x) {
        x + l
    } else if (l..2.0 * l).contains(&x) {
        x - l
    } else {
        x.rem_euclid(l)
    }
}

#[inline]
fn finite(p: &Vector3<f64>) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

/// Buffers of the repulsion, allocated once and reused by every [`add_repulsion`] call (no
/// allocation per call once the node and capsule counts have been seen).
///
/// Per call: each capsule's bounding box; capsule pairs whose boxes come within δ₀ (only their
/// nodes can interact); the candidate nodes, those lying within δ₀ of a partner's box; a cell
/// list of the candidates (cells ≥ δ₀ over the candidates' bounding box, counting sort).
#[derive(Debug, Clone, Default)]
pub struct RepulsionWorkspace {
    /// Bounding box of each capsule's finite nodes.
    box_lo: Vec<[f64; 3]>,
    box_hi: Vec<[f64; 3]>,
    /// Per capsule i and partner j (boxes within δ₀), the part of i's box within δ₀ of j's box
    /// (in i's periodic image): only i's nodes inside can touch j. Flat, with offsets per capsule.
    partner_start: Vec<u32>,
    overlaps: Vec<Overlap>,
    /// Per capsule: the squared radius of its bounding sphere about the box centre.
    reach2: Vec<f64>,
    /// Candidate nodes (input indices) and their cells.
    candidates: Vec<u32>,
    candidate_cell: Vec<u32>,
    /// First sorted slot of each cell (length cells + 1).
    cell_start: Vec<u32>,
    /// The capsule of a cell's nodes if they all belong to one capsule, else [`MIXED`]
    /// ([`EMPTY`] for an empty cell): cell pairs of one and the same capsule are skipped whole.
    cell_capsule: Vec<u32>,
    /// Candidates sorted by cell: cell, wrapped positions, input index, capsule.
    sorted_cell: Vec<u32>,
    sorted_pos: Vec<[f64; 3]>,
    sorted_node: Vec<u32>,
    sorted_capsule: Vec<u32>,
}

/// Where capsule i's nodes may touch capsule j: the part of i's box within δ₀ of j's box, and
/// the sphere of radius R_j + δ₀ about j's box centre (R_j: j's bounding sphere), both in i's
/// periodic image.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Overlap {
    lo: [f64; 3],
    hi: [f64; 3],
    centre: [f64; 3],
    reach2: f64,
}

/// [`RepulsionWorkspace`] cell tag: no node.
const EMPTY: u32 = u32::MAX;
/// [`RepulsionWorkspace`] cell tag: nodes of several capsules.
const MIXED: u32 = u32::MAX - 1;

/// Upper bound on the number of cells for `nodes` nodes (guards against huge allocations when a
/// node has flown far away; cells are then made coarser, never smaller than δ₀).
fn max_cells(nodes: usize) -> usize {
    (16 * nodes).max(1 << 16)
}

impl RepulsionWorkspace {
    /// Buffers for `capsules` capsules of `nodes_per_capsule` nodes each.
    pub fn new(capsules: usize, nodes_per_capsule: usize) -> RepulsionWorkspace {
        let nodes = capsules * nodes_per_capsule;
        let cells = max_cells(nodes) + 1;
        RepulsionWorkspace {
            box_lo: Vec::with_capacity(capsules),
            box_hi: Vec::with_capacity(capsules),
            partner_start: Vec::with_capacity(capsules + 1),
            overlaps: Vec::with_capacity(capsules * capsules.saturating_sub(1)),
            reach2: Vec::with_capacity(capsules),
            candidates: Vec::with_capacity(nodes),
            candidate_cell: Vec::with_capacity(nodes),
            cell_start: Vec::with_capacity(cells),
            cell_capsule: Vec::with_capacity(cells),
            sorted_cell: Vec::with_capacity(nodes),
            sorted_pos: Vec::with_capacity(nodes),
            sorted_node: Vec::with_capacity(nodes),
            sorted_capsule: Vec::with_capacity(nodes),
        }
    }

    /// Number of nodes put into the cell list by the last call (candidates for node–node
    /// contacts), for diagnostics.
    pub fn candidates(&self) -> usize {
        self.candidates.len()
    }
}

/// One axis of the cell grid.
#[derive(Debug, Clone, Copy)]
struct GridAxis {
    origin: f64,
    inverse_cell: f64,
    n: usize,
    /// The grid spans the period and wraps.
    wraps: bool,
}

impl GridAxis {
    #[inline]
    fn index(&self, x: f64) -> usize {
        // Negative values and NaN cast to 0, +∞ saturates; the clamp keeps rounding in range.
        (((x - self.origin) * self.inverse_cell) as usize).min(self.n - 1)
    }

    /// Distinct neighbour indices of cell `c` along this axis (at most 3).
    #[inline]
    fn neighbours(&self, c: usize, out: &mut [usize; 3]) -> usize {
        if self.wraps {
            match self.n {
                1 => {
                    out[0] = 0;
                    1
                }
                2 => {
                    out[0] = 0;
                    out[1] = 1;
                    2
                }
                n => {
                    out[0] = (c + n - 1) % n;
                    out[1] = c;
                    out[2] = (c + 1) % n;
                    3
                }
            }
        } else {
            let mut k = 0;
            if c > 0 {
                out[k] = c - 1;
                k += 1;
            }
            out[k] = c;
            k += 1;
            if c + 1 < self.n {
                out[k] = c + 1;
                k += 1;
            }
            k
        }
    }

    /// Whether cell `c` has both neighbours without wrapping.
    #[inline]
    fn interior(&self, c: usize) -> bool {
        c > 0 && c + 1 < self.n
    }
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

/// Node–boundary part for the given nodes (non-finite nodes are skipped), with d measured as
/// `rep.wall` says.
///
/// `first`: flat index of `positions[0]` (for the recorded contacts).
fn add_wall_repulsion(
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

/// One node pair with minimum-image separation r = x_i − x_j.
#[inline]
fn pair(
    rep: &Repulsion,
    i: usize,
    j: usize,
    r: [f64; 3],
    forces: &mut [Vector3<f64>],
    stats: &mut RepulsionStats,
    sink: &mut impl ContactSink,
) {
    let d2 = r[0] * r[0] + r[1] * r[1] + r[2] * r[2];
    if d2 >= rep.range * rep.range {
        return;
    }
    let d = d2.sqrt();
    stats.pairs += 1;
    stats.min_pair_distance = stats.min_pair_distance.min(d);
    if d < rep.min_distance {
        stats.clamped += 1;
    }
    if d == 0.0 {
        // Coincident nodes: no direction to push along.
        return;
    }
    let magnitude = rep.magnitude(d);
    let s = magnitude / d;
    let f = Vector3::new(r[0] * s, r[1] * s, r[2] * s);
    forces[i] += f;
    forces[j] -= f;
    // n̂ from j to i is r/d; recorded from the smaller index's side.
    let (node, other, sign) = if i < j { (i, j, 1.0) } else { (j, i, -1.0) };
    let u = sign / d;
    sink.record(Contact {
        node: node as u32,
        other: other as u32,
        normal: [r[0] * u, r[1] * u, r[2] * u],
        normal_force: magnitude,
    });
}

/// Node–node part: capsule boxes → candidate nodes → cell list.
// The eight are the inputs, the workspace and the three outputs of one evaluation; a struct
// for them would only be unpacked again here.
#[allow(clippy::too_many_arguments)]
fn add_pair_repulsion(
    rep: &Repulsion,
    walls: &Walls,
    positions: &[Vector3<f64>],
    nodes_per_capsule: usize,
    ws: &mut RepulsionWorkspace,
    forces: &mut [Vector3<f64>],
    stats: &mut RepulsionStats,
    sink: &mut impl ContactSink,
) {
    let capsules = ws.box_lo.len();
    let range = rep.range.max(f64::MIN_POSITIVE);
    let size = walls.size;

    // Bounding spheres about the box centres.
    ws.reach2.clear();
    for (k, nodes) in positions.chunks_exact(nodes_per_capsule).enumerate() {
        let (l, h) = (ws.box_lo[k], ws.box_hi[k]);
        let c = Vector3::new(
            0.5 * (l[0] + h[0]),
            0.5 * (l[1] + h[1]),
            0.5 * (l[2] + h[2]),
        );
        let r2 = nodes
            .iter()
            .filter(|p| finite(p))
            .map(|p| (p - c).norm_squared())
            .fold(0.0, f64::max);
        ws.reach2.push(r2);
    }

    // Partners: capsules whose boxes come within δ₀ (boxes of capsules without a finite node
    // are [∞, −∞] and never pair), with the overlap box of each pair.
    ws.partner_start.clear();
    ws.overlaps.clear();
    ws.partner_start.push(0);
    for i in 0..capsules {
        let (li, hi) = (ws.box_lo[i], ws.box_hi[i]);
        for j in 0..capsules {
            if i == j {
                continue;
            }
            let (lj, hj) = (ws.box_lo[j], ws.box_hi[j]);
            let mut o = Overlap {
                lo: [0.0; 3],
                hi: [0.0; 3],
                centre: [0.0; 3],
                reach2: (ws.reach2[j].sqrt() + range).powi(2),
            };
            let mut near = true;
            for a in 0..3 {
                // j's box in the periodic image nearest to i's.
                let centre = 0.5 * (lj[a] + hj[a]);
                let shift = if walls.periodic[a] {
                    let d = centre - 0.5 * (li[a] + hi[a]);
                    walls.wrap(a, d) - d
                } else {
                    0.0
                };
                o.lo[a] = li[a].max(lj[a] + shift - range);
                o.hi[a] = hi[a].min(hj[a] + shift + range);
                o.centre[a] = centre + shift;
                // Boxes so wide against the period that two images of j may be in range (e.g. a
                // capsule wrapped node by node): keep the whole axis, drop the sphere.
                if walls.periodic[a]
                    && 0.5 * ((hi[a] - li[a]) + (hj[a] - lj[a])) + range >= 0.5 * size[a]
                {
                    (o.lo[a], o.hi[a]) = (f64::NEG_INFINITY, f64::INFINITY);
                    o.reach2 = f64::INFINITY;
                }
                near &= o.lo[a] <= o.hi[a];
            }
            if near {
                ws.overlaps.push(o);
            }
        }
        ws.partner_start.push(ws.overlaps.len() as u32);
    }
    ws.candidates.clear();
    if ws.overlaps.is_empty() {
        return;
    }

    // Candidates: nodes inside an overlap box and sphere of their capsule; their (wrapped)
    // bounding box.
    let (mut lo, mut hi) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for i in 0..capsules {
        let overlaps = &ws.overlaps[ws.partner_start[i] as usize..ws.partner_start[i + 1] as usize];
        if overlaps.is_empty() {
            continue;
        }
        let first = i * nodes_per_capsule;
        for (k, p) in positions[first..first + nodes_per_capsule]
            .iter()
            .enumerate()
        {
            let k = first + k;
            let near = overlaps.iter().any(|o| {
                p.x >= o.lo[0]
                    && p.x <= o.hi[0]
                    && p.y >= o.lo[1]
                    && p.y <= o.hi[1]
                    && p.z >= o.lo[2]
                    && p.z <= o.hi[2]
                    && {
                        let d = [p.x - o.centre[0], p.y - o.centre[1], p.z - o.centre[2]];
                        d[0] * d[0] + d[1] * d[1] + d[2] * d[2] <= o.reach2
                    }
            });
            if near {
                ws.candidates.push(k as u32);
                for a in 0..3 {
                    let x = if walls.periodic[a] {
                        wrap_coordinate(p[a], size[a])
                    } else {
                        p[a]
                    };
                    lo[a] = lo[a].min(x);
                    hi[a] = hi[a].max(x);
                }
            }
        }
    }
    if ws.candidates.is_empty() {
        return;
    }

    // Grid over the candidates: on a periodic axis the full period (wrapping) unless the
    // candidates leave a gap of at least δ₀ across the periodic boundary.
    let mut grid = [GridAxis {
        origin: 0.0,
        inverse_cell: 0.0,
        n: 1,
        wraps: false,
    }; 3];
    for a in 0..3 {
        let wraps = walls.periodic[a] && hi[a] - lo[a] + range > size[a];
        let (origin, extent) = if wraps {
            (0.0, size[a])
        } else {
            (lo[a], hi[a] - lo[a])
        };
        let cells = (extent / range).floor();
        let n = if cells.is_finite() && cells >= 1.0 {
            cells.min(u32::MAX as f64) as usize
        } else {
            1
        };
        grid[a] = GridAxis {
            origin,
            inverse_cell: extent,
            n,
            wraps,
        };
    }
    // Coarsen (cells never below δ₀) until the grid fits the workspace's bound.
    let limit = max_cells(positions.len());
    while grid[0]
        .n
        .saturating_mul(grid[1].n)
        .saturating_mul(grid[2].n)
        > limit
    {
        let a = (0..3).max_by_key(|&a| grid[a].n).unwrap_or(0);
        grid[a].n = (grid[a].n / 2).max(1);
    }
    for g in &mut grid {
        let extent = g.inverse_cell;
        g.inverse_cell = if g.n > 1 && extent > 0.0 {
            g.n as f64 / extent
        } else {
            0.0
        };
    }
    let (nx, ny, nz) = (grid[0].n, grid[1].n, grid[2].n);
    let cells = nx * ny * nz;

    // Counting sort of the candidates by cell: counts, prefix sums (cell_start[c] = start of
    // c), then the fill advances cell_start[c] to the end of c, i.e. the start of c + 1.
    ws.cell_start.clear();
    ws.cell_start.resize(cells + 1, 0);
    ws.candidate_cell.clear();
    for &k in &ws.candidates {
        let p = &positions[k as usize];
        let mut idx = [0usize; 3];
        for a in 0..3 {
            let x = if walls.periodic[a] {
                wrap_coordinate(p[a], size[a])
            } else {
                p[a]
            };
            idx[a] = grid[a].index(x);
        }
        let c = (idx[2] * ny + idx[1]) * nx + idx[0];
        ws.candidate_cell.push(c as u32);
        ws.cell_start[c + 1] += 1;
    }
    for c in 0..cells {
        ws.cell_start[c + 1] += ws.cell_start[c];
    }
    let binned = ws.candidates.len();
    ws.cell_capsule.clear();
    ws.cell_capsule.resize(cells, EMPTY);
    for v in [
        &mut ws.sorted_cell,
        &mut ws.sorted_node,
        &mut ws.sorted_capsule,
    ] {
        v.clear();
        v.resize(binned, 0);
    }
    ws.sorted_pos.clear();
    ws.sorted_pos.resize(binned, [0.0; 3]);
    for (&k, &c) in ws.candidates.iter().zip(&ws.candidate_cell) {
        let slot = ws.cell_start[c as usize] as usize;
        ws.cell_start[c as usize] += 1;
        let p = &positions[k as usize];
        let mut q = [p.x, p.y, p.z];
        for a in 0..3 {
            if walls.periodic[a] {
                q[a] = wrap_coordinate(q[a], size[a]);
            }
        }
        ws.sorted_pos[slot] = q;
        ws.sorted_node[slot] = k;
        ws.sorted_cell[slot] = c;
        let capsule = k / nodes_per_capsule as u32;
        ws.sorted_capsule[slot] = capsule;
        let tag = &mut ws.cell_capsule[c as usize];
        if *tag == EMPTY {
            *tag = capsule;
        } else if *tag != capsule {
            *tag = MIXED;
        }
    }
    // Now cell c occupies sorted slots start(c) .. cell_start[c].
    let cell_start = &ws.cell_start;
    let start_of = |c: usize| {
        if c == 0 {
            0
        } else {
            cell_start[c - 1] as usize
        }
    };

    // Forward half stencil (neighbour cells with a larger index) for interior cells.
    let mut forward = [0usize; 13];
    let mut nf = 0;
    for dz in -1i64..=1 {
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let delta = (dz * ny as i64 + dy) * nx as i64 + dx;
                if (dz, dy, dx) > (0, 0, 0) && nf < 13 {
                    forward[nf] = delta as usize;
                    nf += 1;
                }
            }
        }
    }

    // Pairs: each non-empty cell against itself (j after i) and every distinct neighbour cell
    // with a larger index, so that each pair is visited once; cell pairs holding nodes of one
    // and the same capsule only are skipped.
    let mut neighbours = [0usize; 27];
    let mut next = 0usize;
    while next < binned {
        let c = ws.sorted_cell[next] as usize;
        let (start, end) = (next, ws.cell_start[c] as usize);
        next = end;
        let own = ws.cell_capsule[c];
        let (cx, cy, cz) = (c % nx, (c / nx) % ny, c / (nx * ny));
        let mut count = 0;
        let mut consider = |other: usize, count: &mut usize| {
            let tag = ws.cell_capsule[other];
            if tag != EMPTY && (tag != own || own == MIXED) {
                neighbours[*count] = other;
                *count += 1;
            }
        };
        if grid[0].interior(cx) && grid[1].interior(cy) && grid[2].interior(cz) {
            for &delta in &forward[..nf] {
                consider(c + delta, &mut count);
            }
        } else {
            let (mut ox, mut oy, mut oz) = ([0usize; 3], [0usize; 3], [0usize; 3]);
            let kx = grid[0].neighbours(cx, &mut ox);
            let ky = grid[1].neighbours(cy, &mut oy);
            let kz = grid[2].neighbours(cz, &mut oz);
            for &z in &oz[..kz] {
                for &y in &oy[..ky] {
                    for &x in &ox[..kx] {
                        let other = (z * ny + y) * nx + x;
                        if other > c {
                            consider(other, &mut count);
                        }
                    }
                }
            }
        }
        if count == 0 && own != MIXED {
            continue;
        }
        for i in start..end {
            let pi = ws.sorted_pos[i];
            let ci = ws.sorted_capsule[i];
            let ni = ws.sorted_node[i] as usize;
            let visit = |j: usize,
                         forces: &mut [Vector3<f64>],
                         stats: &mut RepulsionStats,
                         sink: &mut _| {
                if ws.sorted_capsule[j] == ci {
                    return;
                }
                let pj = ws.sorted_pos[j];
                let r = [
                    walls.wrap(0, pi[0] - pj[0]),
                    walls.wrap(1, pi[1] - pj[1]),
                    walls.wrap(2, pi[2] - pj[2]),
                ];
                pair(rep, ni, ws.sorted_node[j] as usize, r, forces, stats, sink);
            };
            if own == MIXED {
                for j in (i + 1)..end {
                    visit(j, forces, stats, sink);
                }
            }
            for &other in &neighbours[..count] {
                for j in start_of(other)..ws.cell_start[other] as usize {
                    visit(j, forces, stats, sink);
                }
            }
        }
    }
}
