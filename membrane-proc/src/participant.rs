//! The membrane participant: opens the run's services, learns the scene, builds the capsules and
//! advances them in lockstep with the fluid (SPEC.md §4). Per step t: forces F(t) at the node
//! positions X(t) (strain, volume, bending, repulsion) → send X(t), F(t) to the fluid → receive
//! the fluid velocity u(t) interpolated at X(t) → advect X(t+1) = X(t) + u(t) Δt (explicit Euler,
//! massless nodes) → health checks of every capsule. Generic over the iceoryx2 service type, so
//! the same loop runs as a process (`ipc::Service`) or as a thread (`local::Service`).

use std::time::{Duration, Instant};

use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use nalgebra::Vector3;
use protocol::checkpoint::{CheckpointError, ROLE_MEMBRANE};
use protocol::messages::{
    Action, Command, FLAG_SEND_CAPSULES, Header, MembraneStatus, MessageKind, NodeError,
    NodeHeader, ParticipantState, RosterHeader, TopologyHeader, Vec3, as_triples,
};
use protocol::participant::{
    CheckpointTarget, ControlError, ControlLink, SceneWaitError, receive_scene,
};
use protocol::scene::{Derived, Scene, parse_scene};
use protocol::services::{
    EVENT_MESSAGE, ExchangeServices, MembraneServices, ServiceError, Side, make_node,
};
use rayon::prelude::*;

use crate::capsule_set::{CapsuleError, CapsuleSet, compact_chunks};
use crate::checkpoint::{MembraneState, load_membrane, save_membrane};
use crate::health::{CapsuleHealth, HealthLimits, HealthProblem, check_capsule};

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
    /// A velocity array from the fluid does not fit.
    #[error("bad fluid velocities at step {step}: {source}")]
    Velocities {
        /// Step awaited.
        step: u64,
        /// The mismatch.
        source: NodeError,
    },
    /// The scene could not be used (the message names it as "scene from the coordinator").
    #[error("{0}")]
    Scene(String),
    /// The capsules could not be built or their forces computed.
    #[error(transparent)]
    Capsules(#[from] CapsuleError),
    /// A capsule failed its health check: the simulation is unstable.
    #[error("unstable at step {step}: {problem}")]
    Unhealthy {
        /// Step after whose advection the problem was found.
        step: u64,
        /// Which capsule, which quantity, which value.
        problem: HealthProblem,
    },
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

/// The participant's control channel: MembraneStatus out, commands in.
type Link<S> = ControlLink<S, MembraneStatus>;

/// Runs the membrane participant until the coordinator says stop (Ok) or something fails (Err,
/// after a `Failed` status has been sent where possible).
pub fn run_participant<S: iceoryx2::service::Service>(
    opts: &ParticipantOptions,
) -> Result<(), ParticipantError> {
    let node = make_node::<S>(&format!("clogsim-membrane-{:016x}", opts.run_id))?;
    let services = MembraneServices::<S>::new(&node, opts.run_id, Side::Open)?;
    let link = Link::<S>::open(
        opts.run_id,
        &services.status,
        &services.command,
        &services.membrane_wake,
        &services.coordinator_wake,
        opts.liveness(),
    )?;
    let scene_sub = services
        .scene
        .subscriber_builder()
        .create()
        .map_err(io("scene", "create subscriber"))?;
    // The message of `hello` names the participant and its version (recorded in the results).
    link.hello("membrane-proc", env!("CARGO_PKG_VERSION"))?;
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
            ParticipantError::Unhealthy { step, .. }
            | ParticipantError::Velocities { step, .. } => *step,
            _ => 0,
        };
        link.report_failure(step, &e.to_string());
    }
    result
}

/// The membrane's state between steps.
struct Capsules {
    set: CapsuleSet,
    /// X(t − 1): positions before the last advection (health check of the step size).
    previous: Vec<Vector3<f64>>,
    /// u(t − 1): the last velocities received (zero before the first step).
    velocities: Vec<Vector3<f64>>,
    health: Vec<Result<CapsuleHealth, HealthProblem>>,
    limits: HealthLimits,
    step: u64,
    /// Original index (0 … N₀ − 1) of each capsule present, in array order.
    ids: Vec<u32>,
    /// N₀.
    initial: usize,
    /// z_out: capsules whose centroid reaches it are removed (None: periodic outlet).
    outlet_z: Option<f64>,
    /// Keep flags of the last removal check (reused).
    keep: Vec<bool>,
}

