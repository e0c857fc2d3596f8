//! The scene: everything one simulation needs, as read from a TOML file.
//!
//! All quantities are in lattice units (Δx = Δt = 1, ρ₀ = 1), with the symbols of SPEC.md.
//! Axes: x across the channel (width W), y across its height (H), z along the flow (length L).

use serde::{Deserialize, Serialize};

/// One simulation scene (a `cases/*.toml` file after `--set` overrides).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// Short name of the scene; defaults to the file stem.
    #[serde(default)]
    pub name: String,
    /// Channel and constriction.
    pub geometry: Geometry,
    /// Lattice Boltzmann fluid.
    pub fluid: Fluid,
    /// Capsules; absent for a pure-fluid scene (then no membrane process is started).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capsules: Option<Capsules>,
    /// Run control: steps, stop rules, output.
    pub run: RunControl,
    /// Which programs play the participants; absent: the built-in `fluid-proc` and
    /// `membrane-proc`.
    #[serde(default, skip_serializing_if = "ParticipantPrograms::is_builtin")]
    pub participants: ParticipantPrograms,
}

/// The programs `clogsim run` starts as participants, each any executable that speaks the
/// protocol (docs/PROTOCOL.md): the program, then its own arguments; clogsim appends
/// `--run-id HEX --threads N --coordinator-pid PID`. A program path containing `/` is taken
/// relative to the directory clogsim runs in, a bare name is looked up on `PATH`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParticipantPrograms {
    /// The fluid participant (default: `fluid-proc` next to `clogsim`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fluid: Option<Vec<String>>,
    /// The membrane participant (default: `membrane-proc` next to `clogsim`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub membrane: Option<Vec<String>>,
}

impl ParticipantPrograms {
    /// Whether both participants are the built-in ones.
    pub fn is_builtin(&self) -> bool {
        self.fluid.is_none() && self.membrane.is_none()
    }
}

/// A lattice axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Axis {
    /// Across the channel width W.
    X,
    /// Across the channel height H.
    Y,
    /// Along the flow, channel length L.
    Z,
}

/// The channel: a box of W × H × L fluid nodes with no-slip walls half a node outside the
/// outermost nodes on every non-periodic side, and an optional constriction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geometry {
    /// L: number of lattice nodes along z (flow direction).
    pub length: usize,
    /// W: number of lattice nodes along x.
    pub width: usize,
    /// H: number of lattice nodes along y.
    pub height: usize,
    /// Periodic axes; every other axis is bounded by half-way bounce-back walls. Must contain `z`.
    #[serde(default = "default_periodic")]
    pub periodic: Vec<Axis>,
    /// The constriction: two solid blocks leaving an opening of width D centred in x.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub constriction: Option<Constriction>,
    /// Velocities of the walls bounding y (for simple shear); absent: all walls at rest.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub moving_walls: Option<MovingWalls>,
}

/// Tangential velocities of the two walls bounding the y axis (half a node outside the outermost
/// fluid nodes, at y = −½ and y = H − ½), imposed by bounce-back with the wall-velocity
/// correction fᵢ = f_ī* + 2 wᵢ ρ₀ (eᵢ·u_w)/c_s². Opposite velocities ±U along z give simple shear
/// with γ̇ = 2U/H. The y components must be 0 (the walls do not move through the fluid).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MovingWalls {
    /// u_w of the wall at y = −½, [u_x, 0, u_z] in lattice units.
    pub y_min: [f64; 3],
    /// u_w of the wall at y = H − ½, [u_x, 0, u_z] in lattice units.
    pub y_max: [f64; 3],
}

fn default_periodic() -> Vec<Axis> {
    vec![Axis::Z]
}

/// The constriction (SPEC.md §1): an abrupt 90° step. Two solid blocks fill
/// z ∈ [start, start + length) except an opening of width D centred in x; the full height stays open.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Constriction {
    /// L_in: first node index (along z) of the blocks.
    pub start: usize,
    /// L_obst: number of nodes along z covered by the blocks.
    pub length: usize,
    /// D: opening width in lattice nodes. Give this or `width_ratio`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width: Option<usize>,
    /// D/d: opening width over capsule diameter d = 2r (needs `[capsules]`). Give this or `width`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub width_ratio: Option<f64>,
}

/// Collision operator of the lattice Boltzmann fluid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CollisionModel {
    /// Single relaxation time (the paper's choice).
    Bgk,
    /// Two relaxation times; with magic parameter Λ = 3/16 the bounce-back wall sits exactly
    /// half-way whatever τ.
    Trt,
}

