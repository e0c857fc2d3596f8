//! Zeroing exactly the lattice nodes that spreading adds to (module docs of [`super`],
//! "Clearing"), from the per-bucket x masks, in parallel over z planes.

use super::{Arrays, Geo, IbmGrid, IbmWeights, arrays, check_args, for_each_node};
use rayon::prelude::*;
use std::ops::Range;

/// Sets the force densities to zero at every node [`spread`](super::spread) adds to with these
/// weights (the 4×4×4 stencil nodes of all markers inside the lattice), leaving all other nodes
/// as they are: after `spread` into zeroed arrays, `clear_spread` with the same weights makes them
/// zero again, writing only the stencil nodes instead of all nx·ny·nz. On lattices of ≥ 4
/// nodes per axis the nodes come from the per-bucket masks (parallel over z planes, each node
/// written once); otherwise marker by marker. Same panics as [`spread`](super::spread) (without
/// forces).
pub fn clear_spread(
    grid: &IbmGrid,
    w: &IbmWeights,
    fx: &mut [f64],
    fy: &mut [f64],
    fz: &mut [f64],
) {
    check_args(grid, w, "force", [fx.len(), fy.len(), fz.len()], w.len);
    let g = Geo::new(grid);
    if w.valid == 0 {
        return;
    }
    if !g.regular {
        for st in &w.stencils[..w.valid] {
            for_each_node(st, &g, |i, _| {
                fx[i] = 0.0;
                fy[i] = 0.0;
                fz[i] = 0.0;
            });
        }
        return;
    }
    let f = arrays(fx, fy, fz);
    let nz = g.n[2];
    let clear = |planes: Range<usize>| {
        for z in planes {
            // SAFETY: each task owns whole planes z of the arrays.
            unsafe { clear_plane(w, &g, z, f) };
        }
    };
    if rayon::current_num_threads() > 1 {
        let pieces = 8.min(nz);
        (0..pieces)
            .into_par_iter()
            .for_each(|p| clear(p * nz / pieces..(p + 1) * nz / pieces));
    } else {
        clear(0..nz);
    }
}

/// Zeroes the stencil nodes of plane `z`: its row (z, y) is covered by the buckets
/// (z − a, y − b), a, b ∈ 0..4 (wrapped on periodic axes), so its mask is the OR of their
/// masks: per word, the OR over the base planes z − a (those with markers) of each row y′,
/// then a sliding OR over y′ = y − 3 … y.
///
/// # Safety
/// Arrays of nx·ny·nz elements; no other thread accesses plane z; regular grid with masks.
unsafe fn clear_plane(w: &IbmWeights, g: &Geo, z: usize, f: Arrays) {
    let [nx, ny, nz] = g.n;
    // Mask rows (offsets of row y = 0) of the base planes z − 3 … z that hold markers.
    let mut planes = [0usize; 4];
    let mut count = 0;
    for a in 0..4 {
        let zb = if z >= a {
            z - a
        } else if g.periodic[2] {
            z + nz - a
        } else {
            continue;
        };
        if w.plane_start[zb + 1] > w.plane_start[zb] {
            planes[count] = zb * ny * g.words;
            count += 1;
        }
    }
    if count == 0 {
        return;
    }
    let planes = &planes[..count];
    let masks = &w.masks;
    // OR over the base planes of mask row y (y in 0..ny).
    let column = |y: usize, word: usize| {
        planes
            .iter()
            .fold(0u64, |m, &p| m | masks[p + y * g.words + word])
    };
    for word in 0..g.words {
        // Sliding window of the last 3 rows' ORs; periodic y starts with rows ny − 3 … ny − 1.
        let mut prev = [0u64; 3];
        if g.periodic[1] {
            prev = [
                column(ny - 3, word),
                column(ny - 2, word),
                column(ny - 1, word),
            ];
        }
        for y in 0..ny {
            let cur = column(y, word);
            let mut m = cur | prev[0] | prev[1] | prev[2];
            prev = [prev[1], prev[2], cur];
            let row = (z * ny + y) * nx + word * 64;
            // Zero 4 nodes at a time: a full nibble with one 4-wide store, else bit by bit.
            while m != 0 {
                let q = m.trailing_zeros() as usize / 4 * 4;
                let nibble = (m >> q) & 0xf;
                // SAFETY: bits are only set below nx (a full nibble: x + 3 < nx); plane z is
                // this task's.
                unsafe {
                    if nibble == 0xf {
                        for p in [f.x.get(), f.y.get(), f.z.get()] {
                            p.add(row + q).cast::<[f64; 4]>().write_unaligned([0.0; 4]);
                        }
                    } else {
                        for j in 0..4 {
                            if nibble >> j & 1 == 1 {
                                *f.x.get().add(row + q + j) = 0.0;
                                *f.y.get().add(row + q + j) = 0.0;
                                *f.z.get().add(row + q + j) = 0.0;
                            }
                        }
                    }
                }
                m &= !(0xf << q);
            }
        }
    }
}
