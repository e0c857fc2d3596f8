//! [`IbmWeights`]: the kernel weights of all markers for one step, sorted by the cell of their
//! stencil base, the chunk partition that spreading runs in parallel over, and the clearing
//! masks (module docs of [`super`], "Data layout and order", "Parallel spreading").

use super::simd::{floor_i64, simd_supported, sin_cos_quarter};
use super::stencils::{WeightsCtx, sort_keys};
use super::{Geo, IbmGrid, Stencil, SyncPtr};
use rayon::prelude::*;
use std::ops::Range;

/// A chunk of the spreading partition has at least this many base planes: a marker touches its
/// base plane and the next 3, so chunks c and c + 2 (same colour) never share a plane.
const MIN_CHUNK_PLANES: usize = 3;

/// The partition aims at about this many markers per chunk (more chunks balance 2 threads
/// better; each chunk is one rayon task).
const MARKERS_PER_CHUNK: usize = 512;

/// At most this many chunks.
pub(super) const MAX_CHUNKS: usize = 64;

/// Markers per block of the parallel sort-key pass (a fixed size, so the blocks do not depend
/// on the thread count).
const SORT_BLOCK: usize = 4096;

/// Kernel weights of all markers for one step: for each marker, in sorted order, the base node
/// (x₀, y₀, z₀) of its 4×4×4 stencil and the 3×4 weights φ, plus the spreading partition and
/// the clearing masks. Allocated once for a capacity and reused every step.
#[derive(Clone, Debug)]
pub struct IbmWeights {
    pub(super) grid: Option<IbmGrid>,
    pub(super) len: usize,
    /// Markers with a non-empty stencil: sorted positions 0..valid (the rest are empty).
    pub(super) valid: usize,
    /// Whether the AVX2 + FMA kernels are used.
    pub(super) simd: bool,
    /// Sort keys of each marker (input order): base plane z₀ (nz if the stencil is empty),
    /// row y₀ and x₀, clamped into the lattice.
    keys: Vec<[u32; 3]>,
    /// Sort buffer (marker indices).
    scratch: Vec<u32>,
    /// Marker indices in sorted order: by z₀, y₀, x₀, index; the empty stencils last.
    pub(super) order: Vec<u32>,
    /// Stencils in sorted order: `stencils[k]` belongs to marker `order[k]` (k < valid).
    pub(super) stencils: Vec<Stencil>,
    /// Start of base plane z in sorted order (nz + 2 entries: \[nz\] = valid, \[nz + 1\] = len).
    pub(super) plane_start: Vec<u32>,
    /// Per sort block the marker count, then the write cursor, of each plane (nz + 1 each).
    block_hist: Vec<u32>,
    /// Per chunk the counting-sort table of its x₀ pass (nx + 1 each).
    x_hist: Vec<u32>,
    /// Per chunk the counting-sort table of its (z₀, y₀) pass: chunk c with planes zs..ze uses
    /// zs·ny + c .. ze·ny + c + 1.
    row_hist: Vec<u32>,
    /// Chunk boundaries as z planes (chunk c has base planes chunk_plane\[c\] .. \[c + 1\]).
    chunk_plane: Vec<u32>,
    /// Per (z, y) bucket the x nodes covered by its markers' stencils, ⌈nx/64⌉ words each.
    pub(super) masks: Vec<u64>,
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
    /// effect at the next [`compute`](Self::compute), [`spread`](super::spread),
    /// [`interpolate`](super::interpolate); results of the two differ by round-off.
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
    /// per axis, the clearing masks) chunk by chunk in parallel, so that
    /// [`spread`](super::spread), [`interpolate`](super::interpolate) and
    /// [`clear_spread`](super::clear_spread) stream through them (module docs of [`super`]).
    /// Periodic axes wrap the position; on non-periodic axes nodes outside the lattice are
    /// dropped. A non-finite coordinate gives an empty stencil. Allocates nothing once the
    /// capacity and the sort and mask tables are large enough (the tables are sized on the
    /// first call for a grid).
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
    pub(super) fn chunk_range(&self, c: usize) -> Range<usize> {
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
