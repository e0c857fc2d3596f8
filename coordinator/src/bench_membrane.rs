//! `clogsim bench membrane`: time for all membrane forces of the paper's 38 capsules (48 640
//! triangles, 24 396 nodes) — strain (neo-Hookean), volume, bending and repulsion — on 1 and all
//! threads, with ns per triangle. The capsules are placed as in the paper scene (D/d = 2.25,
//! Ca = 0.01, seed 1) and deformed (×0.93 in x, ×1.1 in z, 2.5 % wobble) so that every term,
//! repulsion included, does work.

use std::time::Instant;

use fluid_proc::bench::median_spread;
use membrane_proc::{CapsuleError, CapsuleSet};
use protocol::scene::paper_scene;
use serde::Serialize;

/// One thread count.
#[derive(Debug, Clone, Serialize)]
pub struct MembraneBenchRow {
    /// Threads.
    pub threads: usize,
    /// Median ms for strain + volume + bending of all capsules.
    pub internal_ms: f64,
    /// Median ms for the repulsion (cell lists, capsule pairs and walls).
    pub repulsion_ms: f64,
    /// internal + repulsion.
    pub total_ms: f64,
    /// Half the spread of the total over repeats, ms.
    pub total_spread_ms: f64,
    /// total / triangles, ns.
    pub ns_per_triangle: f64,
    /// Repulsion pairs closer than δ₀.
    pub pairs: usize,
    /// Node–wall contacts closer than δ₀.
    pub wall_contacts: usize,
}

/// The benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct MembraneBench {
    /// Capsules.
    pub capsules: usize,
    /// Triangles in all.
    pub triangles: usize,
    /// Nodes in all.
    pub nodes: usize,
    /// Contact friction μ (None: the paper's frictionless contacts).
    pub friction: Option<f64>,
    /// Rows per thread count.
    pub rows: Vec<MembraneBenchRow>,
}

/// Errors of the membrane benchmark.
#[derive(Debug, thiserror::Error)]
pub enum MembraneBenchError {
    /// The built-in scene is invalid (a bug).
    #[error(transparent)]
    Scene(#[from] protocol::scene::SceneError),
    /// The capsule set failed.
    #[error(transparent)]
    Capsules(#[from] CapsuleError),
}

/// Runs `repeats` timed batches of 10 evaluations per thread count; with `friction` = Some(μ)
/// the capsules have contact friction of coefficient μ (default stiffness), whose pass is timed
/// with the repulsion (the springs stay loaded at fixed positions: the cost of the lookups and
/// forces, not of contacts forming).
pub fn bench_membrane(
    repeats: usize,
    all_threads: usize,
    friction: Option<f64>,
) -> Result<MembraneBench, MembraneBenchError> {
    let mut scene = paper_scene(38, 2.25, 0.01, 1, 1)?;
    if let (Some(coefficient), Some(c)) = (friction, scene.capsules.as_mut()) {
        c.friction = Some(protocol::scene::Friction::with_coefficient(coefficient));
    }
    let counts: Vec<usize> = if all_threads > 1 {
        vec![1, all_threads]
    } else {
        vec![1]
    };
    let mut rows = Vec::new();
    let mut sizes = (0, 0, 0);
    for &threads in &counts {
        let mut set = CapsuleSet::from_scene(&scene, threads)?;
        set.stretch([0.93, 1.0, 1.1], 0.025, 7);
        sizes = (
            set.count(),
            set.count() * set.reference.triangles.len(),
            set.positions.len(),
        );
        let row = set.in_pool(|s| -> Result<MembraneBenchRow, CapsuleError> {
            let stats = s.compute_forces()?.repulsion;
            let (mut internal, mut repulsion, mut total) = (Vec::new(), Vec::new(), Vec::new());
            for _ in 0..repeats {
                let t = Instant::now();
                for _ in 0..10 {
                    s.compute_internal_forces();
                }
                let a = t.elapsed().as_secs_f64() * 100.0; // ms per evaluation
                let t = Instant::now();
                for _ in 0..10 {
                    s.add_repulsion_forces()?;
                }
                let b = t.elapsed().as_secs_f64() * 100.0;
                internal.push(a);
                repulsion.push(b);
                total.push(a + b);
            }
            let (t, ts) = median_spread(&total);
            Ok(MembraneBenchRow {
                threads,
                internal_ms: median_spread(&internal).0,
                repulsion_ms: median_spread(&repulsion).0,
                total_ms: t,
                total_spread_ms: ts,
                ns_per_triangle: t * 1e6 / sizes.1 as f64,
                pairs: stats.pairs,
                wall_contacts: stats.wall_contacts,
            })
        })?;
        rows.push(row);
    }
    Ok(MembraneBench {
        capsules: sizes.0,
        triangles: sizes.1,
        nodes: sizes.2,
        friction,
        rows,
    })
}

/// The benchmark as text.
pub fn format_membrane_bench(b: &MembraneBench) -> String {
    let mut out = format!(
        "membrane forces of {} capsules ({} triangles, {} nodes): neo-Hookean strain + volume + bending, then repulsion{}\n",
        b.capsules,
        b.triangles,
        b.nodes,
        b.friction
            .map(|mu| format!(" with contact friction μ = {mu}"))
            .unwrap_or_default()
    );
    out.push_str("  threads  strain+volume+bending  repulsion   total            ns/triangle  pairs  wall contacts\n");
    for r in &b.rows {
        out.push_str(&format!(
            "  {:>7}  {:>17.3} ms  {:>6.3} ms  {:>6.3} ± {:.3} ms  {:>11.1}  {:>5}  {:>13}\n",
            r.threads,
            r.internal_ms,
            r.repulsion_ms,
            r.total_ms,
            r.total_spread_ms,
            r.ns_per_triangle,
            r.pairs,
            r.wall_contacts
        ));
    }
    out
}
