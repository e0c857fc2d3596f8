//! Moving y walls: half-way bounce-back with Ladd's wall-velocity correction
//! fⱼ(x) = f*_ī(x) + 6 wⱼ ρ₀ (eⱼ·u_w) (see `fluid_proc::lattice::WallMotion`).
//!
//! Walls sit at y = −½ and y = ny − ½. Plane Couette flow between walls moving at u_a (y = −½)
//! and u_b (y = ny − ½) has the linear steady profile u(y) = u_a + (u_b − u_a)(y + ½)/ny, which
//! bounce-back reproduces to round-off for BGK at any τ and for TRT at any Λ (the non-equilibrium
//! part of a linear profile is uniform, so the half-way wall is exact). All quantities in lattice
//! units (Δx = Δt = 1).
#![allow(clippy::needless_range_loop)] // index loops mirror the lattice formulas

use fluid_proc::d3q19::{Q, equilibrium};
use fluid_proc::kernel::Simd;
use fluid_proc::plan::{NO_CORRECTION, Plan};
use fluid_proc::{FluidSolver, Lattice, Relaxation};

/// Wall speed U (lattice units).
const U: f64 = 0.01;

/// The exact plane Couette profile at node row y of ny: u(−½) = `lower`, u(ny − ½) = `upper`.
fn couette(y: usize, ny: usize, lower: f64, upper: f64) -> f64 {
    lower + (upper - lower) * (y as f64 + 0.5) / ny as f64
}

/// Runs batches of `batch` steps until no velocity component changes by more than `tol` over a
/// batch (steady state), at most `max_steps` steps (the profile checks then tell what is wrong).
fn run_to_steady(solver: &mut FluidSolver, batch: u64, tol: f64, max_steps: u64) {
    let mut previous: Option<[Vec<f64>; 3]> = None;
    while solver.step() < max_steps {
        solver.advance_by(batch);
        let m = solver.moments();
        let now = [m.ux.clone(), m.uy.clone(), m.uz.clone()];
        if let Some(p) = &previous {
            let change = (0..3)
                .flat_map(|a| p[a].iter().zip(&now[a]).map(|(x, y)| (x - y).abs()))
                .fold(0.0, f64::max);
            if change < tol {
                return;
            }
        }
        previous = Some(now);
    }
}

/// Largest |u_a(node) − expected(y)| over all fluid nodes, per axis a.
fn worst_deviation(solver: &FluidSolver, expected: impl Fn(usize, usize) -> f64) -> f64 {
    let l = solver.lattice();
    let m = solver.moments();
    let mut worst: f64 = 0.0;
    for z in 0..l.nz {
        for y in 0..l.ny {
            for x in 0..l.nx {
                let node = l.index(x, y, z);
                let u = [m.ux[node], m.uy[node], m.uz[node]];
                for a in 0..3 {
                    worst = worst.max((u[a] - expected(a, y)).abs());
                }
            }
        }
    }
    worst
}

/// Relaxations under test: BGK at τ = 1, 0.7, 1.6 and TRT at two magic parameters.
fn relaxations() -> Vec<(&'static str, Relaxation, f64)> {
    vec![
        ("BGK τ=1", Relaxation::bgk(1.0), 1.0),
        ("BGK τ=0.7", Relaxation::bgk(0.7), 0.7),
        ("BGK τ=1.6", Relaxation::bgk(1.6), 1.6),
        ("TRT τ=0.8 Λ=3/16", Relaxation::trt(0.8, 3.0 / 16.0), 0.8),
        ("TRT τ=1.3 Λ=1/12", Relaxation::trt(1.3, 1.0 / 12.0), 1.3),
    ]
}

/// A periodic-x, periodic-z slab of 10 × 16 × 4 nodes with moving y walls. nx = 10 gives an
/// interior run of 8 nodes (vector path) and wrapping nodes at x = 0 and x = 9 (scalar path).
fn slab(y_min: [f64; 3], y_max: [f64; 3]) -> Lattice {
    Lattice::open_box(10, 16, 4, [true, false, true]).with_moving_walls(y_min, y_max, 1.0)
}

/// Round-off budget of the mass per step, relative: the collision conserves Σfᵢ only to
/// rounding (≈ 1e-17 per node update), which accumulates over a transient as ~1e-16 per step
/// on these small lattices whether the walls move or not.
const MASS_ROUND_OFF_PER_STEP: f64 = 2e-16;

