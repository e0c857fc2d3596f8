//! `clogsim run`: starts the participants a scene needs, hands them the scene, grants steps,
//! gathers status and fields into the output, and supervises them.
//!
//! Step sequence with the fluid participant (see docs/PROTOCOL.md):
//! hello → scene → ready → (advance to step n → [fields] → advanced)* → stop → stopped.

mod bookkeeping;
mod capsule_recorder;
mod core_sharing;
mod fluid_link;
pub mod interrupt;
mod late_clearing;
mod membrane_link;
mod observables_port;
mod participant;
pub mod peer;
mod progress;
mod status_port;
mod summary_file;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use protocol::messages::{
    Action, FLAG_SEND_CAPSULES, FLAG_SEND_FIELDS, FluidStatus, HeaderError, MESSAGE_LEN,
    MembraneStatus, PROTOCOL_VERSION, ParticipantState, decode_message,
};
use protocol::scene::{Derived, Scene, scene_to_toml};
use protocol::services::{ServiceError, make_node};

use crate::clog::ClogWatch;
use crate::output::{ClogLayout, OutputError, ResultsFile, StatusRecord};
use bookkeeping::Bookkeeping;
pub use bookkeeping::checkpoint_dir;
use capsule_recorder::CapsuleRecorder;
use fluid_link::FluidLink;
pub use late_clearing::{LateClearing, deciding_blockage_end};
use membrane_link::MembraneLink;
use observables_port::ObservablesPort;
use participant::{Participant, wait_all};
use peer::{Peer, find_executable, find_program};
use progress::Progress;
use protocol::hello::Hello;
use protocol::observables::{ClogCode, RunPhase};
pub use summary_file::{SUMMARY_NAME, write_summary};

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
    /// A participant was refused at its `hello` (another iceoryx2, a malformed hello).
    #[error("{peer} refused: {detail}")]
    Refused {
        /// Participant.
        peer: String,
        /// Why, and what was expected.
        detail: String,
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
    /// `clogsim resume` was pointed at a run directory that is not where the run was written.
    #[error(
        "{here} holds a run written at {recorded}, which is not this directory: the participants' checkpoints \
         belong to the scene text with that run.output, so the run resumes only from there — move the directory \
         back, or link it there (`ln -s {here} {recorded}`) and run `clogsim resume {recorded}`"
    )]
    Moved {
        /// `run.output` recorded in the checkpoint's scene.
        recorded: String,
        /// The directory given to `clogsim resume`.
        here: String,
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
    /// Keep running after the clog state is decided (until the step limit).
    pub run_on: bool,
    /// Participants the user starts by hand (`clogsim run --attach`) instead of clogsim.
    pub attach: Vec<Role>,
    /// How long to wait for the `hello` of a participant started by hand.
    pub attach_timeout: Duration,
}

impl Default for RunOptions {
    /// Output in `out/`, participants as processes on all cores, progress shown, stop when
    /// decided, nothing attached (10 minutes allowed to attach).
    fn default() -> Self {
        RunOptions {
            out_dir: PathBuf::from("out"),
            in_process: false,
            threads: 0,
            quiet: false,
            run_on: false,
            attach: Vec::new(),
            attach_timeout: Duration::from_secs(600),
        }
    }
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
    /// Escapees and the clog decision (scenes with capsules and a constriction).
    pub clog: Option<ClogSummary>,
    /// Name and version each participant announced in its `hello`.
    pub participants: Vec<String>,
    /// Stopped by Ctrl-C or SIGTERM after writing a checkpoint (`clogsim resume` continues).
    pub interrupted: bool,
    /// Step of the last checkpoint written, if any.
    pub checkpoint_step: Option<u64>,
    /// Membrane health over the whole run (scenes with capsules).
    pub health: Option<CapsuleHealth>,
}

/// Membrane health over a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapsuleHealth {
    /// Largest |V − V₀|/V₀ of any capsule at any step.
    pub max_volume_drift: f64,
    /// Smallest node–node or node–wall gap within the repulsion range δ₀ (Δx); `None` if no
    /// node ever came within δ₀.
    pub min_gap: Option<f64>,
}

