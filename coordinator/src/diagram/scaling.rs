//! The evacuation-time scalings: T_evac against D/d at fixed Ca, and against Ca at fixed D/d,
//! each fitted as a power law and set beside the paper's exponents (paper.tex, "Dynamics of the
//! particle passage": T_evac ∝ (d/D)^0.827 and T_evac ∝ Ca^−0.108; SPEC.md §6).
//!
//! A series holds the evacuated runs that differ only in the varied knob and the arrangement
//! seed: the same Ca (or D/d), μ, ε̄, f_z, N and r. Seeds at one point are separate points of
//! the fit.

use super::fit::{PowerLaw, fit_power_law};
use super::point::{RunPoint, RunState};

/// The paper's exponent α of T_evac ∝ (d/D)^α.
pub const PAPER_WIDTH_EXPONENT: f64 = 0.827;
/// The paper's exponent β of T_evac ∝ Ca^β.
pub const PAPER_CAPILLARY_EXPONENT: f64 = -0.108;

/// The knob a series varies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Knob {
    /// D/d, at fixed Ca.
    WidthRatio,
    /// Ca, at fixed D/d.
    CapillaryNumber,
}

impl Knob {
    /// The knob's value for `run`.
    pub fn of(self, run: &RunPoint) -> f64 {
        match self {
            Knob::WidthRatio => run.width_ratio,
            Knob::CapillaryNumber => run.capillary_number,
        }
    }

    /// The paper's exponent of T_evac in this knob's own convention: α of (d/D)^α, β of Ca^β.
    pub fn paper_exponent(self) -> f64 {
        match self {
            Knob::WidthRatio => PAPER_WIDTH_EXPONENT,
            Knob::CapillaryNumber => PAPER_CAPILLARY_EXPONENT,
        }
    }

    /// The sign between a slope b of T_evac against the knob (the fit's convention) and the
    /// paper's exponent: against D/d the paper writes (d/D)^α, so α = −b; against Ca, β = b.
    /// The map is its own inverse.
    pub fn convention_sign(self) -> f64 {
        match self {
            Knob::WidthRatio => -1.0,
            Knob::CapillaryNumber => 1.0,
        }
    }

    /// The exponent of a power law fitted against the knob, in the paper's convention
    /// ([`Knob::convention_sign`]).
    pub fn exponent(self, fit: &PowerLaw) -> f64 {
        self.convention_sign() * fit.exponent
    }

    /// The law as written in the paper, e.g. "T_evac ∝ (d/D)^0.827".
    pub fn law(self, exponent: f64) -> String {
        match self {
            Knob::WidthRatio => format!("T_evac ∝ (d/D)^{exponent:.3}"),
            Knob::CapillaryNumber => format!("T_evac ∝ Ca^{exponent:.3}"),
        }
    }
}

/// Evacuated runs that differ only in one knob (and the seed), with their fit.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// The knob varied.
    pub knob: Knob,
    /// What is held fixed, e.g. "Ca = 0.1, μ = 0, ε̄ = 1e-4".
    pub fixed: String,
    /// (knob value, T_evac in time steps, scene name) of each run.
    pub points: Vec<(f64, f64, String)>,
    /// The power law T_evac = A·x^b against the knob; `None` with fewer than two distinct values.
    pub fit: Option<PowerLaw>,
}

impl Series {
    /// The fitted exponent in the paper's convention ([`Knob::exponent`]).
    pub fn exponent(&self) -> Option<f64> {
        self.fit.as_ref().map(|f| self.knob.exponent(f))
    }
}

/// `true` when a and b agree to 1 part in 10⁹ (knobs written in scene files, or derived from
/// them the same way).
pub(super) fn same(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-9 * a.abs().max(b.abs())
}

/// `true` when runs `a` and `b` differ at most in `knob` and the seed.
fn same_but(knob: Knob, a: &RunPoint, b: &RunPoint) -> bool {
    let other = match knob {
        Knob::WidthRatio => same(a.capillary_number, b.capillary_number),
        Knob::CapillaryNumber => same(a.width_ratio, b.width_ratio),
    };
    other
        && same(a.friction, b.friction)
        && same(a.repulsion, b.repulsion)
        && same(a.body_force, b.body_force)
        && same(a.radius, b.radius)
        && a.capsules == b.capsules
}

/// What `knob`'s series holds fixed, as a label.
fn fixed_label(knob: Knob, run: &RunPoint) -> String {
    let other = match knob {
        Knob::WidthRatio => format!("Ca = {}", run.capillary_number),
        Knob::CapillaryNumber => format!("D/d = {}", run.width_ratio),
    };
    format!(
        "{other}, μ = {}, ε̄ = {:e}, f_z = {:e}, N = {}",
        run.friction, run.repulsion, run.body_force, run.capsules
    )
}