/// The fluid (SPEC.md §2).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fluid {
    /// τ: relaxation time; kinematic viscosity ν = (τ − ½)/3. Must exceed ½.
    pub tau: f64,
    /// f: body force density (force per lattice cell), applied everywhere in the fluid.
    pub body_force: [f64; 3],
    /// Collision operator.
    #[serde(default = "default_collision")]
    pub collision: CollisionModel,
    /// Λ: TRT magic parameter (τ⁺ − ½)(τ⁻ − ½); used only with `collision = "trt"`.
    #[serde(default = "default_trt_magic")]
    pub trt_magic: f64,
    /// ρ₀: initial (and reference) density.
    #[serde(default = "default_density")]
    pub density: f64,
}

fn default_collision() -> CollisionModel {
    CollisionModel::Bgk
}
fn default_trt_magic() -> f64 {
    3.0 / 16.0
}
fn default_density() -> f64 {
    1.0
}

/// Membrane constitutive law (SPEC.md §3), with κ_s the surface shear modulus G_s.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MembraneModel {
    /// E_s = (κ_s/2) ∫ [I₁ − 1 + 1/(I₂+1)] dA (the paper's form).
    NeoHookean,
    /// W = (κ_s/4)(I₁² + 2I₁ − 2I₂ + C I₂²).
    Skalak,
}

/// The capsules: monodisperse spheres meshed as icospheres.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Capsules {
    /// N: number of capsules.
    pub count: usize,
    /// r: capsule radius at rest (d = 2r).
    pub radius: f64,
    /// Icosphere subdivision level (3 → 1280 triangles, 642 nodes: the paper's mesh).
    #[serde(default = "default_mesh_level")]
    pub mesh_level: u32,
    /// Constitutive law of the membrane.
    #[serde(default = "default_membrane_model")]
    pub model: MembraneModel,
    /// Ca = ρ ν r γ̇ / κ_s. Give this or `shear_modulus`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub capillary_number: Option<f64>,
    /// κ_s: surface shear modulus (= G_s; the literature's E_s = 3κ_s). Give this or `capillary_number`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shear_modulus: Option<f64>,
    /// C: Skalak area-dilation parameter; used only with `model = "skalak"`.
    #[serde(default = "default_skalak_c")]
    pub skalak_c: f64,
    /// B = κ_b / (κ_s r²): dimensionless bending modulus; 0 switches bending off.
    #[serde(default = "default_bending_ratio")]
    pub bending_ratio: f64,
    /// κ_v: volume modulus of E_v = (κ_v/2)(V − V₀)²/V₀. **\[choice\]** (SPEC.md §3: large enough
    /// that |V − V₀|/V₀ stays below 0.5 %), provisional default.
    #[serde(default = "default_volume_modulus")]
    pub volume_modulus: f64,
    /// ε̄: strength of the short-range repulsion F = ε̄\[(1/d)² − (1/δ₀)²\]. **\[choice\]**
    /// (SPEC.md §3: strong enough that nothing overlaps; the minimum gap is measured), provisional
    /// default.
    #[serde(default = "default_repulsion_strength")]
    pub repulsion_strength: f64,
    /// δ₀: range of the repulsion.
    #[serde(default = "default_repulsion_range")]
    pub repulsion_range: f64,
    /// What a capsule node is repelled from at the solid boundaries: the nearest point of the
    /// solid surface (`"surface"`, the default) or each solid lattice node within δ₀
    /// (`"solid-nodes"`, the paper's wording).
    #[serde(default, skip_serializing_if = "WallRepulsion::is_surface")]
    pub wall_repulsion: WallRepulsion,
    /// Contact friction at the repulsion's contacts (`[capsules.friction]`): **beyond the paper**
    /// (its contact is the normal repulsion only), off when absent. See [`Friction`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub friction: Option<Friction>,
    /// Where and how the capsules are placed at the start.
    pub placement: Placement,
    /// What happens to a capsule at the downstream end of the periodic channel.
    #[serde(default = "default_outlet")]
    pub outlet: Outlet,
    /// z_out: with `outlet = "remove"`, a capsule whose centroid (mean of its node positions)
    /// reaches z ≥ z_out is removed from the simulation. Default L − d (SPEC.md §1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outlet_z: Option<f64>,
}

