//! The coordinator's side of the fluid services: creates them, hands over the scene and takes
//! the field snapshots.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use protocol::messages::{
    Command, FIELD_COMPONENTS, FieldHeader, FluidStatus, Header, MessageKind,
};
use protocol::services::{EVENT_MESSAGE, FluidServices, ServiceError, Side};

use super::RunError;
use super::status_port::StatusPort;

pub(super) fn svc<E: std::fmt::Debug>(
    service: &'static str,
    action: &'static str,
) -> impl Fn(E) -> RunError {
    move |e| RunError::Service(ServiceError::iceoryx(service, action, e))
}

/// The coordinator's ports that drive the fluid participant (wrapped into a
/// [`super::participant::Participant`] once it is started).
pub struct FluidPorts<S: iceoryx2::service::Service> {
    /// Its status reports.
    pub status: StatusPort<S, FluidStatus>,
    /// Its commands.
    pub command: Publisher<S, Command, ()>,
    /// Its wake-up.
    pub wake: Notifier<S>,
}

/// Coordinator-side ports of the fluid services that are not the participant's own: the scene,
/// the field snapshots and the coordinator's wake-up.
pub struct FluidLink<S: iceoryx2::service::Service> {
    run_id: u64,
    // Keeps the services alive for the whole run.
    _services: FluidServices<S>,
    scene: Publisher<S, [u8], Header>,
    fields: Subscriber<S, [f64], FieldHeader>,
    /// Wakes the coordinator: any participant notifies it after publishing.
    pub wake_me: Listener<S>,
}

impl<S: iceoryx2::service::Service> FluidLink<S> {
    /// Creates the run's fluid services and the coordinator's ports.
    pub fn create(
        node: &Node<S>,
        run_id: u64,
        scene_len: usize,
    ) -> Result<(Self, FluidPorts<S>), RunError> {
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
        let wake = services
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
        let ports = FluidPorts {
            status: StatusPort::new(run_id, "fluid/status", status),
            command,
            wake,
        };
        Ok((
            FluidLink {
                run_id,
                _services: services,
                scene,
                fields,
                wake_me,
            },
            ports,
        ))
    }

    /// The run id.
    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// Publishes the scene text (history 1: participants that subscribed get it); the caller
    /// wakes the participants.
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
        Ok(())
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
