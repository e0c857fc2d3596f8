//! Escapees and clog detection (SPEC.md §6, docs/CLOGGING.md).
//!
//! Fed one record per status interval — the step, the flow rate Q the fluid reports and the
//! centroid of every capsule present — the [`ClogWatch`] keeps:
//!
//! - **N(t)**, the escapees: capsules whose centroid has passed the constriction exit,
//!   z ≥ z_exit = L_in + L_obst (a capsule removed at the outlet has passed it too). The escape
//!   step of a capsule is the first record at which it is past the exit (resolution: one
//!   status interval).
//! - **Time in flow-through times of the opening**, τ = ∫ Q dt / V_c (trapezoidal rule over the
//!   records), V_c = D·H·L_obst. With the default clock (`run.clog.clock = "free-flow"`) Q is
//!   the highest flow rate reported so far, Q_free: τ grows by one each time the free opening
//!   would have been flushed once, a fixed number of steps once the flow has developed. With
//!   `clock = "flow"` Q is the flow rate of each record: τ then counts the fluid that actually
//!   passed, and slows — for a perfect seal, stops — as a blockage seals the opening.
//! - **Progress**: a record at which some capsule escaped, or some *watched* capsule advanced
//!   its centroid by at least `progress`·d along z since the last progress record (every
//!   reference position is reset at each progress record). Watched (`run.clog.watch`): by
//!   default the capsules in front of the opening — centroid z in the entrance zone
//!   [L_in − `entrance_depth`·d, z_exit), any x — or, while that zone is empty, every capsule
//!   upstream of the exit; with `watch = "opening"` only those of the zone whose centroid x is
//!   within a radius of the opening's x range (in line with it), or every capsule upstream
//!   while none is; with `watch = "upstream"` always every capsule upstream of the exit.
//! - **Blockages**: a stretch without progress that lasts at least `blockage` t_c is a
//!   blockage; if progress comes back it is recorded as **transient** (start, end). If it lasts
//!   `window` t_c the run is decided **clogged**, at that record. The run is decided
//!   **evacuated** when N(t) = N (T_evac = that record's time).
//!
//! Time is in lattice time steps, lengths in lattice spacings.

use protocol::scene::{ClogClock, ClogCriterion, ClogWatched, ConstrictionBlocks, Derived, Scene};
use serde::{Deserialize, Serialize};

/// The state of a run as far as clogging goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ClogState {
    /// Not decided yet.
    Undecided,
    /// Every capsule escaped.
    Evacuated,
    /// A blockage outlasted the window.
    Clogged,
}

impl ClogState {
    /// Lower-case name as written to the results (`undecided`, `evacuated`, `clogged`).
    pub fn name(self) -> &'static str {
        match self {
            ClogState::Undecided => "undecided",
            ClogState::Evacuated => "evacuated",
            ClogState::Clogged => "clogged",
        }
    }
}

/// A stretch of time without progress that lasted at least the blockage threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Blockage {
    /// Step of the last progress record before it.
    pub start_step: u64,
    /// Step of the progress record that ended it (`None`: still blocked).
    pub end_step: Option<u64>,
    /// Its length in flow-through times of the opening (so far, if not ended).
    pub flow_throughs: f64,
}

/// The decision, once taken.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// Evacuated or clogged.
    pub state: ClogState,
    /// Step of the record at which it was decided.
    pub step: u64,
    /// Capsules whose centroid lay in front of the opening when a clog was decided (x within
    /// the opening, z within 1.5 d upstream of the constriction or inside it): > 0 means the
    /// opening itself is plugged (an arch); 0 means the capsules left are held elsewhere (e.g.
    /// in the corners of the entrance) while the opening is free.
    pub in_front: usize,
    /// Why, in words (with the numbers).
    pub reason: String,
}

