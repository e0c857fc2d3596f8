//! Measurements for `clogsim bench fluid`: LBM updates per second next to two ceilings measured
//! in the same run — a STREAM-like copy/triad bandwidth and the "copy ceiling" (the same in-place
//! AA-pattern streaming with no arithmetic, on the same lattice; see [`crate::kernel`]).

use std::time::Instant;

use rayon::prelude::*;

use crate::solver::FluidSolver;

/// Bytes moved per fluid-node update assumed for bandwidth figures: 19 f64 read + 19 f64
/// written back in place (the AA pattern reads and writes the same 19 places, so there is no
/// write-allocate traffic to leave out).
pub const BYTES_PER_UPDATE_F64: f64 = 19.0 * 8.0 * 2.0;

/// MLUPS (million fluid-node updates per second) of `repeats` timed batches of `steps` steps.
pub fn lbm_mlups(solver: &mut FluidSolver, steps: u64, repeats: usize) -> Vec<f64> {
    solver.advance_by(steps.min(5));
    (0..repeats)
        .map(|_| {
            let t = Instant::now();
            solver.advance_by(steps);
            solver.fluid_nodes() as f64 * steps as f64 / t.elapsed().as_secs_f64() / 1e6
        })
        .collect()
}

/// MLUPS of streaming alone (no collision; the same AA-pattern steps) on the solver's lattice.
pub fn copy_ceiling_mlups(solver: &mut FluidSolver, steps: u64, repeats: usize) -> Vec<f64> {
    solver.stream_only(1);
    (0..repeats)
        .map(|_| {
            let t = Instant::now();
            solver.stream_only(steps);
            solver.fluid_nodes() as f64 * steps as f64 / t.elapsed().as_secs_f64() / 1e6
        })
        .collect()
}

/// STREAM-like bandwidths in GB/s over arrays of `len` f64 each (choose ≫ last-level cache),
/// on the given pool: (copy a\[i\] = b\[i\], counted 16 B/element; triad a\[i\] = b\[i\] + s·c\[i\], 24 B).
pub fn stream_bandwidth(
    pool: &rayon::ThreadPool,
    len: usize,
    repeats: usize,
) -> (Vec<f64>, Vec<f64>) {
    pool.install(|| {
        let mut a = vec![0.0f64; len];
        let b = vec![1.0f64; len];
        let c = vec![2.0f64; len];
        let chunk = 1 << 16;
        let mut copy = Vec::new();
        let mut triad = Vec::new();
        for _ in 0..repeats {
            let t = Instant::now();
            a.par_chunks_mut(chunk)
                .zip(b.par_chunks(chunk))
                .for_each(|(a, b)| a.copy_from_slice(b));
            copy.push(16.0 * len as f64 / t.elapsed().as_secs_f64() / 1e9);
            let t = Instant::now();
            a.par_chunks_mut(chunk)
                .zip(b.par_chunks(chunk).zip(c.par_chunks(chunk)))
                .for_each(|(a, (b, c))| {
                    for i in 0..a.len() {
                        a[i] = b[i] + 3.0 * c[i];
                    }
                });
            triad.push(24.0 * len as f64 / t.elapsed().as_secs_f64() / 1e9);
        }
        std::hint::black_box(&a);
        (copy, triad)
    })
}

/// Median and half the spread (max − min)/2 of a sample.
pub fn median_spread(values: &[f64]) -> (f64, f64) {
    let mut v = values.to_vec();
    v.sort_by(|a, b| a.total_cmp(b));
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let m = if v.len() % 2 == 1 {
        v[v.len() / 2]
    } else {
        0.5 * (v[v.len() / 2 - 1] + v[v.len() / 2])
    };
    (m, 0.5 * (v[v.len() - 1] - v[0]))
}
