//! Initial arrangement of the capsules (SPEC.md §1: N monodisperse capsules randomly placed in the
//! inlet region, no overlap).
//!
//! Random sequential addition: centres are drawn uniformly, one capsule after the other, and a
//! candidate is kept when its sphere of radius r keeps a surface gap of at least `min_gap` to every
//! capsule placed so far (centre distance ≥ 2r + gap), to the channel walls and to the
//! constriction blocks (distance from the centre ≥ r + gap, with the boundaries of
//! [`crate::repulsion::Walls`]: walls half a node outside the outermost fluid nodes). The whole
//! sphere lies in the slab `placement.region_z` along z (centre z ∈ [z_min + r, z_max − r]) and
//! anywhere in the cross-section in x and y. A periodic z does not wrap the placement (the
//! region is a slab), but overlap tests use the minimum image along periodic axes, so that a
//! region spanning the whole period cannot create overlaps through the periodic boundary.
//!
//! Each capsule gets a bounded number of attempts; when one does not fit, the arrangement is
//! restarted (continuing the same random stream, so the result still depends only on the seed)
//! up to a bounded number of times, and the error reports the best count reached. All lengths in
//! lattice units.
//!
//! Capacity: the paper's inlet (z ∈ [0, 100] of the 50 × 15 channel, r = 4, gap 1; centres
//! x ∈ [4.5, 44.5], y ∈ [4.5, 9.5], z ∈ [4, 96], so the capsules form a single, slightly
//! staggered layer across y) takes 39–43 capsules in one arrangement (8 seeds, 20 000 attempts
//! per capsule): the paper's 38 fit, but close to the random-addition jamming limit.

use nalgebra::Vector3;
use protocol::scene::Scene;

use crate::repulsion::{RepulsionError, Walls};

/// SplitMix64 (Steele, Lea & Flood 2014): a 64-bit generator used to expand one seed into the
/// state of [`Rng`]; also a fine generator on its own for small jobs.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SplitMix64 {
    state: u64,
}

impl SplitMix64 {
    /// The generator started from `seed`.
    pub fn new(seed: u64) -> SplitMix64 {
        SplitMix64 { state: seed }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

/// xoshiro256** (Blackman & Vigna 2018), seeded through [`SplitMix64`]: the project's small,
/// reproducible random generator (no external crate). The same seed gives the same stream on
/// every platform.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rng {
    s: [u64; 4],
}

impl Rng {
    /// The generator for `seed` (any value, 0 included).
    pub fn new(seed: u64) -> Rng {
        let mut sm = SplitMix64::new(seed);
        Rng {
            s: [sm.next_u64(), sm.next_u64(), sm.next_u64(), sm.next_u64()],
        }
    }

    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        let result = self.s[1].wrapping_mul(5).rotate_left(7).wrapping_mul(9);
        let t = self.s[1] << 17;
        self.s[2] ^= self.s[0];
        self.s[3] ^= self.s[1];
        self.s[1] ^= self.s[2];
        self.s[0] ^= self.s[3];
        self.s[2] ^= t;
        self.s[3] = self.s[3].rotate_left(45);
        result
    }

    /// Uniform in [0, 1) with 53 random bits.
    pub fn next_f64(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// Uniform in [lo, hi) (lo when hi ≤ lo).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        if hi > lo {
            lo + (hi - lo) * self.next_f64()
        } else {
            lo
        }
    }

    /// Uniform integer in [0, n) (0 when n = 0), without modulo bias worth noticing for n ≪ 2⁶⁴
    /// (Lemire's multiply-shift).
    pub fn below(&mut self, n: u64) -> u64 {
        ((self.next_u64() as u128 * n as u128) >> 64) as u64
    }
}

/// Budget of the random sequential addition.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PlacementOptions {
    /// Candidate centres drawn for one capsule before the arrangement is given up.
    pub attempts_per_capsule: u64,
    /// Fresh arrangements tried after the first one fails.
    pub restarts: u32,
}

impl Default for PlacementOptions {
    /// 20 000 candidates per capsule, 50 restarts.
    fn default() -> Self {
        PlacementOptions {
            attempts_per_capsule: 20_000,
            restarts: 50,
        }
    }
}