impl Capsules {
    /// Removes the capsules whose centroid (mean of the node positions) has reached z_out;
    /// returns how many were removed.
    fn remove_escaped(&mut self) -> usize {
        let Some(z_out) = self.outlet_z else {
            return 0;
        };
        let npc = self.set.nodes_per_capsule;
        self.keep.clear();
        self.keep.extend(
            self.set
                .positions
                .chunks(npc)
                .map(|x| x.iter().map(|p| p.z).sum::<f64>() / npc as f64 >= z_out)
                .map(|gone| !gone),
        );
        if self.keep.iter().all(|&k| k) {
            return 0;
        }
        let keep = &self.keep;
        let removed = self.set.retain_capsules(keep);
        compact_chunks(&mut self.previous, npc, keep);
        compact_chunks(&mut self.velocities, npc, keep);
        compact_chunks(&mut self.health, 1, keep);
        compact_chunks(&mut self.ids, 1, keep);
        removed
    }
}

/// Figures gathered over one advance.
#[derive(Debug, Clone, Copy)]
struct Figures {
    compute: f64,
    wait: f64,
    min_gap: f64,
    max_displacement: f64,
}

impl Default for Figures {
    fn default() -> Self {
        Figures {
            compute: 0.0,
            wait: 0.0,
            min_gap: f64::INFINITY,
            max_displacement: 0.0,
        }
    }
}

enum Interrupt {
    Stop,
}

struct Exchange<S: iceoryx2::service::Service> {
    /// The capsules present (published at the start and after every removal).
    roster: Publisher<S, [u32], RosterHeader>,
    nodes: Publisher<S, [Vec3], NodeHeader>,
    velocities: Subscriber<S, [Vec3], NodeHeader>,
    wake_fluid: Notifier<S>,
    _services: ExchangeServices<S>,
}

