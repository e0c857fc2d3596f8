//! Immersed-boundary coupling kernel (SPEC.md §4): velocity interpolation to membrane markers
//! and spreading of marker forces to the lattice with the 4-point cosine kernel
//!
//! δ(r) = φ(Δx) φ(Δy) φ(Δz),  φ(r) = ¼ (1 + cos(π r / 2)) for |r| ≤ 2, else 0.
//!
//! Lattice units throughout (Δx = Δt = 1): positions X in lattice nodes, marker forces F in
//! lattice force units (ρ₀ Δx⁴/Δt²), force densities f per node (force per Δx³), velocities u
//! in Δx/Δt. Node (x, y, z) has the flat index (z·ny + y)·nx + x (x fastest); node i sits at the
//! coordinate i along its axis. Non-periodic axes have their walls half a node outside the
//! outermost nodes (at −½ and n − ½).
//!
//! # The one-sin-one-cos identity
//!
//! For a marker at X along one axis let i₀ = ⌊X⌋, frac = X − i₀ ∈ [0, 1) and the stencil nodes
//! i₀ − 1 … i₀ + 2 (the *base* node is i₀ − 1). Their distances r = X − i are frac + 1, frac,
//! frac − 1, frac − 2, all within [−2, 2]. With a = π·frac/2,
//! cos(π(frac+1)/2) = −sin a, cos(π frac/2) = cos a, cos(π(frac−1)/2) = sin a and
//! cos(π(frac−2)/2) = −cos a, so the four weights are
//!
//! φ = ¼ (1 − sin a), ¼ (1 + cos a), ¼ (1 + sin a), ¼ (1 − cos a).
//!
//! sin a and cos a come from one polynomial evaluation (no libm), four markers at a time.
//!
//! # Moments (what the kernel satisfies)
//!
//! * Partition of unity: Σ φ = 1 exactly (the sines and cosines cancel in pairs), so a constant
//!   velocity is interpolated exactly and spreading conserves total force away from walls.
//! * First moment: Σ (i − X) φ = −(frac − ½ − ½ sin a + ½ cos a), which is **not** zero: it
//!   vanishes only at frac ∈ {0, ½} and reaches ≈ ±0.0211 (at frac ≈ 0.213 and 0.787). A linear
//!   velocity u = u₀ + G·x is therefore interpolated with the error G·m, m the per-axis first
//!   moment (|m_k| ≤ 0.0211 Δx).
//!
//! # Walls
//!
//! Stencil nodes that fall outside a non-periodic axis (index < 0 or ≥ n) are **dropped**: they
//! receive no force and contribute no velocity. Spreading then loses the dropped fraction of the
//! force of markers closer than 1 node to the outermost node row (X < 1 or X > n − 2), so total
//! force is conserved only for markers whose stencils lie inside the lattice; interpolation near
//! a wall then treats the missing nodes as zero velocity. Dropping is the same for both
//! operations, so spreading and interpolation stay exact adjoints
//! (Σ_nodes f·u = Σ_markers F·U) everywhere. On an axis of n ≥ 4 nodes a stencil that sticks
//! out is stored shifted back inside, with weight 0 on the nodes it then covers beyond the
//! original stencil: every such marker still uses the 4-wide x-contiguous path below. A marker
//! with a non-finite coordinate, or with all four stencil nodes of a non-periodic axis outside
//! the lattice, has an empty stencil: it neither receives velocity (U = 0) nor spreads force.
//!
//! # Data layout and order
//!
//! [`IbmWeights::compute`] sorts the markers by the cell of their stencil base node (x₀, y₀, z₀)
//! into the order (z₀, y₀, x₀, marker index), which is unique, hence independent of how many
//! threads compute it: the sort keys are computed four markers at a time, a stable counting
//! sort by the base plane z₀ runs in parallel over fixed blocks of 4096 markers (per-block plane
//! counts, one serial prefix sum over nz + 1 planes × blocks), and then, per chunk of planes
//! (below), two stable counting sorts by x₀ and by the (z₀, y₀) row (the *bucket*) run in the
//! same parallel task that computes the chunk's stencils. Consecutive markers then touch the
//! same 16 (z, y) rows of 4 x-consecutive nodes (one bucket's rows, 3 arrays × 16 rows × nx f64
//! = 19 KB for nx = 50, stay in L1). For each marker the stencil is stored in that order: the 3 × 4
//! weights φ, the base node (x₀, y₀, z₀) (wrapped on periodic axes, shifted inside on walls)
//! and the marker's index, 112 bytes. Spreading and interpolation stream through this array;
//! on a lattice of ≥ 4 nodes per axis a marker whose x stencil does not wrap is processed as 16
//! rows of one unaligned 4-wide f64 vector each (the row offsets wrap along y and z), other
//! markers node by node. Spreading takes up to `GROUP` consecutive markers with the same base
//! node together: each of the 16 × 3 row vectors is loaded once, receives the markers' terms
//! in sorted order and is stored once (same result bit for bit as one marker at a time, with
//! ≈ 2.7× fewer loads and stores on the paper channel, where 24 396 markers share 9 004 base
//! cells). Interpolation forms Σ_z φ_z Σ_y φ_y u per x lane over the rows and then the dot
//! product with φ_x.
//!
//! # Parallel spreading
//!
//! The sorted markers are cut, at z-plane boundaries, into *chunks* of ≥ 3 base planes each and
//! about equal marker counts (a periodic z gets an even number of chunks). A marker with base
//! plane z₀ touches the planes z₀ … z₀ + 3, so chunks c and c + 2 never touch the same plane:
//! the even chunks are spread in parallel, then the odd ones. The cut depends only on the marker
//! positions and the grid, not on the thread count, so every node's sum is formed in the same
//! order (even chunk first, markers in sorted order) whatever the number of threads: [`spread`]
//! and [`spread_serial`] agree bit for bit. The same chunks are the parallel tasks of the
//! weights and of interpolation, where each marker's sum has a fixed order: bit-identical too.
//! No atomics.
//!
//! # Clearing
//!
//! With ≥ 4 nodes per axis, `compute` also records, for each (z, y) bucket, a bit mask of the x
//! nodes its markers' stencils cover. [`clear_spread`] dilates these masks over the 4 × 4
//! (z, y) rows of the stencils (per plane: an OR over the ≤ 4 base planes, then a sliding OR
//! over 4 rows) and zeroes exactly the stencil nodes (the nodes [`spread`] adds to), four
//! nodes per store where they are consecutive: on the paper channel 42 227 of the 225 000
//! nodes, in parallel over z planes.
//!
//! # Arithmetic
//!
//! On x86-64 with AVX2 and FMA (detected at run time) the kernels use 4-wide vectors and fused
//! multiply–adds; elsewhere, or after [`IbmWeights::set_simd`]`(false)`, the same code runs with
//! separate multiplies and adds. Both give the same results for any thread count; the two
//! differ from each other by round-off only.
//!
//! # Performance
//!
//! Paper channel (50 × 15 × 300 nodes, 24 396 markers of 38 capsules), 2 threads on the 2-core
//! AMD EPYC development machine (`examples/ibm_bench.rs`, medians): weights 13.2, spreading
//! 10.8, interpolation 9.4 ns per marker, 0.82 ms per step for the three (the previous version,
//! z-slabs in 4 colours with scalar 216-byte stencils: 55.7, 61.8 and 27.7 ns, 3.55 ms,
//! measured in the same runs); [`clear_spread`] 0.9 ns per marker (22 µs)
//! against 4.3 (105 µs) for `fill(0.0)` of the three arrays. 1 thread: 23.2, 22.8, 19.6 ns,
//! 1.62 ms. Figures and method in the example.
//!
//! # Files
//!
//! * `mod.rs` — the grid ([`IbmGrid`]), one marker's stored stencil, and the node walks and
//!   argument checks that spreading, interpolation and clearing share;
//! * `weights.rs` — [`IbmWeights`]: the per-step sort, the chunk partition, the buffers;
//! * `stencils.rs` — the sort keys, the per-chunk counting sorts and the stencil weights;
//! * `spreading.rs`, `interpolation.rs`, `clearing.rs` — [`spread`], [`interpolate`],
//!   [`clear_spread`];
//! * `simd.rs` — the four-lane arithmetic (portable or AVX2 + FMA) and the one-sin-one-cos
//!   polynomial.