/// Escapees and the clog state at the end of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct ClogSummary {
    /// `evacuated`, `clogged` or `undecided`.
    pub state: String,
    /// Why it was decided (or why not).
    pub reason: String,
    /// Step of the decision.
    pub decided_step: Option<u64>,
    /// T_evac (steps), if evacuated.
    pub evacuation_step: Option<u64>,
    /// N(t) at the end.
    pub escapees: usize,
    /// N.
    pub capsules: usize,
    /// Escape step per capsule (original index).
    pub escape_steps: Vec<Option<u64>>,
    /// Blockages: (start, end, length in t_c); end `None` if still blocked.
    pub blockages: Vec<(u64, Option<u64>, f64)>,
    /// τ: flow-through times of the opening over the run (on `clock`).
    pub flow_throughs: f64,
    /// The clock of τ: `free-flow` or `flow` (docs/CLOGGING.md, "The clock").
    pub clock: &'static str,
    /// Q_free: the highest flow rate of the run (volume per step), if known.
    pub peak_flow: Option<f64>,
}

/// Where the time of a run went, in seconds summed over all steps, as the participants measured
/// it. Fluid compute = LBM + IBM; the rest of the wall time is exchange, waiting and output.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize, serde::Deserialize)]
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
    /// `fluid` or `membrane` (as in `--attach` and `[participants]`).
    pub fn name(self) -> &'static str {
        match self {
            Role::Fluid => "fluid",
            Role::Membrane => "membrane",
        }
    }

    /// The scene's program for this role, if it names one.
    fn program(self, scene: &Scene) -> Option<&Vec<String>> {
        match self {
            Role::Fluid => scene.participants.fluid.as_ref(),
            Role::Membrane => scene.participants.membrane.as_ref(),
        }
    }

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
    run_scene_from(scene, opts, None)
}

/// Continues the run whose output directory is `opts.out_dir` from its last checkpoint
/// (`clogsim resume DIR`); `steps` raises (or lowers) the step limit. The participants get the
/// scene text they had; the result is bit-identical to a run that was never interrupted.
pub fn resume_run(opts: &RunOptions, steps: Option<u64>) -> Result<RunSummary, RunError> {
    let book = Bookkeeping::read(&opts.out_dir)?;
    let mut scene = protocol::scene::parse_scene(
        &book.scene,
        &checkpoint_dir(&opts.out_dir)
            .join(bookkeeping::BOOKKEEPING_NAME)
            .display()
            .to_string(),
        "scene",
        &[],
    )
    .map_err(|e| RunError::Missing {
        what: format!("a valid scene in the checkpoint: {e}"),
    })?;
    check_not_moved(&scene, &opts.out_dir)?;
    if let Some(n) = steps {
        scene.run.steps = n;
    }
    if scene.run.steps <= book.step {
        return Err(RunError::Missing {
            what: format!(
                "steps to run: the checkpoint is at step {}, the step limit is {} (raise it with --steps)",
                book.step, scene.run.steps
            ),
        });
    }
    run_scene_from(&scene, opts, Some(book))
}

/// `Err(RunError::Moved)` when the run's recorded `run.output` is not the directory `dir`
/// (compared after resolving links, so a link at the recorded path to `dir` passes).
fn check_not_moved(scene: &Scene, dir: &Path) -> Result<(), RunError> {
    let Some(recorded) = scene.run.output.as_deref() else {
        return Ok(());
    };
    let here = dir.canonicalize().unwrap_or_else(|_| dir.to_path_buf());
    let same = Path::new(recorded).canonicalize().is_ok_and(|r| r == here);
    if same {
        return Ok(());
    }
    Err(RunError::Moved {
        recorded: recorded.to_owned(),
        here: here.display().to_string(),
    })
}

