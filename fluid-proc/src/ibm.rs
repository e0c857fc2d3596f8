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
//! (Σ_nodes f·u = Σ_markers F·U) everywhere.
//!
//! # Parallel spreading
//!
//! Markers are sorted (stable counting sort) into z-slabs by the z index of their stencil base
//! (wrapped, or clamped to the lattice on a non-periodic z); every slab is ≥ 1 plane thick and,
//! with a periodic z, the number of slabs is a multiple of 4. A marker of slab s touches only the
//! planes [start_s, end_s + 3] (mod nz), so slabs s and s + 4 never touch the same plane: the
//! slabs are given 4 colours (s mod 4) and all slabs of one colour are spread in parallel, one
//! colour after the other. (Thin slabs with 4 colours balance the load far better than 4-plane
//! slabs with 2 colours when the markers fill only part of the channel.) Each node's sum is thus
//! formed in a fixed order (by colour, markers by original index within a slab) that does not
//! depend on the number of threads: [`spread`] and [`spread_serial`] agree bit for bit for any
//! thread count. Interpolation is parallel over
//! markers and each marker's sum has a fixed order, so it is bit-identical too.

// Fixed 4-point stencils read clearest (and unroll) as indexed loops.
#![allow(clippy::needless_range_loop)]

use rayon::prelude::*;

/// Number of slab colours: a marker of a slab of thickness ≥ 1 touches that slab and the next
/// 3 planes, so slabs s and s + 4 never share a plane.
const COLOURS: usize = 4;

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

    fn dims(&self) -> [usize; 3] {
        [self.nx, self.ny, self.nz]
    }

    fn strides(&self) -> [usize; 3] {
        [1, self.nx, self.nx * self.ny]
    }

    /// Number of slabs S for coloured spreading: plane z belongs to slab ⌊z·S/nz⌋, so slab s
    /// is [⌈s·nz/S⌉, ⌈(s+1)·nz/S⌉), at least one plane thick. A periodic z gets a multiple of
    /// [`COLOURS`] slabs so the colours cycle consistently around the ring. One slab means
    /// serial spreading.
    fn slab_count(&self) -> usize {
        let nz = self.nz;
        if self.periodic[2] {
            let s = COLOURS * (nz / COLOURS);
            if s >= COLOURS { s } else { 1 }
        } else {
            nz.max(1)
        }
    }
}

/// Per-axis part of a marker's 4×4×4 stencil.
#[derive(Clone, Copy, Debug, Default)]
struct AxisStencil {
    /// Flat offsets (node index × axis stride) of the four stencil nodes, wrapped on periodic
    /// axes; a dropped node (outside a wall) is clamped to the nearest valid node and given
    /// weight 0, so loops always run over 4 × 4 × 4 nodes.
    off: [usize; 4],
    /// Kernel weights φ of the four nodes (dimensionless); dropped nodes have 0.
    w: [f64; 4],
    /// Whether the four offsets are consecutive nodes (off[j] = off[0] + j·stride).
    contiguous: bool,
}

/// One marker's stencil: three axes.
#[derive(Clone, Copy, Debug, Default)]
struct Stencil {
    ax: [AxisStencil; 3],
}

/// Kernel weights of all markers for one step: for each marker the base node (x₀, y₀, z₀) of
/// its 4×4×4 stencil (stored as wrapped flat offsets) and the 3×4 weights φ, plus the slab
/// ordering used by [`spread`]. Allocated once for a capacity and reused every step.
#[derive(Clone, Debug)]
pub struct IbmWeights {
    grid: Option<IbmGrid>,
    len: usize,
    /// Stencils in sorted order: `stencils[k]` belongs to marker `order[k]`.
    stencils: Vec<Stencil>,
    /// Sort bucket of each marker: slab (by z of the stencil base) · ny + y of the base.
    slab_of: Vec<u32>,
    /// Marker indices sorted by slab (stable).
    order: Vec<u32>,
    /// Start of each bucket in `order`; length ≥ buckets + 1.
    slab_start: Vec<usize>,
}

