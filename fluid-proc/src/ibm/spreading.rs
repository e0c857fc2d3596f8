//! Spreading of marker forces to the lattice force densities, f(x) += Σ δ(x − X) F, in
//! parallel over the chunks of one colour after the other (module docs of [`super`],
//! "Parallel spreading").

#[cfg(target_arch = "x86_64")]
use super::simd::Avx2;
use super::simd::{Portable, Simd};
use super::{
    Arrays, Geo, IbmGrid, IbmWeights, arrays, check_args, for_each_node, is_fast, row_offsets,
};
use rayon::prelude::*;
use std::ops::Range;

/// Spreading adds up to this many consecutive markers with the same base node row by row
/// before storing the row.
const GROUP: usize = 8;

/// Adds the forces of the markers at sorted positions `range` to the node arrays.
///
/// # Safety
/// The arrays have nx·ny·nz elements, `forces` ≥ the marker count, and no other thread
/// accesses the nodes these markers touch during the call.
#[inline(always)]
unsafe fn spread_range<S: Simd>(
    w: &IbmWeights,
    g: &Geo,
    range: Range<usize>,
    forces: &[[f64; 3]],
    f: Arrays,
) {
    let (px, py, pz) = (f.x.get(), f.y.get(), f.z.get());
    let stencils = &w.stencils[range];
    let mut k = 0;
    while k < stencils.len() {
        let st = &stencils[k];
        if !is_fast(st, g) {
            let force = forces[st.marker as usize];
            for_each_node(st, g, |i, d| {
                // SAFETY: i < nx·ny·nz, exclusive access.
                unsafe {
                    *px.add(i) += d * force[0];
                    *py.add(i) += d * force[1];
                    *pz.add(i) += d * force[2];
                }
            });
            k += 1;
            continue;
        }
        // A group: up to GROUP consecutive markers with the same base node (same 16 rows of
        // 4 nodes). Each row is loaded and stored once for the group; the adds happen in the
        // same order as marker by marker, so the result is the same bit for bit.
        let mut end = k + 1;
        while end < stencils.len() && end - k < GROUP && stencils[end].base == st.base {
            end += 1;
        }
        let group = &stencils[k..end];
        let mut gv = [[S::splat(0.0); 3]; GROUP];
        for (gm, sm) in gv.iter_mut().zip(group) {
            let force = forces[sm.marker as usize];
            let wx = S::from_array(sm.w[0]);
            *gm = [
                S::mul(wx, S::splat(force[0])),
                S::mul(wx, S::splat(force[1])),
                S::mul(wx, S::splat(force[2])),
            ];
        }
        let (oz, oy) = row_offsets(st, g);
        for a in 0..4 {
            for b in 0..4 {
                let i = oz[a] + oy[b];
                // SAFETY: i + 3 < nx·ny·nz (x₀ + 3 < nx, rows wrapped), exclusive access.
                unsafe {
                    let (mut vx, mut vy, mut vz) =
                        (S::load(px.add(i)), S::load(py.add(i)), S::load(pz.add(i)));
                    for (gm, sm) in gv.iter().zip(group) {
                        let s = S::splat(sm.w[2][a] * sm.w[1][b]);
                        vx = S::mul_add(s, gm[0], vx);
                        vy = S::mul_add(s, gm[1], vy);
                        vz = S::mul_add(s, gm[2], vz);
                    }
                    S::store(px.add(i), vx);
                    S::store(py.add(i), vy);
                    S::store(pz.add(i), vz);
                }
            }
        }
        k = end;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn spread_range_avx2(
    w: &IbmWeights,
    g: &Geo,
    range: Range<usize>,
    forces: &[[f64; 3]],
    f: Arrays,
) {
    // SAFETY: caller's contract.
    unsafe { spread_range::<Avx2>(w, g, range, forces, f) }
}

/// Spreads chunk `c` with the kernel `w` selected.
///
/// # Safety
/// As [`spread_range`].
unsafe fn spread_chunk(w: &IbmWeights, g: &Geo, c: usize, forces: &[[f64; 3]], f: Arrays) {
    let range = w.chunk_range(c);
    #[cfg(target_arch = "x86_64")]
    if w.simd {
        // SAFETY: AVX2 + FMA detected; caller's contract.
        unsafe { spread_range_avx2(w, g, range, forces, f) };
        return;
    }
    // SAFETY: caller's contract.
    unsafe { spread_range::<Portable>(w, g, range, forces, f) }
}

/// Spreads marker forces F (lattice force units) to the force densities f (per node, added to
/// fx, fy, fz): f(x) += Σ_markers δ(x − X) F. Periodic axes wrap; stencil nodes outside
/// non-periodic walls are dropped, so the total force is conserved exactly (up to round-off)
/// only for markers at least one node inside the outermost node rows (see the module docs).
/// Parallel over the chunks of one colour after the other on the current rayon pool; the
/// result is bit-identical to [`spread_serial`] for any thread count.
///
/// # Panics
/// If `w` was computed for another grid, an array does not have nx·ny·nz entries, or there
/// are fewer forces than markers.
pub fn spread(
    grid: &IbmGrid,
    w: &IbmWeights,
    forces: &[[f64; 3]],
    fx: &mut [f64],
    fy: &mut [f64],
    fz: &mut [f64],
) {
    spread_impl(grid, w, forces, [fx, fy, fz], true);
}

/// Serial spreading in the same order as [`spread`] (even chunks, then odd ones): identical
/// results bit for bit. Same contract and panics as [`spread`].
pub fn spread_serial(
    grid: &IbmGrid,
    w: &IbmWeights,
    forces: &[[f64; 3]],
    fx: &mut [f64],
    fy: &mut [f64],
    fz: &mut [f64],
) {
    spread_impl(grid, w, forces, [fx, fy, fz], false);
}

/// [`spread`] (`parallel`: over the chunks of one colour, then the other, on the current rayon
/// pool) or [`spread_serial`]; the two add in the same order.
fn spread_impl(
    grid: &IbmGrid,
    w: &IbmWeights,
    forces: &[[f64; 3]],
    [fx, fy, fz]: [&mut [f64]; 3],
    parallel: bool,
) {
    check_args(
        grid,
        w,
        "force",
        [fx.len(), fy.len(), fz.len()],
        forces.len(),
    );
    let g = Geo::new(grid);
    let f = arrays(fx, fy, fz);
    let chunks = w.chunks();
    if !parallel || chunks < 2 || rayon::current_num_threads() < 2 {
        spread_ordered(w, &g, forces, f);
        return;
    }
    for colour in 0..2 {
        (0..chunks.saturating_sub(colour).div_ceil(2))
            .into_par_iter()
            .for_each(|j| {
                // SAFETY: array lengths checked; chunks of one colour touch disjoint planes.
                unsafe { spread_chunk(w, &g, colour + 2 * j, forces, f) };
            });
    }
}

fn spread_ordered(w: &IbmWeights, g: &Geo, forces: &[[f64; 3]], f: Arrays) {
    let chunks = w.chunks();
    for colour in 0..2 {
        for c in (colour..chunks).step_by(2) {
            // SAFETY: array lengths checked by the caller, single thread.
            unsafe { spread_chunk(w, g, c, forces, f) };
        }
    }
}
