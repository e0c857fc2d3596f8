//! A per-node force density for the immersed-boundary coupling: the uniform body force f plus the
//! membrane forces spread to the lattice (SPEC.md §4), both in force per lattice cell
//! (ρ₀ Δx⁴/Δt² per Δx³ in lattice units). It feeds Guo's forcing term in the kernel.

use crate::kernel::ForceDensity;
use crate::lanes::Lanes;

/// Spread membrane force density per node, one array per axis (node order (z, y, x)).
#[derive(Debug, Clone, Default)]
pub struct ForceField {
    /// f_x per node.
    pub fx: Vec<f64>,
    /// f_y per node.
    pub fy: Vec<f64>,
    /// f_z per node.
    pub fz: Vec<f64>,
}

impl ForceField {
    /// A zero field over `nodes` nodes.
    pub fn zeros(nodes: usize) -> ForceField {
        ForceField {
            fx: vec![0.0; nodes],
            fy: vec![0.0; nodes],
            fz: vec![0.0; nodes],
        }
    }

    /// Sets every node to zero.
    pub fn clear(&mut self) {
        self.fx.fill(0.0);
        self.fy.fill(0.0);
        self.fz.fill(0.0);
    }
}

/// Body force plus a spread field: F(node) = body + field(node).
pub struct BodyPlusField<'a> {
    /// Uniform body force f.
    pub body: [f64; 3],
    /// The spread field.
    pub field: &'a ForceField,
}

impl ForceDensity for BodyPlusField<'_> {
    #[inline(always)]
    fn at<const L: usize>(&self, node: usize) -> [Lanes<L>; 3] {
        let load = |a: &[f64], b: f64| {
            let mut v = [b; L];
            // The kernel only asks for nodes node..node+L inside the lattice.
            for (l, x) in v.iter_mut().enumerate() {
                *x += a[node + l];
            }
            Lanes(v)
        };
        [
            load(&self.field.fx, self.body[0]),
            load(&self.field.fy, self.body[1]),
            load(&self.field.fz, self.body[2]),
        ]
    }
}
