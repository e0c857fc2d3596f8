//! clogsim's membrane side. So far: the capsule mesh (an icosphere) with its reference state.
//! The finite-element mechanics (issue 3) and the participant loop (issue 4) build on it.
//!
//! Lattice units throughout; symbols as in SPEC.md §3.

pub mod icosphere;

pub use icosphere::{Mesh, MeshError, icosphere};
