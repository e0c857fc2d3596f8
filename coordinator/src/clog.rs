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

use protocol::scene::{ClogClock, ClogCriterion, ClogWatched, Derived, Scene};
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
                    format!("{:.1} beside the opening's edge x = {lo}", lo - x)
                } else if x > hi {
                    format!("{:.1} beside the opening's edge x = {hi}", x - hi)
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
        let k = scene.geometry.constriction.as_ref()?;
        let (w, open) = (scene.geometry.width as f64, d.opening? as f64);
        let mut watch = ClogWatch::new(
            d.exit_z?,
            d.opening_volume?,
            2.0 * caps.radius,
            caps.count,
            scene.run.clog.clone(),
        );
        // Nodes 0 … W − 1 along x, the opening centred: its faces at (W ∓ D)/2 − ½.
        watch.front = [
            (w - open) / 2.0 - 0.5,
            (w + open) / 2.0 - 0.5,
            k.start as f64 - 3.0 * caps.radius,
        ];
        watch.entrance_z = Some(k.start as f64 - scene.run.clog.entrance_depth * 2.0 * caps.radius);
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
mod tests {
    use super::*;

    #[test]
    fn the_middle_half_flux_counts_from_the_quarter_to_the_three_quarter_escapee() {
        // 8 capsules escaping every 1000 steps from step 1000, the last one late at 20 000.
        let mut steps: Vec<Option<u64>> = (1..8).map(|k| Some(1000 * k)).collect();
        steps.push(Some(20_000));
        steps.swap(0, 5); // order of capsules does not matter
        let f = middle_half_flux(&steps, 8).expect("6 of 8 escaped");
        // k1 = 2 (step 2000), k2 = 6 (step 6000): 4 capsules in 4000 steps.
        assert_eq!((f.from_escapee, f.to_escapee), (2, 6));
        assert_eq!((f.from_step, f.to_step), (2000, 6000));
        assert!((f.capsules_per_1e5_steps - 100.0).abs() < 1e-12);
        assert_eq!(f.tail_steps, Some(14_000));
        // Not all out: no tail; too few out: nothing; 38 capsules: 10th to 29th.
        steps[7] = None;
        assert_eq!(middle_half_flux(&steps, 8).unwrap().tail_steps, None);
        assert_eq!(middle_half_flux(&steps[..5], 8), None);
        let many: Vec<Option<u64>> = (1..=38).map(|k| Some(100 * k)).collect();
        let f = middle_half_flux(&many, 38).unwrap();
        assert_eq!(
            (f.from_escapee, f.to_escapee, f.from_step, f.to_step),
            (10, 29, 1000, 2900)
        );
        assert_eq!(middle_half_flux(&many[..3], 3), None);
        // Both ends in one record: no rate.
        assert_eq!(middle_half_flux(&[Some(5); 8], 8), None);
    }

    /// A centroid at z (in front of the opening along x).
    fn z(z: f64) -> Option<[f64; 3]> {
        Some([8.0, 5.0, z])
    }

    fn criterion() -> ClogCriterion {
        ClogCriterion {
            window: 3.0,
            blockage: 1.0,
            progress: 0.25,
            watch: ClogWatched::Entrance,
            clock: ClogClock::FreeFlow,
            entrance_depth: 1.5,
            stop_when_decided: true,
        }
    }

    /// [`watch`] on the flow clock.
    fn flow_clock_watch(capsules: usize) -> ClogWatch {
        let mut c = criterion();
        c.clock = ClogClock::Flow;
        ClogWatch::new(150.0, 1000.0, 8.0, capsules, c)
    }

    /// Exit at z = 150, V_c = 1000, d = 8, so progress = 2 lattice units; Q = 12.5 per step →
    /// one flow-through time every 80 steps (1/8 per 10 steps: exact in binary).
    fn watch(capsules: usize) -> ClogWatch {
        ClogWatch::new(150.0, 1000.0, 8.0, capsules, criterion())
    }

    #[test]
    fn capsules_passing_the_exit_or_removed_are_escapees_and_evacuation_is_decided() {
        let mut w = watch(3);
        w.observe(0, 12.5, &[z(100.0), z(120.0), z(140.0)]);
        let r = w.observe(50, 12.5, &[z(110.0), z(130.0), z(151.0)]);
        assert_eq!(r.escapees, 1);
        assert_eq!(w.escape_steps()[2], Some(50));
        assert_eq!(r.flow_throughs, 0.625);
        // Capsule 2 removed at the outlet (None) stays escaped once; capsule 1 passes.
        let r = w.observe(100, 12.5, &[z(120.0), z(150.0), None]);
        assert_eq!((r.escapees, r.present), (2, 2));
        assert_eq!(w.state(), ClogState::Undecided);
        let r = w.observe(150, 12.5, &[None, None, None]);
        assert_eq!(r.escapees, 3);
        assert_eq!(w.state(), ClogState::Evacuated);
        assert_eq!(w.evacuation_step(), Some(150));
        assert_eq!(w.decision().map(|d| d.step), Some(150));
    }

    #[test]
    fn a_blockage_that_clears_is_transient_and_one_that_lasts_the_window_is_a_clog() {
        let mut w = watch(2);
        // Jiggling below the threshold (2 lattice units) is no progress.
        w.observe(0, 12.5, &[z(90.0), z(95.0)]);
        for k in 1..=15 {
            let wobble = if k % 2 == 0 { 0.5 } else { -0.5 };
            w.observe(k * 10, 12.5, &[z(90.0 + wobble), z(95.0 + 1.0 + wobble)]);
        }
        // 150 steps × Q 12.5 / V_c 1000 = 1.875 t_c without progress: a blockage, not a clog.
        assert_eq!(w.blockages().len(), 1);
        assert_eq!(w.blockages()[0].end_step, None);
        assert_eq!(w.state(), ClogState::Undecided);
        // Capsule 0 advances 2.5 > 2: the blockage ends, transient.
        w.observe(160, 12.5, &[z(92.5), z(96.0)]);
        let b = w.blockages()[0];
        assert_eq!((b.start_step, b.end_step), (0, Some(160)));
        assert_eq!(b.flow_throughs, 2.0);
        // Then nothing moves: 3 t_c = 240 steps later the run is clogged.
        let mut decided_at = None;
        for k in 17..=60 {
            w.observe(k * 10, 12.5, &[z(92.5), z(96.0)]);
            if decided_at.is_none() && w.state() == ClogState::Clogged {
                decided_at = Some(k * 10);
            }
        }
        assert_eq!(decided_at, Some(400));
        assert_eq!(w.blockages().len(), 2);
        assert_eq!(w.escapees(), 0);
        let d = w.decision().unwrap();
        assert_eq!(d.in_front, 2);
        assert!(d.reason.contains("plug the opening"), "{}", d.reason);
    }

    /// Each progress record names what reset the clock: the capsule that advanced most (with
    /// its reference and new z, and its x against the opening), or the escapee, which wins over
    /// an advance at the same record; other records name nothing.
    #[test]
    fn a_progress_record_names_the_capsule_that_reset_the_clock() {
        let mut w = watch(3);
        w.front = [4.0, 12.0, 80.0];
        let at = |x: f64, z: f64| Some([x, 5.0, z]);
        let first = w.observe(0, 12.5, &[at(8.0, 95.0), at(1.0, 90.0), at(8.0, 140.0)]);
        assert_eq!(first.progress, None);
        // Below the threshold (2) for all: nothing.
        let r = w.observe(10, 12.5, &[at(8.0, 96.0), at(1.0, 91.5), at(8.0, 141.0)]);
        assert_eq!(r.progress, None);
        // Capsule 1 (beside the opening) advances 3, capsule 0 only 2.5: capsule 1 is named.
        let r = w.observe(20, 12.5, &[at(8.0, 97.5), at(1.0, 93.0), at(8.0, 141.0)]);
        assert_eq!(
            r.progress,
            Some(ProgressBy::Advance {
                capsule: 1,
                from_z: 90.0,
                to_z: 93.0,
                x: 1.0
            })
        );
        let text = r.progress.unwrap().describe(w.opening_x());
        assert!(
            text.contains("capsule 1 advanced 3.00") && text.contains("3.0 beside"),
            "{text}"
        );
        // The references were reset at 20: capsule 0's 97.5 → 99 is 1.5, no progress; capsule 2
        // escapes while capsule 1 advances 4: the escape is named.
        let r = w.observe(30, 12.5, &[at(8.0, 99.0), at(1.0, 97.0), at(8.0, 151.0)]);
        assert_eq!(r.progress, Some(ProgressBy::Escape { capsule: 2 }));
        let r = w.observe(40, 12.5, &[at(8.0, 99.5), at(1.0, 97.0), None]);
        assert_eq!(r.progress, None);
    }

    #[test]
    fn capsules_stuck_beside_the_opening_are_told_apart_from_a_plug() {
        let mut w = watch(2);
        // Opening x ∈ [4, 12]; both capsules sit at x = 14 and 1 (the entrance corners).
        w.front = [4.0, 12.0, 80.0];
        for k in 0..=40u64 {
            w.observe(
                k * 10,
                12.5,
                &[Some([14.0, 5.0, 95.0]), Some([1.0, 5.0, 95.0])],
            );
        }
        let d = w.decision().expect("decided");
        assert_eq!((d.state, d.in_front), (ClogState::Clogged, 0));
        assert!(d.reason.contains("the opening is free"), "{}", d.reason);
    }

    #[test]
    fn on_either_clock_a_slower_steady_flow_waits_longer_in_steps() {
        for make in [watch, flow_clock_watch] {
            let (mut fast, mut slow) = (make(1), make(1));
            let (mut t_fast, mut t_slow) = (None, None);
            for k in 0..=100u64 {
                fast.observe(k * 10, 12.5, &[z(100.0)]);
                slow.observe(k * 10, 6.25, &[z(100.0)]);
                if t_fast.is_none() && fast.state() == ClogState::Clogged {
                    t_fast = Some(k * 10);
                }
                if t_slow.is_none() && slow.state() == ClogState::Clogged {
                    t_slow = Some(k * 10);
                }
            }
            // Window 3 t_c: 240 steps at Q = 12.5, 480 at 6.25 (V_c = 1000).
            assert_eq!((t_fast, t_slow), (Some(240), Some(480)));
        }
    }

    /// Q = 12.5 for 100 steps, then falling linearly to 0 (a sealing plug) at step 300 and 0
    /// after; one capsule sitting still in front of the opening.
    fn sealing_plug(w: &mut ClogWatch) -> Vec<ClogRecord> {
        (0..=200u64)
            .map(|k| {
                let step = k * 10;
                let q = if step <= 100 {
                    12.5
                } else {
                    (12.5 * (300.0 - step as f64) / 200.0).max(0.0)
                };
                w.observe(step, q, &[z(100.0)])
            })
            .collect()
    }

    #[test]
    fn the_free_flow_clock_times_a_sealing_plug_at_the_flow_of_the_free_opening() {
        let mut w = watch(1);
        let records = sealing_plug(&mut w);
        // τ = step · Q_free / V_c whatever Q does after its peak: 3 t_c at step 240.
        assert_eq!(w.peak_flow(), Some(12.5));
        assert_eq!(records[24].flow_throughs, 3.0);
        assert_eq!(records[200].flow_throughs, 25.0);
        let d = w.decision().expect("a sealed plug is decided");
        assert_eq!((d.state, d.step, d.in_front), (ClogState::Clogged, 240, 1));
        assert!(d.reason.contains("free-flow clock"), "{}", d.reason);
    }

    #[test]
    fn the_flow_clock_slows_as_a_plug_seals_the_opening_and_stops_when_it_is_sealed() {
        let mut w = flow_clock_watch(1);
        let records = sealing_plug(&mut w);
        // ∫Q dt: 1250 to step 100, then the triangle 12.5·200/2 = 1250: 2.5 t_c in all, which
        // never reaches the window of 3 — the flow clock cannot decide a perfect seal.
        assert_eq!(records[10].flow_throughs, 1.25);
        assert!((records[30].flow_throughs - 2.5).abs() < 1e-12);
        assert_eq!(records[200].flow_throughs, records[30].flow_throughs);
        assert_eq!(w.state(), ClogState::Undecided);
        assert_eq!(w.blockages().len(), 1);
        // The peak is kept on either clock (for reports).
        assert_eq!(w.peak_flow(), Some(12.5));
    }

    #[test]
    fn the_free_flow_clock_follows_a_flow_that_is_still_developing() {
        // Q = 0 at the record of step 0 (no flow computed yet), 6.25 at step 10, 12.5 from
        // step 20 on: the clock runs at the peak so far, so τ(20) is the trapezoid of the rising
        // flow, 0.125 t_c, and then grows by 1/8 per 10 steps — not stuck at a first Q of 0.
        let mut w = watch(1);
        let mut last = None;
        for k in 0..=40u64 {
            let q = (k as f64 * 6.25).min(12.5);
            let r = w.observe(k * 10, q, &[z(100.0)]);
            if k == 2 {
                assert_eq!(r.flow_throughs, 0.125);
            }
            last = Some(r);
        }
        // Window 3 t_c: 0.125 + 23/8 = 3 at step 20 + 230 = 250.
        assert_eq!(w.decision().map(|d| d.step), Some(250));
        assert_eq!(last.map(|r| r.flow_throughs), Some(4.875));
    }

    #[test]
    fn steady_motion_upstream_is_progress() {
        let mut w = watch(1);
        for k in 0..=100u64 {
            // 2 lattice units (the threshold) per 200 steps = 2.5 t_c < window 3.
            w.observe(k * 10, 12.5, &[z(50.0 + k as f64 * 0.1)]);
        }
        assert_eq!(w.state(), ClogState::Undecided);
    }

    /// Two capsules pressed against the block face at z = 95 (the entrance zone of the paper's
    /// channel starts at 100 − 1.5·8 = 88) and one still drifting far upstream, 2 lattice units
    /// (the progress threshold) per 200 steps = 2.5 t_c.
    fn settled_entrance_and_a_drifter(w: &mut ClogWatch, records: u64) -> Option<u64> {
        let mut decided_at = None;
        for k in 0..=records {
            let drifter = Some([25.0, 5.0, 20.0 + k as f64 * 0.1]);
            w.observe(k * 10, 12.5, &[z(95.0), Some([18.0, 5.0, 95.5]), drifter]);
            if decided_at.is_none() && w.state() == ClogState::Clogged {
                decided_at = Some(k * 10);
            }
        }
        decided_at
    }

    #[test]
    fn a_capsule_drifting_far_upstream_does_not_hold_the_clock_of_a_settled_entrance() {
        let mut entrance = watch(3);
        entrance.entrance_z = Some(88.0);
        // Window 3 t_c = 240 steps after the first record.
        assert_eq!(
            settled_entrance_and_a_drifter(&mut entrance, 100),
            Some(240)
        );
        let reason = &entrance.decision().unwrap().reason;
        assert!(
            reason.contains("in front of the opening (z ≥ 88.0)"),
            "{reason}"
        );
        // Watching every capsule upstream, the drifter is progress every 200 steps.
        let mut upstream = ClogWatch::new(
            150.0,
            1000.0,
            8.0,
            3,
            ClogCriterion {
                watch: ClogWatched::Upstream,
                ..criterion()
            },
        );
        upstream.entrance_z = Some(88.0);
        assert_eq!(settled_entrance_and_a_drifter(&mut upstream, 100), None);
        assert!(upstream.since_progress() < 2.5 + 1e-12);
    }

    /// A plug in line with the opening (x range [20, 30]; watched in line: 16 < x < 34 with
    /// r = 4) standing still at z = 95, and a capsule `beside` at x = `beside_x` on the block
    /// face creeping 2 lattice units (the threshold) per 200 steps = 2.5 t_c; the plug leaves
    /// the zone (to z = 80, upstream of it) from record `plug_leaves` on. Returns the step the
    /// run is decided clogged at (window 3 t_c).
    fn plug_and_compacting_pile(
        watch: ClogWatched,
        beside_x: f64,
        plug_leaves: u64,
    ) -> Option<u64> {
        let mut w = ClogWatch::new(
            150.0,
            1000.0,
            8.0,
            2,
            ClogCriterion {
                watch,
                ..criterion()
            },
        );
        w.front = [20.0, 30.0, 76.0];
        w.entrance_z = Some(88.0);
        let mut decided_at = None;
        for k in 0..=100u64 {
            let plug_z = if k < plug_leaves { 95.0 } else { 80.0 };
            let beside = Some([beside_x, 5.0, 89.0 + k as f64 * 0.1]);
            w.observe(k * 10, 12.5, &[Some([25.0, 5.0, plug_z]), beside]);
            if decided_at.is_none() && w.state() == ClogState::Clogged {
                decided_at = Some(k * 10);
                let reason = &w.decision().unwrap().reason;
                if watch == ClogWatched::Opening {
                    assert!(
                        reason.contains("in line with it (z ≥ 88.0, 16.0 < x < 34.0)"),
                        "{reason}"
                    );
                }
            }
        }
        decided_at
    }

    /// `watch = "opening"`: the creep of a pile on the block face beside the opening is not
    /// progress while a capsule in line with the opening is in the zone; a capsule whose body
    /// overlaps the opening across x is watched; with the opening's lane empty every capsule
    /// upstream is watched again. `watch = "entrance"` counts the creep.
    #[test]
    fn the_opening_watch_ignores_a_pile_compacting_beside_the_opening() {
        use ClogWatched::{Entrance, Opening};
        // Beside it (x = 5, 11 from the opening's edge): opening decides at 3 t_c = 240 steps.
        assert_eq!(plug_and_compacting_pile(Opening, 5.0, u64::MAX), Some(240));
        assert_eq!(plug_and_compacting_pile(Entrance, 5.0, u64::MAX), None);
        // Its body overlaps the opening (x = 17 > 20 − 4): watched, its creep is progress.
        assert_eq!(plug_and_compacting_pile(Opening, 17.0, u64::MAX), None);
        // Just out of line (x = 15.9): not watched.
        assert_eq!(plug_and_compacting_pile(Opening, 15.9, u64::MAX), Some(240));
        // The plug leaves the zone at record 10 (progress: it moved, but backwards, so not an
        // advance); with nobody in line every capsule upstream is watched and the creep counts.
        assert_eq!(plug_and_compacting_pile(Opening, 5.0, 10), None);
    }

    #[test]
    fn with_an_empty_entrance_every_capsule_upstream_is_watched() {
        let mut w = watch(1);
        w.entrance_z = Some(88.0);
        for k in 0..=100u64 {
            // Still on its way, far upstream: 2 lattice units per 2.5 t_c < window 3.
            w.observe(k * 10, 12.5, &[z(50.0 + k as f64 * 0.1)]);
        }
        assert_eq!(w.state(), ClogState::Undecided);
        // Each 2.5 t_c without progress is a blockage (≥ 1 t_c) that the next advance ends.
        let b = w.blockages();
        assert_eq!(b.len(), 5);
        assert!(b[..4].iter().all(|b| b.end_step.is_some()), "{b:?}");
    }

    #[test]
    fn a_capsule_arriving_in_the_entrance_zone_is_progress() {
        let mut w = watch(2);
        w.entrance_z = Some(88.0);
        // One capsule at the face; the other approaches at 0.5 per record from z = 80: its
        // advance counts only once it is inside the zone, at z = 88 (8 units past its reference).
        let mut entered = None;
        for k in 0..=20u64 {
            let r = w.observe(k * 10, 12.5, &[z(95.0), z(80.0 + 0.5 * k as f64)]);
            if k > 0 && r.since_progress == 0.0 && entered.is_none() {
                entered = Some(k);
            }
        }
        assert_eq!(entered, Some(16));
    }

    #[test]
    fn a_resumed_watch_keeps_its_progress_and_takes_the_criterion_of_the_scene() {
        let mut old = watch(2);
        old.front = [4.0, 12.0, 80.0];
        old.observe(0, 12.5, &[z(90.0), z(95.0)]);
        old.observe(100, 12.5, &[z(90.5), z(151.0)]);
        // A checkpoint written before `watch`, `entrance_depth` and `entrance_z` existed.
        let mut json = serde_json::to_value(&old).unwrap();
        let fields = json.as_object_mut().unwrap();
        fields.remove("entrance_z");
        let criterion = fields["criterion"].as_object_mut().unwrap();
        criterion.remove("watch");
        criterion.remove("entrance_depth");
        let saved: ClogWatch = serde_json::from_value(json).expect("an old checkpoint loads");
        assert_eq!(saved.entrance_z, None);
        assert_eq!(saved.criterion.watch, ClogWatched::Entrance);
        let mut fresh = watch(2);
        fresh.entrance_z = Some(88.0);
        fresh.criterion.window = 4.0;
        fresh.restore_progress(&saved);
        assert_eq!(
            (fresh.entrance_z, fresh.criterion.window),
            (Some(88.0), 4.0)
        );
        assert_eq!(fresh.escape_steps(), &[None, Some(100)]);
        assert_eq!(fresh.flow_throughs(), old.flow_throughs());
        assert_eq!(fresh.since_progress(), old.since_progress());
    }

    #[test]
    fn a_run_resumed_from_a_checkpoint_before_the_clock_choice_keeps_the_flow_clock() {
        let mut old = flow_clock_watch(1);
        old.front = [4.0, 12.0, 80.0];
        old.observe(0, 12.5, &[z(100.0)]);
        old.observe(100, 6.25, &[z(100.0)]);
        // A checkpoint written before `clock` and `peak_flow` existed: it ran on the flow clock.
        let mut json = serde_json::to_value(&old).unwrap();
        let fields = json.as_object_mut().unwrap();
        fields.remove("clock");
        fields.remove("peak_flow");
        fields["criterion"].as_object_mut().unwrap().remove("clock");
        let saved: ClogWatch = serde_json::from_value(json).expect("an old checkpoint loads");
        assert_eq!(saved.clock(), ClogClock::Flow);
        // The scene (now free-flow by default) does not change the clock of the run …
        let mut fresh = watch(1);
        assert_eq!(fresh.restore_progress(&saved), Some(ClogClock::FreeFlow));
        assert_eq!(fresh.clock(), ClogClock::Flow);
        assert_eq!(fresh.criterion.clock, ClogClock::Flow);
        assert_eq!(fresh.peak_flow(), None);
        // … which goes on counting the flow that passes: 6.25·100/1000 more.
        let r = fresh.observe(200, 6.25, &[z(100.0)]);
        assert_eq!(r.flow_throughs, old.flow_throughs() + 0.625);
        // A checkpoint on the clock the scene asks for restores without a word.
        let mut same = watch(1);
        assert_eq!(same.restore_progress(&watch(1)), None);
        assert_eq!(same.clock(), ClogClock::FreeFlow);
    }
}
