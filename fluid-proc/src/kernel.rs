//! The fused stream–collide kernel: the AA pattern, one population array streamed in place.
//!
//! Physically every step is the pull step fᵢ(x) ← fᵢ*(x − eᵢ) of the post-collision
//! populations f* of the previous step, or, when x − eᵢ is a wall or a solid node, the half-way
//! bounce-back fᵢ(x) ← f_ī*(x), plus, for a wall moving at u_w (see
//! [`crate::lattice::WallMotion`]), Ladd's correction 6 wᵢ ρ₀ (eᵢ·u_w) (constants taken from the
//! run's table in the plan; rows with no such run are streamed by an instantiation of the row
//! loop without this step, so scenes without moving walls pay nothing). Then the node collides
//! (see [`crate::collision`]).
//!
//! Storage is one array A in structure of arrays, slot i of node n at `i·stride + n`, which the
//! steps use in two alternating kinds (Bailey et al. 2009, "Accelerating lattice Boltzmann fluid
//! flow simulations using graphics processors"), each reading and writing the same 19 places per
//! node, so that no place is touched by two nodes and the array is updated in place:
//! - [`StepKind::Gather`] starts from the post-collision populations in *swapped* slots,
//!   A\[ī\](x) = fᵢ*(x). Node x reads fᵢ(x) = A\[ī\](x − eᵢ) (or, bounced, A\[i\](x) = f_ī*(x)),
//!   collides, and pushes fᵢ*(x) to A\[i\](x + eᵢ) (or, when x + eᵢ is a wall, to A\[ī\](x), where
//!   it arrives bounced back as f_ī at the next step). It leaves the array *streamed*: A\[i\](x)
//!   holds the pre-collision fᵢ of the next step, less the moving-wall constants.
//! - [`StepKind::Local`] starts from the streamed array: node x reads fᵢ(x) = A\[i\](x) (plus the
//!   moving-wall constant where link i is bounced), collides, and writes fᵢ*(x) to A\[ī\](x),
//!   leaving the swapped slots again.
//!
//! Both kinds load exactly the values the pull scheme loads and collide them with the same
//! arithmetic, so the result is the same bit for bit; against a two-array pull, a step moves 19
//! values in and out of memory per node instead of 19 in, 19 out and the write-allocate reads of
//! a second array, and the populations take half the memory.
//!
//! Runs of nodes with one wall-link mask (see [`crate::plan`]) are processed `L` nodes at a time;
//! the lane count follows the SIMD level chosen at start-up (AVX2: 4 by default, AVX-512: 8 on
//! request, otherwise 2), with the same arithmetic in every case.

use rayon::prelude::*;

use crate::collision::{Relaxation, collide};
use crate::d3q19::{E, OPP, Q};
use crate::lanes::Lanes;
use crate::plan::{NO_CORRECTION, NO_ROW, Plan, RowPlan, population_stride};

/// A force density F (per lattice cell) to apply at each node.
pub trait ForceDensity: Sync {
    /// The force at nodes `node .. node + L` (consecutive along x), per axis and lane.
    fn at<const L: usize>(&self, node: usize) -> [Lanes<L>; 3];
}

/// The same force at every node (a body force).
#[derive(Debug, Clone, Copy)]
pub struct UniformForce(pub [f64; 3]);

impl ForceDensity for UniformForce {
    #[inline(always)]
    fn at<const L: usize>(&self, _node: usize) -> [Lanes<L>; 3] {
        [
            Lanes::splat(self.0[0]),
            Lanes::splat(self.0[1]),
            Lanes::splat(self.0[2]),
        ]
    }
}

/// SIMD capability used by the kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Simd {
    /// 512-bit vectors (8 f64 lanes).
    Avx512,
    /// 256-bit vectors with FMA available (4 f64 lanes).
    Avx2,
    /// Baseline (2 f64 lanes, SSE2 on x86-64).
    Baseline,
}

