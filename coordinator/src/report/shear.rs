//! Capsule in simple shear (SPEC.md §5): one neo-Hookean capsule between walls moving at ±U
//! along z (γ̇ = 2U/H), no viscosity contrast, Re = γ̇ r²/ν ≪ 1; the steady Taylor deformation
//! D = (L − B)/(L + B) against the capillary number Ca_E = μ γ̇ r / E_s with E_s = 3κ_s (the
//! literature's convention; our κ_s is G_s), compared with the band of Ramanujan & Pozrikidis
//! (1998) and Doddi & Bagchi (2008), over capsule radius (lattice resolution) and mesh level,
//! with the wall time of each run.
//!
//! Each case runs the real coupled code (`clogsim run` in-process: the same participants and
//! node exchange as between processes) for `strain` units of γ̇t, then reads D from results.h5.

use std::path::{Path, PathBuf};
use std::time::Instant;

use protocol::scene::{Scene, parse_scene};

use super::ReportError;
use crate::output::read_capsule_series;
use crate::run::{RunOptions, run_scene};

/// Reference band of the steady D at the Ca_E of SPEC.md §5 (E_s convention).
pub const REFERENCE_BAND: [(f64, f64, f64); 4] = [
    (0.025, 0.15, 0.16),
    (0.05, 0.26, 0.28),
    (0.1, 0.38, 0.39),
    (0.2, 0.49, 0.50),
];

/// The reference band (D_low, D_high) at `ca_e`, if SPEC.md §5 gives one.
pub fn reference_band(ca_e: f64) -> Option<(f64, f64)> {
    REFERENCE_BAND
        .iter()
        .find(|(c, _, _)| (c - ca_e).abs() < 1e-12)
        .map(|&(_, lo, hi)| (lo, hi))
}

/// One shear case.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShearCase {
    /// r: capsule radius (lattice units): the resolution.
    pub radius: f64,
    /// Icosphere level of the capsule mesh.
    pub mesh_level: u32,
    /// Ca_E = μ γ̇ r / E_s, E_s = 3κ_s.
    pub ca_e: f64,
    /// Re = γ̇ r² / ν.
    pub reynolds: f64,
    /// Box edge over r (the box is cubic: x, z periodic, y bounded by the moving walls).
    pub box_over_radius: f64,
    /// Simulated strain γ̇ t.
    pub strain: f64,
    /// B = κ_b / (κ_s r²).
    pub bending_ratio: f64,
    /// τ: relaxation time (ν = (τ − ½)/3).
    pub tau: f64,
}

impl ShearCase {
    /// ν = (τ − ½)/3.
    pub fn viscosity(&self) -> f64 {
        (self.tau - 0.5) / 3.0
    }
    /// γ̇ = Re ν / r².
    pub fn shear_rate(&self) -> f64 {
        self.reynolds * self.viscosity() / (self.radius * self.radius)
    }
    /// Nodes along each axis: the box edge, rounded to an even number.
    pub fn box_nodes(&self) -> usize {
        ((self.box_over_radius * self.radius / 2.0).round() as usize * 2).max(4)
    }
    /// κ_s = μ γ̇ r / (3 Ca_E), μ = ρν with ρ = 1.
    pub fn shear_modulus(&self) -> f64 {
        self.viscosity() * self.shear_rate() * self.radius / (3.0 * self.ca_e)
    }
    /// Time steps for `strain` units of γ̇t.
    pub fn steps(&self) -> u64 {
        (self.strain / self.shear_rate()).ceil() as u64
    }
    /// Wall speed U = γ̇ H / 2 (walls at y = −½ and H − ½, H nodes apart).
    pub fn wall_speed(&self) -> f64 {
        self.shear_rate() * self.box_nodes() as f64 / 2.0
    }

