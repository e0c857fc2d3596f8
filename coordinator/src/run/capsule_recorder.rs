//! Turns the membrane's capsule snapshots into output: per-capsule observables (centroid,
//! velocity, Taylor deformation D, inclination θ, volume and area drift) at every status
//! record, and meshes at the mesh interval, in results.h5 and capsules.xmf.
//!
//! Observables are computed here, by the coordinator, from the node positions and velocities
//! and the announced topology, so that every membrane participant (ours or another model that
//! speaks the protocol) gets the same definitions. Shear plane: flow along z, gradient along y
//! (the axis the moving walls bound).

use membrane_proc::observables::{CapsuleObservables, capsule_observables};
use protocol::messages::MembraneStatus;
use protocol::scene::Scene;

use super::RunError;
use super::bookkeeping::RecorderTotals;
use super::membrane_link::{Roster, Topology};
use crate::output::{CapsuleLayout, CapsuleOutput, HealthOutput, ResultsFile};

/// Flow direction (z).
const FLOW_AXIS: usize = 2;
/// Shear gradient direction (y).
const GRADIENT_AXIS: usize = 1;

/// The capsule output of one run.
pub struct CapsuleRecorder {
    topology: Topology,
    output: CapsuleOutput,
    health: HealthOutput,
    observables: Vec<CapsuleObservables>,
    /// Original indices of the capsules present, in array order (the membrane's roster).
    present: Vec<u32>,
    /// Latest observables per capsule (for summaries and reports).
    pub latest_step: u64,
    /// Seconds the membrane reported computing, summed.
    pub compute_seconds: f64,
    /// Seconds the membrane reported waiting for the fluid, summed.
    pub wait_seconds: f64,
    /// Largest |V − V₀|/V₀ reported so far.
    pub max_volume_drift: f64,
    /// Smallest gap reported so far (lattice units).
    pub min_gap: f64,
}

impl CapsuleRecorder {
    /// Sets up the capsule output for `topology` (checked against the scene's capsule count);
    /// with `resume_step`, reopens the output of the interrupted run instead.
    pub fn new(
        topology: Topology,
        scene: &Scene,
        results: &ResultsFile,
        resume_step: Option<u64>,
    ) -> Result<CapsuleRecorder, RunError> {
        let expected = scene.capsules.as_ref().map_or(0, |c| c.count);
        if topology.capsules != expected {
            return Err(RunError::Missing {
                what: format!(
                    "a topology for the scene's {expected} capsules (the membrane announced {})",
                    topology.capsules
                ),
            });
        }
        let output = match resume_step {
            Some(step) => CapsuleOutput::reopen(results, step)?,
            None => results.capsule_output(&CapsuleLayout {
                count: topology.capsules,
                nodes_per_capsule: topology.nodes_per_capsule,
                triangles: &topology.triangles,
                reference_volume: topology.reference_volume,
                reference_area: topology.reference_area,
            })?,
        };
        let health = results.health_output(resume_step)?;
        Ok(CapsuleRecorder {
            health,
            observables: vec![CapsuleObservables::absent(); topology.capsules],
            present: (0..topology.capsules as u32).collect(),
            topology,
            output,
            latest_step: 0,
            compute_seconds: 0.0,
            wait_seconds: 0.0,
            max_volume_drift: 0.0,
            min_gap: f64::INFINITY,
        })
    }

    /// The topology.
    pub fn topology(&self) -> &Topology {
        &self.topology
    }

    /// The observables of every capsule (original index) at the last record; NaN for a
    /// capsule no longer simulated.
    pub fn observables(&self) -> &[CapsuleObservables] {
        &self.observables
    }

    /// Takes a new roster (capsules removed at the outlet).
    pub fn set_roster(&mut self, roster: Roster) {
        self.present = roster.ids;
    }

    /// Writes into `out` the centroid [x, y, z] of every capsule (original index) at the last
    /// record; `None` for a capsule no longer simulated. `out` keeps its capacity, so a buffer
    /// reused from record to record allocates once.
    pub fn centroids_into(&self, out: &mut Vec<Option<[f64; 3]>>) {
        out.clear();
        out.extend(
            self.observables
                .iter()
                .map(|o| Some(o.centroid).filter(|c| c.iter().all(|v| v.is_finite()))),
        );
    }

    /// Records the snapshot of `step` (the nodes of the capsules present, in roster order):
    /// observables always, the mesh if `mesh`.
    pub fn record(
        &mut self,
        step: u64,
        positions: &[[f64; 3]],
        velocities: &[[f64; 3]],
        mesh: bool,
    ) -> Result<(), RunError> {
        let npc = self.topology.nodes_per_capsule;
        if positions.len() != self.present.len() * npc {
            return Err(RunError::Missing {
                what: format!(
                    "a capsule snapshot of step {step} for the {} capsules of the roster: it holds {} nodes of {npc} per capsule",
                    self.present.len(),
                    positions.len()
                ),
            });
        }
        for o in self.observables.iter_mut() {
            *o = CapsuleObservables::absent();
        }
        for (&k, (x, u)) in self
            .present
            .iter()
            .zip(positions.chunks(npc).zip(velocities.chunks(npc)))
        {
            let o = &mut self.observables[k as usize];
            *o = capsule_observables(
                x,
                u,
                &self.topology.triangles,
                self.topology.reference_volume,
                self.topology.reference_area,
                FLOW_AXIS,
                GRADIENT_AXIS,
            )
            .map_err(|e| RunError::Missing {
                what: format!("observables of capsule {k} at step {step}: {e}"),
            })?;
        }
        let time = step as f64;
        self.output
            .append_observables(step, time, &self.observables)?;
        if mesh {
            self.output
                .write_mesh_of(step, time, positions, &self.present)?;
        }
        self.latest_step = step;
        Ok(())
    }

    /// The running totals (for a checkpoint).
    pub fn totals(&self) -> RecorderTotals {
        RecorderTotals {
            compute_seconds: self.compute_seconds,
            wait_seconds: self.wait_seconds,
            max_volume_drift: self.max_volume_drift,
            min_gap: self.min_gap.is_finite().then_some(self.min_gap),
        }
    }

    /// Continues from the totals of a checkpoint.
    pub fn set_totals(&mut self, t: &RecorderTotals) {
        self.compute_seconds = t.compute_seconds;
        self.wait_seconds = t.wait_seconds;
        self.max_volume_drift = t.max_volume_drift;
        self.min_gap = t.min_gap.unwrap_or(f64::INFINITY);
    }

    /// Adds the figures of a membrane status and records its health row.
    pub fn note_status(&mut self, s: &MembraneStatus) -> Result<(), RunError> {
        self.compute_seconds += s.compute_seconds;
        self.wait_seconds += s.wait_seconds;
        self.max_volume_drift = self.max_volume_drift.max(s.max_volume_drift);
        self.min_gap = self.min_gap.min(s.min_gap);
        self.health.append(s)?;
        Ok(())
    }
}
