//! The solid boundaries as the repulsion sees them (SPEC.md §3): the channel walls on the
//! non-periodic axes and the constriction blocks, their signed distances and normals, and the
//! minimum image along periodic axes (positions as in the module documentation of
//! [`super`]).

use nalgebra::Vector3;
use protocol::scene::{Axis, ConstrictionBlocks, Scene};

use super::RepulsionError;

/// A plane wall: the fluid lies where `sign · (p[axis] − position) > 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Plane {
    axis: usize,
    position: f64,
    sign: f64,
}

/// A solid axis-aligned box (a constriction block), lattice units; infinite bounds are allowed
/// (the blocks fill the full height). `open[a][0]` / `open[a][1]`: whether the low / high face
/// along axis a faces the fluid.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Block {
    /// Lower corner.
    pub lo: [f64; 3],
    /// Upper corner.
    pub hi: [f64; 3],
    /// Fluid-facing faces: `open[axis][0]` low face, `open[axis][1]` high face.
    pub open: [[bool; 2]; 3],
}

/// The solid boundaries of a scene: channel walls on the non-periodic axes and the constriction
/// blocks, plus the periodicity of the box (for minimum images).
#[derive(Debug, Clone, PartialEq)]
pub struct Walls {
    /// Box size [W, H, L] in lattice units.
    pub(super) size: [f64; 3],
    /// Periodic axes [x, y, z].
    pub(super) periodic: [bool; 3],
    planes: Vec<Plane>,
    blocks: Vec<Block>,
}

impl Walls {
    /// The boundaries of `scene`'s geometry (see the module documentation for the positions).
    pub fn from_scene(scene: &Scene) -> Result<Walls, RepulsionError> {
        let g = &scene.geometry;
        let periodic = [
            g.periodic.contains(&Axis::X),
            g.periodic.contains(&Axis::Y),
            g.periodic.contains(&Axis::Z),
        ];
        let constriction =
            ConstrictionBlocks::of_scene(scene).map_err(|p| RepulsionError::Geometry {
                field: p.field,
                value: p.value,
                allowed: p.allowed,
            })?;
        Ok(Walls::new(
            [g.width, g.height, g.length],
            periodic,
            constriction,
        ))
    }

    /// Boundaries of a W × H × L box (`size` = [W, H, L] nodes) with the given periodic axes and
    /// an optional constriction: the solid nodes of `constriction` (z ∈ [L_in, L_in + L_obst),
    /// x outside the centred opening of width D, full height), faces half-way to the fluid nodes.
    pub fn new(
        size: [usize; 3],
        periodic: [bool; 3],
        constriction: Option<ConstrictionBlocks>,
    ) -> Walls {
        let sizef = [size[0] as f64, size[1] as f64, size[2] as f64];
        let mut planes = Vec::with_capacity(6);
        for axis in 0..3 {
            if !periodic[axis] {
                planes.push(Plane {
                    axis,
                    position: -0.5,
                    sign: 1.0,
                });
                planes.push(Plane {
                    axis,
                    position: sizef[axis] - 0.5,
                    sign: -1.0,
                });
            }
        }
        let mut blocks = Vec::with_capacity(2);
        if let Some(c) = constriction
            && c.opening < c.channel_width
            && c.length > 0
        {
            let [x_lo, x_hi] = c.opening_faces();
            let (zlo, zhi, zopen) = if periodic[2] && c.length >= size[2] {
                (f64::NEG_INFINITY, f64::INFINITY, [false, false])
            } else {
                let [zlo, zhi] = c.z_faces();
                (zlo, zhi, [true, true])
            };
            let y = (f64::NEG_INFINITY, f64::INFINITY);
            blocks.push(Block {
                lo: [-0.5, y.0, zlo],
                hi: [x_lo, y.1, zhi],
                open: [[false, true], [false, false], zopen],
            });
            blocks.push(Block {
                lo: [x_hi, y.0, zlo],
                hi: [c.channel_width as f64 - 0.5, y.1, zhi],
                open: [[true, false], [false, false], zopen],
            });
        }
        Walls {
            size: sizef,
            periodic,
            planes,
            blocks,
        }
    }

