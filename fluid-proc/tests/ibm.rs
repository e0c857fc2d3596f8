//! Immersed-boundary kernel (SPEC.md §4): moments of the 4-point cosine kernel, force
//! conservation, exactness, adjointness, parallel determinism (SIMD and portable arithmetic),
//! empty stencils, clearing of the spread nodes and no allocation per step.

// Fixed 4-point stencils read clearest (and unroll) as indexed loops.
#![allow(clippy::needless_range_loop)]

use fluid_proc::ibm::{
    IbmGrid, IbmWeights, clear_spread, interpolate, interpolate_serial, spread, spread_serial,
};
use protocol::allocation_count::{CountingAllocator, watch_this_thread};
use std::f64::consts::PI;

/// Counts allocations; the no-allocation test reads those of the measured pool's workers
/// (`watch_this_thread`), not those of the test harness, which formats and reports other tests
/// meanwhile.
#[global_allocator]
static COUNTER: CountingAllocator = CountingAllocator::new();

/// xorshift64* in [0, 1).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.next()
    }
}

fn phi(r: f64) -> f64 {
    if r.abs() <= 2.0 {
        0.25 * (1.0 + (PI * r / 2.0).cos())
    } else {
        0.0
    }
}

/// First moment Σ (i − X) φ predicted for frac: −(frac − ½ − ½ sin a + ½ cos a).
fn first_moment(frac: f64) -> f64 {
    let a = PI * frac / 2.0;
    -(frac - 0.5 - 0.5 * a.sin() + 0.5 * a.cos())
}

const CHANNEL: IbmGrid = IbmGrid {
    nx: 20,
    ny: 12,
    nz: 40,
    periodic: [false, false, true],
};
const BOX: IbmGrid = IbmGrid {
    nx: 12,
    ny: 10,
    nz: 16,
    periodic: [true, true, true],
};

/// Markers with every stencil inside the walls (X ∈ [1, n − 2]) on non-periodic axes, anywhere
/// (including across the boundary) on periodic ones.
fn interior_markers(g: &IbmGrid, n: usize, rng: &mut Rng) -> Vec<[f64; 3]> {
    let d = [g.nx, g.ny, g.nz];
    (0..n)
        .map(|_| {
            let mut p = [0.0; 3];
            for k in 0..3 {
                p[k] = if g.periodic[k] {
                    rng.range(-0.5, d[k] as f64 - 0.5)
                } else {
                    rng.range(1.0, d[k] as f64 - 2.0)
                };
            }
            p
        })
        .collect()
}

fn random_vec3(n: usize, rng: &mut Rng) -> Vec<[f64; 3]> {
    (0..n)
        .map(|_| {
            [
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
                rng.range(-1.0, 1.0),
            ]
        })
        .collect()
}

fn random_field(n: usize, rng: &mut Rng) -> Vec<f64> {
    (0..n).map(|_| rng.range(-1.0, 1.0)).collect()
}

#[test]
fn weights_match_cosine_kernel_and_partition_of_unity() {
    let mut rng = Rng(0x1234_5678);
    let pos: Vec<[f64; 3]> = interior_markers(&BOX, 2000, &mut rng);
    let mut w = IbmWeights::new(pos.len());
    w.compute(&BOX, &pos);
    let mut worst_sum = 0.0f64;
    let mut worst_phi = 0.0f64;
    for m in 0..pos.len() {
        let (base, wts) = w.stencil(m, &pos).expect("marker in range");
        for k in 0..3 {
            let s: f64 = wts[k].iter().sum();
            worst_sum = worst_sum.max((s - 1.0).abs());
            for j in 0..4 {
                let r = pos[m][k] - (base[k] + j as i64) as f64;
                worst_phi = worst_phi.max((wts[k][j] - phi(r)).abs());
            }
        }
    }
    // Σφ = 1 holds identically (exact in real arithmetic): only round-off remains.
    assert!(worst_sum <= 4.0 * f64::EPSILON, "Σφ − 1 = {worst_sum:e}");
    // The one-sin-one-cos identity reproduces φ(r) to round-off.
    assert!(worst_phi <= 1e-15, "φ mismatch {worst_phi:e}");
}

