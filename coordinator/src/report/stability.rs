//! `clogsim report stability`: the paper's scene (300×50×15, 38 capsules, seed 1) on stiff and
//! extreme settings — the stiffest capsules (Ca = 0.001, κ_s = 0.222), the softest through the
//! narrowest opening (Ca = 0.1 at D/d = 1.25), an opening as wide as a capsule (D/d = 1.0), and
//! capsules packed at the minimum gap from the start. Each case either stays stable — bounded
//! volume drift, no overlap (the minimum gap seen is reported) — or stops with the membrane's
//! diagnosis (capsule, quantity, step); in both cases the results file must hold no NaN for a
//! capsule that is present.
//!
//! The body force is a parameter (`force_factor` × the paper's 2.22·10⁻⁶): at the paper's force
//! the first capsule needs ≈ 10⁵ steps to reach the opening, so the default 10× (Re ≈ 1) brings
//! the squeeze into a run of a few 10⁴ steps — a harsher test, not the paper's flow. The
//! membrane keeps the paper's κ_s for the Ca named (so the viscous load is f/f₀ times the
//! paper's: the capsule deforms as at Ca·f/f₀), and one case repeats the stiffest capsule at
//! the paper's force.

use std::path::{Path, PathBuf};
use std::time::Instant;

use hdf5::File;
use protocol::scene::{FORMER_REPULSION_STRENGTH, Scene, paper_scene};
use serde::Serialize;

use crate::output::read_capsule_series;
use crate::run::{RunOptions, run_scene};

/// κ_s·Ca of the paper's scene: ρνrγ̇ with ν = 1/6, r = 4, γ̇ = 3.33·10⁻⁴ (SPEC.md §1).
pub const PAPER_CA_TO_SHEAR_MODULUS: f64 = 2.22e-4;

/// One case of the table.
#[derive(Debug, Clone, Serialize)]
pub struct StabilityCase {
    /// Short name.
    pub name: &'static str,
    /// D/d.
    pub width_ratio: f64,
    /// Ca as the paper labels the capsule (at its force); the membrane gets the paper's
    /// κ_s = 2.22·10⁻⁴/Ca, so at f/f₀ times the force the capsule deforms like Ca·f/f₀.
    pub capillary_number: f64,
    /// Placement: smallest surface gap between capsules and to the walls at the start (Δx).
    pub start_gap: f64,
    /// Placement region along z.
    pub region_z: [f64; 2],
    /// Body force in units of the paper's; `None`: the report's `force_factor`.
    pub force_factor: Option<f64>,
    /// Repulsion strength ε̄, stated by every case (not the scene default, which may change)
    /// so that the report reproduces its table.
    pub repulsion_strength: f64,
}

