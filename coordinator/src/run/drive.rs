//! The time loop of a run: the handshake, the restore or the initial shapes, then advance →
//! status (and capsules, fields, meshes) → records, clog watch, checkpoints, until the run is
//! decided, interrupted, steady or at its step limit; then the participants are stopped.

use std::time::{Duration, Instant};

use protocol::messages::{Action, FLAG_SEND_CAPSULES, FLAG_SEND_FIELDS, ParticipantState};
use protocol::observables::RunPhase;
use protocol::scene::{Derived, Scene};

use crate::clog::ClogWatch;
use crate::output::{ClogLayout, ClogOutput, ResultsFile, StatusRecord};

use super::bookkeeping::{self, Bookkeeping};
use super::capsule_leg::{CapsuleLoop, LegEnd, record_capsule_leg};
use super::capsule_recorder::CapsuleRecorder;
use super::fluid_link::FluidLink;
use super::interrupt;
use super::leg::next_leg;
use super::membrane_link::MembraneLink;
use super::observables_port::ObservablesPort;
use super::progress::Progress;
use super::run_summary::{clog_summary, write_clog_attributes};
use super::steady_flow::relative_change_per_step;
use super::supervise::{
    FluidParticipant, MembraneParticipant, accept_hello, finish_both, wait_both,
};
use super::{CapsuleHealth, RunError, RunOptions, RunSummary, TimeSplit};

