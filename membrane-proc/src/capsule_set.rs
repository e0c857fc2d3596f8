//! All capsules of a scene: one shared reference state, the nodes of every capsule in one flat
//! array, and the assembly of every membrane force — strain, volume and bending per capsule, in
//! parallel over capsules; repulsion across capsules and against walls and blocks.
//!
//! Moduli (SPEC.md §1, §3): κ_s from the scene (given, or ρνrγ̇/Ca), κ_b = B κ_s r², κ_v and ε̄ as
//! given. Positions and forces are lattice units; all workspaces are allocated once, so
//! computing forces allocates nothing.

use std::sync::Arc;

use nalgebra::Vector3;
use protocol::scene::{Derived, MembraneModel, Scene};
use rayon::prelude::*;

use crate::bending::{BendingWorkspace, add_bending_forces};
use crate::friction::{Friction, FrictionLaw, FrictionStats};
use crate::icosphere::{Mesh, MeshError, icosphere};
use crate::placement::{PlacementError, place_capsules};
use crate::reference::{Reference, ReferenceError};
use crate::repulsion::{
    Repulsion, RepulsionError, RepulsionStats, RepulsionWorkspace, Walls, add_repulsion_recording,
};
use crate::strain::{NeoHookean, Skalak, add_strain_forces};
use crate::volume::add_volume_forces;

/// Why a capsule set cannot be built or its forces computed.
#[derive(Debug, thiserror::Error)]
pub enum CapsuleError {
    /// The scene has no `[capsules]` table.
    #[error("the scene has no [capsules] table")]
    NoCapsules,
    /// The mesh could not be built.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// The reference state is degenerate.
    #[error(transparent)]
    Reference(#[from] ReferenceError),
    /// The capsules could not be placed.
    #[error(transparent)]
    Placement(#[from] PlacementError),
    /// Walls or repulsion input.
    #[error(transparent)]
    Repulsion(#[from] RepulsionError),
    /// No shear modulus could be derived.
    #[error("capsules.shear_modulus could not be derived from the scene")]
    Modulus,
    /// The thread pool could not be built.
    #[error("cannot start {threads} membrane threads: {message}")]
    Threads {
        /// Requested threads.
        threads: usize,
        /// Why.
        message: String,
    },
}

/// The strain law of a capsule set (static dispatch per triangle).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Law {
    /// Neo-Hookean (the paper's form).
    NeoHookean(NeoHookean),
    /// Skalak.
    Skalak(Skalak),
}

/// Energies of one force evaluation (lattice units), summed over capsules.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ForceSummary {
    /// Σ strain energy E_s.
    pub strain: f64,
    /// Σ volume energy E_v.
    pub volume: f64,
    /// Σ discrete Helfrich energy E_b.
    pub bending: f64,
    /// Repulsion contacts and distances.
    pub repulsion: RepulsionStats,
    /// Friction at those contacts (all zero without `[capsules.friction]`).
    pub friction: FrictionStats,
}

/// Energies of one capsule.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct CapsuleEnergy {
    strain: f64,
    volume: f64,
    bending: f64,
}

/// The capsules of a scene with their mechanics.
pub struct CapsuleSet {
    /// Reference mesh (centred at the origin).
    pub mesh: Mesh,
    /// Shared reference state.
    pub reference: Reference,
    /// Nodes per capsule.
    pub nodes_per_capsule: usize,
    /// Node positions of all capsules, capsule after capsule.
    pub positions: Vec<Vector3<f64>>,
    /// Node forces of all capsules (output of [`CapsuleSet::compute_forces`]).
    pub forces: Vec<Vector3<f64>>,
    /// Strain law.
    pub law: Law,
    /// κ_v: volume modulus.
    pub kappa_v: f64,
    /// κ_b: bending modulus (0: bending off).
    pub kappa_b: f64,
    /// Short-range repulsion.
    pub repulsion: Repulsion,
    /// Contact friction and its springs (`[capsules.friction]` with μ > 0; beyond the paper).
    pub friction: Option<Friction>,
    walls: Walls,
    bending: Vec<BendingWorkspace>,
    repulsion_ws: RepulsionWorkspace,
    energies: Vec<CapsuleEnergy>,
    pool: Arc<rayon::ThreadPool>,
}

