//! The paper's scene (SPEC.md §1) built in code, for benchmarks and tests: the 300×50×15
//! channel with the constriction at z ∈ [100, 150), N capsules of r = 4 placed in z ∈ [0, 100].

use super::load::{SceneError, parse_scene};
use super::model::Scene;

/// The paper's scene with `count` capsules, opening D/d = `width_ratio`, capillary number `ca`
/// and placement seed `seed`; the run section asks for `steps` steps.
pub fn paper_scene(
    count: usize,
    width_ratio: f64,
    ca: f64,
    seed: u64,
    steps: u64,
) -> Result<Scene, SceneError> {
    let text = format!(
        "[geometry]\nlength = 300\nwidth = 50\nheight = 15\n\
         [geometry.constriction]\nstart = 100\nlength = 50\nwidth_ratio = {width_ratio:?}\n\
         [fluid]\ntau = 1.0\nbody_force = [0.0, 0.0, 2.22e-6]\n\
         [capsules]\ncount = {count}\nradius = 4.0\ncapillary_number = {ca:?}\n\
         [capsules.placement]\nregion_z = [0.0, 100.0]\nseed = {seed}\n\
         [run]\nsteps = {steps}\n"
    );
    parse_scene(&text, "the paper's scene (built in code)", "paper", &[])
}