/// Walls at −U and +U along z: the profile is U(2y + 1 − ny)/ny to ~1e-10 relative, u_x = u_y = 0,
/// ρ = ρ₀ and the mass stays within round-off.
#[test]
fn plane_couette_along_z_is_exact() {
    for (name, relax, _) in relaxations() {
        let lattice = slab([0.0, 0.0, -U], [0.0, 0.0, U]);
        let ny = lattice.ny;
        let mut s = FluidSolver::new(lattice, relax, [0.0; 3], 1.0, 2).unwrap();
        let m0 = s.mass();
        run_to_steady(&mut s, 1000, 1e-16, 200_000);
        let worst = worst_deviation(&s, |a, y| if a == 2 { couette(y, ny, -U, U) } else { 0.0 });
        assert!(worst < 1e-10 * U, "{name}: |u − u_Couette| up to {worst:e}");
        // The discrete profile is exactly U(2y + 1 − ny)/ny: −U·15/16 at y = 0.
        let first = s.moments().uz[s.lattice().index(3, 0, 1)];
        assert!(
            (first + U * 15.0 / 16.0).abs() < 1e-10 * U,
            "{name}: u_z(0) = {first}"
        );
        let rho_error = s
            .moments()
            .rho
            .iter()
            .map(|r| (r - 1.0).abs())
            .fold(0.0, f64::max);
        assert!(rho_error < 1e-12, "{name}: |ρ − ρ₀| up to {rho_error:e}");
        let m1 = s.mass();
        let budget = MASS_ROUND_OFF_PER_STEP * s.step() as f64;
        assert!(
            ((m1 - m0) / m0).abs() < budget,
            "{name}: mass {m0} → {m1} in {} steps",
            s.step()
        );
    }
}

/// The same with the walls sliding along x (x periodic): u_x(y) linear, u_y = u_z = 0.
#[test]
fn plane_couette_along_x_is_exact() {
    for (name, relax, _) in relaxations() {
        let lattice = slab([-U, 0.0, 0.0], [U, 0.0, 0.0]);
        let ny = lattice.ny;
        let mut s = FluidSolver::new(lattice, relax, [0.0; 3], 1.0, 1).unwrap();
        run_to_steady(&mut s, 1000, 1e-16, 200_000);
        let worst = worst_deviation(&s, |a, y| if a == 0 { couette(y, ny, -U, U) } else { 0.0 });
        assert!(worst < 1e-10 * U, "{name}: |u − u_Couette| up to {worst:e}");
    }
}

/// One wall at rest (y = −½), the other moving at +U along z, with ρ₀ = 1.3: u_z = U(y + ½)/ny,
/// whatever the density (the correction scales with ρ₀, the momentum with ρ).
#[test]
fn one_wall_moving_one_at_rest() {
    for (name, relax, _) in relaxations() {
        let rho0 = 1.3;
        let lattice = Lattice::open_box(10, 16, 4, [true, false, true]).with_moving_walls(
            [0.0; 3],
            [0.0, 0.0, U],
            rho0,
        );
        let ny = lattice.ny;
        let mut s = FluidSolver::new(lattice, relax, [0.0; 3], rho0, 2).unwrap();
        run_to_steady(&mut s, 1000, 1e-16, 200_000);
        let worst = worst_deviation(&s, |a, y| if a == 2 { couette(y, ny, 0.0, U) } else { 0.0 });
        assert!(worst < 1e-10 * U, "{name}: |u − u_Couette| up to {worst:e}");
    }
}

/// Walls moving obliquely (both x and z components, different per wall): the two components
/// superpose, each linear.
#[test]
fn oblique_wall_motion_superposes() {
    let (ax, az, bx, bz) = (0.004, -0.007, -0.006, 0.005);
    let lattice = slab([ax, 0.0, az], [bx, 0.0, bz]);
    let ny = lattice.ny;
    let mut s = FluidSolver::new(lattice, Relaxation::bgk(0.9), [0.0; 3], 1.0, 2).unwrap();
    run_to_steady(&mut s, 1000, 1e-16, 200_000);
    let worst = worst_deviation(&s, |a, y| match a {
        0 => couette(y, ny, ax, bx),
        2 => couette(y, ny, az, bz),
        _ => 0.0,
    });
    assert!(worst < 1e-12, "|u − u_Couette| up to {worst:e}");
}