/// What the short-range repulsion F = ε̄[(1/d)² − (1/δ₀)²] d̂ measures d from at the solid
/// boundaries (channel walls and constriction blocks), SPEC.md §3.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WallRepulsion {
    /// d is the distance to the nearest point of the solid surface (the half-way bounce-back
    /// planes, half a node outside the outermost fluid nodes, and the block boxes; edges
    /// rounded). The surface is smooth: it pushes along its normal only, so a capsule slides
    /// along a wall without resistance but the fluid's.
    #[default]
    Surface,
    /// d is the distance to each solid lattice node within δ₀, and the forces of all of them
    /// add up — the paper's wording ("the distance between particle i and the solid node j on
    /// the wall"). The first solid nodes lie half a node beyond the surface, so the repulsion
    /// reaches δ₀ − ½ into the fluid, and it is corrugated with the lattice period Δx = 1 along
    /// the wall: a node pressed against a wall also feels a tangential force towards the
    /// nearest point between solid nodes. Measured in the demo (reports/paper-runs/README.md,
    /// "Does a two-capsule arch hold in this model?"): membranes come 0.37 Δx past the surface,
    /// the opening is in effect about one node wider, and the corrugation holds no arch.
    SolidNodes,
}

impl WallRepulsion {
    /// Whether this is the default [`WallRepulsion::Surface`] (left out of serialized scenes,
    /// so that scenes written before the field existed read and hash the same).
    pub fn is_surface(&self) -> bool {
        matches!(self, WallRepulsion::Surface)
    }
}

/// Coulomb friction with a tangential spring at every repulsion contact (node–node between
/// capsules, node–surface at the walls and blocks): **beyond the paper**, which describes a normal
/// repulsion only. Each contact keeps the tangential displacement ξ its two sides have slid
/// since it formed; the friction force is F_t = −k_t ξ, capped at μ |F_n| with F_n the
/// contact's repulsion (Cundall–Strack). Below the cap a contact sticks (ξ stays ≈ F/k_t);
/// at the cap it slides. Lattice units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Friction {
    /// μ: friction coefficient, |F_t| ≤ μ |F_n| (dimensionless, ≥ 0; 0 switches friction off).
    pub coefficient: f64,
    /// k_t: tangential stiffness per contact (force per length). Default: the normal stiffness
    /// of the repulsion at half its range, |dF_n/dd| at d = δ₀/2 = 16 ε̄/δ₀³.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<f64>,
    /// Which contacts have friction: all (default), only those with the walls and blocks, or
    /// only those between capsules (to tell which holds an arch).
    #[serde(default, skip_serializing_if = "FrictionContacts::is_all")]
    pub contacts: FrictionContacts,
}

/// The contacts of [`Friction`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FrictionContacts {
    /// Node–node between capsules and node–surface at the walls and blocks.
    #[default]
    All,
    /// Node–surface at the walls and blocks only.
    Walls,
    /// Node–node between capsules only.
    Capsules,
}

impl FrictionContacts {
    /// Whether this is the default [`FrictionContacts::All`] (left out of serialized scenes).
    pub fn is_all(&self) -> bool {
        matches!(self, FrictionContacts::All)
    }
}

impl Friction {
    /// Coefficient μ at every contact, with the default stiffness.
    pub fn with_coefficient(coefficient: f64) -> Friction {
        Friction {
            coefficient,
            stiffness: None,
            contacts: FrictionContacts::All,
        }
    }

    /// k_t: the given stiffness, or 16 ε̄/δ₀³ for repulsion strength ε̄ and range δ₀.
    pub fn stiffness_for(&self, strength: f64, range: f64) -> f64 {
        self.stiffness
            .unwrap_or(16.0 * strength / (range * range * range))
    }
}

/// Handling of capsules that reach the downstream end of the channel (z is periodic for the
/// fluid).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outlet {
    /// Removed when the centroid reaches `outlet_z` (the paper's choice: an escaped capsule
    /// never re-enters through the periodic boundary).
    Remove,
    /// Kept: capsules wrap around through the periodic boundary (simple shear, trains).
    Periodic,
}

fn default_outlet() -> Outlet {
    Outlet::Remove
}

fn default_mesh_level() -> u32 {
    3
}
fn default_membrane_model() -> MembraneModel {
    MembraneModel::NeoHookean
}
fn default_skalak_c() -> f64 {
    1.0
}
fn default_bending_ratio() -> f64 {
    0.01
}
fn default_volume_modulus() -> f64 {
    1.0
}
/// Default ε̄ of `capsules.repulsion_strength` (SPEC.md §3: strong enough that no capsule
/// overlaps another or a wall in any paper scene). 1e-3: it kept every gap positive where 1e-4
/// did not — the stiff capsules (Ca = 0.001) jammed at the entrance of the paper's D/d = 2
/// opening at the paper's force (reports/paper-runs/README.md), and the stiff capsules at
/// D/d = 1.25 under a 10× stronger drive (reports/stability.txt). Until 2026-12-18 the default
/// was 1e-4 ([`FORMER_REPULSION_STRENGTH`]).
pub const DEFAULT_REPULSION_STRENGTH: f64 = 1.0e-3;

