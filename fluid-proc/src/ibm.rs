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

// Fixed 4-point stencils read clearest (and unroll) as indexed loops.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;
use std::ops::Range;

/// A chunk of the spreading partition has at least this many base planes: a marker touches its
/// base plane and the next 3, so chunks c and c + 2 (same colour) never share a plane.
const MIN_CHUNK_PLANES: usize = 3;

/// The partition aims at about this many markers per chunk (more chunks balance 2 threads
/// better; each chunk is one rayon task).
const MARKERS_PER_CHUNK: usize = 512;

/// At most this many chunks.
const MAX_CHUNKS: usize = 64;

/// Markers per block of the parallel sort-key pass (a fixed size, so the blocks do not depend
/// on the thread count).
const SORT_BLOCK: usize = 4096;

/// Spreading adds up to this many consecutive markers with the same base node row by row
/// before storing the row.
const GROUP: usize = 8;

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

/// Kernel weights of all markers for one step: for each marker, in sorted order, the base node
/// (x₀, y₀, z₀) of its 4×4×4 stencil and the 3×4 weights φ, plus the spreading partition and
/// the clearing masks. Allocated once for a capacity and reused every step.
#[derive(Clone, Debug)]
pub struct IbmWeights {
    grid: Option<IbmGrid>,
    len: usize,
    /// Markers with a non-empty stencil: sorted positions 0..valid (the rest are empty).
    valid: usize,
    /// Whether the AVX2 + FMA kernels are used.
    simd: bool,
    /// Sort keys of each marker (input order): base plane z₀ (nz if the stencil is empty),
    /// row y₀ and x₀, clamped into the lattice.
    keys: Vec<[u32; 3]>,
    /// Sort buffer (marker indices).
    scratch: Vec<u32>,
    /// Marker indices in sorted order: by z₀, y₀, x₀, index; the empty stencils last.
    order: Vec<u32>,
    /// Stencils in sorted order: `stencils[k]` belongs to marker `order[k]` (k < valid).
    stencils: Vec<Stencil>,
    /// Start of base plane z in sorted order (nz + 2 entries: [nz] = valid, [nz + 1] = len).
    plane_start: Vec<u32>,
    /// Per sort block the marker count, then the write cursor, of each plane (nz + 1 each).
    block_hist: Vec<u32>,
    /// Per chunk the counting-sort table of its x₀ pass (nx + 1 each).
    x_hist: Vec<u32>,
    /// Per chunk the counting-sort table of its (z₀, y₀) pass: chunk c with planes zs..ze uses
    /// zs·ny + c .. ze·ny + c + 1.
    row_hist: Vec<u32>,
    /// Chunk boundaries as z planes (chunk c has base planes chunk_plane[c] .. [c + 1]).
    chunk_plane: Vec<u32>,
    /// Per (z, y) bucket the x nodes covered by its markers' stencils, ⌈nx/64⌉ words each.
    masks: Vec<u64>,
}

impl IbmWeights {
    /// Weights storage for up to `capacity` markers (grows, allocating, only if a later
    /// [`compute`](Self::compute) gets more markers). Uses the AVX2 + FMA kernels where the CPU
    /// has them.
    pub fn new(capacity: usize) -> Self {
        Self {
            grid: None,
            len: 0,
            valid: 0,
            simd: simd_supported(),
            keys: Vec::with_capacity(capacity),
            scratch: Vec::with_capacity(capacity),
            order: Vec::with_capacity(capacity),
            stencils: Vec::with_capacity(capacity),
            plane_start: Vec::new(),
            block_hist: Vec::new(),
            x_hist: Vec::new(),
            row_hist: Vec::new(),
            chunk_plane: Vec::with_capacity(MAX_CHUNKS + 1),
            masks: Vec::new(),
        }
    }

    /// Number of markers of the last [`compute`](Self::compute).
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the last [`compute`](Self::compute) had no markers.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The grid of the last [`compute`](Self::compute), if any.
    pub fn grid(&self) -> Option<IbmGrid> {
        self.grid
    }

    /// Selects the AVX2 + FMA kernels (`true`, the default where the CPU has them; ignored
    /// where it does not) or the portable ones (`false`: separate multiplies and adds). Takes
    /// effect at the next [`compute`](Self::compute), [`spread`], [`interpolate`]; results of
    /// the two differ by round-off.
    pub fn set_simd(&mut self, enabled: bool) {
        self.simd = enabled && simd_supported();
    }

    /// Whether the AVX2 + FMA kernels are in use.
    pub fn simd(&self) -> bool {
        self.simd
    }

    /// Number of chunks of the spreading partition of the last [`compute`](Self::compute)
    /// (1: spreading is serial; 0: no marker has a stencil).
    pub fn chunks(&self) -> usize {
        self.chunk_plane.len().saturating_sub(1)
    }

    /// Base node (x₀, y₀, z₀) = (⌊X⌋ − 1, …) of marker `m`'s stencil, unwrapped (may be
    /// negative or ≥ n), and its 3×4 weights φ (dropped nodes as 0), recomputed from
    /// `positions[m]` with the scalar formula (the stored stencils are sorted, wrapped and,
    /// near walls, shifted); `None` if `m` is out of range or nothing was computed yet.
    pub fn stencil(&self, m: usize, positions: &[[f64; 3]]) -> Option<([i64; 3], [[f64; 4]; 3])> {
        if m >= self.len || m >= positions.len() {
            return None;
        }
        let g = self.grid?;
        let dims = [g.nx, g.ny, g.nz];
        let mut wts = [[0.0; 4]; 3];
        let mut base = [0i64; 3];
        for k in 0..3 {
            let p = positions[m][k];
            if !p.is_finite() || dims[k] == 0 {
                continue;
            }
            let (s, c) = sin_cos_quarter(p - floor_i64(p) as f64);
            wts[k] = [
                0.25 * (1.0 - s),
                0.25 * (1.0 + c),
                0.25 * (1.0 + s),
                0.25 * (1.0 - c),
            ];
            base[k] = floor_i64(p).saturating_sub(1);
            if !g.periodic[k] {
                for j in 0..4 {
                    let i = base[k].saturating_add(j as i64);
                    if !(0..dims[k] as i64).contains(&i) {
                        wts[k][j] = 0.0;
                    }
                }
            }
        }
        Some((base, wts))
    }

