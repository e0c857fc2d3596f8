//! The time loop of a run: the handshake, the restore or the initial shapes, then advance →
//! status (and capsules, fields, meshes) → records, clog watch, checkpoints, until the run is
//! decided, interrupted, steady or at its step limit; then the participants are stopped.

use std::time::Duration;

use protocol::messages::{Action, FLAG_SEND_CAPSULES, FLAG_SEND_FIELDS};
use protocol::observables::RunPhase;
use protocol::scene::{Derived, Scene};

use crate::clog::ClogWatch;
use crate::output::{ClogLayout, ClogOutput, ResultsFile, StatusRecord};

use super::bookkeeping::{self, Bookkeeping};
use super::capsule_leg::{CapsuleLoop, LegEnd, record_capsule_leg};
use super::capsule_recorder::CapsuleRecorder;
use super::interrupt;
use super::leg::next_leg;
use super::membrane_link::MembraneLink;
use super::participant_set::ParticipantSet;
use super::progress::Progress;
use super::run_summary::{clog_summary, write_clog_attributes};
use super::steady_flow::relative_change_per_step;
use super::time_spent::TimeSpent;
use super::{CapsuleHealth, RunError, RunOptions, RunSummary};

#[allow(clippy::too_many_arguments)]
pub(super) fn drive<S: iceoryx2::service::Service>(
    scene: &Scene,
    opts: &RunOptions,
    toml: &str,
    resume: Option<&Bookkeeping>,
    results: &mut ResultsFile,
    mut peers: ParticipantSet<'_, S>,
    membrane_link: &mut Option<MembraneLink<S>>,
    // The clog criterion, restored for a resumed run (`None`: the scene has none).
    mut watch: Option<ClogWatch>,
) -> Result<RunSummary, RunError> {
    let run_id = peers.link.run_id();
    let stall = Duration::from_secs_f64(scene.run.stall_timeout_s);
    // A participant started by hand may take a while (someone types its command line).
    let startup = if opts.attach.is_empty() {
        Duration::from_secs_f64(scene.run.stall_timeout_s.max(30.0))
    } else {
        opts.attach_timeout
    };
    let participants = peers.handshake(results, toml, startup)?;
    let fluid_nodes = peers.fluid.got.map_or(0, |s| s.fluid_nodes);
    let mut capsules = match membrane_link.as_mut() {
        Some(l) => Some(open_capsule_recorder(scene, l, results, resume)?),
        None => None,
    };
    let mut capsule_loop = new_capsule_loop(scene, resume);
    let mut clog_out = match &watch {
        Some(w) => Some(open_clog_output(scene, w, resume, results)?),
        None => None,
    };
    let stop_when_decided = scene.run.clog.stop_when_decided && !opts.run_on;

    let run = &scene.run;
    let total = run.steps;
    let mut step = resume.map_or(0, |b| b.step);
    let mut progress = Progress::new(step, total, opts.quiet);
    let mut spent = TimeSpent::starting(resume);
    let mut checkpoint_step = None;
    let mut interrupted = false;
    let mut previous: Option<StatusRecord> = None;
    let mut fields_at: Option<u64> = None;
    let mut last: StatusRecord;
    let reason;
    let mut decided: Option<String> = None;
    if let Some(b) = resume {
        restore(
            &mut peers,
            b,
            capsules.as_mut(),
            membrane_link.as_mut(),
            stall,
        )?;
    } else if let (Some(c), Some(l)) = (capsules.as_mut(), membrane_link.as_mut()) {
        let clog = watch.as_mut().zip(clog_out.as_mut());
        record_initial_shapes(&mut peers, c, l, clog, &mut capsule_loop, stall)?;
    }
    loop {
        let leg = next_leg(run, step);
        peers.fluid.send(
            Action::Advance,
            leg.target,
            if leg.want_fields { FLAG_SEND_FIELDS } else { 0 },
        )?;
        if let Some(m) = peers.membrane.as_mut() {
            m.send(Action::Advance, leg.target, FLAG_SEND_CAPSULES)?;
        }
        peers.wait_reporting(stall, |hb| {
            progress.heartbeat(hb);
        })?;
        let s = peers.fluid.got.ok_or_else(|| RunError::Missing {
            what: "the fluid's status".into(),
        })?;
        step = s.header.step;
        spent.add_fluid_leg(&s);
        if leg.want_fields {
            peers.link.take_fields(step, |dims, values| {
                Ok(results.write_fields(step, dims, values)?)
            })?;
            fields_at = Some(step);
        }
        let mut health = String::new();
        if let (Some(c), Some(l), Some(m)) = (
            capsules.as_mut(),
            membrane_link.as_mut(),
            peers.membrane.as_ref(),
        ) {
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
            wall_seconds: spent.wall_seconds(),
        };
        results.append_status(&record)?;
        last = record;
        // Every record updates the observables (so that the final sample describes the last
        // step); a sample goes out at the observables interval.
        peers.obs.record(
            &record,
            peers.membrane.as_ref().and_then(|m| m.got),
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
            peers.request_both(Action::Checkpoint, step, stall)?;
            Bookkeeping {
                version: bookkeeping::BOOKKEEPING_VERSION,
                step,
                run_id: format!("{run_id:016x}"),
                scene: toml.to_owned(),
                watch: watch.clone(),
                decision_reported: capsule_loop.decision_reported,
                split: spent.split(capsules.as_ref()),
                compute_seconds: spent.compute_seconds,
                wall_seconds: spent.wall_seconds(),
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
        if let Some(tol) = run.steady_tolerance
            && capsules.is_none()
            && let Some(why) = steady(tol, previous.as_ref(), &record)
        {
            reason = why;
            if run.final_fields && fields_at != Some(step) {
                peers.write_fields_again(results, step, stall)?;
            }
            break;
        }
        previous = Some(record);
    }
    progress.finish();
    let wall_seconds = spent.wall_seconds();
    peers.stop(step)?;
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
        compute_seconds: spent.compute_seconds,
        split: spent.split(capsules.as_ref()),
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

/// The capsule recorder of a run with a membrane: the mesh topology and the roster of capsules
/// present, both sent by the membrane before `ready`.
fn open_capsule_recorder<S: iceoryx2::service::Service>(
    scene: &Scene,
    link: &mut MembraneLink<S>,
    results: &mut ResultsFile,
    resume: Option<&Bookkeeping>,
) -> Result<CapsuleRecorder, RunError> {
    let mut c = CapsuleRecorder::new(
        link.take_topology()?,
        scene,
        results,
        resume.map(|b| b.step),
    )?;
    let n0 = c.topology().capsules;
    let roster = link.take_roster(n0)?.ok_or_else(|| RunError::Missing {
        what: "the membrane's capsule roster (membrane/roster, sent before `ready`)".into(),
    })?;
    c.set_roster(roster);
    Ok(c)
}

/// The per-record state of the capsule part of the loop, at the start of a run or restored.
fn new_capsule_loop(scene: &Scene, resume: Option<&Bookkeeping>) -> CapsuleLoop {
    CapsuleLoop {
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
    }
}

/// A resumed run: both participants load their checkpoint of step `b.step`; the capsule
/// recorder takes the roster they restored and the checkpoint's running totals.
fn restore<S: iceoryx2::service::Service>(
    peers: &mut ParticipantSet<'_, S>,
    b: &Bookkeeping,
    capsules: Option<&mut CapsuleRecorder>,
    membrane_link: Option<&mut MembraneLink<S>>,
    stall: Duration,
) -> Result<(), RunError> {
    peers.request_both(Action::Restore, b.step, stall)?;
    if let (Some(c), Some(l)) = (capsules, membrane_link) {
        let n0 = c.topology().capsules;
        if let Some(r) = l.take_roster(n0)? {
            c.set_roster(r);
        }
        if let Some(t) = &b.recorder {
            c.set_totals(t);
        }
    }
    tracing::info!(step = b.step, "resumed from the checkpoint");
    Ok(())
}

/// A new run with capsules: the initial shapes, asked for as a snapshot of step 0 (an advance
/// to the current step), recorded, watched and published for observers.
fn record_initial_shapes<S: iceoryx2::service::Service>(
    peers: &mut ParticipantSet<'_, S>,
    c: &mut CapsuleRecorder,
    l: &mut MembraneLink<S>,
    clog: Option<(&mut ClogWatch, &mut ClogOutput)>,
    capsule_loop: &mut CapsuleLoop,
    stall: Duration,
) -> Result<(), RunError> {
    peers
        .membrane
        .as_mut()
        .ok_or_else(|| RunError::Missing {
            what: "the membrane participant".into(),
        })?
        .send(Action::Advance, 0, FLAG_SEND_CAPSULES)?;
    peers.fluid.send(Action::Advance, 0, 0)?;
    peers.wait_serving(stall)?;
    let (n, npc) = (c.topology().capsules, c.topology().nodes_per_capsule);
    l.take_capsules(0, n, npc, |x, u| c.record(0, x, u, true))?;
    if let Some((w, o)) = clog {
        c.centroids_into(&mut capsule_loop.centroids);
        let rec = w.observe(0, 0.0, &capsule_loop.centroids);
        o.append(&rec, w.escape_steps(), w.blockages())?;
    }
    peers.obs.set_rows(c.observables());
    if peers.obs.due(0) {
        peers.obs.publish(0, RunPhase::Running)?;
    }
    Ok(())
}

/// The reason to stop a pure-fluid run at `record` because its flow is steady: the relative
/// change of Q per step since the `previous` record is below `tolerance`. `None`: not steady
/// yet, or no previous record.
fn steady(
    tolerance: f64,
    previous: Option<&StatusRecord>,
    record: &StatusRecord,
) -> Option<String> {
    let change = relative_change_per_step(previous?, record)?;
    (change < tolerance).then(|| {
        format!(
            "steady: relative change of Q per step {change:.2e} < {tolerance:.1e} at step {}",
            record.step
        )
    })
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
