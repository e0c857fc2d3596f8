//! `clogsim run`: starts the participants a scene needs, hands them the scene, grants steps,
//! gathers status and fields into the output, and supervises them.
//!
//! Step sequence with the fluid participant (see docs/PROTOCOL.md):
//! hello → scene → ready → (advance to step n → [fields] → advanced)* → stop → stopped.

mod fluid_link;
pub mod peer;
mod progress;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use protocol::messages::{
    Action, FLAG_SEND_FIELDS, HeaderError, PROTOCOL_VERSION, ParticipantState,
};
use protocol::scene::{Derived, Scene, scene_to_toml};
use protocol::services::{ServiceError, make_node};

use crate::output::{OutputError, ResultsFile, StatusRecord};
use fluid_link::FluidLink;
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
    /// Seconds the fluid spent stepping.
    pub compute_seconds: f64,
    /// Fluid nodes.
    pub fluid_nodes: u64,
    /// Last status.
    pub last: StatusRecord,
    /// Why the run ended.
    pub reason: String,
    /// results.h5.
    pub results: PathBuf,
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

/// Runs a validated scene.
pub fn run_scene(scene: &Scene, opts: &RunOptions) -> Result<RunSummary, RunError> {
    if scene.capsules.is_some() {
        return Err(RunError::Launch {
            peer: "membrane-proc".into(),
            detail: "scenes with capsules need the membrane coupling, which is not implemented yet (issue 4); remove [capsules] to run the fluid alone".into(),
        });
    }
    let run_id = new_run_id();
    if opts.in_process {
        let threads = opts.threads;
        run_with::<local::Service>(scene, opts, run_id, move || {
            Ok(Peer::thread("fluid (in-process)", move |cancel| {
                let o = fluid_proc::participant::ParticipantOptions {
                    run_id,
                    threads,
                    coordinator_pid: None,
                    startup_timeout: Duration::from_secs(60),
                    cancel: Some(cancel),
                };
                fluid_proc::participant::run_participant::<local::Service>(&o)
                    .map_err(|e| e.to_string())
            }))
        })
    } else {
        let exe = find_executable("fluid-proc", "CLOGSIM_FLUID_PROC").map_err(|detail| {
            RunError::Launch {
                peer: "fluid-proc".into(),
                detail,
            }
        })?;
        let args = vec![
            "--run-id".to_owned(),
            format!("{run_id:016x}"),
            "--threads".to_owned(),
            opts.threads.to_string(),
            "--coordinator-pid".to_owned(),
            std::process::id().to_string(),
        ];
        run_with::<ipc::Service>(scene, opts, run_id, move || {
            Peer::spawn("fluid-proc", &exe, &args).map_err(|e| RunError::Launch {
                peer: "fluid-proc".into(),
                detail: format!("{}: {e}", exe.display()),
            })
        })
    }
}

fn run_with<S: iceoryx2::service::Service>(
    scene: &Scene,
    opts: &RunOptions,
    run_id: u64,
    launch: impl FnOnce() -> Result<Peer, RunError>,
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

fn supervise<S: iceoryx2::service::Service>(
    scene: &Scene,
    opts: &RunOptions,
    run_id: u64,
    toml: &str,
    results: &mut ResultsFile,
    launch: impl FnOnce() -> Result<Peer, RunError>,
) -> Result<RunSummary, RunError> {
    let node = make_node::<S>(&format!("clogsim-{run_id:016x}"))?;
    let stall = Duration::from_secs_f64(scene.run.stall_timeout_s);
    let mut link = FluidLink::<S>::create(&node, run_id, toml.len(), stall)?;
    let mut peer = launch()?;
    tracing::info!(
        run_id = format!("{run_id:016x}"),
        pid = peer.pid(),
        "started {}",
        peer.name()
    );
    let startup = Some(Duration::from_secs_f64(scene.run.stall_timeout_s.max(30.0)));
    link.wait_for(&mut peer, ParticipantState::Hello, None, startup, |_| {})?;
    link.send_scene(toml)?;
    let ready = link.wait_for(&mut peer, ParticipantState::Ready, None, startup, |_| {})?;
    let fluid_nodes = ready.fluid_nodes;

    let run = &scene.run;
    let total = run.steps;
    let mut progress = Progress::new(total, opts.quiet);
    let started = Instant::now();
    let mut step = 0u64;
    let mut compute_seconds = 0.0;
    let mut previous: Option<StatusRecord> = None;
    let mut fields_at: Option<u64> = None;
    let mut last: StatusRecord;
    let reason;
    loop {
        let next_status = (step / run.status_interval + 1) * run.status_interval;
        let next_field = step
            .checked_div(run.field_interval)
            .map_or(u64::MAX, |k| (k + 1) * run.field_interval);
        let target = next_status.min(next_field).min(total);
        let periodic_fields = run.field_interval > 0 && target % run.field_interval == 0;
        let want_fields = periodic_fields || (target == total && run.final_fields);
        let seq = link.send_command(
            Action::Advance,
            target,
            if want_fields { FLAG_SEND_FIELDS } else { 0 },
        )?;
        let s = link.wait_for(
            &mut peer,
            ParticipantState::Advanced,
            Some(seq),
            None,
            |hb| {
                progress.update(hb, || "computing".into());
            },
        )?;
        step = s.header.step;
        compute_seconds += s.compute_seconds;
        if want_fields {
            link.take_fields(step, |dims, values| {
                Ok(results.write_fields(step, dims, values)?)
            })?;
            fields_at = Some(step);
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
                "Q = {:.4e}  max|u| = {:.3e}",
                record.flow_rate, record.max_speed
            )
        });
        if step >= total {
            reason = format!("step limit {total} reached");
            break;
        }
        if let (Some(tol), Some(p)) = (run.steady_tolerance, previous)
            && record.step > p.step
        {
            let change = (record.flow_rate - p.flow_rate).abs()
                / (record.flow_rate.abs().max(1e-300) * (record.step - p.step) as f64);
            if change < tol {
                reason = format!(
                    "steady: relative change of Q per step {change:.2e} < {tol:.1e} at step {step}"
                );
                if run.final_fields && fields_at != Some(step) {
                    // Zero further steps: the participant re-publishes the fields of this step.
                    let seq = link.send_command(Action::Advance, step, FLAG_SEND_FIELDS)?;
                    link.wait_for(
                        &mut peer,
                        ParticipantState::Advanced,
                        Some(seq),
                        None,
                        |_| {},
                    )?;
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
    link.send_command(Action::Stop, step, 0)?;
    link.wait_for(
        &mut peer,
        ParticipantState::Stopped,
        None,
        Some(Duration::from_secs(10)),
        |_| {},
    )?;
    let how = peer.finish(Duration::from_secs(10));
    tracing::info!("{} {how}", peer.name());
    node.try_cleanup_dead_nodes();
    Ok(RunSummary {
        run_id,
        steps: step,
        wall_seconds,
        compute_seconds,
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