    /// Computes the stencils and weights for markers at `positions` (lattice units, node i at
    /// coordinate i): sorts the markers by the cell (z₀, y₀, x₀) of their stencil base, cuts
    /// them into the spreading chunks and computes the stencils (and, on lattices of ≥ 4 nodes
    /// per axis, the clearing masks) chunk by chunk in parallel, so that [`spread`],
    /// [`interpolate`] and [`clear_spread`] stream through them (module docs). Periodic axes wrap
    /// the position; on non-periodic axes nodes outside the lattice are dropped. A non-finite
    /// coordinate gives an empty stencil. Allocates nothing once the capacity and the sort and
    /// mask tables are large enough (the tables are sized on the first call for a grid).
    pub fn compute(&mut self, grid: &IbmGrid, positions: &[[f64; 3]]) {
        let n = positions.len();
        assert!(n < u32::MAX as usize, "too many markers");
        let g = Geo::new(grid);
        let [nx, ny, nz] = g.n;
        self.len = n;
        self.grid = Some(*grid);
        self.keys.resize(n, [0; 3]);
        self.order.resize(n, 0);
        self.scratch.resize(n, 0);
        self.stencils.resize(n, Stencil::default());
        let blocks = n.div_ceil(SORT_BLOCK);
        let planes = nz + 1; // base planes and "empty"
        grow(&mut self.block_hist, blocks * planes);
        grow(&mut self.plane_start, nz + 2);
        grow(&mut self.x_hist, MAX_CHUNKS * (nx + 1));
        grow(&mut self.row_hist, nz * ny + MAX_CHUNKS);
        if g.regular {
            grow(&mut self.masks, g.buckets() * g.words);
        }
        // The order (z₀, y₀, x₀, marker index) is unique, so however it is computed it does not
        // depend on the thread count. 1. Sort keys and per-block plane counts, in parallel
        // over fixed blocks of markers.
        let simd = self.simd;
        self.keys
            .par_chunks_mut(SORT_BLOCK)
            .zip(positions.par_chunks(SORT_BLOCK))
            .zip(self.block_hist[..blocks * planes].par_chunks_mut(planes))
            .for_each(|((keys, pos), hist)| {
                sort_keys(simd, pos, keys, &g);
                hist.fill(0);
                for k in keys.iter() {
                    hist[k[0] as usize] += 1;
                }
            });
        // 2. Plane starts, and each block's write cursor per plane (blocks in order: stable).
        let mut next = 0u32;
        for z in 0..planes {
            self.plane_start[z] = next;
            for b in 0..blocks {
                let h = &mut self.block_hist[b * planes + z];
                let count = *h;
                *h = next;
                next += count;
            }
        }
        self.plane_start[nz + 1] = n as u32;
        self.valid = self.plane_start[nz] as usize;
        // 3. Counting sort by plane into `scratch`, in parallel over the blocks.
        let dst = SyncPtr(self.scratch.as_mut_ptr());
        self.keys
            .par_chunks(SORT_BLOCK)
            .zip(self.block_hist[..blocks * planes].par_chunks_mut(planes))
            .enumerate()
            .for_each(|(b, (keys, cursor))| {
                for (j, k) in keys.iter().enumerate() {
                    let c = &mut cursor[k[0] as usize];
                    // SAFETY: the cursors of the blocks run over disjoint ranges of 0..n.
                    unsafe {
                        dst.get()
                            .add(*c as usize)
                            .write((b * SORT_BLOCK + j) as u32)
                    };
                    *c += 1;
                }
            });
        self.partition(&g);
        // 4. Per chunk: sort by (y₀, x₀) within the planes, then the stencils (and masks).
        let ctx = WeightsCtx {
            g,
            positions,
            keys: &self.keys,
            plane_start: &self.plane_start,
            chunk_plane: &self.chunk_plane,
            sorted: SyncPtr(self.scratch.as_mut_ptr()),
            buffer: SyncPtr(self.order.as_mut_ptr()),
            x_hist: SyncPtr(self.x_hist.as_mut_ptr()),
            row_hist: SyncPtr(self.row_hist.as_mut_ptr()),
            stencils: SyncPtr(self.stencils.as_mut_ptr()),
            masks: SyncPtr(if g.regular {
                self.masks.as_mut_ptr()
            } else {
                std::ptr::null_mut()
            }),
            simd: self.simd,
        };
        let chunks = self.chunks();
        if chunks > 1 && rayon::current_num_threads() > 1 {
            (0..chunks).into_par_iter().for_each(|c| {
                // SAFETY: chunks cover disjoint sorted ranges, table regions and planes (bucket
                // rows) of the masks; all indices are in range (see `WeightsCtx::chunk`).
                unsafe { ctx.chunk(c) }
            });
        } else {
            for c in 0..chunks {
                // SAFETY: as above, single thread.
                unsafe { ctx.chunk(c) }
            }
        }
        // The sorted indices (empty stencils last, from step 3) are in `scratch`.
        std::mem::swap(&mut self.order, &mut self.scratch);
    }

    /// Cuts the valid sorted markers into chunks of whole base planes (see the module docs):
    /// greedy over the planes, a chunk closes once it has ≥ `MIN_CHUNK_PLANES` planes and
    /// ≥ its share of markers; a short remainder joins the last chunk; a periodic z gets an
    /// even number of chunks. Depends only on the per-plane marker counts and the grid.
    fn partition(&mut self, g: &Geo) {
        let nz = g.n[2];
        let cuts = &mut self.chunk_plane;
        cuts.clear();
        if self.valid == 0 {
            return;
        }
        cuts.push(0);
        if !g.regular || nz < 2 * MIN_CHUNK_PLANES {
            cuts.push(nz as u32);
            return;
        }
        let target_chunks = self.valid.div_ceil(MARKERS_PER_CHUNK).clamp(2, MAX_CHUNKS);
        let share = self.valid.div_ceil(target_chunks);
        let at = |z: usize| self.plane_start[z] as usize;
        let mut start = 0usize;
        for z in 1..nz {
            if cuts.len() == MAX_CHUNKS {
                break;
            }
            if z - start >= MIN_CHUNK_PLANES && at(z) - at(start) >= share {
                cuts.push(z as u32);
                start = z;
            }
        }
        // The remainder start..nz is the last chunk; too thin, it joins the previous one.
        if nz - start < MIN_CHUNK_PLANES && cuts.len() > 1 {
            cuts.pop();
        }
        cuts.push(nz as u32);
        if g.periodic[2] && (cuts.len() - 1) % 2 == 1 && cuts.len() > 2 {
            // Odd count on a ring: merge the last two chunks.
            let last = cuts.len() - 2;
            cuts.remove(last);
        }
    }

    /// Sorted range of chunk `c`'s markers.
    fn chunk_range(&self, c: usize) -> Range<usize> {
        let at = |z: u32| self.plane_start[z as usize] as usize;
        at(self.chunk_plane[c])..at(self.chunk_plane[c + 1])
    }
}

