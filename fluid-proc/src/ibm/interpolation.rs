//! Interpolation of the lattice velocity to the markers, U(X) = Σ δ(x − X) u(x), in parallel
//! over the chunks of markers.

#[cfg(target_arch = "x86_64")]
use super::simd::Avx2;
use super::simd::{Portable, Simd};
use super::{Geo, IbmGrid, IbmWeights, SyncPtr, check_args, for_each_node, is_fast, row_offsets};
use rayon::prelude::*;
use std::ops::Range;

/// Interpolates the markers at sorted positions `range` into `out[marker]`.
///
/// # Safety
/// The arrays have nx·ny·nz elements, `out` ≥ the marker count elements, and no other thread
/// writes the `out` elements of these markers.
#[inline(always)]
unsafe fn interpolate_range<S: Simd>(
    w: &IbmWeights,
    g: &Geo,
    range: Range<usize>,
    u: [&[f64]; 3],
    out: SyncPtr<[f64; 3]>,
) {
    let (px, py, pz) = (u[0].as_ptr(), u[1].as_ptr(), u[2].as_ptr());
    for st in &w.stencils[range] {
        let v = if is_fast(st, g) {
            let (oz, oy) = row_offsets(st, g);
            // Per x lane Σ_z φ_z Σ_y φ_y u over the 16 rows, then the dot product with φ_x.
            let wy = st.w[1].map(S::splat);
            let (mut ax, mut ay, mut az) = (S::splat(0.0), S::splat(0.0), S::splat(0.0));
            for a in 0..4 {
                let (mut px_a, mut py_a, mut pz_a) = (S::splat(0.0), S::splat(0.0), S::splat(0.0));
                for b in 0..4 {
                    let i = oz[a] + oy[b];
                    // SAFETY: i + 3 < nx·ny·nz (x₀ + 3 < nx, rows wrapped).
                    unsafe {
                        px_a = S::mul_add(wy[b], S::load(px.add(i)), px_a);
                        py_a = S::mul_add(wy[b], S::load(py.add(i)), py_a);
                        pz_a = S::mul_add(wy[b], S::load(pz.add(i)), pz_a);
                    }
                }
                let wz = S::splat(st.w[2][a]);
                ax = S::mul_add(wz, px_a, ax);
                ay = S::mul_add(wz, py_a, ay);
                az = S::mul_add(wz, pz_a, az);
            }
            let wx = S::from_array(st.w[0]);
            [
                S::hsum(S::mul(wx, ax)),
                S::hsum(S::mul(wx, ay)),
                S::hsum(S::mul(wx, az)),
            ]
        } else {
            let mut v = [0.0; 3];
            for_each_node(st, g, |i, d| {
                v[0] += d * u[0][i];
                v[1] += d * u[1][i];
                v[2] += d * u[2][i];
            });
            v
        };
        // SAFETY: marker < len ≤ out length; each marker appears once (a permutation).
        unsafe { out.get().add(st.marker as usize).write(v) };
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn interpolate_range_avx2(
    w: &IbmWeights,
    g: &Geo,
    range: Range<usize>,
    u: [&[f64]; 3],
    out: SyncPtr<[f64; 3]>,
) {
    // SAFETY: caller's contract.
    unsafe { interpolate_range::<Avx2>(w, g, range, u, out) }
}

/// Interpolates chunk `c` with the kernel `w` selected.
///
/// # Safety
/// As [`interpolate_range`].
unsafe fn interpolate_chunk(
    w: &IbmWeights,
    g: &Geo,
    c: usize,
    u: [&[f64]; 3],
    out: SyncPtr<[f64; 3]>,
) {
    let range = w.chunk_range(c);
    #[cfg(target_arch = "x86_64")]
    if w.simd {
        // SAFETY: AVX2 + FMA detected; caller's contract.
        unsafe { interpolate_range_avx2(w, g, range, u, out) };
        return;
    }
    // SAFETY: caller's contract.
    unsafe { interpolate_range::<Portable>(w, g, range, u, out) }
}

/// Interpolates the velocity U(X) = Σ_nodes δ(x − X) u(x) (Δx/Δt) at each marker from the node
/// arrays ux, uy, uz into `out[m]` (overwritten; entries beyond the marker count untouched;
/// 0 for a marker with an empty stencil). Exact for a constant field away from walls; a linear
/// field has the first-moment error (module docs). Parallel over chunks of markers;
/// bit-identical for any thread count.
///
/// # Panics
/// If `w` was computed for another grid, an array does not have nx·ny·nz entries, or `out`
/// is shorter than the marker count.
pub fn interpolate(
    grid: &IbmGrid,
    w: &IbmWeights,
    ux: &[f64],
    uy: &[f64],
    uz: &[f64],
    out: &mut [[f64; 3]],
) {
    interpolate_impl(grid, w, [ux, uy, uz], out, true);
}

/// Serial [`interpolate`] (identical results). Same panics.
pub fn interpolate_serial(
    grid: &IbmGrid,
    w: &IbmWeights,
    ux: &[f64],
    uy: &[f64],
    uz: &[f64],
    out: &mut [[f64; 3]],
) {
    interpolate_impl(grid, w, [ux, uy, uz], out, false);
}

fn interpolate_impl(
    grid: &IbmGrid,
    w: &IbmWeights,
    u: [&[f64]; 3],
    out: &mut [[f64; 3]],
    parallel: bool,
) {
    check_args(
        grid,
        w,
        "velocity",
        [u[0].len(), u[1].len(), u[2].len()],
        out.len(),
    );
    for &m in &w.order[w.valid..w.len] {
        out[m as usize] = [0.0; 3];
    }
    let g = Geo::new(grid);
    let dst = SyncPtr(out.as_mut_ptr());
    let chunks = w.chunks();
    if parallel && chunks > 1 && rayon::current_num_threads() > 1 {
        (0..chunks).into_par_iter().for_each(|c| {
            // SAFETY: lengths checked; chunks hold disjoint markers.
            unsafe { interpolate_chunk(w, &g, c, u, dst) };
        });
    } else {
        for c in 0..chunks {
            // SAFETY: lengths checked; single thread.
            unsafe { interpolate_chunk(w, &g, c, u, dst) };
        }
    }
}
