//! The capsules' part of a leg's end: the membrane's roster and node snapshot into the
//! recorder, its health (with the once-only overlap warning), and the clog watch's record (with
//! the once-only report of its decision).

use protocol::messages::MembraneStatus;

use crate::clog::ClogWatch;
use crate::output::{ClogOutput, ResultsFile};

use super::RunError;
use super::capsule_recorder::CapsuleRecorder;
use super::membrane_link::MembraneLink;
use super::run_summary::write_clog_attributes;

/// What the loop remembers about the capsules from one leg to the next.
#[derive(Debug, Clone)]
pub(super) struct CapsuleLoop {
    /// Capsule centroids at the last record, for the clog watch (one buffer, reused).
    pub centroids: Vec<Option<[f64; 3]>>,
    /// An overlap (gap < 0) was reported and `first_overlap_step` written; a resumed run keeps
    /// the first one.
    pub overlap_reported: bool,
    /// The clog watch's decision was reported and its attributes written.
    pub decision_reported: bool,
    /// ε̄ of the scene, named in the overlap warning (lattice units).
    pub repulsion_strength: f64,
}

/// The end of a leg as the fluid reported it.
#[derive(Debug, Clone, Copy)]
pub(super) struct LegEnd {
    /// Lattice step reached.
    pub step: u64,
    /// Flow rate Q through the channel at `step` (lattice units).
    pub flow_rate: f64,
    /// The meshes are written at this step.
    pub want_mesh: bool,
}

/// What the capsules' part of a leg found.
#[derive(Debug, Clone)]
pub(super) struct CapsuleLegOutcome {
    /// Escapees, clock, state and health for the progress line (starts with two spaces).
    pub progress_text: String,
    /// The clog watch decided the run at this leg: why.
    pub decided: Option<String>,
}

/// Takes the membrane's roster and nodes of `end.step` into `recorder`, notes its status `ms`,
/// and advances the clog watch (with its output) when the run has one.
pub(super) fn record_capsule_leg<S: iceoryx2::service::Service>(
    state: &mut CapsuleLoop,
    recorder: &mut CapsuleRecorder,
    link: &mut MembraneLink<S>,
    ms: &MembraneStatus,
    end: LegEnd,
    clog: Option<(&mut ClogWatch, &mut ClogOutput)>,
    results: &mut ResultsFile,
) -> Result<CapsuleLegOutcome, RunError> {
    let step = end.step;
    if ms.header.step != step {
        return Err(RunError::Missing {
            what: format!(
                "lockstep: the fluid reached step {step}, the membrane step {}",
                ms.header.step
            ),
        });
    }
    let n0 = recorder.topology().capsules;
    if let Some(r) = link.take_roster(n0)? {
        recorder.set_roster(r);
    }
    let npc = recorder.topology().nodes_per_capsule;
    link.take_capsules(step, n0, npc, |x, u| {
        recorder.record(step, x, u, end.want_mesh)
    })?;
    recorder.note_status(ms)?;
    if ms.min_gap < 0.0 && !state.overlap_reported {
        // Nodes of two capsules, or a node and a wall, crossed: the repulsion is too weak for
        // the load. Said once; the health series keeps every value.
        tracing::warn!(
            step,
            min_gap = ms.min_gap,
            "overlap: a membrane node crossed another capsule's membrane or a wall (gap {:.3} Δx < 0) in the steps up to {step}; raise capsules.repulsion_strength (ε̄ = {:e}) — /capsules/health/min_gap has the series",
            ms.min_gap,
            state.repulsion_strength
        );
        results.set_attribute(crate::output::FIRST_OVERLAP_STEP, &step.to_string())?;
        state.overlap_reported = true;
    }
    let health = format!(
        "  ΔV/V₀ ≤ {:.1e}  gap ≥ {:.2}",
        ms.max_volume_drift, ms.min_gap
    );
    let Some((watch, output)) = clog else {
        return Ok(CapsuleLegOutcome {
            progress_text: health,
            decided: None,
        });
    };
    let was_decided = watch.decision().is_some();
    recorder.centroids_into(&mut state.centroids);
    let rec = watch.observe(step, end.flow_rate, &state.centroids);
    output.append(&rec, watch.escape_steps(), watch.blockages())?;
    if let (Some(by), Some(b)) = (rec.progress, watch.blockages().last())
        && b.end_step == Some(step)
    {
        tracing::info!(
            step,
            "the blockage since step {} ended after {:.2} t_c: {}",
            b.start_step,
            b.flow_throughs,
            by.describe(watch.opening_x())
        );
    }
    let progress_text = format!(
        "  N = {}/{n0}  τ = {:.2} t_c (still {:.2})  {}{health}",
        rec.escapees,
        rec.flow_throughs,
        rec.since_progress,
        watch.state().name()
    );
    let mut decided = None;
    if let (false, Some(d)) = (was_decided || state.decision_reported, watch.decision()) {
        tracing::info!(step, state = d.state.name(), "{}", d.reason);
        write_clog_attributes(results, watch)?;
        state.decision_reported = true;
        decided = Some(d.reason.clone());
    }
    Ok(CapsuleLegOutcome {
        progress_text,
        decided,
    })
}