/// Grows `v` (zero-filled) to at least `len` elements; never shrinks.
fn grow<T: Copy + Default>(v: &mut Vec<T>, len: usize) {
    if v.len() < len {
        v.resize(len, T::default());
    }
}

/// Whether this CPU runs the AVX2 + FMA kernels.
fn simd_supported() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// ⌊p⌋ as an integer (saturating for huge |p|) without a libm `floor` call (x86-64 baseline
/// has no rounding instruction): truncate, then step down for negative non-integers.
#[inline]
fn floor_i64(p: f64) -> i64 {
    let t = p as i64;
    if (t as f64) > p {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// Where a stencil of raw base `raw` = ⌊X⌋ − 1 lies on an axis of `n` nodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Place {
    /// All four nodes outside a non-periodic axis: the marker has an empty stencil.
    Outside,
    /// Stored base node `base` = raw − `shift`: `shift` < 0 for a stencil moved up from below
    /// the lower wall, > 0 for one moved down from beyond the upper wall.
    At { base: i64, shift: i64 },
}

/// Places a stencil of raw base `raw` on an axis of `n` nodes: periodic → wrapped into [0, n);
/// non-periodic with n ≥ 4 → shifted into [0, n − 4] (the weights move with `shift`);
/// non-periodic with n < 4 → unchanged (nodes outside are dropped at use).
#[inline]
fn place(raw: i64, n: usize, periodic: bool) -> Place {
    let ni = n as i64;
    if periodic {
        let base = if (0..ni).contains(&raw) {
            raw
        } else {
            raw.rem_euclid(ni)
        };
        return Place::At { base, shift: 0 };
    }
    if raw <= -4 || raw >= ni {
        return Place::Outside;
    }
    if ni < 4 {
        return Place::At {
            base: raw,
            shift: 0,
        };
    }
    let base = raw.clamp(0, ni - 4);
    Place::At {
        base,
        shift: raw - base,
    }
}

/// Sort keys of a marker: its base node (z₀, y₀, x₀), clamped into the lattice, or `None` for
/// an empty stencil.
#[inline]
fn bucket_of(p: &[f64; 3], g: &Geo) -> Option<[u32; 3]> {
    let mut base = [0i64; 3];
    for k in 0..3 {
        if !p[k].is_finite() || g.n[k] == 0 {
            return None;
        }
        match place(floor_i64(p[k]).saturating_sub(1), g.n[k], g.periodic[k]) {
            Place::Outside => return None,
            Place::At { base: b, .. } => base[k] = b.clamp(0, g.n[k] as i64 - 1),
        }
    }
    Some([base[2] as u32, base[1] as u32, base[0] as u32])
}

/// Sort keys ([`bucket_of`], [nz, 0, 0] for an empty stencil) of the markers at `pos`.
fn sort_keys(simd: bool, pos: &[[f64; 3]], keys: &mut [[u32; 3]], g: &Geo) {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: `simd` is only set when the CPU has AVX2 and FMA.
        unsafe { sort_keys_avx2(pos, keys, g) };
        return;
    }
    let _ = simd;
    sort_keys_with::<Portable>(pos, keys, g);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sort_keys_avx2(pos: &[[f64; 3]], keys: &mut [[u32; 3]], g: &Geo) {
    sort_keys_with::<Avx2>(pos, keys, g);
}

/// [`sort_keys`]: four markers at a time where all their stencils are plain (no wrapping,
/// shifting or dropping, see [`Geo::plain`]), else marker by marker with [`bucket_of`].
#[inline(always)]
fn sort_keys_with<S: Simd>(pos: &[[f64; 3]], keys: &mut [[u32; 3]], g: &Geo) {
    let empty = [g.n[2] as u32, 0, 0];
    for (p4, k4) in pos.chunks(4).zip(keys.chunks_mut(4)) {
        if p4.len() == 4 {
            let mut fl = [S::splat(0.0); 3];
            let mut plain = true;
            for a in 0..3 {
                fl[a] = S::floor(S::from_array([p4[0][a], p4[1][a], p4[2][a], p4[3][a]]));
                plain &= S::all_in(fl[a], g.plain[a][0], g.plain[a][1]);
            }
            if plain {
                // Exact small integers: base = ⌊X⌋ − 1 on each axis.
                let one = S::splat(1.0);
                let b = fl.map(|f| S::to_array(S::sub(f, one)));
                for l in 0..4 {
                    k4[l] = [b[2][l] as u32, b[1][l] as u32, b[0][l] as u32];
                }
                continue;
            }
        }
        for (k, p) in k4.iter_mut().zip(p4) {
            *k = bucket_of(p, g).unwrap_or(empty);
        }
    }
}

/// Re-indexes the four weights of a stencil of raw base `base + shift` to the stored base `base`
/// (weight j of the stored stencil is weight j − shift of the raw one, 0 where that is not a
/// stencil node), or drops the nodes outside [0, n) of a short non-periodic axis.
#[inline]
fn fit_weights(w: &mut [f64; 4], base: i64, shift: i64, n: usize, periodic: bool) {
    if shift != 0 {
        let old = *w;
        for j in 0..4 {
            let src = j as i64 - shift;
            w[j] = if (0..4).contains(&src) {
                old[src as usize]
            } else {
                0.0
            };
        }
    } else if !periodic && n < 4 {
        for j in 0..4 {
            if !(0..n as i64).contains(&(base + j as i64)) {
                w[j] = 0.0;
            }
        }
    }
}

/// (sin a, cos a) for a = π·frac/2, frac ∈ [0, 1), to a few ulp without libm: with
/// b = a − π/4 = π(frac − ½)/2 ∈ [−π/4, π/4), Taylor series of sin b (to b¹⁵) and cos b (to b¹⁶)
/// (truncation < 5·10⁻¹⁷), then sin a = (sin b + cos b)/√2, cos a = (cos b − sin b)/√2.
#[inline]
fn sin_cos_quarter(frac: f64) -> (f64, f64) {
    let (s, c) = sin_cos_quarter4::<Portable>([frac; 4]);
    (s[0], c[0])
}

/// 1/k! coefficients of the sine series (odd powers, b¹ … b¹⁵).
const SIN_TAYLOR: [f64; 8] = [
    1.0,
    -1.0 / 6.0,
    1.0 / 120.0,
    -1.0 / 5040.0,
    1.0 / 362_880.0,
    -1.0 / 39_916_800.0,
    1.0 / 6_227_020_800.0,
    -1.0 / 1_307_674_368_000.0,
];

/// 1/k! coefficients of the cosine series (even powers, b⁰ … b¹⁶).
const COS_TAYLOR: [f64; 9] = [
    1.0,
    -0.5,
    1.0 / 24.0,
    -1.0 / 720.0,
    1.0 / 40_320.0,
    -1.0 / 3_628_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 87_178_291_200.0,
    1.0 / 20_922_789_888_000.0,
];

/// Four f64 lanes and the operations the kernels use: [`Portable`] (plain arrays, separate
/// multiply and add) or [`Avx2`] (one 256-bit register, fused multiply–add).
trait Simd: Copy {
    /// Four f64 lanes.
    type V: Copy;
    fn splat(v: f64) -> Self::V;
    fn from_array(a: [f64; 4]) -> Self::V;
    fn to_array(v: Self::V) -> [f64; 4];
    /// Four unaligned f64 at `p`.
    ///
    /// # Safety
    /// `p .. p + 4` must be readable.
    unsafe fn load(p: *const f64) -> Self::V;
    /// Stores four f64 at `p` (unaligned).
    ///
    /// # Safety
    /// `p .. p + 4` must be writable and not accessed by another thread.
    unsafe fn store(p: *mut f64, v: Self::V);
    fn add(a: Self::V, b: Self::V) -> Self::V;
    fn sub(a: Self::V, b: Self::V) -> Self::V;
    fn mul(a: Self::V, b: Self::V) -> Self::V;
    /// a·b + c.
    fn mul_add(a: Self::V, b: Self::V, c: Self::V) -> Self::V;
    /// ⌊a⌋ lane-wise (exact for finite lanes).
    fn floor(a: Self::V) -> Self::V;
    /// Sum of the four lanes (in a fixed order).
    fn hsum(a: Self::V) -> f64;
    /// Whether every lane lies in [lo, hi] (false for NaN).
    fn all_in(a: Self::V, lo: f64, hi: f64) -> bool;
    /// 4×4 transpose: lane l of output j is lane j of input l.
    fn transpose(r: [Self::V; 4]) -> [Self::V; 4];
}

/// Plain-array lanes: separate multiplies and adds, no libm.
#[derive(Clone, Copy)]
struct Portable;

impl Simd for Portable {
    type V = [f64; 4];
    #[inline(always)]
    fn splat(v: f64) -> Self::V {
        [v; 4]
    }
    #[inline(always)]
    fn from_array(a: [f64; 4]) -> Self::V {
        a
    }
    #[inline(always)]
    fn to_array(v: Self::V) -> [f64; 4] {
        v
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> Self::V {
        // SAFETY: caller's contract.
        unsafe { p.cast::<[f64; 4]>().read_unaligned() }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f64, v: Self::V) {
        // SAFETY: caller's contract.
        unsafe { p.cast::<[f64; 4]>().write_unaligned(v) }
    }
    #[inline(always)]
    fn add(a: Self::V, b: Self::V) -> Self::V {
        [a[0] + b[0], a[1] + b[1], a[2] + b[2], a[3] + b[3]]
    }
    #[inline(always)]
    fn sub(a: Self::V, b: Self::V) -> Self::V {
        [a[0] - b[0], a[1] - b[1], a[2] - b[2], a[3] - b[3]]
    }
    #[inline(always)]
    fn mul(a: Self::V, b: Self::V) -> Self::V {
        [a[0] * b[0], a[1] * b[1], a[2] * b[2], a[3] * b[3]]
    }
    #[inline(always)]
    fn mul_add(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        Self::add(Self::mul(a, b), c)
    }
    #[inline(always)]
    fn floor(a: Self::V) -> Self::V {
        a.map(|x| {
            if x.abs() < 4.0e15 {
                floor_i64(x) as f64
            } else {
                x // |x| ≥ 2⁵² is an integer already
            }
        })
    }
    #[inline(always)]
    fn hsum(a: Self::V) -> f64 {
        (a[0] + a[1]) + (a[2] + a[3])
    }
    #[inline(always)]
    fn all_in(a: Self::V, lo: f64, hi: f64) -> bool {
        a.iter().all(|&x| x >= lo && x <= hi)
    }
    #[inline(always)]
    fn transpose(r: [Self::V; 4]) -> [Self::V; 4] {
        std::array::from_fn(|j| std::array::from_fn(|l| r[l][j]))
    }
}

/// AVX2 lanes with fused multiply–add. Used only inside `#[target_feature(enable =
/// "avx2,fma")]` functions, which are entered only after run-time detection (`simd`).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Avx2;

#[cfg(target_arch = "x86_64")]
impl Simd for Avx2 {
    type V = std::arch::x86_64::__m256d;
    // SAFETY (all methods): AVX2 and FMA are available wherever `Avx2` is used (see above).
    #[inline(always)]
    fn splat(v: f64) -> Self::V {
        unsafe { std::arch::x86_64::_mm256_set1_pd(v) }
    }
    #[inline(always)]
    fn from_array(a: [f64; 4]) -> Self::V {
        unsafe { std::arch::x86_64::_mm256_loadu_pd(a.as_ptr()) }
    }
    #[inline(always)]
    fn to_array(v: Self::V) -> [f64; 4] {
        let mut a = [0.0; 4];
        unsafe { std::arch::x86_64::_mm256_storeu_pd(a.as_mut_ptr(), v) };
        a
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> Self::V {
        unsafe { std::arch::x86_64::_mm256_loadu_pd(p) }
    }
    #[inline(always)]
    unsafe fn store(p: *mut f64, v: Self::V) {
        unsafe { std::arch::x86_64::_mm256_storeu_pd(p, v) }
    }
    #[inline(always)]
    fn add(a: Self::V, b: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm256_add_pd(a, b) }
    }
    #[inline(always)]
    fn sub(a: Self::V, b: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm256_sub_pd(a, b) }
    }
    #[inline(always)]
    fn mul(a: Self::V, b: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm256_mul_pd(a, b) }
    }
    #[inline(always)]
    fn mul_add(a: Self::V, b: Self::V, c: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm256_fmadd_pd(a, b, c) }
    }
    #[inline(always)]
    fn floor(a: Self::V) -> Self::V {
        unsafe { std::arch::x86_64::_mm256_floor_pd(a) }
    }
    #[inline(always)]
    fn hsum(a: Self::V) -> f64 {
        use std::arch::x86_64::*;
        unsafe {
            // (l₀ + l₂) + (l₁ + l₃)
            let s = _mm_add_pd(_mm256_castpd256_pd128(a), _mm256_extractf128_pd::<1>(a));
            _mm_cvtsd_f64(_mm_add_sd(s, _mm_unpackhi_pd(s, s)))
        }
    }
    #[inline(always)]
    fn all_in(a: Self::V, lo: f64, hi: f64) -> bool {
        use std::arch::x86_64::*;
        unsafe {
            let ge = _mm256_cmp_pd::<_CMP_GE_OQ>(a, _mm256_set1_pd(lo));
            let le = _mm256_cmp_pd::<_CMP_LE_OQ>(a, _mm256_set1_pd(hi));
            _mm256_movemask_pd(_mm256_and_pd(ge, le)) == 0xf
        }
    }
    #[inline(always)]
    fn transpose(r: [Self::V; 4]) -> [Self::V; 4] {
        use std::arch::x86_64::*;
        unsafe {
            let t0 = _mm256_unpacklo_pd(r[0], r[1]);
            let t1 = _mm256_unpackhi_pd(r[0], r[1]);
            let t2 = _mm256_unpacklo_pd(r[2], r[3]);
            let t3 = _mm256_unpackhi_pd(r[2], r[3]);
            [
                _mm256_permute2f128_pd::<0x20>(t0, t2),
                _mm256_permute2f128_pd::<0x20>(t1, t3),
                _mm256_permute2f128_pd::<0x31>(t0, t2),
                _mm256_permute2f128_pd::<0x31>(t1, t3),
            ]
        }
    }
}

