//! Physics tests of the lattice Boltzmann solver: conservation, forcing, walls, periodicity,
//! and exactness of TRT bounce-back for plane Poiseuille flow.
#![allow(clippy::needless_range_loop)] // index loops mirror the lattice formulas

use fluid_proc::collision::collide;
use fluid_proc::d3q19::{CS2, E, OPP, Q, W, equilibrium};
use fluid_proc::kernel::Simd;
use fluid_proc::lanes::Lanes;
use fluid_proc::{FluidSolver, Lattice, Relaxation};

fn channel_with_block() -> Lattice {
    let mut lattice = Lattice::open_box(12, 7, 16, [false, false, true]);
    for z in 6..10 {
        for y in 0..7 {
            for x in (0..4).chain(8..12) {
                let i = lattice.index(x, y, z);
                lattice.solid[i] = true;
            }
        }
    }
    lattice
}

/// Sets a non-uniform initial state: equilibrium with a smooth, deterministic density and
/// velocity pattern, so that every link of the lattice carries a distinct value.
fn perturb(solver: &mut FluidSolver) {
    let lattice = solver.lattice().clone();
    let n = solver.stride();
    let mut f = solver.populations();
    for z in 0..lattice.nz {
        for y in 0..lattice.ny {
            for x in 0..lattice.nx {
                let node = lattice.index(x, y, z);
                let s = (x as f64 * 0.7 + y as f64 * 1.3 + z as f64 * 0.4).sin();
                let c = (x as f64 * 0.3 - y as f64 * 0.9 + z as f64 * 1.1).cos();
                let feq = equilibrium(1.0 + 0.01 * s, [0.01 * c, -0.008 * s, 0.012 * s * c]);
                for i in 0..Q {
                    f[i * n + node] = feq[i];
                }
            }
        }
    }
    solver.set_populations(&f);
}

#[test]
fn a_lattice_at_rest_stays_at_rest() {
    let mut solver =
        FluidSolver::new(channel_with_block(), Relaxation::bgk(0.8), [0.0; 3], 1.0, 2).unwrap();
    let before = solver.populations();
    solver.advance_by(50);
    let after = solver.populations();
    let lattice = solver.lattice().clone();
    let n = solver.stride();
    for node in (0..lattice.len()).filter(|&k| !lattice.solid[k]) {
        for i in 0..Q {
            let (a, b) = (before[i * n + node], after[i * n + node]);
            assert!(
                (a - b).abs() < 1e-15,
                "node {node} population {i}: {a} → {b}"
            );
        }
    }
    assert!(solver.status().unwrap().max_speed < 1e-15);
}

#[test]
fn mass_is_conserved_exactly_with_walls_blocks_and_force() {
    for relax in [Relaxation::bgk(0.6), Relaxation::trt(1.4, 3.0 / 16.0)] {
        let mut solver =
            FluidSolver::new(channel_with_block(), relax, [1e-4, -2e-5, 3e-4], 1.0, 2).unwrap();
        perturb(&mut solver);
        let m0 = solver.mass();
        solver.advance_by(400);
        let m1 = solver.mass();
        assert!(((m1 - m0) / m0).abs() < 1e-13, "mass {m0} → {m1}");
        assert!(
            solver.status().unwrap().max_speed > 1e-3,
            "the flow must actually move"
        );
    }
}

/// In a fully periodic box each step adds exactly F per node to the momentum: after n steps the
/// post-collision momentum is n·F·N (Guo forcing, with the half-force velocity).
#[test]
fn guo_forcing_adds_exactly_the_force_per_step() {
    let lattice = Lattice::open_box(5, 4, 6, [true, true, true]);
    let nodes = lattice.len() as f64;
    let force = [2e-5, -1e-5, 3e-5];
    for relax in [Relaxation::bgk(0.9), Relaxation::trt(0.7, 0.25)] {
        let mut solver = FluidSolver::new(lattice.clone(), relax, force, 1.0, 1).unwrap();
        solver.advance_by(37);
        let j = solver.momentum();
        for a in 0..3 {
            let expect = 37.0 * force[a] * nodes;
            assert!(
                (j[a] - expect).abs() < 1e-12 * expect.abs(),
                "axis {a}: {} vs {expect}",
                j[a]
            );
        }
        // The velocity the kernel reports includes the half force: u = (n − ½)F/ρ.
        let u = solver.moments().uz[0];
        assert!((u - 36.5 * force[2]).abs() < 1e-12, "u_z = {u}");
    }
}

