//! The fluid solver: populations, plan and time stepping of one lattice.

use protocol::scene::Scene;

use crate::collision::Relaxation;
use crate::d3q19::{E, OPP, Q, W};
use crate::force_field::{BodyPlusField, ForceField};
use crate::kernel::{
    MomentsOut, Operation, Simd, StepKind, UniformForce, stream_collide,
    stream_collide_with_moments,
};
use crate::lattice::Lattice;
use crate::plan::{Plan, population_stride};

/// Errors of the fluid solver set-up.
#[derive(Debug, thiserror::Error)]
pub enum FluidError {
    /// The rayon thread pool could not be built.
    #[error("cannot start {threads} fluid threads: {source}")]
    Threads {
        /// Requested thread count.
        threads: usize,
        /// The underlying error.
        source: rayon::ThreadPoolBuildError,
    },
    /// The lattice has no fluid node.
    #[error("the lattice has no fluid node: the constriction closes the whole channel")]
    NoFluid,
    /// The state went non-finite.
    #[error("fluid unstable at step {step}: {quantity} is {value} at node (x={x}, y={y}, z={z})")]
    Unstable {
        /// Step of the diagnosis.
        step: u64,
        /// The quantity that went wrong.
        quantity: &'static str,
        /// Its value.
        value: f64,
        /// Node coordinates.
        x: usize,
        /// Node coordinates.
        y: usize,
        /// Node coordinates.
        z: usize,
    },
}

/// Status figures of the fluid at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FluidStatus {
    /// Time step the figures belong to.
    pub step: u64,
    /// M = Σ ρ over fluid nodes (conserved exactly by the scheme).
    pub mass: f64,
    /// max |u| over fluid nodes.
    pub max_speed: f64,
    /// Q = (1/L) Σ u_z over fluid nodes: mean volumetric flow rate through a cross-section.
    pub flow_rate: f64,
}

/// The macroscopic fields of the last step that stored them.
#[derive(Debug, Clone, Default)]
pub struct Moments {
    /// ρ per node (0 at solid nodes).
    pub rho: Vec<f64>,
    /// uₓ per node.
    pub ux: Vec<f64>,
    /// u_y per node.
    pub uy: Vec<f64>,
    /// u_z per node.
    pub uz: Vec<f64>,
    /// Step the fields belong to.
    pub step: u64,
}

/// A D3Q19 lattice Boltzmann fluid with Guo forcing and half-way bounce-back.
///
/// The populations live in one array streamed in place by the AA pattern (see
/// [`crate::kernel`]); [`Self::populations`] and [`Self::set_populations`] translate to and
/// from the post-collision populations fᵢ*(x) of the last step, whichever kind it was.
pub struct FluidSolver {
    lattice: Lattice,
    plan: Plan,
    /// The AA population array, slot i of node n at `i·stride + n`.
    f: Vec<f64>,
    /// The kind of the next step: [`StepKind::Gather`] when `f` holds swapped post-collision
    /// slots, [`StepKind::Local`] when it holds the streamed populations.
    kind: StepKind,
    moments: Moments,
    relax: Relaxation,
    body_force: [f64; 3],
    step: u64,
    pool: std::sync::Arc<rayon::ThreadPool>,
    simd: Simd,
}

