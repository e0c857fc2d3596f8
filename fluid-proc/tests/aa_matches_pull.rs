//! The AA kernel (one array streamed in place, two alternating step kinds) against the textbook
//! two-array pull step written out node by node here: fᵢ(x) ← fᵢ*(x − eᵢ), or the half-way
//! bounce-back f_ī*(x) + 6 wᵢ ρ₀ (eᵢ·u_w) where x − eᵢ is a wall or solid node, then the
//! collision. Both load the same values and collide them with the same function, so the
//! populations and moments must agree bit for bit after any number of steps — odd and even, on
//! every SIMD level and thread count, with walls, solid blocks, periodic x edges, moving walls and
//! a force field that changes every step.
#![allow(clippy::needless_range_loop)] // index loops mirror the lattice formulas

use fluid_proc::collision::collide;
use fluid_proc::d3q19::{E, OPP, Q, W, equilibrium};
use fluid_proc::force_field::ForceField;
use fluid_proc::kernel::Simd;
use fluid_proc::lanes::Lanes;
use fluid_proc::{FluidSolver, Lattice, Relaxation};

/// A pull-scheme reference: post-collision populations `f` (`i·n + node`, no padding) and the
/// moments of the last step.
struct Reference {
    lattice: Lattice,
    relax: Relaxation,
    body: [f64; 3],
    f: Vec<f64>,
    rho: Vec<f64>,
    u: [Vec<f64>; 3],
}

impl Reference {
    fn step(&mut self, field: Option<&ForceField>) {
        let l = &self.lattice;
        let n = l.len();
        let mut next = vec![0.0; Q * n];
        for z in 0..l.nz {
            for y in 0..l.ny {
                for x in 0..l.nx {
                    let node = l.index(x, y, z);
                    if l.solid[node] {
                        continue;
                    }
                    let mut f = [Lanes([0.0f64; 1]); Q];
                    for i in 0..Q {
                        f[i].0[0] = match l.neighbour(x, y, z, [-E[i][0], -E[i][1], -E[i][2]]) {
                            Some(from) => self.f[i * n + from],
                            None => self.f[OPP[i] * n + node] + wall_constant(l, y, i),
                        };
                    }
                    let mut force = self.body;
                    if let Some(ff) = field {
                        force[0] += ff.fx[node];
                        force[1] += ff.fy[node];
                        force[2] += ff.fz[node];
                    }
                    let force = force.map(Lanes::<1>::splat);
                    let m = collide(&mut f, &force, self.relax);
                    for i in 0..Q {
                        next[i * n + node] = f[i].0[0];
                    }
                    self.rho[node] = m.rho[0];
                    for a in 0..3 {
                        self.u[a][node] = m.u[a][0];
                    }
                }
            }
        }
        self.f = next;
    }
}

/// Ladd's constant 6 wᵢ ρ₀ (eᵢ·u_w) for link i bounced at a node of row y: u_w of the y wall the
/// link crosses (y − e_iy outside the lattice), 0 for any other wall.
fn wall_constant(l: &Lattice, y: usize, i: usize) -> f64 {
    let Some(w) = &l.moving_walls else {
        return 0.0;
    };
    if l.periodic[1] {
        return 0.0;
    }
    let sy = y as i64 - E[i][1] as i64;
    let u = if sy < 0 {
        w.y_min
    } else if sy >= l.ny as i64 {
        w.y_max
    } else {
        return 0.0;
    };
    6.0 * W[i] * w.rho0 * (E[i][0] as f64 * u[0] + E[i][1] as f64 * u[1] + E[i][2] as f64 * u[2])
}

/// 9 × 7 × 14 nodes: walls in y, a block with an opening across z = 5..9 (x = 0..3 and 6..9
/// solid), periodic in z and, with `periodic_x`, in x (so that the wrapping nodes are
/// exercised); with `moving`, the y walls slide.
fn lattice(periodic_x: bool, moving: bool) -> Lattice {
    let mut l = Lattice::open_box(9, 7, 14, [periodic_x, false, true]);
    for z in 5..9 {
        for y in 0..7 {
            for x in (0..3).chain(6..9) {
                let i = l.index(x, y, z);
                l.solid[i] = true;
            }
        }
    }
    if moving {
        l = l.with_moving_walls([0.0, 0.0, -0.01], [0.02, 0.0, 0.015], 1.0);
    }
    l
}