/// Escapee counting and the clog criterion of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClogWatch {
    exit_z: f64,
    /// x range [x_lo, x_hi] of the opening and z range [z_lo, z_exit) of "in front of it".
    front: [f64; 3],
    /// Upstream end z of the entrance zone [z, z_exit) whose capsules are watched for progress
    /// (`watch = "entrance"`): L_in − `entrance_depth`·d. `None` in a watch made without the
    /// scene's geometry (every capsule upstream of the exit is then in the zone).
    #[serde(default)]
    entrance_z: Option<f64>,
    opening_volume: f64,
    criterion: ClogCriterion,
    diameter: f64,
    /// Escape step per capsule (original index), `None` until it escapes.
    escape_step: Vec<Option<u64>>,
    /// Reference centroid z per capsule for the progress test.
    reference_z: Vec<f64>,
    /// Whether a record was observed (the first one sets the references).
    started: bool,
    escapees: usize,
    /// τ: flow-through times of the opening so far, on the clock of `clock`.
    flow_throughs: f64,
    /// The clock τ runs on. A watch saved by a clogsim older than the clock choice ran on the
    /// flow clock, and a run keeps its clock when resumed ([`ClogWatch::restore_progress`]).
    #[serde(default = "flow_clock")]
    clock: ClogClock,
    /// Q_free: the highest flow rate of the records so far (volume per step); `None` in a
    /// watch saved before it was kept (not known for the records before the resume).
    #[serde(default)]
    peak_flow: Option<f64>,
    /// τ at the last progress record.
    last_progress_tau: f64,
    last_progress_step: u64,
    /// Step and clock rate (the Q the clock ran on) of the previous record.
    previous: Option<(u64, f64)>,
    blockages: Vec<Blockage>,
    decision: Option<Decision>,
}

/// The capsules watched for progress at one record (`ClogWatch::watched`); the exit bounds
/// every kind from downstream.
#[derive(Debug, Clone, Copy)]
enum Watched {
    /// Every capsule upstream of the exit.
    Upstream,
    /// Centroid z ≥ `from_z` and, if `x` = [lo, hi], lo < centroid x < hi.
    Zone { from_z: f64, x: Option<[f64; 2]> },
}

impl Watched {
    /// Whether a capsule with centroid x, z (upstream of the exit) is watched.
    fn contains(self, x: f64, z: f64) -> bool {
        match self {
            Watched::Upstream => true,
            Watched::Zone { from_z, x: None } => z >= from_z,
            Watched::Zone {
                from_z,
                x: Some([lo, hi]),
            } => z >= from_z && x > lo && x < hi,
        }
    }
}

/// The clock of a watch saved before the clock could be chosen.
fn flow_clock() -> ClogClock {
    ClogClock::Flow
}

/// What made a record a progress record (docs/CLOGGING.md, "Progress"): the capsule that
/// reset the clock, so that a user can tell a capsule passing from a pile compacting beside
/// the opening.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ProgressBy {
    /// Capsule `capsule` (original index) passed the constriction exit or left at the outlet
    /// (the lowest such index when several did at one record).
    Escape {
        /// Original capsule index.
        capsule: usize,
    },
    /// Watched capsule `capsule` advanced its centroid along z by at least the progress
    /// threshold, from `from_z` (its reference: where it was at the last progress record) to
    /// `to_z`; `x` is its centroid's x now (lattice spacings). The capsule that advanced most
    /// when several did.
    Advance {
        /// Original capsule index.
        capsule: usize,
        /// Centroid z at the last progress record.
        from_z: f64,
        /// Centroid z now.
        to_z: f64,
        /// Centroid x now.
        x: f64,
    },
}