    /// Box size [W, H, L] (lattice units).
    pub fn size(&self) -> [f64; 3] {
        self.size
    }

    /// Periodic axes [x, y, z].
    pub fn periodic(&self) -> [bool; 3] {
        self.periodic
    }

    /// The constriction blocks (empty without a constriction).
    pub fn blocks(&self) -> &[Block] {
        &self.blocks
    }

    /// Calls `contact(d, n)` for every boundary (each channel wall, each block) whose signed
    /// distance d from `p` is below `range`; n is the unit normal pointing from the boundary into
    /// the fluid. d ≤ 0 means `p` lies in the solid (then n points out of it through the nearest
    /// fluid-facing face). Boundaries farther than `range` cost a few comparisons.
    pub fn contacts(
        &self,
        p: &Vector3<f64>,
        range: f64,
        mut contact: impl FnMut(f64, Vector3<f64>),
    ) {
        self.indexed_contacts(p, range, |_, d, n| contact(d, n));
    }

    /// [`Walls::contacts`] with the index of each boundary (channel walls first, then the
    /// blocks; fixed for a scene).
    pub fn indexed_contacts(
        &self,
        p: &Vector3<f64>,
        range: f64,
        mut contact: impl FnMut(usize, f64, Vector3<f64>),
    ) {
        for (k, plane) in self.planes.iter().enumerate() {
            let d = plane.sign * (p[plane.axis] - plane.position);
            if d < range {
                let mut n = Vector3::zeros();
                n[plane.axis] = plane.sign;
                contact(k, d, n);
            }
        }
        for (k, block) in self.blocks.iter().enumerate() {
            if let Some((d, n)) = self.block_distance(block, p, range) {
                contact(self.planes.len() + k, d, n);
            }
        }
    }

    /// Minimum image of a displacement `v` (each periodic axis wrapped to half the period).
    pub fn minimum_image(&self, v: Vector3<f64>) -> Vector3<f64> {
        Vector3::new(self.wrap(0, v.x), self.wrap(1, v.y), self.wrap(2, v.z))
    }

    /// The nearest boundary closer than `range` to `p`: its signed distance (negative inside the
    /// solid) and the unit normal pointing into the fluid. `None` if every boundary is at least
    /// `range` away (pass `f64::INFINITY` for the nearest boundary at any distance).
    pub fn distance(&self, p: &Vector3<f64>, range: f64) -> Option<(f64, Vector3<f64>)> {
        let mut best: Option<(f64, Vector3<f64>)> = None;
        self.contacts(p, range, |d, n| {
            if best.is_none_or(|(b, _)| d < b) {
                best = Some((d, n));
            }
        });
        best
    }

    /// Minimum-image displacement component along `axis` (unchanged on a bounded axis).
    /// Antisymmetric: wrap(−d) = −wrap(d), so pair forces stay exactly equal and opposite.
    #[inline]
    pub(super) fn wrap(&self, axis: usize, d: f64) -> f64 {
        if self.periodic[axis] {
            min_image(d, self.size[axis])
        } else {
            d
        }
    }

