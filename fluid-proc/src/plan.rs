//! The streaming plan, built once: for every z-y row its pull-source rows, and the runs of
//! consecutive fluid nodes that share one *wall-link mask* (which of their 18 links cross a wall
//! or a solid node and are bounced back). Within a run every population comes from the same
//! relative place — the neighbour row shifted by −eᵢₓ, or, for a bounced link, the node itself —
//! so a run streams as straight vector loads with no per-node test. Bulk nodes are the runs with
//! mask 0. Only nodes whose pull source wraps a periodic x edge take a scalar path. Solid nodes
//! are skipped.

use crate::d3q19::{E, Q};
use crate::lattice::{Lattice, wrap};

/// Distance in f64 between the arrays of two consecutive populations: the node count rounded up
/// to 512 (4 KiB) plus 104 (13 cache lines), so that the 19 source and 19 destination streams of
/// the kernel fall into different cache sets instead of aliasing every 4 KiB.
pub fn population_stride(nodes: usize) -> usize {
    nodes.div_ceil(512) * 512 + 104
}

/// Marks a pull-source row that does not exist (outside a non-periodic wall).
pub const NO_ROW: u32 = u32::MAX;

/// One run of consecutive nodes of a row with the same treatment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Run {
    /// First x of the run.
    pub x0: u32,
    /// One past the last x of the run.
    pub x1: u32,
    /// Bit i set: velocity i is bounced back (its pull source is a wall or solid node).
    pub mask: u32,
    /// `true`: some pull source wraps a periodic x edge; streamed node by node.
    pub wraps: bool,
}

/// One z-y row of the lattice.
#[derive(Debug, Clone)]
pub struct RowPlan {
    /// Row index z·ny + y.
    pub row: u32,
    /// For each velocity i, the row (z − e_z)·ny + (y − e_y) the population is pulled from
    /// (wrapped along periodic axes), or `NO_ROW`.
    pub source_rows: [u32; Q],
    /// Range of this row's runs in `Plan::runs`.
    pub runs: std::ops::Range<u32>,
}

/// The whole streaming plan.
#[derive(Debug, Clone)]
pub struct Plan {
    /// Rows that contain at least one fluid node.
    pub rows: Vec<RowPlan>,
    /// Runs of all rows, row after row.
    pub runs: Vec<Run>,
    /// Per node: bit i set when the pull source of velocity i (node − eᵢ) is a wall or solid
    /// node, so that the population is bounced back from the node itself. Used by wrapping nodes.
    pub wall_links: Vec<u32>,
    /// Number of fluid nodes (updated per step).
    pub fluid_nodes: usize,
}

impl Plan {
    /// Builds the plan of a lattice.
    pub fn new(lattice: &Lattice) -> Plan {
        let (nx, ny, nz) = (lattice.nx, lattice.ny, lattice.nz);
        let mut wall_links = vec![0u32; lattice.len()];
        let mut rows = Vec::new();
        let mut runs = Vec::new();
        let mut fluid_nodes = 0;
        for z in 0..nz {
            for y in 0..ny {
                let mut source_rows = [NO_ROW; Q];
                for i in 0..Q {
                    let sy = wrap(y, -E[i][1], ny, lattice.periodic[1]);
                    let sz = wrap(z, -E[i][2], nz, lattice.periodic[2]);
                    if let (Some(sy), Some(sz)) = (sy, sz) {
                        source_rows[i] = (sz * ny + sy) as u32;
                    }
                }
                let first = runs.len() as u32;
                let mut current: Option<Run> = None;
                for x in 0..nx {
                    let node = lattice.index(x, y, z);
                    if lattice.solid[node] {
                        if let Some(r) = current.take() {
                            runs.push(r);
                        }
                        continue;
                    }
                    fluid_nodes += 1;
                    let mut mask = 0u32;
                    let mut wraps = false;
                    for (i, e) in E.iter().enumerate().skip(1) {
                        if lattice.neighbour(x, y, z, [-e[0], -e[1], -e[2]]).is_none() {
                            mask |= 1 << i;
                        } else {
                            let sx = x as i64 - e[0] as i64;
                            wraps |= sx < 0 || sx >= nx as i64;
                        }
                    }
                    wall_links[node] = mask;
                    match &mut current {
                        Some(r) if r.mask == mask && !r.wraps && !wraps => r.x1 = x as u32 + 1,
                        _ => {
                            if let Some(r) = current.take() {
                                runs.push(r);
                            }
                            current = Some(Run {
                                x0: x as u32,
                                x1: x as u32 + 1,
                                mask,
                                wraps,
                            });
                        }
                    }
                }
                if let Some(r) = current.take() {
                    runs.push(r);
                }
                let last = runs.len() as u32;
                if last > first {
                    rows.push(RowPlan {
                        row: (z * ny + y) as u32,
                        source_rows,
                        runs: first..last,
                    });
                }
            }
        }
        Plan {
            rows,
            runs,
            wall_links,
            fluid_nodes,
        }
    }
}
