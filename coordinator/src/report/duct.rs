//! Duct-flow validation (SPEC.md §5): the empty paper channel driven by a uniform body force,
//! run to steady state and compared node by node with the analytic series of
//! [`protocol::duct::Duct`], for BGK and TRT collision at several grid refinements.
//!
//! Geometry: x across the width W = `nx` nodes, y across the height H = `ny` nodes, z along the
//! flow (periodic, `nz` nodes; the steady flow does not depend on z). Half-way bounce-back puts the
//! walls half a node outside the outermost fluid nodes, so the half-widths are a = W/2, b = H/2 and
//! node i sits at i + ½ − N/2 from the centre.
//!
//! Refinement k keeps the paper's shape and Reynolds number: W = 50k, H = 15k, the same τ (so the
//! same ν), and f = 2.22·10⁻⁶/k³ (Re ∝ f W³/ν²). The lattice spacing in units of the paper's
//! channel is h = 1/k. All quantities are in lattice units of the case's own lattice.

use std::f64::consts::PI;
use std::fmt::Write as _;
use std::io::Write as _;
use std::path::Path;
use std::time::Instant;

use fluid_proc::{FluidSolver, Lattice, Relaxation};
use protocol::duct::Duct;
use protocol::scene::CollisionModel;
use rayon::prelude::*;

use super::ReportError;

/// W: width (x) of the paper channel, in lattice nodes.
pub const PAPER_WIDTH: usize = 50;
/// H: height (y) of the paper channel, in lattice nodes.
pub const PAPER_HEIGHT: usize = 15;
/// f_z: body force density of the paper (force per lattice cell, lattice units).
pub const PAPER_FORCE: f64 = 2.22e-6;
/// τ: relaxation time of the paper (ν = (τ − ½)/3 = 1/6).
pub const PAPER_TAU: f64 = 1.0;
/// Λ: the TRT magic parameter used by the report, which puts the bounce-back wall exactly half-way
/// for any τ.
pub const TRT_MAGIC: f64 = 3.0 / 16.0;

/// One duct simulation: the cross-section, the collision operator and the driving.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DuctCase {
    /// k: refinement factor relative to the paper's 50×15 channel (lattice spacing h = 1/k).
    pub refinement: usize,
    /// Collision operator (TRT always with Λ = [`TRT_MAGIC`]).
    pub collision: CollisionModel,
    /// W: fluid nodes across the width (x).
    pub nx: usize,
    /// H: fluid nodes across the height (y).
    pub ny: usize,
    /// f: body force density along z (lattice units: force per cell).
    pub force: f64,
    /// τ: relaxation time (of the even moments for TRT); ν = (τ − ½)/3.
    pub tau: f64,
}

impl DuctCase {
    /// The paper channel refined k times: W = 50k, H = 15k, τ = 1, f = 2.22·10⁻⁶/k³ (same
    /// Reynolds number as the paper's). Refinement 0 gives an empty case, refused when run.
    pub fn paper(refinement: usize, collision: CollisionModel) -> DuctCase {
        let k = refinement;
        DuctCase {
            refinement: k,
            collision,
            nx: PAPER_WIDTH * k,
            ny: PAPER_HEIGHT * k,
            force: PAPER_FORCE / (k as f64).powi(3),
            tau: PAPER_TAU,
        }
    }

    /// ν = (τ − ½)/3: kinematic viscosity (lattice units); also the dynamic viscosity μ at ρ = 1.
    pub fn viscosity(&self) -> f64 {
        (self.tau - 0.5) / 3.0
    }

    /// The analytic duct of this case: a = W/2, b = H/2, μ = ν (ρ₀ = 1).
    pub fn analytic(&self) -> Duct {
        Duct {
            half_x: self.nx as f64 / 2.0,
            half_y: self.ny as f64 / 2.0,
            force: self.force,
            viscosity: self.viscosity(),
        }
    }

    /// λ = ν π² (1/W² + 1/H²): decay rate (per time step) of the slowest transient mode of the
    /// start-up flow, the lowest Fourier mode cos(πx/W) cos(πy/H) of the diffusion problem.
    pub fn slowest_decay_rate(&self) -> f64 {
        let (w, h) = (self.nx as f64, self.ny as f64);
        self.viscosity() * PI * PI * (1.0 / (w * w) + 1.0 / (h * h))
    }