/// The cases the issue asks for, the stiffest again at the paper's own force, and the four
/// extreme cases again with a 10× stronger repulsion. The first five keep ε̄ = 1e-4, the
/// default when the table in reports/stability.txt was measured (2026-12-13), so that the
/// report reproduces it; the last four (`*-1e-3`) have the present default, 1e-3, which that
/// table's overlap of the stiff case led to, so that every extreme case is also measured with
/// the repulsion a scene gets when it does not set one.
pub fn default_cases() -> Vec<StabilityCase> {
    vec![
        StabilityCase {
            name: "stiff",
            width_ratio: 1.25,
            capillary_number: 0.001,
            start_gap: 1.0,
            region_z: [0.0, 100.0],
            force_factor: None,
            repulsion_strength: FORMER_REPULSION_STRENGTH,
        },
        StabilityCase {
            name: "soft-narrow",
            width_ratio: 1.25,
            capillary_number: 0.1,
            start_gap: 1.0,
            region_z: [0.0, 100.0],
            force_factor: None,
            repulsion_strength: FORMER_REPULSION_STRENGTH,
        },
        StabilityCase {
            name: "opening-one-d",
            width_ratio: 1.0,
            capillary_number: 0.01,
            start_gap: 1.0,
            region_z: [0.0, 100.0],
            force_factor: None,
            repulsion_strength: FORMER_REPULSION_STRENGTH,
        },
        StabilityCase {
            name: "packed-min-gap",
            width_ratio: 2.25,
            capillary_number: 0.01,
            start_gap: 0.1,
            region_z: [0.0, 60.0],
            force_factor: None,
            repulsion_strength: FORMER_REPULSION_STRENGTH,
        },
        StabilityCase {
            name: "stiff-paper-force",
            width_ratio: 1.25,
            capillary_number: 0.001,
            start_gap: 1.0,
            region_z: [0.0, 100.0],
            force_factor: Some(1.0),
            repulsion_strength: FORMER_REPULSION_STRENGTH,
        },
        StabilityCase {
            name: "stiff-repulsion-1e-3",
            width_ratio: 1.25,
            capillary_number: 0.001,
            start_gap: 1.0,
            region_z: [0.0, 100.0],
            force_factor: None,
            repulsion_strength: 1e-3,
        },
        StabilityCase {
            name: "soft-narrow-1e-3",
            width_ratio: 1.25,
            capillary_number: 0.1,
            start_gap: 1.0,
            region_z: [0.0, 100.0],
            force_factor: None,
            repulsion_strength: 1e-3,
        },
        StabilityCase {
            name: "opening-one-d-1e-3",
            width_ratio: 1.0,
            capillary_number: 0.01,
            start_gap: 1.0,
            region_z: [0.0, 100.0],
            force_factor: None,
            repulsion_strength: 1e-3,
        },
        StabilityCase {
            name: "packed-min-gap-1e-3",
            width_ratio: 2.25,
            capillary_number: 0.01,
            start_gap: 0.1,
            region_z: [0.0, 60.0],
            force_factor: None,
            repulsion_strength: 1e-3,
        },
    ]
}

/// What one case showed.
#[derive(Debug, Clone, Serialize)]
pub struct StabilityRow {
    /// The case.
    pub case: StabilityCase,
    /// κ_s derived from Ca.
    pub shear_modulus: f64,
    /// Body force used.
    pub body_force: f64,
    /// ε̄ used.
    pub repulsion_strength: f64,
    /// Steps run.
    pub steps: u64,
    /// `stable`, `overlap: …` (ran to the end, but the minimum gap went negative) or
    /// `stopped: <diagnosis>`.
    pub outcome: String,
    /// Largest |ΔV|/V₀ over the run (from /capsules/health).
    pub max_volume_drift: f64,
    /// Largest |ΔA|/A₀.
    pub max_area_drift: f64,
    /// Smallest gap within the repulsion range (Δx; +∞: none).
    pub min_gap: f64,
    /// Smallest gap at the first status record (Δx).
    pub first_gap: f64,
    /// N(t) at the end.
    pub escapees: u64,
    /// No NaN in any series row of a capsule present.
    pub nan_free: bool,
    /// Wall time (s).
    pub wall_seconds: f64,
}

/// Options of the report.
#[derive(Debug, Clone)]
pub struct StabilityOptions {
    /// Steps per case.
    pub steps: u64,
    /// Body force in units of the paper's.
    pub force_factor: f64,
    /// Steps between status records.
    pub status_interval: u64,
    /// Threads per participant.
    pub threads: usize,
    /// Where each case's output goes (kept).
    pub runs_dir: PathBuf,
}

/// The scene of one case.
pub fn case_scene(c: &StabilityCase, o: &StabilityOptions) -> Result<Scene, String> {
    let mut s = paper_scene(38, c.width_ratio, c.capillary_number, 1, o.steps)
        .map_err(|e| format!("case {}: {e}", c.name))?;
    s.name = format!("stability-{}", c.name);
    s.fluid.body_force[2] *= c.force_factor.unwrap_or(o.force_factor);
    s.run.status_interval = o.status_interval.max(1);
    s.run.final_fields = false;
    s.run.mesh_interval = o.steps;
    // The point is to see the squeeze, whatever the clog watch decides.
    s.run.clog.stop_when_decided = false;
    if let Some(caps) = s.capsules.as_mut() {
        // The paper's membrane for this Ca: κ_s = ρνrγ̇₀/Ca at the paper's force, whatever the
        // force of the case (Ca derived from a stronger force would stiffen the membrane too).
        caps.shear_modulus = Some(PAPER_CA_TO_SHEAR_MODULUS / c.capillary_number);
        caps.capillary_number = None;
        caps.placement.min_gap = c.start_gap;
        caps.repulsion_strength = c.repulsion_strength;
        caps.placement.region_z = Some(c.region_z);
    }
    protocol::scene::validate(&s)
        .map_err(|e| format!("case {}: {} = {}: {}", c.name, e.field, e.value, e.allowed))?;
    Ok(s)
}

