//! The node–node part of the repulsion: capsule boxes → candidate nodes → cell list → pairs,
//! each pair of nodes of different capsules visited once, forces equal and opposite.

use nalgebra::Vector3;

use super::walls::wrapped_position;
use super::workspace::{EMPTY, GridAxis, MIXED, Overlap, max_cells};
use super::{Contact, ContactSink, Repulsion, RepulsionStats, RepulsionWorkspace, Walls, finite};

/// One node pair with minimum-image separation r = x_i − x_j.
#[inline]
pub(super) fn pair(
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
pub(super) fn add_pair_repulsion(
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
                let q = wrapped_position(walls, p);
                for a in 0..3 {
                    lo[a] = lo[a].min(q[a]);
                    hi[a] = hi[a].max(q[a]);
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
        let q = wrapped_position(walls, &positions[k as usize]);
        let idx = [
            grid[0].index(q[0]),
            grid[1].index(q[1]),
            grid[2].index(q[2]),
        ];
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
        ws.sorted_pos[slot] = wrapped_position(walls, &positions[k as usize]);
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
