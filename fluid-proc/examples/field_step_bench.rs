//! Time per step of the paper channel (300×50×15, D/d = 2.25) with the uniform body force only
//! (`advance_by`) and with body force + spread force field (`advance_with_field`, the coupled
//! step), side by side, 2 threads.
//!
//! Run: `cargo run --release -p fluid-proc --example field_step_bench`

use fluid_proc::FluidSolver;
use fluid_proc::force_field::ForceField;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let scene = protocol::scene::paper_scene(38, 2.25, 0.01, 1, 100)?;
    let mut solver = FluidSolver::from_scene(&scene, 2)?;
    let field = ForceField::zeros(solver.lattice().len());
    let steps = 100;
    for round in 0..3 {
        let t = Instant::now();
        solver.advance_by(steps);
        let plain = t.elapsed().as_secs_f64() / steps as f64;
        let t = Instant::now();
        for _ in 0..steps {
            solver.advance_with_field(&field);
        }
        let with = t.elapsed().as_secs_f64() / steps as f64;
        let t = Instant::now();
        for _ in 0..steps {
            solver.advance(true);
        }
        let single = t.elapsed().as_secs_f64() / steps as f64;
        println!(
            "round {round}: body force only {:.3} ms/step, one-step calls with moments {:.3} ms/step, with force field {:.3} ms/step",
            plain * 1e3,
            single * 1e3,
            with * 1e3
        );
    }
    Ok(())
}