    /// Whether the box [lo, hi] (e.g. a capsule's bounding box) lies at least `range` from every
    /// boundary, so that none of the nodes inside it can touch one. Conservative: `false` may
    /// also mean "not sure".
    pub fn box_is_clear(&self, lo: &[f64; 3], hi: &[f64; 3], range: f64) -> bool {
        for plane in &self.planes {
            let a = plane.axis;
            let nearest = if plane.sign > 0.0 { lo[a] } else { hi[a] };
            if plane.sign * (nearest - plane.position) < range {
                return false;
            }
        }
        'blocks: for block in &self.blocks {
            for a in 0..3 {
                if block.lo[a].is_finite() && block.hi[a].is_finite() {
                    let gap = if self.periodic[a] {
                        let d = min_image(
                            0.5 * (lo[a] + hi[a]) - 0.5 * (block.lo[a] + block.hi[a]),
                            self.size[a],
                        );
                        d.abs() - 0.5 * (hi[a] - lo[a]) - 0.5 * (block.hi[a] - block.lo[a])
                    } else {
                        (block.lo[a] - hi[a]).max(lo[a] - block.hi[a])
                    };
                    if gap >= range {
                        continue 'blocks;
                    }
                }
            }
            return false;
        }
        true
    }

    /// Signed distance of `p` to `block` and the normal into the fluid, if below `range`.
    fn block_distance(
        &self,
        block: &Block,
        p: &Vector3<f64>,
        range: f64,
    ) -> Option<(f64, Vector3<f64>)> {
        // Minimum image of p relative to the block centre along periodic, bounded axes: this
        // minimises each axis' outside distance independently, hence the Euclidean distance.
        let mut q = [p.x, p.y, p.z];
        let mut outside = [0.0f64; 3];
        for a in 0..3 {
            if block.lo[a].is_finite() && block.hi[a].is_finite() {
                let centre = 0.5 * (block.lo[a] + block.hi[a]);
                q[a] = centre + self.wrap(a, q[a] - centre);
            }
            let o = if q[a] < block.lo[a] {
                q[a] - block.lo[a]
            } else if q[a] > block.hi[a] {
                q[a] - block.hi[a]
            } else {
                0.0
            };
            if o.abs() >= range {
                return None;
            }
            outside[a] = o;
        }
        let o = Vector3::new(outside[0], outside[1], outside[2]);
        let d2 = o.norm_squared();
        if d2 > 0.0 {
            let d = d2.sqrt();
            return (d < range).then(|| (d, o / d));
        }
        // Inside (or on the surface): leave through the nearest fluid-facing face.
        let mut best: Option<(f64, Vector3<f64>)> = None;
        for a in 0..3 {
            for (side, depth, sign) in [(0, q[a] - block.lo[a], -1.0), (1, block.hi[a] - q[a], 1.0)]
            {
                if block.open[a][side] && best.is_none_or(|(b, _)| -depth > b) {
                    let mut n = Vector3::zeros();
                    n[a] = sign;
                    best = Some((-depth, n));
                }
            }
        }
        best
    }
}

/// Minimum image of a displacement `d` on a circle of length `l` (fast path without a libm call
/// for |d| ≤ 1.5 l); antisymmetric in d.
#[inline]
fn min_image(d: f64, l: f64) -> f64 {
    let half = 0.5 * l;
    if d > half {
        if d <= 3.0 * half {
            d - l
        } else {
            d - l * (d / l).round()
        }
    } else if d < -half {
        if d >= -3.0 * half {
            d + l
        } else {
            d - l * (d / l).round()
        }
    } else {
        d
    }
}

/// The image of position x (lattice units, Δx) inside the periodic box: each periodic axis a
/// wrapped into [0, L_a] by [`wrap_coordinate`], the other axes as they are.
#[inline(always)]
pub(super) fn wrapped_position(walls: &Walls, x: &Vector3<f64>) -> [f64; 3] {
    let mut q = [x.x, x.y, x.z];
    for (a, q) in q.iter_mut().enumerate() {
        if walls.periodic[a] {
            *q = wrap_coordinate(*q, walls.size[a]);
        }
    }
    q
}

/// A coordinate wrapped into [0, l] (l itself only through rounding) without a libm call for
/// −l ≤ x < 2l.
#[inline]
pub(super) fn wrap_coordinate(x: f64, l: f64) -> f64 {
    if (0.0..l).contains(&x) {
        x
    } else if (-l..0.0).contains(&x) {
        x + l
    } else if (l..2.0 * l).contains(&x) {
        x - l
    } else {
        x.rem_euclid(l)
    }
}