/// Plane Poiseuille flow between half-way bounce-back walls at y = −½ and y = H − ½:
/// u(y) = f/(2ν)(y + ½)(H − ½ − y). TRT with Λ = 3/16 reproduces it to round-off for any τ, and
/// so does BGK at τ = ½ + √3/4 (BGK is TRT with Λ = (τ − ½)²); BGK at τ = 1.6 does not.
#[test]
fn plane_poiseuille_is_exact_for_the_magic_parameter() {
    let h = 9;
    let f = 1e-5;
    let cases = [
        (Relaxation::trt(0.8, 3.0 / 16.0), 0.8, true),
        (Relaxation::trt(1.6, 3.0 / 16.0), 1.6, true),
        (
            Relaxation::bgk(0.5 + 3f64.sqrt() / 4.0),
            0.5 + 3f64.sqrt() / 4.0,
            true,
        ),
        (Relaxation::bgk(1.6), 1.6, false),
    ];
    for (relax, tau, exact) in cases {
        let lattice = Lattice::open_box(2, h, 2, [true, false, true]);
        let mut solver = FluidSolver::new(lattice, relax, [0.0, 0.0, f], 1.0, 1).unwrap();
        solver.advance_by(20_000);
        let nu = (tau - 0.5) / 3.0;
        let mut worst: f64 = 0.0;
        for y in 0..h {
            let yy = y as f64;
            let analytic = f / (2.0 * nu) * (yy + 0.5) * (h as f64 - 0.5 - yy);
            let node = solver.lattice().index(0, y, 0);
            worst = worst.max(((solver.moments().uz[node] - analytic) / analytic).abs());
        }
        if exact {
            assert!(worst < 1e-9, "τ = {tau}: relative error {worst}");
        } else {
            assert!(
                worst > 1e-3,
                "BGK τ = {tau} should show its wall-slip error, got {worst}"
            );
        }
    }
}

/// The state is invariant under a periodic shift: shifting the initial state by (dx, dy, dz)
/// through the periodic edges shifts the state at every later step by the same amount.
#[test]
fn periodic_edges_are_seamless() {
    let (nx, ny, nz) = (6, 5, 7);
    let lattice = Lattice::open_box(nx, ny, nz, [true, true, true]);
    let shift = [4usize, 3, 5];
    let mut a = FluidSolver::new(
        lattice.clone(),
        Relaxation::bgk(0.7),
        [1e-4, 0.0, 2e-4],
        1.0,
        1,
    )
    .unwrap();
    perturb(&mut a);
    let mut b = FluidSolver::new(
        lattice.clone(),
        Relaxation::bgk(0.7),
        [1e-4, 0.0, 2e-4],
        1.0,
        1,
    )
    .unwrap();
    let fa = a.populations();
    let n = a.stride();
    let shifted = |x: usize, y: usize, z: usize| {
        lattice.index(
            (x + shift[0]) % nx,
            (y + shift[1]) % ny,
            (z + shift[2]) % nz,
        )
    };
    {
        let mut fb = b.populations();
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    for i in 0..Q {
                        fb[i * n + shifted(x, y, z)] = fa[i * n + lattice.index(x, y, z)];
                    }
                }
            }
        }
        b.set_populations(&fb);
    }
    a.advance_by(25);
    b.advance_by(25);
    let (fa, fb) = (a.populations(), b.populations());
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                for i in 0..Q {
                    let va = fa[i * n + lattice.index(x, y, z)];
                    let vb = fb[i * n + shifted(x, y, z)];
                    assert!((va - vb).abs() < 1e-15, "({x},{y},{z}) population {i}");
                }
            }
        }
    }
}

