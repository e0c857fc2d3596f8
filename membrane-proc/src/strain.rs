//! In-plane (shear and dilation) elasticity of the membrane: interchangeable strain laws and the
//! finite-element forces they give on a linear triangle mesh (SPEC.md §3).
//!
//! A strain law is a surface energy density w(I₁, I₂) per unit **reference** area (lattice units:
//! energy per lattice unit²) in the invariants of the principal stretches λ₁, λ₂,
//!
//! I₁ = λ₁² + λ₂² − 2,  I₂ = λ₁²λ₂² − 1,
//!
//! both zero in the reference state (I₂ + 1 = (A/A₀)² is the squared area ratio).
//!
//! **Modulus convention.** κ_s (`shear_modulus`) is the surface shear modulus G_s, the paper's
//! κ_s: both laws below give w ≈ κ_s γ²/2 for a small simple shear γ. Krüger's thesis and
//! Ramanujan & Pozrikidis (1998) write the neo-Hookean law as W = (E_s/6)(…) with the surface
//! Young-type modulus E_s = 3κ_s, so their capillary numbers Ca_E = μγ̇r/E_s are 3× smaller than
//! ours (Ca = μγ̇r/κ_s) for the same capsule.
//!
//! Small-deformation moduli (checked in `tests/strain_volume.rs`): shear κ_s for both laws; area
//! dilation K (w ≈ (K/2)(ΔA/A₀)²) K = 3κ_s for neo-Hookean and K = κ_s(1 + 2C) for Skalak, so
//! Skalak with C = 1 has the same small-strain response as neo-Hookean and a large C makes the
//! membrane nearly area-incompressible (the red-blood-cell choice).

use nalgebra::{Matrix2, Matrix3x2, Vector3};

use crate::reference::Reference;

/// A hyperelastic in-plane strain law w(I₁, I₂) (energy per reference area, lattice units).
///
/// Object safe, so a law can be picked at run time (`&dyn StrainLaw`); `Sync` so one law can
/// serve many capsules on many threads.
pub trait StrainLaw: Sync {
    /// The energy density w(I₁, I₂) per unit reference area.
    fn energy_density(&self, i1: f64, i2: f64) -> f64;
    /// (∂w/∂I₁, ∂w/∂I₂), the derivatives the forces need.
    fn derivatives(&self, i1: f64, i2: f64) -> (f64, f64);
    /// A short name for logs and output files ("neo-Hookean", "Skalak").
    fn name(&self) -> &'static str;
}

/// The neo-Hookean membrane of the paper (SPEC.md §3):
/// w = (κ_s/2)[I₁ − 1 + 1/(I₂ + 1)], zero in the reference state (I₁ = I₂ = 0).
///
/// `shear_modulus` is κ_s = G_s (lattice units: energy per lattice unit²); the literature's
/// E_s = 3κ_s, i.e. this is W = (E_s/6)[I₁ − 1 + 1/(I₂+1)] of Krüger and of Ramanujan &
/// Pozrikidis. Strain-softening under large area dilation; singular (w → ∞) as a triangle
/// collapses (I₂ → −1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NeoHookean {
    /// κ_s, the surface shear modulus G_s (lattice units).
    pub shear_modulus: f64,
}

impl NeoHookean {
    /// Small-strain area-dilation modulus K = 3κ_s (w ≈ (K/2)(ΔA/A₀)² for small isotropic
    /// stretch), lattice units.
    pub fn area_modulus(&self) -> f64 {
        3.0 * self.shear_modulus
    }
}

impl StrainLaw for NeoHookean {
    fn energy_density(&self, i1: f64, i2: f64) -> f64 {
        // −1 + 1/(I₂+1) = −I₂/(I₂+1): the same w without the cancellation near the reference state.
        0.5 * self.shear_modulus * (i1 - i2 / (i2 + 1.0))
    }

    fn derivatives(&self, _i1: f64, i2: f64) -> (f64, f64) {
        let j2 = i2 + 1.0;
        (
            0.5 * self.shear_modulus,
            -0.5 * self.shear_modulus / (j2 * j2),
        )
    }

    fn name(&self) -> &'static str {
        "neo-Hookean"
    }
}

/// The Skalak membrane (SPEC.md §3, in the G_s convention):
/// w = (κ_s/4)(I₁² + 2I₁ − 2I₂ + C I₂²).
///
/// `shear_modulus` is κ_s = G_s (lattice units; the literature's E_s = 3κ_s); `c` is the
/// dimensionless area-dilation parameter C: the small-strain area modulus is κ_s(1 + 2C), so C = 1
/// matches neo-Hookean at small strain and C ≫ 1 approaches an area-incompressible membrane.
/// Strain-hardening.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Skalak {
    /// κ_s, the surface shear modulus G_s (lattice units).
    pub shear_modulus: f64,
    /// C, the dimensionless area-dilation parameter.
    pub c: f64,
}

impl Skalak {
    /// Small-strain area-dilation modulus K = κ_s(1 + 2C) (w ≈ (K/2)(ΔA/A₀)² for small isotropic
    /// stretch), lattice units.
    pub fn area_modulus(&self) -> f64 {
        self.shear_modulus * (1.0 + 2.0 * self.c)
    }
}