/// The default ε̄ before 2026-12-18, kept by the paper runs made with it (their case files set
/// it) and measured too weak for the paper's stiffest capsules (see
/// [`DEFAULT_REPULSION_STRENGTH`]).
pub const FORMER_REPULSION_STRENGTH: f64 = 1.0e-4;

fn default_repulsion_strength() -> f64 {
    DEFAULT_REPULSION_STRENGTH
}
fn default_repulsion_range() -> f64 {
    1.0
}

/// Where the capsules start: random, seeded, non-overlapping centres in a slab of the channel
/// (`region_z`), or the centres given one by one (`centres`). Give exactly one of the two.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// [z_min, z_max]: the slab (along z) in which capsules are placed at random, lattice units.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub region_z: Option<[f64; 2]>,
    /// Explicit centres [x, y, z] in lattice node coordinates (node i at coordinate i), one per
    /// capsule; the random placement is then not used.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub centres: Option<Vec<[f64; 3]>>,
    /// Minimum surface-to-surface gap between capsules, and between capsules and walls.
    #[serde(default = "default_min_gap")]
    pub min_gap: f64,
    /// Seed of the random arrangement (required with `region_z`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub seed: Option<u64>,
}

fn default_min_gap() -> f64 {
    1.0
}

/// Run control.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunControl {
    /// Maximum number of time steps.
    pub steps: u64,
    /// Stop early when the flow is steady: the relative change of the flow rate Q per time step,
    /// measured over one status interval, falls below this value. Absent: run all `steps`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub steady_tolerance: Option<f64>,
    /// Steps between status records (step, mass, max |u|, flow rate) in the time series.
    #[serde(default = "default_status_interval")]
    pub status_interval: u64,
    /// Steps between field snapshots (velocity, density); 0 = no periodic snapshots.
    #[serde(default)]
    pub field_interval: u64,
    /// Steps between capsule mesh snapshots (node positions of every capsule, for ParaView);
    /// 0 = only the first and the last step.
    #[serde(default)]
    pub mesh_interval: u64,
    /// Write a field snapshot at the last step.
    #[serde(default = "default_true")]
    pub final_fields: bool,
    /// Output directory (relative to the working directory); `clogsim run --out` overrides it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub output: Option<String>,
    /// Seconds without an answer after which a participant is declared hung.
    #[serde(default = "default_stall_timeout")]
    pub stall_timeout_s: f64,
    /// Steps between checkpoints (every participant's state and the coordinator's bookkeeping
    /// in `<output>/checkpoint/`, for `clogsim resume`); 0 = only when interrupted (Ctrl-C,
    /// SIGTERM).
    #[serde(default)]
    pub checkpoint_interval: u64,
    /// Steps between samples of the live observables service (`clogsim watch`,
    /// docs/PROTOCOL.md "Observables"); a multiple of `status_interval`; 0 = none. Default:
    /// every status record.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observables_interval: Option<u64>,
    /// Clog detection (scenes with capsules and a constriction).
    #[serde(default)]
    pub clog: ClogCriterion,
}

impl RunControl {
    /// Steps between live observables samples (0 = none): `observables_interval`, or the
    /// status interval.
    pub fn observables_every(&self) -> u64 {
        self.observables_interval.unwrap_or(self.status_interval)
    }
}

