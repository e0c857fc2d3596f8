//! Saving and restoring the fluid solver's state, bit for bit, in a checkpoint file
//! ([`protocol::checkpoint`], role [`ROLE_FLUID`]).
//!
//! What the next steps depend on, and is therefore saved:
//! - the post-collision populations of the last step (the array the next step streams from);
//!   the kernel writes every fluid node of the other array before reading it, so the second
//!   buffer is not state;
//! - the step counter;
//! - the stored moments ρ, u and the step they belong to: no step reads them, but
//!   [`FluidSolver::status`], [`FluidSolver::write_fields`] and the IBM interpolation do, so a
//!   restored solver reports exactly what the uninterrupted one would.
//!
//! Not saved, because they are rebuilt from the scene: the lattice (extent, periodicity, solid
//! mask, moving walls), the streaming plan, the relaxation rates and the body force. The scene
//! hash in the header ties the file to the scene; the lattice is also described in the file and
//! checked, so that a solver built by hand (tests, tools) cannot take another lattice's state.
//! The spread force field is not state either: it is rebuilt from the membrane every step.
//!
//! Sections (n = nx·ny·nz nodes, node index (z·ny + y)·nx + x):
//!
//! | name | type | count | content |
//! |---|---|---|---|
//! | `lattice` | u64 | 6 | nx, ny, nz, periodic axes (bit 0 x, bit 1 y, bit 2 z), fluid nodes, FNV-1a 64 of the solid mask (one byte per node, 1 = solid) |
//! | `moving_walls` | f64 | 0 or 7 | none, or u_w at y = −½ (3), u_w at y = ny − ½ (3), ρ₀ |
//! | `counters` | u64 | 2 | steps done, step of the stored moments |
//! | `populations` | f64 | 19·n | population i of node k at i·n + k (no padding; solid nodes hold values no step reads) |
//! | `moments/rho`, `moments/ux`, `moments/uy`, `moments/uz` | f64 | n each | the stored moments (0 at solid nodes) |
//!
//! The header's step is the solver's step count. In Python, `numpy.frombuffer(data, "<f8",
//! 19 * n, offset).reshape(19, nz, ny, nx)` views the populations.

use std::path::{Path, PathBuf};

use protocol::checkpoint::{Checkpoint, CheckpointError, CheckpointWriter, ROLE_FLUID, fnv1a64};

use crate::d3q19::Q;
use crate::lattice::Lattice;
use crate::solver::FluidSolver;

/// Section names.
const LATTICE: &str = "lattice";
const MOVING_WALLS: &str = "moving_walls";
const COUNTERS: &str = "counters";
const POPULATIONS: &str = "populations";
const RHO: &str = "moments/rho";
const UX: &str = "moments/ux";
const UY: &str = "moments/uy";
const UZ: &str = "moments/uz";

/// The `lattice` section of a lattice.
fn lattice_description(l: &Lattice) -> [u64; 6] {
    let periodic = l
        .periodic
        .iter()
        .enumerate()
        .map(|(a, p)| (*p as u64) << a)
        .sum();
    let mask: Vec<u8> = l.solid.iter().map(|s| *s as u8).collect();
    [
        l.nx as u64,
        l.ny as u64,
        l.nz as u64,
        periodic,
        l.fluid_count() as u64,
        fnv1a64(&mask),
    ]
}

/// The `moving_walls` section of a lattice.
fn walls_description(l: &Lattice) -> Vec<f64> {
    match &l.moving_walls {
        None => Vec::new(),
        Some(w) => w
            .y_min
            .iter()
            .chain(&w.y_max)
            .copied()
            .chain([w.rho0])
            .collect(),
    }
}

/// Writes the solver's state after its last step to `path`, atomically (a crash leaves the old
/// file or the new one; the file it replaces is kept as
/// [`protocol::checkpoint::previous_path`]), for run `run_id` of the scene of hash `scene_hash`
/// ([`protocol::checkpoint::scene_hash`]). The header's step is [`FluidSolver::step`]. Returns
/// the file size in bytes.
pub fn save_fluid(
    solver: &FluidSolver,
    run_id: u64,
    scene_hash: u64,
    path: &Path,
) -> Result<u64, CheckpointError> {
    let l = solver.lattice();
    let n = l.len();
    let stride = solver.stride();
    let pops = solver.populations();
    let m = solver.moments();
    let lattice = lattice_description(l);
    let walls = walls_description(l);
    let counters = [solver.step(), m.step];
    let mut w = CheckpointWriter::new(ROLE_FLUID, run_id, solver.step(), scene_hash);
    w.section_u64(LATTICE, &lattice)
        .section_f64(MOVING_WALLS, &walls)
        .section_u64(COUNTERS, &counters)
        .section::<f64>(
            POPULATIONS,
            (0..Q).map(|i| &pops[i * stride..i * stride + n]),
        )
        .section_f64(RHO, &m.rho)
        .section_f64(UX, &m.ux)
        .section_f64(UY, &m.uy)
        .section_f64(UZ, &m.uz);
    w.write_keeping_previous(path)
}