impl ProgressBy {
    /// In words, with where the capsule is across x against the opening `[x_lo, x_hi]`.
    pub fn describe(&self, opening_x: [f64; 2]) -> String {
        match *self {
            ProgressBy::Escape { capsule } => format!("capsule {capsule} escaped"),
            ProgressBy::Advance {
                capsule,
                from_z,
                to_z,
                x,
            } => {
                let [lo, hi] = opening_x;
                let across = if x < lo {
                    format!("{:.2} beside the opening's edge x = {lo}", lo - x)
                } else if x > hi {
                    format!("{:.2} beside the opening's edge x = {hi}", x - hi)
                } else {
                    "in line with the opening".into()
                };
                format!(
                    "capsule {capsule} advanced {:.2} along z ({from_z:.2} → {to_z:.2}) at x = {x:.2}, {across}",
                    to_z - from_z
                )
            }
        }
    }
}

/// One record of N(t) and the clock of the criterion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClogRecord {
    /// Lattice step.
    pub step: u64,
    /// N(t): escapees so far.
    pub escapees: usize,
    /// Capsules still simulated.
    pub present: usize,
    /// τ = ∫Q dt / V_c so far (Q on the watch's clock).
    pub flow_throughs: f64,
    /// Flow-through times since the last progress record.
    pub since_progress: f64,
    /// What made this record a progress record (`None`: not one, or the first record).
    pub progress: Option<ProgressBy>,
}

impl ClogWatch {
    /// The watch for a scene with capsules and a constriction; `None` otherwise (no exit to
    /// pass, nothing to decide).
    pub fn for_scene(scene: &Scene) -> Option<ClogWatch> {
        let caps = scene.capsules.as_ref()?;
        let d = Derived::of(scene);
        let blocks = ConstrictionBlocks::of_scene(scene).ok().flatten()?;
        let mut watch = ClogWatch::new(
            d.exit_z?,
            d.opening_volume?,
            2.0 * caps.radius,
            caps.count,
            scene.run.clog.clone(),
        );
        // The opening between the blocks' faces x₀ − ½ and x₀ + D − ½ (nodes 0 … W − 1 along x).
        let [x_lo, x_hi] = blocks.opening_faces();
        let start = blocks.start as f64;
        watch.front = [x_lo, x_hi, start - 3.0 * caps.radius];
        watch.entrance_z = Some(start - scene.run.clog.entrance_depth * 2.0 * caps.radius);
        Some(watch)
    }

    /// A watch for `capsules` capsules of diameter `diameter`, exit z_exit = `exit_z`, opening
    /// volume V_c = `opening_volume`.
    pub fn new(
        exit_z: f64,
        opening_volume: f64,
        diameter: f64,
        capsules: usize,
        criterion: ClogCriterion,
    ) -> ClogWatch {
        ClogWatch {
            exit_z,
            front: [f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY],
            entrance_z: None,
            opening_volume,
            clock: criterion.clock,
            peak_flow: Some(0.0),
            criterion,
            diameter,
            escape_step: vec![None; capsules],
            reference_z: vec![0.0; capsules],
            started: false,
            escapees: 0,
            flow_throughs: 0.0,
            last_progress_tau: 0.0,
            last_progress_step: 0,
            previous: None,
            blockages: Vec::new(),
            decision: None,
        }
    }

