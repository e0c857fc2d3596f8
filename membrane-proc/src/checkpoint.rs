//! The membrane participant's checkpoint (protocol::checkpoint format, role `membrane`): the
//! node positions X(t), the positions before the last advection X(t − 1) (for the step-size
//! health check), the last fluid velocities u(t − 1) (reported in capsule snapshots), the
//! original index of each capsule present and the counters. Everything else (forces, cell lists,
//! reference shapes) is recomputed from these and the scene, so a restored run continues bit for
//! bit.
//!
//! Sections: `counters` (u64: step, N₀, nodes per capsule), `ids` (u32, M), `positions`,
//! `previous`, `velocities` (f64, 3·M·n each, x y z per node, capsule after capsule). With
//! contact friction (`[capsules.friction]`) also `friction_keys` (u64, K: `node << 32 | other`
//! in increasing order, [`crate::friction`]) and `friction_springs` (f64, 6·K: ξ then the last
//! separation, per key); a run without friction writes neither.

use std::path::{Path, PathBuf};

use nalgebra::Vector3;
use protocol::checkpoint::{Checkpoint, CheckpointError, CheckpointWriter, ROLE_MEMBRANE};
use protocol::messages::valid_capsule_ids;

/// The state a membrane checkpoint holds.
#[derive(Debug, Clone, PartialEq)]
pub struct MembraneState {
    /// Step the state belongs to.
    pub step: u64,
    /// N₀: capsules at the start.
    pub initial: usize,
    /// n: nodes per capsule.
    pub nodes_per_capsule: usize,
    /// Original index of each capsule present.
    pub ids: Vec<u32>,
    /// X(t).
    pub positions: Vec<Vector3<f64>>,
    /// X(t − 1).
    pub previous: Vec<Vector3<f64>>,
    /// u(t − 1).
    pub velocities: Vec<Vector3<f64>>,
    /// The friction springs: keys and 6 values per key (`None` without friction).
    pub friction: Option<(Vec<u64>, Vec<f64>)>,
}

fn flat(v: &[Vector3<f64>]) -> Vec<f64> {
    v.iter().flat_map(|p| [p.x, p.y, p.z]).collect()
}

