//! `clogsim run`: starts the participants a scene needs, hands them the scene, grants steps,
//! gathers status and fields into the output, and supervises them.
//!
//! Step sequence with the fluid participant (see docs/PROTOCOL.md):
//! hello → scene → ready → (advance to step n → [fields] → advanced)* → stop → stopped.

mod capsule_recorder;
mod fluid_link;
mod membrane_link;
mod participant;
pub mod peer;
mod progress;
mod status_port;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use protocol::messages::{
    Action, FLAG_SEND_CAPSULES, FLAG_SEND_FIELDS, FluidStatus, HeaderError, MembraneStatus,
    PROTOCOL_VERSION, ParticipantState,
};
use protocol::scene::{Derived, Scene, scene_to_toml};
use protocol::services::{ServiceError, make_node};

use crate::output::{OutputError, ResultsFile, StatusRecord};
use capsule_recorder::CapsuleRecorder;
use fluid_link::FluidLink;
use membrane_link::MembraneLink;
use participant::{Participant, wait_all};
use peer::{Peer, find_executable};
use progress::Progress;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// iceoryx2 services or ports.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// Writing output.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// A participant could not be started.
    #[error("cannot start {peer}: {detail}")]
    Launch {
        /// Participant.
        peer: String,
        /// Why.
        detail: String,
    },
    /// A participant died.
    #[error("{peer} (pid {pid}) died near step {step}: {how}")]
    PeerDied {
        /// Participant.
        peer: String,
        /// Its pid.
        pid: u32,
        /// Last step it reported.
        step: u64,
        /// How it ended.
        how: String,
    },
    /// A participant stopped answering.
    #[error(
        "{peer} (pid {pid}) stopped answering: nothing heard for {seconds:.0} s after step {step}; it was killed"
    )]
    PeerSilent {
        /// Participant.
        peer: String,
        /// Its pid.
        pid: u32,
        /// Silence allowed.
        seconds: f64,
        /// Last step it reported.
        step: u64,
    },
    /// A participant reported a failure.
    #[error("{peer} failed at step {step}: {message}")]
    PeerFailed {
        /// Participant.
        peer: String,
        /// Step of the failure.
        step: u64,
        /// Its message.
        message: String,
    },
    /// A message failed its header check.
    #[error("bad message from {peer}: {source}")]
    Protocol {
        /// Participant.
        peer: String,
        /// Mismatch.
        source: HeaderError,
    },
    /// An expected message did not come.
    #[error("missing {what}")]
    Missing {
        /// What was missing.
        what: String,
    },
}

/// How to run a scene.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output directory (created).
    pub out_dir: PathBuf,
    /// Run the participants as threads of this process (iceoryx2 local services).
    pub in_process: bool,
    /// Fluid compute threads (0 = all cores).
    pub threads: usize,
    /// No progress bar.
    pub quiet: bool,
}

/// What a finished run reports.
#[derive(Debug, Clone)]
pub struct RunSummary {
    /// Run id.
    pub run_id: u64,
    /// Steps done.
    pub steps: u64,
    /// Wall time of the run (after start-up) in seconds.
    pub wall_seconds: f64,
    /// Seconds the fluid spent stepping (LBM and IBM, not waiting).
    pub compute_seconds: f64,
    /// Where the time went (seconds summed over the run).
    pub split: TimeSplit,
    /// Fluid nodes.
    pub fluid_nodes: u64,
    /// Last status.
    pub last: StatusRecord,
    /// Why the run ended.
    pub reason: String,
    /// results.h5.
    pub results: PathBuf,
}

/// Where the time of a run went, in seconds summed over all steps, as the participants measured
/// it. Fluid compute = LBM + IBM; the rest of the wall time is exchange, waiting and output.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TimeSplit {
    /// Fluid: stream–collide (compute minus IBM).
    pub lbm: f64,
    /// Fluid: IBM weights, spreading, interpolation, clearing the force field.
    pub ibm: f64,
    /// Fluid: waiting for membrane nodes.
    pub fluid_wait: f64,
    /// Membrane: forces, advection, health checks, publishing.
    pub membrane: f64,
    /// Membrane: waiting for fluid velocities.
    pub membrane_wait: f64,
}

impl TimeSplit {
    /// One line, milliseconds per step.
    pub fn per_step(&self, steps: u64, wall: f64) -> String {
        let k = 1e3 / steps.max(1) as f64;
        let accounted = self.lbm + self.ibm + self.membrane;
        format!(
            "{:.3} ms/step wall: fluid LBM {:.3}, IBM {:.3}, membrane {:.3}, exchange + coordination {:.3} (fluid waited {:.3}, membrane waited {:.3})",
            wall * k,
            self.lbm * k,
            self.ibm * k,
            self.membrane * k,
            (wall - accounted).max(0.0) * k,
            self.fluid_wait * k,
            self.membrane_wait * k
        )
    }
}

