//! Analytic fully developed flow in a rectangular duct driven by a uniform body force
//! (SPEC.md §5), the reference of the duct validation.
//!
//! The duct is −a ≤ x ≤ a, −b ≤ y ≤ b (half-widths a, b), body force density f along the duct,
//! dynamic viscosity μ = ρν:
//! u(x, y) = 16a²f/(μπ³) Σ_{n odd} (−1)^((n−1)/2) n⁻³ [1 − cosh(nπy/2a)/cosh(nπb/2a)] cos(nπx/2a).

use std::f64::consts::PI;

/// Terms of the series summed; the terms fall as n⁻³ so 2000 odd terms reach ≈ 1e-10 relative.
const TERMS: usize = 2000;

/// A rectangular duct with its driving force and viscosity.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Duct {
    /// a: half-width along x.
    pub half_x: f64,
    /// b: half-width along y.
    pub half_y: f64,
    /// f: body force density along the duct axis.
    pub force: f64,
    /// μ = ρν: dynamic viscosity.
    pub viscosity: f64,
}

/// cosh(p)/cosh(q) for q ≥ |p|, without overflow for large arguments.
fn cosh_ratio(p: f64, q: f64) -> f64 {
    let p = p.abs();
    (-(q - p)).exp() * (1.0 + (-2.0 * p).exp()) / (1.0 + (-2.0 * q).exp())
}

impl Duct {
    /// Axial velocity u(x, y) at a point of the cross-section (origin at its centre).
    pub fn velocity(&self, x: f64, y: f64) -> f64 {
        let a = self.half_x;
        let mut sum = 0.0;
        for k in 0..TERMS {
            let n = (2 * k + 1) as f64;
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            let c = n * PI / (2.0 * a);
            sum += sign / (n * n * n) * (1.0 - cosh_ratio(c * y, c * self.half_y)) * (c * x).cos();
        }
        16.0 * a * a * self.force / (self.viscosity * PI.powi(3)) * sum
    }

    /// Q: volumetric flow rate, the integral of u over the cross-section.
    pub fn flow_rate(&self) -> f64 {
        let (a, b) = (self.half_x, self.half_y);
        let mut sum = 0.0;
        for k in 0..TERMS {
            let n = (2 * k + 1) as f64;
            let c = n * PI / (2.0 * a);
            sum += (2.0 * b - 2.0 * (c * b).tanh() / c) / n.powi(4);
        }
        64.0 * a.powi(3) * self.force / (self.viscosity * PI.powi(4)) * sum
    }

    /// Mean speed Q / (4ab).
    pub fn mean_velocity(&self) -> f64 {
        self.flow_rate() / (4.0 * self.half_x * self.half_y)
    }

    /// Q/(f/μ): the hydraulic conductance of the section per unit length (depends on shape only).
    pub fn conductance(half_x: f64, half_y: f64) -> f64 {
        Duct {
            half_x,
            half_y,
            force: 1.0,
            viscosity: 1.0,
        }
        .flow_rate()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A very wide duct tends to plane Poiseuille flow across y: u = f/(2μ)(b² − y²).
    #[test]
    fn wide_duct_tends_to_plane_poiseuille() {
        let d = Duct {
            half_x: 400.0,
            half_y: 1.0,
            force: 1.0,
            viscosity: 1.0,
        };
        for y in [0.0, 0.3, 0.7] {
            let exact = 0.5 * (1.0 - y * y);
            // The truncated alternating series leaves ≈ 16a²f/(μπ³)·n_max⁻³ ≈ 1.3e-6 here.
            assert!((d.velocity(0.0, y) - exact).abs() < 1e-5 * exact);
        }
    }

    /// The series vanishes on the walls and is symmetric.
    #[test]
    fn no_slip_on_duct_walls_and_symmetry() {
        let d = Duct {
            half_x: 25.0,
            half_y: 7.5,
            force: 2.22e-6,
            viscosity: 1.0 / 6.0,
        };
        let uc = d.velocity(0.0, 0.0);
        assert!(d.velocity(25.0, 3.0).abs() < 1e-6 * uc);
        assert!(d.velocity(10.0, 7.5).abs() < 1e-9 * uc);
        assert!((d.velocity(-10.0, 2.0) - d.velocity(10.0, -2.0)).abs() < 1e-12 * uc);
    }

    /// SPEC.md §1: the empty 50×15 paper channel has a centre-line speed of 3.7e-4.
    #[test]
    fn paper_channel_centre_line_speed() {
        let d = Duct {
            half_x: 25.0,
            half_y: 7.5,
            force: 2.22e-6,
            viscosity: 1.0 / 6.0,
        };
        let uc = d.velocity(0.0, 0.0);
        assert!((uc - 3.7e-4).abs() < 0.05e-4, "centre-line speed {uc}");
    }

    /// The analytic flow rate equals a fine midpoint quadrature of the velocity series.
    #[test]
    fn flow_rate_matches_quadrature() {
        let d = Duct {
            half_x: 2.0,
            half_y: 1.0,
            force: 1.0,
            viscosity: 1.0,
        };
        let n = 200;
        let (hx, hy) = (4.0 / n as f64, 2.0 / n as f64);
        let mut q = 0.0;
        for i in 0..n {
            for j in 0..n {
                q += d.velocity(-2.0 + (i as f64 + 0.5) * hx, -1.0 + (j as f64 + 0.5) * hy)
                    * hx
                    * hy;
            }
        }
        assert!(
            (q - d.flow_rate()).abs() < 1e-4 * q,
            "{q} vs {}",
            d.flow_rate()
        );
    }
}