impl CapsuleSet {
    /// Meshes, places and equips the capsules of a validated scene; `threads` = 0: all cores.
    pub fn from_scene(scene: &Scene, threads: usize) -> Result<CapsuleSet, CapsuleError> {
        let caps = scene.capsules.as_ref().ok_or(CapsuleError::NoCapsules)?;
        let mesh = icosphere(caps.mesh_level, caps.radius)?;
        let reference = Reference::new(&mesh)?;
        let centres = place_capsules(scene)?;
        let kappa_s = Derived::of(scene)
            .shear_modulus
            .ok_or(CapsuleError::Modulus)?;
        let law = match caps.model {
            MembraneModel::NeoHookean => Law::NeoHookean(NeoHookean {
                shear_modulus: kappa_s,
            }),
            MembraneModel::Skalak => Law::Skalak(Skalak {
                shear_modulus: kappa_s,
                c: caps.skalak_c,
            }),
        };
        let npc = mesh.nodes.len();
        let mut positions = Vec::with_capacity(npc * centres.len());
        for c in &centres {
            positions.extend(mesh.nodes.iter().map(|p| p + c));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("membrane-{i}"))
            .build()
            .map_err(|e| CapsuleError::Threads {
                threads,
                message: e.to_string(),
            })?;
        Ok(CapsuleSet {
            forces: vec![Vector3::zeros(); positions.len()],
            bending: (0..centres.len())
                .map(|_| BendingWorkspace::new(npc))
                .collect(),
            repulsion_ws: RepulsionWorkspace::new(centres.len(), npc),
            energies: vec![CapsuleEnergy::default(); centres.len()],
            walls: Walls::from_scene(scene)?,
            repulsion: Repulsion::from_capsules(caps),
            friction: caps.friction.filter(|f| f.coefficient > 0.0).map(|f| {
                let law = FrictionLaw {
                    coefficient: f.coefficient,
                    stiffness: f.stiffness_for(caps.repulsion_strength, caps.repulsion_range),
                    contacts: f.contacts,
                };
                Friction::new(law, npc * centres.len())
            }),
            kappa_b: caps.bending_ratio * kappa_s * caps.radius * caps.radius,
            kappa_v: caps.volume_modulus,
            law,
            positions,
            nodes_per_capsule: npc,
            reference,
            mesh,
            pool: Arc::new(pool),
        })
    }

    /// Number of capsules.
    pub fn count(&self) -> usize {
        self.energies.len()
    }

    /// Threads of the pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// The set's thread pool (for work on its capsules that is not a force evaluation, such as
    /// the health checks).
    pub fn pool(&self) -> Arc<rayon::ThreadPool> {
        self.pool.clone()
    }

    /// Runs `body` inside the set's thread pool; force evaluations inside then hand no job to
    /// the pool from outside (the time loop of a participant runs this way).
    pub fn in_pool<R: Send>(&mut self, body: impl FnOnce(&mut CapsuleSet) -> R + Send) -> R {
        let pool = self.pool.clone();
        pool.install(|| body(self))
    }

    /// Clears `forces` and adds strain, volume and bending forces of every capsule (parallel
    /// over capsules). Returns the summed energies (repulsion stats empty).
    pub fn compute_internal_forces(&mut self) -> ForceSummary {
        let pool = self.pool.clone();
        pool.install(|| {
            let npc = self.nodes_per_capsule;
            let (law, reference, kv, kb) = (self.law, &self.reference, self.kappa_v, self.kappa_b);
            let triangles = &reference.triangles;
            self.positions
                .par_chunks(npc)
                .zip(self.forces.par_chunks_mut(npc))
                .zip(self.bending.par_iter_mut())
                .zip(self.energies.par_iter_mut())
                .for_each(|(((x, f), ws), e)| {
                    f.fill(Vector3::zeros());
                    e.strain = match &law {
                        Law::NeoHookean(l) => add_strain_forces(l, reference, x, f),
                        Law::Skalak(l) => add_strain_forces(l, reference, x, f),
                    };
                    e.volume = add_volume_forces(kv, reference, x, f);
                    e.bending = add_bending_forces(kb, triangles, x, ws, f);
                });
        });
        let mut s = ForceSummary::default();
        for e in &self.energies {
            s.strain += e.strain;
            s.volume += e.volume;
            s.bending += e.bending;
        }
        s
    }