/// With periodic x the x-edge nodes (x = 0 and x = nx − 1) pull across the periodic edge and
/// take the scalar wrapping path; next to the moving walls they must get the same correction as
/// the interior. Mid-run (not steady) the flow is still x-invariant to round-off: the edge
/// columns equal the interior ones node for node. Lattices of nx = 1 (every node wraps), 2, 5
/// and 11 nodes.
#[test]
fn wrapping_nodes_get_the_wall_correction() {
    for nx in [1usize, 2, 5, 11] {
        let lattice = Lattice::open_box(nx, 12, 3, [true, false, true]).with_moving_walls(
            [0.3 * U, 0.0, -U],
            [-0.5 * U, 0.0, U],
            1.0,
        );
        let (ny, nz) = (lattice.ny, lattice.nz);
        let mut s = FluidSolver::new(lattice, Relaxation::bgk(0.8), [0.0; 3], 1.0, 2).unwrap();
        s.advance_by(60);
        let l = s.lattice();
        let m = s.moments();
        for z in 0..nz {
            for y in 0..ny {
                let mid = l.index(nx / 2, y, z);
                for x in [0, nx - 1] {
                    let edge = l.index(x, y, z);
                    for (name, f) in [("u_x", &m.ux), ("u_y", &m.uy), ("u_z", &m.uz)] {
                        assert!(
                            (f[edge] - f[mid]).abs() < 1e-15,
                            "nx = {nx}: {name} at x = {x} (y = {y}, z = {z}) is {} but {} at x = {}",
                            f[edge],
                            f[mid],
                            nx / 2
                        );
                    }
                }
            }
        }
        // After 60 steps the momentum has diffused a few nodes in: the first row moves.
        let first = m.uz[l.index(0, 0, 0)];
        assert!(first < -0.1 * U, "nx = {nx}: u_z(y = 0) = {first}");
    }
    // And at steady state the edge columns carry the exact Couette profile.
    let lattice = slab([0.0, 0.0, -U], [0.0, 0.0, U]);
    let (nx, ny) = (lattice.nx, lattice.ny);
    let mut s = FluidSolver::new(lattice, Relaxation::bgk(1.0), [0.0; 3], 1.0, 1).unwrap();
    run_to_steady(&mut s, 1000, 1e-16, 100_000);
    for y in 0..ny {
        for x in [0, 1, nx / 2, nx - 2, nx - 1] {
            let u = s.moments().uz[s.lattice().index(x, y, 2)];
            let expect = couette(y, ny, -U, U);
            assert!(
                (u - expect).abs() < 1e-10 * U,
                "u_z({x}, {y}) = {u} vs {expect}"
            );
        }
    }
}

/// A perturbed channel with x walls at rest, a solid block and y walls moving obliquely at up
/// to 0.064 lattice units: over 3 000 steps the mass drifts only by the round-off the same
/// channel shows with walls at rest, for BGK and TRT, with a body force on top. (That each
/// node's corrections sum to zero, corners included, is checked on the plan below.)
#[test]
fn mass_is_conserved_with_moving_walls_corners_and_blocks() {
    for relax in [Relaxation::bgk(0.6), Relaxation::trt(1.4, 3.0 / 16.0)] {
        let moving = mass_drift(relax, true);
        let rest = mass_drift(relax, false);
        for (k, (dm, dr)) in moving.iter().zip(&rest).enumerate() {
            let steps = 300.0 * (k + 1) as f64;
            assert!(
                dm.abs() < MASS_ROUND_OFF_PER_STEP * steps,
                "{relax:?}: relative mass change {dm:e} after {steps} steps"
            );
            assert!(
                (dm - dr).abs() < 2e-14,
                "{relax:?}: relative mass change {dm:e} with moving walls, {dr:e} at rest"
            );
        }
    }
}

/// The relative mass change after each of 10 batches of 300 steps in a perturbed 12 × 7 × 16
/// channel with a block, with the y walls moving obliquely or at rest.
fn mass_drift(relax: Relaxation, moving: bool) -> Vec<f64> {
    let (nx, ny, nz) = (12, 7, 16);
    let mut lattice = Lattice::open_box(nx, ny, nz, [false, false, true]);
    if moving {
        lattice = lattice.with_moving_walls([0.02, 0.0, -0.03], [-0.04, 0.0, 0.05], 1.0);
    }
    for z in 6..10 {
        for y in 0..ny {
            for x in (0..4).chain(8..12) {
                let i = lattice.index(x, y, z);
                lattice.solid[i] = true;
            }
        }
    }
    let mut s = FluidSolver::new(lattice.clone(), relax, [1e-4, -2e-5, 3e-4], 1.0, 2).unwrap();
    let n = s.stride();
    let mut f = s.populations();
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let node = lattice.index(x, y, z);
                let a = (x as f64 * 0.7 + y as f64 * 1.3 + z as f64 * 0.4).sin();
                let feq = equilibrium(1.0 + 0.01 * a, [0.01 * a, -0.008 * a, 0.012 * a]);
                for i in 0..Q {
                    f[i * n + node] = feq[i];
                }
            }
        }
    }
    s.set_populations(&f);
    let m0 = s.mass();
    let drift = (0..10)
        .map(|_| {
            s.advance_by(300);
            (s.mass() - m0) / m0
        })
        .collect();
    if moving {
        assert!(
            s.status().unwrap().max_speed > 1e-2,
            "the walls must drive the flow"
        );
    }
    drift
}

