//! What a finished run reports ([`RunSummary`]: steps, time split, health, clog state) and the
//! root attributes of the clog state in results.h5.

use std::path::PathBuf;

use crate::clog::ClogWatch;
use crate::output::{ResultsFile, StatusRecord};

use super::RunError;

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Run id.
    pub run_id: u64,
    /// Steps done.
    pub steps: u64,
    /// Wall time of the run (after start-up) in seconds.
    pub wall_seconds: f64,
    /// Seconds the fluid spent stepping (LBM and IBM, not waiting).
    pub compute_seconds: f64,
    /// Where the time went (seconds summed over the run).
    pub split: TimeSplit,
    /// Fluid nodes.
    pub fluid_nodes: u64,
    /// Last status.
    pub last: StatusRecord,
    /// Why the run ended.
    pub reason: String,
    /// results.h5.
    pub results: PathBuf,
    /// Escapees and the clog decision (scenes with capsules and a constriction).
    pub clog: Option<ClogSummary>,
    /// Name and version each participant announced in its `hello`.
    pub participants: Vec<String>,
    /// Stopped by Ctrl-C or SIGTERM after writing a checkpoint (`clogsim resume` continues).
    pub interrupted: bool,
    /// Step of the last checkpoint written, if any.
    pub checkpoint_step: Option<u64>,
    /// Membrane health over the whole run (scenes with capsules).
    pub health: Option<CapsuleHealth>,
}

/// Membrane health over a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapsuleHealth {
    /// Largest |V − V₀|/V₀ of any capsule at any step.
    pub max_volume_drift: f64,
    /// Smallest node–node or node–wall gap within the repulsion range δ₀ (Δx); `None` if no
    /// node ever came within δ₀.
    pub min_gap: Option<f64>,
}

/// Escapees and the clog state at the end of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct ClogSummary {
    /// `evacuated`, `clogged` or `undecided`.
    pub state: String,
    /// Why it was decided (or why not).
    pub reason: String,
    /// Step of the decision.
    pub decided_step: Option<u64>,
    /// T_evac (steps), if evacuated.
    pub evacuation_step: Option<u64>,
    /// N(t) at the end.
    pub escapees: usize,
    /// N.
    pub capsules: usize,
    /// Escape step per capsule (original index).
    pub escape_steps: Vec<Option<u64>>,
    /// Blockages: (start, end, length in t_c); end `None` if still blocked.
    pub blockages: Vec<(u64, Option<u64>, f64)>,
    /// τ: flow-through times of the opening over the run (on `clock`).
    pub flow_throughs: f64,
    /// The clock of τ: `free-flow` or `flow` (docs/CLOGGING.md, "The clock").
    pub clock: &'static str,
    /// Q_free: the highest flow rate of the run (volume per step), if known.
    pub peak_flow: Option<f64>,
}

/// Where the time of a run went, in seconds summed over all steps, as the participants measured
/// it. Fluid compute = LBM + IBM; the rest of the wall time is exchange, waiting and output.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TimeSplit {
    /// Fluid: stream–collide (compute minus IBM).
    pub lbm: f64,
    /// Fluid: IBM weights, spreading, interpolation, clearing the force field.
    pub ibm: f64,
    /// Fluid: waiting for membrane nodes.
    pub fluid_wait: f64,
    /// Membrane: forces, advection, health checks, publishing.
    pub membrane: f64,
    /// Membrane: waiting for fluid velocities.
    pub membrane_wait: f64,
}

impl TimeSplit {
    /// One line, milliseconds per step.
    pub fn per_step(&self, steps: u64, wall: f64) -> String {
        let k = 1e3 / steps.max(1) as f64;
        let accounted = self.lbm + self.ibm + self.membrane;
        format!(
            "{:.3} ms/step wall: fluid LBM {:.3}, IBM {:.3}, membrane {:.3}, exchange + coordination {:.3} (fluid waited {:.3}, membrane waited {:.3})",
            wall * k,
            self.lbm * k,
            self.ibm * k,
            self.membrane * k,
            (wall - accounted).max(0.0) * k,
            self.fluid_wait * k,
            self.membrane_wait * k
        )
    }
}

/// The summary of a clog watch.
pub(super) fn clog_summary(w: &ClogWatch) -> ClogSummary {
    let d = w.decision();
    ClogSummary {
        state: w.state().name().into(),
        reason: d.map_or_else(
            || "not decided: no evacuation and no blockage outlasting the window before the run ended".into(),
            |d| d.reason.clone(),
        ),
        decided_step: d.map(|d| d.step),
        evacuation_step: w.evacuation_step(),
        escapees: w.escapees(),
        capsules: w.escape_steps().len(),
        escape_steps: w.escape_steps().to_vec(),
        blockages: w
            .blockages()
            .iter()
            .map(|b| (b.start_step, b.end_step, b.flow_throughs))
            .collect(),
        flow_throughs: w.flow_throughs(),
        clock: w.clock().name(),
        peak_flow: w.peak_flow(),
    }
}

/// Root attributes of the clog state: `clog_state`, `clog_reason`, `clog_decided_step`,
/// `t_evac` (steps; "nan" if not evacuated), `n_escaped`.
pub(super) fn write_clog_attributes(
    results: &mut ResultsFile,
    w: &ClogWatch,
) -> Result<(), RunError> {
    let s = clog_summary(w);
    results.set_attribute("clog_state", &s.state)?;
    results.set_attribute("clog_reason", &s.reason)?;
    results.set_attribute(
        "clog_decided_step",
        &s.decided_step.map_or("nan".into(), |v| v.to_string()),
    )?;
    results.set_attribute(
        "t_evac",
        &s.evacuation_step.map_or("nan".into(), |v| v.to_string()),
    )?;
    results.set_attribute("n_escaped", &s.escapees.to_string())?;
    Ok(())
}