impl Simd {
    /// The level the kernel uses by default: AVX2 where available. AVX-512 (8 lanes) is
    /// supported but slower here: `clogsim bench`-style runs on the paper channel measured
    /// 46 MLUPS with AVX2 against 38 with AVX-512 on 2 threads (AMD EPYC, 2026-12-13).
    pub fn detect() -> Simd {
        if Simd::Avx2.supported() {
            Simd::Avx2
        } else {
            Simd::Baseline
        }
    }

    /// Whether this CPU can run the level.
    pub fn supported(self) -> bool {
        match self {
            Simd::Baseline => true,
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => {
                std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => {
                std::arch::is_x86_feature_detected!("avx512f")
                    && std::arch::is_x86_feature_detected!("avx2")
                    && std::arch::is_x86_feature_detected!("fma")
            }
            #[cfg(not(target_arch = "x86_64"))]
            _ => false,
        }
    }
}

/// Raw pointer to the population array, read and written by several threads at disjoint places.
#[derive(Clone, Copy)]
struct SharedMut(*mut f64);
// SAFETY: in a step every place of the array is read and written by exactly one node, and
// every node by exactly one task (see the module documentation and `stream_collide`).
unsafe impl Send for SharedMut {}
unsafe impl Sync for SharedMut {}

/// Destination of the macroscopic moments (ρ, uₓ, u_y, u_z), one array each of N nodes.
pub struct MomentsOut<'a> {
    /// ρ per node.
    pub rho: &'a mut [f64],
    /// uₓ per node.
    pub ux: &'a mut [f64],
    /// u_y per node.
    pub uy: &'a mut [f64],
    /// u_z per node.
    pub uz: &'a mut [f64],
}

/// Which of the two alternating AA steps to take (see the module documentation).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepKind {
    /// From swapped post-collision slots to the streamed array: reads and writes neighbours.
    Gather,
    /// From the streamed array to swapped post-collision slots: reads and writes the node only.
    Local,
}

impl StepKind {
    /// The kind of the step after this one.
    pub fn next(self) -> StepKind {
        match self {
            StepKind::Gather => StepKind::Local,
            StepKind::Local => StepKind::Gather,
        }
    }
}

struct Ctx<'a, F> {
    plan: &'a Plan,
    nx: usize,
    stride: usize,
    f: SharedMut,
    moments: [SharedMut; 4],
    force: &'a F,
    relax: Relaxation,
}

/// What a step does at each node.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Operation {
    /// Stream and collide (the LBM step).
    StreamCollide,
    /// Stream only, no arithmetic: the "copy ceiling" of the benchmark (moving-wall
    /// corrections are not added either).
    StreamOnly,
}

/// One time step of kind `kind` on the population array `f`, over all fluid nodes, in parallel
/// on the current rayon pool. With `moments`, ρ and u of every fluid node are stored too.
///
/// `f` holds 19 population arrays of `population_stride(N)` f64 each (N = nodes of the lattice
/// `plan` was built for): slot i of node k at `i·stride + k`.
///
/// Compiles the row loop for every operation, with and without moments; a caller that always
/// collides and stores the moments takes [`stream_collide_with_moments`], which compiles that
/// one (the SIMD row loops dominate the crate's build time).
///
/// # Panics
/// If the array lengths do not match the plan (a programming error, not an input error).
#[allow(clippy::too_many_arguments)]
pub fn stream_collide<F: ForceDensity>(
    plan: &Plan,
    nx: usize,
    n: usize,
    kind: StepKind,
    f: &mut [f64],
    moments: Option<MomentsOut<'_>>,
    force: &F,
    relax: Relaxation,
    op: Operation,
    simd: Simd,
) {
    let with_moments = moments.is_some();
    let ctx = context(plan, nx, n, f, moments, force, relax);
    match (op, with_moments) {
        (Operation::StreamCollide, false) => for_each_row::<true, false, F>(&ctx, kind, simd),
        (Operation::StreamCollide, true) => for_each_row::<true, true, F>(&ctx, kind, simd),
        (Operation::StreamOnly, _) => for_each_row::<false, false, F>(&ctx, kind, simd),
    }
}