// Fixed 4-point stencils read clearest (and unroll) as indexed loops.
#![allow(clippy::needless_range_loop)]

mod clearing;
mod interpolation;
mod simd;
mod spreading;
mod stencils;
mod weights;

pub use clearing::clear_spread;
pub use interpolation::{interpolate, interpolate_serial};
pub use spreading::{spread, spread_serial};
pub use weights::IbmWeights;

/// The lattice seen by the immersed-boundary kernel: nx = W, ny = H, nz = L nodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IbmGrid {
    /// Nodes along x (width W).
    pub nx: usize,
    /// Nodes along y (height H).
    pub ny: usize,
    /// Nodes along z (length L, the flow direction).
    pub nz: usize,
    /// Periodicity of x, y, z; non-periodic axes have walls half a node outside.
    pub periodic: [bool; 3],
}

impl IbmGrid {
    /// Number of lattice nodes nx·ny·nz.
    pub fn nodes(&self) -> usize {
        self.nx * self.ny * self.nz
    }
}

/// Grid numbers the kernels use.
#[derive(Clone, Copy, Debug)]
struct Geo {
    /// Nodes per axis (x, y, z).
    n: [usize; 3],
    periodic: [bool; 3],
    /// nx·ny: flat-index stride of one z plane.
    plane: usize,
    /// Every axis has ≥ 4 nodes: bases are inside the lattice (wrapped or shifted), rows wrap
    /// with one subtraction, and the fast path, the chunk partition and the masks apply.
    regular: bool,
    /// 64-bit words of one x mask (⌈nx/64⌉).
    words: usize,
    /// Per axis the range [lo, hi] of ⌊X⌋ for which the stencil needs no wrapping, shifting or
    /// dropping (base = ⌊X⌋ − 1 as it is); empty (lo > hi) on a non-periodic axis of < 4 nodes.
    plain: [[f64; 2]; 3],
}