    /// The scene of this case.
    pub fn scene(&self) -> Result<Scene, ReportError> {
        let n = self.box_nodes();
        let c = (n as f64 - 1.0) / 2.0;
        let steps = self.steps();
        let text = format!(
            r#"name = "capsule-shear-r{r}-l{l}-ca{ca}"
[geometry]
length = {n}
width = {n}
height = {n}
periodic = ["x", "z"]
[geometry.moving_walls]
y_min = [0.0, 0.0, {um:e}]
y_max = [0.0, 0.0, {up:e}]
[fluid]
tau = {tau:?}
body_force = [0.0, 0.0, 0.0]
[capsules]
count = 1
radius = {r:?}
mesh_level = {l}
model = "neo-hookean"
shear_modulus = {ks:e}
bending_ratio = {b:?}
outlet = "periodic"
[capsules.placement]
centres = [[{c:?}, {c:?}, {c:?}]]
[run]
steps = {steps}
status_interval = {si}
final_fields = false
stall_timeout_s = 120.0
"#,
            r = self.radius,
            l = self.mesh_level,
            ca = self.ca_e,
            um = -self.wall_speed(),
            up = self.wall_speed(),
            tau = self.tau,
            ks = self.shear_modulus(),
            b = self.bending_ratio,
            si = (steps / 80).max(1),
        );
        parse_scene(
            &text,
            "capsule-shear (built by the report)",
            "capsule-shear",
            &[],
        )
        .map_err(|e| ReportError::InvalidCase {
            case: self.label(),
            reason: e.to_string(),
        })
    }

    /// "r = 4, level 3, Ca_E = 0.05".
    pub fn label(&self) -> String {
        format!(
            "r = {}, level {}, Ca_E = {}",
            self.radius, self.mesh_level, self.ca_e
        )
    }
}

/// What one case gave.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShearResult {
    /// The case.
    pub case: ShearCase,
    /// Lattice nodes.
    pub lattice_nodes: usize,
    /// Membrane nodes.
    pub membrane_nodes: usize,
    /// Steps run.
    pub steps: u64,
    /// Wall-clock seconds of the run.
    pub wall_seconds: f64,
    /// D at the end.
    pub taylor_deformation: f64,
    /// |D(end) − D(end − 1/γ̇)|: how far from steady.
    pub unsteadiness: f64,
    /// θ at the end, degrees.
    pub inclination_degrees: f64,
    /// Largest |V − V₀|/V₀ seen.
    pub max_volume_drift: f64,
    /// Reference band, if any.
    pub band: Option<(f64, f64)>,
}

impl ShearResult {
    /// Relative distance of D from the reference band: 0 inside, else |D − nearest edge|/edge.
    pub fn band_error(&self) -> Option<f64> {
        self.band.map(|(lo, hi)| {
            let d = self.taylor_deformation;
            if d < lo {
                (lo - d) / lo
            } else if d > hi {
                (d - hi) / hi
            } else {
                0.0
            }
        })
    }
    /// Signed relative difference from the band's middle.
    pub fn mid_error(&self) -> Option<f64> {
        self.band
            .map(|(lo, hi)| self.taylor_deformation / (0.5 * (lo + hi)) - 1.0)
    }
}

/// Runs one case with its output in `out_dir` (kept, for ParaView).
pub fn run_shear_case(
    case: &ShearCase,
    out_dir: &Path,
    threads: usize,
) -> Result<ShearResult, ReportError> {
    let scene = case.scene()?;
    let opts = RunOptions {
        out_dir: out_dir.to_path_buf(),
        in_process: true,
        threads,
        quiet: true,
        run_on: false,
        ..RunOptions::default()
    };
    let t = Instant::now();
    let summary = run_scene(&scene, &opts).map_err(|e| ReportError::Run {
        case: case.label(),
        message: e.to_string(),
    })?;
    let wall_seconds = t.elapsed().as_secs_f64();
    let series = read_capsule_series(&summary.results).map_err(|e| ReportError::Run {
        case: case.label(),
        message: e.to_string(),
    })?;
    let last = series
        .step
        .len()
        .checked_sub(1)
        .ok_or_else(|| ReportError::Run {
            case: case.label(),
            message: "no capsule record written".into(),
        })?;
    let d = series.taylor_deformation[last][0];
    let one_unit = (1.0 / case.shear_rate()) as u64;
    let back = series
        .step
        .iter()
        .rposition(|&s| s + one_unit <= series.step[last])
        .unwrap_or(0);
    let max_volume_drift = series
        .volume_drift
        .iter()
        .map(|r| r[0].abs())
        .fold(0.0, f64::max);
    Ok(ShearResult {
        case: *case,
        lattice_nodes: case.box_nodes().pow(3),
        membrane_nodes: 10 * 4usize.pow(case.mesh_level) + 2,
        steps: summary.steps,
        wall_seconds,
        taylor_deformation: d,
        unsteadiness: (d - series.taylor_deformation[back][0]).abs(),
        inclination_degrees: series.inclination[last][0].to_degrees(),
        max_volume_drift,
        band: reference_band(case.ca_e),
    })
}