/// [`stream_collide`] with [`Operation::StreamCollide`] and the moments stored: the step of a
/// coupled run, whose velocity field the membrane nodes are moved with.
///
/// # Panics
/// If the array lengths do not match the plan (a programming error, not an input error).
#[allow(clippy::too_many_arguments)]
pub fn stream_collide_with_moments<F: ForceDensity>(
    plan: &Plan,
    nx: usize,
    n: usize,
    kind: StepKind,
    f: &mut [f64],
    moments: MomentsOut<'_>,
    force: &F,
    relax: Relaxation,
    simd: Simd,
) {
    let ctx = context(plan, nx, n, f, Some(moments), force, relax);
    for_each_row::<true, true, F>(&ctx, kind, simd);
}

/// Checks the array lengths against the plan and gathers what every row needs.
fn context<'a, F: ForceDensity>(
    plan: &'a Plan,
    nx: usize,
    n: usize,
    f: &'a mut [f64],
    moments: Option<MomentsOut<'a>>,
    force: &'a F,
    relax: Relaxation,
) -> Ctx<'a, F> {
    let stride = population_stride(n);
    assert_eq!(f.len(), Q * stride, "population array");
    assert_eq!(plan.wall_links.len(), n, "plan built for another lattice");
    let moments = match moments {
        Some(m) => {
            assert!(m.rho.len() == n && m.ux.len() == n && m.uy.len() == n && m.uz.len() == n);
            [
                SharedMut(m.rho.as_mut_ptr()),
                SharedMut(m.ux.as_mut_ptr()),
                SharedMut(m.uy.as_mut_ptr()),
                SharedMut(m.uz.as_mut_ptr()),
            ]
        }
        None => [SharedMut(std::ptr::null_mut()); 4],
    };
    Ctx {
        plan,
        nx,
        stride,
        f: SharedMut(f.as_mut_ptr()),
        moments,
        force,
        relax,
    }
}

/// Every row of the plan, in parallel; `MOMENTS` only with `COLLIDE` (the moments are those
/// of the collision), and then `ctx.moments` must point at arrays of N nodes.
fn for_each_row<const COLLIDE: bool, const MOMENTS: bool, F: ForceDensity>(
    ctx: &Ctx<'_, F>,
    kind: StepKind,
    simd: Simd,
) {
    let min_rows = (4096 / ctx.nx.max(1)).max(1);
    ctx.plan
        .rows
        .par_iter()
        .with_min_len(min_rows)
        .for_each(|row| {
            // SAFETY: each place of the array belongs to one node (module documentation) and
            // each node to one row; every index touched was validated when the plan was built;
            // the SIMD variants are only called when `Simd::detect` found the feature.
            unsafe {
                match kind {
                    StepKind::Gather => dispatch::<true, COLLIDE, MOMENTS, F>(ctx, row, simd),
                    StepKind::Local => dispatch::<false, COLLIDE, MOMENTS, F>(ctx, row, simd),
                }
            }
        });
}

#[inline(always)]
unsafe fn dispatch<
    const GATHER: bool,
    const COLLIDE: bool,
    const MOMENTS: bool,
    F: ForceDensity,
>(
    ctx: &Ctx<'_, F>,
    row: &RowPlan,
    simd: Simd,
) {
    // Rows next to a moving wall take their own instantiation of the row loop; every other row
    // runs code compiled exactly as without moving walls (one test per row, none per node).
    unsafe {
        if COLLIDE && row.corrected {
            dispatch_level::<GATHER, COLLIDE, MOMENTS, true, F>(ctx, row, simd)
        } else {
            dispatch_level::<GATHER, COLLIDE, MOMENTS, false, F>(ctx, row, simd)
        }
    }
}

#[inline(always)]
unsafe fn dispatch_level<
    const GATHER: bool,
    const COLLIDE: bool,
    const MOMENTS: bool,
    const CORRECTED: bool,
    F: ForceDensity,
