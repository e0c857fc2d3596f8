//! The coordinator's side of the fluid services: creates them, hands over the scene, sends
//! commands and waits — blocking on the iceoryx2 event, never spinning — for the answers,
//! while watching the participant for death and silence.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use protocol::messages::{
    Action, Command, FIELD_COMPONENTS, FieldHeader, FluidStatus, Header, MessageKind,
    ParticipantState, decode_message,
};
use protocol::services::{EVENT_MESSAGE, FluidServices, ServiceError, Side};

use super::RunError;
use super::peer::Peer;

/// How long one blocking wait lasts before the participant's liveness is checked again.
const POLL: Duration = Duration::from_millis(100);

fn svc<E: std::fmt::Debug>(service: &'static str, action: &'static str) -> impl Fn(E) -> RunError {
    move |e| {
        RunError::Service(ServiceError::Iceoryx {
            service: service.into(),
            action,
            detail: format!("{e:?}"),
        })
    }
}

/// Coordinator-side ports of the fluid services.
pub struct FluidLink<S: iceoryx2::service::Service> {
    run_id: u64,
    // Keeps the services alive for the whole run.
    _services: FluidServices<S>,
    scene: Publisher<S, [u8], Header>,
    command: Publisher<S, Command, ()>,
    status: Subscriber<S, FluidStatus, ()>,
    fields: Subscriber<S, [f64], FieldHeader>,
    wake_fluid: Notifier<S>,
    wake_me: Listener<S>,
    sequence: u64,
    /// Seconds of silence after which the participant is declared hung.
    pub stall_timeout: Duration,
    /// Last step the participant reported (for diagnoses).
    pub last_step: u64,
}

impl<S: iceoryx2::service::Service> FluidLink<S> {
    /// Creates the run's fluid services and the coordinator's ports.
    pub fn create(
        node: &Node<S>,
        run_id: u64,
        scene_len: usize,
        stall_timeout: Duration,
    ) -> Result<Self, RunError> {
        let services = FluidServices::<S>::new(node, run_id, Side::Create)?;
        let scene = services
            .scene
            .publisher_builder()
            .initial_max_slice_len(scene_len.max(1))
            .create()
            .map_err(svc("scene", "create publisher"))?;
        let command = services
            .command
            .publisher_builder()
            .create()
            .map_err(svc("fluid/command", "create publisher"))?;
        let status = services
            .status
            .subscriber_builder()
            .create()
            .map_err(svc("fluid/status", "create subscriber"))?;
        let fields = services
            .fields
            .subscriber_builder()
            .create()
            .map_err(svc("fluid/fields", "create subscriber"))?;
        let wake_fluid = services
            .fluid_wake
            .notifier_builder()
            .default_event_id(EventId::new(EVENT_MESSAGE))
            .create()
            .map_err(svc("fluid/wake", "create notifier"))?;
        let wake_me = services
            .coordinator_wake
            .listener_builder()
            .create()
            .map_err(svc("coordinator/wake", "create listener"))?;
        Ok(FluidLink {
            run_id,
            _services: services,
            scene,
            command,
            status,
            fields,
            wake_fluid,
            wake_me,
            sequence: 0,
            stall_timeout,
            last_step: 0,
        })
    }

    /// Publishes the scene text (the participant has said hello, so it is subscribed).
    pub fn send_scene(&mut self, toml: &str) -> Result<(), RunError> {
        let bytes = toml.as_bytes();
        let mut sample = self
            .scene
            .loan_slice_uninit(bytes.len())
            .map_err(svc("scene", "loan"))?;
        *sample.user_header_mut() = Header::new(MessageKind::Scene, self.run_id, 0);
        sample
            .write_from_slice(bytes)
            .send()
            .map_err(svc("scene", "send"))?;
        self.wake_fluid
            .notify()
            .map_err(svc("fluid/wake", "notify"))?;
        Ok(())
    }

