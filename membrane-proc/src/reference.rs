//! The reference (stress-free) state of a capsule membrane (SPEC.md §3).
//!
//! Everything the finite-element forces need from the undeformed mesh is computed once here:
//! per triangle the inverse shape matrix Dm⁻¹ and the reference area A₀, and for the whole capsule
//! the reference area and the enclosed reference volume V₀. All lengths are in lattice units.
//!
//! A [`Reference`] depends only on the mesh (its topology and the node positions at rest), so all
//! capsules built from the same mesh and radius share one.

use nalgebra::{Matrix2, Vector3};

use crate::icosphere::Mesh;
use crate::volume;

/// Relative area below which a triangle counts as degenerate: A₀ ≤ `DEGENERATE_AREA` · ℓ², with ℓ
/// the triangle's longest edge (an equilateral triangle has A₀ = 0.433 ℓ²).
pub const DEGENERATE_AREA: f64 = 1e-10;

/// A mesh whose reference state cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReferenceError {
    /// A triangle names a node the mesh does not have.
    #[error("triangle {triangle} names node {node}, but the mesh has only {node_count} nodes")]
    NodeIndex {
        /// Index of the offending triangle.
        triangle: usize,
        /// The node index it names.
        node: u32,
        /// Number of nodes in the mesh.
        node_count: usize,
    },
    /// A node position is not finite.
    #[error("node {node} has a non-finite position {position:?}")]
    NonFinite {
        /// Index of the offending node.
        node: usize,
        /// Its position (lattice units).
        position: [f64; 3],
    },
    /// A triangle has (almost) no area, so its shape matrix Dm cannot be inverted.
    #[error(
        "triangle {triangle} is degenerate: reference area {area:e} (longest edge {longest_edge:e}); \
         its shape matrix cannot be inverted"
    )]
    Degenerate {
        /// Index of the offending triangle.
        triangle: usize,
        /// Its reference area A₀ (lattice units²).
        area: f64,
        /// Its longest edge (lattice units).
        longest_edge: f64,
    },
}

/// The per-capsule reference state: the undeformed mesh's shape data for the FEM strain forces
/// and the reference volume for the volume constraint (SPEC.md §3).
#[derive(Debug, Clone, PartialEq)]
pub struct Reference {
    /// Triangles as node indices (counter-clockwise seen from outside), copied from the mesh.
    pub triangles: Vec<[u32; 3]>,
    /// Dm⁻¹ per triangle: the inverse of the 2×2 matrix Dm whose columns are the reference edge
    /// vectors x₁ − x₀ and x₂ − x₀ expressed in an orthonormal frame (u, v) of the triangle's
    /// plane (u along x₁ − x₀, so Dm is upper triangular with a positive determinant 2A₀).
    /// Units 1/lattice units. The deformation gradient of a deformed triangle is F = Ds Dm⁻¹.
    pub shape_inverse: Vec<Matrix2<f64>>,
    /// A₀ per triangle: the reference area (lattice units²).
    pub area: Vec<f64>,
    /// Σ A₀: the capsule's reference surface area (lattice units²); 4πr² for a fine sphere.
    pub total_area: f64,
    /// V₀: the enclosed reference volume Σ x₀·(x₁×x₂)/6 (lattice units³; positive for an
    /// outward-oriented closed mesh; meaningless for an open one).
    pub volume: f64,
    /// Number of nodes of the mesh; position and force slices must be this long.
    pub node_count: usize,
}

impl Reference {
    /// Panics (naming `caller`) unless `positions` and `forces` cover the mesh's nodes: a
    /// programming error, never an input error.
    pub(crate) fn assert_fits(&self, caller: &str, positions: usize, forces: usize) {
        assert!(
            positions >= self.node_count && forces >= self.node_count,
            "{caller}: {positions} positions and {forces} forces for a mesh of {} nodes",
            self.node_count
        );
    }

    /// Builds the reference state of `mesh` taken as stress-free.
    ///
    /// Errors if a triangle names a node out of range, if a node position is not finite, or if a
    /// triangle is degenerate (A₀ ≤ [`DEGENERATE_AREA`]·ℓ², ℓ its longest edge); the error names
    /// the triangle and its area.
    pub fn new(mesh: &Mesh) -> Result<Reference, ReferenceError> {
        let node_count = mesh.nodes.len();
        for (node, p) in mesh.nodes.iter().enumerate() {
            if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()) {
                return Err(ReferenceError::NonFinite {
                    node,
                    position: [p.x, p.y, p.z],
                });
            }
        }
        let mut shape_inverse = Vec::with_capacity(mesh.triangles.len());
        let mut area = Vec::with_capacity(mesh.triangles.len());
        for (triangle, tri) in mesh.triangles.iter().enumerate() {
            if let Some(&node) = tri.iter().find(|&&n| n as usize >= node_count) {
                return Err(ReferenceError::NodeIndex {
                    triangle,
                    node,
                    node_count,
                });
            }
            let x0 = mesh.nodes[tri[0] as usize];
            let e1 = mesh.nodes[tri[1] as usize] - x0;
            let e2 = mesh.nodes[tri[2] as usize] - x0;
            let (dm, a0, longest_edge) = shape_matrix(&e1, &e2);
            let inverse = if a0 > DEGENERATE_AREA * longest_edge * longest_edge {
                dm.try_inverse()
            } else {
                None
            };
            match inverse {
                Some(inv) => shape_inverse.push(inv),
                None => {
                    return Err(ReferenceError::Degenerate {
                        triangle,
                        area: a0,
                        longest_edge,
                    });
                }
            }
            area.push(a0);
        }
        Ok(Reference {
            triangles: mesh.triangles.clone(),
            shape_inverse,
            total_area: area.iter().sum(),
            area,
            volume: volume::volume(&mesh.triangles, &mesh.nodes),
            node_count,
        })
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }
}

/// Dm (edges e₁, e₂ in the in-plane frame u = e₁/|e₁|, v = n × u), the area |e₁×e₂|/2 and the
/// longest edge of a triangle with edge vectors e₁ = x₁ − x₀, e₂ = x₂ − x₀.
fn shape_matrix(e1: &Vector3<f64>, e2: &Vector3<f64>) -> (Matrix2<f64>, f64, f64) {
    let l1 = e1.norm();
    let longest_edge = l1.max(e2.norm()).max((e2 - e1).norm());
    let normal = e1.cross(e2);
    let double_area = normal.norm();
    if !(l1 > 0.0 && double_area > 0.0) {
        return (Matrix2::zeros(), 0.5 * double_area, longest_edge);
    }
    let u = e1 / l1;
    let v = (normal / double_area).cross(&u);
    let dm = Matrix2::new(l1, e2.dot(&u), 0.0, e2.dot(&v));
    (dm, 0.5 * double_area, longest_edge)
}