>(
    ctx: &Ctx<'_, F>,
    row: &RowPlan,
    simd: Simd,
) {
    unsafe {
        match simd {
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => row_avx512::<GATHER, COLLIDE, MOMENTS, CORRECTED, F>(ctx, row),
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2 => row_avx2::<GATHER, COLLIDE, MOMENTS, CORRECTED, F>(ctx, row),
            _ => update_row::<2, GATHER, COLLIDE, MOMENTS, CORRECTED, F>(ctx, row),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn row_avx512<
    const GATHER: bool,
    const COLLIDE: bool,
    const MOMENTS: bool,
    const CORRECTED: bool,
    F: ForceDensity,
>(
    ctx: &Ctx<'_, F>,
    row: &RowPlan,
) {
    unsafe { update_row::<8, GATHER, COLLIDE, MOMENTS, CORRECTED, F>(ctx, row) }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn row_avx2<
    const GATHER: bool,
    const COLLIDE: bool,
    const MOMENTS: bool,
    const CORRECTED: bool,
    F: ForceDensity,
>(
    ctx: &Ctx<'_, F>,
    row: &RowPlan,
) {
    unsafe { update_row::<4, GATHER, COLLIDE, MOMENTS, CORRECTED, F>(ctx, row) }
}

/// One row. With `CORRECTED` (a row with moving-wall runs, see [`RowPlan::corrected`]) each
/// run's correction table is looked up and, if it has one, added after the load; without it the
/// correction code is compiled out.
///
/// Build cost: this function, instantiated per step kind, operation, force type, row kind and
/// SIMD level with the collision inlined, is most of fluid-proc's compile time, so each
/// instantiation inlines one `L`-wide and one scalar node body only (the periodic-wrap nodes
/// are shared). The scalar tails of the runs stay inline: out of line they cost 6 % of the paper
/// channel's MLUPS and 28 % of a periodic box's (2026-12-21, see the README's kernel notes).
#[inline(always)]
unsafe fn update_row<
    const L: usize,
    const GATHER: bool,
    const COLLIDE: bool,
    const MOMENTS: bool,
    const CORRECTED: bool,
    F: ForceDensity,
>(
    ctx: &Ctx<'_, F>,
    row: &RowPlan,
) {
    let nx = ctx.nx;
    let s = ctx.stride;
    let row_base = row.row as usize * nx;
    // Offsets, for x = 0, of where population i is read when its link is not bounced.
    // Gather: A[ī] of the row at −eᵢ, shifted by −eᵢₓ. Local: A[i] of the node itself. (Its
    // post-collision value is written where ī was read, see `finish`.)
    let mut read = [0isize; Q];
    for i in 0..Q {
        if GATHER {
            if row.source_rows[i] != NO_ROW {
                read[i] =
                    (OPP[i] * s + row.source_rows[i] as usize * nx) as isize - E[i][0] as isize;
            }
        } else {
            read[i] = (i * s + row_base) as isize;
        }
    }
    for run in &ctx.plan.runs[row.runs.start as usize..row.runs.end as usize] {
        let (x0, x1) = (run.x0 as usize, run.x1 as usize);
        // Moving-wall constants of the run (one test per run, in corrected rows only); empty
        // when the run has none, so that adding them is a loop of no iterations.
        let correction: &[f64] = if CORRECTED && COLLIDE && run.correction != NO_CORRECTION {
            ctx.plan
                .wall_corrections
                .get(run.correction as usize)
                .map_or(&[], |c| &c[..])
        } else {
            &[]
        };
        if GATHER && run.wraps {
            for x in x0..x1 {
                unsafe { wrapping_node::<COLLIDE, MOMENTS, F>(ctx, row, row_base, x, correction) };
            }
            continue;
        }
        // A Gather step's bounced links: link i of the run (bit i) reads A[i] of the node
        // itself, so the population whose destination is across that wall, ī, is written there
        // (where it is read next step, bounced, as fᵢ). A Local step's places are the node's
        // own for every link.
        let mut from = read;
        if GATHER {
            let mut bounced = run.mask;
            while bounced != 0 {
                let i = bounced.trailing_zeros() as usize;
                bounced &= bounced - 1;
                from[i] = (i * s + row_base) as isize;
            }
        }
        // A corrected row streams all its runs with the correction step (adding an empty
        // table changes nothing): one instantiation per row kind and SIMD level.
        unsafe {
            stream_run::<L, COLLIDE, MOMENTS, CORRECTED, F>(
                ctx, &from, row_base, x0, x1, correction,
            )
        }
    }
}

/// Nodes x0..x1 of one run, `L` at a time, then the rest one by one; with
/// `CORRECT`, `correction[i]` is added to population i after the load (moving walls; an empty
/// `correction` adds nothing), otherwise `correction` is not read.
#[inline(always)]
unsafe fn stream_run<
    const L: usize,
    const COLLIDE: bool,
    const MOMENTS: bool,
    const CORRECT: bool,
    F: ForceDensity,
>(
    ctx: &Ctx<'_, F>,
    from: &[isize; Q],
    row_base: usize,
    x0: usize,
    x1: usize,
    correction: &[f64],
) {
    let mut x = x0;
    while x + L <= x1 {
        unsafe { run_nodes::<L, COLLIDE, MOMENTS, CORRECT, F>(ctx, from, row_base, x, correction) };
        x += L;
    }
    while x < x1 {
        unsafe { run_nodes::<1, COLLIDE, MOMENTS, CORRECT, F>(ctx, from, row_base, x, correction) };
        x += 1;
    }
}

/// Elements ahead of the current load that are prefetched into cache: 38 concurrent streams are
/// more than the hardware prefetchers follow.
const PREFETCH_AHEAD: usize = 64;

/// Prefetch hint: the line will be read.
#[cfg(target_arch = "x86_64")]
const FOR_READ: i32 = std::arch::x86_64::_MM_HINT_T0;
/// Prefetch hint: the line will be written.
#[cfg(target_arch = "x86_64")]
const FOR_WRITE: i32 = std::arch::x86_64::_MM_HINT_ET0;
#[cfg(not(target_arch = "x86_64"))]
const FOR_READ: i32 = 0;
#[cfg(not(target_arch = "x86_64"))]
const FOR_WRITE: i32 = 1;

/// Hints the CPU to fetch the cache line at `p` (no effect on results; `p` may be anywhere).
#[inline(always)]
fn prefetch<const HINT: i32>(p: *const f64) {
    #[cfg(target_arch = "x86_64")]
    // SAFETY: prefetching never faults, whatever the address.
    unsafe {
        std::arch::x86_64::_mm_prefetch::<HINT>(p as *const i8)
    };
    #[cfg(not(target_arch = "x86_64"))]
    let _ = p;
}

/// `L` nodes of one run starting at x: population i is read at `from[i] + x`, plus
/// `correction[i]` with `CORRECT` (the bounce-back off a moving wall; `correction` is not read
/// otherwise and may be empty), and written back, after the collision, in place (`finish`).
#[inline(always)]
unsafe fn run_nodes<
    const L: usize,
    const COLLIDE: bool,
    const MOMENTS: bool,
    const CORRECT: bool,
    F: ForceDensity,
>(
    ctx: &Ctx<'_, F>,
    from: &[isize; Q],
    row_base: usize,
    x: usize,
    correction: &[f64],
) {
    let mut f = [Lanes([0.0f64; L]); Q];
    let a = ctx.f.0 as *const f64;
    for i in 0..Q {
        // SAFETY: `Plan::new` checked that every non-bounced neighbour of the run lies in the
        // lattice without wrapping; bounced places are the run's own nodes.
        let p = unsafe { a.offset(from[i] + x as isize) };
        if L > 1 {
            prefetch::<FOR_READ>(p.wrapping_add(PREFETCH_AHEAD));
        }
        f[i] = unsafe { (p as *const Lanes<L>).read_unaligned() };
    }
    if CORRECT {
        for (fi, c) in f.iter_mut().zip(correction) {
            *fi = *fi + *c;
        }
    }
    unsafe { finish::<L, COLLIDE, MOMENTS, F>(ctx, &mut f, row_base + x, from, x as isize) };
}

/// One node of a Gather step whose neighbours wrap a periodic x edge: links marked in the plan
/// bounce back (plus the moving-wall constants of its run, `correction`, empty if none), the
/// others are read and written with the wrap. Out of line and without SIMD target features, so
/// that every level shares this one copy: scalar arithmetic is the same at every level (no
/// contraction into fused multiply–adds). Only scenes periodic along x have such nodes (two per
/// row); their Local steps take the run loop, which touches the node only.
#[inline(never)]
unsafe fn wrapping_node<const COLLIDE: bool, const MOMENTS: bool, F: ForceDensity>(
    ctx: &Ctx<'_, F>,
    row: &RowPlan,
    row_base: usize,
    x: usize,
    correction: &[f64],
) {
    let node = row_base + x;
    let s = ctx.stride;
    let nx = ctx.nx as isize;
    let mask = ctx.plan.wall_links[node];
    let a = ctx.f.0 as *const f64;
    let mut f = [Lanes([0.0f64; 1]); Q];
    let mut from = [node as isize; Q];
    for i in 1..Q {
        // Where fᵢ comes from: bounced, slot i of the node itself; otherwise slot ī of the
        // (wrapped) node at −eᵢ.
        from[i] = if mask & (1 << i) != 0 {
            (i * s + node) as isize
        } else {
            let sx = (x as isize - E[i][0] as isize).rem_euclid(nx) as usize;
            (OPP[i] * s + row.source_rows[i] as usize * ctx.nx + sx) as isize
        };
    }
    for (fi, p) in f.iter_mut().zip(from) {
        // SAFETY: a place of the lattice (the node itself, or the plan's rows and wrapped x).
        fi.0[0] = unsafe { *a.offset(p) };
    }
    for (fi, c) in f.iter_mut().zip(correction) {
        fi.0[0] += *c;
    }
    unsafe { finish::<1, COLLIDE, MOMENTS, F>(ctx, &mut f, node, &from, 0) };
}

/// Collides (if asked) `L` nodes starting at `node` and writes them back in place: fᵢ* goes to
/// `from[ī] + x`, the place ī was read from — in both step kinds, and for bounced links too, a
/// node's 19 write places are its 19 read places (module documentation), fᵢ* taking the place
/// f_ī came from.
#[inline(always)]
unsafe fn finish<const L: usize, const COLLIDE: bool, const MOMENTS: bool, F: ForceDensity>(
    ctx: &Ctx<'_, F>,
    f: &mut [Lanes<L>; Q],
    node: usize,
    from: &[isize; Q],
    x: isize,
) {
    if COLLIDE {
        let force = ctx.force.at::<L>(node);
        let m = collide(f, &force, ctx.relax);
        if MOMENTS {
            let values = [&m.rho, &m.u[0], &m.u[1], &m.u[2]];
            for (out, v) in ctx.moments.iter().zip(values) {
                for (l, x) in v.iter().enumerate() {
                    // SAFETY: node + l < N and this row is written by this task only.
                    unsafe { *out.0.add(node + l) = *x };
                }
            }
        }
    }
    let a = ctx.f.0;
    for (i, fi) in f.iter().enumerate() {
        // SAFETY: a place of this node's (module documentation), inside the array.
        let p = unsafe { a.offset(from[OPP[i]] + x) };
        if L > 1 {
            prefetch::<FOR_WRITE>(p.wrapping_add(PREFETCH_AHEAD));
        }
        unsafe { (p as *mut Lanes<L>).write_unaligned(*fi) };
    }
}