/// A fresh run id: 64 bits mixed from the clock, the pid and a counter.
pub fn new_run_id() -> u64 {
    use std::sync::atomic::{AtomicU64, Ordering};
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0);
    let mut z = nanos
        ^ ((std::process::id() as u64) << 32)
        ^ COUNTER
            .fetch_add(1, Ordering::Relaxed)
            .wrapping_mul(0x9E37_79B9_7F4A_7C15);
    // splitmix64 finaliser
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Which participant a launcher starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// The lattice Boltzmann fluid.
    Fluid,
    /// The capsule membranes.
    Membrane,
}

impl Role {
    fn executable(self) -> (&'static str, &'static str) {
        match self {
            Role::Fluid => ("fluid-proc", "CLOGSIM_FLUID_PROC"),
            Role::Membrane => ("membrane-proc", "CLOGSIM_MEMBRANE_PROC"),
        }
    }
}

/// Runs a validated scene: the fluid alone, or (with `[capsules]`) the fluid and the membrane
/// in lockstep.
pub fn run_scene(scene: &Scene, opts: &RunOptions) -> Result<RunSummary, RunError> {
    let run_id = new_run_id();
    let threads = opts.threads;
    if opts.in_process {
        run_with::<local::Service>(scene, opts, run_id, move |role| {
            let startup_timeout = Duration::from_secs(60);
            Ok(match role {
                Role::Fluid => Peer::thread("fluid (in-process)", move |cancel| {
                    let o = fluid_proc::participant::ParticipantOptions {
                        run_id,
                        threads,
                        coordinator_pid: None,
                        startup_timeout,
                        cancel: Some(cancel),
                    };
                    fluid_proc::participant::run_participant::<local::Service>(&o)
                        .map_err(|e| e.to_string())
                }),
                Role::Membrane => Peer::thread("membrane (in-process)", move |cancel| {
                    let o = membrane_proc::participant::ParticipantOptions {
                        run_id,
                        threads,
                        coordinator_pid: None,
                        startup_timeout,
                        cancel: Some(cancel),
                    };
                    membrane_proc::participant::run_participant::<local::Service>(&o)
                        .map_err(|e| e.to_string())
                }),
            })
        })
    } else {
        let args = vec![
            "--run-id".to_owned(),
            format!("{run_id:016x}"),
            "--threads".to_owned(),
            threads.to_string(),
            "--coordinator-pid".to_owned(),
            std::process::id().to_string(),
        ];
        run_with::<ipc::Service>(scene, opts, run_id, move |role| {
            let (name, env) = role.executable();
            let exe = find_executable(name, env).map_err(|detail| RunError::Launch {
                peer: name.into(),
                detail,
            })?;
            Peer::spawn(name, &exe, &args).map_err(|e| RunError::Launch {
                peer: name.into(),
                detail: format!("{}: {e}", exe.display()),
            })
        })
    }
}

fn run_with<S: iceoryx2::service::Service>(
    scene: &Scene,
    opts: &RunOptions,
    run_id: u64,
    launch: impl Fn(Role) -> Result<Peer, RunError>,
) -> Result<RunSummary, RunError> {
    let toml = scene_to_toml(scene);
    std::fs::create_dir_all(&opts.out_dir).map_err(|source| OutputError::Io {
        path: opts.out_dir.clone(),
        what: "creating the output directory".into(),
        source,
    })?;
    let derived = Derived::of(scene);
    let mut results = ResultsFile::create(
        &opts.out_dir,
        &toml,
        &[
            ("run_id", format!("{run_id:016x}")),
            ("run_state", "running".into()),
            (
                "mode",
                if opts.in_process {
                    "in-process".into()
                } else {
                    "processes".into()
                },
            ),
            ("derived", derived.to_string()),
        ],
    )?;
    let outcome = supervise::<S>(scene, opts, run_id, &toml, &mut results, launch);
    let state = match &outcome {
        Ok(s) => format!("completed: {}", s.reason),
        Err(e) => format!("failed: {e}"),
    };
    // Keep the first error; the state attribute is best effort once something failed.
    if let Err(e) = results.set_attribute("run_state", &state) {
        if outcome.is_ok() {
            return Err(e.into());
        }
        tracing::error!("could not record the run state: {e}");
    }
    outcome
}

type FluidParticipant<S> = Participant<S, FluidStatus>;
type MembraneParticipant<S> = Participant<S, MembraneStatus>;

/// Waits for the expected status of the fluid and (if any) the membrane.
fn wait_both<S: iceoryx2::service::Service>(
    fluid: &mut FluidParticipant<S>,
    membrane: &mut Option<MembraneParticipant<S>>,
    wake: &iceoryx2::port::listener::Listener<S>,
    limit: Duration,
    on_heartbeat: impl FnMut(u64),
) -> Result<(), RunError> {
    match membrane {
        Some(m) => wait_all(&mut [fluid, m], wake, limit, on_heartbeat),
        None => wait_all(&mut [fluid], wake, limit, on_heartbeat),
    }
}