fn run_scene_from(
    scene: &Scene,
    opts: &RunOptions,
    resume: Option<Bookkeeping>,
) -> Result<RunSummary, RunError> {
    let run_id = new_run_id();
    let threads = opts.threads;
    if opts.in_process && (!opts.attach.is_empty() || !scene.participants.is_builtin()) {
        return Err(RunError::Launch {
            peer: "participants".into(),
            detail: "--in-process runs the built-in participants as threads of clogsim: it cannot attach participants started by hand or run a scene's [participants] programs (drop --in-process)".into(),
        });
    }
    core_sharing::warn_if_cores_shared(threads);
    if opts.in_process {
        run_with::<local::Service>(scene, opts, run_id, resume, move |role| {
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
        run_with::<ipc::Service>(scene, opts, run_id, resume, move |role| {
            launch_process(scene, opts, role, &args)
        })
    }
}

/// Starts the process of `role`: the scene's `[participants]` program or the built-in one,
/// with the standard arguments `args` appended; for a role in `--attach`, starts nothing and
/// tells the user what to run.
fn launch_process(
    scene: &Scene,
    opts: &RunOptions,
    role: Role,
    args: &[String],
) -> Result<Peer, RunError> {
    let (builtin, env) = role.executable();
    let field = format!("participants.{}", role.name());
    let (name, exe, mut full_args) = match role.program(scene) {
        Some(command) => {
            let program = command.first().cloned().unwrap_or_default();
            let exe = find_program(&program, &field).map_err(|detail| RunError::Launch {
                peer: program.clone(),
                detail,
            })?;
            let name = Path::new(&program)
                .file_name()
                .map_or(program.clone(), |n| n.to_string_lossy().into_owned());
            (name, exe, command[1..].to_vec())
        }
        None => {
            let exe = find_executable(builtin, env).map_err(|detail| RunError::Launch {
                peer: builtin.into(),
                detail,
            })?;
            // Named after the file started ($CLOGSIM_*_PROC may point at another program).
            let name = exe
                .file_name()
                .map_or_else(|| builtin.to_owned(), |n| n.to_string_lossy().into_owned());
            (name, exe, Vec::new())
        }
    };
    full_args.extend_from_slice(args);
    if opts.attach.contains(&role) {
        let line = std::iter::once(exe.display().to_string())
            .chain(full_args.iter().cloned())
            .collect::<Vec<_>>()
            .join(" ");
        eprintln!(
            "clogsim: waiting up to {:.0} s for the {} participant you start yourself. In another terminal run\n    {line}\n  (or any program that speaks clogsim protocol {PROTOCOL_VERSION} with iceoryx2 {}: docs/PROTOCOL.md)",
            opts.attach_timeout.as_secs_f64(),
            role.name(),
            protocol::messages::ICEORYX2_VERSION,
        );
        return Ok(Peer::attached(&format!("{name} (attached)")));
    }
    Peer::spawn(&name, &exe, &full_args).map_err(|e| RunError::Launch {
        peer: name.clone(),
        detail: format!("{}: {e}", exe.display()),
    })
}

fn run_with<S: iceoryx2::service::Service>(
    scene: &Scene,
    opts: &RunOptions,
    run_id: u64,
    resume: Option<Bookkeeping>,
    launch: impl Fn(Role) -> Result<Peer, RunError>,
) -> Result<RunSummary, RunError> {
    std::fs::create_dir_all(&opts.out_dir).map_err(|source| OutputError::Io {
        path: opts.out_dir.clone(),
        what: "creating the output directory".into(),
        source,
    })?;
    let out_dir = opts
        .out_dir
        .canonicalize()
        .map_err(|source| OutputError::Io {
            path: opts.out_dir.clone(),
            what: "resolving the output directory".into(),
            source,
        })?;
    // The participants learn where checkpoints go from run.output (an absolute path); a resumed
    // run gives them the very text of the first run (their checkpoints carry its hash).
    let toml = match &resume {
        Some(b) => b.scene.clone(),
        None => {
            let mut sent = scene.clone();
            sent.run.output = Some(out_dir.display().to_string());
            scene_to_toml(&sent)
        }
    };
    let derived = Derived::of(scene);
    let mut results = match &resume {
        Some(b) => {
            let mut r = ResultsFile::reopen(&opts.out_dir, b.step)?;
            r.set_attribute("run_state", "running")?;
            r.set_attribute("resumed_from_step", &b.step.to_string())?;
            // One line per resume: which coordinator continued the run, from where (the
            // root `source_commit` names the one that began it).
            let earlier = r.string_attribute("resumes")?.unwrap_or_default();
            r.set_attribute(
                "resumes",
                &format!(
                    "{earlier}from step {}: clogsim {} (source_commit {})\n",
                    b.step,
                    env!("CARGO_PKG_VERSION"),
                    crate::SOURCE_COMMIT
                ),
            )?;
            r
        }
        None => ResultsFile::create(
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
                (
                    "capillary_number",
                    derived
                        .capillary_number
                        .map_or("nan".into(), |v| format!("{v:e}")),
                ),
                (
                    "shear_modulus",
                    derived
                        .shear_modulus
                        .map_or("nan".into(), |v| format!("{v:e}")),
                ),
            ],
        )?,
    };
    let outcome = supervise::<S>(
        scene,
        opts,
        run_id,
        &toml,
        &mut results,
        resume.as_ref(),
        launch,
    );
    let state = match &outcome {
        Ok(s) if s.interrupted => format!("interrupted: {}", s.reason),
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
    if let Err(e) = write_summary(&opts.out_dir, scene, run_id, &outcome, &[]) {
        if outcome.is_ok() {
            return Err(e.into());
        }
        tracing::error!("could not write the summary: {e}");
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
        &mut link,
        &mut fluid,
        &mut membrane_link,
        &mut membrane,
        &mut observables,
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

#[allow(clippy::too_many_arguments)]
fn drive<S: iceoryx2::service::Service>(
    scene: &Scene,
    opts: &RunOptions,
    toml: &str,
    resume: Option<&Bookkeeping>,
    results: &mut ResultsFile,
    link: &mut FluidLink<S>,
    fluid: &mut FluidParticipant<S>,
    membrane_link: &mut Option<MembraneLink<S>>,
    membrane: &mut Option<MembraneParticipant<S>>,
    obs: &mut ObservablesPort<S>,
    // The clog criterion, restored for a resumed run (`None`: the scene has none).
    mut watch: Option<ClogWatch>,
) -> Result<RunSummary, RunError> {
    let run_id = link.run_id();
    let stall = Duration::from_secs_f64(scene.run.stall_timeout_s);
    // A participant started by hand may take a while (someone types its command line).
    let startup = if opts.attach.is_empty() {
        Duration::from_secs_f64(scene.run.stall_timeout_s.max(30.0))
    } else {
        opts.attach_timeout
    };
    fluid.expect(ParticipantState::Hello, None);
    if let Some(m) = membrane.as_mut() {
        m.expect(ParticipantState::Hello, None);
    }
    wait_both(
        fluid,
        membrane,
        &link.wake_me,
        startup,
        &|| obs.serve_late_joiners(),
        |_| {},
    )?;
    let mut participants = vec![accept_hello(&mut fluid.peer, fluid.got.map(|s| s.message))?];
    if let Some(m) = membrane.as_mut() {
        participants.push(accept_hello(&mut m.peer, m.got.map(|s| s.message))?);
    }
    results.set_attribute("participants", &participants.join("; "))?;
    link.send_scene(toml)?;
    fluid.expect(ParticipantState::Ready, None);
    fluid.wake()?;
    if let Some(m) = membrane.as_mut() {
        m.expect(ParticipantState::Ready, None);
        m.wake()?;
    }
    wait_both(
        fluid,
        membrane,
        &link.wake_me,
        startup,
        &|| obs.serve_late_joiners(),
        |_| {},
    )?;
    let fluid_nodes = fluid.got.map_or(0, |s| s.fluid_nodes);
    let mut capsules = match membrane_link.as_mut() {
        Some(l) => {
            let mut c =
                CapsuleRecorder::new(l.take_topology()?, scene, results, resume.map(|b| b.step))?;
            let n0 = c.topology().capsules;
            let roster = l.take_roster(n0)?.ok_or_else(|| RunError::Missing {
                what: "the membrane's capsule roster (membrane/roster, sent before `ready`)".into(),
            })?;
            c.set_roster(roster);
            Some(c)
        }
        None => None,
    };
    // Capsule centroids at the last status record, for the clog watch (one buffer, reused).
    let mut centroids: Vec<Option<[f64; 3]>> =
        Vec::with_capacity(scene.capsules.as_ref().map_or(0, |c| c.count));
    let mut clog_out = match &watch {
        Some(w) => {
            let d = Derived::of(scene);
            let c = &scene.run.clog;
            let layout = ClogLayout {
                capsules: scene.capsules.as_ref().map_or(0, |c| c.count),
                exit_z: d.exit_z.unwrap_or(f64::NAN),
                opening_volume: d.opening_volume.unwrap_or(f64::NAN),
                window: c.window,
                blockage: c.blockage,
                progress: c.progress,
                watch: c.watch,
                entrance_z: w.entrance_z().unwrap_or(f64::NAN),
                clock: w.clock(),
            };
            Some(match resume {
                Some(b) => crate::output::ClogOutput::reopen(results, b.step, &layout)?,
                None => results.clog_output(&layout)?,
            })
        }
        None => None,
    };
    match (&watch, resume) {
        (Some(_), None) => results.set_attribute("clog_state", "running")?,
        // Interrupted undecided: the attributes say so until the resumed run decides.
        (Some(w), Some(b)) if w.decision().is_none() => {
            results.set_attribute("clog_state", "running")?;
            results.set_attribute(
                "clog_reason",
                &format!("not decided yet: running on (resumed from step {})", b.step),
            )?;
        }
        _ => {}
    }
    let stop_when_decided = scene.run.clog.stop_when_decided && !opts.run_on;

    let run = &scene.run;
    let total = run.steps;
    let start_step = resume.map_or(0, |b| b.step);
    let mut progress = Progress::new(start_step, total, opts.quiet);
    let started = Instant::now();
    let earlier_wall = resume.map_or(0.0, |b| b.wall_seconds);
    let mut step = start_step;
    let mut compute_seconds = resume.map_or(0.0, |b| b.compute_seconds);
    let mut split = resume.map_or_else(TimeSplit::default, |b| b.split);
    let mut decision_reported = resume.is_some_and(|b| b.decision_reported);
    let mut checkpoint_step = None;
    let mut interrupted = false;
    let mut previous: Option<StatusRecord> = None;
    let mut fields_at: Option<u64> = None;
    let mut last: StatusRecord;
    let reason;
    let mut decided: Option<String> = None;
    // An overlap before the checkpoint was already reported (and `first_overlap_step` set):
    // a resumed run keeps that first step.
    let mut overlap_reported = resume
        .and_then(|b| b.recorder)
        .and_then(|r| r.min_gap)
        .is_some_and(|gap| gap < 0.0);
    if let Some(b) = resume {
        // Both participants load their checkpoint of step b.step.
        fluid.send(Action::Restore, b.step, 0)?;
        if let Some(m) = membrane.as_mut() {
            m.send(Action::Restore, b.step, 0)?;
        }
        wait_both(
            fluid,
            membrane,
            &link.wake_me,
            stall,
            &|| obs.serve_late_joiners(),
            |_| {},
        )?;
        if let (Some(c), Some(l)) = (capsules.as_mut(), membrane_link.as_mut()) {
            let n0 = c.topology().capsules;
            if let Some(r) = l.take_roster(n0)? {
                c.set_roster(r);
            }
            if let Some(t) = &b.recorder {
                c.set_totals(t);
            }
        }
        tracing::info!(step = b.step, "resumed from the checkpoint");
    } else if let (Some(c), Some(l)) = (capsules.as_mut(), membrane_link.as_mut()) {
        // The initial shapes: ask for a snapshot of step 0 (an advance to the current step).
        membrane
            .as_mut()
            .ok_or_else(|| RunError::Missing {
                what: "the membrane participant".into(),
            })?
            .send(Action::Advance, 0, FLAG_SEND_CAPSULES)?;
        fluid.send(Action::Advance, 0, 0)?;
        wait_both(
            fluid,
            membrane,
            &link.wake_me,
            stall,
            &|| obs.serve_late_joiners(),
            |_| {},
        )?;
        let (n, npc) = (c.topology().capsules, c.topology().nodes_per_capsule);
        l.take_capsules(0, n, npc, |x, u| c.record(0, x, u, true))?;
        if let (Some(w), Some(o)) = (watch.as_mut(), clog_out.as_mut()) {
            c.centroids_into(&mut centroids);
            let rec = w.observe(0, 0.0, &centroids);
            o.append(&rec, w.escape_steps(), w.blockages())?;
        }
        // The initial shapes, for observers.
        obs.set_rows(c.observables());
        if obs.due(0) {
            obs.publish(0, RunPhase::Running)?;
        }
    }
    loop {
        let next_status = (step / run.status_interval + 1) * run.status_interval;
        let next_field = step
            .checked_div(run.field_interval)
            .map_or(u64::MAX, |k| (k + 1) * run.field_interval);
        let next_mesh = step
            .checked_div(run.mesh_interval)
            .map_or(u64::MAX, |k| (k + 1) * run.mesh_interval);
        let next_checkpoint = step
            .checked_div(run.checkpoint_interval)
            .map_or(u64::MAX, |k| (k + 1) * run.checkpoint_interval);
        let target = next_status
            .min(next_field)
            .min(next_mesh)
            .min(next_checkpoint)
            .min(total);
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
        wait_both(
            fluid,
            membrane,
            &link.wake_me,
            stall,
            &|| obs.serve_late_joiners(),
            |hb| {
                progress.heartbeat(hb);
            },
        )?;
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
            let n0 = c.topology().capsules;
            if let Some(r) = l.take_roster(n0)? {
                c.set_roster(r);
            }
            let npc = c.topology().nodes_per_capsule;
            l.take_capsules(step, n0, npc, |x, u| c.record(step, x, u, want_mesh))?;
            c.note_status(&ms)?;
            if ms.min_gap < 0.0 && !overlap_reported {
                // Nodes of two capsules, or a node and a wall, crossed: the repulsion is too
                // weak for the load. Said once; the health series keeps every value.
                tracing::warn!(
                    step,
                    min_gap = ms.min_gap,
                    "overlap: a membrane node crossed another capsule's membrane or a wall (gap {:.3} Δx < 0) in the steps up to {step}; raise capsules.repulsion_strength (ε̄ = {:e}) — /capsules/health/min_gap has the series",
                    ms.min_gap,
                    scene
                        .capsules
                        .as_ref()
                        .map_or(f64::NAN, |c| c.repulsion_strength)
                );
                results.set_attribute(crate::output::FIRST_OVERLAP_STEP, &step.to_string())?;
                overlap_reported = true;
            }
            health = format!(
                "  ΔV/V₀ ≤ {:.1e}  gap ≥ {:.2}",
                ms.max_volume_drift, ms.min_gap
            );
            if let (Some(w), Some(o)) = (watch.as_mut(), clog_out.as_mut()) {
                let was_decided = w.decision().is_some();
                c.centroids_into(&mut centroids);
                let rec = w.observe(step, s.flow_rate, &centroids);
                o.append(&rec, w.escape_steps(), w.blockages())?;
                if let (Some(by), Some(b)) = (rec.progress, w.blockages().last())
                    && b.end_step == Some(step)
                {
                    tracing::info!(
                        step,
                        "the blockage since step {} ended after {:.2} t_c: {}",
                        b.start_step,
                        b.flow_throughs,
                        by.describe(w.opening_x())
                    );
                }
                health = format!(
                    "  N = {}/{n0}  τ = {:.2} t_c (still {:.2})  {}{health}",
                    rec.escapees,
                    rec.flow_throughs,
                    rec.since_progress,
                    w.state().name()
                );
                if let (false, Some(d)) = (was_decided || decision_reported, w.decision()) {
                    tracing::info!(step, state = d.state.name(), "{}", d.reason);
                    write_clog_attributes(results, w)?;
                    decision_reported = true;
                    if stop_when_decided {
                        decided = Some(d.reason.clone());
                    }
                }
            }
        }
        let record = StatusRecord {
            step,
            mass: s.mass,
            max_speed: s.max_speed,
            flow_rate: s.flow_rate,
            wall_seconds: earlier_wall + started.elapsed().as_secs_f64(),
        };
        results.append_status(&record)?;
        last = record;
        // Every record updates the observables (so that the final sample describes the last
        // step); a sample goes out at the observables interval.
        obs.record(
            &record,
            membrane.as_ref().and_then(|m| m.got),
            watch.as_ref(),
            capsules.as_ref().map(|c| c.observables()),
        )?;
        progress.record(
            step,
            format!(
                "Q = {:.4e}  max|u| = {:.3e}{health}",
                record.flow_rate, record.max_speed
            ),
        );
        let interrupt = interrupt::requested();
        if (run.checkpoint_interval > 0 && step % run.checkpoint_interval == 0) || interrupt {
            fluid.send(Action::Checkpoint, step, 0)?;
            if let Some(m) = membrane.as_mut() {
                m.send(Action::Checkpoint, step, 0)?;
            }
            wait_both(
                fluid,
                membrane,
                &link.wake_me,
                stall,
                &|| obs.serve_late_joiners(),
                |_| {},
            )?;
            Bookkeeping {
                version: bookkeeping::BOOKKEEPING_VERSION,
                step,
                run_id: format!("{run_id:016x}"),
                scene: toml.to_owned(),
                watch: watch.clone(),
                decision_reported,
                split: TimeSplit {
                    membrane: capsules.as_ref().map_or(0.0, |c| c.compute_seconds),
                    membrane_wait: capsules.as_ref().map_or(0.0, |c| c.wait_seconds),
                    ..split
                },
                compute_seconds,
                wall_seconds: earlier_wall + started.elapsed().as_secs_f64(),
                recorder: capsules.as_ref().map(|c| c.totals()),
            }
            .write(&opts.out_dir)?;
            checkpoint_step = Some(step);
            tracing::info!(step, "checkpoint written");
        }
        if interrupt {
            interrupted = true;
            reason = format!(
                "interrupted at step {step}; checkpoint written: continue with `clogsim resume {}`",
                opts.out_dir.display()
            );
            break;
        }
        if let Some(why) = decided.take() {
            reason = format!("decided at step {step}: {why}");
            break;
        }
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
                    wait_both(fluid, &mut None, &link.wake_me, stall, &|| {}, |_| {})?;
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
    let wall_seconds = earlier_wall + started.elapsed().as_secs_f64();
    fluid.send(Action::Stop, step, 0)?;
    if let Some(m) = membrane.as_mut() {
        m.send(Action::Stop, step, 0)?;
    }
    wait_both(
        fluid,
        membrane,
        &link.wake_me,
        Duration::from_secs(10),
        &|| obs.serve_late_joiners(),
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
    let clog = match &watch {
        Some(w) => {
            write_clog_attributes(results, w)?;
            Some(clog_summary(w))
        }
        None => None,
    };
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
        clog,
        participants,
        interrupted,
        checkpoint_step,
        health: capsules.as_ref().map(|c| CapsuleHealth {
            max_volume_drift: c.max_volume_drift,
            min_gap: c.min_gap.is_finite().then_some(c.min_gap),
        }),
    })
}

/// Checks a participant's `hello` (docs/PROTOCOL.md "Handshake": name, version, iceoryx2
/// exactly ours); learns the pid of one started by hand. Returns `<name> <version>` for the
/// records.
fn accept_hello(peer: &mut Peer, message: Option<[u8; MESSAGE_LEN]>) -> Result<String, RunError> {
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

/// The summary of a clog watch.
fn clog_summary(w: &ClogWatch) -> ClogSummary {
    let d = w.decision();
    ClogSummary {
        state: w.state().name().into(),
        reason: d.map_or_else(
            || "not decided: no evacuation and no blockage outlasting the window before the run ended".into(),
            |d| d.reason.clone(),
        ),
        decided_step: d.map(|d| d.step),
        evacuation_step: w.evacuation_step(),
        escapees: w.escapees(),
        capsules: w.escape_steps().len(),
        escape_steps: w.escape_steps().to_vec(),
        blockages: w
            .blockages()
            .iter()
            .map(|b| (b.start_step, b.end_step, b.flow_throughs))
            .collect(),
        flow_throughs: w.flow_throughs(),
        clock: w.clock().name(),
        peak_flow: w.peak_flow(),
    }
}

/// Root attributes of the clog state: `clog_state`, `clog_reason`, `clog_decided_step`,
/// `t_evac` (steps; "nan" if not evacuated), `n_escaped`.
fn write_clog_attributes(results: &mut ResultsFile, w: &ClogWatch) -> Result<(), RunError> {
    let s = clog_summary(w);
    results.set_attribute("clog_state", &s.state)?;
    results.set_attribute("clog_reason", &s.reason)?;
    results.set_attribute(
        "clog_decided_step",
        &s.decided_step.map_or("nan".into(), |v| v.to_string()),
    )?;
    results.set_attribute(
        "t_evac",
        &s.evacuation_step.map_or("nan".into(), |v| v.to_string()),
    )?;
    results.set_attribute("n_escaped", &s.escapees.to_string())?;
    Ok(())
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