/// A rectangular duct (x walls at rest at x = −½ and nx − ½) between y walls sliding at ∓U
/// along z: the steady u_z solves Laplace's equation with u = ∓U on the y walls and 0 on the x
/// walls, u = U Σₖ (4/π)(−1)ᵏ/(2k+1) cos(λₖ ξ) sinh(λₖ η)/sinh(λₖ b), λₖ = (2k+1)π/(2a), with ξ, η
/// measured from the duct centre, half-widths a = nx/2, b = ny/2. Bounce-back holds the corner
/// discontinuity to first order there; the L2 error over the section is a fraction of a percent
/// and the profile is mirror-symmetric in x and antisymmetric in y to round-off.
#[test]
fn sheared_duct_matches_the_laplace_series() {
    let (nx, ny) = (24, 12);
    let lattice = Lattice::open_box(nx, ny, 1, [false, false, true]).with_moving_walls(
        [0.0, 0.0, -U],
        [0.0, 0.0, U],
        1.0,
    );
    let mut s =
        FluidSolver::new(lattice, Relaxation::trt(1.0, 3.0 / 16.0), [0.0; 3], 1.0, 2).unwrap();
    run_to_steady(&mut s, 1000, 1e-15, 200_000);
    let (a, b) = (nx as f64 / 2.0, ny as f64 / 2.0);
    let series = |xi: f64, eta: f64| {
        let mut u = 0.0;
        for k in 0..400 {
            let lambda = (2 * k + 1) as f64 * std::f64::consts::PI / (2.0 * a);
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            // sinh(λη)/sinh(λb) without overflow: e^{λ(η−b)}(1 − e^{−2λη})/(1 − e^{−2λb}).
            let ratio = if eta == 0.0 {
                0.0
            } else {
                let s = eta.signum();
                let e = eta.abs();
                s * (lambda * (e - b)).exp() * (1.0 - (-2.0 * lambda * e).exp())
                    / (1.0 - (-2.0 * lambda * b).exp())
            };
            u += 4.0 / std::f64::consts::PI * sign / (2 * k + 1) as f64
                * (lambda * xi).cos()
                * ratio;
        }
        U * u
    };
    let uz = |x: usize, y: usize| s.moments().uz[s.lattice().index(x, y, 0)];
    let (mut num, mut den) = (0.0, 0.0);
    for y in 0..ny {
        for x in 0..nx {
            let analytic = series(x as f64 + 0.5 - a, y as f64 + 0.5 - b);
            num += (uz(x, y) - analytic).powi(2);
            den += analytic * analytic;
            assert!(
                (uz(x, y) - uz(nx - 1 - x, y)).abs() < 1e-14,
                "x mirror at ({x}, {y})"
            );
            assert!(
                (uz(x, y) + uz(x, ny - 1 - y)).abs() < 1e-14,
                "y antisymmetry at ({x}, {y})"
            );
        }
    }
    let error = (num / den).sqrt();
    assert!(error < 5e-3, "relative L2 error {error}");
}

/// Moving walls at zero speed are walls at rest: the populations are bit for bit those of the
/// open box, and the plan holds no correction table (no extra work per run).
#[test]
fn walls_at_zero_speed_change_nothing() {
    let rest = Lattice::open_box(9, 6, 5, [false, false, true]);
    let still = rest.clone().with_moving_walls([0.0; 3], [0.0; 3], 1.0);
    let plan = Plan::new(&still);
    assert!(plan.wall_corrections.is_empty());
    assert!(plan.runs.iter().all(|r| r.correction == NO_CORRECTION));
    assert!(plan.rows.iter().all(|r| !r.corrected));
    let mut a = FluidSolver::new(rest, Relaxation::bgk(0.8), [0.0, 0.0, 1e-5], 1.0, 1).unwrap();
    let mut b = FluidSolver::new(still, Relaxation::bgk(0.8), [0.0, 0.0, 1e-5], 1.0, 1).unwrap();
    a.advance_by(50);
    b.advance_by(50);
    assert!(a.populations() == b.populations());
}

