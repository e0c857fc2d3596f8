//! `Lanes<L>`: L f64 values operated on element-wise. Every operator is a tiny loop over the
//! lanes that the compiler turns into one SIMD instruction, which keeps the collision kernel
//! readable and vectorised on stable Rust.

use std::ops::{Add, AddAssign, Mul, Neg, Sub};

/// L f64 lanes (one per lattice node of a chunk along x).
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(transparent)]
pub struct Lanes<const L: usize>(pub [f64; L]);

impl<const L: usize> Lanes<L> {
    /// All lanes equal to `v`.
    #[inline(always)]
    pub fn splat(v: f64) -> Self {
        Lanes([v; L])
    }

    /// Lane-wise reciprocal.
    #[inline(always)]
    pub fn recip(self) -> Self {
        let mut out = self.0;
        for v in out.iter_mut() {
            *v = 1.0 / *v;
        }
        Lanes(out)
    }
}

macro_rules! lane_op {
    ($trait:ident, $method:ident, $op:tt) => {
        impl<const L: usize> $trait for Lanes<L> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, rhs: Self) -> Self {
                let mut out = self.0;
                for (o, r) in out.iter_mut().zip(rhs.0) {
                    *o $op r;
                }
                Lanes(out)
            }
        }
        impl<const L: usize> $trait<f64> for Lanes<L> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, rhs: f64) -> Self {
                let mut out = self.0;
                for o in out.iter_mut() {
                    *o $op rhs;
                }
                Lanes(out)
            }
        }
    };
}

lane_op!(Add, add, +=);
lane_op!(Sub, sub, -=);
lane_op!(Mul, mul, *=);

impl<const L: usize> Mul<Lanes<L>> for f64 {
    type Output = Lanes<L>;
    #[inline(always)]
    fn mul(self, rhs: Lanes<L>) -> Lanes<L> {
        rhs * self
    }
}

impl<const L: usize> Neg for Lanes<L> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        let mut out = self.0;
        for o in out.iter_mut() {
            *o = -*o;
        }
        Lanes(out)
    }
}

impl<const L: usize> AddAssign for Lanes<L> {
    #[inline(always)]
    fn add_assign(&mut self, rhs: Self) {
        for (o, r) in self.0.iter_mut().zip(rhs.0) {
            *o += r;
        }
    }
}
