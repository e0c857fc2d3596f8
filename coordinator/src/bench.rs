//! `clogsim bench fluid`: LBM MLUPS on the paper channel (300×50×15, D/d = 1.25) and a 128³ box,
//! on 1 and all threads, next to two ceilings measured in the same run: STREAM-like copy/triad
//! bandwidth over arrays larger than the last-level cache, and the copy ceiling (the same
//! in-place 19-population AA-pattern streaming without arithmetic, on the same lattice).

use fluid_proc::bench::{
    BYTES_PER_UPDATE_F64, copy_ceiling_mlups, lbm_mlups, median_spread, stream_bandwidth,
};
use fluid_proc::{FluidSolver, Lattice, Relaxation};
use protocol::scene::ConstrictionBlocks;
use serde::Serialize;

/// One measured configuration.
#[derive(Debug, Clone, Serialize)]
pub struct FluidBenchRow {
    /// Lattice name.
    pub lattice: String,
    /// Fluid nodes.
    pub fluid_nodes: usize,
    /// Threads.
    pub threads: usize,
    /// Median LBM MLUPS (BGK + Guo, f64).
    pub lbm_mlups: f64,
    /// Half the spread (max − min)/2 over repeats.
    pub lbm_spread: f64,
    /// Median copy-ceiling MLUPS.
    pub copy_mlups: f64,
    /// Half the spread of the copy ceiling.
    pub copy_spread: f64,
    /// LBM / copy ceiling.
    pub fraction_of_copy: f64,
    /// LBM bandwidth at 304 B per update, GB/s.
    pub lbm_gbps: f64,
    /// LBM bandwidth / STREAM triad of the same thread count.
    pub fraction_of_triad: f64,
    /// SIMD level used.
    pub simd: String,
}

/// STREAM-like figures of one thread count.
#[derive(Debug, Clone, Serialize)]
pub struct StreamRow {
    /// Threads.
    pub threads: usize,
    /// Copy bandwidth, GB/s (16 B per element).
    pub copy_gbps: f64,
    /// Triad bandwidth, GB/s (24 B per element).
    pub triad_gbps: f64,
}

/// The whole benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct FluidBench {
    /// Bytes per cell update assumed for bandwidth figures.
    pub bytes_per_update: f64,
    /// STREAM rows.
    pub stream: Vec<StreamRow>,
    /// LBM rows.
    pub rows: Vec<FluidBenchRow>,
}

/// The paper channel with a D/d = 1.25 constriction (D = 10, blocks z ∈ [100, 150)).
pub fn paper_channel() -> Lattice {
    Lattice::open_box(50, 15, 300, [false, false, true])
        .with_constriction(&ConstrictionBlocks::new(50, 100, 50, 10))
}

/// Runs the benchmark: `repeats` timed batches of `steps` steps per configuration.
pub fn bench_fluid(
    repeats: usize,
    all_threads: usize,
) -> Result<FluidBench, fluid_proc::FluidError> {
    let thread_counts: Vec<usize> = if all_threads > 1 {
        vec![1, all_threads]
    } else {
        vec![1]
    };
    let mut stream = Vec::new();
    for &t in &thread_counts {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .map_err(|source| fluid_proc::FluidError::Threads { threads: t, source })?;
        // 3 arrays × 64 MiB: far beyond a 32 MiB last-level cache.
        let (c, tr) = stream_bandwidth(&pool, 8 << 20, repeats + 1);
        stream.push(StreamRow {
            threads: t,
            copy_gbps: median_spread(&c[1..]).0,
            triad_gbps: median_spread(&tr[1..]).0,
        });
    }
    let lattices = [
        ("paper channel 300x50x15 D/d=1.25", paper_channel(), 200),
        (
            "box 128^3",
            Lattice::open_box(128, 128, 128, [true, true, true]),
            20,
        ),
    ];
    let mut rows = Vec::new();
    for (name, lattice, steps) in lattices {
        for &t in &thread_counts {
            let mut solver = FluidSolver::new(
                lattice.clone(),
                Relaxation::bgk(1.0),
                [0.0, 0.0, 2.22e-6],
                1.0,
                t,
            )?;
            // Interleave LBM and copy batches so both see the same machine state.
            let mut lbm = Vec::new();
            let mut copy = Vec::new();
            for _ in 0..repeats {
                lbm.extend(lbm_mlups(&mut solver, steps, 1));
                copy.extend(copy_ceiling_mlups(&mut solver, steps, 1));
            }
            let (l, ls) = median_spread(&lbm);
            let (c, cs) = median_spread(&copy);
            let triad = stream
                .iter()
                .find(|s| s.threads == t)
                .map(|s| s.triad_gbps)
                .unwrap_or(f64::NAN);
            let gbps = l * BYTES_PER_UPDATE_F64 / 1e3;
            rows.push(FluidBenchRow {
                lattice: name.to_owned(),
                fluid_nodes: solver.fluid_nodes(),
                threads: t,
                lbm_mlups: l,
                lbm_spread: ls,
                copy_mlups: c,
                copy_spread: cs,
                fraction_of_copy: l / c,
                lbm_gbps: gbps,
                fraction_of_triad: gbps / triad,
                simd: format!("{:?}", solver.simd()),
            });
        }
    }
    Ok(FluidBench {
        bytes_per_update: BYTES_PER_UPDATE_F64,
        stream,
        rows,
    })
}

/// The benchmark as a text table.
pub fn format_fluid_bench(b: &FluidBench) -> String {
    let mut out = String::new();
    out.push_str("STREAM-like bandwidth (arrays of 64 MiB, beyond the last-level cache):\n");
    for s in &b.stream {
        out.push_str(&format!(
            "  {} thread(s): copy {:6.1} GB/s   triad {:6.1} GB/s\n",
            s.threads, s.copy_gbps, s.triad_gbps
        ));
    }
    out.push_str(&format!(
        "\nD3Q19 BGK + Guo, f64, fused in-place (AA-pattern) stream-collide (bandwidth at {:.0} B per update: 19 f64 read + 19 written):\n",
        b.bytes_per_update
    ));
    out.push_str("  lattice                            threads   LBM MLUPS      copy ceiling   LBM/copy  LBM GB/s  LBM/triad  SIMD\n");
    for r in &b.rows {
        out.push_str(&format!(
            "  {:<34} {:>7}   {:6.1} ± {:4.1}   {:6.1} ± {:4.1}   {:6.1} %  {:7.1}   {:6.1} %   {}\n",
            r.lattice,
            r.threads,
            r.lbm_mlups,
            r.lbm_spread,
            r.copy_mlups,
            r.copy_spread,
            100.0 * r.fraction_of_copy,
            r.lbm_gbps,
            100.0 * r.fraction_of_triad,
            r.simd
        ));
    }
    out.push_str("  (± is half the spread (max − min)/2 over the repeats; LBM and copy batches are interleaved)\n");
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bench_channel_is_the_paper_scenes_lattice() {
        let scene = protocol::scene::paper_scene(38, 1.25, 0.1, 1, 10).unwrap();
        let paper = Lattice::from_scene(&scene);
        let bench = paper_channel();
        assert_eq!(bench.solid, paper.solid);
        assert_eq!(bench.solid.iter().filter(|&&s| s).count(), 40 * 15 * 50);
    }
}