fn serve<S: iceoryx2::service::Service>(
    opts: &ParticipantOptions,
    node: &Node<S>,
    services: &MembraneServices<S>,
    link: &Link<S>,
    scene_text: &str,
) -> Result<(), ParticipantError> {
    let scene = parse_scene(scene_text, "scene from the coordinator", "scene", &[])
        .map_err(|e| ParticipantError::Scene(e.to_string()))?;
    let set = CapsuleSet::from_scene(&scene, opts.threads)?;
    let npc = set.nodes_per_capsule;
    let count = set.count();
    let total = set.positions.len();
    let exchange_services = ExchangeServices::<S>::new(node, opts.run_id, Side::Open)?;
    let exchange = Exchange {
        roster: services
            .roster
            .publisher_builder()
            .initial_max_slice_len(count.max(1))
            .create()
            .map_err(io("membrane/roster", "create publisher"))?,
        nodes: exchange_services
            .nodes
            .publisher_builder()
            .initial_max_slice_len(2 * total)
            .max_loaned_samples(1)
            .create()
            .map_err(io("exchange/nodes", "create publisher"))?,
        velocities: exchange_services
            .velocities
            .subscriber_builder()
            .create()
            .map_err(io("exchange/velocities", "create subscriber"))?,
        wake_fluid: exchange_services
            .fluid_wake
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_MESSAGE))
            .create()
            .map_err(io("fluid/wake", "create notifier"))?,
        _services: exchange_services,
    };
    let snapshots = services
        .capsules
        .publisher_builder()
        .initial_max_slice_len(2 * total)
        .max_loaned_samples(1)
        .create()
        .map_err(io("membrane/capsules", "create publisher"))?;
    // The topology, once (history 1: the coordinator or an observer may subscribe late).
    let topology = services
        .topology
        .publisher_builder()
        .initial_max_slice_len(3 * set.reference.triangles.len())
        .create()
        .map_err(io("membrane/topology", "create publisher"))?;
    let triangles = &set.reference.triangles;
    let mut sample = topology
        .loan_slice_uninit(3 * triangles.len())
        .map_err(io("membrane/topology", "loan"))?;
    *sample.user_header_mut() = TopologyHeader {
        header: Header::new(MessageKind::Topology, opts.run_id, 0),
        nodes_per_capsule: npc as u32,
        triangles: triangles.len() as u32,
        capsules: count as u32,
        reserved: 0,
        reference_volume: set.reference.volume,
        reference_area: set.reference.total_area,
    };
    sample
        .write_from_fn(|i| triangles[i / 3][i % 3])
        .send()
        .map_err(io("membrane/topology", "send"))?;

    let threads = set.threads() as u32;
    let mut caps = Capsules {
        previous: set.positions.clone(),
        velocities: vec![Vector3::zeros(); total],
        health: (0..count)
            .map(|_| {
                Err(HealthProblem::Inconsistent {
                    capsule: 0,
                    what: "not checked yet".into(),
                })
            })
            .collect(),
        limits: HealthLimits::default(),
        set,
        step: 0,
        ids: (0..count as u32).collect(),
        initial: count,
        outlet_z: Derived::of(&scene).outlet_z,
        keep: Vec::with_capacity(count),
    };
    check_all(&mut caps)?;
    publish_roster(&exchange.roster, &caps, opts.run_id)?;
    link.send(ParticipantState::Ready, |s| {
        s.capsules = count as u32;
        s.nodes_per_capsule = npc as u32;
        s.threads = threads;
    })?;
    tracing::info!(capsules = count, nodes = total, threads, "membrane ready");

    loop {
        link.wait(Duration::from_millis(500))?;
        while let Some(cmd) = link.command()? {
            if cmd.action == Action::Stop as u32 {
                link.send(ParticipantState::Stopped, |s| s.header.step = caps.step)?;
                return Ok(());
            }
            let figures = if cmd.action == Action::Checkpoint as u32
                || cmd.action == Action::Restore as u32
            {
                checkpoint_or_restore(&cmd, &scene, scene_text, &mut caps)?;
                if cmd.action == Action::Restore as u32 {
                    publish_roster(&exchange.roster, &caps, opts.run_id)?;
                }
                Figures::default()
            } else if cmd.action == Action::Advance as u32 {
                match advance(link, &exchange, &mut caps, &cmd, opts.run_id)? {
                    Ok(f) => f,
                    Err(Interrupt::Stop) => {
                        link.send(ParticipantState::Stopped, |s| s.header.step = caps.step)?;
                        return Ok(());
                    }
                }
            } else {
                return Err(ParticipantError::Coordinator(format!(
                    "unknown command action {}",
                    cmd.action
                )));
            };
            let count = caps.set.count();
            let total = caps.set.positions.len();
            if cmd.flags & FLAG_SEND_CAPSULES != 0 {
                let mut sample = snapshots
                    .loan_slice_uninit(2 * total)
                    .map_err(io("membrane/capsules", "loan"))?;
                *sample.user_header_mut() = NodeHeader::new(
                    MessageKind::CapsuleSnapshot,
                    opts.run_id,
                    caps.step,
                    count as u32,
                    npc as u32,
                );
                let (x, u) = (&caps.set.positions, &caps.velocities);
                sample
                    .write_from_fn(|i| {
                        let v = if i < total { x[i] } else { u[i - total] };
                        Vec3 {
                            x: v.x,
                            y: v.y,
                            z: v.z,
                        }
                    })
                    .send()
                    .map_err(io("membrane/capsules", "send"))?;
            }
            let (mut dv, mut da) = (0.0f64, 0.0f64);
            for h in caps.health.iter().flatten() {
                dv = dv.max(h.volume_drift.abs());
                da = da.max(h.area_drift.abs());
            }
            link.send(ParticipantState::Advanced, |s| {
                s.header.step = caps.step;
                s.sequence = cmd.sequence;
                s.capsules = count as u32;
                s.nodes_per_capsule = npc as u32;
                s.threads = threads;
                s.max_volume_drift = dv;
                s.max_area_drift = da;
                s.min_gap = figures.min_gap;
                s.max_displacement = figures.max_displacement;
                s.compute_seconds = figures.compute;
                s.wait_seconds = figures.wait;
            })?;
        }
        link.alive().map_err(ParticipantError::Coordinator)?;
    }
}