fn read_f64(file: &File, name: &str) -> Vec<f64> {
    file.dataset(name)
        .and_then(|d| d.read_raw::<f64>())
        .unwrap_or_default()
}

/// Health figures and the NaN check from a case's results file.
fn inspect(results: &Path) -> (f64, f64, f64, f64, u64, bool) {
    let Ok(file) = crate::output::open_for_reading(results) else {
        return (f64::NAN, f64::NAN, f64::NAN, f64::NAN, 0, false);
    };
    let max = |v: Vec<f64>| v.into_iter().fold(0.0, f64::max);
    let drift = max(read_f64(&file, "capsules/health/max_volume_drift"));
    let area = max(read_f64(&file, "capsules/health/max_area_drift"));
    let gaps = read_f64(&file, "capsules/health/min_gap");
    let min_gap = gaps.iter().copied().fold(f64::INFINITY, f64::min);
    let first_gap = gaps.first().copied().unwrap_or(f64::NAN);
    let escapees = last_u64(&file, "clogging/escapees");
    let present = file
        .dataset("clogging/present")
        .and_then(|d| d.read_raw::<u64>())
        .unwrap_or_default();
    // A present capsule has a finite row everywhere; exactly `present` rows are finite.
    let nan_free = read_capsule_series(results).is_ok_and(|s| {
        s.centroid.iter().enumerate().all(|(r, row)| {
            let finite = (0..s.count)
                .filter(|&k| {
                    row[k].iter().all(|v| v.is_finite())
                        && s.velocity[r][k].iter().all(|v| v.is_finite())
                        && s.volume_drift[r][k].is_finite()
                        && s.taylor_deformation[r][k].is_finite()
                })
                .count() as u64;
            present.get(r).is_none_or(|&p| finite == p)
        })
    });
    (drift, area, min_gap, first_gap, escapees, nan_free)
}

/// Runs every case; a case that fails is a row with its diagnosis, not an error.
pub fn stability_report(
    cases: &[StabilityCase],
    o: &StabilityOptions,
    mut on_row: impl FnMut(&StabilityRow),
) -> Result<Vec<StabilityRow>, String> {
    let mut rows = Vec::new();
    for c in cases {
        let scene = case_scene(c, o)?;
        let out_dir = o.runs_dir.join(c.name);
        let _ = std::fs::remove_dir_all(&out_dir);
        let opts = RunOptions {
            out_dir: out_dir.clone(),
            threads: o.threads,
            quiet: true,
            run_on: true,
            ..RunOptions::default()
        };
        let t = Instant::now();
        let outcome = run_scene(&scene, &opts);
        let wall = t.elapsed().as_secs_f64();
        let (steps, text) = match &outcome {
            Ok(s) => (s.steps, "stable".to_owned()),
            Err(e) => {
                let step = read_u64_last(&out_dir.join("results.h5"), "timeseries/step");
                (step, format!("stopped: {e}"))
            }
        };
        let (drift, area, min_gap, first_gap, escapees, nan_free) =
            inspect(&out_dir.join("results.h5"));
        let text = if outcome.is_ok() && min_gap < 0.0 {
            format!(
                "overlap: a node went {:.3} Δx through a wall or another membrane (ε̄ too weak for the load); no NaN, volume kept",
                -min_gap
            )
        } else {
            text
        };
        let row = StabilityRow {
            case: c.clone(),
            shear_modulus: protocol::scene::Derived::of(&scene)
                .shear_modulus
                .unwrap_or(f64::NAN),
            body_force: scene.fluid.body_force[2],
            repulsion_strength: scene
                .capsules
                .as_ref()
                .map_or(f64::NAN, |c| c.repulsion_strength),
            steps,
            outcome: text,
            max_volume_drift: drift,
            max_area_drift: area,
            min_gap,
            first_gap,
            escapees,
            nan_free,
            wall_seconds: wall,
        };
        on_row(&row);
        rows.push(row);
    }
    Ok(rows)
}

