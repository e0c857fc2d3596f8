//! The participants of a run as the time loop drives them: the fluid, the membrane if the scene
//! has capsules, the coordinator's fluid-side ports and the observables port, which is served
//! whenever the coordinator waits. The handshake, requests to both, and the stop at the end.

use std::time::Duration;

use protocol::messages::{Action, FLAG_SEND_FIELDS, ParticipantState};

use crate::output::ResultsFile;

use super::RunError;
use super::fluid_link::FluidLink;
use super::observables_port::ObservablesPort;
use super::supervise::{
    FluidParticipant, MembraneParticipant, accept_hello, finish_both, wait_both,
};

/// The run's participants and the coordinator's ends that every wait and request needs.
pub(super) struct ParticipantSet<'a, S: iceoryx2::service::Service> {
    /// The fluid participant (always there).
    pub fluid: &'a mut FluidParticipant<S>,
    /// The membrane participant (`None`: a pure-fluid scene).
    pub membrane: &'a mut Option<MembraneParticipant<S>>,
    /// The coordinator's fluid-side ports: the scene, the fields, its own wake-up.
    pub link: &'a mut FluidLink<S>,
    /// The observables that external tools read; late joiners are served during waits.
    pub obs: &'a mut ObservablesPort<S>,
}

impl<S: iceoryx2::service::Service> ParticipantSet<'_, S> {
    /// The handshake (docs/PROTOCOL.md): waits up to `startup` for each participant's `hello`
    /// and checks it, records the participants, sends the scene and waits for `ready`. Returns
    /// `<name> <version>` of each participant.
    pub fn handshake(
        &mut self,
        results: &mut ResultsFile,
        toml: &str,
        startup: Duration,
    ) -> Result<Vec<String>, RunError> {
        self.fluid.expect(ParticipantState::Hello, None);
        if let Some(m) = self.membrane.as_mut() {
            m.expect(ParticipantState::Hello, None);
        }
        self.wait_serving(startup)?;
        let mut participants = vec![accept_hello(
            &mut self.fluid.peer,
            self.fluid.got.map(|s| s.message),
        )?];
        if let Some(m) = self.membrane.as_mut() {
            participants.push(accept_hello(&mut m.peer, m.got.map(|s| s.message))?);
        }
        results.set_attribute("participants", &participants.join("; "))?;
        self.link.send_scene(toml)?;
        self.fluid.expect(ParticipantState::Ready, None);
        self.fluid.wake()?;
        if let Some(m) = self.membrane.as_mut() {
            m.expect(ParticipantState::Ready, None);
            m.wake()?;
        }
        self.wait_serving(startup)?;
        Ok(participants)
    }

    /// Waits up to `limit` for the expected status of the fluid and (if any) the membrane,
    /// serving observers that join meanwhile.
    pub fn wait_serving(&mut self, limit: Duration) -> Result<(), RunError> {
        self.wait_reporting(limit, |_| {})
    }

    /// [`Self::wait_serving`], handing each heartbeat's step (a participant still working
    /// towards its target) to `on_heartbeat`.
    pub fn wait_reporting(
        &mut self,
        limit: Duration,
        on_heartbeat: impl FnMut(u64),
    ) -> Result<(), RunError> {
        let obs = &*self.obs;
        wait_both(
            self.fluid,
            self.membrane,
            &self.link.wake_me,
            limit,
            &|| obs.serve_late_joiners(),
            on_heartbeat,
        )
    }

    /// Sends `action` for `step` (no flags) to the fluid, then to the membrane if any, and
    /// waits up to `limit` for both to answer ([`Self::wait_serving`]).
    pub fn request_both(
        &mut self,
        action: Action,
        step: u64,
        limit: Duration,
    ) -> Result<(), RunError> {
        self.fluid.send(action, step, 0)?;
        if let Some(m) = self.membrane.as_mut() {
            m.send(action, step, 0)?;
        }
        self.wait_serving(limit)
    }

    /// The fluid fields of `step`, which the fluid has already reached, written into
    /// `results`: an advance by zero steps with [`FLAG_SEND_FIELDS`] makes the fluid publish
    /// them again (the membrane is not asked).
    pub fn write_fields_again(
        &mut self,
        results: &mut ResultsFile,
        step: u64,
        limit: Duration,
    ) -> Result<(), RunError> {
        self.fluid.send(Action::Advance, step, FLAG_SEND_FIELDS)?;
        wait_both(
            self.fluid,
            &mut None,
            &self.link.wake_me,
            limit,
            &|| {},
            |_| {},
        )?;
        self.link.take_fields(step, |dims, values| {
            Ok(results.write_fields(step, dims, values)?)
        })
    }

    /// The end of a run: sends `stop` at `step`, waits up to 10 s for `stopped`, and gives each
    /// process 10 s more to exit (then kills it).
    pub fn stop(&mut self, step: u64) -> Result<(), RunError> {
        self.request_both(Action::Stop, step, Duration::from_secs(10))?;
        finish_both(self.fluid, self.membrane, Duration::from_secs(10));
        Ok(())
    }
}
