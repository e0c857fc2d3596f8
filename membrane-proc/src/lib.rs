//! clogsim's membrane side: capsule meshes and their mechanics (SPEC.md §3).
//!
//! Lattice units throughout; κ_s is the surface shear modulus G_s (the literature's E_s = 3κ_s).

pub mod bending;
pub mod capsule_set;
pub mod checkpoint;
pub mod friction;
pub mod health;
pub mod icosphere;
pub mod observables;
pub mod participant;
pub mod placement;
pub mod reference;
pub mod repulsion;
pub mod strain;
pub mod volume;

pub use capsule_set::{CapsuleError, CapsuleSet, ForceSummary, Law};
pub use icosphere::{Mesh, MeshError, icosphere};
