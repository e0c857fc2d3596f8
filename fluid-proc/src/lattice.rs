//! The lattice: its extent, which axes are periodic, and which nodes are solid.
//!
//! Node (x, y, z) has index (z·ny + y)·nx + x: x is the fastest axis, so a z-y row of nodes is
//! contiguous, matching the (z, y, x) field layout of the output.
//!
//! Walls sit half a node outside the outermost fluid nodes of every non-periodic axis (at
//! −½ and n − ½ in node coordinates). They are at rest, except that the two walls bounding y may
//! slide along themselves ([`WallMotion`]) to impose simple shear.

use protocol::scene::{Axis, ConstrictionBlocks, Scene};

/// Extent, periodicity and solid mask of a lattice.
#[derive(Debug, Clone, PartialEq)]
pub struct Lattice {
    /// Nodes along x (width W).
    pub nx: usize,
    /// Nodes along y (height H).
    pub ny: usize,
    /// Nodes along z (length L, flow direction).
    pub nz: usize,
    /// Periodic axes (x, y, z); a non-periodic axis is closed by half-way bounce-back walls.
    pub periodic: [bool; 3],
    /// `true` for solid nodes (constriction blocks), indexed by node. Solid nodes are at rest.
    pub solid: Vec<bool>,
    /// Velocities of the two y walls; `None`: every wall at rest (plain half-way bounce-back,
    /// and no extra work in the kernel).
    pub moving_walls: Option<WallMotion>,
}

/// Tangential motion of the walls bounding the y axis, at y = −½ (`y_min`) and y = ny − ½
/// (`y_max`), imposed by half-way bounce-back with Ladd's wall-velocity correction: a population
/// j whose pull source x − e_j lies beyond a moving wall gets
/// f_j(x) = f*_ī(x) + 2 w_j ρ₀ (e_j·u_w)/c_s² = f*_ī(x) + 6 w_j ρ₀ (e_j·u_w), with ī = opp(j).
///
/// Only meaningful when y is not periodic. x walls, z walls and solid nodes stay at rest. A
/// diagonal link whose source lies beyond both a y wall and an x wall (a channel edge) takes the
/// y wall's velocity, so every node next to a y wall gets the full set of five corrections, which
/// sum to zero for a tangential u_w: mass is conserved exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallMotion {
    /// u_w of the wall at y = −½, (u_x, u_y, u_z) in lattice units (Δx/Δt); u_y should be 0.
    pub y_min: [f64; 3],
    /// u_w of the wall at y = ny − ½, (u_x, u_y, u_z) in lattice units; u_y should be 0.
    pub y_max: [f64; 3],
    /// ρ₀: reference density of the correction (the scene's `fluid.density`), lattice units.
    pub rho0: f64,
}

impl Lattice {
    /// An open box of nx × ny × nz fluid nodes, all walls at rest.
    pub fn open_box(nx: usize, ny: usize, nz: usize, periodic: [bool; 3]) -> Lattice {
        Lattice {
            nx,
            ny,
            nz,
            periodic,
            solid: vec![false; nx * ny * nz],
            moving_walls: None,
        }
    }

    /// The same lattice with the y walls moving: u_w = `y_min` at y = −½ and `y_max` at
    /// y = ny − ½ (lattice units), correction density ρ₀ = `rho0` (see [`WallMotion`]).
    pub fn with_moving_walls(mut self, y_min: [f64; 3], y_max: [f64; 3], rho0: f64) -> Lattice {
        self.moving_walls = Some(WallMotion { y_min, y_max, rho0 });
        self
    }

    /// The same lattice with the constriction's solid nodes `blocks` marked solid over the full
    /// height (x in [`ConstrictionBlocks::x_ranges`], z in [`ConstrictionBlocks::z_range`]);
    /// `blocks.channel_width` must be `nx` and the blocks must lie within `nz`.
    pub fn with_constriction(mut self, blocks: &ConstrictionBlocks) -> Lattice {
        let [low_x, high_x] = blocks.x_ranges();
        for z in blocks.z_range() {
            for y in 0..self.ny {
                for x in low_x.clone().chain(high_x.clone()) {
                    let i = self.index(x, y, z);
                    self.solid[i] = true;
                }
            }
        }
        self
    }

    /// The lattice of a validated scene: channel plus constriction blocks (opening centred in x),
    /// and the y walls' motion of `geometry.moving_walls` with ρ₀ = `fluid.density`.
    pub fn from_scene(scene: &Scene) -> Lattice {
        let g = &scene.geometry;
        let periodic = [
            g.periodic.contains(&Axis::X),
            g.periodic.contains(&Axis::Y),
            g.periodic.contains(&Axis::Z),
        ];
        let mut lattice = Lattice::open_box(g.width, g.height, g.length, periodic);
        if let Ok(Some(blocks)) = ConstrictionBlocks::of_scene(scene) {
            lattice = lattice.with_constriction(&blocks);
        }
        lattice.moving_walls = g.moving_walls.as_ref().map(|m| WallMotion {
            y_min: m.y_min,
            y_max: m.y_max,
            rho0: scene.fluid.density,
        });
        lattice
    }

    /// Number of nodes nx·ny·nz.
    pub fn len(&self) -> usize {
        self.nx * self.ny * self.nz
    }

    /// `true` if the lattice has no nodes.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Linear index of node (x, y, z).
    #[inline]
    pub fn index(&self, x: usize, y: usize, z: usize) -> usize {
        (z * self.ny + y) * self.nx + x
    }

    /// Number of fluid (non-solid) nodes.
    pub fn fluid_count(&self) -> usize {
        self.solid.iter().filter(|s| !**s).count()
    }

    /// The node reached from (x, y, z) by the offset (dx, dy, dz), wrapping periodic axes;
    /// `None` if that crosses a wall or lands on a solid node.
    pub fn neighbour(&self, x: usize, y: usize, z: usize, d: [i32; 3]) -> Option<usize> {
        let x = wrap(x, d[0], self.nx, self.periodic[0])?;
        let y = wrap(y, d[1], self.ny, self.periodic[1])?;
        let z = wrap(z, d[2], self.nz, self.periodic[2])?;
        let i = self.index(x, y, z);
        (!self.solid[i]).then_some(i)
    }
}

/// Coordinate c + d on an axis of n nodes: wrapped if periodic, `None` if outside otherwise.
pub fn wrap(c: usize, d: i32, n: usize, periodic: bool) -> Option<usize> {
    let v = c as i64 + d as i64;
    if (0..n as i64).contains(&v) {
        Some(v as usize)
    } else if periodic {
        Some(v.rem_euclid(n as i64) as usize)
    } else {
        None
    }
}