    /// Takes the record of `step`: flow rate `q` (volume per step through a cross-section) and
    /// `xyz[k]` = capsule k's centroid [x, y, z], `None` for a capsule no longer simulated
    /// (removed at the outlet: it escaped). Returns the record; [`ClogWatch::decision`] tells
    /// whether this record decided the run. Records after a decision keep counting. It runs in
    /// the time loop at every status record and allocates only when a blockage begins or the
    /// run is decided.
    pub fn observe(&mut self, step: u64, q: f64, xyz: &[Option<[f64; 3]>]) -> ClogRecord {
        let [x_lo, x_hi, z_lo] = self.front;
        let in_front = xyz
            .iter()
            .flatten()
            .filter(|c| c[0] >= x_lo && c[0] <= x_hi && c[2] >= z_lo && c[2] < self.exit_z)
            .count();
        if let Some(peak) = self.peak_flow.as_mut() {
            *peak = peak.max(q);
        }
        let rate = match (self.clock, self.peak_flow) {
            (ClogClock::FreeFlow, Some(peak)) => peak,
            // A free-flow watch always knows its peak; the flow clock needs none.
            _ => q,
        };
        if let Some((s0, r0)) = self.previous
            && step > s0
        {
            let dt = (step - s0) as f64;
            let volume = 0.5 * (r0.max(0.0) + rate.max(0.0)) * dt;
            self.flow_throughs += volume / self.opening_volume;
        }
        self.previous = Some((step, rate));
        let first = !self.started;
        self.started = true;
        // The first capsule to escape at this record, and the watched capsule that advanced
        // most past the threshold (with its reference z and its z now).
        let mut escaped: Option<usize> = None;
        let mut advanced: Option<(usize, f64, f64)> = None;
        let threshold = self.criterion.progress * self.diameter;
        let watched = self.watched(xyz);
        for (k, c) in xyz.iter().enumerate().take(self.escape_step.len()) {
            if self.escape_step[k].is_some() {
                continue;
            }
            match *c {
                Some([x, _, z]) if z < self.exit_z => {
                    let from_z = self.reference_z[k];
                    if !first
                        && watched.contains(x, z)
                        && z - from_z >= threshold
                        && advanced.is_none_or(|(_, f, t)| z - from_z > t - f)
                    {
                        advanced = Some((k, from_z, z));
                    }
                }
                // Past the exit, or removed at the outlet (which lies beyond the exit).
                _ => {
                    self.escape_step[k] = Some(step);
                    self.escapees += 1;
                    escaped.get_or_insert(k);
                }
            }
        }
        // What made this a progress record: an escape wins over an advance.
        let by = match (escaped, advanced) {
            (Some(capsule), _) => Some(ProgressBy::Escape { capsule }),
            (None, Some((capsule, from_z, to_z))) => Some(ProgressBy::Advance {
                capsule,
                from_z,
                to_z,
                x: xyz[capsule].map_or(f64::NAN, |p| p[0]),
            }),
            (None, None) => None,
        };
        let progress = by.is_some();
        let present = xyz.iter().filter(|c| c.is_some()).count();
        if progress || first {
            for (r, c) in self.reference_z.iter_mut().zip(xyz) {
                if let Some(c) = c {
                    *r = c[2];
                }
            }
            if let Some(b) = self.blockages.last_mut()
                && b.end_step.is_none()
                && !first
            {
                b.end_step = Some(step);
                b.flow_throughs = self.flow_throughs - self.last_progress_tau;
            }
            self.last_progress_tau = self.flow_throughs;
            self.last_progress_step = step;
        }
        let since = self.since_progress();
        let total = self.escape_step.len();
        if self.escapees < total && since >= self.criterion.blockage {
            match self.blockages.last_mut() {
                Some(b) if b.end_step.is_none() => b.flow_throughs = since,
                _ => self.blockages.push(Blockage {
                    start_step: self.last_progress_step,
                    end_step: None,
                    flow_throughs: since,
                }),
            }
        }
        if self.decision.is_none() {
            if self.escapees == total {
                self.decision = Some(Decision {
                    state: ClogState::Evacuated,
                    step,
                    in_front: 0,
                    reason: format!(
                        "all {total} capsules passed the constriction exit z = {} by step {step} ({:.2} flow-through times of the opening)",
                        self.exit_z, self.flow_throughs
                    ),
                });
            } else if since >= self.criterion.window {
                let plug = if in_front > 0 {
                    format!("{in_front} capsule(s) plug the opening")
                } else {
                    "no capsule in front of the opening: the ones left are held elsewhere (e.g. in the corners of the entrance) while the opening is free".into()
                };
                let watched = match watched {
                    Watched::Zone { from_z, x: None } => {
                        format!("in front of the opening (z ≥ {from_z:.1})")
                    }
                    Watched::Zone {
                        from_z,
                        x: Some([lo, hi]),
                    } => format!(
                        "in front of the opening and in line with it (z ≥ {from_z:.1}, {lo:.1} < x < {hi:.1})"
                    ),
                    Watched::Upstream => "upstream of the exit".into(),
                };
                self.decision = Some(Decision {
                    state: ClogState::Clogged,
                    step,
                    in_front,
                    reason: format!(
                        "no escapee and no capsule {watched} advanced by {:.2}·d along z for {since:.2} flow-through times of the opening (≥ window {}, {} clock) since step {}; N = {} of {total}; {plug}",
                        self.criterion.progress,
                        self.criterion.window,
                        self.clock.name(),
                        self.last_progress_step,
                        self.escapees
                    ),
                });
            }
        }
        ClogRecord {
            step,
            escapees: self.escapees,
            present,
            flow_throughs: self.flow_throughs,
            since_progress: since,
            progress: by,
        }
    }