    /// Adds capsule–capsule and capsule–wall repulsion to `forces` (cell lists), and the
    /// friction at its contacts when the set has friction (which updates the springs: call it
    /// once per step).
    pub fn add_repulsion_forces(
        &mut self,
    ) -> Result<(RepulsionStats, FrictionStats), CapsuleError> {
        let mut friction = self.friction.as_mut();
        if let Some(f) = friction.as_mut() {
            f.contacts.clear();
        }
        let stats = add_repulsion_recording(
            &self.repulsion,
            &self.walls,
            &self.positions,
            self.nodes_per_capsule,
            &mut self.repulsion_ws,
            &mut self.forces,
            friction.as_mut().map(|f| &mut f.contacts),
        )?;
        let friction_stats = friction
            .map(|f| f.apply(&self.walls, &self.positions, &mut self.forces))
            .unwrap_or_default();
        Ok((stats, friction_stats))
    }

    /// Deforms every capsule about its centroid: stretches (sx, sy, sz) along the axes and a
    /// seeded radial wobble of relative amplitude `wobble` (benchmarks and tests use it to get
    /// every force term non-zero).
    pub fn stretch(&mut self, stretch: [f64; 3], wobble: f64, seed: u64) {
        let npc = self.nodes_per_capsule;
        let mut rng = crate::placement::Rng::new(seed);
        for capsule in self.positions.chunks_mut(npc) {
            let c = capsule.iter().sum::<Vector3<f64>>() / npc as f64;
            for p in capsule.iter_mut() {
                let w = 1.0 + wobble * (2.0 * rng.next_f64() - 1.0);
                let d = *p - c;
                *p = c + Vector3::new(d.x * stretch[0], d.y * stretch[1], d.z * stretch[2]) * w;
            }
        }
    }

    /// Removes every capsule k with `keep[k] == false` (capsules that left through the outlet),
    /// keeping the others in their order: positions, forces and per-capsule workspaces shrink
    /// (no reallocation). Returns the number removed.
    ///
    /// Panics if `keep.len()` ≠ [`CapsuleSet::count`].
    pub fn retain_capsules(&mut self, keep: &[bool]) -> usize {
        assert_eq!(keep.len(), self.count(), "one keep flag per capsule");
        let npc = self.nodes_per_capsule;
        let removed = compact_chunks(&mut self.positions, npc, keep);
        compact_chunks(&mut self.forces, npc, keep);
        compact_chunks(&mut self.bending, 1, keep);
        compact_chunks(&mut self.energies, 1, keep);
        if let Some(f) = &mut self.friction {
            f.retain_capsules(keep, npc);
        }
        removed
    }

    /// All membrane forces at the current positions: internal forces, then repulsion.
    pub fn compute_forces(&mut self) -> Result<ForceSummary, CapsuleError> {
        let mut s = self.compute_internal_forces();
        (s.repulsion, s.friction) = self.add_repulsion_forces()?;
        Ok(s)
    }
}

/// Keeps the chunks of `chunk` elements whose flag in `keep` is set, in order, and truncates
/// `v` to them; returns the number of chunks dropped. Used for every per-capsule array.
pub fn compact_chunks<T>(v: &mut Vec<T>, chunk: usize, keep: &[bool]) -> usize {
    let mut to = 0;
    for (from, &k) in keep.iter().enumerate() {
        if k {
            if to != from {
                for i in 0..chunk {
                    v.swap(to * chunk + i, from * chunk + i);
                }
            }
            to += 1;
        }
    }
    v.truncate(to * chunk);
    keep.len() - to
}

#[cfg(test)]
mod compaction_tests {
    use super::compact_chunks;

    #[test]
    fn compaction_keeps_the_flagged_chunks_in_order() {
        let mut v: Vec<u32> = (0..12).collect();
        let removed = compact_chunks(&mut v, 3, &[true, false, true, false]);
        assert_eq!(removed, 2);
        assert_eq!(v, [0, 1, 2, 6, 7, 8]);
        let mut w: Vec<u32> = (0..4).collect();
        assert_eq!(compact_chunks(&mut w, 1, &[false, false, false, true]), 3);
        assert_eq!(w, [3]);
        let mut all: Vec<u32> = (0..4).collect();
        assert_eq!(compact_chunks(&mut all, 2, &[true, true]), 0);
        assert_eq!(all, [0, 1, 2, 3]);
    }
}
