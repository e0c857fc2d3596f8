//! Message layouts exchanged over iceoryx2: fixed-layout `#[repr(C)]` structures, sent zero-copy.
//!
//! Every message starts with a [`Header`] that the receiver checks (magic, protocol version,
//! message kind, run id); a mismatch is an error, never a silent misread. All integers and
//! floats are little-endian native x86-64/aarch64 values; offsets are those of `#[repr(C)]`.

use iceoryx2::prelude::ZeroCopySend;

/// "CLOGSIM\0" read as a little-endian u64: identifies clogsim messages.
pub const MAGIC: u64 = u64::from_le_bytes(*b"CLOGSIM\0");

/// Version of this contract. Bump it on any change of a layout or of the step sequence.
pub const PROTOCOL_VERSION: u32 = 1;

/// The iceoryx2 version every participant must use (iceoryx2 requires an exact match).
pub const ICEORYX2_VERSION: &str = "0.10.0";

/// What a message is.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MessageKind {
    /// The effective scene as TOML text (coordinator → participants).
    Scene = 1,
    /// A command (coordinator → participant).
    Command = 2,
    /// A fluid status report (fluid → coordinator).
    FluidStatus = 3,
    /// A fluid field snapshot (fluid → coordinator).
    FluidFields = 4,
}

/// Common header of every message. Layout: magic u64 @0, version u32 @8, kind u32 @12,
/// run_id u64 @16, step u64 @24; 32 bytes.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("clogsim::Header")]
pub struct Header {
    /// Always [`MAGIC`].
    pub magic: u64,
    /// [`PROTOCOL_VERSION`] of the sender.
    pub version: u32,
    /// [`MessageKind`] as u32.
    pub kind: u32,
    /// Run id of the simulation the message belongs to.
    pub run_id: u64,
    /// Time step the message refers to.
    pub step: u64,
}

/// A header that failed its check.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HeaderError {
    /// Not a clogsim message at all.
    #[error("not a clogsim message (magic {found:#018x}, expected {MAGIC:#018x})")]
    Magic {
        /// Magic found.
        found: u64,
    },
    /// Another protocol version.
    #[error(
        "protocol version {found} received, this participant speaks version {PROTOCOL_VERSION}"
    )]
    Version {
        /// Version found.
        found: u32,
    },
    /// Another message kind than the service carries.
    #[error("message kind {found} received where kind {expected} was expected")]
    Kind {
        /// Kind found.
        found: u32,
        /// Kind expected.
        expected: u32,
    },
    /// A message of another run.
    #[error("message of run {found:016x} received, this is run {expected:016x}")]
    Run {
        /// Run id found.
        found: u64,
        /// Run id expected.
        expected: u64,
    },
}

impl Header {
    /// A header for a message of `kind` in run `run_id` at `step`.
    pub fn new(kind: MessageKind, run_id: u64, step: u64) -> Header {
        Header {
            magic: MAGIC,
            version: PROTOCOL_VERSION,
            kind: kind as u32,
            run_id,
            step,
        }
    }

    /// Checks magic, version, kind and run id.
    pub fn check(&self, kind: MessageKind, run_id: u64) -> Result<(), HeaderError> {
        if self.magic != MAGIC {
            return Err(HeaderError::Magic { found: self.magic });
        }
        if self.version != PROTOCOL_VERSION {
            return Err(HeaderError::Version {
                found: self.version,
            });
        }
        if self.kind != kind as u32 {
            return Err(HeaderError::Kind {
                found: self.kind,
                expected: kind as u32,
            });
        }
        if self.run_id != run_id {
            return Err(HeaderError::Run {
                found: self.run_id,
                expected: run_id,
            });
        }
        Ok(())
    }
}

/// What a command asks for.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Advance until `target_step` (absolute), then report.
    Advance = 1,
    /// Stop: report `Stopped` and exit.
    Stop = 2,
}

/// `Command::flags` bit: publish a field snapshot when `target_step` is reached.
pub const FLAG_SEND_FIELDS: u32 = 1;

/// Coordinator → participant. Layout: header @0 (32 B), action u32 @32, flags u32 @36,
/// target_step u64 @40, sequence u64 @48; 56 bytes.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("clogsim::Command")]
pub struct Command {
    /// Header, kind [`MessageKind::Command`]; `step` = the coordinator's current step.
    pub header: Header,
    /// [`Action`] as u32.
    pub action: u32,
    /// Bit set of `FLAG_*`.
    pub flags: u32,
    /// Absolute step to reach (for `Advance`).
    pub target_step: u64,
    /// Increasing number of this command, echoed in the status that answers it.
    pub sequence: u64,
}

/// State of a participant in a status report.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParticipantState {
    /// Ports are open; waiting for the scene.
    Hello = 1,
    /// The scene is loaded; ready for commands.
    Ready = 2,
    /// Still computing towards the target (a heartbeat, sent about twice a second).
    Running = 3,
    /// The target step of the last command was reached.
    Advanced = 4,
    /// Stopped on command; the participant exits.
    Stopped = 5,
    /// Failed; `message` says why. The participant exits.
    Failed = 6,
}

impl ParticipantState {
    /// The state of a raw u32, if valid.
    pub fn from_u32(v: u32) -> Option<ParticipantState> {
        use ParticipantState::*;
        [Hello, Ready, Running, Advanced, Stopped, Failed]
            .into_iter()
            .find(|s| *s as u32 == v)
    }
}