    /// Steps between two steady-state checks: half the decay time of the slowest mode,
    /// ⌈1/(2λ)⌉ (at least 10). That is 63 steps at the paper's 50×15, τ = 1, and grows as k²
    /// (≈ 1000 at k = 4). Over half a decay time the transient shrinks by e^(−½), so the secant
    /// ΔQ/Δsteps estimates dQ/dt well (overestimating it by < 30 %, i.e. conservatively).
    pub fn check_interval(&self) -> u64 {
        let lambda = self.slowest_decay_rate();
        if lambda.is_finite() && lambda > 0.0 {
            ((0.5 / lambda).ceil() as u64).max(10)
        } else {
            10
        }
    }

    /// Re = u_max r/ν: the paper's Reynolds number (SPEC.md §1) with its nominal speed
    /// u_max = f W²/(8ρν) and the capsule radius r = W/12.5 that the channel width implies
    /// (r = 4 at W = 50). It is 0.0999 for every refinement of the paper channel.
    pub fn reynolds(&self) -> f64 {
        let nu = self.viscosity();
        let w = self.nx as f64;
        let u_max = self.force * w * w / (8.0 * nu);
        u_max * (w / 12.5) / nu
    }

    /// A short name for messages: `BGK 50×15`.
    pub fn label(&self) -> String {
        format!("{} {}×{}", collision_name(self.collision), self.nx, self.ny)
    }

    fn relaxation(&self) -> Relaxation {
        match self.collision {
            CollisionModel::Bgk => Relaxation::bgk(self.tau),
            CollisionModel::Trt => Relaxation::trt(self.tau, TRT_MAGIC),
        }
    }

    fn validate(&self, opts: &DuctOptions) -> Result<(), ReportError> {
        let reason = if self.nx == 0 || self.ny == 0 || opts.nz == 0 {
            Some(format!(
                "the lattice {}×{}×{} is empty",
                self.nx, self.ny, opts.nz
            ))
        } else if !(self.tau.is_finite() && self.tau > 0.5) {
            Some(format!("τ = {} must exceed ½", self.tau))
        } else if !(self.force.is_finite() && self.force > 0.0) {
            Some(format!("the body force {} must be positive", self.force))
        } else if !(opts.tolerance.is_finite() && opts.tolerance > 0.0) {
            Some(format!(
                "the steady-state tolerance {} must be positive",
                opts.tolerance
            ))
        } else {
            None
        };
        match reason {
            Some(reason) => Err(ReportError::InvalidCase {
                case: self.label(),
                reason,
            }),
            None => Ok(()),
        }
    }
}

/// The outcome of one duct case at steady state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DuctResult {
    /// The case that was run.
    pub case: DuctCase,
    /// Relative L2 error of u_z over the cross-section: √(Σ(u − u_a)²/Σu_a²) over the fluid nodes
    /// of one z-plane, u_a the analytic series at the node centres (dimensionless).
    pub l2_error: f64,
    /// Relative maximum error: max|u − u_a| / max u_a over the same nodes (dimensionless).
    pub linf_error: f64,
    /// Time steps run (equal to `DuctOptions::max_steps` when not converged).
    pub steps: u64,
    /// Wall-clock seconds spent stepping the fluid (set-up, checks and errors not included).
    pub wall_seconds: f64,
    /// Million fluid-node updates per wall-clock second: fluid nodes · steps / wall_seconds / 10⁶.
    pub mlups: f64,
    /// Largest simulated u_z of the cross-section (lattice units: lattice spacings per step), at
    /// the nodes nearest the centre line.
    pub centre_speed: f64,
    /// Re: the paper's Reynolds number of the case, see [`DuctCase::reynolds`] (dimensionless).
    pub reynolds: f64,
    /// Whether the steady-state criterion was met before `max_steps`.
    pub converged: bool,
    /// Estimated relative transient error left in Q: the last measured |ΔQ|/(Q·Δsteps) divided by
    /// the slowest decay rate λ (dimensionless; an upper bound for a single decaying mode).
    pub transient_estimate: f64,
}