/// After a failure: asks every participant still running to stop, waits a little for it to go,
/// and kills what is left, so that no process outlives the run.
fn shut_down<S: iceoryx2::service::Service>(
    fluid: &mut FluidParticipant<S>,
    membrane: &mut Option<MembraneParticipant<S>>,
) {
    let _ = fluid.send(Action::Stop, 0, 0);
    if let Some(m) = membrane.as_mut() {
        let _ = m.send(Action::Stop, 0, 0);
    }
    let grace = Duration::from_secs(5);
    let how = fluid.peer.finish(grace);
    tracing::info!("{} {how}", fluid.peer.name());
    if let Some(m) = membrane.as_mut() {
        let how = m.peer.finish(grace);
        tracing::info!("{} {how}", m.peer.name());
    }
}

fn supervise<S: iceoryx2::service::Service>(
    scene: &Scene,
    opts: &RunOptions,
    run_id: u64,
    toml: &str,
    results: &mut ResultsFile,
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
        results,
        &mut link,
        &mut fluid,
        &mut membrane_link,
        &mut membrane,
    );
    match outcome {
        Ok(summary) => {
            node.try_cleanup_dead_nodes();
            Ok(summary)
        }
        Err(e) => {
            shut_down(&mut fluid, &mut membrane);
            node.try_cleanup_dead_nodes();
            Err(e)
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn drive<S: iceoryx2::service::Service>(
    scene: &Scene,
    opts: &RunOptions,
    toml: &str,
    results: &mut ResultsFile,
    link: &mut FluidLink<S>,
    fluid: &mut FluidParticipant<S>,
    membrane_link: &mut Option<MembraneLink<S>>,
    membrane: &mut Option<MembraneParticipant<S>>,
) -> Result<RunSummary, RunError> {
    let run_id = link.run_id();
    let stall = Duration::from_secs_f64(scene.run.stall_timeout_s);
    let startup = Duration::from_secs_f64(scene.run.stall_timeout_s.max(30.0));
    fluid.expect(ParticipantState::Hello, None);
    if let Some(m) = membrane.as_mut() {
        m.expect(ParticipantState::Hello, None);
    }
    wait_both(fluid, membrane, &link.wake_me, startup, |_| {})?;
    link.send_scene(toml)?;
    fluid.expect(ParticipantState::Ready, None);
    fluid.wake()?;
    if let Some(m) = membrane.as_mut() {
        m.expect(ParticipantState::Ready, None);
        m.wake()?;
    }
    wait_both(fluid, membrane, &link.wake_me, startup, |_| {})?;
    let fluid_nodes = fluid.got.map_or(0, |s| s.fluid_nodes);
    let mut capsules = match membrane_link.as_mut() {
        Some(l) => Some(CapsuleRecorder::new(l.take_topology()?, scene, results)?),
        None => None,
    };

    let run = &scene.run;
    let total = run.steps;
    let mut progress = Progress::new(total, opts.quiet);
    let started = Instant::now();
    let mut step = 0u64;
    let mut compute_seconds = 0.0;
    let mut split = TimeSplit::default();
    let mut previous: Option<StatusRecord> = None;
    let mut fields_at: Option<u64> = None;
    let mut last: StatusRecord;
    let reason;
    if let (Some(c), Some(l)) = (capsules.as_mut(), membrane_link.as_mut()) {
        // The initial shapes: ask for a snapshot of step 0 (an advance to the current step).
        membrane
            .as_mut()
            .ok_or_else(|| RunError::Missing {
                what: "the membrane participant".into(),
            })?
            .send(Action::Advance, 0, FLAG_SEND_CAPSULES)?;
        fluid.send(Action::Advance, 0, 0)?;
        wait_both(fluid, membrane, &link.wake_me, stall, |_| {})?;
        let (n, npc) = (c.topology().capsules, c.topology().nodes_per_capsule);
        l.take_capsules(0, n, npc, |x, u| c.record(0, x, u, true))?;
    }
    loop {
        let next_status = (step / run.status_interval + 1) * run.status_interval;
        let next_field = step
            .checked_div(run.field_interval)
            .map_or(u64::MAX, |k| (k + 1) * run.field_interval);
        let next_mesh = step
            .checked_div(run.mesh_interval)
            .map_or(u64::MAX, |k| (k + 1) * run.mesh_interval);
        let target = next_status.min(next_field).min(next_mesh).min(total);
        let periodic_fields = run.field_interval > 0 && target % run.field_interval == 0;
        let want_fields = periodic_fields || (target == total && run.final_fields);
        let want_mesh =
            (run.mesh_interval > 0 && target % run.mesh_interval == 0) || target == total;
        fluid.send(
            Action::Advance,
            target,
            if want_fields { FLAG_SEND_FIELDS } else { 0 },
        )?;
        if let Some(m) = membrane.as_mut() {
            m.send(Action::Advance, target, FLAG_SEND_CAPSULES)?;
        }
        wait_both(fluid, membrane, &link.wake_me, stall, |hb| {
            progress.update(hb, || "computing".into());
        })?;
        let s = fluid.got.ok_or_else(|| RunError::Missing {
            what: "the fluid's status".into(),
        })?;
        step = s.header.step;
        compute_seconds += s.compute_seconds;
        split.lbm += s.compute_seconds - s.ibm_seconds;
        split.ibm += s.ibm_seconds;
        split.fluid_wait += s.wait_seconds;
        if want_fields {
            link.take_fields(step, |dims, values| {
                Ok(results.write_fields(step, dims, values)?)
            })?;
            fields_at = Some(step);
        }
        let mut health = String::new();
        if let (Some(c), Some(l), Some(m)) =
            (capsules.as_mut(), membrane_link.as_mut(), membrane.as_ref())
        {
            let ms = m.got.ok_or_else(|| RunError::Missing {
                what: "the membrane's status".into(),
            })?;
            if ms.header.step != step {
                return Err(RunError::Missing {
                    what: format!(
                        "lockstep: the fluid reached step {step}, the membrane step {}",
                        ms.header.step
                    ),
                });
            }
            let (n, npc) = (c.topology().capsules, c.topology().nodes_per_capsule);
            l.take_capsules(step, n, npc, |x, u| c.record(step, x, u, want_mesh))?;
            c.note_status(&ms);
            health = format!(
                "  ΔV/V₀ ≤ {:.1e}  gap ≥ {:.2}",
                ms.max_volume_drift, ms.min_gap
            );
        }
        let record = StatusRecord {
            step,
            mass: s.mass,
            max_speed: s.max_speed,
            flow_rate: s.flow_rate,
            wall_seconds: started.elapsed().as_secs_f64(),
        };
        results.append_status(&record)?;
        last = record;
        progress.update(step, || {
            format!(
                "Q = {:.4e}  max|u| = {:.3e}{health}",
                record.flow_rate, record.max_speed
            )
        });
        if step >= total {
            reason = format!("step limit {total} reached");
            break;
        }
        if let (Some(tol), Some(p)) = (run.steady_tolerance, previous)
            && record.step > p.step
            && capsules.is_none()
        {
            let change = (record.flow_rate - p.flow_rate).abs()
                / (record.flow_rate.abs().max(1e-300) * (record.step - p.step) as f64);
            if change < tol {
                reason = format!(
                    "steady: relative change of Q per step {change:.2e} < {tol:.1e} at step {step}"
                );
                if run.final_fields && fields_at != Some(step) {
                    // Zero further steps: the participant re-publishes the fields of this step.
                    fluid.send(Action::Advance, step, FLAG_SEND_FIELDS)?;
                    wait_both(fluid, &mut None, &link.wake_me, stall, |_| {})?;
                    link.take_fields(step, |dims, values| {
                        Ok(results.write_fields(step, dims, values)?)
                    })?;
                }
                break;
            }
        }
        previous = Some(record);
    }
    progress.finish();
    let wall_seconds = started.elapsed().as_secs_f64();
    fluid.send(Action::Stop, step, 0)?;
    if let Some(m) = membrane.as_mut() {
        m.send(Action::Stop, step, 0)?;
    }
    wait_both(
        fluid,
        membrane,
        &link.wake_me,
        Duration::from_secs(10),
        |_| {},
    )?;
    let grace = Duration::from_secs(10);
    let how = fluid.peer.finish(grace);
    tracing::info!("{} {how}", fluid.peer.name());
    if let Some(m) = membrane.as_mut() {
        let how = m.peer.finish(grace);
        tracing::info!("{} {how}", m.peer.name());
    }
    if let Some(c) = &capsules {
        split.membrane = c.compute_seconds;
        split.membrane_wait = c.wait_seconds;
    }
    Ok(RunSummary {
        run_id,
        steps: step,
        wall_seconds,
        compute_seconds,
        split,
        fluid_nodes,
        last,
        reason,
        results: results.path().to_path_buf(),
    })
}

/// Protocol version this coordinator speaks (for `--version` output).
pub fn protocol_version() -> u32 {
    PROTOCOL_VERSION
}

/// Default output directory of a scene: `run.output` or `out/<scene name>`.
pub fn default_out_dir(scene: &Scene) -> PathBuf {
    scene
        .run
        .output
        .as_ref()
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new("out").join(&scene.name))
}