#[test]
fn first_moment_is_not_zero_but_bounded() {
    // Σ (i − X) φ over the stencil, scanned over frac ∈ [0, 1).
    let g = IbmGrid {
        nx: 16,
        ny: 16,
        nz: 16,
        periodic: [false, false, false],
    };
    let n = 4001;
    let pos: Vec<[f64; 3]> = (0..n)
        .map(|i| {
            let f = i as f64 / n as f64;
            [6.0 + f, 7.0 + f, 8.0 + f]
        })
        .collect();
    let mut w = IbmWeights::new(n);
    w.compute(&g, &pos);
    let mut max_m = 0.0f64;
    let mut worst_pred = 0.0f64;
    for m in 0..n {
        let (base, wts) = w.stencil(m, &pos).expect("in range");
        for k in 0..3 {
            let mom: f64 = (0..4)
                .map(|j| ((base[k] + j as i64) as f64 - pos[m][k]) * wts[k][j])
                .sum();
            let frac = pos[m][k] - pos[m][k].floor();
            worst_pred = worst_pred.max((mom - first_moment(frac)).abs());
            max_m = max_m.max(mom.abs());
        }
    }
    assert!(
        worst_pred < 1e-13,
        "first moment formula off by {worst_pred:e}"
    );
    // The cosine kernel does NOT satisfy the first-moment condition: |m| ≈ 0.0211 at most.
    assert!(
        max_m > 0.021 && max_m < 0.0212,
        "max |first moment| = {max_m}"
    );
    assert!(first_moment(0.0).abs() < 1e-15 && first_moment(0.5).abs() < 1e-15);
}

fn total(f: &[f64]) -> f64 {
    f.iter().sum()
}

#[test]
fn spreading_conserves_force_away_from_walls_and_across_periodic_z() {
    let mut rng = Rng(42);
    for g in [CHANNEL, BOX] {
        let mut pos = interior_markers(&g, 3000, &mut rng);
        // Force markers onto the periodic z seam.
        for (i, p) in pos.iter_mut().take(500).enumerate() {
            p[2] = if i % 2 == 0 {
                rng.range(-0.5, 1.5)
            } else {
                rng.range(g.nz as f64 - 2.0, g.nz as f64 - 0.5)
            };
        }
        let forces = random_vec3(pos.len(), &mut rng);
        let mut w = IbmWeights::new(pos.len());
        w.compute(&g, &pos);
        let n = g.nodes();
        let (mut fx, mut fy, mut fz) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        spread(&g, &w, &forces, &mut fx, &mut fy, &mut fz);
        let got = [total(&fx), total(&fy), total(&fz)];
        for k in 0..3 {
            let want: f64 = forces.iter().map(|f| f[k]).sum();
            let scale: f64 = forces.iter().map(|f| f[k].abs()).sum();
            assert!(
                (got[k] - want).abs() <= 1e-12 * scale,
                "{g:?} axis {k}: {} vs {want}",
                got[k]
            );
        }
    }
}

#[test]
fn near_walls_the_dropped_weight_is_lost() {
    // Marker at x = 0.3 (between the wall at −½ and node 1): node −1 is dropped.
    let g = CHANNEL;
    let pos = vec![[0.3, 5.5, 7.0], [g.nx as f64 - 1.2, 0.1, 39.9]];
    let forces = vec![[1.0, 2.0, 3.0], [-1.0, 0.5, 2.0]];
    let mut w = IbmWeights::new(2);
    w.compute(&g, &pos);
    let n = g.nodes();
    let (mut fx, mut fy, mut fz) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    spread(&g, &w, &forces, &mut fx, &mut fy, &mut fz);
    let mut want = [0.0; 3];
    for m in 0..2 {
        let (_, wts) = w.stencil(m, &pos).expect("in range");
        let kept: f64 = wts.iter().map(|a| a.iter().sum::<f64>()).product();
        assert!(kept < 1.0 - 1e-3, "marker {m} should lose weight");
        for k in 0..3 {
            want[k] += kept * forces[m][k];
        }
    }
    let got = [total(&fx), total(&fy), total(&fz)];
    for k in 0..3 {
        assert!(
            (got[k] - want[k]).abs() < 1e-14,
            "{k}: {} vs {}",
            got[k],
            want[k]
        );
    }
}