/// Health checks of every capsule (parallel over capsules); the first problem fails the run.
fn check_all(caps: &mut Capsules) -> Result<f64, ParticipantError> {
    let npc = caps.set.nodes_per_capsule;
    let step = caps.step;
    let limits = caps.limits;
    let Capsules {
        set,
        previous,
        health,
        ..
    } = caps;
    let reference = &set.reference;
    let current = &set.positions;
    set.pool().install(|| {
        health
            .par_iter_mut()
            .zip(previous.par_chunks(npc).zip(current.par_chunks(npc)))
            .enumerate()
            .for_each(|(k, (h, (before, after)))| {
                *h = check_capsule(
                    k,
                    &reference.triangles,
                    reference.volume,
                    reference.total_area,
                    &reference.area,
                    before,
                    after,
                    &limits,
                );
            });
    });
    let mut max_step = 0.0f64;
    for h in health.iter() {
        match h {
            Ok(h) => max_step = max_step.max(h.max_step),
            Err(problem) => {
                return Err(ParticipantError::Unhealthy {
                    step,
                    problem: problem.clone(),
                });
            }
        }
    }
    Ok(max_step)
}

/// Saves (`Checkpoint`) or loads (`Restore`) the membrane state at `cmd.target_step` in
/// `<run.output>/checkpoint/membrane.ckpt`.
fn checkpoint_or_restore(
    cmd: &Command,
    scene: &Scene,
    scene_text: &str,
    caps: &mut Capsules,
) -> Result<(), ParticipantError> {
    let target = CheckpointTarget::of(scene, scene_text, ROLE_MEMBRANE)
        .map_err(ParticipantError::Coordinator)?;
    let (path, hash) = (&target.path, target.scene_hash);
    let fail = |e: CheckpointError| ParticipantError::Coordinator(e.to_string());
    let npc = caps.set.nodes_per_capsule;
    if cmd.action == Action::Checkpoint as u32 {
        target
            .prepare_save(cmd.target_step, caps.step, "the membrane")
            .map_err(ParticipantError::Coordinator)?;
        let state = MembraneState {
            step: caps.step,
            initial: caps.initial,
            nodes_per_capsule: npc,
            ids: caps.ids.clone(),
            positions: caps.set.positions.clone(),
            previous: caps.previous.clone(),
            velocities: caps.velocities.clone(),
            friction: caps.set.friction.as_ref().map(|f| f.springs()),
        };
        let bytes = save_membrane(&state, cmd.header.run_id, hash, path).map_err(fail)?;
        tracing::info!(step = caps.step, bytes, path = %path.display(), "membrane checkpoint written");
        return Ok(());
    }
    let (state, served) =
        load_membrane(path, Some(cmd.target_step), hash, caps.initial, npc).map_err(fail)?;
    if state.step != cmd.target_step {
        return Err(ParticipantError::Coordinator(format!(
            "{} holds step {} in its counters, the coordinator resumes at step {}",
            served.display(),
            state.step,
            cmd.target_step
        )));
    }
    if caps.ids.len() != caps.initial {
        return Err(ParticipantError::Coordinator(
            "restore asked after the run had started: restore right after `ready`".into(),
        ));
    }
    let keep: Vec<bool> = (0..caps.initial as u32)
        .map(|k| state.ids.binary_search(&k).is_ok())
        .collect();
    caps.set.retain_capsules(&keep);
    compact_chunks(&mut caps.health, 1, &keep);
    match (&mut caps.set.friction, &state.friction) {
        (Some(f), Some((keys, springs))) => f.restore_springs(keys, springs),
        (None, None) => {}
        (f, _) => {
            return Err(ParticipantError::Coordinator(format!(
                "{} {} friction springs but the scene has {} [capsules.friction]",
                served.display(),
                if state.friction.is_some() {
                    "holds"
                } else {
                    "holds no"
                },
                if f.is_some() { "a" } else { "no" }
            )));
        }
    }
    caps.set.positions.copy_from_slice(&state.positions);
    caps.previous = state.previous;
    caps.velocities = state.velocities;
    caps.ids = state.ids;
    caps.step = state.step;
    check_all(caps)?;
    tracing::info!(step = caps.step, capsules = caps.ids.len(), path = %served.display(), "membrane state restored");
    Ok(())
}