/// The clog criterion (docs/CLOGGING.md). Time is measured in flow-through times of the
/// opening, t_c = V_c/Q: V_c = D·H·L_obst is the volume of the opening and Q a flow rate —
/// by default (`clock = "free-flow"`) the highest flow rate the run has reported so far, the
/// flow of the free opening; with `clock = "flow"` the flow rate the fluid reports now, so one
/// t_c has passed when the fluid volume that fills the opening has flowed through it
/// (∫Q dt = V_c). A blockage is a stretch of time in which no capsule escaped and
/// no watched capsule (`watch`: those in front of the opening, by default) advanced its
/// centroid by `progress`·d along z; it is a clog when it lasts `window` t_c, and transient if
/// it clears before.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClogCriterion {
    /// Length of a blockage, in t_c, after which the run is decided as clogged.
    #[serde(default = "default_clog_window")]
    pub window: f64,
    /// Length, in t_c, from which a stretch without progress is recorded as a blockage (and,
    /// if it later clears, as a transient blockage).
    #[serde(default = "default_blockage_window")]
    pub blockage: f64,
    /// Advance of a capsule centroid along z, in capsule diameters d, that counts as progress.
    #[serde(default = "default_clog_progress")]
    pub progress: f64,
    /// Which capsules' advance counts as progress (besides escapes).
    #[serde(default)]
    pub watch: ClogWatched,
    /// Which flow rate Q sets the flow-through time t_c = V_c/Q of the clock.
    #[serde(default)]
    pub clock: ClogClock,
    /// Depth of the entrance zone in front of the opening, in capsule diameters d: with
    /// `watch = "entrance"` the capsules whose centroid z lies in [L_in − `entrance_depth`·d,
    /// z_exit) — the whole channel width, the opening included — are the ones watched for
    /// progress; with `watch = "opening"` those of them in line with the opening.
    #[serde(default = "default_entrance_depth")]
    pub entrance_depth: f64,
    /// Stop the run once its state is decided (evacuated, or clogged for `window` t_c);
    /// `clogsim run --run-on` overrides it.
    #[serde(default = "default_true")]
    pub stop_when_decided: bool,
}

impl Default for ClogCriterion {
    fn default() -> Self {
        ClogCriterion {
            window: default_clog_window(),
            blockage: default_blockage_window(),
            progress: default_clog_progress(),
            watch: ClogWatched::default(),
            clock: ClogClock::default(),
            entrance_depth: default_entrance_depth(),
            stop_when_decided: true,
        }
    }
}

fn default_clog_window() -> f64 {
    5.0
}
fn default_blockage_window() -> f64 {
    1.0
}
fn default_clog_progress() -> f64 {
    0.25
}
fn default_entrance_depth() -> f64 {
    1.5
}

/// The capsules whose advance along z counts as progress in the clog criterion
/// (docs/CLOGGING.md, "Progress").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClogWatched {
    /// The capsules in front of the opening (the entrance zone, `entrance_depth`·d deep, and
    /// the opening itself) — SPEC.md §6's "no progress of the capsules in front of the
    /// opening". While that zone holds no capsule, every capsule upstream of the exit is
    /// watched, so capsules still on their way keep the clock from running.
    #[default]
    Entrance,
    /// Every capsule upstream of the exit, wherever it is: the clock runs only once the whole
    /// suspension behind the opening has settled (more conservative; much later decisions when
    /// capsules far upstream are still drifting towards an arch).
    Upstream,
    /// The capsules in front of the opening *and in line with it*: centroid z in the entrance
    /// zone (as `Entrance`) and centroid x within one radius r of the opening's x range
    /// [x_lo − r, x_hi + r], so that the capsule's body overlaps the opening across x. A pile
    /// compacting on the block faces beside the opening is then not progress. While no such
    /// capsule is there, every capsule upstream of the exit is watched (as `Entrance`).
    Opening,
}

impl ClogWatched {
    /// The name as written in scene files and results (`entrance`, `upstream`, `opening`).
    pub fn name(self) -> &'static str {
        match self {
            ClogWatched::Entrance => "entrance",
            ClogWatched::Upstream => "upstream",
            ClogWatched::Opening => "opening",
        }
    }
}

/// The flow rate whose flow-through time t_c = V_c/Q is the clock of the clog criterion
/// (docs/CLOGGING.md, "The clock").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ClogClock {
    /// Q = the highest flow rate the run has reported so far: the flow through the free
    /// opening, before capsules obstruct it. t_c is then a fixed time once the flow has
    /// developed, and a blockage that nearly seals the opening is timed as long as one that
    /// leaves it half open.
    #[default]
    FreeFlow,
    /// Q = the flow rate reported at each record: τ = ∫Q dt / V_c counts the fluid volume that
    /// passed. The clock slows as a blockage seals the opening, and stops for a perfect seal
    /// (the only clock before 2026-12-18).
    Flow,
}

impl ClogClock {
    /// The name as written in scene files and results (`free-flow`, `flow`).
    pub fn name(self) -> &'static str {
        match self {
            ClogClock::FreeFlow => "free-flow",
            ClogClock::Flow => "flow",
        }
    }

    /// The clock of that name, if any.
    pub fn from_name(name: &str) -> Option<ClogClock> {
        [ClogClock::FreeFlow, ClogClock::Flow]
            .into_iter()
            .find(|c| c.name() == name)
    }
}

fn default_status_interval() -> u64 {
    100
}
fn default_true() -> bool {
    true
}
fn default_stall_timeout() -> f64 {
    60.0
}