    /// Which capsules are watched for progress at this record (`xyz`: centroid per capsule,
    /// `None` if no longer simulated). `watch = "entrance"`: those in the entrance zone
    /// [entrance_z, z_exit), any x, while some capsule not yet escaped lies there;
    /// `watch = "opening"`: those in the zone whose centroid x lies within a radius of the
    /// opening's x range, while some such capsule is there. Otherwise (and with
    /// `watch = "upstream"`) every capsule upstream of the exit.
    fn watched(&self, xyz: &[Option<[f64; 3]>]) -> Watched {
        let Some(entrance_z) = self.entrance_z else {
            return Watched::Upstream;
        };
        let r = 0.5 * self.diameter;
        let zone = match self.criterion.watch {
            ClogWatched::Upstream => return Watched::Upstream,
            ClogWatched::Entrance => Watched::Zone {
                from_z: entrance_z,
                x: None,
            },
            ClogWatched::Opening => Watched::Zone {
                from_z: entrance_z,
                x: Some([self.front[0] - r, self.front[1] + r]),
            },
        };
        let occupied = xyz.iter().zip(&self.escape_step).any(|(c, e)| {
            e.is_none() && c.is_some_and(|[x, _, z]| z < self.exit_z && zone.contains(x, z))
        });
        if occupied { zone } else { Watched::Upstream }
    }

    /// Takes over the progress of `saved` (a watch of the same scene written to a checkpoint):
    /// escapes, references, clock, blockages and decision. The criterion and geometry stay
    /// those of `self`, built from the scene, so a watch saved by an older clogsim (which may
    /// lack fields) resumes with the criterion the scene asks for now — except the clock: τ,
    /// the time since the last progress and the blockages so far are on the clock `saved` ran
    /// on, so the run keeps it. Returns the clock the scene asked for when it differs (the
    /// caller says so); `clogsim decide --clock` replays a finished run on the other one.
    pub fn restore_progress(&mut self, saved: &ClogWatch) -> Option<ClogClock> {
        let fresh = std::mem::replace(self, saved.clone());
        self.exit_z = fresh.exit_z;
        self.front = fresh.front;
        self.entrance_z = fresh.entrance_z;
        self.opening_volume = fresh.opening_volume;
        self.criterion = fresh.criterion;
        self.diameter = fresh.diameter;
        let asked = self.criterion.clock;
        self.criterion.clock = self.clock;
        (asked != self.clock).then_some(asked)
    }

    /// V_c: the fluid volume of the opening (lattice units³).
    pub fn opening_volume(&self) -> f64 {
        self.opening_volume
    }

    /// The clock τ runs on.
    pub fn clock(&self) -> ClogClock {
        self.clock
    }

    /// Q_free: the highest flow rate of the records so far (volume per step); `None` before
    /// the first record with flow, and for a run resumed from a checkpoint that did not keep
    /// it (older than the choice of clock).
    pub fn peak_flow(&self) -> Option<f64> {
        self.peak_flow.filter(|q| *q > 0.0)
    }