/// The plan: only runs of the first and last rows carry corrections (and only those rows are
/// flagged `corrected`, i.e. streamed by the kernel's correcting row loop); each table holds
/// 6 wⱼ ρ₀ (eⱼ·u_w) for the five links crossing that row's wall and 0 elsewhere — also at the
/// channel edges (x walls) and beside a solid block, where a diagonal link's source lies beyond
/// both the y wall and an x wall or block: the y wall's velocity is used — so that every node's
/// corrections sum to exactly zero (tangential motion adds no mass).
#[test]
fn the_plan_holds_the_ladd_constants() {
    use fluid_proc::d3q19::{E, W};
    let (ny, rho0) = (5, 1.2);
    let (lower, upper) = ([0.01, 0.0, -0.02], [-0.03, 0.0, 0.04]);
    let mut lattice =
        Lattice::open_box(7, ny, 3, [false, false, true]).with_moving_walls(lower, upper, rho0);
    for y in 0..ny {
        for x in 0..2 {
            let i = lattice.index(x, y, 1);
            lattice.solid[i] = true;
        }
    }
    let plan = Plan::new(&lattice);
    assert!(!plan.wall_corrections.is_empty());
    for row in &plan.rows {
        let y = row.row as usize % ny;
        assert_eq!(row.corrected, y == 0 || y == ny - 1, "row y = {y}");
        for run in &plan.runs[row.runs.start as usize..row.runs.end as usize] {
            if y != 0 && y != ny - 1 {
                assert_eq!(run.correction, NO_CORRECTION, "row y = {y}");
                continue;
            }
            let table = &plan.wall_corrections[run.correction as usize];
            let (u, ey) = if y == 0 { (lower, 1) } else { (upper, -1) };
            for j in 0..Q {
                let expect = if E[j][1] == ey {
                    let e_dot_u: f64 = (0..3).map(|a| E[j][a] as f64 * u[a]).sum();
                    6.0 * W[j] * rho0 * e_dot_u
                } else {
                    0.0
                };
                assert!((table[j] - expect).abs() < 1e-18, "y = {y}, j = {j}");
            }
            assert_eq!(table.iter().sum::<f64>(), 0.0, "y = {y}: {table:?}");
        }
    }
}

/// Every SIMD width and thread count gives bit-identical populations with moving walls.
#[test]
fn simd_widths_agree_with_moving_walls() {
    let lattice = Lattice::open_box(13, 6, 4, [true, false, true]).with_moving_walls(
        [0.01, 0.0, -0.02],
        [-0.01, 0.0, 0.02],
        1.0,
    );
    let mut reference: Option<Vec<f64>> = None;
    for (simd, threads) in [
        (Simd::Baseline, 1),
        (Simd::Avx2, 2),
        (Simd::Avx512, 2),
        (Simd::detect(), 1),
    ] {
        let mut s = FluidSolver::new(
            lattice.clone(),
            Relaxation::bgk(0.9),
            [0.0; 3],
            1.0,
            threads,
        )
        .unwrap();
        s.set_simd(simd);
        s.advance_by(40);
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

/// `Lattice::from_scene` takes the walls' velocities from `geometry.moving_walls` and ρ₀ from
/// `fluid.density`; a scene without them has none.
#[test]
fn scene_moving_walls_reach_the_lattice() {
    let text = "[geometry]\nlength = 4\nwidth = 6\nheight = 8\nperiodic = [\"x\", \"z\"]\n\
                [geometry.moving_walls]\ny_min = [0.0, 0.0, -0.01]\ny_max = [0.0, 0.0, 0.01]\n\
                [fluid]\ntau = 1.0\nbody_force = [0.0, 0.0, 0.0]\ndensity = 1.1\n\
                [run]\nsteps = 10\n";
    let scene = protocol::scene::parse_scene(text, "test", "shear", &[]).unwrap();
    let lattice = Lattice::from_scene(&scene);
    let walls = lattice.moving_walls.expect("moving walls");
    assert_eq!(walls.y_min, [0.0, 0.0, -0.01]);
    assert_eq!(walls.y_max, [0.0, 0.0, 0.01]);
    assert_eq!(walls.rho0, 1.1);
    assert_eq!(lattice.periodic, [true, false, true]);
    let plain = text.replace(
        "[geometry.moving_walls]\ny_min = [0.0, 0.0, -0.01]\ny_max = [0.0, 0.0, 0.01]\n",
        "",
    );
    let scene = protocol::scene::parse_scene(&plain, "test", "plain", &[]).unwrap();
    assert!(Lattice::from_scene(&scene).moving_walls.is_none());
}
