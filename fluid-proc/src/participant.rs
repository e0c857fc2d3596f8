//! The fluid participant: opens the run's services, learns the scene, and advances the solver
//! on the coordinator's commands, reporting status and field snapshots. With capsules in the
//! scene, every step exchanges node data with the membrane participant (SPEC.md §4): receive
//! positions X(t) and forces F(t) → spread F to the lattice → stream and collide with Guo forcing
//! → interpolate u(t) at X(t) → send u. Generic over the iceoryx2 service type, so the same loop
//! runs as a process (`ipc::Service`) or as a thread of the coordinator (`local::Service`).

use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use protocol::checkpoint::{CheckpointError, ROLE_FLUID};
use protocol::messages::{
    Action, Command, FIELD_COMPONENTS, FLAG_SEND_FIELDS, FieldHeader, FluidStatus, Header,
    MessageKind, NodeError, NodeHeader, ParticipantState, Vec3, as_triples, as_triples_mut,
};
use protocol::participant::{
    CheckpointTarget, ControlError, ControlLink, SceneWaitError, receive_scene,
};
use protocol::scene::{Scene, parse_scene};
use protocol::services::{
    EVENT_MESSAGE, ExchangeServices, FluidServices, ServiceError, Side, make_node,
};

use crate::checkpoint::{restore_fluid, save_fluid};
use crate::force_field::ForceField;
use crate::ibm::{IbmGrid, IbmWeights, clear_spread, interpolate, spread};
use crate::solver::FluidSolver;

/// How the participant is run (the same for every participant).
pub use protocol::participant::ParticipantOptions;