impl IbmWeights {
    /// Weights storage for up to `capacity` markers (grows, allocating, only if a later
    /// [`compute`](Self::compute) gets more markers).
    pub fn new(capacity: usize) -> Self {
        Self {
            grid: None,
            len: 0,
            stencils: Vec::with_capacity(capacity),
            slab_of: Vec::with_capacity(capacity),
            order: Vec::with_capacity(capacity),
            slab_start: Vec::new(),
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

    /// Base node (x₀, y₀, z₀) = (⌊X⌋ − 1, …) of marker `m`'s stencil, unwrapped (may be
    /// negative or ≥ n), and its 3×4 weights φ (dropped nodes as 0), recomputed from
    /// `positions[m]` exactly as [`compute`](Self::compute) does (the stored stencils are in
    /// slab order); `None` if `m` is out of range or nothing was computed yet.
    pub fn stencil(&self, m: usize, positions: &[[f64; 3]]) -> Option<([i64; 3], [[f64; 4]; 3])> {
        if m >= self.len || m >= positions.len() {
            return None;
        }
        let g = self.grid?;
        let (dims, strides) = (g.dims(), g.strides());
        let mut wts = [[0.0; 4]; 3];
        for k in 0..3 {
            wts[k] = axis_stencil(positions[m][k], dims[k], strides[k], g.periodic[k])
                .0
                .w;
        }
        let mut base = [0i64; 3];
        for (k, b) in base.iter_mut().enumerate() {
            let p = positions[m][k];
            *b = if p.is_finite() {
                p.floor() as i64 - 1
            } else {
                0
            };
        }
        Some((base, wts))
    }

    /// Computes the stencils and weights for markers at `positions` (lattice units, node i at
    /// coordinate i): sorts the markers (stable counting sort) by (z-slab, y) of their stencil
    /// base, then computes the stencils in that order, in parallel, so that [`spread`] and
    /// [`interpolate`] stream through them. Periodic axes wrap the position; on non-periodic axes nodes outside the
    /// lattice are dropped. A non-finite coordinate gives an empty stencil (the marker neither
    /// receives velocity nor spreads force). Allocates nothing once the capacity and slab
    /// table are large enough (the slab table is sized on the first call for a grid).
    pub fn compute(&mut self, grid: &IbmGrid, positions: &[[f64; 3]]) {
        let n = positions.len();
        self.len = n;
        self.grid = Some(*grid);
        self.stencils.resize(n, Stencil::default());
        self.slab_of.resize(n, 0);
        self.order.resize(n, 0);
        let slabs = grid.slab_count();
        // Buckets (slab, y of the stencil base): sorting by y within a slab keeps the
        // markers of one slab in memory order of their stencils (better cache reuse).
        let ny = grid.ny.max(1);
        let buckets = slabs * ny;
        if self.slab_start.len() < buckets + 1 {
            self.slab_start.resize(buckets + 1, 0);
        }
        let dims = grid.dims();
        let strides = grid.strides();
        let nz = grid.nz.max(1);
        self.slab_of
            .par_iter_mut()
            .zip(positions.par_iter())
            .with_min_len(1024)
            .for_each(|(slab, p)| {
                let y0 = axis_base(p[1], dims[1], grid.periodic[1]);
                let z0 = axis_base(p[2], dims[2], grid.periodic[2]);
                // slab of the (wrapped or clamped) base plane, s = ⌊z₀·S/nz⌋, then y₀.
                let s = (z0.min(nz - 1) * slabs) / nz;
                *slab = (s * ny + y0.min(ny - 1)) as u32;
            });
        // Stable counting sort by slab.
        let starts = &mut self.slab_start[..buckets + 1];
        starts.fill(0);
        for &s in &self.slab_of {
            starts[s as usize + 1] += 1;
        }
        for s in 0..buckets {
            starts[s + 1] += starts[s];
        }
        // Scatter with starts[s] as the running cursor of slab s, then shift back.
        for (m, &s) in self.slab_of.iter().enumerate() {
            let c = &mut starts[s as usize];
            self.order[*c] = m as u32;
            *c += 1;
        }
        // Now starts[s] = end of slab s; shift right to restore the starts.
        for s in (1..=buckets).rev() {
            starts[s] = starts[s - 1];
        }
        starts[0] = 0;
        // Stencils in sorted order, so spreading and interpolation stream through them.
        let order = &self.order;
        self.stencils
            .par_iter_mut()
            .zip(order.par_iter())
            .with_min_len(256)
            .for_each(|(st, &m)| {
                let p = positions[m as usize];
                for k in 0..3 {
                    st.ax[k] = axis_stencil(p[k], dims[k], strides[k], grid.periodic[k]).0;
                }
            });
    }

    fn slabs(&self) -> usize {
        self.grid.map(|g| g.slab_count()).unwrap_or(1)
    }

    /// Sorted-position range of slab `s` (markers sorted by stencil-base y, then by index).
    fn slab_range(&self, s: usize) -> std::ops::Range<usize> {
        let ny = self.grid.map(|g| g.ny.max(1)).unwrap_or(1);
        self.slab_start[s * ny]..self.slab_start[(s + 1) * ny]
    }
}

/// (sin a, cos a) for a = π·frac/2, frac ∈ [0, 1), to a few ulp without libm: with
/// b = a − π/4 = π(frac − ½)/2 ∈ [−π/4, π/4), Taylor series of sin b (to b¹⁵) and cos b (to b¹⁶)
/// (truncation < 5·10⁻¹⁷), then sin a = (sin b + cos b)/√2, cos a = (cos b − sin b)/√2.
#[inline]
fn sin_cos_quarter(frac: f64) -> (f64, f64) {
    let b = std::f64::consts::FRAC_PI_2 * (frac - 0.5);
    let b2 = b * b;
    // 1/k! for the series.
    const S: [f64; 8] = [
        1.0,
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
        1.0 / 6_227_020_800.0,
        -1.0 / 1_307_674_368_000.0,
    ];
    const C: [f64; 9] = [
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
    let mut ps = S[7];
    for k in (0..7).rev() {
        ps = ps * b2 + S[k];
    }
    let mut pc = C[8];
    for k in (0..8).rev() {
        pc = pc * b2 + C[k];
    }
    let sb = b * ps;
    let h = std::f64::consts::FRAC_1_SQRT_2;
    ((sb + pc) * h, (pc - sb) * h)
}

/// ⌊p⌋ as an integer (saturating for huge |p|) without a libm `floor` call (x86-64 baseline
/// has no rounding instruction): truncate, then step down for negative non-integers.
#[inline]
fn floor_i64(p: f64) -> i64 {
    let t = p as i64;
    if (t as f64) > p { t - 1 } else { t }
}

/// Stencil base node ⌊p⌋ − 1 along an axis of `n` nodes, wrapped (periodic) or clamped to
/// [0, n) (used for sorting); 0 for a non-finite coordinate. Same as [`axis_stencil`]'s.
fn axis_base(p: f64, n: usize, periodic: bool) -> usize {
    if !p.is_finite() || n == 0 {
        return 0;
    }
    let ni = n as i64;
    let base = floor_i64(p) - 1;
    if periodic {
        base.rem_euclid(ni) as usize
    } else {
        base.clamp(0, ni - 1) as usize
    }
}

/// One axis of a stencil for coordinate `p` on an axis of `n` nodes: returns the stencil and
/// the base node index wrapped (periodic) or clamped to [0, n) (used for slab sorting).
fn axis_stencil(p: f64, n: usize, stride: usize, periodic: bool) -> (AxisStencil, usize) {
    let mut ax = AxisStencil::default();
    if !p.is_finite() || n == 0 {
        // All weights 0 and all offsets 0: contributes nothing.
        return (ax, 0);
    }
    let fl = floor_i64(p) as f64;
    let frac = p - fl;
    let (s, c) = sin_cos_quarter(frac);
    ax.w = [
        0.25 * (1.0 - s),
        0.25 * (1.0 + c),
        0.25 * (1.0 + s),
        0.25 * (1.0 - c),
    ];
    let ni = n as i64;
    // Saturating float→int cast; far-away markers simply get an all-zero stencil.
    let base = fl as i64 - 1;
    if periodic {
        let b = base.rem_euclid(ni);
        for j in 0..4 {
            ax.off[j] = ((b + j as i64) % ni) as usize * stride;
        }
        ax.contiguous = b + 3 < ni;
        (ax, b as usize)
    } else {
        for j in 0..4 {
            let i = base.saturating_add(j as i64);
            if !(0..ni).contains(&i) {
                ax.w[j] = 0.0;
            }
            ax.off[j] = i.clamp(0, ni - 1) as usize * stride;
        }
        ax.contiguous = base >= 0 && base + 3 < ni;
        (ax, base.clamp(0, ni - 1) as usize)
    }
}

/// Raw pointers to the three force-density arrays, shared between the tasks of one colour.
#[derive(Clone, Copy)]
struct ForcePtrs {
    fx: *mut f64,
    fy: *mut f64,
    fz: *mut f64,
}

// SAFETY: the pointers are only dereferenced by `spread_markers`, and concurrent calls (one per
// slab of one colour) touch disjoint z planes (see the module docs), so no element is accessed
// from two threads at once.
unsafe impl Send for ForcePtrs {}
unsafe impl Sync for ForcePtrs {}

/// Adds the forces of the markers at sorted positions `range` to the node arrays.
///
/// # Safety
/// All stencil offsets must be < the length of the three arrays (guaranteed by weights computed
/// for the grid whose node count the caller checked), and no other thread may access the
/// touched nodes during the call.
unsafe fn spread_markers(
    w: &IbmWeights,
    range: std::ops::Range<usize>,
    forces: &[[f64; 3]],
    p: ForcePtrs,
) {
    for (st, &m) in w.stencils[range.clone()].iter().zip(&w.order[range]) {
        let f = forces[m as usize];
        let [sx, sy, sz] = &st.ax;
        let wx = sx.w;
        for a in 0..4 {
            let oz = sz.off[a];
            let wz = sz.w[a];
            for b in 0..4 {
                let oyz = oz + sy.off[b];
                let wyz = wz * sy.w[b];
                if sx.contiguous {
                    let i0 = oyz + sx.off[0];
                    for c in 0..4 {
                        let d = wyz * wx[c];
                        // SAFETY: i0 + c < node count (caller contract), exclusive access.
                        unsafe {
                            *p.fx.add(i0 + c) += d * f[0];
                            *p.fy.add(i0 + c) += d * f[1];
                            *p.fz.add(i0 + c) += d * f[2];
                        }
                    }
                } else {
                    for c in 0..4 {
                        let i = oyz + sx.off[c];
                        let d = wyz * wx[c];
                        // SAFETY: i < node count (caller contract), exclusive access.
                        unsafe {
                            *p.fx.add(i) += d * f[0];
                            *p.fy.add(i) += d * f[1];
                            *p.fz.add(i) += d * f[2];
                        }
                    }
                }
            }
        }
    }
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

/// Spreads marker forces F (lattice force units) to the force densities f (per node, added to
/// fx, fy, fz): f(x) += Σ_markers δ(x − X) F. Periodic axes wrap; stencil nodes outside
/// non-periodic walls are dropped, so the total force is conserved exactly (up to round-off)
/// only for markers at least one node inside the outermost node rows (see the module docs).
/// Parallel over same-coloured z-slabs on the current rayon pool; the result is bit-identical
/// to [`spread_serial`] for any thread count.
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
    let slabs = w.slabs();
    let p = ForcePtrs {
        fx: fx.as_mut_ptr(),
        fy: fy.as_mut_ptr(),
        fz: fz.as_mut_ptr(),
    };
    if slabs < 2 || rayon::current_num_threads() < 2 {
        spread_ordered(w, forces, p, slabs);
        return;
    }
    for colour in 0..COLOURS.min(slabs) {
        let count = (slabs - colour).div_ceil(COLOURS);
        (0..count).into_par_iter().for_each(|k| {
            let s = colour + COLOURS * k;
            let markers = w.slab_range(s);
            // SAFETY: offsets < n (grid checked), slabs of one colour touch disjoint planes.
            unsafe { spread_markers(w, markers, forces, p) };
        });
    }
}

/// Serial spreading in the same order as [`spread`] (colour by colour): identical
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
    let p = ForcePtrs {
        fx: fx.as_mut_ptr(),
        fy: fy.as_mut_ptr(),
        fz: fz.as_mut_ptr(),
    };
    spread_ordered(w, forces, p, w.slabs());
}

fn spread_ordered(w: &IbmWeights, forces: &[[f64; 3]], p: ForcePtrs, slabs: usize) {
    for colour in 0..COLOURS.min(slabs) {
        let mut s = colour;
        while s < slabs {
            let markers = w.slab_range(s);
            // SAFETY: offsets < n (grid checked by the caller), single thread.
            unsafe { spread_markers(w, markers, forces, p) };
            s += COLOURS;
        }
    }
}

/// Output pointer shared by the interpolation tasks (disjoint elements, see [`interpolate`]).
#[derive(Clone, Copy)]
struct OutPtr(*mut [f64; 3]);

impl OutPtr {
    fn get(self) -> *mut [f64; 3] {
        self.0
    }
}

// SAFETY: each task writes distinct elements (order is a permutation).
unsafe impl Send for OutPtr {}
unsafe impl Sync for OutPtr {}

#[inline]
fn interpolate_one(st: &Stencil, ux: &[f64], uy: &[f64], uz: &[f64]) -> [f64; 3] {
    let [sx, sy, sz] = &st.ax;
    let wx = sx.w;
    let mut u = [0.0f64; 3];
    for a in 0..4 {
        let oz = sz.off[a];
        let wz = sz.w[a];
        for b in 0..4 {
            let oyz = oz + sy.off[b];
            let wyz = wz * sy.w[b];
            let (rx, ry, rz) = if sx.contiguous {
                let i0 = oyz + sx.off[0];
                let (x, y, z) = (&ux[i0..i0 + 4], &uy[i0..i0 + 4], &uz[i0..i0 + 4]);
                (
                    wx[0] * x[0] + wx[1] * x[1] + wx[2] * x[2] + wx[3] * x[3],
                    wx[0] * y[0] + wx[1] * y[1] + wx[2] * y[2] + wx[3] * y[3],
                    wx[0] * z[0] + wx[1] * z[1] + wx[2] * z[2] + wx[3] * z[3],
                )
            } else {
                let mut r = (0.0, 0.0, 0.0);
                for c in 0..4 {
                    let i = oyz + sx.off[c];
                    r.0 += wx[c] * ux[i];
                    r.1 += wx[c] * uy[i];
                    r.2 += wx[c] * uz[i];
                }
                r
            };
            u[0] += wyz * rx;
            u[1] += wyz * ry;
            u[2] += wyz * rz;
        }
    }
    u
}

/// Interpolates the velocity U(X) = Σ_nodes δ(x − X) u(x) (Δx/Δt) at each marker from the node
/// arrays ux, uy, uz into `out[m]` (overwritten; entries beyond the marker count untouched).
/// Exact for a constant field away from walls; a linear field has the first-moment error
/// (module docs). Parallel over markers; bit-identical for any thread count.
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
    check_args(
        grid,
        w,
        "velocity",
        [ux.len(), uy.len(), uz.len()],
        out.len(),
    );
    let dst = OutPtr(out.as_mut_ptr());
    w.stencils[..w.len]
        .par_iter()
        .zip(w.order[..w.len].par_iter())
        .with_min_len(256)
        .for_each(|(st, &m)| {
            let u = interpolate_one(st, ux, uy, uz);
            // SAFETY: `order` is a permutation of 0..len and out.len() ≥ len (checked), so
            // every element is written by exactly one task.
            unsafe { *dst.get().add(m as usize) = u };
        });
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
    check_args(
        grid,
        w,
        "velocity",
        [ux.len(), uy.len(), uz.len()],
        out.len(),
    );
    for (st, &m) in w.stencils[..w.len].iter().zip(&w.order[..w.len]) {
        out[m as usize] = interpolate_one(st, ux, uy, uz);
    }
}
