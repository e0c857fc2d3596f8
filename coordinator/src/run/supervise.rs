//! Supervising the participants of a run: creating the services, starting the participants,
//! handing over to [`drive`], and on failure stopping whatever still runs; the `hello` check.

use std::time::Duration;

use protocol::hello::Hello;
use protocol::messages::{Action, FluidStatus, MESSAGE_LEN, MembraneStatus, decode_message};
use protocol::observables::{ClogCode, RunPhase};
use protocol::scene::Scene;
use protocol::services::make_node;

use crate::clog::ClogWatch;
use crate::output::ResultsFile;

use super::bookkeeping::Bookkeeping;
use super::drive::drive;
use super::fluid_link::FluidLink;
use super::membrane_link::MembraneLink;
use super::observables_port::ObservablesPort;
use super::participant::{Participant, wait_all};
use super::participant_set::ParticipantSet;
use super::peer::Peer;
use super::{Role, RunError, RunOptions, RunSummary};

pub(super) type FluidParticipant<S> = Participant<S, FluidStatus>;
pub(super) type MembraneParticipant<S> = Participant<S, MembraneStatus>;

/// Waits for the expected status of the fluid and (if any) the membrane.
pub(super) fn wait_both<S: iceoryx2::service::Service>(
    fluid: &mut FluidParticipant<S>,
    membrane: &mut Option<MembraneParticipant<S>>,
    wake: &iceoryx2::port::listener::Listener<S>,
    limit: Duration,
    tick: &dyn Fn(),
    on_heartbeat: impl FnMut(u64),
) -> Result<(), RunError> {
    match membrane {
        Some(m) => wait_all(&mut [fluid, m], wake, limit, tick, on_heartbeat),
        None => wait_all(&mut [fluid], wake, limit, tick, on_heartbeat),
    }
}

/// After a failure: asks every participant still running to stop, waits a little for it to go,
/// and kills what is left, so that no process outlives the run.
pub(super) fn shut_down<S: iceoryx2::service::Service>(
    fluid: &mut FluidParticipant<S>,
    membrane: &mut Option<MembraneParticipant<S>>,
) {
    let _ = fluid.send(Action::Stop, 0, 0);
    if let Some(m) = membrane.as_mut() {
        let _ = m.send(Action::Stop, 0, 0);
    }
    finish_both(fluid, membrane, Duration::from_secs(5));
}

/// Gives the fluid's process, then the membrane's, up to `grace` to exit (then kills it), and
/// logs how each ended.
pub(super) fn finish_both<S: iceoryx2::service::Service>(
    fluid: &mut FluidParticipant<S>,
    membrane: &mut Option<MembraneParticipant<S>>,
    grace: Duration,
) {
    let how = fluid.peer.finish(grace);
    tracing::info!("{} {how}", fluid.peer.name());
    if let Some(m) = membrane.as_mut() {
        let how = m.peer.finish(grace);
        tracing::info!("{} {how}", m.peer.name());
    }
}