/// How the duct report runs its cases.
#[derive(Debug, Clone, PartialEq)]
pub struct DuctOptions {
    /// Refinement factors k of the paper channel (W = 50k, H = 15k); default 1, 2, 4.
    pub refinements: Vec<usize>,
    /// Fluid threads (0 = all cores).
    pub threads: usize,
    /// Steady state: stop when |ΔQ|/(Q·Δsteps) falls below this, per time step, between two
    /// checks [`DuctCase::check_interval`] apart. Default [`DuctOptions::DEFAULT_TOLERANCE`].
    pub tolerance: f64,
    /// Give up (and report `converged = false`) after this many steps.
    pub max_steps: u64,
    /// Nodes along the periodic flow direction z (1 is enough: the flow does not depend on z).
    pub nz: usize,
}

impl DuctOptions {
    /// Default steady-state tolerance, 10⁻¹², per time step.
    ///
    /// Late in the start-up, Q(t) = Q∞(1 − A e^(−λt)) with the slowest decay rate
    /// λ = ν π² (1/W² + 1/H²) and A ≲ 1, so the relative transient error still in Q is
    /// (dQ/dt)/(λ Q) ≤ tolerance/λ (the secant over a check interval overestimates dQ/dt, so this
    /// is a bound). With ν = 1/6, λ = 8.0·10⁻³ at 50×15 and falls as 1/k² (5.0·10⁻⁴ at 200×60):
    /// the transient left is ≤ 1.3·10⁻¹⁰ at k = 1 and ≤ 2·10⁻⁹ at k = 4. The measured
    /// discretisation errors (relative L2, τ = 1) are 1.7·10⁻³ (BGK) and 2.6·10⁻⁴ (TRT) at k = 1,
    /// falling as k⁻² to ≈ 1·10⁻⁴ and ≈ 1.6·10⁻⁵ at k = 4, so the transient is ≥ 8000× below the
    /// smallest of them and cannot pollute the observed orders. The looser 10⁻¹⁰ would leave up to
    /// 2·10⁻⁷ at k = 4, about 1 % of TRT's error there. Each decade of tolerance costs only
    /// ln 10/λ steps (≈ 290 at k = 1, ≈ 4600 at k = 4).
    pub const DEFAULT_TOLERANCE: f64 = 1e-12;
}

impl Default for DuctOptions {
    fn default() -> Self {
        DuctOptions {
            refinements: vec![1, 2, 4],
            threads: 0,
            tolerance: DuctOptions::DEFAULT_TOLERANCE,
            max_steps: 2_000_000,
            nz: 1,
        }
    }
}

/// Runs one duct case from rest to steady state and measures its error against the series.
///
/// Every [`DuctCase::check_interval`] steps the flow rate Q is compared with the previous check;
/// the run stops when |ΔQ|/(Q·Δsteps) < `opts.tolerance`, or after `opts.max_steps` steps
/// (then `converged` is false and a warning is logged).
pub fn run_duct_case(case: &DuctCase, opts: &DuctOptions) -> Result<DuctResult, ReportError> {
    case.validate(opts)?;
    let fluid_err = |source| ReportError::Fluid {
        case: case.label(),
        source,
    };
    let lattice = Lattice::open_box(case.nx, case.ny, opts.nz, [false, false, true]);
    let mut solver = FluidSolver::new(
        lattice,
        case.relaxation(),
        [0.0, 0.0, case.force],
        1.0,
        opts.threads,
    )
    .map_err(fluid_err)?;
    let interval = case.check_interval();
    let lambda = case.slowest_decay_rate();
    let mut steps = 0u64;
    let mut wall_seconds = 0.0;
    let mut previous: Option<f64> = None;
    let mut converged = false;
    let mut rate = f64::INFINITY;
    while steps < opts.max_steps {
        let n = interval.min(opts.max_steps - steps);
        let start = Instant::now();
        solver.advance_by(n);
        wall_seconds += start.elapsed().as_secs_f64();
        steps += n;
        let q = solver.status().map_err(fluid_err)?.flow_rate;
        if let Some(p) = previous {
            rate = ((q - p) / q).abs() / n as f64;
            if rate < opts.tolerance {
                converged = true;
                break;
            }
        }
        previous = Some(q);
    }
    if !converged {
        tracing::warn!(
            case = %case.label(),
            steps,
            rate,
            tolerance = opts.tolerance,
            "duct case stopped at max_steps before reaching steady state"
        );
    }
    if steps == 0 {
        // max_steps = 0: the moments are those of the fluid at rest.
        solver.advance(true);
        steps = 1;
    }
    let (l2_error, linf_error, centre_speed) = cross_section_errors(case, &solver);
    let nodes = solver.fluid_nodes() as f64;
    let mlups = if wall_seconds > 0.0 {
        nodes * steps as f64 / wall_seconds / 1e6
    } else {
        0.0
    };
    let result = DuctResult {
        case: *case,
        l2_error,
        linf_error,
        steps,
        wall_seconds,
        mlups,
        centre_speed,
        reynolds: case.reynolds(),
        converged,
        transient_estimate: rate / lambda,
    };
    tracing::info!(
        case = %case.label(),
        steps,
        l2 = l2_error,
        linf = linf_error,
        wall_s = wall_seconds,
        mlups,
        "duct case done"
    );
    Ok(result)
}

