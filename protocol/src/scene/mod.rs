//! The scene file format (TOML): model, loading with overrides, validation and derived numbers.

mod blocks;
mod derived;
mod load;
mod model;
mod paper;
mod validate;

pub use blocks::ConstrictionBlocks;
pub use derived::{Derived, FLUID_BYTES_PER_NODE};
pub use load::{FieldProblem, SceneError, load_scene, parse_scene, scene_to_toml};
pub use model::*;
pub use paper::paper_scene;
pub use validate::{opening_width, validate};
