//! Collision with Guo forcing, written over `L` lanes (nodes) at once so that the compiler keeps
//! each quantity in one SIMD register.
//!
//! TRT form (BGK is the special case ω⁺ = ω⁻ = 1/τ): for each opposite pair (i, ī)
//!   f⁺ = (fᵢ + f_ī)/2, f⁻ = (fᵢ − f_ī)/2,
//!   f⁺ᵉᑫ = wᵢρ(1 + 4.5(eᵢ·u)² − 1.5u²), f⁻ᵉᑫ = 3wᵢρ eᵢ·u,
//!   S⁺ = wᵢ[9(eᵢ·u)(eᵢ·F) − 3u·F], S⁻ = 3wᵢ eᵢ·F   (the Guo source, SPEC.md §2, split by parity)
//!   fᵢ* = fᵢ − ω⁺(f⁺ − f⁺ᵉᑫ) − ω⁻(f⁻ − f⁻ᵉᑫ) + (1 − ω⁺/2)S⁺ + (1 − ω⁻/2)S⁻,
//! with ρ = Σfᵢ and u = (Σfᵢeᵢ + F/2)/ρ.

use protocol::scene::{CollisionModel, Fluid};

use crate::lanes::Lanes;

/// Relaxation rates of the collision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relaxation {
    /// ω⁺ = 1/τ: rate of the even (symmetric) part; sets the viscosity ν = (τ − ½)/3.
    pub omega_plus: f64,
    /// ω⁻ = 1/τ⁻: rate of the odd (antisymmetric) part; equal to ω⁺ for BGK.
    pub omega_minus: f64,
}

impl Relaxation {
    /// BGK with relaxation time τ.
    pub fn bgk(tau: f64) -> Relaxation {
        Relaxation {
            omega_plus: 1.0 / tau,
            omega_minus: 1.0 / tau,
        }
    }

    /// TRT with τ⁺ = τ and magic parameter Λ = (τ⁺ − ½)(τ⁻ − ½).
    pub fn trt(tau: f64, magic: f64) -> Relaxation {
        let tau_minus = 0.5 + magic / (tau - 0.5);
        Relaxation {
            omega_plus: 1.0 / tau,
            omega_minus: 1.0 / tau_minus,
        }
    }

    /// The relaxation a scene's fluid section asks for.
    pub fn of(fluid: &Fluid) -> Relaxation {
        match fluid.collision {
            CollisionModel::Bgk => Relaxation::bgk(fluid.tau),
            CollisionModel::Trt => Relaxation::trt(fluid.tau, fluid.trt_magic),
        }
    }
}

/// Macroscopic moments of `L` nodes: ρ and u (with the half-force correction).
#[derive(Debug, Clone, Copy)]
pub struct Moments<const L: usize> {
    /// ρ: density.
    pub rho: [f64; L],
    /// u: velocity (x, y, z).
    pub u: [[f64; L]; 3],
}

/// Collides the 19 populations of `L` nodes in place under the force density `force`
/// (per axis, per lane) and returns their moments.
#[inline(always)]
pub fn collide<const L: usize>(
    f: &mut [Lanes<L>; 19],
    force: &[Lanes<L>; 3],
    r: Relaxation,
) -> Moments<L> {
    let (fx, fy, fz) = (force[0], force[1], force[2]);
    let op = r.omega_plus;
    let om = r.omega_minus;
    let ap = 1.0 - 0.5 * op;
    let am = 1.0 - 0.5 * om;
    let rho = ((f[0] + f[1] + f[2]) + (f[3] + f[4]) + (f[5] + f[6]))
        + ((f[7] + f[8]) + (f[9] + f[10]) + (f[11] + f[12]))
        + ((f[13] + f[14]) + (f[15] + f[16]) + (f[17] + f[18]));
    let jx = (f[1] - f[2]) + (f[7] - f[8]) + (f[9] - f[10]) + (f[11] - f[12]) + (f[13] - f[14]);
    let jy = (f[3] - f[4]) + (f[7] - f[8]) - (f[9] - f[10]) + (f[15] - f[16]) + (f[17] - f[18]);
    let jz = (f[5] - f[6]) + (f[11] - f[12]) - (f[13] - f[14]) + (f[15] - f[16]) - (f[17] - f[18]);
    let inv = rho.recip();
    let ux = (jx + fx * 0.5) * inv;
    let uy = (jy + fy * 0.5) * inv;
    let uz = (jz + fz * 0.5) * inv;
    let usq = ux * ux + uy * uy + uz * uz;
    let uf = ux * fx + uy * fy + uz * fz;
    // Rest population.
    const W0: f64 = 1.0 / 3.0;
    let base = Lanes::splat(1.0) - 1.5 * usq;
    let feq0 = W0 * rho * base;
    f[0] += -op * (f[0] - feq0) + (ap * W0 * -3.0) * uf;
    // Terms shared by every pair: 1 − 1.5u² (`base`) and −3u·F.
    let s_base = -3.0 * uf;
    // One opposite pair (i, i+1) with e·u and e·F (a macro, so that it is always inlined into
    // the caller's SIMD target features).
    macro_rules! pair {
        ($i:expr, $w:expr, $eu:expr, $ef:expr) => {{
            let (eu, ef): (Lanes<L>, Lanes<L>) = ($eu, $ef);
            let w: f64 = $w;
            let wr = w * rho;
            let sym_eq = wr * (base + 4.5 * eu * eu);
            let anti_eq = wr * (3.0 * eu);
            let s_plus = w * (9.0 * eu * ef + s_base);
            let s_minus = (3.0 * w) * ef;
            let fp = 0.5 * (f[$i] + f[$i + 1]);
            let fm = 0.5 * (f[$i] - f[$i + 1]);
            let dp = -op * (fp - sym_eq) + ap * s_plus;
            let dm = -om * (fm - anti_eq) + am * s_minus;
            f[$i] += dp + dm;
            f[$i + 1] += dp - dm;
        }};
    }
    const WA: f64 = 1.0 / 18.0;
    const WD: f64 = 1.0 / 36.0;
    pair!(1, WA, ux, fx);
    pair!(3, WA, uy, fy);
    pair!(5, WA, uz, fz);
    pair!(7, WD, ux + uy, fx + fy);
    pair!(9, WD, ux - uy, fx - fy);
    pair!(11, WD, ux + uz, fx + fz);
    pair!(13, WD, ux - uz, fx - fz);
    pair!(15, WD, uy + uz, fy + fz);
    pair!(17, WD, uy - uz, fy - fz);
    Moments {
        rho: rho.0,
        u: [ux.0, uy.0, uz.0],
    }
}