/// No-slip: in a rectangular duct the profile matches the analytic series (which vanishes on the
/// half-way walls) and is symmetric; velocities at the first nodes are a fraction of the centre's.
#[test]
fn no_slip_on_the_walls_of_a_duct() {
    let (nx, ny) = (20, 10);
    let lattice = Lattice::open_box(nx, ny, 1, [false, false, true]);
    let force = 1e-6;
    let mut s = FluidSolver::new(
        lattice,
        Relaxation::trt(1.0, 3.0 / 16.0),
        [0.0, 0.0, force],
        1.0,
        1,
    )
    .unwrap();
    s.advance_by(8000);
    let duct = protocol::duct::Duct {
        half_x: nx as f64 / 2.0,
        half_y: ny as f64 / 2.0,
        force,
        viscosity: 1.0 / 6.0,
    };
    let u = |x: usize, y: usize| s.moments().uz[s.lattice().index(x, y, 0)];
    let (mut num, mut den) = (0.0, 0.0);
    for y in 0..ny {
        for x in 0..nx {
            let ua = duct.velocity(
                x as f64 + 0.5 - nx as f64 / 2.0,
                y as f64 + 0.5 - ny as f64 / 2.0,
            );
            num += (u(x, y) - ua).powi(2);
            den += ua * ua;
            assert!((u(x, y) - u(nx - 1 - x, ny - 1 - y)).abs() < 1e-12 * u(nx / 2, ny / 2));
        }
    }
    let error = (num / den).sqrt();
    assert!(error < 5e-3, "relative L2 error {error}");
    assert!(
        u(0, 0) < 0.1 * u(nx / 2, ny / 2),
        "corner node too fast: the wall does not hold"
    );
}

/// Every SIMD width and thread count gives bit-identical populations.
#[test]
fn simd_widths_and_threads_agree_bit_for_bit() {
    let mut reference: Option<Vec<f64>> = None;
    for (simd, threads) in [
        (Simd::Baseline, 1),
        (Simd::Avx2, 2),
        (Simd::Avx512, 2),
        (Simd::detect(), 1),
    ] {
        let mut s = FluidSolver::new(
            channel_with_block(),
            Relaxation::trt(0.9, 3.0 / 16.0),
            [1e-5, 0.0, 1e-4],
            1.0,
            threads,
        )
        .unwrap();
        s.set_simd(simd);
        perturb(&mut s);
        s.advance_by(30);
        match &reference {
            None => reference = Some(s.populations()),
            Some(r) => assert!(
                *r == s.populations(),
                "{:?} with {threads} threads differs",
                s.simd()
            ),
        }
    }
}

/// Each weight times ρ₀ is the rest state.
#[test]
fn initial_state_is_the_rest_equilibrium() {
    let s = FluidSolver::new(channel_with_block(), Relaxation::bgk(1.0), [0.0; 3], 1.0, 1).unwrap();
    let n = s.stride();
    let f = s.populations();
    for i in 0..Q {
        assert_eq!(f[i * n], W[i]);
    }
    assert_eq!(E[0], [0, 0, 0]);
}

// The lattice model itself: D3Q19 constants and the collision of one node.

#[test]
fn opposites_and_weights_are_consistent() {
    let wsum: f64 = W.iter().sum();
    assert!((wsum - 1.0).abs() < 1e-15);
    for i in 0..Q {
        assert_eq!(OPP[OPP[i]], i);
        for a in 0..3 {
            assert_eq!(E[OPP[i]][a], -E[i][a]);
        }
        assert_eq!(W[OPP[i]], W[i]);
        if i % 2 == 1 {
            assert_eq!(OPP[i], i + 1, "pairs must be (odd, odd + 1)");
        }
    }
    // Lattice isotropy: Σ wᵢ eᵢₐ eᵢᵦ = c_s² δₐᵦ.
    for a in 0..3 {
        for b in 0..3 {
            let s: f64 = (0..Q).map(|i| W[i] * (E[i][a] * E[i][b]) as f64).sum();
            let expect = if a == b { CS2 } else { 0.0 };
            assert!((s - expect).abs() < 1e-15);
        }
    }
}

/// Moments of the equilibrium: Σ f^eq = ρ, Σ f^eq e = ρu, Σ f^eq e e = ρ c_s² I + ρ u u.
#[test]
fn equilibrium_moments() {
    let rho = 1.037;
    let u = [0.031, -0.017, 0.052];
    let feq = equilibrium(rho, u);
    let m0: f64 = feq.iter().sum();
    assert!((m0 - rho).abs() < 1e-14);
    for a in 0..3 {
        let m1: f64 = (0..Q).map(|i| feq[i] * E[i][a] as f64).sum();
        assert!((m1 - rho * u[a]).abs() < 1e-14);
        for b in 0..3 {
            let m2: f64 = (0..Q).map(|i| feq[i] * (E[i][a] * E[i][b]) as f64).sum();
            let expect = rho * u[a] * u[b] + if a == b { rho * CS2 } else { 0.0 };
            assert!((m2 - expect).abs() < 1e-14, "Π_{a}{b}: {m2} vs {expect}");
        }
    }
}