impl FluidSolver {
    /// A fluid at rest with density `rho0` on `lattice`, using `threads` threads (0 = all cores).
    pub fn new(
        lattice: Lattice,
        relax: Relaxation,
        body_force: [f64; 3],
        rho0: f64,
        threads: usize,
    ) -> Result<FluidSolver, FluidError> {
        let plan = Plan::new(&lattice);
        if plan.fluid_nodes == 0 {
            return Err(FluidError::NoFluid);
        }
        let n = lattice.len();
        let stride = population_stride(n);
        // Equilibrium at rest in swapped slots: A[ī](x) = wᵢ ρ₀ = w_ī ρ₀.
        let mut f = vec![0.0; Q * stride];
        for (node, solid) in lattice.solid.iter().enumerate() {
            if !solid {
                for i in 0..Q {
                    f[OPP[i] * stride + node] = W[i] * rho0;
                }
            }
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .thread_name(|i| format!("fluid-{i}"))
            .build()
            .map_err(|source| FluidError::Threads { threads, source })?;
        let mut moments = Moments {
            rho: vec![0.0; n],
            ux: vec![0.0; n],
            uy: vec![0.0; n],
            uz: vec![0.0; n],
            step: 0,
        };
        for (node, solid) in lattice.solid.iter().enumerate() {
            if !solid {
                moments.rho[node] = rho0;
            }
        }
        Ok(FluidSolver {
            lattice,
            plan,
            f,
            kind: StepKind::Gather,
            moments,
            relax,
            body_force,
            step: 0,
            pool: std::sync::Arc::new(pool),
            simd: Simd::detect(),
        })
    }

    /// The solver of a validated scene.
    pub fn from_scene(scene: &Scene, threads: usize) -> Result<FluidSolver, FluidError> {
        FluidSolver::new(
            Lattice::from_scene(scene),
            Relaxation::of(&scene.fluid),
            scene.fluid.body_force,
            scene.fluid.density,
            threads,
        )
    }

    /// The lattice.
    pub fn lattice(&self) -> &Lattice {
        &self.lattice
    }

    /// Number of fluid nodes updated per step.
    pub fn fluid_nodes(&self) -> usize {
        self.plan.fluid_nodes
    }

    /// Steps done so far.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Threads of the solver's pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }

    /// The SIMD level the kernel uses.
    pub fn simd(&self) -> Simd {
        self.simd
    }

    /// Overrides the SIMD level (for benchmarks and tests).
    /// Levels the CPU cannot run are ignored (the current level stays).
    pub fn set_simd(&mut self, simd: Simd) {
        if simd.supported() {
            self.simd = simd;
        }
    }

    /// Distance between population arrays: population i of node k is at `i·stride + k`.
    pub fn stride(&self) -> usize {
        population_stride(self.lattice.len())
    }

    /// fᵢ*(x): the post-collision population i of fluid node `node` after the last step (the
    /// value the next step streams), read from the AA array whichever kind the last step was.
    /// Solid nodes have none: 0.
    pub fn population(&self, i: usize, node: usize) -> f64 {
        if self.lattice.solid[node] {
            return 0.0;
        }
        let s = self.stride();
        match self.kind {
            StepKind::Gather => self.f[OPP[i] * s + node],
            StepKind::Local => {
                // Streamed: fᵢ* went to slot i of the node at +eᵢ, or, across a wall, came
                // back to slot ī of this node.
                if self.plan.wall_links[node] & (1 << OPP[i]) != 0 {
                    self.f[OPP[i] * s + node]
                } else {
                    let nx = self.lattice.nx;
                    let ny = self.lattice.ny;
                    let (x, y, z) = (node % nx, (node / nx) % ny, node / (nx * ny));
                    match self.lattice.neighbour(x, y, z, E[i]) {
                        Some(to) => self.f[i * s + to],
                        None => 0.0,
                    }
                }
            }
        }
    }

    /// Post-collision populations of the last step, at `i·stride + node` (0 at solid nodes): a
    /// copy in the layout of [`Self::set_populations`], for checkpoints and tests.
    pub fn populations(&self) -> Vec<f64> {
        let n = self.lattice.len();
        let s = self.stride();
        let mut out = vec![0.0; Q * s];
        for i in 0..Q {
            for node in 0..n {
                out[i * s + node] = self.population(i, node);
            }
        }
        out
    }

    /// Sets the post-collision populations the next step streams from, `f[i·stride + node]`
    /// (the layout of [`Self::populations`]; values at solid nodes are ignored).
    ///
    /// # Panics
    /// If `f` does not hold 19 arrays of [`Self::stride`] values.
    pub fn set_populations(&mut self, f: &[f64]) {
        let s = self.stride();
        assert_eq!(f.len(), Q * s, "populations of another lattice");
        for (node, solid) in self.lattice.solid.iter().enumerate() {
            if !solid {
                for i in 0..Q {
                    self.f[OPP[i] * s + node] = f[i * s + node];
                }
            }
        }
        self.kind = StepKind::Gather;
    }

    /// Sets the step counter (when restoring a checkpoint, see [`crate::checkpoint`]).
    pub fn set_step(&mut self, step: u64) {
        self.step = step;
    }

    /// Mutable stored moments (when restoring a checkpoint); keep the arrays' lengths.
    pub fn moments_mut(&mut self) -> &mut Moments {
        &mut self.moments
    }

    /// Advances one step; with `store_moments`, ρ and u of this step are kept in [`Self::moments`].
    pub fn advance(&mut self, store_moments: bool) {
        self.run(Operation::StreamCollide, 1, store_moments);
    }

    /// Advances `steps` steps, storing the moments at the last one. The whole batch runs inside
    /// the solver's thread pool, so the time loop allocates nothing (one job is handed to the
    /// pool per batch, not per step).
    pub fn advance_by(&mut self, steps: u64) {
        self.run(Operation::StreamCollide, steps, true);
    }

    /// `steps` steps of streaming without collision, in the same AA-pattern steps as
    /// [`Self::advance`] (the copy ceiling of the benchmark).
    pub fn stream_only(&mut self, steps: u64) {
        self.run(Operation::StreamOnly, steps, false);
    }

    /// Runs `body` inside the solver's thread pool (the IBM kernel's parallel loops then use
    /// the solver's threads).
    pub fn install<R: Send>(&self, body: impl FnOnce() -> R + Send) -> R {
        self.pool.install(body)
    }

    /// Advances one step with the force density body force + `field` (the spread membrane
    /// forces, SPEC.md §4) and stores ρ and u of this step: the velocity u(t) = (Σ fᵢ eᵢ + F/2)/ρ
    /// the kernel computes while colliding, i.e. with the same force F(t) that was spread from
    /// the membrane positions X(t) — the velocity to interpolate at X(t).
    pub fn advance_with_field(&mut self, field: &ForceField) {
        let pool = self.pool.clone();
        pool.install(|| {
            let n = self.lattice.len();
            let nx = self.lattice.nx;
            assert!(
                field.fx.len() == n && field.fy.len() == n && field.fz.len() == n,
                "force field of another lattice"
            );
            let force = BodyPlusField {
                body: self.body_force,
                field,
            };
            let moments = MomentsOut {
                rho: &mut self.moments.rho,
                ux: &mut self.moments.ux,
                uy: &mut self.moments.uy,
                uz: &mut self.moments.uz,
            };
            stream_collide_with_moments(
                &self.plan,
                nx,
                n,
                self.kind,
                &mut self.f,
                moments,
                &force,
                self.relax,
                self.simd,
            );
            self.kind = self.kind.next();
            self.step += 1;
            self.moments.step = self.step;
        });
    }

    fn run(&mut self, op: Operation, steps: u64, store_last: bool) {
        let pool = self.pool.clone();
        pool.install(|| {
            for k in 0..steps {
                self.step_in_pool(op, store_last && k + 1 == steps);
            }
        });
    }

    /// One step; must run inside `self.pool` (the kernel's parallel loop uses the current pool).
    fn step_in_pool(&mut self, op: Operation, store_moments: bool) {
        let n = self.lattice.len();
        let nx = self.lattice.nx;
        let force = UniformForce(self.body_force);
        let (plan, kind, f, relax, simd) =
            (&self.plan, self.kind, &mut self.f, self.relax, self.simd);
        let moments = store_moments.then(|| MomentsOut {
            rho: &mut self.moments.rho,
            ux: &mut self.moments.ux,
            uy: &mut self.moments.uy,
            uz: &mut self.moments.uz,
        });
        stream_collide(plan, nx, n, kind, f, moments, &force, relax, op, simd);
        self.kind = self.kind.next();
        self.step += 1;
        if store_moments {
            self.moments.step = self.step;
        }
    }

    /// The moments stored by the last step that asked for them.
    pub fn moments(&self) -> &Moments {
        &self.moments
    }

    /// M = Σ fᵢ* over all fluid nodes and velocities, summed node-wise then row by row.
    pub fn mass(&self) -> f64 {
        let mut total = 0.0;
        let mut row_sum;
        for z in 0..self.lattice.nz {
            for y in 0..self.lattice.ny {
                row_sum = 0.0;
                for x in 0..self.lattice.nx {
                    let node = self.lattice.index(x, y, z);
                    if !self.lattice.solid[node] {
                        let mut s = 0.0;
                        for i in 0..Q {
                            s += self.population(i, node);
                        }
                        row_sum += s;
                    }
                }
                total += row_sum;
            }
        }
        total
    }

    /// Status from the stored moments (call after a step that stored them), or a diagnosis of
    /// the first non-finite or non-positive value.
    pub fn status(&self) -> Result<FluidStatus, FluidError> {
        let m = &self.moments;
        let mut max_speed2: f64 = 0.0;
        let mut sum_uz = 0.0;
        for (node, solid) in self.lattice.solid.iter().enumerate() {
            if *solid {
                continue;
            }
            let (r, ux, uy, uz) = (m.rho[node], m.ux[node], m.uy[node], m.uz[node]);
            let s2 = ux * ux + uy * uy + uz * uz;
            if !(r.is_finite() && r > 0.0 && s2.is_finite()) {
                let (quantity, value) = if !(r.is_finite() && r > 0.0) {
                    ("density", r)
                } else {
                    ("speed", s2.sqrt())
                };
                let nx = self.lattice.nx;
                let ny = self.lattice.ny;
                return Err(FluidError::Unstable {
                    step: m.step,
                    quantity,
                    value,
                    x: node % nx,
                    y: (node / nx) % ny,
                    z: node / (nx * ny),
                });
            }
            max_speed2 = max_speed2.max(s2);
            sum_uz += uz;
        }
        Ok(FluidStatus {
            step: m.step,
            mass: self.mass(),
            max_speed: max_speed2.sqrt(),
            flow_rate: sum_uz / self.lattice.nz as f64,
        })
    }

    /// Total momentum Σ fᵢ* eᵢ of the post-collision populations of the last step.
    pub fn momentum(&self) -> [f64; 3] {
        let n = self.lattice.len();
        let mut j = [0.0; 3];
        for (i, e) in E.iter().enumerate().skip(1) {
            let s: f64 = (0..n).map(|node| self.population(i, node)).sum();
            for (ja, ea) in j.iter_mut().zip(e) {
                *ja += s * *ea as f64;
            }
        }
        j
    }

    /// Writes the stored moments interleaved per node as (uₓ, u_y, u_z, ρ), node order (z, y, x).
    pub fn write_fields(&self, out: &mut [f64]) {
        let m = &self.moments;
        for (node, chunk) in out.chunks_exact_mut(4).enumerate().take(self.lattice.len()) {
            chunk[0] = m.ux[node];
            chunk[1] = m.uy[node];
            chunk[2] = m.uz[node];
            chunk[3] = m.rho[node];
        }
    }
}
