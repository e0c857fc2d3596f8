//! Quick side-by-side MLUPS of the LBM step and the copy ceiling on the paper channel.
use fluid_proc::bench::*;
use fluid_proc::{FluidSolver, Lattice, Relaxation};
fn main() {
    let mut lattice = Lattice::open_box(50, 15, 300, [false, false, true]);
    for z in 100..150 {
        for y in 0..15 {
            for x in (0..20).chain(30..50) {
                let i = lattice.index(x, y, z);
                lattice.solid[i] = true;
            }
        }
    }
    for threads in [1, 2] {
        let mut s = FluidSolver::new(
            lattice.clone(),
            Relaxation::bgk(1.0),
            [0.0, 0.0, 2.22e-6],
            1.0,
            threads,
        )
        .unwrap();
        let mut l = vec![];
        let mut c = vec![];
        for _ in 0..5 {
            l.extend(lbm_mlups(&mut s, 100, 1));
            c.extend(copy_ceiling_mlups(&mut s, 100, 1));
        }
        let (lm, _) = median_spread(&l);
        let (cm, _) = median_spread(&c);
        println!(
            "threads {threads}: lbm {lm:.1} copy {cm:.1} ratio {:.2}  lbm {:.1?} copy {:.1?}",
            lm / cm,
            l,
            c
        );
    }
}