    /// Sends a command; returns its sequence number.
    pub fn send_command(
        &mut self,
        action: Action,
        target_step: u64,
        flags: u32,
    ) -> Result<u64, RunError> {
        self.sequence += 1;
        let cmd = Command {
            header: Header::new(MessageKind::Command, self.run_id, self.last_step),
            action: action as u32,
            flags,
            target_step,
            sequence: self.sequence,
        };
        self.command
            .send_copy(cmd)
            .map_err(svc("fluid/command", "send"))?;
        self.wake_fluid
            .notify()
            .map_err(svc("fluid/wake", "notify"))?;
        Ok(self.sequence)
    }

    /// Waits for a status in state `want` (answering `sequence`, if given), handling heartbeats
    /// with `on_heartbeat(step)`. Fails if the participant reports failure, dies, or is silent
    /// for longer than the stall timeout.
    pub fn wait_for(
        &mut self,
        peer: &mut Peer,
        want: ParticipantState,
        sequence: Option<u64>,
        timeout: Option<Duration>,
        mut on_heartbeat: impl FnMut(u64),
    ) -> Result<FluidStatus, RunError> {
        let mut heard = Instant::now();
        let limit = timeout.unwrap_or(self.stall_timeout);
        loop {
            while let Some(sample) = self
                .status
                .receive()
                .map_err(svc("fluid/status", "receive"))?
            {
                let s = *sample.payload();
                drop(sample);
                s.header
                    .check(MessageKind::FluidStatus, self.run_id)
                    .map_err(|source| RunError::Protocol {
                        peer: peer.name().to_owned(),
                        source,
                    })?;
                heard = Instant::now();
                self.last_step = s.header.step;
                match ParticipantState::from_u32(s.state) {
                    Some(ParticipantState::Failed) => {
                        return Err(RunError::PeerFailed {
                            peer: peer.name().to_owned(),
                            step: s.header.step,
                            message: decode_message(&s.message),
                        });
                    }
                    Some(ParticipantState::Running) => on_heartbeat(s.header.step),
                    Some(state) if state == want && sequence.is_none_or(|q| q == s.sequence) => {
                        return Ok(s);
                    }
                    Some(_) => {}
                    None => {
                        return Err(RunError::PeerFailed {
                            peer: peer.name().to_owned(),
                            step: s.header.step,
                            message: format!("sent an unknown state {}", s.state),
                        });
                    }
                }
            }
            if let Some(how) = peer.ended() {
                return Err(RunError::PeerDied {
                    peer: peer.name().to_owned(),
                    pid: peer.pid(),
                    step: self.last_step,
                    how,
                });
            }
            if heard.elapsed() > limit {
                peer.kill();
                return Err(RunError::PeerSilent {
                    peer: peer.name().to_owned(),
                    pid: peer.pid(),
                    seconds: limit.as_secs_f64(),
                    step: self.last_step,
                });
            }
            self.wake_me
                .timed_wait(|_| {}, POLL)
                .map_err(svc("coordinator/wake", "wait"))?;
        }
    }

    /// Takes the field snapshot of `step` (sent before the status that announced it), and
    /// passes its dimensions and values to `consume`.
    pub fn take_fields(
        &mut self,
        step: u64,
        consume: impl FnOnce([usize; 3], &[f64]) -> Result<(), RunError>,
    ) -> Result<(), RunError> {
        let sample = self
            .fields
            .receive()
            .map_err(svc("fluid/fields", "receive"))?
            .ok_or_else(|| RunError::Missing {
                what: format!("field snapshot of step {step}"),
            })?;
        let h = *sample.user_header();
        h.header
            .check(MessageKind::FluidFields, self.run_id)
            .map_err(|source| RunError::Protocol {
                peer: "fluid-proc".into(),
                source,
            })?;
        let dims = [h.nx as usize, h.ny as usize, h.nz as usize];
        let expect = FIELD_COMPONENTS as usize * dims[0] * dims[1] * dims[2];
        if h.header.step != step
            || h.components != FIELD_COMPONENTS
            || sample.payload().len() != expect
        {
            return Err(RunError::Missing {
                what: format!(
                    "field snapshot of step {step} (got step {}, {} components, {} values, expected {expect})",
                    h.header.step,
                    h.components,
                    sample.payload().len()
                ),
            });
        }
        consume(dims, sample.payload())
    }
}