impl Geo {
    fn new(g: &IbmGrid) -> Geo {
        let n = [g.nx, g.ny, g.nz];
        Geo {
            n,
            periodic: g.periodic,
            plane: g.nx * g.ny,
            regular: n.iter().all(|&k| k >= 4),
            words: g.nx.div_ceil(64),
            plain: std::array::from_fn(|k| {
                let last = if g.periodic[k] {
                    n[k] as f64 - 1.0
                } else {
                    n[k] as f64 - 4.0
                };
                [1.0, last + 1.0]
            }),
        }
    }

    /// Number of (z, y) buckets nz·ny.
    fn buckets(&self) -> usize {
        self.n[1] * self.n[2]
    }
}

/// One marker's stencil, stored in sorted order.
#[derive(Clone, Copy, Debug, Default)]
struct Stencil {
    /// Kernel weights φ (dimensionless) of the four nodes base … base + 3 along x, y, z;
    /// dropped nodes (outside a wall) have 0.
    w: [[f64; 4]; 3],
    /// Base node (x₀, y₀, z₀): wrapped into [0, n) on periodic axes, shifted into [0, n − 4]
    /// on non-periodic axes of ≥ 4 nodes, unwrapped (possibly negative) on shorter ones.
    base: [i32; 3],
    /// Index of the marker in the caller's arrays.
    marker: u32,
}

/// A raw pointer shared by parallel tasks that touch disjoint elements.
#[derive(Clone, Copy, Debug)]
struct SyncPtr<T>(*mut T);

