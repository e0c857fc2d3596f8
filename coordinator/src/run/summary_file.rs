//! `DIR/summary.json`: the outcome of a run in one small file for scripts — state, T_evac,
//! N(∞), steps, wall time, the split per step and the versions of every component. Written
//! atomically (temporary file + rename) at the end of every run, failed ones included.

use std::path::{Path, PathBuf};

use protocol::messages::{ICEORYX2_VERSION, PROTOCOL_VERSION};
use protocol::scene::{Derived, Scene};
use serde::Serialize;

use super::late_clearing::LateClearing;
use super::{RunError, RunSummary};
use crate::clog::{EscapeFlux, middle_half_flux};
use crate::output::OutputError;

/// File name of the summary inside the output directory.
pub const SUMMARY_NAME: &str = "summary.json";

#[derive(Serialize)]
struct Versions<'a> {
    clogsim: &'a str,
    /// The git commit the coordinator was built from ([`crate::SOURCE_COMMIT`]).
    source_commit: &'a str,
    protocol: u32,
    iceoryx2: &'a str,
    /// As each participant announced itself in `hello`.
    participants: &'a [String],
}

#[derive(Serialize)]
struct Blockage {
    start_step: u64,
    end_step: Option<u64>,
    flow_throughs: f64,
    transient: bool,
}

#[derive(Serialize)]
struct Summary<'a> {
    scene: &'a str,
    run_id: String,
    /// `completed`, `interrupted` (checkpoint written; `clogsim resume` continues) or `failed`.
    run_state: &'a str,
    /// Why the run ended (or the error).
    reason: String,
    /// `evacuated`, `clogged`, `undecided`; absent for scenes without capsules or constriction.
    state: Option<&'a str>,
    state_reason: Option<&'a str>,
    decided_step: Option<u64>,
    /// T_evac in time steps (N(t) = N), if evacuated.
    t_evac: Option<u64>,
    /// N(∞): escapees at the end.
    n_escaped: Option<usize>,
    /// N: capsules at the start.
    n_capsules: Option<usize>,
    escape_steps: Option<Vec<Option<u64>>>,
    /// dN/dt over the middle half of the escapes (docs/CLOGGING.md), once ⌈3N/4⌉ escaped.
    escape_flux: Option<EscapeFlux>,
    blockages: Option<Vec<Blockage>>,
    /// With `--run-on`: the blockage that decided the run *clogged* ended later (progress came
    /// back); absent otherwise. The decision itself is never revised.
    #[serde(skip_serializing_if = "Option::is_none")]
    cleared_after_decision: Option<LateClearing>,
    /// τ: flow-through times of the opening over the run, on `clock`.
    flow_throughs: Option<f64>,
    /// The clock of τ and of the window: `free-flow` or `flow` (docs/CLOGGING.md).
    clock: Option<&'a str>,
    /// Q_free, the highest flow rate of the run (volume per step); t_c on the free-flow clock
    /// is V_c/Q_free. Absent for a run resumed from a checkpoint older than the clock.
    peak_flow: Option<f64>,
    /// Largest |V − V₀|/V₀ of any capsule over the run.
    max_volume_drift: Option<f64>,
    /// Smallest gap within the repulsion range over the run (Δx; absent: never within δ₀).
    min_gap: Option<f64>,
    width_ratio: Option<f64>,
    capillary_number: Option<f64>,
    shear_modulus: Option<f64>,
    /// Contact friction of the capsules (`[capsules.friction]`, beyond the paper); absent
    /// without it.
    #[serde(skip_serializing_if = "Option::is_none")]
    friction: Option<FrictionSummary>,
    steps: Option<u64>,
    wall_seconds: Option<f64>,
    ms_per_step: Option<f64>,
    /// Milliseconds per step: LBM, IBM, membrane, rest (exchange, waiting, output).
    split_ms_per_step: Option<[f64; 4]>,
    results: String,
    versions: Versions<'a>,
}

/// μ, the k_t in use (given or default) and which contacts, of a scene's contact friction.
#[derive(Serialize)]
struct FrictionSummary {
    coefficient: f64,
    stiffness: f64,
    contacts: protocol::scene::FrictionContacts,
}

