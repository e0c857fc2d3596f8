//! `clogsim run`: starts the participants a scene needs, hands them the scene, grants steps,
//! gathers status and fields into the output, and supervises them.
//!
//! Step sequence with the fluid participant (see docs/PROTOCOL.md):
//! hello → scene → ready → (advance to step n → \[fields\] → advanced)* → stop → stopped.

mod bookkeeping;
mod capsule_leg;
mod capsule_recorder;
mod core_sharing;
mod drive;
mod error;
mod fluid_link;
pub mod interrupt;
mod late_clearing;
mod launch;
mod leg;
mod membrane_link;
mod observables_port;
mod options;
mod participant;
mod participant_set;
pub mod peer;
mod progress;
mod run_summary;
mod status_port;
mod steady_flow;
mod summary_file;
mod supervise;
mod time_spent;

use std::path::{Path, PathBuf};
use std::time::Duration;

use iceoryx2::prelude::*;
use protocol::messages::PROTOCOL_VERSION;
use protocol::scene::{Derived, Scene, scene_to_toml};

use crate::output::{OutputError, ResultsFile};
use bookkeeping::Bookkeeping;
pub use bookkeeping::checkpoint_dir;
pub use error::RunError;
pub use late_clearing::{LateClearing, deciding_blockage_end};
pub use launch::Role;
use launch::launch_process;
pub use options::RunOptions;
use peer::Peer;
pub use run_summary::{CapsuleHealth, ClogSummary, RunSummary, TimeSplit};
pub use summary_file::{SUMMARY_NAME, write_summary};
use supervise::supervise;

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
    // The walls and the blocks, for ParaView beside the capsules and the fields; written again on
    // a resume, so that a run begun before channel.xmf existed gets one. A failure is the run's
    // outcome, recorded in results.h5 and summary.json like any other.
    let outcome = crate::output::write_channel_xmf(&opts.out_dir, scene)
        .map_err(RunError::from)
        .and_then(|()| {
            supervise::<S>(
                scene,
                opts,
                run_id,
                &toml,
                &mut results,
                resume.as_ref(),
                launch,
            )
        });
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