impl StrainLaw for Skalak {
    fn energy_density(&self, i1: f64, i2: f64) -> f64 {
        0.25 * self.shear_modulus * (i1 * i1 + 2.0 * i1 - 2.0 * i2 + self.c * i2 * i2)
    }

    fn derivatives(&self, i1: f64, i2: f64) -> (f64, f64) {
        (
            0.5 * self.shear_modulus * (i1 + 1.0),
            0.5 * self.shear_modulus * (self.c * i2 - 1.0),
        )
    }

    fn name(&self) -> &'static str {
        "Skalak"
    }
}

/// The deformation gradient F = Ds Dm⁻¹ (3×2, dimensionless) of triangle `t`, with
/// Ds = [x₁ − x₀, x₂ − x₀] the current edge matrix.
#[inline]
fn deformation_gradient(
    reference: &Reference,
    positions: &[Vector3<f64>],
    t: usize,
) -> Matrix3x2<f64> {
    let [a, b, c] = reference.triangles[t];
    let x0 = positions[a as usize];
    let ds = Matrix3x2::from_columns(&[positions[b as usize] - x0, positions[c as usize] - x0]);
    ds * reference.shape_inverse[t]
}

/// The invariants (I₁, I₂) = (tr C − 2, det C − 1) of triangle `t` in `positions`, with C = FᵀF the
/// right Cauchy–Green tensor of the deformation gradient F = Ds Dm⁻¹; I₁ = λ₁² + λ₂² − 2 and
/// I₂ = λ₁²λ₂² − 1 (I₂ + 1 = (A/A₀)²). For health checks and tests.
///
/// # Panics
/// If `t` is not a triangle of `reference` or `positions` lacks one of its nodes.
pub fn triangle_invariants(
    reference: &Reference,
    positions: &[Vector3<f64>],
    t: usize,
) -> (f64, f64) {
    let f = deformation_gradient(reference, positions, t);
    let c = f.transpose() * f;
    (c.trace() - 2.0, c.determinant() - 1.0)
}

/// Adds the strain forces F_i = −∂E/∂x_i of E = Σ_t A₀,t w(I₁, I₂) to `forces`; returns E.
///
/// Krüger's linear-triangle FEM (SPEC.md §3), written with the deformation gradient: for each
/// triangle, Ds = [x₁ − x₀, x₂ − x₀] (3×2, current edges), F = Ds Dm⁻¹ (3×2), C = FᵀF (2×2),
/// λ₁² + λ₂² = tr C and λ₁²λ₂² = det C. With ∂trC/∂F = 2F and ∂detC/∂F = 2 det(C) F C⁻¹
/// (= 2 F adj C, used so a collapsing triangle stays finite),
/// ∂E_t/∂Ds = A₀ (w₁ ∂trC/∂F + w₂ ∂detC/∂F) Dm⁻ᵀ, w_k = ∂w/∂I_k; its columns, negated, are the
/// forces on nodes 1 and 2, and node 0 gets minus their sum. Because w depends only on the
/// invariants of C, which do not change under a rigid rotation of the current triangle, this is
/// exactly the classical procedure of rotating each triangle into its plane and differentiating
/// there, without the explicit rotation; the forces lie in the current triangle's plane and sum,
/// with their torques, to zero per triangle.
///
/// Units: positions in lattice units, w in energy per lattice unit², so E is in lattice energy
/// units and the forces in lattice force units. No allocation.
///
/// # Panics
/// If `positions` or `forces` is shorter than `reference.node_count`.
pub fn add_strain_forces<L: StrainLaw + ?Sized>(
    law: &L,
    reference: &Reference,
    positions: &[Vector3<f64>],
    forces: &mut [Vector3<f64>],
) -> f64 {
    reference.assert_fits("add_strain_forces", positions.len(), forces.len());
    let mut energy = 0.0;
    for (t, (&[a, b, c], (dm_inv, &a0))) in reference
        .triangles
        .iter()
        .zip(reference.shape_inverse.iter().zip(&reference.area))
        .enumerate()
    {
        let f = deformation_gradient(reference, positions, t);
        let cg = f.transpose() * f;
        let det_c = cg.determinant();
        let (i1, i2) = (cg.trace() - 2.0, det_c - 1.0);
        energy += a0 * law.energy_density(i1, i2);
        let (w1, w2) = law.derivatives(i1, i2);
        // det(C) C⁻¹ = adj C for a 2×2 matrix.
        let adj_c = Matrix2::new(cg[(1, 1)], -cg[(0, 1)], -cg[(1, 0)], cg[(0, 0)]);
        let p = f * (2.0 * w1) + f * adj_c * (2.0 * w2);
        let g = p * dm_inv.transpose() * a0;
        let g1: Vector3<f64> = g.column(0).into_owned();
        let g2: Vector3<f64> = g.column(1).into_owned();
        forces[a as usize] += g1 + g2;
        forces[b as usize] -= g1;
        forces[c as usize] -= g2;
    }
    energy
}