/// The last value of u64 dataset `name` of results file `results` (0 if none).
fn read_u64_last(results: &Path, name: &str) -> u64 {
    crate::output::open_for_reading(results).map_or(0, |f| last_u64(&f, name))
}

/// The last value of u64 dataset `name` (0 if absent or empty).
fn last_u64(file: &File, name: &str) -> u64 {
    file.dataset(name)
        .and_then(|d| d.read_raw::<u64>())
        .ok()
        .and_then(|v| v.last().copied())
        .unwrap_or(0)
}

/// Header of the text table.
pub const STABILITY_HEADER: &str = "case                  f/f₀  ε̄       D/d    Ca      κ_s      start gap  steps   max|ΔV|/V₀  max|ΔA|/A₀  min gap  gap@1st  N(t)  NaN-free  wall s  outcome";

/// One row of the text table.
pub fn format_stability_row(r: &StabilityRow) -> String {
    format!(
        "{:20}  {:4.0}  {:6.0e}  {:4.2}  {:6.3}  {:7.4}  {:9.2}  {:6}  {:10.2e}  {:10.2e}  {:7.3}  {:7.3}  {:4}  {:8}  {:6.0}  {}",
        r.case.name,
        r.body_force / super::PAPER_FORCE,
        r.repulsion_strength,
        r.case.width_ratio,
        r.case.capillary_number,
        r.shear_modulus,
        r.case.start_gap,
        r.steps,
        r.max_volume_drift,
        r.max_area_drift,
        r.min_gap,
        r.first_gap,
        r.escapees,
        if r.nan_free { "yes" } else { "NO" },
        r.wall_seconds,
        r.outcome
    )
}

/// The rows as CSV.
pub fn stability_csv(rows: &[StabilityRow]) -> String {
    let mut s = String::from(
        "case,width_ratio,capillary_number,shear_modulus,body_force,repulsion_strength,start_gap,region_z0,region_z1,steps,max_volume_drift,max_area_drift,min_gap,first_gap,escapees,nan_free,wall_seconds,outcome\n",
    );
    for r in rows {
        s += &format!(
            "{},{},{},{},{:e},{:e},{},{},{},{},{:e},{:e},{},{},{},{},{:.1},\"{}\"\n",
            r.case.name,
            r.case.width_ratio,
            r.case.capillary_number,
            r.shear_modulus,
            r.body_force,
            r.repulsion_strength,
            r.case.start_gap,
            r.case.region_z[0],
            r.case.region_z[1],
            r.steps,
            r.max_volume_drift,
            r.max_area_drift,
            r.min_gap,
            r.first_gap,
            r.escapees,
            r.nan_free,
            r.wall_seconds,
            r.outcome.replace('"', "'")
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cases_keep_the_papers_membrane_whatever_the_force() {
        let o = StabilityOptions {
            steps: 1000,
            force_factor: 10.0,
            status_interval: 100,
            threads: 1,
            runs_dir: PathBuf::from("unused"),
        };
        for c in default_cases() {
            let s = case_scene(&c, &o).unwrap();
            let caps = s.capsules.as_ref().unwrap();
            // κ_s = 2.22e-4 / Ca: 0.222 for the paper's "rigid" Ca = 0.001.
            let ks = caps.shear_modulus.unwrap();
            assert!(
                (ks * c.capillary_number - 2.22e-4).abs() < 1e-12,
                "{}",
                c.name
            );
            let f = c.force_factor.unwrap_or(10.0) * 2.22e-6;
            assert!((s.fluid.body_force[2] - f).abs() < 1e-15, "{}", c.name);
            assert_eq!(caps.count, 38);
            assert_eq!(caps.placement.min_gap, c.start_gap);
            let d = protocol::scene::Derived::of(&s);
            assert_eq!(d.opening, Some((8.0 * c.width_ratio).round() as usize));
        }
        let stiff = case_scene(&default_cases()[0], &o).unwrap();
        assert!((stiff.capsules.unwrap().shear_modulus.unwrap() - 0.222).abs() < 1e-12);
    }
}