fn node_coords(g: &IbmGrid, i: usize) -> [f64; 3] {
    [
        (i % g.nx) as f64,
        ((i / g.nx) % g.ny) as f64,
        (i / (g.nx * g.ny)) as f64,
    ]
}

#[test]
fn constant_field_is_interpolated_exactly() {
    let mut rng = Rng(7);
    for g in [CHANNEL, BOX] {
        let pos = interior_markers(&g, 2000, &mut rng);
        let mut w = IbmWeights::new(pos.len());
        w.compute(&g, &pos);
        let n = g.nodes();
        let (ux, uy, uz) = (vec![0.01; n], vec![-0.2; n], vec![3.0; n]);
        let mut out = vec![[0.0; 3]; pos.len()];
        interpolate(&g, &w, &ux, &uy, &uz, &mut out);
        for u in &out {
            assert!((u[0] - 0.01).abs() < 1e-17 * 4.0 + 1e-16);
            assert!((u[1] + 0.2).abs() < 1e-15);
            assert!((u[2] - 3.0).abs() < 4e-15);
        }
    }
}

#[test]
fn linear_field_error_is_the_first_moment() {
    // u = u₀ + G·x on a wall-bounded box (no wrap); markers with stencils inside.
    let g = IbmGrid {
        nx: 14,
        ny: 12,
        nz: 16,
        periodic: [false, false, false],
    };
    let gm = [[0.3, -0.1, 0.05], [0.02, 0.2, -0.4], [-0.15, 0.07, 0.11]];
    let u0 = [0.1, -0.2, 0.3];
    let n = g.nodes();
    let mut u = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    for i in 0..n {
        let x = node_coords(&g, i);
        for c in 0..3 {
            u[c][i] = u0[c] + gm[c][0] * x[0] + gm[c][1] * x[1] + gm[c][2] * x[2];
        }
    }
    let mut rng = Rng(99);
    let mut pos = interior_markers(&g, 2000, &mut rng);
    // Plus markers at frac ∈ {0, ½} where the first moment vanishes.
    pos.push([5.0, 6.5, 7.0]);
    pos.push([4.5, 4.0, 9.5]);
    let mut w = IbmWeights::new(pos.len());
    w.compute(&g, &pos);
    let mut out = vec![[0.0; 3]; pos.len()];
    interpolate(&g, &w, &u[0], &u[1], &u[2], &mut out);
    let mut max_err = 0.0f64;
    for (m, p) in pos.iter().enumerate() {
        let mom: Vec<f64> = p.iter().map(|x| first_moment(x - x.floor())).collect();
        for c in 0..3 {
            let exact = u0[c] + (0..3).map(|k| gm[c][k] * p[k]).sum::<f64>();
            let predicted = exact + (0..3).map(|k| gm[c][k] * mom[k]).sum::<f64>();
            assert!((out[m][c] - predicted).abs() < 1e-13, "marker {m}");
            max_err = max_err.max((out[m][c] - exact).abs());
            if m >= pos.len() - 2 {
                assert!((out[m][c] - exact).abs() < 1e-13, "frac 0/½ must be exact");
            }
        }
    }
    // error ≤ max_c Σ_k |G_ck| · max|m| (max|m| < 0.0212).
    let bound = gm
        .iter()
        .map(|row| row.iter().map(|g| g.abs()).sum::<f64>())
        .fold(0.0, f64::max)
        * 0.0212;
    assert!(
        max_err > 1e-3 && max_err < bound,
        "max error {max_err} (bound {bound})"
    );
}