/// The series of `knob` among `runs`: one per set of evacuated runs that differ only in the knob
/// and the seed, in the order of their first run; each with its fit when it spans two values.
pub fn series(knob: Knob, runs: &[RunPoint]) -> Vec<Series> {
    let mut groups: Vec<Vec<&RunPoint>> = Vec::new();
    for run in runs.iter().filter(|r| r.state == RunState::Evacuated) {
        if run.t_evac.is_none() {
            continue;
        }
        match groups.iter_mut().find(|g| same_but(knob, g[0], run)) {
            Some(g) => g.push(run),
            None => groups.push(vec![run]),
        }
    }
    groups
        .into_iter()
        .map(|g| {
            let points: Vec<(f64, f64, String)> = g
                .iter()
                .filter_map(|r| r.t_evac.map(|t| (knob.of(r), t, r.name.clone())))
                .collect();
            let xy: Vec<(f64, f64)> = points.iter().map(|p| (p.0, p.1)).collect();
            Series {
                knob,
                fixed: fixed_label(knob, g[0]),
                fit: fit_power_law(&xy),
                points,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use std::path::PathBuf;

    use super::{Knob, PAPER_WIDTH_EXPONENT, series};
    use crate::diagram::point::{RunPoint, RunState};

    fn run(name: &str, d_over_d: f64, ca: f64, mu: f64, state: RunState, t: f64) -> RunPoint {
        RunPoint {
            path: PathBuf::from(format!("/runs/{name}/results.h5")),
            name: name.to_owned(),
            width_ratio: d_over_d,
            capillary_number: ca,
            shear_modulus: 2.22e-4 / ca,
            seed: Some(1),
            friction: mu,
            repulsion: 1e-4,
            body_force: 2.22e-6,
            capsules: 38,
            radius: 4.0,
            state,
            state_label: state.name().to_owned(),
            decided_step: Some(t),
            t_evac: (state == RunState::Evacuated).then_some(t),
            escaped: 38,
            last_step: t as u64,
            escapees: vec![(0.0, 0.0), (t, 38.0)],
        }
    }

    #[test]
    fn groups_by_everything_but_the_knob() {
        // T_evac = 1e6·(3.25/(D/d))^0.827 at Ca = 0.1; a friction run and a clogged run must
        // stay out of that series.
        let t = |x: f64| 1e6 * (3.25 / x).powf(PAPER_WIDTH_EXPONENT);
        let runs = vec![
            run("a", 3.25, 0.1, 0.0, RunState::Evacuated, t(3.25)),
            run("b", 2.25, 0.1, 0.0, RunState::Evacuated, t(2.25)),
            run("c", 3.25, 0.1, 0.5, RunState::Evacuated, 1.016e6),
            run("d", 1.25, 0.001, 0.0, RunState::Clogged, 4.0e6),
            run("e", 1.25, 0.1, 0.0, RunState::Evacuated, t(1.25)),
        ];
        let by_width = series(Knob::WidthRatio, &runs);
        assert_eq!(by_width.len(), 2, "{by_width:?}");
        let names: Vec<&str> = by_width[0].points.iter().map(|p| p.2.as_str()).collect();
        assert_eq!(names, ["a", "b", "e"]);
        assert!(by_width[0].fixed.starts_with("Ca = 0.1, μ = 0,"));
        let alpha = by_width[0].exponent().expect("fit");
        assert!((alpha - PAPER_WIDTH_EXPONENT).abs() < 1e-12, "{alpha}");
        // The friction run alone: no fit.
        assert_eq!(by_width[1].points.len(), 1);
        assert_eq!(by_width[1].exponent(), None);

        // Against Ca every evacuated run is alone at its D/d (or with a friction twin).
        let by_ca = series(Knob::CapillaryNumber, &runs);
        assert!(by_ca.iter().all(|s| s.fit.is_none()), "{by_ca:?}");
        assert_eq!(by_ca.len(), 4);
    }

    #[test]
    fn capillary_exponent_keeps_its_sign() {
        // T_evac ∝ Ca^−0.108 at D/d = 2.25.
        let t = |ca: f64| 2e6 * ca.powf(-0.108);
        let runs = vec![
            run("x", 2.25, 0.01, 0.0, RunState::Evacuated, t(0.01)),
            run("y", 2.25, 0.1, 0.0, RunState::Evacuated, t(0.1)),
        ];
        let s = series(Knob::CapillaryNumber, &runs);
        assert_eq!(s.len(), 1);
        let beta = s[0].exponent().expect("fit");
        assert!((beta + 0.108).abs() < 1e-12, "{beta}");
        assert_eq!(Knob::CapillaryNumber.law(beta), "T_evac ∝ Ca^-0.108");
    }
}