/// The analytic u_z at every node of the cross-section (index y·nx + x), computed on one quadrant
/// and mirrored (the series is even in x and y).
fn analytic_section(case: &DuctCase) -> Vec<f64> {
    let duct = case.analytic();
    let (nx, ny) = (case.nx, case.ny);
    let (hx, hy) = (nx.div_ceil(2), ny.div_ceil(2));
    let centre = |i: usize, n: usize| i as f64 + 0.5 - n as f64 / 2.0;
    let quadrant: Vec<f64> = (0..hx * hy)
        .into_par_iter()
        .map(|k| duct.velocity(centre(k % hx, nx), centre(k / hx, ny)))
        .collect();
    let fold = |i: usize, n: usize| i.min(n - 1 - i);
    let mut section = vec![0.0; nx * ny];
    for y in 0..ny {
        for x in 0..nx {
            section[y * nx + x] = quadrant[fold(y, ny) * hx + fold(x, nx)];
        }
    }
    section
}

/// (relative L2 error, relative max error, max simulated u_z) on the plane z = 0.
fn cross_section_errors(case: &DuctCase, solver: &FluidSolver) -> (f64, f64, f64) {
    let analytic = analytic_section(case);
    let lattice = solver.lattice();
    let uz = &solver.moments().uz;
    let (mut diff2, mut ref2, mut diff_max, mut ref_max, mut u_max) =
        (0.0, 0.0, 0.0f64, 0.0f64, 0.0f64);
    for y in 0..case.ny {
        for x in 0..case.nx {
            let node = lattice.index(x, y, 0);
            if lattice.solid[node] {
                continue;
            }
            let (u, ua) = (uz[node], analytic[y * case.nx + x]);
            diff2 += (u - ua) * (u - ua);
            ref2 += ua * ua;
            diff_max = diff_max.max((u - ua).abs());
            ref_max = ref_max.max(ua.abs());
            u_max = u_max.max(u);
        }
    }
    ((diff2 / ref2).sqrt(), diff_max / ref_max, u_max)
}

/// The full report: BGK and TRT (Λ = 3/16) at every refinement of `opts`, τ = 1, the paper's
/// Reynolds number; results ordered by refinement, BGK before TRT.
pub fn duct_report(opts: &DuctOptions) -> Result<Vec<DuctResult>, ReportError> {
    let mut results = Vec::with_capacity(2 * opts.refinements.len());
    for &k in &opts.refinements {
        for collision in [CollisionModel::Bgk, CollisionModel::Trt] {
            results.push(run_duct_case(&DuctCase::paper(k, collision), opts)?);
        }
    }
    Ok(results)
}

/// Observed order of convergence p of the relative L2 error for one collision model: minus the
/// least-squares slope of ln(error) against ln(k) (k = 1/h the refinement), so that error ∝ h^p.
/// `None` with fewer than two distinct refinements having a positive, finite error.
pub fn observed_order(results: &[DuctResult], collision: CollisionModel) -> Option<f64> {
    fit_order(results, collision, |r| r.l2_error)
}

/// As [`observed_order`], for the relative maximum error.
pub fn observed_order_linf(results: &[DuctResult], collision: CollisionModel) -> Option<f64> {
    fit_order(results, collision, |r| r.linf_error)
}