impl<T> SyncPtr<T> {
    fn get(self) -> *mut T {
        self.0
    }
}

// SAFETY: every use documents why concurrent tasks access disjoint elements.
unsafe impl<T> Send for SyncPtr<T> {}
unsafe impl<T> Sync for SyncPtr<T> {}

/// Node of axis index `i` on an axis of `n` nodes: wrapped if periodic, `None` outside a wall.
#[inline]
fn axis_node(i: i64, n: usize, periodic: bool) -> Option<usize> {
    if periodic {
        Some(i.rem_euclid(n as i64) as usize)
    } else if (0..n as i64).contains(&i) {
        Some(i as usize)
    } else {
        None
    }
}

/// Calls `f(node, δ)` for every node of a stencil that lies in the lattice, in the order z, y, x
/// (the general path: wrapping x stencils and lattices with an axis of < 4 nodes).
#[inline]
fn for_each_node(st: &Stencil, g: &Geo, mut f: impl FnMut(usize, f64)) {
    let [nx, ny, nz] = g.n;
    for a in 0..4 {
        let Some(z) = axis_node(st.base[2] as i64 + a as i64, nz, g.periodic[2]) else {
            continue;
        };
        for b in 0..4 {
            let Some(y) = axis_node(st.base[1] as i64 + b as i64, ny, g.periodic[1]) else {
                continue;
            };
            let s = st.w[2][a] * st.w[1][b];
            for c in 0..4 {
                let Some(x) = axis_node(st.base[0] as i64 + c as i64, nx, g.periodic[0]) else {
                    continue;
                };
                f((z * ny + y) * nx + x, s * st.w[0][c]);
            }
        }
    }
}

/// Whether a stencil takes the fast path: regular grid and an x stencil that does not wrap.
#[inline(always)]
fn is_fast(st: &Stencil, g: &Geo) -> bool {
    g.regular && st.base[0] as usize + 3 < g.n[0]
}

/// Flat offsets of the 4 z planes and 4 y rows of a fast-path stencil (wrapped), and x₀.
#[inline(always)]
fn row_offsets(st: &Stencil, g: &Geo) -> ([usize; 4], [usize; 4]) {
    let [nx, ny, nz] = g.n;
    let (y0, z0) = (st.base[1] as usize, st.base[2] as usize);
    let mut oz = [0usize; 4];
    let mut oy = [0usize; 4];
    for j in 0..4 {
        let z = if z0 + j >= nz { z0 + j - nz } else { z0 + j };
        let y = if y0 + j >= ny { y0 + j - ny } else { y0 + j };
        oz[j] = z * g.plane + st.base[0] as usize;
        oy[j] = y * nx;
    }
    (oz, oy)
}

/// The three force-density arrays, written by the tasks of one colour at disjoint planes.
#[derive(Clone, Copy)]
struct Arrays {
    x: SyncPtr<f64>,
    y: SyncPtr<f64>,
    z: SyncPtr<f64>,
}

/// Checks the arguments of spreading and interpolation: weights of this grid, three node
/// arrays of nx·ny·nz entries (`what`: "force" or "velocity"), one marker value per marker.
fn check_args(grid: &IbmGrid, w: &IbmWeights, what: &str, nodes: [usize; 3], markers: usize) {
    assert_eq!(
        w.grid,
        Some(*grid),
        "weights were computed for another grid"
    );
    let n = grid.nodes();
    assert!(
        nodes.iter().all(|&len| len == n),
        "{what} arrays must have nx·ny·nz = {n} entries"
    );
    assert!(markers >= w.len, "one {what} value per marker");
}

fn arrays(fx: &mut [f64], fy: &mut [f64], fz: &mut [f64]) -> Arrays {
    Arrays {
        x: SyncPtr(fx.as_mut_ptr()),
        y: SyncPtr(fy.as_mut_ptr()),
        z: SyncPtr(fz.as_mut_ptr()),
    }
}
