//! The coordinator's side of the live observables service (`clogsim/<run>/observables`,
//! docs/PROTOCOL.md "Observables"): one sample every `run.observables_interval` steps with the
//! run's progress, N(t), clog state, health and a row per capsule.
//!
//! Publishing never waits for an observer: the service has safe overflow (an observer's
//! oldest sample is dropped when its buffer is full) and the publisher's pool covers every
//! observer's buffer and borrowed samples, so a slow, stuck or vanished observer costs the
//! simulation nothing but one small copy per sample. No allocation after creation.

use std::time::Instant;

use iceoryx2::port::backpressure_strategy::BackpressureStrategy;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use membrane_proc::observables::CapsuleObservables;
use protocol::messages::MembraneStatus;
use protocol::observables::{CAPSULE_COLUMNS, ClogCode, ObservablesHeader, RunPhase};
use protocol::scene::ClogClock;
use protocol::services::{ServiceError, create_observables_service};

use super::RunError;
use crate::clog::{ClogState, ClogWatch};
use crate::output::StatusRecord;

/// Publishes a run's observables.
pub struct ObservablesPort<S: iceoryx2::service::Service> {
    publisher: Publisher<S, [f64], ObservablesHeader>,
    /// The header of the next sample: the caller fills in what it knows, [`Self::publish`]
    /// stamps step, time, phase and speed.
    pub header: ObservablesHeader,
    rows: Vec<f64>,
    every: u64,
    last: Option<(Instant, u64)>,
    /// The health extremes in the header belong to a sample already sent: the next
    /// [`Self::note_health`] starts them afresh.
    health_sent: bool,
}

fn service_error(action: &'static str) -> impl Fn(String) -> RunError {
    move |detail| RunError::Service(ServiceError::failed("observables", action, detail))
}

impl<S: iceoryx2::service::Service> ObservablesPort<S> {
    /// Updates the next sample from a status record of the run (the fluid's figures), the
    /// membrane's last status (capsules present, health), the clog watch and the capsule rows,
    /// and publishes it when the record's step is due.
    pub fn record(
        &mut self,
        record: &StatusRecord,
        membrane: Option<MembraneStatus>,
        watch: Option<&ClogWatch>,
        capsules: Option<&[CapsuleObservables]>,
    ) -> Result<(), RunError> {
        let h = &mut self.header;
        h.header.step = record.step;
        h.flow_rate = record.flow_rate;
        h.mass = record.mass;
        h.max_speed = record.max_speed;
        h.wall_seconds = record.wall_seconds;
        if let Some(ms) = membrane {
            h.present = ms.capsules;
            self.note_health(ms.max_volume_drift, ms.min_gap);
        }
        if let Some(w) = watch {
            let h = &mut self.header;
            h.clog = match w.state() {
                ClogState::Undecided => ClogCode::Undecided,
                ClogState::Evacuated => ClogCode::Evacuated,
                ClogState::Clogged => ClogCode::Clogged,
            } as u32;
            h.escapees = w.escapees() as u32;
            h.flow_throughs = w.flow_throughs();
            h.since_progress = w.since_progress();
            h.blocked = u32::from(w.blockages().last().is_some_and(|b| b.end_step.is_none()));
        }
        if let Some(rows) = capsules {
            self.set_rows(rows);
        }
        if self.due(record.step) {
            self.publish(record.step, RunPhase::Running)?;
        }
        Ok(())
    }

    /// Creates the observables service of run `run_id` for a scene named `scene` with
    /// `capsules` capsules (rows), sampled every `every` steps (0: only the start and the end);
    /// `clock`, the clock of the run's clog criterion if it has one, is published as the
    /// service's `clogsim-clog-clock` attribute (the unit of τ in the header).
    pub fn create(
        node: &Node<S>,
        run_id: u64,
        scene: &str,
        capsules: usize,
        total_steps: u64,
        every: u64,
        clock: Option<ClogClock>,
    ) -> Result<ObservablesPort<S>, RunError> {
        let service = create_observables_service(node, run_id, clock.map(ClogClock::name))?;
        let len = capsules * CAPSULE_COLUMNS;
        let publisher = service
            .publisher_builder()
            .initial_max_slice_len(len.max(1))
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| service_error("create publisher")(format!("{e:?}")))?;
        let mut header = ObservablesHeader::new(run_id, scene, std::process::id(), total_steps);
        header.initial_capsules = capsules as u32;
        header.present = capsules as u32;
        Ok(ObservablesPort {
            publisher,
            header,
            rows: vec![f64::NAN; len],
            every,
            last: None,
            health_sent: false,
        })
    }

    /// Whether a sample is due at `step`.
    pub fn due(&self, step: u64) -> bool {
        self.every > 0 && step % self.every == 0
    }

    /// Hands the latest sample to observers that joined since the last one (call it while
    /// waiting; cheap).
    pub fn serve_late_joiners(&self) {
        let _ = self.publisher.update_connections();
    }

    /// Takes the per-capsule rows of the latest record (original index order; absent capsules
    /// are NaN), sent with the next sample.
    pub fn set_rows(&mut self, capsules: &[CapsuleObservables]) {
        for (row, o) in self.rows.chunks_mut(CAPSULE_COLUMNS).zip(capsules) {
            row.copy_from_slice(&capsule_row(o));
        }
    }

    /// Adds a record's health figures: the next sample carries the largest volume drift and the
    /// smallest gap since the previous one.
    pub fn note_health(&mut self, max_volume_drift: f64, min_gap: f64) {
        let h = &mut self.header;
        if self.health_sent || h.max_volume_drift.is_nan() {
            h.max_volume_drift = max_volume_drift;
            h.min_gap = min_gap;
            self.health_sent = false;
        } else {
            h.max_volume_drift = h.max_volume_drift.max(max_volume_drift);
            h.min_gap = h.min_gap.min(min_gap);
        }
    }

    /// Publishes a sample of `step` in `phase` with the header and rows set so far.
    pub fn publish(&mut self, step: u64, phase: RunPhase) -> Result<(), RunError> {
        let now = Instant::now();
        if let Some((t, s)) = self.last
            && step > s
        {
            let dt = now.duration_since(t).as_secs_f64();
            if dt > 0.0 {
                self.header.steps_per_second = (step - s) as f64 / dt;
            }
        }
        if self.last.is_none_or(|(_, s)| step != s) {
            self.last = Some((now, step));
        }
        self.header.header.step = step;
        self.header.time = step as f64;
        self.header.phase = phase as u32;
        let sample = self
            .publisher
            .loan_slice_uninit(self.rows.len())
            .map_err(|e| service_error("loan")(format!("{e:?}")))?;
        let mut sample = sample;
        *sample.user_header_mut() = self.header;
        let sample = sample.write_from_slice(&self.rows);
        sample
            .send()
            .map_err(|e| service_error("send")(format!("{e:?}")))?;
        self.health_sent = true;
        Ok(())
    }
}

/// The observables row of one capsule, in [`protocol::observables::CapsuleColumn`] order.
fn capsule_row(o: &CapsuleObservables) -> [f64; CAPSULE_COLUMNS] {
    [
        o.centroid[0],
        o.centroid[1],
        o.centroid[2],
        o.velocity[0],
        o.velocity[1],
        o.velocity[2],
        o.taylor_deformation,
        o.inclination,
        o.semi_axes[0],
        o.semi_axes[1],
        o.semi_axes[2],
        o.volume_drift,
    ]
}