    /// The x range [x_lo, x_hi] of the opening, between its faces (lattice spacings).
    pub fn opening_x(&self) -> [f64; 2] {
        [self.front[0], self.front[1]]
    }

    /// Upstream end z of the entrance zone (`None` for a watch made without the scene).
    pub fn entrance_z(&self) -> Option<f64> {
        self.entrance_z
    }

    /// The decision, once taken (it is never revised).
    pub fn decision(&self) -> Option<&Decision> {
        self.decision.as_ref()
    }

    /// Current state.
    pub fn state(&self) -> ClogState {
        self.decision
            .as_ref()
            .map_or(ClogState::Undecided, |d| d.state)
    }

    /// N(t).
    pub fn escapees(&self) -> usize {
        self.escapees
    }

    /// Escape step per capsule (original index).
    pub fn escape_steps(&self) -> &[Option<u64>] {
        &self.escape_step
    }

    /// Blockages so far (the last may still be open).
    pub fn blockages(&self) -> &[Blockage] {
        &self.blockages
    }

    /// τ: flow-through times of the opening so far.
    pub fn flow_throughs(&self) -> f64 {
        self.flow_throughs
    }

    /// Flow-through times since the last progress record.
    pub fn since_progress(&self) -> f64 {
        self.flow_throughs - self.last_progress_tau
    }

    /// T_evac: the step at which N(t) = N, if reached.
    pub fn evacuation_step(&self) -> Option<u64> {
        if self.escapees == self.escape_step.len() {
            self.escape_step.iter().flatten().max().copied()
        } else {
            None
        }
    }
}

/// dN/dt over the middle half of the escapes: from the ⌈N/4⌉-th to the ⌈3N/4⌉-th escapee, the
/// stretch where the paper's N(t) rises linearly (SPEC.md §6), away from the first arrivals and
/// from the slow tail of capsules held in the entrance corners.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EscapeFlux {
    /// k₁ = ⌈N/4⌉ (1-based rank of the escapee the stretch starts at).
    pub from_escapee: usize,
    /// k₂ = ⌈3N/4⌉.
    pub to_escapee: usize,
    /// Escape step of the k₁-th escapee.
    pub from_step: u64,
    /// Escape step of the k₂-th escapee.
    pub to_step: u64,
    /// (k₂ − k₁) / (t_k₂ − t_k₁), in capsules per 10⁵ time steps.
    pub capsules_per_1e5_steps: f64,
    /// T_evac − t_k₂ (time steps), the tail, if the run evacuated.
    pub tail_steps: Option<u64>,
}

/// The [`EscapeFlux`] of escape steps `escape_steps` (one per capsule, `None` if it did not
/// escape) of a run of `n` capsules; `None` while fewer than ⌈3N/4⌉ escaped, for N < 4 (no
/// middle half), or when both ends share one record (no time between them).
pub fn middle_half_flux(escape_steps: &[Option<u64>], n: usize) -> Option<EscapeFlux> {
    if n < 4 {
        return None;
    }
    let mut steps: Vec<u64> = escape_steps.iter().flatten().copied().collect();
    steps.sort_unstable();
    let (k1, k2) = (n.div_ceil(4), (3 * n).div_ceil(4));
    let (&from_step, &to_step) = (steps.get(k1 - 1)?, steps.get(k2 - 1)?);
    if to_step <= from_step {
        return None;
    }
    let tail_steps = (steps.len() == n).then(|| steps[n - 1] - to_step);
    Some(EscapeFlux {
        from_escapee: k1,
        to_escapee: k2,
        from_step,
        to_step,
        capsules_per_1e5_steps: 1e5 * (k2 - k1) as f64 / (to_step - from_step) as f64,
        tail_steps,
    })
}

#[cfg(test)]
mod tests;