/// Writes `dir/summary.json` for the outcome of a run of `scene`; returns its path.
pub fn write_summary(
    dir: &Path,
    scene: &Scene,
    run_id: u64,
    outcome: &Result<RunSummary, RunError>,
    participants: &[String],
) -> Result<PathBuf, OutputError> {
    let derived = Derived::of(scene);
    let width_ratio = match (derived.opening, &scene.capsules) {
        (Some(d), Some(c)) => Some(d as f64 / (2.0 * c.radius)),
        _ => None,
    };
    let ok = outcome.as_ref().ok();
    let clog = ok.and_then(|s| s.clog.as_ref());
    let participants = ok.map_or(participants, |s| s.participants.as_slice());
    let split = ok.map(|s| {
        let k = 1e3 / s.steps.max(1) as f64;
        let t = &s.split;
        let rest = (s.wall_seconds - t.lbm - t.ibm - t.membrane).max(0.0);
        [t.lbm * k, t.ibm * k, t.membrane * k, rest * k]
    });
    let summary = Summary {
        scene: &scene.name,
        run_id: format!("{run_id:016x}"),
        run_state: match ok {
            Some(s) if s.interrupted => "interrupted",
            Some(_) => "completed",
            None => "failed",
        },
        reason: match outcome {
            Ok(s) => s.reason.clone(),
            Err(e) => e.to_string(),
        },
        state: clog.map(|c| c.state.as_str()),
        state_reason: clog.map(|c| c.reason.as_str()),
        decided_step: clog.and_then(|c| c.decided_step),
        t_evac: clog.and_then(|c| c.evacuation_step),
        n_escaped: clog.map(|c| c.escapees),
        n_capsules: scene.capsules.as_ref().map(|c| c.count),
        escape_steps: clog.map(|c| c.escape_steps.clone()),
        escape_flux: match (clog, scene.capsules.as_ref()) {
            (Some(c), Some(caps)) => middle_half_flux(&c.escape_steps, caps.count),
            _ => None,
        },
        blockages: clog.map(|c| {
            c.blockages
                .iter()
                .map(|&(start_step, end_step, flow_throughs)| Blockage {
                    start_step,
                    end_step,
                    flow_throughs,
                    transient: end_step.is_some(),
                })
                .collect()
        }),
        cleared_after_decision: clog.and_then(|c| c.late_clearing()),
        flow_throughs: clog.map(|c| c.flow_throughs),
        clock: clog.map(|c| c.clock),
        peak_flow: clog.and_then(|c| c.peak_flow),
        max_volume_drift: ok.and_then(|s| s.health.map(|h| h.max_volume_drift)),
        min_gap: ok.and_then(|s| s.health.and_then(|h| h.min_gap)),
        width_ratio,
        capillary_number: derived.capillary_number,
        shear_modulus: derived.shear_modulus,
        friction: scene.capsules.as_ref().and_then(|c| {
            c.friction.map(|f| FrictionSummary {
                coefficient: f.coefficient,
                stiffness: f.stiffness_for(c.repulsion_strength, c.repulsion_range),
                contacts: f.contacts,
            })
        }),
        steps: ok.map(|s| s.steps),
        wall_seconds: ok.map(|s| s.wall_seconds),
        ms_per_step: ok.map(|s| 1e3 * s.wall_seconds / s.steps.max(1) as f64),
        split_ms_per_step: split,
        results: dir.join("results.h5").display().to_string(),
        versions: Versions {
            clogsim: env!("CARGO_PKG_VERSION"),
            source_commit: crate::SOURCE_COMMIT,
            protocol: PROTOCOL_VERSION,
            iceoryx2: ICEORYX2_VERSION,
            participants,
        },
    };
    let path = dir.join(SUMMARY_NAME);
    let text = serde_json::to_string_pretty(&summary)
        .map_err(|e| OutputError::invalid(&path, format!("encoding the summary: {e}")))?;
    let tmp = dir.join(format!(".{SUMMARY_NAME}.tmp"));
    std::fs::write(&tmp, text + "\n").map_err(OutputError::io(&tmp, "writing the summary"))?;
    std::fs::rename(&tmp, &path).map_err(OutputError::io(&path, "renaming the summary"))?;
    Ok(path)
}