/// [`sin_cos_quarter`] on four lanes.
#[inline(always)]
fn sin_cos_quarter4<S: Simd>(frac: S::V) -> (S::V, S::V) {
    let b = S::mul(
        S::splat(std::f64::consts::FRAC_PI_2),
        S::sub(frac, S::splat(0.5)),
    );
    let b2 = S::mul(b, b);
    let mut ps = S::splat(SIN_TAYLOR[7]);
    for k in (0..7).rev() {
        ps = S::mul_add(ps, b2, S::splat(SIN_TAYLOR[k]));
    }
    let mut pc = S::splat(COS_TAYLOR[8]);
    for k in (0..8).rev() {
        pc = S::mul_add(pc, b2, S::splat(COS_TAYLOR[k]));
    }
    let sb = S::mul(b, ps);
    let h = S::splat(std::f64::consts::FRAC_1_SQRT_2);
    (S::mul(S::add(sb, pc), h), S::mul(S::sub(pc, sb), h))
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

/// What the weights tasks share.
struct WeightsCtx<'a> {
    g: Geo,
    positions: &'a [[f64; 3]],
    keys: &'a [[u32; 3]],
    plane_start: &'a [u32],
    chunk_plane: &'a [u32],
    /// Markers sorted by plane on entry, fully sorted on exit (n elements).
    sorted: SyncPtr<u32>,
    /// Buffer of the x₀ pass (n elements).
    buffer: SyncPtr<u32>,
    x_hist: SyncPtr<u32>,
    row_hist: SyncPtr<u32>,
    stencils: SyncPtr<Stencil>,
    /// Null unless the grid is regular.
    masks: SyncPtr<u64>,
    simd: bool,
}

