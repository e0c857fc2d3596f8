//! What every participant's status message has, for the participant that sends it and the
//! coordinator (or an observer) that reads it: [`FluidStatus`] and [`MembraneStatus`]
//! (docs/PROTOCOL.md, "Layouts"). A participant of another kind would add its own.

use std::fmt::Debug;

use iceoryx2::prelude::ZeroCopySend;

use crate::messages::{
    FluidStatus, Header, MembraneStatus, MessageKind, ParticipantState, decode_message,
    encode_message,
};

/// A status message: a [`Header`] of kind [`Self::KIND`], a [`ParticipantState`], the sequence
/// number of the command it answers, and a text.
pub trait StatusMessage: Debug + Copy + Default + ZeroCopySend + 'static {
    /// The kind its header carries.
    const KIND: MessageKind;
    /// The sender's role in service names and messages: `fluid`, `membrane`.
    const ROLE: &'static str;
    /// The header.
    fn header(&self) -> &Header;
    /// The header, whose `step` a sender fills in (the rest is set on sending).
    fn header_mut(&mut self) -> &mut Header;
    /// The [`ParticipantState`] reported, as its raw u32 (a receiver checks it).
    fn state(&self) -> u32;
    /// Sets the [`ParticipantState`] reported.
    fn set_state(&mut self, state: ParticipantState);
    /// Sequence number of the command this answers (0 before any command).
    fn sequence(&self) -> u64;
    /// The text: `hello`'s name and version, `failed`'s reason.
    fn message(&self) -> String;
    /// Sets the text (cut at the field's length, see [`encode_message`]).
    fn set_message(&mut self, text: &str);
}

macro_rules! status_message {
    ($ty:ty, $kind:expr, $role:literal) => {
        impl StatusMessage for $ty {
            const KIND: MessageKind = $kind;
            const ROLE: &'static str = $role;
            fn header(&self) -> &Header {
                &self.header
            }
            fn header_mut(&mut self) -> &mut Header {
                &mut self.header
            }
            fn state(&self) -> u32 {
                self.state
            }
            fn set_state(&mut self, state: ParticipantState) {
                self.state = state as u32;
            }
            fn sequence(&self) -> u64 {
                self.sequence
            }
            fn message(&self) -> String {
                decode_message(&self.message)
            }
            fn set_message(&mut self, text: &str) {
                self.message = encode_message(text);
            }
        }
    };
}

status_message!(FluidStatus, MessageKind::FluidStatus, "fluid");
status_message!(MembraneStatus, MessageKind::MembraneStatus, "membrane");

#[cfg(test)]
mod tests {
    use super::*;

    fn round_trip<St: StatusMessage>() {
        let mut s = St::default();
        s.set_state(ParticipantState::Failed);
        s.set_message("unstable at step 12: capsule 3");
        s.header_mut().step = 12;
        assert_eq!(s.state(), ParticipantState::Failed as u32);
        assert_eq!(s.message(), "unstable at step 12: capsule 3");
        assert_eq!(s.header().step, 12);
        assert_eq!(s.sequence(), 0);
    }

    #[test]
    fn both_status_messages_carry_state_text_and_step() {
        round_trip::<FluidStatus>();
        round_trip::<MembraneStatus>();
        assert_eq!(FluidStatus::ROLE, "fluid");
        assert_eq!(MembraneStatus::KIND, MessageKind::MembraneStatus);
    }
}