/// A deterministic non-equilibrium start: every population of every fluid node distinct.
fn initial(l: &Lattice, stride: usize) -> Vec<f64> {
    let mut f = vec![0.0; Q * stride];
    for node in 0..l.len() {
        let a = (node as f64 * 0.37).sin();
        let feq = equilibrium(1.0 + 0.02 * a, [0.01 * a, -0.007 * a, 0.013 * a]);
        for i in 0..Q {
            f[i * stride + node] = feq[i] * (1.0 + 0.003 * ((node * 19 + i) as f64 * 0.91).cos());
        }
    }
    f
}

/// The force field of step k (changes every step, like spread membrane forces).
fn field(l: &Lattice, k: usize) -> ForceField {
    let mut f = ForceField::zeros(l.len());
    for node in 0..l.len() {
        let p = node as f64 * 0.29 + k as f64 * 1.1;
        f.fx[node] = 3e-5 * p.sin();
        f.fy[node] = -2e-5 * (0.7 * p).cos();
        f.fz[node] = 4e-5 * (1.3 * p).sin();
    }
    f
}

fn check(periodic_x: bool, moving: bool, relax: Relaxation) {
    let body = [1e-5, -3e-6, 2e-4];
    let l = lattice(periodic_x, moving);
    let n = l.len();
    for (simd, threads) in [
        (Simd::Baseline, 1),
        (Simd::Avx2, 1),
        (Simd::Avx2, 3),
        (Simd::Avx512, 2),
    ] {
        if !simd.supported() {
            continue;
        }
        let mut s = FluidSolver::new(l.clone(), relax, body, 1.0, threads).unwrap();
        s.set_simd(simd);
        let stride = s.stride();
        let f0 = initial(&l, stride);
        s.set_populations(&f0);
        let mut r = Reference {
            lattice: l.clone(),
            relax,
            body,
            f: (0..Q * n).map(|k| f0[(k / n) * stride + k % n]).collect(),
            rho: vec![0.0; n],
            u: [vec![0.0; n], vec![0.0; n], vec![0.0; n]],
        };
        for k in 0..7 {
            // Alternate the solver's entry points: with a field, the plain step, a batch.
            match k % 3 {
                0 => {
                    let ff = field(&l, k);
                    s.advance_with_field(&ff);
                    r.step(Some(&ff));
                }
                1 => {
                    s.advance(true);
                    r.step(None);
                }
                _ => {
                    s.advance_by(2);
                    r.step(None);
                    r.step(None);
                }
            }
            let got = s.populations();
            let m = s.moments();
            for node in (0..n).filter(|&k| !l.solid[k]) {
                for i in 0..Q {
                    let (a, b) = (got[i * stride + node], r.f[i * n + node]);
                    assert!(
                        a.to_bits() == b.to_bits(),
                        "{simd:?}, {threads} threads, step {}: node {node} population {i}: AA {a:e}, pull {b:e}",
                        s.step()
                    );
                }
                let pairs = [
                    (m.rho[node], r.rho[node]),
                    (m.ux[node], r.u[0][node]),
                    (m.uy[node], r.u[1][node]),
                    (m.uz[node], r.u[2][node]),
                ];
                for (a, b) in pairs {
                    assert!(a.to_bits() == b.to_bits(), "moments at node {node}");
                }
            }
        }
    }
}

#[test]
fn aa_steps_reproduce_the_pull_step_bit_for_bit() {
    check(false, false, Relaxation::bgk(0.8));
}

#[test]
fn aa_steps_reproduce_the_pull_step_with_periodic_x_edges() {
    check(true, false, Relaxation::trt(0.9, 3.0 / 16.0));
}

#[test]
fn aa_steps_reproduce_the_pull_step_with_moving_walls() {
    check(false, true, Relaxation::bgk(0.7));
    check(true, true, Relaxation::trt(0.75, 3.0 / 16.0));
}

/// Setting the populations and reading them back is the identity, whichever kind of step comes
/// next (the checkpoint relies on it).
#[test]
fn populations_read_back_what_was_set() {
    let l = lattice(true, true);
    let mut s = FluidSolver::new(l.clone(), Relaxation::bgk(0.8), [0.0; 3], 1.0, 1).unwrap();
    let stride = s.stride();
    let mut f0 = initial(&l, stride);
    for (node, solid) in l.solid.iter().enumerate() {
        if *solid {
            for i in 0..Q {
                f0[i * stride + node] = 0.0;
            }
        }
    }
    s.set_populations(&f0);
    assert!(s.populations() == f0);
    s.advance(false);
    let after_one = s.populations();
    s.set_populations(&after_one);
    assert!(s.populations() == after_one);
}
