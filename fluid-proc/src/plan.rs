//! The streaming plan, built once: for every z-y row its pull-source rows, and the runs of
//! consecutive fluid nodes that share one *wall-link mask* (which of their 18 links cross a wall
//! or a solid node and are bounced back). Within a run every population comes from the same
//! relative place — the neighbour row shifted by −eᵢₓ, or, for a bounced link, the node itself —
//! so a run streams as straight vector loads with no per-node test. Bulk nodes are the runs with
//! mask 0. Only nodes whose pull source wraps a periodic x edge take a scalar path. Solid nodes
//! are skipped.
//!
//! Moving y walls ([`crate::lattice::WallMotion`]) add, to every population bounced off them,
//! the constant 6 wⱼ ρ₀ (eⱼ·u_w). A run lies in one z-y row, so which wall each of its bounced
//! links crosses is the same for all its nodes: a run next to a moving wall carries the index of
//! a table of 19 additive constants ([`Run::correction`]); every other run carries
//! [`NO_CORRECTION`], and rows without any corrected run ([`RowPlan::corrected`] false) are
//! streamed by exactly the code used without moving walls.

use crate::d3q19::{E, Q, W};
use crate::lattice::{Lattice, wrap};

/// Distance in f64 between the arrays of two consecutive populations: the node count rounded up
/// to 512 (4 KiB) plus 104 (13 cache lines), so that the 19 source and 19 destination streams of
/// the kernel fall into different cache sets instead of aliasing every 4 KiB.
pub fn population_stride(nodes: usize) -> usize {
    nodes.div_ceil(512) * 512 + 104
}

/// Marks a pull-source row that does not exist (outside a non-periodic wall).
pub const NO_ROW: u32 = u32::MAX;

/// Marks a run without wall-velocity correction (all its bounced links hit walls at rest).
pub const NO_CORRECTION: u32 = u32::MAX;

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
    /// Index into [`Plan::wall_corrections`] of the constants added to the run's populations
    /// after the pull (moving walls), or [`NO_CORRECTION`].
    pub correction: u32,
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
    /// `true` if some run of the row has a wall-velocity correction (a row next to a moving
    /// wall); the kernel streams such rows with a separate copy of its row loop.
    pub corrected: bool,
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
    /// Distinct tables of wall-velocity corrections, referenced by [`Run::correction`]: entry j
    /// is Δfⱼ = 2 wⱼ ρ₀ (eⱼ·u_w)/c_s² = 6 wⱼ ρ₀ (eⱼ·u_w) (lattice units of a population, i.e. of
    /// density) for a link j bounced off a wall moving at u_w, 0 for every other j. Empty when
    /// the lattice has no moving walls.
    pub wall_corrections: Vec<[f64; Q]>,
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
        let mut wall_corrections = Vec::new();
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
                // Within a row the correction depends on the mask only (the row's y fixes which
                // wall each bounced link crosses), so it is looked up when a run starts.
                let mut correction_of = |mask: u32| match wall_correction(lattice, y, mask) {
                    None => NO_CORRECTION,
                    Some(table) => {
                        let k = wall_corrections
                            .iter()
                            .position(|t| *t == table)
                            .unwrap_or_else(|| {
                                wall_corrections.push(table);
                                wall_corrections.len() - 1
                            });
                        k as u32
                    }
                };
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
                                correction: correction_of(mask),
                            });
                        }
                    }
                }
                if let Some(r) = current.take() {
                    runs.push(r);
                }
                let last = runs.len() as u32;
                if last > first {
                    let corrected = runs[first as usize..last as usize]
                        .iter()
                        .any(|r| r.correction != NO_CORRECTION);
                    rows.push(RowPlan {
                        row: (z * ny + y) as u32,
                        source_rows,
                        runs: first..last,
                        corrected,
                    });
                }
            }
        }
        Plan {
            rows,
            runs,
            wall_links,
            wall_corrections,
            fluid_nodes,
        }
    }
}

/// The wall-velocity corrections of a node in row y whose bounced links are `mask`, or `None`
/// when they are all zero (no moving walls, or none crossed). Link j crosses the y_min wall
/// when its pull source y − e_jy is below 0, the y_max wall when above ny − 1 (also for a
/// diagonal link that crosses an x wall too: the y wall's velocity wins); any other bounced link
/// (x or z wall, solid node) has u_w = 0.
fn wall_correction(lattice: &Lattice, y: usize, mask: u32) -> Option<[f64; Q]> {
    let walls = lattice.moving_walls.as_ref()?;
    if lattice.periodic[1] {
        return None;
    }
    let mut table = [0.0; Q];
    for (j, e) in E.iter().enumerate().skip(1) {
        if mask & (1 << j) == 0 {
            continue;
        }
        let sy = y as i64 - e[1] as i64;
        let u = if sy < 0 {
            walls.y_min
        } else if sy >= lattice.ny as i64 {
            walls.y_max
        } else {
            continue;
        };
        let e_dot_u = e[0] as f64 * u[0] + e[1] as f64 * u[1] + e[2] as f64 * u[2];
        table[j] = 6.0 * W[j] * walls.rho0 * e_dot_u;
    }
    table.iter().any(|c| *c != 0.0).then_some(table)
}
