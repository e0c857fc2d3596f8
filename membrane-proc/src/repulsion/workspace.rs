//! The preallocated buffers of the node–node search (capsule boxes, partner overlaps,
//! candidates, the cell list) and the axes of its cell grid.

/// Buffers of the repulsion, allocated once and reused by every
/// [`add_repulsion`](super::add_repulsion) call (no allocation per call once the node and capsule
/// counts have been seen).
///
/// Per call: each capsule's bounding box; capsule pairs whose boxes come within δ₀ (only their
/// nodes can interact); the candidate nodes, those lying within δ₀ of a partner's box; a cell
/// list of the candidates (cells ≥ δ₀ over the candidates' bounding box, counting sort).
#[derive(Debug, Clone, Default)]
pub struct RepulsionWorkspace {
    /// Bounding box of each capsule's finite nodes.
    pub(super) box_lo: Vec<[f64; 3]>,
    pub(super) box_hi: Vec<[f64; 3]>,
    /// Per capsule i and partner j (boxes within δ₀), the part of i's box within δ₀ of j's box
    /// (in i's periodic image): only i's nodes inside can touch j. Flat, with offsets per capsule.
    pub(super) partner_start: Vec<u32>,
    pub(super) overlaps: Vec<Overlap>,
    /// Per capsule: the squared radius of its bounding sphere about the box centre.
    pub(super) reach2: Vec<f64>,
    /// Candidate nodes (input indices) and their cells.
    pub(super) candidates: Vec<u32>,
    pub(super) candidate_cell: Vec<u32>,
    /// First sorted slot of each cell (length cells + 1).
    pub(super) cell_start: Vec<u32>,
    /// The capsule of a cell's nodes if they all belong to one capsule, else [`MIXED`]
    /// ([`EMPTY`] for an empty cell): cell pairs of one and the same capsule are skipped whole.
    pub(super) cell_capsule: Vec<u32>,
    /// Candidates sorted by cell: cell, wrapped positions, input index, capsule.
    pub(super) sorted_cell: Vec<u32>,
    pub(super) sorted_pos: Vec<[f64; 3]>,
    pub(super) sorted_node: Vec<u32>,
    pub(super) sorted_capsule: Vec<u32>,
}

/// Where capsule i's nodes may touch capsule j: the part of i's box within δ₀ of j's box, and
/// the sphere of radius R_j + δ₀ about j's box centre (R_j: j's bounding sphere), both in i's
/// periodic image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Overlap {
    pub(super) lo: [f64; 3],
    pub(super) hi: [f64; 3],
    pub(super) centre: [f64; 3],
    pub(super) reach2: f64,
}

/// [`RepulsionWorkspace`] cell tag: no node.
pub(super) const EMPTY: u32 = u32::MAX;
/// [`RepulsionWorkspace`] cell tag: nodes of several capsules.
pub(super) const MIXED: u32 = u32::MAX - 1;

/// Upper bound on the number of cells for `nodes` nodes (guards against huge allocations when a
/// node has flown far away; cells are then made coarser, never smaller than δ₀).
pub(super) fn max_cells(nodes: usize) -> usize {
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
pub(super) struct GridAxis {
    pub(super) origin: f64,
    pub(super) inverse_cell: f64,
    pub(super) n: usize,
    /// The grid spans the period and wraps.
    pub(super) wraps: bool,
}

impl GridAxis {
    #[inline]
    pub(super) fn index(&self, x: f64) -> usize {
        // Negative values and NaN cast to 0, +∞ saturates; the clamp keeps rounding in range.
        (((x - self.origin) * self.inverse_cell) as usize).min(self.n - 1)
    }

    /// Distinct neighbour indices of cell `c` along this axis (at most 3).
    #[inline]
    pub(super) fn neighbours(&self, c: usize, out: &mut [usize; 3]) -> usize {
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
    pub(super) fn interior(&self, c: usize) -> bool {
        c > 0 && c + 1 < self.n
    }
}