/// Why the capsules could not be placed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlacementError {
    /// The scene has no `[capsules]` table.
    #[error("the scene has no [capsules] table: nothing to place")]
    NoCapsules,
    /// The geometry could not be read.
    #[error(transparent)]
    Geometry(#[from] RepulsionError),
    /// Even one capsule does not fit the cross-section or the region.
    #[error(
        "a capsule of radius {radius} with gap {gap} does not fit: centres would need {axis} ∈ [{lo}, {hi}] (region z ∈ [{z_min}, {z_max}], channel {width} × {height}); enlarge the region or reduce radius/gap"
    )]
    NoRoom {
        /// r.
        radius: f64,
        /// min_gap.
        gap: f64,
        /// The axis without room.
        axis: &'static str,
        /// Lowest allowed centre coordinate.
        lo: f64,
        /// Highest allowed centre coordinate.
        hi: f64,
        /// Region start.
        z_min: f64,
        /// Region end.
        z_max: f64,
        /// W.
        width: usize,
        /// H.
        height: usize,
    },
    /// Random sequential addition ran out of attempts.
    #[error(
        "only {placed} of {count} capsules of radius {radius} fit in region z ∈ [{z_min}, {z_max}] with gap {gap} after {attempts} attempts ({arrangements} arrangements); enlarge the region or reduce count/gap"
    )]
    Overcrowded {
        /// Most capsules placed in one arrangement.
        placed: usize,
        /// N asked for.
        count: usize,
        /// r.
        radius: f64,
        /// min_gap.
        gap: f64,
        /// Region start.
        z_min: f64,
        /// Region end.
        z_max: f64,
        /// Candidate centres drawn in all.
        attempts: u64,
        /// Arrangements tried (1 + restarts).
        arrangements: u32,
    },
}

/// Capsule centres for `scene` (N = `capsules.count`, radius r, `placement.region_z`, `min_gap`,
/// `seed`), with [`PlacementOptions::default`].
pub fn place_capsules(scene: &Scene) -> Result<Vec<Vector3<f64>>, PlacementError> {
    place_capsules_with(scene, &PlacementOptions::default())
}

/// [`place_capsules`] with an explicit attempt budget.
pub fn place_capsules_with(
    scene: &Scene,
    options: &PlacementOptions,
) -> Result<Vec<Vector3<f64>>, PlacementError> {
    let caps = scene.capsules.as_ref().ok_or(PlacementError::NoCapsules)?;
    if let Some(centres) = &caps.placement.centres {
        return Ok(centres
            .iter()
            .map(|c| Vector3::new(c[0], c[1], c[2]))
            .collect());
    }
    let walls = Walls::from_scene(scene)?;
    let g = &scene.geometry;
    let (r, gap, count) = (caps.radius, caps.placement.min_gap, caps.count);
    let [z_min, z_max] = caps.placement.region_z.unwrap_or([0.0, g.length as f64]);
    let clearance = r + gap;
    let size = walls.size();
    let periodic = walls.periodic();

    // Sampling box of the centres: the cross-section less the wall clearance on bounded axes,
    // the slab less one radius at each end along z.
    let mut lo = [0.0f64; 3];
    let mut hi = [0.0f64; 3];
    for a in 0..2 {
        if periodic[a] {
            (lo[a], hi[a]) = (-0.5, size[a] - 0.5);
        } else {
            (lo[a], hi[a]) = (-0.5 + clearance, size[a] - 0.5 - clearance);
        }
    }
    (lo[2], hi[2]) = (z_min + r, z_max - r);
    for (a, name) in ["x", "y", "z"].iter().enumerate() {
        if !(lo[a].is_finite() && hi[a].is_finite()) || lo[a] > hi[a] {
            return Err(PlacementError::NoRoom {
                radius: r,
                gap,
                axis: name,
                lo: lo[a],
                hi: hi[a],
                z_min,
                z_max,
                width: g.width,
                height: g.height,
            });
        }
    }

    let wrap = |a: usize, d: f64| {
        if periodic[a] {
            d - size[a] * (d / size[a]).round()
        } else {
            d
        }
    };
    let min_centre_distance2 = (2.0 * r + gap) * (2.0 * r + gap);
    let mut rng = Rng::new(caps.placement.seed.unwrap_or(0));
    let mut centres: Vec<Vector3<f64>> = Vec::with_capacity(count);
    let mut best = 0usize;
    let mut attempts = 0u64;
    for _arrangement in 0..=options.restarts {
        centres.clear();
        'capsule: while centres.len() < count {
            for _ in 0..options.attempts_per_capsule {
                attempts += 1;
                let c = Vector3::new(
                    rng.uniform(lo[0], hi[0]),
                    rng.uniform(lo[1], hi[1]),
                    rng.uniform(lo[2], hi[2]),
                );
                if walls.distance(&c, clearance).is_some() {
                    continue;
                }
                let free = centres.iter().all(|o| {
                    let d = c - o;
                    let (dx, dy, dz) = (wrap(0, d.x), wrap(1, d.y), wrap(2, d.z));
                    dx * dx + dy * dy + dz * dz >= min_centre_distance2
                });
                if free {
                    centres.push(c);
                    continue 'capsule;
                }
            }
            break;
        }
        if centres.len() == count {
            return Ok(centres);
        }
        best = best.max(centres.len());
    }
    Err(PlacementError::Overcrowded {
        placed: best,
        count,
        radius: r,
        gap,
        z_min,
        z_max,
        attempts,
        arrangements: options.restarts.saturating_add(1),
    })
}
