//! The per-step work behind [`IbmWeights::compute`](super::IbmWeights::compute): sort keys (the
//! base cell (z₀, y₀, x₀) of each marker's stencil), the stable counting sorts within a chunk,
//! and the stencil weights φ four markers at a time, with the stencil placed on the lattice
//! (wrapped on periodic axes, shifted inside at walls).

#[cfg(target_arch = "x86_64")]
use super::simd::Avx2;
use super::simd::{Portable, Simd, floor_i64, sin_cos_quarter4};
use super::{Geo, Stencil, SyncPtr};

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
pub(super) fn sort_keys(simd: bool, pos: &[[f64; 3]], keys: &mut [[u32; 3]], g: &Geo) {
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

/// What the weights tasks share.
pub(super) struct WeightsCtx<'a> {
    pub(super) g: Geo,
    pub(super) positions: &'a [[f64; 3]],
    pub(super) keys: &'a [[u32; 3]],
    pub(super) plane_start: &'a [u32],
    pub(super) chunk_plane: &'a [u32],
    /// Markers sorted by plane on entry, fully sorted on exit (n elements).
    pub(super) sorted: SyncPtr<u32>,
    /// Buffer of the x₀ pass (n elements).
    pub(super) buffer: SyncPtr<u32>,
    pub(super) x_hist: SyncPtr<u32>,
    pub(super) row_hist: SyncPtr<u32>,
    pub(super) stencils: SyncPtr<Stencil>,
    /// Null unless the grid is regular.
    pub(super) masks: SyncPtr<u64>,
    pub(super) simd: bool,
}

impl WeightsCtx<'_> {
    /// Sorts chunk `c`'s markers, computes their stencils and the masks of its planes.
    ///
    /// # Safety
    /// No other thread may work on chunk `c`; `sorted`, `buffer` and `stencils` have n =
    /// `keys.len()` elements, `x_hist` MAX_CHUNKS·(nx + 1), `row_hist` nz·ny + MAX_CHUNKS and
    /// `masks` (if not null) nz·ny·words.
    pub(super) unsafe fn chunk(&self, c: usize) {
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