/// Why the participant stopped abnormally.
#[derive(Debug, thiserror::Error)]
pub enum ParticipantError {
    /// A service or port could not be opened or used.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// A received message failed its header check.
    #[error("bad {what} message: {source}")]
    Header {
        /// Which message.
        what: &'static str,
        /// The mismatch.
        source: protocol::messages::HeaderError,
    },
    /// A node array from the membrane does not fit.
    #[error("bad membrane nodes at step {step}: {source}")]
    Nodes {
        /// Step awaited.
        step: u64,
        /// The mismatch.
        source: NodeError,
    },
    /// The scene could not be used (the message names it as "scene from the coordinator").
    #[error("{0}")]
    Scene(String),
    /// The solver failed (set-up or instability).
    #[error(transparent)]
    Fluid(#[from] crate::solver::FluidError),
    /// The coordinator is gone or silent.
    #[error("{0}")]
    Coordinator(String),
}

impl From<ControlError> for ParticipantError {
    fn from(e: ControlError) -> Self {
        match e {
            ControlError::Service(e) => ParticipantError::Service(e),
            ControlError::Command(source) => ParticipantError::Header {
                what: "command",
                source,
            },
        }
    }
}

impl From<SceneWaitError> for ParticipantError {
    fn from(e: SceneWaitError) -> Self {
        match e {
            SceneWaitError::Header(source) => ParticipantError::Header {
                what: "scene",
                source,
            },
            other => ParticipantError::Coordinator(other.to_string()),
        }
    }
}

fn io<E: std::fmt::Debug>(
    service: &'static str,
    action: &'static str,
) -> impl Fn(E) -> ParticipantError {
    move |e| ParticipantError::Service(ServiceError::iceoryx(service, action, e))
}

/// The participant's control channel: FluidStatus out, commands in.
type Link<S> = ControlLink<S, FluidStatus>;

/// Runs the fluid participant until the coordinator says stop (Ok) or something fails (Err,
/// after a `Failed` status has been sent where possible).
pub fn run_participant<S: iceoryx2::service::Service>(
    opts: &ParticipantOptions,
) -> Result<(), ParticipantError> {
    let node = make_node::<S>(&format!("clogsim-fluid-{:016x}", opts.run_id))?;
    let services = FluidServices::<S>::new(&node, opts.run_id, Side::Open)?;
    let link = Link::<S>::open(
        opts.run_id,
        &services.status,
        &services.command,
        &services.fluid_wake,
        &services.coordinator_wake,
        opts.liveness(),
    )?;
    let scene_sub = services
        .scene
        .subscriber_builder()
        .create()
        .map_err(io("scene", "create subscriber"))?;
    // The message of `hello` names the participant and its version (recorded in the results).
    link.hello("fluid-proc", env!("CARGO_PKG_VERSION"))?;
    let scene_text = receive_scene(
        &scene_sub,
        link.listener(),
        opts.run_id,
        opts.startup_timeout,
        link.liveness(),
    )?;
    let result = serve(opts, &node, &services, &link, &scene_text);
    if let Err(e) = &result {
        // Best effort: tell the coordinator why before exiting.
        let step = match e {
            ParticipantError::Nodes { step, .. } => *step,
            _ => 0,
        };
        link.report_failure(step, &e.to_string());
    }
    result
}

/// The fluid side of the per-step node exchange with the membrane.
struct Coupling<S: iceoryx2::service::Service> {
    run_id: u64,
    grid: IbmGrid,
    weights: IbmWeights,
    field: ForceField,
    nodes: Subscriber<S, [Vec3], NodeHeader>,
    velocities: Publisher<S, [Vec3], NodeHeader>,
    wake_membrane: Notifier<S>,
    max_capsules: u32,
    /// Nodes of one capsule, learned from the first node array (a membrane participant may
    /// use any mesh) and fixed from then on.
    nodes_per_capsule: Option<u32>,
    // Keeps the exchange services open.
    _services: ExchangeServices<S>,
}

impl<S: iceoryx2::service::Service> Coupling<S> {
    fn new(
        node: &Node<S>,
        run_id: u64,
        scene: &Scene,
        solver: &FluidSolver,
    ) -> Result<Option<Self>, ParticipantError> {
        let Some(caps) = &scene.capsules else {
            return Ok(None);
        };
        let services = ExchangeServices::<S>::new(node, run_id, Side::Open)?;
        // Capacity for icosphere meshes of the scene's level; other meshes grow the buffers
        // once, at the first step.
        let icosphere_nodes = 10 * 4usize.pow(caps.mesh_level) + 2;
        let capacity = caps.count * icosphere_nodes;
        let lattice = solver.lattice();
        let grid = IbmGrid {
            nx: lattice.nx,
            ny: lattice.ny,
            nz: lattice.nz,
            periodic: lattice.periodic,
        };
        Ok(Some(Coupling {
            run_id,
            grid,
            weights: IbmWeights::new(capacity),
            field: ForceField::zeros(lattice.len()),
            nodes: services
                .nodes
                .subscriber_builder()
                .create()
                .map_err(io("exchange/nodes", "create subscriber"))?,
            velocities: services
                .velocities
                .publisher_builder()
                .initial_max_slice_len(capacity)
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .max_loaned_samples(1)
                .create()
                .map_err(io("exchange/velocities", "create publisher"))?,
            wake_membrane: services
                .membrane_wake
                .notifier_builder()
                .default_event_id(EventId::new(EVENT_MESSAGE))
                .create()
                .map_err(io("membrane/wake", "create notifier"))?,
            max_capsules: caps.count as u32,
            nodes_per_capsule: None,
            _services: services,
        }))
    }
}

/// Figures of a batch of steps.
#[derive(Debug, Default, Clone, Copy)]
struct BatchTimes {
    compute: f64,
    ibm: f64,
    wait: f64,
}

/// What ended a batch early.
enum Interrupt {
    /// The coordinator asked to stop.
    Stop,
}

fn serve<S: iceoryx2::service::Service>(
    opts: &ParticipantOptions,
    node: &Node<S>,
    services: &FluidServices<S>,
    link: &Link<S>,
    scene_text: &str,
) -> Result<(), ParticipantError> {
    let scene = parse_scene(scene_text, "scene from the coordinator", "scene", &[])
        .map_err(|e| ParticipantError::Scene(e.to_string()))?;
    let mut solver = FluidSolver::from_scene(&scene, opts.threads)?;
    let mut coupling = Coupling::<S>::new(node, opts.run_id, &scene, &solver)?;
    let lattice = solver.lattice().clone();
    let values = FIELD_COMPONENTS as usize * lattice.len();
    let fields = services
        .fields
        .publisher_builder()
        .initial_max_slice_len(values)
        .max_loaned_samples(1)
        .create()
        .map_err(io("fluid/fields", "create publisher"))?;
    let fluid_nodes = solver.fluid_nodes() as u64;
    let threads = solver.threads() as u32;
    link.send(ParticipantState::Ready, |s| {
        s.fluid_nodes = fluid_nodes;
        s.threads = threads;
    })?;
    tracing::info!(nodes = lattice.len(), fluid_nodes, threads, simd = ?solver.simd(), coupled = coupling.is_some(), "fluid ready");

    // Measured steps per second, for batch sizes.
    let mut rate: f64 = 1.0;
    loop {
        link.wait(Duration::from_millis(500))?;
        while let Some(cmd) = link.command()? {
            if cmd.action == Action::Stop as u32 {
                link.send(ParticipantState::Stopped, |s| s.header.step = solver.step())?;
                return Ok(());
            }
            let keep =
                cmd.action == Action::Checkpoint as u32 || cmd.action == Action::Restore as u32;
            if keep {
                checkpoint_or_restore(&cmd, &scene, scene_text, &mut solver)?;
            } else if cmd.action != Action::Advance as u32 {
                return Err(ParticipantError::Coordinator(format!(
                    "unknown command action {}",
                    cmd.action
                )));
            }
            let times = match &mut coupling {
                _ if keep => BatchTimes::default(),
                None => advance_alone(link, &mut solver, &cmd, &mut rate)?,
                Some(c) => match advance_coupled(link, c, &mut solver, &cmd)? {
                    Ok(times) => times,
                    Err(Interrupt::Stop) => {
                        link.send(ParticipantState::Stopped, |s| s.header.step = solver.step())?;
                        return Ok(());
                    }
                },
            };
            let status = solver.status()?;
            if cmd.flags & FLAG_SEND_FIELDS != 0 {
                let mut sample = fields
                    .loan_slice_uninit(values)
                    .map_err(io("fluid/fields", "loan"))?;
                *sample.user_header_mut() = FieldHeader {
                    header: Header::new(MessageKind::FluidFields, opts.run_id, status.step),
                    nx: lattice.nx as u32,
                    ny: lattice.ny as u32,
                    nz: lattice.nz as u32,
                    components: FIELD_COMPONENTS,
                };
                let mut sample = sample.write_from_fn(|_| 0.0);
                solver.write_fields(sample.payload_mut());
                sample.send().map_err(io("fluid/fields", "send"))?;
            }
            link.send(ParticipantState::Advanced, |s| {
                s.header.step = status.step;
                s.sequence = cmd.sequence;
                s.fluid_nodes = fluid_nodes;
                s.threads = threads;
                s.mass = status.mass;
                s.max_speed = status.max_speed;
                s.flow_rate = status.flow_rate;
                s.compute_seconds = times.compute;
                s.ibm_seconds = times.ibm;
                s.wait_seconds = times.wait;
            })?;
        }
        link.alive().map_err(ParticipantError::Coordinator)?;
    }
}

/// A pure-fluid advance: batches of about a quarter second inside the pool, heartbeats between.
fn advance_alone<S: iceoryx2::service::Service>(
    link: &Link<S>,
    solver: &mut FluidSolver,
    cmd: &Command,
    rate: &mut f64,
) -> Result<BatchTimes, ParticipantError> {
    let t0 = Instant::now();
    let mut beat = Instant::now();
    while solver.step() < cmd.target_step {
        // Batches of about a quarter second, so that heartbeats flow while the pool runs
        // whole batches without handing it a job per step.
        let batch = (*rate * 0.25).clamp(1.0, 1e9) as u64;
        let batch = batch.min(cmd.target_step - solver.step());
        let tb = Instant::now();
        solver.advance_by(batch);
        *rate = batch as f64 / tb.elapsed().as_secs_f64().max(1e-9);
        if beat.elapsed() > Duration::from_millis(500) {
            beat = Instant::now();
            let step = solver.step();
            link.send(ParticipantState::Running, |s| {
                s.header.step = step;
                s.sequence = cmd.sequence;
            })?;
            link.alive().map_err(ParticipantError::Coordinator)?;
        }
    }
    Ok(BatchTimes {
        compute: t0.elapsed().as_secs_f64(),
        ..BatchTimes::default()
    })
}

/// Saves (`Checkpoint`) or loads (`Restore`) the solver state at `cmd.target_step` in
/// `<run.output>/checkpoint/fluid.ckpt`.
fn checkpoint_or_restore(
    cmd: &Command,
    scene: &Scene,
    scene_text: &str,
    solver: &mut FluidSolver,
) -> Result<(), ParticipantError> {
    let target = CheckpointTarget::of(scene, scene_text, ROLE_FLUID)
        .map_err(ParticipantError::Coordinator)?;
    let (path, hash) = (&target.path, target.scene_hash);
    let fail = |e: CheckpointError| ParticipantError::Coordinator(e.to_string());
    if cmd.action == Action::Checkpoint as u32 {
        target
            .prepare_save(cmd.target_step, solver.step(), "the fluid")
            .map_err(ParticipantError::Coordinator)?;
        let bytes = save_fluid(solver, cmd.header.run_id, hash, path).map_err(fail)?;
        tracing::info!(step = solver.step(), bytes, path = %path.display(), "fluid checkpoint written");
    } else {
        // restore_fluid takes the file of that step (or refuses), so `step` is the target.
        let (step, served) =
            restore_fluid(solver, path, None, Some(cmd.target_step), hash).map_err(fail)?;
        tracing::info!(step, path = %served.display(), "fluid state restored");
    }
    Ok(())
}

/// A coupled advance: one node exchange with the membrane per step.
fn advance_coupled<S: iceoryx2::service::Service>(
    link: &Link<S>,
    c: &mut Coupling<S>,
    solver: &mut FluidSolver,
    cmd: &Command,
) -> Result<Result<BatchTimes, Interrupt>, ParticipantError> {
    let mut times = BatchTimes::default();
    let mut beat = Instant::now();
    while solver.step() < cmd.target_step {
        let step = solver.step();
        // Wait for X(t), F(t) of this step; stay responsive to a stop and keep heart-beating.
        let waited = Instant::now();
        let sample = loop {
            if let Some(s) = c.nodes.receive().map_err(io("exchange/nodes", "receive"))? {
                break s;
            }
            if let Some(next) = link.command()? {
                if next.action == Action::Stop as u32 {
                    return Ok(Err(Interrupt::Stop));
                }
                return Err(ParticipantError::Coordinator(format!(
                    "command {} (action {}) arrived while step {step} of the advance to {} was running",
                    next.sequence, next.action, cmd.target_step
                )));
            }
            if beat.elapsed() > Duration::from_millis(500) {
                beat = Instant::now();
                link.send(ParticipantState::Running, |s| {
                    s.header.step = step;
                    s.sequence = cmd.sequence;
                })?;
                link.alive().map_err(ParticipantError::Coordinator)?;
            }
            link.wait(Duration::from_millis(100))?;
        };
        times.wait += waited.elapsed().as_secs_f64();
        let t0 = Instant::now();
        let h = *sample.user_header();
        let per_capsule = *c.nodes_per_capsule.get_or_insert(h.nodes_per_capsule);
        h.check(
            MessageKind::MembraneNodes,
            c.run_id,
            step,
            None,
            c.max_capsules,
            per_capsule,
            sample.payload().len(),
        )
        .map_err(|source| ParticipantError::Nodes { step, source })?;
        let n = h.nodes as usize;
        let (grid, weights, field) = (c.grid, &mut c.weights, &mut c.field);
        let payload = as_triples(sample.payload());
        solver.install(|| {
            let (positions, forces) = payload.split_at(n);
            weights.compute(&grid, positions);
            spread(
                &grid,
                weights,
                forces,
                &mut field.fx,
                &mut field.fy,
                &mut field.fz,
            );
        });
        drop(sample);
        let t1 = Instant::now();
        solver.advance_with_field(&c.field);
        let t2 = Instant::now();
        let mut out = c
            .velocities
            .loan_slice_uninit(n)
            .map_err(io("exchange/velocities", "loan"))?;
        *out.user_header_mut() = NodeHeader::new(
            MessageKind::FluidVelocities,
            c.run_id,
            step,
            h.capsules,
            h.nodes_per_capsule,
        );
        let mut out = out.write_from_fn(|_| Vec3::default());
        let m = solver.moments();
        let (grid, weights, field) = (c.grid, &c.weights, &mut c.field);
        let dst = as_triples_mut(out.payload_mut());
        solver.install(|| {
            interpolate(&grid, weights, &m.ux, &m.uy, &m.uz, dst);
            // Zero only the stencil nodes this step's spreading wrote (≈ 5× cheaper than
            // zeroing the whole field on the paper channel).
            clear_spread(&grid, weights, &mut field.fx, &mut field.fy, &mut field.fz);
        });
        out.send().map_err(io("exchange/velocities", "send"))?;
        c.wake_membrane
            .notify()
            .map_err(io("membrane/wake", "notify"))?;
        let t3 = Instant::now();
        times.ibm += (t1 - t0).as_secs_f64() + (t3 - t2).as_secs_f64();
        times.compute += (t3 - t0).as_secs_f64();
    }
    Ok(Ok(times))
}