pub(super) fn supervise<S: iceoryx2::service::Service>(
    scene: &Scene,
    opts: &RunOptions,
    run_id: u64,
    toml: &str,
    results: &mut ResultsFile,
    resume: Option<&Bookkeeping>,
    launch: impl Fn(Role) -> Result<Peer, RunError>,
) -> Result<RunSummary, RunError> {
    let node = make_node::<S>(&format!("clogsim-{run_id:016x}"))?;
    // Stale services of crashed runs on this machine are cleaned up before creating ours.
    node.try_cleanup_dead_nodes();
    let (mut link, fluid_ports) = FluidLink::<S>::create(&node, run_id, toml.len())?;
    let membrane_link = match scene.capsules {
        Some(_) => Some(MembraneLink::<S>::create(&node, run_id)?),
        None => None,
    };
    // The clog criterion (scenes with capsules and a constriction), restored for a resumed run
    // before the observables are created: they name the clock it keeps.
    let mut watch = ClogWatch::for_scene(scene);
    if let (Some(w), Some(b)) = (watch.as_mut(), resume)
        && let Some(saved) = &b.watch
    {
        if let Some(asked) = w.restore_progress(saved) {
            tracing::warn!(
                "the scene asks for the {} clock of the clog criterion, but this run was started on the {} clock (docs/CLOGGING.md, \"The clock\"): it keeps the {} clock to its end; `clogsim decide {} --clock {}` replays its records on the other one",
                asked.name(),
                w.clock().name(),
                w.clock().name(),
                opts.out_dir.display(),
                asked.name()
            );
        }
    }
    let mut observables = ObservablesPort::<S>::create(
        &node,
        run_id,
        &scene.name,
        scene.capsules.as_ref().map_or(0, |c| c.count),
        scene.run.steps,
        scene.run.observables_every(),
        watch.as_ref().map(ClogWatch::clock),
    )?;
    if scene.capsules.is_some() {
        observables.header.clog = ClogCode::Undecided as u32;
    }
    observables.publish(resume.map_or(0, |b| b.step), RunPhase::Starting)?;
    let fluid_peer = launch(Role::Fluid)?;
    tracing::info!(
        run_id = format!("{run_id:016x}"),
        pid = fluid_peer.pid(),
        "started {}",
        fluid_peer.name()
    );
    let mut fluid = Participant::new(
        fluid_peer,
        fluid_ports.status,
        fluid_ports.command,
        fluid_ports.wake,
        run_id,
    );
    let (mut membrane_link, mut membrane) = match membrane_link {
        Some((l, ports)) => {
            let peer = match launch(Role::Membrane) {
                Ok(p) => p,
                Err(e) => {
                    shut_down(&mut fluid, &mut None);
                    return Err(e);
                }
            };
            tracing::info!(pid = peer.pid(), "started {}", peer.name());
            let m = Participant::new(peer, ports.status, ports.command, ports.wake, run_id);
            (Some(l), Some(m))
        }
        None => (None, None),
    };
    let outcome = drive(
        scene,
        opts,
        toml,
        resume,
        results,
        ParticipantSet {
            fluid: &mut fluid,
            membrane: &mut membrane,
            link: &mut link,
            obs: &mut observables,
        },
        &mut membrane_link,
        watch,
    );
    match outcome {
        Ok(summary) => {
            let phase = if summary.interrupted {
                RunPhase::Interrupted
            } else {
                RunPhase::Finished
            };
            observables.publish(summary.steps, phase)?;
            node.try_cleanup_dead_nodes();
            Ok(summary)
        }
        Err(e) => {
            let step = observables.header.header.step;
            if let Err(o) = observables.publish(step, RunPhase::Failed) {
                tracing::warn!("could not publish the failure to observers: {o}");
            }
            shut_down(&mut fluid, &mut membrane);
            node.try_cleanup_dead_nodes();
            Err(e)
        }
    }
}

/// Checks a participant's `hello` (docs/PROTOCOL.md "Handshake": name, version, iceoryx2
/// exactly ours); learns the pid of one started by hand. Returns `<name> <version>` for the
/// records.
pub(super) fn accept_hello(
    peer: &mut Peer,
    message: Option<[u8; MESSAGE_LEN]>,
) -> Result<String, RunError> {
    let text = message.map_or_else(String::new, |m| decode_message(&m));
    let refused = |detail: String| RunError::Refused {
        peer: peer.name().to_owned(),
        detail,
    };
    let hello = Hello::parse(&text).map_err(|e| refused(e.to_string()))?;
    hello.check_iceoryx2().map_err(|e| refused(e.to_string()))?;
    if let Some(pid) = hello.pid {
        peer.set_attached_pid(pid);
    }
    if peer.is_attached() {
        tracing::info!(pid = hello.pid, "attached {}", hello.label());
    }
    Ok(hello.label())
}
