//! One supervised participant as the coordinator sees it: its process or thread, its command
//! port and wake-up, its status port — and waiting for several participants at once, blocking on
//! the coordinator's wake-up event (never spinning) while watching each for death and silence.

use std::time::Duration;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use protocol::messages::{Action, Command, Header, MessageKind, ParticipantState};
use protocol::services::ServiceError;
use protocol::status_message::StatusMessage;

use super::RunError;
use super::peer::Peer;
use super::status_port::{Report, StatusPort};

/// How long one blocking wait lasts before the participants' liveness is checked again.
const POLL: Duration = Duration::from_millis(100);

/// A participant under supervision.
pub struct Participant<S: iceoryx2::service::Service, M: StatusMessage> {
    /// Its process or thread.
    pub peer: Peer,
    /// Its status reports.
    pub status: StatusPort<S, M>,
    command: Publisher<S, Command, ()>,
    wake: Notifier<S>,
    run_id: u64,
    sequence: u64,
    want: Option<(ParticipantState, Option<u64>)>,
    /// The awaited status, once it came.
    pub got: Option<M>,
}

impl<S: iceoryx2::service::Service, M: StatusMessage> Participant<S, M> {
    /// Supervises `peer` through these ports.
    pub fn new(
        peer: Peer,
        status: StatusPort<S, M>,
        command: Publisher<S, Command, ()>,
        wake: Notifier<S>,
        run_id: u64,
    ) -> Self {
        Participant {
            peer,
            status,
            command,
            wake,
            run_id,
            sequence: 0,
            want: None,
            got: None,
        }
    }

    /// Wakes the participant (after publishing something for it).
    pub fn wake(&self) -> Result<(), RunError> {
        self.wake.notify().map_err(|e| {
            RunError::Service(ServiceError::iceoryx(
                format!("{} wake-up", self.peer.name()),
                "notify",
                e,
            ))
        })?;
        Ok(())
    }

    /// Sends a command and expects the status that answers it (`Advanced` or `Stopped`).
    pub fn send(&mut self, action: Action, target_step: u64, flags: u32) -> Result<(), RunError> {
        self.sequence += 1;
        let cmd = Command {
            header: Header::new(MessageKind::Command, self.run_id, self.status.last_step),
            action: action as u32,
            flags,
            target_step,
            sequence: self.sequence,
        };
        self.command.send_copy(cmd).map_err(|e| {
            RunError::Service(ServiceError::iceoryx(
                format!("{} command", self.peer.name()),
                "send",
                e,
            ))
        })?;
        self.wake()?;
        let (state, seq) = match action {
            Action::Advance | Action::Checkpoint | Action::Restore => {
                (ParticipantState::Advanced, Some(self.sequence))
            }
            Action::Stop => (ParticipantState::Stopped, None),
        };
        self.expect(state, seq);
        Ok(())
    }

    /// Expects a status in `state` (answering command `sequence`, if given).
    pub fn expect(&mut self, state: ParticipantState, sequence: Option<u64>) {
        self.want = Some((state, sequence));
        self.got = None;
    }
}

/// What [`wait_all`] needs of a participant, whatever its status type.
pub trait Awaited {
    /// Takes waiting reports; `true` once the expected status has come.
    fn pump(&mut self, on_heartbeat: &mut dyn FnMut(u64)) -> Result<bool, RunError>;
    /// Fails if the participant ended or has been silent for longer than `limit` (it is then
    /// killed).
    fn check(&mut self, limit: Duration) -> Result<(), RunError>;
}

impl<S: iceoryx2::service::Service, M: StatusMessage> Awaited for Participant<S, M> {
    fn pump(&mut self, on_heartbeat: &mut dyn FnMut(u64)) -> Result<bool, RunError> {
        if self.got.is_some() {
            return Ok(true);
        }
        while let Some(report) = self.status.poll(&self.peer)? {
            match report {
                Report::Heartbeat(step) => on_heartbeat(step),
                Report::Status(state, s) => {
                    if let Some((want, seq)) = self.want
                        && state == want
                        && seq.is_none_or(|q| q == s.sequence())
                    {
                        self.got = Some(s);
                        return Ok(true);
                    }
                }
            }
        }
        Ok(false)
    }

    fn check(&mut self, limit: Duration) -> Result<(), RunError> {
        if self.got.is_some() {
            // It answered (a participant that said `stopped` may be gone already).
            return Ok(());
        }
        if let Some(how) = self.peer.ended() {
            return Err(RunError::PeerDied {
                peer: self.peer.name().to_owned(),
                pid: self.peer.pid(),
                step: self.status.last_step,
                how,
            });
        }
        if self.status.heard.elapsed() > limit {
            self.peer.kill();
            return Err(RunError::PeerSilent {
                peer: self.peer.name().to_owned(),
                pid: self.peer.pid(),
                seconds: limit.as_secs_f64(),
                step: self.status.last_step,
            });
        }
        Ok(())
    }
}

/// Waits until every participant in `parts` has sent its expected status, blocking on the
/// coordinator's wake-up `wake`, calling `tick` at every wake-up (at least every 100 ms).
/// Heartbeats go to `on_heartbeat` (step). Fails with the first
/// participant that fails, dies or stays silent for longer than `limit`.
pub fn wait_all<S: iceoryx2::service::Service>(
    parts: &mut [&mut dyn Awaited],
    wake: &Listener<S>,
    limit: Duration,
    tick: &dyn Fn(),
    mut on_heartbeat: impl FnMut(u64),
) -> Result<(), RunError> {
    loop {
        tick();
        let mut done = true;
        for p in parts.iter_mut() {
            done &= p.pump(&mut on_heartbeat)?;
        }
        if done {
            return Ok(());
        }
        for p in parts.iter_mut() {
            p.check(limit)?;
        }
        protocol::participant::wait_for_wake(wake, POLL)
            .map_err(|e| RunError::Service(ServiceError::iceoryx("coordinator/wake", "wait", e)))?;
    }
}
