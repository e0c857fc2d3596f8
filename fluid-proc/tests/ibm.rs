//! Immersed-boundary kernel (SPEC.md §4): moments of the 4-point cosine kernel, force
//! conservation, exactness, adjointness, parallel determinism and no allocation per step.

// Fixed 4-point stencils read clearest (and unroll) as indexed loops.
#![allow(clippy::needless_range_loop)]

use fluid_proc::ibm::{
    IbmGrid, IbmWeights, interpolate, interpolate_serial, spread, spread_serial,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::f64::consts::PI;
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Tests run one at a time so the allocation count sees only the test that watches it.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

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
    let _serial = serial();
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
    let _serial = serial();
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
    let _serial = serial();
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
    let _serial = serial();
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
    let _serial = serial();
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
    let _serial = serial();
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
    let _serial = serial();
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
    let _serial = serial();
    let mut rng = Rng(5);
    for g in [CHANNEL, BOX] {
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
        w.compute(&g, &pos);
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
    let _serial = serial();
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
    let _serial = serial();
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
    pool.install(|| {
        let mut w = IbmWeights::new(pos.len());
        let step = |w: &mut IbmWeights, f: &mut [Vec<f64>; 3], out: &mut [[f64; 3]]| {
            w.compute(&g, &pos);
            let [a, b, c] = f;
            spread(&g, w, &forces, a, b, c);
            interpolate(&g, w, &u[0], &u[1], &u[2], out);
        };
        step(&mut w, &mut f, &mut out); // sizes the slab table
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for _ in 0..20 {
            step(&mut w, &mut f, &mut out);
        }
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(after - before, 0, "allocations during steady-state steps");
    });
}