fn sample_populations() -> [Lanes<1>; 19] {
    let feq = equilibrium(1.02, [0.03, -0.01, 0.02]);
    let mut f = [Lanes([0.0; 1]); 19];
    for i in 0..Q {
        // A non-equilibrium perturbation, deterministic.
        f[i].0[0] = feq[i] * (1.0 + 0.01 * ((i * 7 % 5) as f64 - 2.0));
    }
    f
}

/// Collision conserves mass; with force F it changes momentum by exactly F
/// (post-collision Σfe = ρu + F/2 with ρu = Σfe + F/2 before), for BGK and TRT.
#[test]
fn collision_conserves_mass_and_adds_the_force() {
    for r in [Relaxation::bgk(0.8), Relaxation::trt(1.3, 3.0 / 16.0)] {
        let mut f = sample_populations();
        let before = f;
        let force = [Lanes([1e-3]), Lanes([-2e-3]), Lanes([5e-4])];
        collide(&mut f, &force, r);
        let m0: f64 = (0..Q).map(|i| before[i].0[0]).sum();
        let m1: f64 = (0..Q).map(|i| f[i].0[0]).sum();
        assert!((m0 - m1).abs() < 1e-15);
        for a in 0..3 {
            let j0: f64 = (0..Q).map(|i| before[i].0[0] * E[i][a] as f64).sum();
            let j1: f64 = (0..Q).map(|i| f[i].0[0] * E[i][a] as f64).sum();
            assert!(
                (j1 - j0 - force[a].0[0]).abs() < 1e-15,
                "axis {a}: Δj = {}",
                j1 - j0
            );
        }
    }
}

/// BGK relaxes every population towards equilibrium by the factor 1 − 1/τ (no force),
/// matching the textbook formula fᵢ − (fᵢ − fᵢᵉᑫ)/τ evaluated independently.
#[test]
fn bgk_matches_the_textbook_formula() {
    let tau = 0.7;
    let mut f = sample_populations();
    let before = f;
    let rho: f64 = (0..Q).map(|i| before[i].0[0]).sum();
    let mut u = [0.0; 3];
    for a in 0..3 {
        u[a] = (0..Q).map(|i| before[i].0[0] * E[i][a] as f64).sum::<f64>() / rho;
    }
    let feq = equilibrium(rho, u);
    collide(&mut f, &[Lanes([0.0]); 3], Relaxation::bgk(tau));
    for i in 0..Q {
        let expect = before[i].0[0] - (before[i].0[0] - feq[i]) / tau;
        assert!((f[i].0[0] - expect).abs() < 1e-15, "population {i}");
    }
}

/// The Guo source with BGK equals wᵢ(1 − 1/(2τ))[(eᵢ − u)/c_s² + (eᵢ·u)eᵢ/c_s⁴]·F,
/// checked on an equilibrium state so that only the source remains.
#[test]
fn guo_source_matches_its_definition() {
    let tau = 0.9;
    let force = [2e-3, -1e-3, 3e-3];
    let rho = 1.0;
    let u = [0.02, 0.01, -0.03];
    // Populations whose moments with the half-force correction give exactly (ρ, u).
    let j = [
        rho * u[0] - 0.5 * force[0],
        rho * u[1] - 0.5 * force[1],
        rho * u[2] - 0.5 * force[2],
    ];
    let shifted = [j[0] / rho, j[1] / rho, j[2] / rho];
    let base = equilibrium(rho, shifted);
    let feq = equilibrium(rho, u);
    let mut f = [Lanes([0.0; 1]); 19];
    for i in 0..Q {
        f[i].0[0] = base[i];
    }
    let m = collide(
        &mut f,
        &[Lanes([force[0]]), Lanes([force[1]]), Lanes([force[2]])],
        Relaxation::bgk(tau),
    );
    for a in 0..3 {
        assert!((m.u[a][0] - u[a]).abs() < 1e-15);
    }
    for i in 0..Q {
        let e = [E[i][0] as f64, E[i][1] as f64, E[i][2] as f64];
        let eu = e[0] * u[0] + e[1] * u[1] + e[2] * u[2];
        let mut s = 0.0;
        for a in 0..3 {
            s += (3.0 * (e[a] - u[a]) + 9.0 * eu * e[a]) * force[a];
        }
        let expect = base[i] - (base[i] - feq[i]) / tau + W[i] * (1.0 - 0.5 / tau) * s;
        assert!((f[i].0[0] - expect).abs() < 1e-15, "population {i}");
    }
}