#[allow(clippy::too_many_arguments)]
pub(super) fn drive<S: iceoryx2::service::Service>(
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
    let participants = handshake(fluid, membrane, link, obs, results, toml, startup)?;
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
    let mut capsule_loop = CapsuleLoop {
        centroids: Vec::with_capacity(scene.capsules.as_ref().map_or(0, |c| c.count)),
        // An overlap before the checkpoint was already reported (and `first_overlap_step`
        // set): a resumed run keeps that first step.
        overlap_reported: resume
            .and_then(|b| b.recorder)
            .and_then(|r| r.min_gap)
            .is_some_and(|gap| gap < 0.0),
        decision_reported: resume.is_some_and(|b| b.decision_reported),
        repulsion_strength: scene
            .capsules
            .as_ref()
            .map_or(f64::NAN, |c| c.repulsion_strength),
    };
    let mut clog_out = match &watch {
        Some(w) => Some(open_clog_output(scene, w, resume, results)?),
        None => None,
    };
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
    let mut checkpoint_step = None;
    let mut interrupted = false;
    let mut previous: Option<StatusRecord> = None;
    let mut fields_at: Option<u64> = None;
    let mut last: StatusRecord;
    let reason;
    let mut decided: Option<String> = None;
    if let Some(b) = resume {
        // Both participants load their checkpoint of step b.step.
        request_both(fluid, membrane, link, obs, Action::Restore, b.step, stall)?;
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
        wait_serving(fluid, membrane, link, obs, stall)?;
        let (n, npc) = (c.topology().capsules, c.topology().nodes_per_capsule);
        l.take_capsules(0, n, npc, |x, u| c.record(0, x, u, true))?;
        if let (Some(w), Some(o)) = (watch.as_mut(), clog_out.as_mut()) {
            c.centroids_into(&mut capsule_loop.centroids);
            let rec = w.observe(0, 0.0, &capsule_loop.centroids);
            o.append(&rec, w.escape_steps(), w.blockages())?;
        }
        // The initial shapes, for observers.
        obs.set_rows(c.observables());
        if obs.due(0) {
            obs.publish(0, RunPhase::Running)?;
        }
    }
    loop {
        let leg = next_leg(run, step);
        fluid.send(
            Action::Advance,
            leg.target,
            if leg.want_fields { FLAG_SEND_FIELDS } else { 0 },
        )?;
        if let Some(m) = membrane.as_mut() {
            m.send(Action::Advance, leg.target, FLAG_SEND_CAPSULES)?;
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
        if leg.want_fields {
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
            let end = LegEnd {
                step,
                flow_rate: s.flow_rate,
                want_mesh: leg.want_mesh,
            };
            let clog = watch.as_mut().zip(clog_out.as_mut());
            let outcome = record_capsule_leg(&mut capsule_loop, c, l, &ms, end, clog, results)?;
            health = outcome.progress_text;
            if stop_when_decided {
                decided = outcome.decided;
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
            request_both(fluid, membrane, link, obs, Action::Checkpoint, step, stall)?;
            Bookkeeping {
                version: bookkeeping::BOOKKEEPING_VERSION,
                step,
                run_id: format!("{run_id:016x}"),
                scene: toml.to_owned(),
                watch: watch.clone(),
                decision_reported: capsule_loop.decision_reported,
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
            && capsules.is_none()
            && let Some(change) = relative_change_per_step(&p, &record)
            && change < tol
        {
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
        previous = Some(record);
    }
    progress.finish();
    let wall_seconds = earlier_wall + started.elapsed().as_secs_f64();
    stop_participants(fluid, membrane, link, obs, step)?;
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

/// The handshake (docs/PROTOCOL.md): waits up to `startup` for each participant's `hello` and
/// checks it, records the participants, sends the scene and waits for `ready`. Returns
/// `<name> <version>` of each participant.
fn handshake<S: iceoryx2::service::Service>(
    fluid: &mut FluidParticipant<S>,
    membrane: &mut Option<MembraneParticipant<S>>,
    link: &mut FluidLink<S>,
    obs: &ObservablesPort<S>,
    results: &mut ResultsFile,
    toml: &str,
    startup: Duration,
) -> Result<Vec<String>, RunError> {
    fluid.expect(ParticipantState::Hello, None);
    if let Some(m) = membrane.as_mut() {
        m.expect(ParticipantState::Hello, None);
    }
    wait_serving(fluid, membrane, link, obs, startup)?;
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
    wait_serving(fluid, membrane, link, obs, startup)?;
    Ok(participants)
}

/// The clog datasets of results.h5 for the watch `w` (created, or for a resumed run reopened at
/// its checkpoint's step), and the `clog_state` attributes while the run is undecided.
fn open_clog_output(
    scene: &Scene,
    w: &ClogWatch,
    resume: Option<&Bookkeeping>,
    results: &mut ResultsFile,
) -> Result<ClogOutput, RunError> {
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
    let out = match resume {
        Some(b) => ClogOutput::reopen(results, b.step, &layout)?,
        None => results.clog_output(&layout)?,
    };
    match resume {
        None => results.set_attribute("clog_state", "running")?,
        // Interrupted undecided: the attributes say so until the resumed run decides.
        Some(b) if w.decision().is_none() => {
            results.set_attribute("clog_state", "running")?;
            results.set_attribute(
                "clog_reason",
                &format!("not decided yet: running on (resumed from step {})", b.step),
            )?;
        }
        Some(_) => {}
    }
    Ok(out)
}

/// The end of a run: sends `stop` at `step`, waits up to 10 s for `stopped`, and gives each
/// process 10 s more to exit (then kills it).
fn stop_participants<S: iceoryx2::service::Service>(
    fluid: &mut FluidParticipant<S>,
    membrane: &mut Option<MembraneParticipant<S>>,
    link: &FluidLink<S>,
    obs: &ObservablesPort<S>,
    step: u64,
) -> Result<(), RunError> {
    let stopped_within = Duration::from_secs(10);
    request_both(
        fluid,
        membrane,
        link,
        obs,
        Action::Stop,
        step,
        stopped_within,
    )?;
    finish_both(fluid, membrane, Duration::from_secs(10));
    Ok(())
}

/// Waits up to `limit` for the expected status of the fluid and (if any) the membrane, serving
/// observers that join meanwhile.
fn wait_serving<S: iceoryx2::service::Service>(
    fluid: &mut FluidParticipant<S>,
    membrane: &mut Option<MembraneParticipant<S>>,
    link: &FluidLink<S>,
    obs: &ObservablesPort<S>,
    limit: Duration,
) -> Result<(), RunError> {
    wait_both(
        fluid,
        membrane,
        &link.wake_me,
        limit,
        &|| obs.serve_late_joiners(),
        |_| {},
    )
}

/// Sends `action` for `step` (no flags) to the fluid, then to the membrane if any, and waits up
/// to `limit` for both to answer ([`wait_serving`]).
fn request_both<S: iceoryx2::service::Service>(
    fluid: &mut FluidParticipant<S>,
    membrane: &mut Option<MembraneParticipant<S>>,
    link: &FluidLink<S>,
    obs: &ObservablesPort<S>,
    action: Action,
    step: u64,
    limit: Duration,
) -> Result<(), RunError> {
    fluid.send(action, step, 0)?;
    if let Some(m) = membrane.as_mut() {
        m.send(action, step, 0)?;
    }
    wait_serving(fluid, membrane, link, obs, limit)
}
