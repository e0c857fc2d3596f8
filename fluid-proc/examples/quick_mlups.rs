use fluid_proc::bench::*;
use fluid_proc::{FluidSolver, Lattice, Relaxation};
fn main() {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    println!("stream 1t {:?}", stream_bandwidth(&pool, 1 << 24, 3));
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    println!("stream 2t {:?}", stream_bandwidth(&pool, 1 << 24, 3));
    for (name, lattice) in [
        (
            "walls",
            Lattice::open_box(50, 15, 300, [false, false, true]),
        ),
        (
            "periodic-yz",
            Lattice::open_box(50, 15, 300, [false, true, true]),
        ),
        ("wide", Lattice::open_box(256, 15, 60, [false, true, true])),
    ] {
        for threads in [1, 2] {
            let mut s = FluidSolver::new(
                lattice.clone(),
                Relaxation::bgk(1.0),
                [0.0, 0.0, 2.22e-6],
                1.0,
                threads,
            )
            .unwrap();
            let l = lbm_mlups(&mut s, 100, 3);
            let c = copy_ceiling_mlups(&mut s, 100, 3);
            println!(
                "{name} threads {threads} {:?}: lbm {:.1?} copy {:.1?}",
                s.simd(),
                l,
                c
            );
        }
    }
}
