//! Four-lane f64 arithmetic for the kernels ([`Simd`]: [`Portable`] plain arrays, or [`Avx2`]
//! with fused multiply–add behind run-time detection) and the libm-free ⌊X⌋ and
//! (sin a, cos a), a = π·frac/2, that the stencil weights φ are made of (module docs of
//! [`super`], "The one-sin-one-cos identity").

/// Whether this CPU runs the AVX2 + FMA kernels.
pub(super) fn simd_supported() -> bool {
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
pub(super) fn floor_i64(p: f64) -> i64 {
    let t = p as i64;
    if (t as f64) > p {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// (sin a, cos a) for a = π·frac/2, frac ∈ [0, 1), to a few ulp without libm: with
/// b = a − π/4 = π(frac − ½)/2 ∈ [−π/4, π/4), Taylor series of sin b (to b¹⁵) and cos b (to b¹⁶)
/// (truncation < 5·10⁻¹⁷), then sin a = (sin b + cos b)/√2, cos a = (cos b − sin b)/√2.
#[inline]
pub(super) fn sin_cos_quarter(frac: f64) -> (f64, f64) {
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
pub(super) trait Simd: Copy {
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
pub(super) struct Portable;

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
pub(super) struct Avx2;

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
pub(super) fn sin_cos_quarter4<S: Simd>(frac: S::V) -> (S::V, S::V) {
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