/// Options of the whole report.
#[derive(Debug, Clone)]
pub struct ShearOptions {
    /// (radius, mesh level) pairs, coarsest first.
    pub resolutions: Vec<(f64, u32)>,
    /// Capillary numbers Ca_E.
    pub capillary_numbers: Vec<f64>,
    /// Re = γ̇ r²/ν.
    pub reynolds: f64,
    /// Strain γ̇t simulated.
    pub strain: f64,
    /// Box edge / r.
    pub box_over_radius: f64,
    /// B.
    pub bending_ratio: f64,
    /// Threads per participant.
    pub threads: usize,
    /// Where each run's output goes (one folder per case).
    pub runs_dir: PathBuf,
}

/// Runs every case, printing a line as each finishes; returns the results and the failed cases
/// with their diagnoses.
pub fn shear_report(opts: &ShearOptions) -> Result<(Vec<ShearResult>, Vec<String>), ReportError> {
    let mut out = Vec::new();
    let mut failures = Vec::new();
    for &(radius, mesh_level) in &opts.resolutions {
        for &ca_e in &opts.capillary_numbers {
            let case = ShearCase {
                radius,
                mesh_level,
                ca_e,
                reynolds: opts.reynolds,
                box_over_radius: opts.box_over_radius,
                strain: opts.strain,
                bending_ratio: opts.bending_ratio,
                tau: 1.0,
            };
            let dir = opts
                .runs_dir
                .join(format!("r{radius}-level{mesh_level}-ca{ca_e}"));
            match run_shear_case(&case, &dir, opts.threads) {
                Ok(r) => {
                    println!("{}", format_row(&r));
                    out.push(r);
                }
                // One failed case (an instability, diagnosed by the health checks) does not
                // hide the others; it is listed with its diagnosis.
                Err(e) => {
                    println!("{:5.1}  {:5}  failed: {e}", radius, mesh_level);
                    failures.push(format!("{}: {e}", case.label()));
                }
            }
        }
    }
    Ok((out, failures))
}

/// Header of the table.
pub const TABLE_HEADER: &str = "    r  level  lattice  membrane    Ca_E    D        D_ref        band err  mid err   θ [°]  unsteady  |ΔV/V₀|   steps    wall [s]";

/// One line of the table.
pub fn format_row(r: &ShearResult) -> String {
    let band = r
        .band
        .map_or("–".to_owned(), |(lo, hi)| format!("{lo:.2}–{hi:.2}"));
    let pct = |v: Option<f64>| v.map_or("–".to_owned(), |e| format!("{:+.1} %", 100.0 * e));
    format!(
        "{:5.1}  {:5}  {:7}  {:8}  {:6.3}  {:.4}  {:>11}  {:>8}  {:>8}  {:6.1}  {:8.1e}  {:8.1e}  {:6}  {:9.1}",
        r.case.radius,
        r.case.mesh_level,
        r.lattice_nodes,
        r.membrane_nodes,
        r.case.ca_e,
        r.taylor_deformation,
        band,
        pct(r.band_error()),
        pct(r.mid_error()),
        r.inclination_degrees,
        r.unsteadiness,
        r.max_volume_drift,
        r.steps,
        r.wall_seconds
    )
}

