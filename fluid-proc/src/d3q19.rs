//! The D3Q19 velocity set (SPEC.md §2): lattice velocities eᵢ, weights wᵢ and opposites.
//!
//! Ordering: 0 is the rest velocity; then opposite pairs (1,2), (3,4), …, (17,18), so that the
//! opposite of an odd i is i + 1. The collision kernel relies on this pairing.

/// Number of discrete velocities.
pub const Q: usize = 19;

/// eᵢ: lattice velocities (x, y, z).
pub const E: [[i32; 3]; Q] = [
    [0, 0, 0],
    [1, 0, 0],
    [-1, 0, 0],
    [0, 1, 0],
    [0, -1, 0],
    [0, 0, 1],
    [0, 0, -1],
    [1, 1, 0],
    [-1, -1, 0],
    [1, -1, 0],
    [-1, 1, 0],
    [1, 0, 1],
    [-1, 0, -1],
    [1, 0, -1],
    [-1, 0, 1],
    [0, 1, 1],
    [0, -1, -1],
    [0, 1, -1],
    [0, -1, 1],
];

/// wᵢ: weights, 1/3 (rest), 1/18 (axis), 1/36 (diagonal).
pub const W: [f64; Q] = [
    1.0 / 3.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 18.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
    1.0 / 36.0,
];

/// Index of the opposite velocity: E[OPP[i]] = −E[i].
pub const OPP: [usize; Q] = [
    0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15, 18, 17,
];

/// c_s² = 1/3: lattice speed of sound squared.
pub const CS2: f64 = 1.0 / 3.0;

/// Second-order equilibrium f^eq_i(ρ, u) = wᵢ ρ [1 + eᵢ·u/c_s² + (eᵢ·u)²/(2c_s⁴) − u²/(2c_s²)].
pub fn equilibrium(rho: f64, u: [f64; 3]) -> [f64; Q] {
    let usq = u[0] * u[0] + u[1] * u[1] + u[2] * u[2];
    let mut feq = [0.0; Q];
    for i in 0..Q {
        let eu = E[i][0] as f64 * u[0] + E[i][1] as f64 * u[1] + E[i][2] as f64 * u[2];
        feq[i] = W[i] * rho * (1.0 + 3.0 * eu + 4.5 * eu * eu - 1.5 * usq);
    }
    feq
}

#[cfg(test)]
#[allow(clippy::needless_range_loop)] // index loops mirror the formulas
mod tests {
    use super::*;

    #[test]
    fn opposites_and_weights_are_consistent() {
        let wsum: f64 = W.iter().sum();
        assert!((wsum - 1.0).abs() < 1e-15);
        for i in 0..Q {
            assert_eq!(OPP[OPP[i]], i);
            for a in 0..3 {
                assert_eq!(E[OPP[i]][a], -E[i][a]);
            }
            assert_eq!(W[OPP[i]], W[i]);
            if i % 2 == 1 {
                assert_eq!(OPP[i], i + 1, "pairs must be (odd, odd + 1)");
            }
        }
        // Lattice isotropy: Σ wᵢ eᵢₐ eᵢᵦ = c_s² δₐᵦ.
        for a in 0..3 {
            for b in 0..3 {
                let s: f64 = (0..Q).map(|i| W[i] * (E[i][a] * E[i][b]) as f64).sum();
                let expect = if a == b { CS2 } else { 0.0 };
                assert!((s - expect).abs() < 1e-15);
            }
        }
    }

    /// Moments of the equilibrium: Σ f^eq = ρ, Σ f^eq e = ρu, Σ f^eq e e = ρ c_s² I + ρ u u.
    #[test]
    fn equilibrium_moments() {
        let rho = 1.037;
        let u = [0.031, -0.017, 0.052];
        let feq = equilibrium(rho, u);
        let m0: f64 = feq.iter().sum();
        assert!((m0 - rho).abs() < 1e-14);
        for a in 0..3 {
            let m1: f64 = (0..Q).map(|i| feq[i] * E[i][a] as f64).sum();
            assert!((m1 - rho * u[a]).abs() < 1e-14);
            for b in 0..3 {
                let m2: f64 = (0..Q).map(|i| feq[i] * (E[i][a] * E[i][b]) as f64).sum();
                let expect = rho * u[a] * u[b] + if a == b { rho * CS2 } else { 0.0 };
                assert!((m2 - expect).abs() < 1e-14, "Π_{a}{b}: {m2} vs {expect}");
            }
        }
    }
}