/// Length of the text field of a status.
pub const MESSAGE_LEN: usize = 256;

/// Fluid → coordinator. Layout: header @0 (32 B), state u32 @32, threads u32 @36,
/// sequence u64 @40, fluid_nodes u64 @48, mass f64 @56, max_speed f64 @64, flow_rate f64 @72,
/// compute_seconds f64 @80, message [u8; 256] @88 (UTF-8, NUL-padded); 344 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("clogsim::FluidStatus")]
pub struct FluidStatus {
    /// Header, kind [`MessageKind::FluidStatus`]; `step` = steps completed.
    pub header: Header,
    /// [`ParticipantState`] as u32.
    pub state: u32,
    /// Compute threads in use.
    pub threads: u32,
    /// Sequence number of the command this answers (0 before any command).
    pub sequence: u64,
    /// Fluid nodes updated per step.
    pub fluid_nodes: u64,
    /// M = Σρ over fluid nodes (valid in `Advanced`).
    pub mass: f64,
    /// max |u| over fluid nodes (valid in `Advanced`).
    pub max_speed: f64,
    /// Q = (1/L) Σ u_z over fluid nodes: mean flow rate through a cross-section (valid in `Advanced`).
    pub flow_rate: f64,
    /// Seconds spent stepping since the previous status.
    pub compute_seconds: f64,
    /// Error text for `Failed`, otherwise empty.
    pub message: [u8; MESSAGE_LEN],
}

impl Default for FluidStatus {
    fn default() -> Self {
        FluidStatus {
            header: Header::default(),
            state: 0,
            threads: 0,
            sequence: 0,
            fluid_nodes: 0,
            mass: 0.0,
            max_speed: 0.0,
            flow_rate: 0.0,
            compute_seconds: 0.0,
            message: [0; MESSAGE_LEN],
        }
    }
}

/// Copies `text` into a fixed NUL-padded buffer, cut at a character boundary.
pub fn encode_message(text: &str) -> [u8; MESSAGE_LEN] {
    let mut out = [0u8; MESSAGE_LEN];
    let mut end = text.len().min(MESSAGE_LEN);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&text.as_bytes()[..end]);
    out
}

/// The text of a NUL-padded buffer (invalid UTF-8 replaced).
pub fn decode_message(buf: &[u8]) -> String {
    let end = buf.iter().position(|b| *b == 0).unwrap_or(buf.len());
    String::from_utf8_lossy(&buf[..end]).into_owned()
}

/// User header of a field snapshot, whose payload is `[f64]` with (uₓ, u_y, u_z, ρ) per node,
/// nodes in (z, y, x) order (x fastest). Layout: header @0 (32 B), nx u32 @32, ny u32 @36,
/// nz u32 @40, components u32 @44; 48 bytes.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("clogsim::FieldHeader")]
pub struct FieldHeader {
    /// Header, kind [`MessageKind::FluidFields`]; `step` = the step of the fields.
    pub header: Header,
    /// Nodes along x.
    pub nx: u32,
    /// Nodes along y.
    pub ny: u32,
    /// Nodes along z.
    pub nz: u32,
    /// Values per node (4: uₓ, u_y, u_z, ρ).
    pub components: u32,
}

/// Values per node in a field snapshot.
pub const FIELD_COMPONENTS: u32 = 4;

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    /// The documented byte offsets are the real ones (other-language participants rely on them).
    #[test]
    fn layouts_match_the_documentation() {
        assert_eq!(size_of::<Header>(), 32);
        assert_eq!(offset_of!(Header, run_id), 16);
        assert_eq!(offset_of!(Header, step), 24);
        assert_eq!(size_of::<Command>(), 56);
        assert_eq!(offset_of!(Command, target_step), 40);
        assert_eq!(offset_of!(FluidStatus, mass), 56);
        assert_eq!(offset_of!(FluidStatus, message), 88);
        assert_eq!(size_of::<FluidStatus>(), 344);
        assert_eq!(size_of::<FieldHeader>(), 48);
    }

    #[test]
    fn header_check_names_the_mismatch() {
        let h = Header::new(MessageKind::Command, 7, 3);
        assert!(h.check(MessageKind::Command, 7).is_ok());
        assert_eq!(
            h.check(MessageKind::Command, 8),
            Err(HeaderError::Run {
                found: 7,
                expected: 8
            })
        );
        assert!(matches!(
            h.check(MessageKind::Scene, 7),
            Err(HeaderError::Kind { .. })
        ));
        let mut old = h;
        old.version = 0;
        let e = old.check(MessageKind::Command, 7).unwrap_err();
        assert!(e.to_string().contains("version 0"), "{e}");
        let mut alien = h;
        alien.magic = 1;
        assert!(matches!(
            alien.check(MessageKind::Command, 7),
            Err(HeaderError::Magic { .. })
        ));
    }

    #[test]
    fn messages_round_trip_and_cut_at_char_boundaries() {
        assert_eq!(
            decode_message(&encode_message("unstable at step 5")),
            "unstable at step 5"
        );
        let long = "é".repeat(200);
        let d = decode_message(&encode_message(&long));
        assert!(d.len() <= MESSAGE_LEN && d.chars().all(|c| c == 'é'));
    }
}