impl WeightsCtx<'_> {
    /// Sorts chunk `c`'s markers, computes their stencils and the masks of its planes.
    ///
    /// # Safety
    /// No other thread may work on chunk `c`; `sorted`, `buffer` and `stencils` have n =
    /// `keys.len()` elements, `x_hist` MAX_CHUNKS·(nx + 1), `row_hist` nz·ny + MAX_CHUNKS and
    /// `masks` (if not null) nz·ny·words.
    unsafe fn chunk(&self, c: usize) {
        #[cfg(target_arch = "x86_64")]
        if self.simd {
            // SAFETY: the CPU has AVX2 and FMA (`simd` is only set when detected).
            unsafe { weights_chunk_avx2(self, c) };
            return;
        }
        // SAFETY: caller's contract.
        unsafe { weights_chunk::<Portable>(self, c) }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn weights_chunk_avx2(ctx: &WeightsCtx<'_>, c: usize) {
    // SAFETY: caller's contract.
    unsafe { weights_chunk::<Avx2>(ctx, c) }
}

/// Stencils of the markers of chunk `c` (sorted positions), four at a time, and the x masks
/// of the chunk's (z, y) buckets.
///
/// # Safety
/// See [`WeightsCtx::chunk`].
#[inline(always)]
unsafe fn weights_chunk<S: Simd>(ctx: &WeightsCtx<'_>, c: usize) {
    let g = &ctx.g;
    let [nx, ny, _] = g.n;
    let (z0, z1) = (ctx.chunk_plane[c] as usize, ctx.chunk_plane[c + 1] as usize);
    let range = ctx.plane_start[z0] as usize..ctx.plane_start[z1] as usize;
    // SAFETY: the chunk's sorted range and table regions are its own (see `row_hist`).
    let (sorted, buffer, xh, rh) = unsafe {
        (
            std::slice::from_raw_parts_mut(ctx.sorted.get().add(range.start), range.len()),
            std::slice::from_raw_parts_mut(ctx.buffer.get().add(range.start), range.len()),
            std::slice::from_raw_parts_mut(ctx.x_hist.get().add(c * (nx + 1)), nx + 1),
            std::slice::from_raw_parts_mut(ctx.row_hist.get().add(z0 * ny + c), (z1 - z0) * ny + 1),
        )
    };
    // Stable counting sorts: by x₀ (sorted → buffer), then by (z₀, y₀) (buffer → sorted).
    counting_sort(sorted, buffer, xh, |m| ctx.keys[m as usize][2] as usize);
    counting_sort(buffer, sorted, rh, |m| {
        let k = ctx.keys[m as usize];
        (k[0] as usize - z0) * ny + k[1] as usize
    });
    let sorted: &[u32] = sorted;
    if !ctx.masks.get().is_null() {
        // SAFETY: rows z0·ny .. z1·ny of the masks belong to this chunk only.
        unsafe {
            std::ptr::write_bytes(
                ctx.masks.get().add(z0 * ny * g.words),
                0,
                (z1 - z0) * ny * g.words,
            );
        }
    }
    let mut k = range.start;
    while k < range.end {
        let lanes = (range.end - k).min(4);
        let mut p = [[0.0f64; 4]; 3];
        let mut m = [0u32; 4];
        for l in 0..4 {
            m[l] = sorted[k - range.start + l.min(lanes - 1)];
            let pos = ctx.positions[m[l] as usize];
            for a in 0..3 {
                p[a][l] = pos[a];
            }
        }
        // Weights of the four lanes per axis, transposed to one vector per lane.
        let mut t = [[S::splat(0.0); 4]; 3]; // [axis][lane]
        let mut fl = [[0.0f64; 4]; 3]; // ⌊X⌋ [axis][lane]
        let mut plain = true;
        for a in 0..3 {
            let pa = S::from_array(p[a]);
            let fa = S::floor(pa);
            plain &= S::all_in(fa, g.plain[a][0], g.plain[a][1]);
            fl[a] = S::to_array(fa);
            let (s, co) = sin_cos_quarter4::<S>(S::sub(pa, fa));
            let (q, one) = (S::splat(0.25), S::splat(1.0));
            t[a] = S::transpose([
                S::mul(q, S::sub(one, s)),
                S::mul(q, S::add(one, co)),
                S::mul(q, S::add(one, s)),
                S::mul(q, S::sub(one, co)),
            ]);
        }
        for l in 0..lanes {
            let mut st = Stencil {
                marker: m[l],
                ..Stencil::default()
            };
            for a in 0..3 {
                // SAFETY: a [f64; 4] has room for 4 lanes.
                unsafe { S::store(st.w[a].as_mut_ptr(), t[a][l]) };
                if plain {
                    st.base[a] = fl[a][l] as i32 - 1;
                } else {
                    let raw = (fl[a][l] as i64).saturating_sub(1);
                    let Place::At { base, shift } = place(raw, g.n[a], g.periodic[a]) else {
                        unreachable!("empty stencils are sorted out of the chunks")
                    };
                    fit_weights(&mut st.w[a], base, shift, g.n[a], g.periodic[a]);
                    st.base[a] = base as i32;
                }
            }
            if !ctx.masks.get().is_null() {
                // Regular grid: bases in range; the bucket row belongs to this chunk.
                let row = st.base[2] as usize * ny + st.base[1] as usize;
                let (nx, x0) = (g.n[0], st.base[0] as usize);
                let masks = ctx.masks.get();
                // SAFETY: row < nz·ny, x < nx; row's plane is in z0..z1 (this chunk).
                unsafe {
                    if x0 + 3 < nx && x0 % 64 <= 60 {
                        *masks.add(row * g.words + x0 / 64) |= 0xf << (x0 % 64);
                    } else {
                        for j in 0..4 {
                            let x = if x0 + j >= nx { x0 + j - nx } else { x0 + j };
                            *masks.add(row * g.words + x / 64) |= 1u64 << (x % 64);
                        }
                    }
                }
            }
            // SAFETY: k + l < range.end ≤ n = stencils length; chunk-exclusive.
            unsafe { ctx.stencils.get().add(k + l).write(st) };
        }
        k += lanes;
    }
}

/// Stable counting sort of `src` into `dst` by `key` < `table.len() − 1` (`table` is scratch).
#[inline(always)]
fn counting_sort(src: &[u32], dst: &mut [u32], table: &mut [u32], key: impl Fn(u32) -> usize) {
    table.fill(0);
    for &m in src {
        table[key(m) + 1] += 1;
    }
    for i in 1..table.len() {
        table[i] += table[i - 1];
    }
    for &m in src {
        let c = &mut table[key(m)];
        dst[*c as usize] = m;
        *c += 1;
    }
}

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

/// Adds the forces of the markers at sorted positions `range` to the node arrays.
///
/// # Safety
/// The arrays have nx·ny·nz elements, `forces` ≥ the marker count, and no other thread
/// accesses the nodes these markers touch during the call.
#[inline(always)]
unsafe fn spread_range<S: Simd>(
    w: &IbmWeights,
    g: &Geo,
    range: Range<usize>,
    forces: &[[f64; 3]],
    f: Arrays,
) {
    let (px, py, pz) = (f.x.get(), f.y.get(), f.z.get());
    let stencils = &w.stencils[range];
    let mut k = 0;
    while k < stencils.len() {
        let st = &stencils[k];
        if !is_fast(st, g) {
            let force = forces[st.marker as usize];
            for_each_node(st, g, |i, d| {
                // SAFETY: i < nx·ny·nz, exclusive access.
                unsafe {
                    *px.add(i) += d * force[0];
                    *py.add(i) += d * force[1];
                    *pz.add(i) += d * force[2];
                }
            });
            k += 1;
            continue;
        }
        // A group: up to GROUP consecutive markers with the same base node (same 16 rows of
        // 4 nodes). Each row is loaded and stored once for the group; the adds happen in the
        // same order as marker by marker, so the result is the same bit for bit.
        let mut end = k + 1;
        while end < stencils.len() && end - k < GROUP && stencils[end].base == st.base {
            end += 1;
        }
        let group = &stencils[k..end];
        let mut gv = [[S::splat(0.0); 3]; GROUP];
        for (gm, sm) in gv.iter_mut().zip(group) {
            let force = forces[sm.marker as usize];
            let wx = S::from_array(sm.w[0]);
            *gm = [
                S::mul(wx, S::splat(force[0])),
                S::mul(wx, S::splat(force[1])),
                S::mul(wx, S::splat(force[2])),
            ];
        }
        let (oz, oy) = row_offsets(st, g);
        for a in 0..4 {
            for b in 0..4 {
                let i = oz[a] + oy[b];
                // SAFETY: i + 3 < nx·ny·nz (x₀ + 3 < nx, rows wrapped), exclusive access.
                unsafe {
                    let (mut vx, mut vy, mut vz) =
                        (S::load(px.add(i)), S::load(py.add(i)), S::load(pz.add(i)));
                    for (gm, sm) in gv.iter().zip(group) {
                        let s = S::splat(sm.w[2][a] * sm.w[1][b]);
                        vx = S::mul_add(s, gm[0], vx);
                        vy = S::mul_add(s, gm[1], vy);
                        vz = S::mul_add(s, gm[2], vz);
                    }
                    S::store(px.add(i), vx);
                    S::store(py.add(i), vy);
                    S::store(pz.add(i), vz);
                }
            }
        }
        k = end;
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn spread_range_avx2(
    w: &IbmWeights,
    g: &Geo,
    range: Range<usize>,
    forces: &[[f64; 3]],
    f: Arrays,
) {
    // SAFETY: caller's contract.
    unsafe { spread_range::<Avx2>(w, g, range, forces, f) }
}

/// Spreads chunk `c` with the kernel `w` selected.
///
/// # Safety
/// As [`spread_range`].
unsafe fn spread_chunk(w: &IbmWeights, g: &Geo, c: usize, forces: &[[f64; 3]], f: Arrays) {
    let range = w.chunk_range(c);
    #[cfg(target_arch = "x86_64")]
    if w.simd {
        // SAFETY: AVX2 + FMA detected; caller's contract.
        unsafe { spread_range_avx2(w, g, range, forces, f) };
        return;
    }
    // SAFETY: caller's contract.
    unsafe { spread_range::<Portable>(w, g, range, forces, f) }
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

/// Spreads marker forces F (lattice force units) to the force densities f (per node, added to
/// fx, fy, fz): f(x) += Σ_markers δ(x − X) F. Periodic axes wrap; stencil nodes outside
/// non-periodic walls are dropped, so the total force is conserved exactly (up to round-off)
/// only for markers at least one node inside the outermost node rows (see the module docs).
/// Parallel over the chunks of one colour after the other on the current rayon pool; the
/// result is bit-identical to [`spread_serial`] for any thread count.
///
/// # Panics
/// If `w` was computed for another grid, an array does not have nx·ny·nz entries, or there
/// are fewer forces than markers.
pub fn spread(
    grid: &IbmGrid,
    w: &IbmWeights,
    forces: &[[f64; 3]],
    fx: &mut [f64],
    fy: &mut [f64],
    fz: &mut [f64],
) {
    check_args(
        grid,
        w,
        "force",
        [fx.len(), fy.len(), fz.len()],
        forces.len(),
    );
    let g = Geo::new(grid);
    let f = arrays(fx, fy, fz);
    let chunks = w.chunks();
    if chunks < 2 || rayon::current_num_threads() < 2 {
        spread_ordered(w, &g, forces, f);
        return;
    }
    for colour in 0..2 {
        (0..chunks.saturating_sub(colour).div_ceil(2))
            .into_par_iter()
            .for_each(|j| {
                // SAFETY: array lengths checked; chunks of one colour touch disjoint planes.
                unsafe { spread_chunk(w, &g, colour + 2 * j, forces, f) };
            });
    }
}

/// Serial spreading in the same order as [`spread`] (even chunks, then odd ones): identical
/// results bit for bit. Same contract and panics as [`spread`].
pub fn spread_serial(
    grid: &IbmGrid,
    w: &IbmWeights,
    forces: &[[f64; 3]],
    fx: &mut [f64],
    fy: &mut [f64],
    fz: &mut [f64],
) {
    check_args(
        grid,
        w,
        "force",
        [fx.len(), fy.len(), fz.len()],
        forces.len(),
    );
    spread_ordered(w, &Geo::new(grid), forces, arrays(fx, fy, fz));
}

fn spread_ordered(w: &IbmWeights, g: &Geo, forces: &[[f64; 3]], f: Arrays) {
    let chunks = w.chunks();
    for colour in 0..2 {
        for c in (colour..chunks).step_by(2) {
            // SAFETY: array lengths checked by the caller, single thread.
            unsafe { spread_chunk(w, g, c, forces, f) };
        }
    }
}

/// Interpolates the markers at sorted positions `range` into `out[marker]`.
///
/// # Safety
/// The arrays have nx·ny·nz elements, `out` ≥ the marker count elements, and no other thread
/// writes the `out` elements of these markers.
#[inline(always)]
unsafe fn interpolate_range<S: Simd>(
    w: &IbmWeights,
    g: &Geo,
    range: Range<usize>,
    u: [&[f64]; 3],
    out: SyncPtr<[f64; 3]>,
) {
    let (px, py, pz) = (u[0].as_ptr(), u[1].as_ptr(), u[2].as_ptr());
    for st in &w.stencils[range] {
        let v = if is_fast(st, g) {
            let (oz, oy) = row_offsets(st, g);
            // Per x lane Σ_z φ_z Σ_y φ_y u over the 16 rows, then the dot product with φ_x.
            let wy = st.w[1].map(S::splat);
            let (mut ax, mut ay, mut az) = (S::splat(0.0), S::splat(0.0), S::splat(0.0));
            for a in 0..4 {
                let (mut px_a, mut py_a, mut pz_a) = (S::splat(0.0), S::splat(0.0), S::splat(0.0));
                for b in 0..4 {
                    let i = oz[a] + oy[b];
                    // SAFETY: i + 3 < nx·ny·nz (x₀ + 3 < nx, rows wrapped).
                    unsafe {
                        px_a = S::mul_add(wy[b], S::load(px.add(i)), px_a);
                        py_a = S::mul_add(wy[b], S::load(py.add(i)), py_a);
                        pz_a = S::mul_add(wy[b], S::load(pz.add(i)), pz_a);
                    }
                }
                let wz = S::splat(st.w[2][a]);
                ax = S::mul_add(wz, px_a, ax);
                ay = S::mul_add(wz, py_a, ay);
                az = S::mul_add(wz, pz_a, az);
            }
            let wx = S::from_array(st.w[0]);
            [
                S::hsum(S::mul(wx, ax)),
                S::hsum(S::mul(wx, ay)),
                S::hsum(S::mul(wx, az)),
            ]
        } else {
            let mut v = [0.0; 3];
            for_each_node(st, g, |i, d| {
                v[0] += d * u[0][i];
                v[1] += d * u[1][i];
                v[2] += d * u[2][i];
            });
            v
        };
        // SAFETY: marker < len ≤ out length; each marker appears once (a permutation).
        unsafe { out.get().add(st.marker as usize).write(v) };
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn interpolate_range_avx2(
    w: &IbmWeights,
    g: &Geo,
    range: Range<usize>,
    u: [&[f64]; 3],
    out: SyncPtr<[f64; 3]>,
) {
    // SAFETY: caller's contract.
    unsafe { interpolate_range::<Avx2>(w, g, range, u, out) }
}

/// Interpolates chunk `c` with the kernel `w` selected.
///
/// # Safety
/// As [`interpolate_range`].
unsafe fn interpolate_chunk(
    w: &IbmWeights,
    g: &Geo,
    c: usize,
    u: [&[f64]; 3],
    out: SyncPtr<[f64; 3]>,
) {
    let range = w.chunk_range(c);
    #[cfg(target_arch = "x86_64")]
    if w.simd {
        // SAFETY: AVX2 + FMA detected; caller's contract.
        unsafe { interpolate_range_avx2(w, g, range, u, out) };
        return;
    }
    // SAFETY: caller's contract.
    unsafe { interpolate_range::<Portable>(w, g, range, u, out) }
}

/// Interpolates the velocity U(X) = Σ_nodes δ(x − X) u(x) (Δx/Δt) at each marker from the node
/// arrays ux, uy, uz into `out[m]` (overwritten; entries beyond the marker count untouched;
/// 0 for a marker with an empty stencil). Exact for a constant field away from walls; a linear
/// field has the first-moment error (module docs). Parallel over chunks of markers;
/// bit-identical for any thread count.
///
/// # Panics
/// If `w` was computed for another grid, an array does not have nx·ny·nz entries, or `out`
/// is shorter than the marker count.
pub fn interpolate(
    grid: &IbmGrid,
    w: &IbmWeights,
    ux: &[f64],
    uy: &[f64],
    uz: &[f64],
    out: &mut [[f64; 3]],
) {
    interpolate_impl(grid, w, [ux, uy, uz], out, true);
}

/// Serial [`interpolate`] (identical results). Same panics.
pub fn interpolate_serial(
    grid: &IbmGrid,
    w: &IbmWeights,
    ux: &[f64],
    uy: &[f64],
    uz: &[f64],
    out: &mut [[f64; 3]],
) {
    interpolate_impl(grid, w, [ux, uy, uz], out, false);
}

fn interpolate_impl(
    grid: &IbmGrid,
    w: &IbmWeights,
    u: [&[f64]; 3],
    out: &mut [[f64; 3]],
    parallel: bool,
) {
    check_args(
        grid,
        w,
        "velocity",
        [u[0].len(), u[1].len(), u[2].len()],
        out.len(),
    );
    for &m in &w.order[w.valid..w.len] {
        out[m as usize] = [0.0; 3];
    }
    let g = Geo::new(grid);
    let dst = SyncPtr(out.as_mut_ptr());
    let chunks = w.chunks();
    if parallel && chunks > 1 && rayon::current_num_threads() > 1 {
        (0..chunks).into_par_iter().for_each(|c| {
            // SAFETY: lengths checked; chunks hold disjoint markers.
            unsafe { interpolate_chunk(w, &g, c, u, dst) };
        });
    } else {
        for c in 0..chunks {
            // SAFETY: lengths checked; single thread.
            unsafe { interpolate_chunk(w, &g, c, u, dst) };
        }
    }
}

/// Sets the force densities to zero at every node [`spread`] adds to with these weights (the
/// 4×4×4 stencil nodes of all markers inside the lattice), leaving all other nodes as they
/// are: after `spread` into zeroed arrays, `clear_spread` with the same weights makes them
/// zero again, writing only the stencil nodes instead of all nx·ny·nz. On lattices of ≥ 4
/// nodes per axis the nodes come from the per-bucket masks (parallel over z planes, each node
/// written once); otherwise marker by marker. Same panics as [`spread`] (without forces).
pub fn clear_spread(
    grid: &IbmGrid,
    w: &IbmWeights,
    fx: &mut [f64],
    fy: &mut [f64],
    fz: &mut [f64],
) {
    check_args(grid, w, "force", [fx.len(), fy.len(), fz.len()], w.len);
    let g = Geo::new(grid);
    if w.valid == 0 {
        return;
    }
    if !g.regular {
        for st in &w.stencils[..w.valid] {
            for_each_node(st, &g, |i, _| {
                fx[i] = 0.0;
                fy[i] = 0.0;
                fz[i] = 0.0;
            });
        }
        return;
    }
    let f = arrays(fx, fy, fz);
    let nz = g.n[2];
    let clear = |planes: Range<usize>| {
        for z in planes {
            // SAFETY: each task owns whole planes z of the arrays.
            unsafe { clear_plane(w, &g, z, f) };
        }
    };
    if rayon::current_num_threads() > 1 {
        let pieces = 8.min(nz);
        (0..pieces)
            .into_par_iter()
            .for_each(|p| clear(p * nz / pieces..(p + 1) * nz / pieces));
    } else {
        clear(0..nz);
    }
}

/// Zeroes the stencil nodes of plane `z`: its row (z, y) is covered by the buckets
/// (z − a, y − b), a, b ∈ 0..4 (wrapped on periodic axes), so its mask is the OR of their
/// masks: per word, the OR over the base planes z − a (those with markers) of each row y′,
/// then a sliding OR over y′ = y − 3 … y.
///
/// # Safety
/// Arrays of nx·ny·nz elements; no other thread accesses plane z; regular grid with masks.
unsafe fn clear_plane(w: &IbmWeights, g: &Geo, z: usize, f: Arrays) {
    let [nx, ny, nz] = g.n;
    // Mask rows (offsets of row y = 0) of the base planes z − 3 … z that hold markers.
    let mut planes = [0usize; 4];
    let mut count = 0;
    for a in 0..4 {
        let zb = if z >= a {
            z - a
        } else if g.periodic[2] {
            z + nz - a
        } else {
            continue;
        };
        if w.plane_start[zb + 1] > w.plane_start[zb] {
            planes[count] = zb * ny * g.words;
            count += 1;
        }
    }
    if count == 0 {
        return;
    }
    let planes = &planes[..count];
    let masks = &w.masks;
    // OR over the base planes of mask row y (y in 0..ny).
    let column = |y: usize, word: usize| {
        planes
            .iter()
            .fold(0u64, |m, &p| m | masks[p + y * g.words + word])
    };
    for word in 0..g.words {
        // Sliding window of the last 3 rows' ORs; periodic y starts with rows ny − 3 … ny − 1.
        let mut prev = [0u64; 3];
        if g.periodic[1] {
            prev = [
                column(ny - 3, word),
                column(ny - 2, word),
                column(ny - 1, word),
            ];
        }
        for y in 0..ny {
            let cur = column(y, word);
            let mut m = cur | prev[0] | prev[1] | prev[2];
            prev = [prev[1], prev[2], cur];
            let row = (z * ny + y) * nx + word * 64;
            // Zero 4 nodes at a time: a full nibble with one 4-wide store, else bit by bit.
            while m != 0 {
                let q = m.trailing_zeros() as usize / 4 * 4;
                let nibble = (m >> q) & 0xf;
                // SAFETY: bits are only set below nx (a full nibble: x + 3 < nx); plane z is
                // this task's.
                unsafe {
                    if nibble == 0xf {
                        for p in [f.x.get(), f.y.get(), f.z.get()] {
                            p.add(row + q).cast::<[f64; 4]>().write_unaligned([0.0; 4]);
                        }
                    } else {
                        for j in 0..4 {
                            if nibble >> j & 1 == 1 {
                                *f.x.get().add(row + q + j) = 0.0;
                                *f.y.get().add(row + q + j) = 0.0;
                                *f.z.get().add(row + q + j) = 0.0;
                            }
                        }
                    }
                }
                m &= !(0xf << q);
            }
        }
    }
}