#[test]
fn spread_and_interpolate_are_adjoint() {
    let mut rng = Rng(2024);
    for g in [CHANNEL, BOX] {
        // Markers anywhere, walls included (adjointness holds with dropped nodes too).
        let d = [g.nx as f64, g.ny as f64, g.nz as f64];
        let pos: Vec<[f64; 3]> = (0..3000)
            .map(|_| {
                [
                    rng.range(-0.5, d[0] - 0.5),
                    rng.range(-0.5, d[1] - 0.5),
                    rng.range(-0.5, d[2] - 0.5),
                ]
            })
            .collect();
        let forces = random_vec3(pos.len(), &mut rng);
        let n = g.nodes();
        let u = [
            random_field(n, &mut rng),
            random_field(n, &mut rng),
            random_field(n, &mut rng),
        ];
        let mut w = IbmWeights::new(pos.len());
        w.compute(&g, &pos);
        let (mut fx, mut fy, mut fz) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        spread(&g, &w, &forces, &mut fx, &mut fy, &mut fz);
        let mut out = vec![[0.0; 3]; pos.len()];
        interpolate(&g, &w, &u[0], &u[1], &u[2], &mut out);
        let lhs: f64 = (0..n)
            .map(|i| fx[i] * u[0][i] + fy[i] * u[1][i] + fz[i] * u[2][i])
            .sum();
        let rhs: f64 = forces
            .iter()
            .zip(&out)
            .map(|(f, v)| f[0] * v[0] + f[1] * v[1] + f[2] * v[2])
            .sum();
        let scale: f64 = forces
            .iter()
            .map(|f| f[0].abs() + f[1].abs() + f[2].abs())
            .sum();
        assert!((lhs - rhs).abs() <= 1e-12 * scale, "{lhs} vs {rhs}");
    }
}

