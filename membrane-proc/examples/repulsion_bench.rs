//! Times the repulsion alone (cell lists, capsule pairs, walls; with `friction` as the first
//! argument also the contact friction at μ = 0.5) for the paper's 38 capsules, one thread, as
//! `clogsim bench membrane` places and deforms them. Prints ms per call, the contact counts and a
//! checksum of the forces, so that a refactoring can be checked for the same result and, under
//! `valgrind --tool=callgrind`, for the same instruction counts.
//!
//! ```sh
//! cargo run --release -p membrane-proc --example repulsion_bench [-- friction] [-- CALLS]
//! ```
use std::time::Instant;

use membrane_proc::CapsuleSet;
use nalgebra::Vector3;

fn main() -> anyhow::Result<()> {
    let mut friction = None;
    let mut calls = 200usize;
    for arg in std::env::args().skip(1) {
        match arg.as_str() {
            "friction" => friction = Some(0.5),
            n => {
                calls = n.parse().map_err(|e| {
                    anyhow::anyhow!("argument {n:?}: not `friction` or a call count ({e})")
                })?
            }
        }
    }
    let mut scene = protocol::scene::paper_scene(38, 2.25, 0.01, 1, 1)?;
    if let (Some(mu), Some(c)) = (friction, scene.capsules.as_mut()) {
        c.friction = Some(protocol::scene::Friction::with_coefficient(mu));
    }
    let mut set = CapsuleSet::from_scene(&scene, 1)?;
    set.stretch([0.93, 1.0, 1.1], 0.025, 7);
    set.forces.fill(Vector3::zeros());
    let (stats, friction_stats) = set.add_repulsion_forces()?;
    let checksum: f64 = set.forces.iter().map(|f| f.x + 2.0 * f.y + 3.0 * f.z).sum();
    let magnitude: f64 = set.forces.iter().map(|f| f.norm()).sum();
    let t = Instant::now();
    for _ in 0..calls {
        set.add_repulsion_forces()?;
    }
    let ms = t.elapsed().as_secs_f64() * 1e3 / calls as f64;
    println!(
        "repulsion{}: {ms:.4} ms per call ({calls} calls); pairs {}, wall contacts {}, clamped {}; \
         first call Σ(fx + 2fy + 3fz) = {checksum:.12e}, Σ|f| = {magnitude:.12e}; friction {friction_stats:?}",
        friction
            .map(|m| format!(" + friction μ = {m}"))
            .unwrap_or_default(),
        stats.pairs,
        stats.wall_contacts,
        stats.clamped
    );
    Ok(())
}