/// Restores the state saved by [`save_fluid`] at `path` into `solver`, which must be built from
/// the same scene (hash `scene_hash`) — typically fresh from [`FluidSolver::from_scene`]; with
/// `run_id`, the file must have been written by that run; with `step`, the state of that step is
/// taken from `path` or, failing that, from the file it replaced
/// ([`Checkpoint::read_of_step`]). Returns the step the state belongs to (the solver's step
/// count is set to it) and the file it came from. Every check is made before anything is
/// changed: on error the solver is untouched.
pub fn restore_fluid(
    solver: &mut FluidSolver,
    path: &Path,
    run_id: Option<u64>,
    step: Option<u64>,
    scene_hash: u64,
) -> Result<(u64, PathBuf), CheckpointError> {
    let c = Checkpoint::read_for(path, step)?;
    let path = c.path();
    c.expect(ROLE_FLUID, scene_hash)?;
    if let Some(id) = run_id {
        c.expect_run_id(id)?;
    }
    let l = solver.lattice();
    let n = l.len();
    let incompatible = |what: String| CheckpointError::Incompatible {
        path: path.to_path_buf(),
        what,
    };
    let hint = "the file is not a fluid checkpoint of this version: restore a matching \
                checkpoint or restart the run";
    let saved = c.get_exact::<u64>(LATTICE, 6, hint)?;
    let here = lattice_description(l);
    if saved[..3] != here[..3] {
        return Err(incompatible(format!(
            "the checkpoint's lattice is {}×{}×{} nodes (x×y×z), this solver's {}×{}×{}: \
             resume with the scene the checkpoint was written for",
            saved[0], saved[1], saved[2], here[0], here[1], here[2]
        )));
    }
    let axes = |bits: u64| {
        let names: Vec<_> = ["x", "y", "z"]
            .iter()
            .enumerate()
            .filter(|(a, _)| bits & (1 << a) != 0)
            .map(|(_, n)| *n)
            .collect();
        format!("[{}]", names.join(", "))
    };
    if saved[3] != here[3] {
        return Err(incompatible(format!(
            "the checkpoint's lattice is periodic along {}, this solver's along {}: resume with \
             the scene the checkpoint was written for",
            axes(saved[3]),
            axes(here[3])
        )));
    }
    if saved[4..] != here[4..] {
        return Err(incompatible(format!(
            "the checkpoint's lattice has other solid nodes ({} fluid nodes, this solver {}, or \
             the same count at other places): the constriction differs; resume with the scene the \
             checkpoint was written for",
            saved[4], here[4]
        )));
    }
    let walls = c.f64(MOVING_WALLS)?;
    let here_walls = walls_description(l);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    if bits(walls) != bits(&here_walls) {
        let show = |v: &[f64]| {
            if v.is_empty() {
                "walls at rest".to_string()
            } else {
                format!("moving walls {v:?} (y_min u_w, y_max u_w, ρ₀)")
            }
        };
        return Err(incompatible(format!(
            "the checkpoint has {}, this solver {}: resume with the scene the checkpoint was \
             written for",
            show(walls),
            show(&here_walls)
        )));
    }
    let counters = c.get_exact::<u64>(COUNTERS, 2, hint)?;
    if counters[0] != c.step() {
        return Err(incompatible(format!(
            "the header says step {} but the solver's counter is {}: the file was not written \
             by save_fluid",
            c.step(),
            counters[0]
        )));
    }
    let per_node = "the lattice of the file differs from its own description: the file was not \
                    written by save_fluid";
    let pops = c.get_exact::<f64>(POPULATIONS, Q * n, per_node)?;
    let moments = [
        c.get_exact::<f64>(RHO, n, per_node)?,
        c.get_exact::<f64>(UX, n, per_node)?,
        c.get_exact::<f64>(UY, n, per_node)?,
        c.get_exact::<f64>(UZ, n, per_node)?,
    ];
    // Every check passed: change the solver.
    let stride = solver.stride();
    let mut f = vec![0.0; Q * stride];
    for i in 0..Q {
        f[i * stride..i * stride + n].copy_from_slice(&pops[i * n..(i + 1) * n]);
    }
    solver.set_populations(&f);
    let m = solver.moments_mut();
    for (to, from) in [&mut m.rho, &mut m.ux, &mut m.uy, &mut m.uz]
        .into_iter()
        .zip(moments)
    {
        to.copy_from_slice(from);
    }
    m.step = counters[1];
    solver.set_step(counters[0]);
    Ok((c.step(), path.to_path_buf()))
}
