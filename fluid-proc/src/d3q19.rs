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

/// Index of the opposite velocity: E\[OPP\[i\]\] = −E\[i\].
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
