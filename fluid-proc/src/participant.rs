//! The fluid participant: opens the run's services, learns the scene, and advances the solver
//! on the coordinator's commands, reporting status and field snapshots. Generic over the
//! iceoryx2 service type, so the same loop runs as a process (`ipc::Service`) or as a thread of
//! the coordinator (`local::Service`).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use protocol::messages::{
    Action, Command, FIELD_COMPONENTS, FLAG_SEND_FIELDS, FieldHeader, FluidStatus, Header,
    MessageKind, ParticipantState, encode_message,
};
use protocol::scene::parse_scene;
use protocol::services::{EVENT_MESSAGE, FluidServices, ServiceError, Side, make_node};

use crate::solver::FluidSolver;

/// How the participant is run.
#[derive(Debug, Clone)]
pub struct ParticipantOptions {
    /// Run id to join.
    pub run_id: u64,
    /// Compute threads (0 = all cores).
    pub threads: usize,
    /// Exit when this process (the coordinator) is gone.
    pub coordinator_pid: Option<u32>,
    /// Give up if no scene arrives within this time.
    pub startup_timeout: Duration,
    /// Set by an in-process coordinator to stop the participant.
    pub cancel: Option<Arc<AtomicBool>>,
}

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
    /// The scene could not be used.
    #[error("scene from the coordinator: {0}")]
    Scene(String),
    /// The solver failed (set-up or instability).
    #[error(transparent)]
    Fluid(#[from] crate::solver::FluidError),
    /// The coordinator is gone or silent.
    #[error("{0}")]
    Coordinator(String),
}

fn io<E: std::fmt::Debug>(
    service: &'static str,
    action: &'static str,
) -> impl Fn(E) -> ParticipantError {
    move |e| {
        ParticipantError::Service(ServiceError::Iceoryx {
            service: service.to_owned(),
            action,
            detail: format!("{e:?}"),
        })
    }
}

struct Link<S: iceoryx2::service::Service> {
    run_id: u64,
    status: Publisher<S, FluidStatus, ()>,
    notifier: Notifier<S>,
    listener: Listener<S>,
}

impl<S: iceoryx2::service::Service> Link<S> {
    fn send(
        &self,
        state: ParticipantState,
        fill: impl FnOnce(&mut FluidStatus),
    ) -> Result<(), ParticipantError> {
        let mut s = FluidStatus {
            state: state as u32,
            ..FluidStatus::default()
        };
        fill(&mut s);
        let step = s.header.step;
        s.header = Header::new(MessageKind::FluidStatus, self.run_id, step);
        self.status
            .send_copy(s)
            .map_err(io("fluid/status", "send"))?;
        self.notifier
            .notify()
            .map_err(io("coordinator/wake", "notify"))?;
        Ok(())
    }

    /// Blocks until woken or `timeout` passes.
    fn wait(&self, timeout: Duration) -> Result<(), ParticipantError> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .map_err(io("fluid/wake", "wait"))?;
        Ok(())
    }
}

fn coordinator_alive(opts: &ParticipantOptions) -> Result<(), ParticipantError> {
    if let Some(c) = &opts.cancel
        && c.load(Ordering::Relaxed)
    {
        return Err(ParticipantError::Coordinator(
            "cancelled by the coordinator".into(),
        ));
    }
    if let Some(pid) = opts.coordinator_pid
        && !std::path::Path::new(&format!("/proc/{pid}")).exists()
    {
        return Err(ParticipantError::Coordinator(format!(
            "the coordinator (pid {pid}) is gone"
        )));
    }
    Ok(())
}