fn fit_order(
    results: &[DuctResult],
    collision: CollisionModel,
    error: impl Fn(&DuctResult) -> f64,
) -> Option<f64> {
    let points: Vec<(f64, f64)> = results
        .iter()
        .filter(|r| r.case.collision == collision && r.case.refinement > 0)
        .filter(|r| error(r).is_finite() && error(r) > 0.0)
        .map(|r| ((r.case.refinement as f64).ln(), error(r).ln()))
        .collect();
    let n = points.len() as f64;
    if points.len() < 2 {
        return None;
    }
    let mx = points.iter().map(|p| p.0).sum::<f64>() / n;
    let my = points.iter().map(|p| p.1).sum::<f64>() / n;
    let sxx: f64 = points.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    (sxx > 0.0).then(|| -sxy / sxx)
}

/// `BGK` or `TRT`.
pub fn collision_name(collision: CollisionModel) -> &'static str {
    match collision {
        CollisionModel::Bgk => "BGK",
        CollisionModel::Trt => "TRT",
    }
}

/// Header of the CSV file (the table's columns, then `centre_speed,converged`).
const CSV_HEADER: &str = "refinement,nx,ny,collision,tau,force,Re,l2_error,linf_error,steps,wall_s,MLUPS,centre_speed,converged";

/// Writes the results as CSV (creating the parent folder): refinement, nx, ny, collision, τ,
/// force, Re, relative L2 and max errors, steps, wall seconds of stepping, MLUPS, the largest
/// simulated u_z (lattice units) and whether the case converged.
pub fn write_csv(path: &Path, results: &[DuctResult]) -> Result<(), ReportError> {
    let io_err = |source| ReportError::Io {
        path: path.to_path_buf(),
        source,
    };
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(io_err)?;
    }
    let mut text = String::new();
    text.push_str(CSV_HEADER);
    text.push('\n');
    for r in results {
        let c = &r.case;
        // Writing into a String cannot fail.
        let _ = writeln!(
            text,
            "{},{},{},{},{},{:e},{:.6},{:e},{:e},{},{:.6},{:.3},{:e},{}",
            c.refinement,
            c.nx,
            c.ny,
            collision_name(c.collision),
            c.tau,
            c.force,
            r.reynolds,
            r.l2_error,
            r.linf_error,
            r.steps,
            r.wall_seconds,
            r.mlups,
            r.centre_speed,
            r.converged
        );
    }
    let mut file = std::fs::File::create(path).map_err(io_err)?;
    file.write_all(text.as_bytes()).map_err(io_err)?;
    file.flush().map_err(io_err)
}

/// A plain-text table of the results (columns: refinement, nx, ny, collision, τ, force, Re,
/// l2_error, linf_error, steps, wall_s, MLUPS), followed by one line per collision model with the
/// observed orders of the L2 and max errors, and a line for each case that did not converge.
pub fn format_table(results: &[DuctResult]) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:>10} {:>5} {:>5} {:>9} {:>5} {:>10} {:>7} {:>10} {:>10} {:>8} {:>8} {:>7}",
        "refinement",
        "nx",
        "ny",
        "collision",
        "tau",
        "force",
        "Re",
        "l2_error",
        "linf_error",
        "steps",
        "wall_s",
        "MLUPS"
    );
    for r in results {
        let c = &r.case;
        let _ = writeln!(
            out,
            "{:>10} {:>5} {:>5} {:>9} {:>5.3} {:>10.3e} {:>7.4} {:>10.3e} {:>10.3e} {:>8} {:>8.2} {:>7.1}",
            c.refinement,
            c.nx,
            c.ny,
            collision_name(c.collision),
            c.tau,
            c.force,
            r.reynolds,
            r.l2_error,
            r.linf_error,
            r.steps,
            r.wall_seconds,
            r.mlups
        );
    }
    for collision in [CollisionModel::Bgk, CollisionModel::Trt] {
        let show = |p: Option<f64>| p.map_or_else(|| "n/a".to_string(), |p| format!("{p:.3}"));
        if results.iter().any(|r| r.case.collision == collision) {
            let _ = writeln!(
                out,
                "observed order {}: L2 {}, Linf {}",
                collision_name(collision),
                show(observed_order(results, collision)),
                show(observed_order_linf(results, collision))
            );
        }
    }
    for r in results.iter().filter(|r| !r.converged) {
        let _ = writeln!(
            out,
            "NOT CONVERGED: {} stopped at {} steps (transient left ≈ {:.1e})",
            r.case.label(),
            r.steps,
            r.transient_estimate
        );
    }
    out
}
