//! Immersed-boundary kernel benchmark on the paper's channel (SPEC.md §1, §4): 50 × 15 × 300
//! nodes (W × H × L, periodic along z), 38 capsules of 642 markers (24 396 markers), spheres of
//! radius 4 on a simple grid with centres z ∈ [5, 95], Fibonacci-sphere markers. Times, on 1
//! and 2 threads (median of repeats), per marker and step: the weights ([`IbmWeights::compute`]:
//! sort and kernel weights), spreading of the marker forces, interpolation of the velocity,
//! [`clear_spread`] (zeroing the stencil nodes again) beside `fill(0.0)` of the three full
//! force-density arrays (225 000 nodes each), and the step total weights + spread + interp.
//!
//! Run: `cargo run --release -p fluid-proc --example ibm_bench`
//!
//! Measured on the 2-core AMD EPYC development machine (KVM, AVX2 + FMA kernels), 2026-12-14.
//! The machine is shared: each figure is the median over 8 runs of this benchmark, each run
//! started only when both cores had been idle for 0.5 s, of the per-run medians of 101 steps.
//! "Before" is the previous version of the kernel (z-slabs of one plane in 4 colours, scalar
//! 216-byte stencils, parallel iterators over markers) in an A/B harness that alternated it
//! with this version step by step in the same 8 runs (there this version, its caches
//! disturbed by the other, measured 13.5 / 11.4 / 10.1 ns and 0.86 ms on 2 threads).
//!
//! ns per marker (1 ns ≙ 24.4 µs per step), step = weights + spread + interp:
//!
//! | version | threads | weights | spread | interp | clear_spread | fill(0.0) | step [ms] |
//! |---------|---------|---------|--------|--------|--------------|-----------|-----------|
//! | before  | 1       | 101.1   | 79.7   | 51.2   | –            | –         | 5.65      |
//! | before  | 2       | 55.7    | 61.8   | 27.7   | –            | –         | 3.55      |
//! | after   | 1       | 23.2    | 22.8   | 19.6   | 1.3          | 4.1       | 1.62      |
//! | after   | 2       | 13.2    | 10.8   | 9.4    | 0.9          | 4.3       | 0.82      |
//!
//! (`fill(0.0)` is one thread's memset of the three 225 000-node arrays right after a spread;
//! `clear_spread` zeroes the 42 227 stencil nodes only.)

use fluid_proc::ibm::{IbmGrid, IbmWeights, clear_spread, interpolate, spread};
use std::time::Instant;

const CAPSULES: usize = 38;
const MARKERS_PER_CAPSULE: usize = 642;
const RADIUS: f64 = 4.0;
const REPEATS: usize = 101;

fn markers() -> Vec<[f64; 3]> {
    // Grid of centres: 5 across x (W = 50), 1 in y (centre 7), 8 rows in z over [5, 95].
    let xs = [5.0, 14.5, 24.0, 33.5, 43.0];
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut out = Vec::with_capacity(CAPSULES * MARKERS_PER_CAPSULE);
    for c in 0..CAPSULES {
        let cx = xs[c % xs.len()];
        let cz = 5.0 + 90.0 * (c / xs.len()) as f64 / 7.0;
        let centre = [cx, 7.0, cz];
        let n = MARKERS_PER_CAPSULE;
        for i in 0..n {
            let y = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - y * y).sqrt();
            let t = golden * i as f64;
            out.push([
                centre[0] + RADIUS * r * t.cos(),
                centre[1] + RADIUS * y,
                centre[2] + RADIUS * r * t.sin(),
            ]);
        }
    }
    out
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let grid = IbmGrid {
        nx: 50,
        ny: 15,
        nz: 300,
        periodic: [false, false, true],
    };
    let pos = markers();
    let m = pos.len();
    let n = grid.nodes();
    let forces: Vec<[f64; 3]> = (0..m)
        .map(|i| {
            let s = (i as f64 * 0.37).sin();
            [1e-4 * s, -2e-4 * s, 3e-5]
        })
        .collect();
    let u: Vec<Vec<f64>> = (0..3)
        .map(|c| {
            (0..n)
                .map(|i| 1e-3 * ((i + c) as f64 * 0.01).sin())
                .collect()
        })
        .collect();
    let mut fx = vec![0.0; n];
    let mut fy = vec![0.0; n];
    let mut fz = vec![0.0; n];
    let mut out = vec![[0.0; 3]; m];
    let mut total_f = 0.0;
    let mut cleared = false;
    println!(
        "IBM kernel: {}×{}×{} nodes, {m} markers",
        grid.nx, grid.ny, grid.nz
    );
    println!(
        "threads  weights  spread  interp  clear_spread  fill(0.0)  [ns/marker]   step[ms] (weights+spread+interp)"
    );
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?;
        pool.broadcast(|_| ());
        let mut w = IbmWeights::new(m);
        let mut t: [Vec<f64>; 6] = Default::default();
        pool.install(|| {
            for rep in 0..REPEATS + 3 {
                let t0 = Instant::now();
                w.compute(&grid, &pos);
                let t1 = Instant::now();
                spread(&grid, &w, &forces, &mut fx, &mut fy, &mut fz);
                let t2 = Instant::now();
                interpolate(&grid, &w, &u[0], &u[1], &u[2], &mut out);
                let t3 = Instant::now();
                clear_spread(&grid, &w, &mut fx, &mut fy, &mut fz);
                let t4 = Instant::now();
                if rep == REPEATS + 2 {
                    // Last step: check, then leave the spread forces for the Σf check.
                    cleared = [&fx, &fy, &fz].iter().all(|f| f.iter().all(|&v| v == 0.0));
                }
                // The same state again for the full fill(0.0): forces just spread.
                spread(&grid, &w, &forces, &mut fx, &mut fy, &mut fz);
                if rep == REPEATS + 2 {
                    total_f = fx.iter().sum();
                }
                let t5 = Instant::now();
                fx.fill(0.0);
                fy.fill(0.0);
                fz.fill(0.0);
                let t6 = Instant::now();
                if rep >= 3 {
                    let times = [t1 - t0, t2 - t1, t3 - t2, t4 - t3, t6 - t5, t3 - t0];
                    for (v, d) in t.iter_mut().zip(times) {
                        v.push(d.as_secs_f64());
                    }
                }
            }
        });
        let [tw, ts, ti, tc, tf, tt] = &mut t;
        let per = |v: &mut Vec<f64>| median(v) * 1e9 / m as f64;
        println!(
            "{threads:7}  {:7.1}  {:6.1}  {:6.1}  {:12.1}  {:9.1}                {:8.3}",
            per(tw),
            per(ts),
            per(ti),
            per(tc),
            per(tf),
            median(tt) * 1e3
        );
    }
    let want: f64 = forces.iter().map(|f| f[0]).sum();
    println!(
        "check: Σf_x = {total_f:.6e}, ΣF_x = {want:.6e}, U[0] = {:?}, all zero after clear_spread: {cleared}",
        out[0]
    );
    Ok(())
}
