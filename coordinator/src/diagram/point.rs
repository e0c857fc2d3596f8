//! One run as a point of the state diagram: its knobs (D/d, Ca and what else sets the physics)
//! and its outcome (the clog state, T_evac, N(t)), read from its `results.h5`.
//!
//! Lattice units: time in time steps, lengths in lattice spacings.

use std::path::{Path, PathBuf};

use protocol::scene::Derived;

use super::DiagramError;
use crate::plot::read::Results;

/// The clog state of a run (`clog_state` of its results file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunState {
    /// Every capsule escaped: T_evac is known.
    Evacuated,
    /// A blockage outlasted the clog window (docs/CLOGGING.md).
    Clogged,
    /// Neither yet: still running, interrupted, stopped at its step limit, or failed.
    Undecided,
}

impl RunState {
    /// The state named by `clog_state` ("evacuated", "clogged"; anything else is undecided).
    pub fn from_record(state: Option<&str>) -> RunState {
        match state {
            Some("evacuated") => RunState::Evacuated,
            Some("clogged") => RunState::Clogged,
            _ => RunState::Undecided,
        }
    }

    /// Its name in tables and legends.
    pub fn name(self) -> &'static str {
        match self {
            RunState::Evacuated => "evacuated",
            RunState::Clogged => "clogged",
            RunState::Undecided => "undecided",
        }
    }
}

/// A run's knobs and outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct RunPoint {
    /// The results file.
    pub path: PathBuf,
    /// The scene's name.
    pub name: String,
    /// D/d: opening width over capsule diameter.
    pub width_ratio: f64,
    /// Ca = ρνrγ̇/κ_s (SPEC.md §1), given or derived from κ_s.
    pub capillary_number: f64,
    /// κ_s: membrane shear modulus (lattice units).
    pub shear_modulus: f64,
    /// Seed of the random arrangement; `None` for capsules placed by hand.
    pub seed: Option<u64>,
    /// μ: contact friction coefficient (0 without `[capsules.friction]`, the paper's contact).
    pub friction: f64,
    /// ε̄: repulsion strength.
    pub repulsion: f64,
    /// f_z: body force per cell along the channel.
    pub body_force: f64,
    /// N: capsules in the scene.
    pub capsules: usize,
    /// r: capsule radius (lattice spacings).
    pub radius: f64,
    /// The clog state.
    pub state: RunState,
    /// `clog_state` as recorded ("running", "interrupted", … for undecided runs).
    pub state_label: String,
    /// Step at which the state was decided.
    pub decided_step: Option<f64>,
    /// T_evac (time steps), for an evacuated run.
    pub t_evac: Option<f64>,
    /// Last record of N(t): the escapees so far (N(∞) of a decided run).
    pub escaped: u64,
    /// Step of the last record.
    pub last_step: u64,
    /// N(t): (time in time steps, escapees) at every record.
    pub escapees: Vec<(f64, f64)>,
}

impl RunPoint {
    /// Reads the point of the results file `path` (a `results.h5`; see
    /// [`crate::plot::results_path`] for directories).
    ///
    /// [`DiagramError::NotAPoint`] when the scene has no capsules or no constriction (it has no
    /// D/d), or no Ca; the file errors of [`Results`] otherwise.
    pub fn read(path: &Path) -> Result<RunPoint, DiagramError> {
        let results = Results::open(path)?;
        let scene = &results.scene;
        let not_a_point = |missing: &str| DiagramError::NotAPoint {
            path: path.to_path_buf(),
            missing: missing.to_owned(),
        };
        let capsules = scene
            .capsules
            .as_ref()
            .ok_or_else(|| not_a_point("[capsules] in its scene (a pure-fluid run)"))?;
        let derived = Derived::of(scene);
        let opening = derived
            .opening
            .filter(|_| scene.geometry.constriction.is_some())
            .ok_or_else(|| not_a_point("[geometry.constriction] in its scene, so no D/d"))?;
        let (capillary_number, shear_modulus) = derived
            .capillary_number
            .zip(derived.shear_modulus)
            .ok_or_else(|| not_a_point("capsules.capillary_number or capsules.shear_modulus"))?;
        let outcome = results.clog_outcome()?;
        let series = results.clogging("the state diagram")?;
        let state = RunState::from_record(outcome.state.as_deref());
        Ok(RunPoint {
            path: path.to_path_buf(),
            name: scene.name.clone(),
            width_ratio: opening as f64 / (2.0 * capsules.radius),
            capillary_number,
            shear_modulus,
            seed: capsules.placement.seed,
            friction: capsules.friction.as_ref().map_or(0.0, |f| f.coefficient),
            repulsion: capsules.repulsion_strength,
            body_force: scene.fluid.body_force[2],
            capsules: capsules.count,
            radius: capsules.radius,
            state,
            state_label: outcome.state.unwrap_or_else(|| "not recorded".to_owned()),
            decided_step: outcome.decided_step,
            t_evac: outcome.t_evac.filter(|_| state == RunState::Evacuated),
            escaped: series.escapees.last().copied().unwrap_or(0),
            last_step: series.step.last().copied().unwrap_or(0),
            escapees: series
                .time
                .iter()
                .zip(&series.escapees)
                .map(|(&t, &n)| (t, n as f64))
                .collect(),
        })
    }
}