fn vectors(v: &[f64]) -> Vec<Vector3<f64>> {
    v.chunks_exact(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect()
}

/// Writes `state` to `path` atomically, keeping the file it replaces as
/// [`protocol::checkpoint::previous_path`]; returns the file size in bytes.
pub fn save_membrane(
    state: &MembraneState,
    run_id: u64,
    scene_hash: u64,
    path: &Path,
) -> Result<u64, CheckpointError> {
    let counters = [
        state.step,
        state.initial as u64,
        state.nodes_per_capsule as u64,
    ];
    let (x, p, u) = (
        flat(&state.positions),
        flat(&state.previous),
        flat(&state.velocities),
    );
    let mut w = CheckpointWriter::new(ROLE_MEMBRANE, run_id, state.step, scene_hash);
    w.section_u64("counters", &counters)
        .section_u32("ids", &state.ids)
        .section_f64("positions", &x)
        .section_f64("previous", &p)
        .section_f64("velocities", &u);
    if let Some((keys, springs)) = &state.friction {
        w.section_u64("friction_keys", keys)
            .section_f64("friction_springs", springs);
    }
    w.write_keeping_previous(path)
}

/// Reads a membrane checkpoint written for the scene of hash `scene_hash`, checking that its
/// arrays agree with each other and with `initial` capsules of `nodes_per_capsule` nodes.
///
/// With `step`, the state of that step is taken from `path` or, failing that, from the file it
/// replaced ([`Checkpoint::read_of_step`]). Returns the state and the file it came from.
pub fn load_membrane(
    path: &Path,
    step: Option<u64>,
    scene_hash: u64,
    initial: usize,
    nodes_per_capsule: usize,
) -> Result<(MembraneState, PathBuf), CheckpointError> {
    let c = Checkpoint::read_for(path, step)?;
    let path = c.path();
    c.expect(ROLE_MEMBRANE, scene_hash)?;
    let incompatible = |what: String| CheckpointError::Incompatible {
        path: path.to_path_buf(),
        what,
    };
    let counters = c.u64("counters")?;
    let ids = c.u32("ids")?.to_vec();
    let [step, n0, npc] = counters else {
        return Err(incompatible(format!(
            "section counters holds {} values, a membrane checkpoint 3",
            counters.len()
        )));
    };
    if *n0 as usize != initial || *npc as usize != nodes_per_capsule {
        return Err(incompatible(format!(
            "the checkpoint has {n0} capsules of {npc} nodes, this scene {initial} of {nodes_per_capsule}"
        )));
    }
    let nodes = ids.len() * nodes_per_capsule;
    let ordered = valid_capsule_ids(&ids, initial);
    let mut arrays = Vec::new();
    for name in ["positions", "previous", "velocities"] {
        let v = c.f64(name)?;
        if v.len() != 3 * nodes {
            return Err(incompatible(format!(
                "section {name} holds {} values, {} capsules × {nodes_per_capsule} nodes need {}",
                v.len(),
                ids.len(),
                3 * nodes
            )));
        }
        arrays.push(vectors(v));
    }
    if !ordered {
        return Err(incompatible(format!(
            "capsule ids {ids:?} must be increasing and < {initial}"
        )));
    }
    let has = |name: &str| c.sections().iter().any(|s| s.name == name);
    let friction = if has("friction_keys") || has("friction_springs") {
        let keys = c.u64("friction_keys")?.to_vec();
        let springs = c.f64("friction_springs")?.to_vec();
        let sorted = keys.windows(2).all(|w| w[0] < w[1]);
        let in_range = keys.iter().all(|k| ((k >> 32) as usize) < nodes);
        if springs.len() != 6 * keys.len() || !sorted || !in_range {
            return Err(incompatible(format!(
                "friction sections: {} keys (increasing, nodes < {nodes}: {}) need {} spring values, found {}",
                keys.len(),
                sorted && in_range,
                6 * keys.len(),
                springs.len()
            )));
        }
        Some((keys, springs))
    } else {
        None
    };
    let velocities = arrays.pop().unwrap_or_default();
    let previous = arrays.pop().unwrap_or_default();
    let positions = arrays.pop().unwrap_or_default();
    let state = MembraneState {
        step: *step,
        initial,
        nodes_per_capsule,
        ids,
        positions,
        previous,
        velocities,
        friction,
    };
    Ok((state, path.to_path_buf()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> MembraneState {
        let v = |k: usize| {
            (0..2 * 3)
                .map(|i| Vector3::new(i as f64 + 0.1 * k as f64, -(i as f64), 1e-300))
                .collect::<Vec<_>>()
        };
        MembraneState {
            step: 1234,
            initial: 5,
            nodes_per_capsule: 3,
            ids: vec![1, 4],
            positions: v(0),
            previous: v(1),
            velocities: v(2),
            friction: None,
        }
    }

    #[test]
    fn a_membrane_checkpoint_round_trips_bit_for_bit_and_checks_its_scene() {
        let dir =
            std::env::temp_dir().join(format!("clogsim-membrane-ckpt-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("membrane.ckpt");
        let s = state();
        save_membrane(&s, 7, 42, &path).unwrap();
        assert_eq!(
            load_membrane(&path, None, 42, 5, 3).unwrap(),
            (s, path.clone())
        );
        let other_scene = load_membrane(&path, None, 43, 5, 3)
            .unwrap_err()
            .to_string();
        assert!(other_scene.contains("another scene"), "{other_scene}");
        let other_mesh = load_membrane(&path, None, 42, 5, 4)
            .unwrap_err()
            .to_string();
        assert!(other_mesh.contains("3 nodes"), "{other_mesh}");
        // With friction springs (node 5 against node 2 of the other capsule, node 1 on a wall).
        let with = MembraneState {
            friction: Some((
                vec![(1 << 32) | u64::from(u32::MAX - 60), (5 << 32) | 2],
                (0..12).map(|i| i as f64 * 0.25 - 1e-310).collect(),
            )),
            ..state()
        };
        save_membrane(&with, 7, 42, &path).unwrap();
        assert_eq!(
            load_membrane(&path, None, 42, 5, 3).unwrap(),
            (with.clone(), path.clone())
        );
        // Springs of a node the checkpoint does not have (6 nodes here) are refused.
        let bad = MembraneState {
            friction: Some((vec![6 << 32], vec![0.0; 6])),
            ..state()
        };
        save_membrane(&bad, 7, 42, &path).unwrap();
        let e = load_membrane(&path, None, 42, 5, 3)
            .unwrap_err()
            .to_string();
        assert!(e.contains("friction sections"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