/// Publishes the capsules present (`membrane/roster`), valid from step `caps.step` on.
fn publish_roster<S: iceoryx2::service::Service>(
    roster: &Publisher<S, [u32], RosterHeader>,
    caps: &Capsules,
    run_id: u64,
) -> Result<(), ParticipantError> {
    let ids = &caps.ids;
    let mut sample = roster
        .loan_slice_uninit(ids.len())
        .map_err(io("membrane/roster", "loan"))?;
    *sample.user_header_mut() = RosterHeader {
        header: Header::new(MessageKind::Roster, run_id, caps.step),
        capsules: ids.len() as u32,
        initial_capsules: caps.initial as u32,
        removed_total: (caps.initial - ids.len()) as u32,
        reserved: 0,
    };
    sample
        .write_from_fn(|i| ids[i])
        .send()
        .map_err(io("membrane/roster", "send"))?;
    Ok(())
}

/// Advances to `cmd.target_step`, one node exchange with the fluid per step.
fn advance<S: iceoryx2::service::Service>(
    link: &Link<S>,
    ex: &Exchange<S>,
    caps: &mut Capsules,
    cmd: &Command,
    run_id: u64,
) -> Result<Result<Figures, Interrupt>, ParticipantError> {
    let mut fig = Figures::default();
    let mut beat = Instant::now();
    let npc = caps.set.nodes_per_capsule as u32;
    while caps.step < cmd.target_step {
        let step = caps.step;
        let count = caps.set.count() as u32;
        let total = caps.set.positions.len();
        let t0 = Instant::now();
        let summary = caps.set.compute_forces()?;
        let r = &summary.repulsion;
        fig.min_gap = fig
            .min_gap
            .min(r.min_pair_distance)
            .min(r.min_wall_distance);
        let mut sample = ex
            .nodes
            .loan_slice_uninit(2 * total)
            .map_err(io("exchange/nodes", "loan"))?;
        *sample.user_header_mut() =
            NodeHeader::new(MessageKind::MembraneNodes, run_id, step, count, npc);
        let (x, f) = (&caps.set.positions, &caps.set.forces);
        sample
            .write_from_fn(|i| {
                let v = if i < total { x[i] } else { f[i - total] };
                Vec3 {
                    x: v.x,
                    y: v.y,
                    z: v.z,
                }
            })
            .send()
            .map_err(io("exchange/nodes", "send"))?;
        ex.wake_fluid.notify().map_err(io("fluid/wake", "notify"))?;
        fig.compute += t0.elapsed().as_secs_f64();

        let waited = Instant::now();
        let sample = loop {
            if let Some(s) = ex
                .velocities
                .receive()
                .map_err(io("exchange/velocities", "receive"))?
            {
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
        fig.wait += waited.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let h = *sample.user_header();
        h.check(
            MessageKind::FluidVelocities,
            run_id,
            step,
            Some(count),
            count,
            npc,
            sample.payload().len(),
        )
        .map_err(|source| ParticipantError::Velocities { step, source })?;
        let u = as_triples(sample.payload());
        caps.previous.copy_from_slice(&caps.set.positions);
        for ((x, v), ui) in caps
            .set
            .positions
            .iter_mut()
            .zip(caps.velocities.iter_mut())
            .zip(u)
        {
            *v = Vector3::new(ui[0], ui[1], ui[2]);
            *x += *v;
        }
        drop(sample);
        caps.step += 1;
        let moved = check_all(caps)?;
        fig.max_displacement = fig.max_displacement.max(moved);
        let removed = caps.remove_escaped();
        if removed > 0 {
            tracing::info!(
                step = caps.step,
                removed,
                present = caps.ids.len(),
                "capsules left through the outlet"
            );
            publish_roster(&ex.roster, caps, run_id)?;
        }
        fig.compute += t1.elapsed().as_secs_f64();
    }
    Ok(Ok(fig))
}
