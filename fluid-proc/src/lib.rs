//! clogsim's fluid participant: a D3Q19 lattice Boltzmann solver (BGK or TRT collision, Guo
//! forcing, half-way bounce-back, periodic along z) and the loop that runs it under the
//! coordinator over the `protocol` services.
//!
//! Lattice units throughout (Δx = Δt = 1, ρ₀ = 1); symbols as in SPEC.md §2.

pub mod bench;
pub mod checkpoint;
pub mod collision;
pub mod d3q19;
pub mod force_field;
pub mod ibm;
pub mod kernel;
pub mod lanes;
pub mod lattice;
pub mod participant;
pub mod plan;
pub mod solver;

pub use collision::Relaxation;
pub use lattice::Lattice;
pub use solver::{FluidError, FluidSolver, FluidStatus};