/// Runs the fluid participant until the coordinator says stop (Ok) or something fails (Err,
/// after a `Failed` status has been sent where possible).
pub fn run_participant<S: iceoryx2::service::Service>(
    opts: &ParticipantOptions,
) -> Result<(), ParticipantError> {
    let node = make_node::<S>(&format!("clogsim-fluid-{:016x}", opts.run_id))?;
    let services = FluidServices::<S>::new(&node, opts.run_id, Side::Open)?;
    let link = Link {
        run_id: opts.run_id,
        status: services
            .status
            .publisher_builder()
            .create()
            .map_err(io("fluid/status", "create publisher"))?,
        notifier: services
            .coordinator_wake
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_MESSAGE))
            .create()
            .map_err(io("coordinator/wake", "create notifier"))?,
        listener: services
            .fluid_wake
            .listener_builder()
            .create()
            .map_err(io("fluid/wake", "create listener"))?,
    };
    let scene_sub = services
        .scene
        .subscriber_builder()
        .create()
        .map_err(io("scene", "create subscriber"))?;
    let commands = services
        .command
        .subscriber_builder()
        .create()
        .map_err(io("fluid/command", "create subscriber"))?;
    link.send(ParticipantState::Hello, |_| {})?;

    // Handshake: the scene.
    let started = Instant::now();
    let scene_text = loop {
        link.wait(Duration::from_millis(200))?;
        if let Some(sample) = scene_sub.receive().map_err(io("scene", "receive"))? {
            sample
                .user_header()
                .check(MessageKind::Scene, opts.run_id)
                .map_err(|source| ParticipantError::Header {
                    what: "scene",
                    source,
                })?;
            break String::from_utf8_lossy(sample.payload()).into_owned();
        }
        coordinator_alive(opts)?;
        if started.elapsed() > opts.startup_timeout {
            return Err(ParticipantError::Coordinator(format!(
                "no scene received within {:.0} s",
                opts.startup_timeout.as_secs_f64()
            )));
        }
    };
    let result = serve(opts, &services, &link, &commands, &scene_text);
    if let Err(e) = &result {
        // Best effort: tell the coordinator why before exiting.
        let text = e.to_string();
        let _ = link.send(ParticipantState::Failed, |s| {
            s.message = encode_message(&text)
        });
    }
    result
}

fn serve<S: iceoryx2::service::Service>(
    opts: &ParticipantOptions,
    services: &FluidServices<S>,
    link: &Link<S>,
    commands: &iceoryx2::port::subscriber::Subscriber<S, Command, ()>,
    scene_text: &str,
) -> Result<(), ParticipantError> {
    let scene = parse_scene(scene_text, "scene from the coordinator", "scene", &[])
        .map_err(|e| ParticipantError::Scene(e.to_string()))?;
    let mut solver = FluidSolver::from_scene(&scene, opts.threads)?;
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
    tracing::info!(nodes = lattice.len(), fluid_nodes, threads, simd = ?solver.simd(), "fluid ready");

    // Measured steps per second, for batch sizes.
    let mut rate: f64 = 1.0;
    loop {
        link.wait(Duration::from_millis(500))?;
        while let Some(sample) = commands.receive().map_err(io("fluid/command", "receive"))? {
            let cmd = *sample.payload();
            drop(sample);
            cmd.header
                .check(MessageKind::Command, opts.run_id)
                .map_err(|source| ParticipantError::Header {
                    what: "command",
                    source,
                })?;
            if cmd.action == Action::Stop as u32 {
                link.send(ParticipantState::Stopped, |s| s.header.step = solver.step())?;
                return Ok(());
            }
            if cmd.action != Action::Advance as u32 {
                return Err(ParticipantError::Coordinator(format!(
                    "unknown command action {}",
                    cmd.action
                )));
            }
            let t0 = Instant::now();
            let mut beat = Instant::now();
            while solver.step() < cmd.target_step {
                // Batches of about a quarter second, so that heartbeats flow while the pool
                // runs whole batches without handing it a job per step.
                let batch = (rate * 0.25).clamp(1.0, 1e9) as u64;
                let batch = batch.min(cmd.target_step - solver.step());
                let tb = Instant::now();
                solver.advance_by(batch);
                rate = batch as f64 / tb.elapsed().as_secs_f64().max(1e-9);
                if beat.elapsed() > Duration::from_millis(500) {
                    beat = Instant::now();
                    let step = solver.step();
                    link.send(ParticipantState::Running, |s| {
                        s.header.step = step;
                        s.sequence = cmd.sequence;
                    })?;
                    coordinator_alive(opts)?;
                }
            }
            let compute_seconds = t0.elapsed().as_secs_f64();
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
                s.compute_seconds = compute_seconds;
            })?;
        }
        coordinator_alive(opts)?;
    }
}
