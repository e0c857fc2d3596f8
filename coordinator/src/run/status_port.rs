//! Receiving participants' status reports: header checks, failures, heartbeats and the time a
//! participant was last heard of — the same for the fluid and the membrane.

use std::time::Instant;

use iceoryx2::port::subscriber::Subscriber;
use protocol::messages::ParticipantState;
use protocol::services::ServiceError;
use protocol::status_message::StatusMessage;

use super::RunError;
use super::peer::Peer;

/// One received report.
pub enum Report<M> {
    /// A heartbeat at this step.
    Heartbeat(u64),
    /// Any other state.
    Status(ParticipantState, M),
}

/// The coordinator's subscriber of one participant's status.
pub struct StatusPort<S: iceoryx2::service::Service, M: StatusMessage> {
    run_id: u64,
    service: &'static str,
    subscriber: Subscriber<S, M, ()>,
    /// When the participant was last heard of.
    pub heard: Instant,
    /// The last step it reported.
    pub last_step: u64,
}

impl<S: iceoryx2::service::Service, M: StatusMessage> StatusPort<S, M> {
    /// Wraps a subscriber of service `service` (for messages).
    pub fn new(run_id: u64, service: &'static str, subscriber: Subscriber<S, M, ()>) -> Self {
        StatusPort {
            run_id,
            service,
            subscriber,
            heard: Instant::now(),
            last_step: 0,
        }
    }

    /// The next report, if one is waiting. A `Failed` report or a bad header is an error that
    /// names `peer`.
    pub fn poll(&mut self, peer: &Peer) -> Result<Option<Report<M>>, RunError> {
        let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| RunError::Service(ServiceError::iceoryx(self.service, "receive", e)))?
        else {
            return Ok(None);
        };
        let s = *sample.payload();
        drop(sample);
        s.header()
            .check(M::KIND, self.run_id)
            .map_err(|source| RunError::Protocol {
                peer: peer.name().to_owned(),
                source,
            })?;
        self.heard = Instant::now();
        self.last_step = s.header().step;
        match ParticipantState::from_u32(s.state()) {
            Some(ParticipantState::Failed) => Err(RunError::PeerFailed {
                peer: peer.name().to_owned(),
                step: s.header().step,
                message: s.message(),
            }),
            Some(ParticipantState::Running) => Ok(Some(Report::Heartbeat(s.header().step))),
            Some(state) => Ok(Some(Report::Status(state, s))),
            None => Err(RunError::PeerFailed {
                peer: peer.name().to_owned(),
                step: s.header().step,
                message: format!("sent an unknown state {}", s.state()),
            }),
        }
    }
}