/// Naive reference: markers in input order, direct cosine kernel.
fn naive_spread(g: &IbmGrid, pos: &[[f64; 3]], forces: &[[f64; 3]], f: &mut [Vec<f64>; 3]) {
    let d = [g.nx as i64, g.ny as i64, g.nz as i64];
    for (p, fm) in pos.iter().zip(forces) {
        let b: Vec<i64> = p.iter().map(|x| x.floor() as i64 - 1).collect();
        for a in 0..4 {
            for bb in 0..4 {
                for c in 0..4 {
                    let idx = [b[0] + c, b[1] + bb, b[2] + a];
                    let mut ok = true;
                    let mut wi = [0usize; 3];
                    let mut wt = 1.0;
                    for k in 0..3 {
                        wt *= phi(p[k] - idx[k] as f64);
                        if g.periodic[k] {
                            wi[k] = idx[k].rem_euclid(d[k]) as usize;
                        } else if idx[k] < 0 || idx[k] >= d[k] {
                            ok = false;
                        } else {
                            wi[k] = idx[k] as usize;
                        }
                    }
                    if ok {
                        let i = (wi[2] * g.ny + wi[1]) * g.nx + wi[0];
                        for k in 0..3 {
                            f[k][i] += wt * fm[k];
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn parallel_equals_serial_bit_for_bit_for_any_thread_count() {
    let mut rng = Rng(5);
    for (g, simd) in [(CHANNEL, true), (BOX, true), (CHANNEL, false), (BOX, false)] {
        let d = [g.nx as f64, g.ny as f64, g.nz as f64];
        let pos: Vec<[f64; 3]> = (0..5000)
            .map(|_| {
                [
                    rng.range(-0.5, d[0] - 0.5),
                    rng.range(-0.5, d[1] - 0.5),
                    rng.range(-0.5, d[2] - 0.5),
                ]
            })
            .collect();
        let forces = random_vec3(pos.len(), &mut rng);
        let n = g.nodes();
        let u = [
            random_field(n, &mut rng),
            random_field(n, &mut rng),
            random_field(n, &mut rng),
        ];
        let mut w = IbmWeights::new(pos.len());
        w.set_simd(simd);
        w.compute(&g, &pos);
        assert!(w.chunks() >= 2, "{g:?}: spreading should be parallel");
        let mut fs = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        {
            let [a, b, c] = &mut fs;
            spread_serial(&g, &w, &forces, a, b, c);
        }
        let mut us = vec![[0.0; 3]; pos.len()];
        interpolate_serial(&g, &w, &u[0], &u[1], &u[2], &mut us);

        // Against the naive kernel (different summation order): 1e-14 relative.
        let mut fnaive = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
        naive_spread(&g, &pos, &forces, &mut fnaive);
        for k in 0..3 {
            for i in 0..n {
                assert!((fs[k][i] - fnaive[k][i]).abs() <= 1e-13, "naive {k} {i}");
            }
        }

        for threads in [1, 2, 3, 4] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            pool.install(|| {
                let mut wp = IbmWeights::new(pos.len());
                wp.set_simd(simd);
                wp.compute(&g, &pos);
                let mut fp = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
                {
                    let [a, b, c] = &mut fp;
                    spread(&g, &wp, &forces, a, b, c);
                }
                let mut up = vec![[0.0; 3]; pos.len()];
                interpolate(&g, &wp, &u[0], &u[1], &u[2], &mut up);
                for k in 0..3 {
                    for i in 0..n {
                        assert_eq!(fp[k][i].to_bits(), fs[k][i].to_bits(), "{threads} threads");
                    }
                }
                for m in 0..pos.len() {
                    for k in 0..3 {
                        assert_eq!(up[m][k].to_bits(), us[m][k].to_bits());
                    }
                }
            });
        }
    }
}

#[test]
fn small_periodic_z_falls_back_to_serial_and_stays_correct() {
    let g = IbmGrid {
        nx: 6,
        ny: 6,
        nz: 5,
        periodic: [true, true, true],
    };
    let mut rng = Rng(11);
    let pos = interior_markers(&g, 300, &mut rng);
    let forces = random_vec3(pos.len(), &mut rng);
    let n = g.nodes();
    let mut w = IbmWeights::new(pos.len());
    w.compute(&g, &pos);
    let mut f = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    {
        let [a, b, c] = &mut f;
        spread(&g, &w, &forces, a, b, c);
    }
    let mut fnaive = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    naive_spread(&g, &pos, &forces, &mut fnaive);
    for k in 0..3 {
        for i in 0..n {
            assert!((f[k][i] - fnaive[k][i]).abs() <= 1e-13);
        }
    }
}

#[test]
fn steady_state_step_does_not_allocate() {
    let g = CHANNEL;
    let mut rng = Rng(3);
    let pos = interior_markers(&g, 4000, &mut rng);
    let forces = random_vec3(pos.len(), &mut rng);
    let n = g.nodes();
    let u = [vec![0.1; n], vec![0.0; n], vec![0.2; n]];
    let mut f = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    let mut out = vec![[0.0; 3]; pos.len()];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .expect("pool");
    // Every worker thread has started (a starting worker allocates its job queue once) and
    // counts its allocations from now on.
    pool.broadcast(|_| watch_this_thread());
    pool.install(|| {
        let mut w = IbmWeights::new(pos.len());
        let step = |w: &mut IbmWeights, f: &mut [Vec<f64>; 3], out: &mut [[f64; 3]]| {
            w.compute(&g, &pos);
            let [a, b, c] = f;
            spread(&g, w, &forces, a, b, c);
            interpolate(&g, w, &u[0], &u[1], &u[2], out);
        };
        step(&mut w, &mut f, &mut out); // sizes the slab table
        let before = COUNTER.watched();
        for _ in 0..20 {
            step(&mut w, &mut f, &mut out);
        }
        let after = COUNTER.watched();
        assert_eq!(after - before, 0, "allocations during steady-state steps");
    });
}

/// Markers in a few planes only, at the periodic seam and at the walls (uneven chunks), a
/// clustered capsule-like shell and markers on shared base nodes (spreading groups): parallel
/// equals serial bit for bit, and both match the naive kernel.
#[test]
fn uneven_and_clustered_markers_stay_deterministic() {
    let g = IbmGrid {
        nx: 30,
        ny: 14,
        nz: 120,
        periodic: [false, false, true],
    };
    let mut rng = Rng(77);
    let mut pos = Vec::new();
    // A thin sheet of markers in planes 118 … 121 (across the seam) …
    for _ in 0..1500 {
        pos.push([
            rng.range(-0.5, 29.5),
            rng.range(-0.5, 13.5),
            rng.range(117.5, 121.5),
        ]);
    }
    // … a dense shell (radius 4) like one capsule …
    let golden = PI * (3.0 - 5f64.sqrt());
    for i in 0..2000 {
        let y = 1.0 - 2.0 * (i as f64 + 0.5) / 2000.0;
        let r = (1.0 - y * y).sqrt();
        let t = golden * i as f64;
        pos.push([
            15.0 + 4.0 * r * t.cos(),
            7.0 + 4.0 * y,
            50.0 + 4.0 * r * t.sin(),
        ]);
    }
    // … and many markers sharing a few base nodes.
    for i in 0..600 {
        let c = (i % 5) as f64;
        pos.push([
            3.0 + c + rng.range(0.0, 0.999),
            5.25,
            80.5 + rng.range(0.0, 0.5),
        ]);
    }
    let forces = random_vec3(pos.len(), &mut rng);
    let n = g.nodes();
    let u = [
        random_field(n, &mut rng),
        random_field(n, &mut rng),
        random_field(n, &mut rng),
    ];
    let mut w = IbmWeights::new(pos.len());
    w.compute(&g, &pos);
    assert!(
        w.chunks() >= 2 && w.chunks() % 2 == 0,
        "{} chunks",
        w.chunks()
    );
    let mut fs = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    {
        let [a, b, c] = &mut fs;
        spread_serial(&g, &w, &forces, a, b, c);
    }
    let mut fnaive = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
    naive_spread(&g, &pos, &forces, &mut fnaive);
    for k in 0..3 {
        for i in 0..n {
            assert!((fs[k][i] - fnaive[k][i]).abs() <= 1e-12, "naive {k} {i}");
        }
    }
    let mut us = vec![[0.0; 3]; pos.len()];
    interpolate_serial(&g, &w, &u[0], &u[1], &u[2], &mut us);
    for threads in [2, 3] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("pool");
        pool.install(|| {
            let mut wp = IbmWeights::new(pos.len());
            wp.compute(&g, &pos);
            let mut fp = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            {
                let [a, b, c] = &mut fp;
                spread(&g, &wp, &forces, a, b, c);
            }
            for k in 0..3 {
                for i in 0..n {
                    assert_eq!(fp[k][i].to_bits(), fs[k][i].to_bits(), "{threads} threads");
                }
            }
            let mut up = vec![[0.0; 3]; pos.len()];
            interpolate(&g, &wp, &u[0], &u[1], &u[2], &mut up);
            for m in 0..pos.len() {
                for k in 0..3 {
                    assert_eq!(up[m][k].to_bits(), us[m][k].to_bits());
                }
            }
        });
    }
}

#[test]
fn simd_and_portable_arithmetic_agree_to_round_off() {
    let mut rng = Rng(8);
    for g in [CHANNEL, BOX] {
        let d = [g.nx as f64, g.ny as f64, g.nz as f64];
        let pos: Vec<[f64; 3]> = (0..3000)
            .map(|_| {
                [
                    rng.range(-0.5, d[0] - 0.5),
                    rng.range(-0.5, d[1] - 0.5),
                    rng.range(-0.5, d[2] - 0.5),
                ]
            })
            .collect();
        let forces = random_vec3(pos.len(), &mut rng);
        let n = g.nodes();
        let u = [
            random_field(n, &mut rng),
            random_field(n, &mut rng),
            random_field(n, &mut rng),
        ];
        let mut results = Vec::new();
        for simd in [true, false] {
            let mut w = IbmWeights::new(pos.len());
            w.set_simd(simd);
            assert!(!w.simd() || simd);
            w.compute(&g, &pos);
            let mut f = [vec![0.0; n], vec![0.0; n], vec![0.0; n]];
            {
                let [a, b, c] = &mut f;
                spread(&g, &w, &forces, a, b, c);
            }
            let mut out = vec![[0.0; 3]; pos.len()];
            interpolate(&g, &w, &u[0], &u[1], &u[2], &mut out);
            results.push((f, out));
        }
        let (f1, u1) = &results[0];
        let (f2, u2) = &results[1];
        for k in 0..3 {
            for i in 0..n {
                assert!((f1[k][i] - f2[k][i]).abs() <= 1e-13, "force {k} {i}");
            }
        }
        for m in 0..pos.len() {
            for k in 0..3 {
                assert!((u1[m][k] - u2[m][k]).abs() <= 1e-13, "velocity {m} {k}");
            }
        }
    }
}

#[test]
fn empty_stencils_neither_spread_nor_receive() {
    let g = CHANNEL;
    let n = g.nodes();
    // A non-finite coordinate, markers entirely beyond a wall (all four x or y stencil nodes
    // outside), one far away, and one ordinary marker.
    let pos = vec![
        [f64::NAN, 5.0, 5.0],
        [3.0, f64::INFINITY, 5.0],
        [-2.5, 5.0, 5.0],
        [g.nx as f64 + 1.5, 5.0, 5.0],
        [4.0, -4.0, 5.0],
        [1e30, 5.0, 5.0],
        [5.3, 6.1, 7.2],
    ];
    let forces = vec![[1.0, 2.0, 3.0]; pos.len()];
    let mut w = IbmWeights::new(pos.len());
    w.compute(&g, &pos);
    let (mut fx, mut fy, mut fz) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    spread(&g, &w, &forces, &mut fx, &mut fy, &mut fz);
    let got = [total(&fx), total(&fy), total(&fz)];
    for k in 0..3 {
        assert!(
            (got[k] - forces[6][k]).abs() < 1e-14,
            "only the last marker spreads"
        );
    }
    let u = [vec![1.0; n], vec![2.0; n], vec![3.0; n]];
    let mut out = vec![[9.0; 3]; pos.len()];
    interpolate(&g, &w, &u[0], &u[1], &u[2], &mut out);
    for m in 0..6 {
        assert_eq!(out[m], [0.0; 3], "marker {m}");
    }
    for k in 0..3 {
        assert!((out[6][k] - (k + 1) as f64).abs() < 1e-14);
    }
    clear_spread(&g, &w, &mut fx, &mut fy, &mut fz);
    assert!([&fx, &fy, &fz].iter().all(|f| f.iter().all(|&v| v == 0.0)));
}

/// Markers anywhere (walls, periodic seams, beyond walls), on regular lattices and on ones
/// with an axis of < 4 nodes.
fn clear_cases(rng: &mut Rng) -> Vec<(IbmGrid, Vec<[f64; 3]>)> {
    let grids = [
        CHANNEL,
        BOX,
        IbmGrid {
            nx: 6,
            ny: 6,
            nz: 5,
            periodic: [true, true, true],
        },
        IbmGrid {
            nx: 3,
            ny: 7,
            nz: 9,
            periodic: [false, true, false],
        },
        IbmGrid {
            nx: 70,
            ny: 5,
            nz: 12,
            periodic: [true, false, false],
        },
    ];
    grids
        .iter()
        .map(|g| {
            let d = [g.nx as f64, g.ny as f64, g.nz as f64];
            let pos = (0..1500)
                .map(|_| {
                    [
                        rng.range(-2.0, d[0] + 1.0),
                        rng.range(-2.0, d[1] + 1.0),
                        rng.range(-2.0, d[2] + 1.0),
                    ]
                })
                .collect();
            (*g, pos)
        })
        .collect()
}

#[test]
fn clear_spread_makes_spread_arrays_zero_again() {
    let mut rng = Rng(31);
    for (g, pos) in clear_cases(&mut rng) {
        let forces = random_vec3(pos.len(), &mut rng);
        let n = g.nodes();
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("pool");
            pool.install(|| {
                let mut w = IbmWeights::new(pos.len());
                let (mut fx, mut fy, mut fz) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
                // Two steps with different positions: each clear undoes its own spread.
                for shift in [0.0, 0.37] {
                    let p: Vec<[f64; 3]> = pos
                        .iter()
                        .map(|p| [p[0] + shift, p[1], p[2] - shift])
                        .collect();
                    w.compute(&g, &p);
                    spread(&g, &w, &forces, &mut fx, &mut fy, &mut fz);
                    assert!(fx.iter().any(|&v| v != 0.0));
                    clear_spread(&g, &w, &mut fx, &mut fy, &mut fz);
                    for f in [&fx, &fy, &fz] {
                        assert!(
                            f.iter().all(|&v| v.to_bits() == 0),
                            "{g:?}, {threads} threads: not all +0.0"
                        );
                    }
                }
            });
        }
    }
}

#[test]
fn clear_spread_leaves_nodes_away_from_the_markers_alone() {
    let mut rng = Rng(32);
    for (g, pos) in clear_cases(&mut rng) {
        // Fewer markers, so that most nodes are away from all of them.
        let pos = &pos[..40];
        let forces = random_vec3(pos.len(), &mut rng);
        let n = g.nodes();
        let d = [g.nx as i64, g.ny as i64, g.nz as i64];
        // Per node: in some marker's weighted stencil (must be cleared), or farther than 3
        // nodes beyond every marker's stencil along some axis (must be kept).
        let mut in_stencil = vec![false; n];
        let mut near = vec![false; n];
        for p in pos {
            let b: Vec<i64> = p.iter().map(|x| x.floor() as i64 - 1).collect();
            for dz in -3..7 {
                for dy in -3..7 {
                    for dx in -3..7 {
                        let idx = [b[0] + dx, b[1] + dy, b[2] + dz];
                        let mut wi = [0usize; 3];
                        let mut ok = true;
                        let mut wt = 1.0;
                        for k in 0..3 {
                            wt *= phi(p[k] - idx[k] as f64);
                            if g.periodic[k] {
                                wi[k] = idx[k].rem_euclid(d[k]) as usize;
                            } else if idx[k] < 0 || idx[k] >= d[k] {
                                ok = false;
                            } else {
                                wi[k] = idx[k] as usize;
                            }
                        }
                        if ok {
                            let i = (wi[2] * g.ny + wi[1]) * g.nx + wi[0];
                            near[i] = true;
                            if wt > 0.0 {
                                in_stencil[i] = true;
                            }
                        }
                    }
                }
            }
        }
        let mut w = IbmWeights::new(pos.len());
        w.compute(&g, pos);
        let mut f = [vec![5.0; n], vec![-6.0; n], vec![7.0; n]];
        {
            let [a, b, c] = &mut f;
            spread(&g, &w, &forces, a, b, c);
            clear_spread(&g, &w, a, b, c);
        }
        let sentinel = [5.0, -6.0, 7.0];
        for i in 0..n {
            for k in 0..3 {
                if in_stencil[i] {
                    assert_eq!(f[k][i], 0.0, "{g:?}: stencil node {i} not cleared");
                } else if !near[i] {
                    assert_eq!(f[k][i], sentinel[k], "{g:?}: node {i} far away changed");
                }
            }
        }
    }
}
