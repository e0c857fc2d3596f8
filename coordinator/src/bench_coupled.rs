//! `clogsim bench coupled`: time per step of the coupled paper channel (300×50×15, D/d = 2.25,
//! 38 capsules of 642 nodes = 24 396 nodes exchanged per step, Ca = 0.01, seed 1) with the
//! participants as separate processes (iceoryx2 IPC, shared memory) and as threads of one process
//! (iceoryx2 local services), alternated run by run in one invocation so that both see the same
//! machine; with the split fluid LBM / IBM / membrane / exchange of each.

use protocol::scene::paper_scene;
use serde::Serialize;

use crate::run::{RunError, RunOptions, TimeSplit, run_scene};

/// One mode's figures (medians over repeats, ms per step).
#[derive(Debug, Clone, Serialize)]
pub struct CoupledBenchRow {
    /// "processes" or "in-process".
    pub mode: &'static str,
    /// Median wall ms per step (steps after start-up).
    pub ms_per_step: f64,
    /// Smallest and largest over repeats.
    pub min_ms: f64,
    /// Largest.
    pub max_ms: f64,
    /// Fluid stream–collide ms per step (median run).
    pub lbm_ms: f64,
    /// IBM ms per step.
    pub ibm_ms: f64,
    /// Membrane ms per step.
    pub membrane_ms: f64,
    /// Wall minus the three above: exchange, wake-ups, coordination, output.
    pub exchange_ms: f64,
}

/// The benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct CoupledBench {
    /// Steps per run.
    pub steps: u64,
    /// Repeats per mode.
    pub repeats: usize,
    /// Threads per participant.
    pub threads: usize,
    /// Both modes.
    pub rows: Vec<CoupledBenchRow>,
    /// processes / in-process, medians.
    pub ratio: f64,
}

/// Runs the benchmark: `repeats` runs of `steps` steps per mode, alternating.
pub fn bench_coupled(steps: u64, repeats: usize, threads: usize) -> Result<CoupledBench, RunError> {
    let scene = paper_scene(38, 2.25, 0.01, 1, steps).map_err(|e| RunError::Missing {
        what: format!("the paper scene: {e}"),
    })?;
    let mut scene = scene;
    scene.run.status_interval = steps;
    scene.run.final_fields = false;
    scene.run.mesh_interval = 0;
    let dir = tempfile::tempdir().map_err(|e| RunError::Missing {
        what: format!("a temporary output directory: {e}"),
    })?;
    let mut runs: [Vec<(f64, TimeSplit)>; 2] = [Vec::new(), Vec::new()];
    for rep in 0..repeats {
        for (m, in_process) in [false, true].into_iter().enumerate() {
            let out_dir = dir.path().join(format!("{m}-{rep}"));
            let opts = RunOptions {
                out_dir,
                in_process,
                threads,
                quiet: true,
                run_on: false,
                ..RunOptions::default()
            };
            let s = run_scene(&scene, &opts)?;
            runs[m].push((s.wall_seconds * 1e3 / s.steps.max(1) as f64, s.split));
        }
    }
    let mut rows = Vec::new();
    for (m, mode) in ["processes", "in-process"].into_iter().enumerate() {
        let mut v = runs[m].clone();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        let (ms, split) = v[v.len() / 2];
        let k = 1e3 / steps as f64;
        let accounted = (split.lbm + split.ibm + split.membrane) * k;
        rows.push(CoupledBenchRow {
            mode,
            ms_per_step: ms,
            min_ms: v[0].0,
            max_ms: v[v.len() - 1].0,
            lbm_ms: split.lbm * k,
            ibm_ms: split.ibm * k,
            membrane_ms: split.membrane * k,
            exchange_ms: (ms - accounted).max(0.0),
        });
    }
    let ratio = rows[0].ms_per_step / rows[1].ms_per_step;
    Ok(CoupledBench {
        steps,
        repeats,
        // 0 means "all cores": record the number that was actually used.
        threads: if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        },
        rows,
        ratio,
    })
}

/// The benchmark as a table.
pub fn format_coupled_bench(b: &CoupledBench) -> String {
    let mut s = format!(
        "coupled paper channel 300×50×15, D/d = 2.25, 38 capsules (24 396 nodes exchanged per step), {} steps × {} repeats per mode, {} threads per participant\n",
        b.steps, b.repeats, b.threads
    );
    s.push_str(
        "mode         ms/step (median)  min–max        LBM    IBM    membrane  exchange+rest\n",
    );
    for r in &b.rows {
        s.push_str(&format!(
            "{:11}  {:16.2}  {:5.2}–{:5.2}  {:6.2} {:6.2} {:9.2} {:9.2}\n",
            r.mode,
            r.ms_per_step,
            r.min_ms,
            r.max_ms,
            r.lbm_ms,
            r.ibm_ms,
            r.membrane_ms,
            r.exchange_ms
        ));
    }
    s.push_str(&format!(
        "processes / in-process = {:.3} (target ≤ 1.03)\n",
        b.ratio
    ));
    s
}
