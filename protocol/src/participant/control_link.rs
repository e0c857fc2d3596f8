//! A participant's control channel to the coordinator (docs/PROTOCOL.md, "Services"): its
//! status publisher and the coordinator's wake-up notifier (status out), its own wake-up listener
//! and the command subscriber (commands in), and how it notices that the coordinator is gone.
//! The same for every participant; only the status message differs
//! ([`StatusMessage`]).

use std::fmt::Debug;
use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};

use super::{Liveness, wait_for_wake};
use crate::messages::{Command, Header, HeaderError, MessageKind, ParticipantState};
use crate::services::{EVENT_MESSAGE, ServiceError};
use crate::status_message::StatusMessage;

/// Why the control channel failed.
#[derive(Debug, thiserror::Error)]
pub enum ControlError {
    /// An iceoryx2 port could not be created or used.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// A command failed its header check (another run's, or not a command).
    #[error("bad command message: {0}")]
    Command(HeaderError),
}

/// The control channel of a participant whose status message is `St`.
pub struct ControlLink<S: iceoryx2::service::Service, St: StatusMessage> {
    run_id: u64,
    status: Publisher<S, St, ()>,
    notifier: Notifier<S>,
    listener: Listener<S>,
    commands: Subscriber<S, Command, ()>,
    liveness: Liveness,
}

/// The iceoryx2 error of `action` on the service `<role>/<port>` (`role` = `None`: the
/// coordinator's) as a [`ServiceError`]. Nothing is allocated unless the call failed: `send`,
/// `wait` and `command` run every time step.
fn port_error<E: Debug>(
    role: Option<&'static str>,
    port: &'static str,
    action: &'static str,
) -> impl FnOnce(E) -> ServiceError {
    move |e| {
        ServiceError::iceoryx(
            format!("{}/{port}", role.unwrap_or("coordinator")),
            action,
            e,
        )
    }
}

impl<S: iceoryx2::service::Service, St: StatusMessage> ControlLink<S, St> {
    /// Opens the four ports on the run's services: a publisher on `status`, a subscriber on
    /// `command`, a listener on the participant's own wake-up event `own_wake`, and a notifier
    /// (event id [`EVENT_MESSAGE`]) on `coordinator_wake`.
    pub fn open(
        run_id: u64,
        status: &publish_subscribe::PortFactory<S, St, ()>,
        command: &publish_subscribe::PortFactory<S, Command, ()>,
        own_wake: &event::PortFactory<S>,
        coordinator_wake: &event::PortFactory<S>,
        liveness: Liveness,
    ) -> Result<Self, ServiceError> {
        let role = St::ROLE;
        Ok(ControlLink {
            run_id,
            status: status.publisher_builder().create().map_err(port_error(
                Some(role),
                "status",
                "create publisher",
            ))?,
            notifier: coordinator_wake
                .notifier_builder()
                .default_event_id(EventId::new(EVENT_MESSAGE))
                .create()
                .map_err(port_error(None, "wake", "create notifier"))?,
            listener: own_wake.listener_builder().create().map_err(port_error(
                Some(role),
                "wake",
                "create listener",
            ))?,
            commands: command.subscriber_builder().create().map_err(port_error(
                Some(role),
                "command",
                "create subscriber",
            ))?,
            liveness,
        })
    }

    /// Publishes a status of `state` (after `fill` has set the step and the figures; the header's
    /// kind and run id are set here) and wakes the coordinator.
    pub fn send(
        &self,
        state: ParticipantState,
        fill: impl FnOnce(&mut St),
    ) -> Result<(), ServiceError> {
        let mut s = St::default();
        s.set_state(state);
        fill(&mut s);
        let step = s.header_mut().step;
        *s.header_mut() = Header::new(St::KIND, self.run_id, step);
        self.status
            .send_copy(s)
            .map_err(port_error(Some(St::ROLE), "status", "send"))?;
        self.notifier
            .notify()
            .map_err(port_error(None, "wake", "notify"))?;
        Ok(())
    }

    /// The `hello` of the handshake: the participant's `name` and `version` in its message
    /// (recorded in the results as the component's version).
    pub fn hello(&self, name: &str, version: &str) -> Result<(), ServiceError> {
        let text = crate::hello::Hello::ours(name, version).to_string();
        self.send(ParticipantState::Hello, |s| s.set_message(&text))
    }

    /// Best effort: a `failed` status at `step` with the reason `text`, so that the coordinator
    /// can say why the participant stopped (nothing to do if even that fails).
    pub fn report_failure(&self, step: u64, text: &str) {
        let _ = self.send(ParticipantState::Failed, |s| {
            s.header_mut().step = step;
            s.set_message(text);
        });
    }

    /// Blocks until woken or `timeout` passes (an interrupting signal counts as a wake-up).
    pub fn wait(&self, timeout: Duration) -> Result<(), ServiceError> {
        wait_for_wake(&self.listener, timeout).map_err(port_error(Some(St::ROLE), "wake", "wait"))
    }

    /// The next command of this run, header-checked; `None` when none is waiting.
    pub fn command(&self) -> Result<Option<Command>, ControlError> {
        let Some(sample) =
            self.commands
                .receive()
                .map_err(port_error(Some(St::ROLE), "command", "receive"))?
        else {
            return Ok(None);
        };
        let cmd = *sample.payload();
        drop(sample);
        cmd.header
            .check(MessageKind::Command, self.run_id)
            .map_err(ControlError::Command)?;
        Ok(Some(cmd))
    }

    /// `Err` with the reason when the coordinator cancelled the participant or is gone.
    pub fn alive(&self) -> Result<(), String> {
        self.liveness.check()
    }

    /// The participant's wake-up listener (for [`super::receive_scene`]).
    pub fn listener(&self) -> &Listener<S> {
        &self.listener
    }

    /// How the participant notices that the coordinator is gone.
    pub fn liveness(&self) -> &Liveness {
        &self.liveness
    }
}