/// The whole table.
pub fn format_shear_table(results: &[ShearResult]) -> String {
    let mut s = String::from(TABLE_HEADER);
    s.push('\n');
    for r in results {
        s.push_str(&format_row(r));
        s.push('\n');
    }
    s
}

/// Writes the results as CSV.
pub fn write_shear_csv(path: &Path, results: &[ShearResult]) -> Result<(), ReportError> {
    let mut s = String::from(
        "radius,mesh_level,lattice_nodes,membrane_nodes,ca_e,reynolds,strain,taylor_deformation,band_low,band_high,band_error,mid_error,inclination_deg,unsteadiness,max_volume_drift,steps,wall_seconds\n",
    );
    let opt = |v: Option<f64>| v.map_or(String::new(), |x| format!("{x:.6e}"));
    for r in results {
        s.push_str(&format!(
            "{},{},{},{},{},{},{},{:.6},{},{},{},{},{:.3},{:.3e},{:.3e},{},{:.3}\n",
            r.case.radius,
            r.case.mesh_level,
            r.lattice_nodes,
            r.membrane_nodes,
            r.case.ca_e,
            r.case.reynolds,
            r.case.strain,
            r.taylor_deformation,
            opt(r.band.map(|b| b.0)),
            opt(r.band.map(|b| b.1)),
            opt(r.band_error()),
            opt(r.mid_error()),
            r.inclination_degrees,
            r.unsteadiness,
            r.max_volume_drift,
            r.steps,
            r.wall_seconds
        ));
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| ReportError::Io {
            path: parent.to_path_buf(),
            source,
        })?;
    }
    std::fs::write(path, s).map_err(|source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn derived_numbers_follow_the_definitions() {
        let c = ShearCase {
            radius: 4.0,
            mesh_level: 3,
            ca_e: 0.1,
            reynolds: 0.1,
            box_over_radius: 8.0,
            strain: 6.0,
            bending_ratio: 0.0,
            tau: 1.0,
        };
        let nu = 1.0 / 6.0;
        let g = 0.1 * nu / 16.0;
        assert!((c.shear_rate() - g).abs() < 1e-18);
        assert_eq!(c.box_nodes(), 32);
        assert!((c.wall_speed() - g * 16.0).abs() < 1e-15);
        // Ca_E = μ γ̇ r / (3 κ_s) recovered.
        let ca = nu * g * 4.0 / (3.0 * c.shear_modulus());
        assert!((ca - 0.1).abs() < 1e-12);
        assert_eq!(c.steps(), (6.0 / g).ceil() as u64);
        let scene = c.scene().unwrap();
        assert_eq!(scene.geometry.height, 32);
        assert!(scene.geometry.moving_walls.is_some());
    }

    #[test]
    fn band_errors() {
        let mut r = ShearResult {
            case: ShearCase {
                radius: 4.0,
                mesh_level: 3,
                ca_e: 0.05,
                reynolds: 0.1,
                box_over_radius: 8.0,
                strain: 6.0,
                bending_ratio: 0.0,
                tau: 1.0,
            },
            lattice_nodes: 0,
            membrane_nodes: 0,
            steps: 0,
            wall_seconds: 1.0,
            taylor_deformation: 0.27,
            unsteadiness: 0.0,
            inclination_degrees: 0.0,
            max_volume_drift: 0.0,
            band: reference_band(0.05),
        };
        assert_eq!(r.band_error(), Some(0.0));
        r.taylor_deformation = 0.26 * 0.9;
        assert!((r.band_error().unwrap() - 0.1).abs() < 1e-12);
        r.taylor_deformation = 0.28 * 1.05;
        assert!((r.band_error().unwrap() - 0.05).abs() < 1e-12);
        assert!(reference_band(0.3).is_none());
    }
}
