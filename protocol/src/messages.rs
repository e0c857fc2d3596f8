//! Message layouts exchanged over iceoryx2: fixed-layout `#[repr(C)]` structures, sent zero-copy.
//!
//! Every message starts with a [`Header`] that the receiver checks (magic, protocol version,
//! message kind, run id); a mismatch is an error, never a silent misread. All integers and
//! floats are little-endian native x86-64/aarch64 values; offsets are those of `#[repr(C)]`.

use iceoryx2::prelude::ZeroCopySend;

/// "CLOGSIM\0" read as a little-endian u64: identifies clogsim messages.
pub const MAGIC: u64 = u64::from_le_bytes(*b"CLOGSIM\0");

/// Version of this contract. Bump it on any change of a layout or of the step sequence.
pub const PROTOCOL_VERSION: u32 = 4;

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
    /// Membrane node positions and forces of one step (membrane → fluid).
    MembraneNodes = 5,
    /// Fluid velocities interpolated at the membrane nodes (fluid → membrane).
    FluidVelocities = 6,
    /// A membrane status report (membrane → coordinator).
    MembraneStatus = 7,
    /// Capsule node positions and velocities for output (membrane → coordinator).
    CapsuleSnapshot = 8,
    /// The triangles of one capsule's mesh (membrane → coordinator, once).
    Topology = 9,
    /// The capsules present, in array order (membrane → coordinator and observers; at the start
    /// and whenever capsules are removed).
    Roster = 10,
    /// Live observables of the run (coordinator → observers; [`crate::observables`]).
    Observables = 11,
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
        "protocol version {found} received, version {PROTOCOL_VERSION} expected (both sides must speak the same clogsim protocol)"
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
    /// Save the participant's state at its current step (= `target_step`) to
    /// `<run.output>/checkpoint/<role>.ckpt` (protocol::checkpoint format, written atomically),
    /// then report `Advanced` at that step.
    Checkpoint = 3,
    /// Right after `ready`: load `<run.output>/checkpoint/<role>.ckpt`, check that it was
    /// written for this scene at step `target_step`, continue from there, report `Advanced` at
    /// that step.
    Restore = 4,
}

impl Action {
    /// The action of a raw u32, if valid.
    pub fn from_u32(v: u32) -> Option<Action> {
        use Action::*;
        [Advance, Stop, Checkpoint, Restore]
            .into_iter()
            .find(|a| *a as u32 == v)
    }
}

/// Path of a participant's checkpoint file: `<output>/checkpoint/<role>.ckpt`, `output` being
/// the scene's `run.output` as the coordinator sent it (an absolute path).
pub fn checkpoint_path(output: &str, role: &str) -> std::path::PathBuf {
    std::path::Path::new(output)
        .join("checkpoint")
        .join(format!("{role}.ckpt"))
}

/// `Command::flags` bit for the fluid: publish a field snapshot when `target_step` is reached.
pub const FLAG_SEND_FIELDS: u32 = 1;
/// `Command::flags` bit for the membrane: publish a capsule snapshot (positions, velocities)
/// when `target_step` is reached.
pub const FLAG_SEND_CAPSULES: u32 = 2;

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
/// compute_seconds f64 @80, ibm_seconds f64 @88, wait_seconds f64 @96,
/// message [u8; 256] @104 (UTF-8, NUL-padded); 360 bytes.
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
    /// Seconds spent stepping since the previous status (LBM and IBM, not waiting).
    pub compute_seconds: f64,
    /// Of `compute_seconds`, seconds spent in the immersed-boundary kernel (weights, spreading,
    /// interpolation) since the previous status.
    pub ibm_seconds: f64,
    /// Seconds spent waiting for membrane nodes since the previous status.
    pub wait_seconds: f64,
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
            ibm_seconds: 0.0,
            wait_seconds: 0.0,
            message: [0; MESSAGE_LEN],
        }
    }
}

/// Membrane → coordinator. Layout: header @0 (32 B), state u32 @32, threads u32 @36,
/// sequence u64 @40, capsules u32 @48, nodes_per_capsule u32 @52, max_volume_drift f64 @56,
/// max_area_drift f64 @64, min_gap f64 @72, max_displacement f64 @80, compute_seconds f64 @88,
/// wait_seconds f64 @96, message [u8; 256] @104 (UTF-8, NUL-padded); 360 bytes.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("clogsim::MembraneStatus")]
pub struct MembraneStatus {
    /// Header, kind [`MessageKind::MembraneStatus`]; `step` = steps completed.
    pub header: Header,
    /// [`ParticipantState`] as u32.
    pub state: u32,
    /// Compute threads in use.
    pub threads: u32,
    /// Sequence number of the command this answers (0 before any command).
    pub sequence: u64,
    /// N: capsules in the simulation now.
    pub capsules: u32,
    /// Nodes of one capsule's mesh.
    pub nodes_per_capsule: u32,
    /// max over capsules of |V − V₀|/V₀ at the reported step.
    pub max_volume_drift: f64,
    /// max over capsules of |A − A₀|/A₀ at the reported step.
    pub max_area_drift: f64,
    /// Smallest distance (lattice units) between nodes of different capsules or a node and a
    /// wall seen by the repulsion at the reported step (∞ when nothing was within range δ₀).
    pub min_gap: f64,
    /// Largest node displacement |X(t+1) − X(t)| in one step since the previous status.
    pub max_displacement: f64,
    /// Seconds spent computing (forces, advection, checks) since the previous status.
    pub compute_seconds: f64,
    /// Seconds spent waiting for fluid velocities since the previous status.
    pub wait_seconds: f64,
    /// Error text for `Failed`, otherwise empty.
    pub message: [u8; MESSAGE_LEN],
}

impl Default for MembraneStatus {
    fn default() -> Self {
        MembraneStatus {
            header: Header::default(),
            state: 0,
            threads: 0,
            sequence: 0,
            capsules: 0,
            nodes_per_capsule: 0,
            max_volume_drift: 0.0,
            max_area_drift: 0.0,
            min_gap: f64::INFINITY,
            max_displacement: 0.0,
            compute_seconds: 0.0,
            wait_seconds: 0.0,
            message: [0; MESSAGE_LEN],
        }
    }
}

/// A point or vector in lattice units: x, y, z (f64). The element of every node array.
/// Layout: x f64 @0, y f64 @8, z f64 @16; 24 bytes.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("clogsim::Vec3")]
pub struct Vec3 {
    /// x component.
    pub x: f64,
    /// y component.
    pub y: f64,
    /// z component.
    pub z: f64,
}

/// Views a node array as `[x, y, z]` triples (same memory, no copy).
pub fn as_triples(v: &[Vec3]) -> &[[f64; 3]] {
    // SAFETY: Vec3 is #[repr(C)] with three f64 fields: size 24, alignment 8, no padding —
    // exactly the layout of [f64; 3].
    unsafe { std::slice::from_raw_parts(v.as_ptr() as *const [f64; 3], v.len()) }
}

/// Mutable [`as_triples`].
pub fn as_triples_mut(v: &mut [Vec3]) -> &mut [[f64; 3]] {
    // SAFETY: as in `as_triples`; the borrow is unique.
    unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr() as *mut [f64; 3], v.len()) }
}

/// User header of every node array ([`MessageKind::MembraneNodes`],
/// [`MessageKind::FluidVelocities`], [`MessageKind::CapsuleSnapshot`]).
/// Layout: header @0 (32 B), nodes u32 @32, capsules u32 @36, nodes_per_capsule u32 @40,
/// arrays u32 @44; 48 bytes. The payload `[Vec3]` holds `arrays × nodes` elements: array a
/// occupies elements a·nodes … (a+1)·nodes − 1, nodes ordered capsule after capsule.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("clogsim::NodeHeader")]
pub struct NodeHeader {
    /// Header; `step` = the time step the arrays belong to.
    pub header: Header,
    /// Nodes in the sample (= capsules × nodes_per_capsule).
    pub nodes: u32,
    /// Capsules in the sample.
    pub capsules: u32,
    /// Nodes of one capsule.
    pub nodes_per_capsule: u32,
    /// Arrays of `nodes` elements in the payload: 2 for membrane nodes (positions X, then
    /// forces F), 1 for fluid velocities (u), 2 for capsule snapshots (X, then u).
    pub arrays: u32,
}

/// Arrays per sample of each node-array kind.
pub fn node_arrays(kind: MessageKind) -> u32 {
    match kind {
        MessageKind::FluidVelocities => 1,
        _ => 2,
    }
}

/// A node array that does not match what the receiver expects.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NodeError {
    /// The common header failed.
    #[error(transparent)]
    Header(#[from] HeaderError),
    /// Another step than the one awaited.
    #[error("node array of step {found} received while waiting for step {expected}")]
    Step {
        /// Step found.
        found: u64,
        /// Step expected.
        expected: u64,
    },
    /// Inconsistent or unexpected counts.
    #[error(
        "node array with {nodes} nodes, {capsules} capsules × {per_capsule} nodes, {arrays} arrays and {elements} elements; expected {expected_nodes} nodes ({expected_capsules} capsules × {expected_per_capsule}) and {expected_arrays} arrays"
    )]
    Counts {
        /// Nodes found.
        nodes: u32,
        /// Capsules found.
        capsules: u32,
        /// Nodes per capsule found.
        per_capsule: u32,
        /// Arrays found.
        arrays: u32,
        /// Payload elements found.
        elements: usize,
        /// Nodes expected.
        expected_nodes: u32,
        /// Capsules expected.
        expected_capsules: u32,
        /// Nodes per capsule expected.
        expected_per_capsule: u32,
        /// Arrays expected.
        expected_arrays: u32,
    },
}

impl NodeHeader {
    /// A header for a node array of `kind` with `capsules` × `nodes_per_capsule` nodes.
    pub fn new(
        kind: MessageKind,
        run_id: u64,
        step: u64,
        capsules: u32,
        nodes_per_capsule: u32,
    ) -> NodeHeader {
        NodeHeader {
            header: Header::new(kind, run_id, step),
            nodes: capsules * nodes_per_capsule,
            capsules,
            nodes_per_capsule,
            arrays: node_arrays(kind),
        }
    }

    /// Checks the header, the step and that the counts agree with each other, with the
    /// payload length `elements` and with what the receiver expects (`capsules` may be
    /// `None` to accept any capsule count up to `max_capsules`, e.g. after capsules left).
    #[allow(clippy::too_many_arguments)]
    pub fn check(
        &self,
        kind: MessageKind,
        run_id: u64,
        step: u64,
        capsules: Option<u32>,
        max_capsules: u32,
        nodes_per_capsule: u32,
        elements: usize,
    ) -> Result<(), NodeError> {
        self.header.check(kind, run_id)?;
        if self.header.step != step {
            return Err(NodeError::Step {
                found: self.header.step,
                expected: step,
            });
        }
        let arrays = node_arrays(kind);
        let want_capsules = capsules.unwrap_or(self.capsules);
        let consistent = self.capsules == want_capsules
            && self.capsules <= max_capsules
            && self.nodes_per_capsule == nodes_per_capsule
            && self.nodes as u64 == self.capsules as u64 * self.nodes_per_capsule as u64
            && self.arrays == arrays
            && elements as u64 == self.arrays as u64 * self.nodes as u64;
        if consistent {
            Ok(())
        } else {
            Err(NodeError::Counts {
                nodes: self.nodes,
                capsules: self.capsules,
                per_capsule: self.nodes_per_capsule,
                arrays: self.arrays,
                elements,
                expected_nodes: want_capsules.min(max_capsules) * nodes_per_capsule,
                expected_capsules: want_capsules.min(max_capsules),
                expected_per_capsule: nodes_per_capsule,
                expected_arrays: arrays,
            })
        }
    }
}

/// User header of the mesh topology, whose payload `[u32]` holds 3 node indices (0-based,
/// within one capsule, counter-clockwise seen from outside) per triangle. The same triangles
/// apply to every capsule. Layout: header @0 (32 B), nodes_per_capsule u32 @32,
/// triangles u32 @36, capsules u32 @40, reserved u32 @44, reference_volume f64 @48,
/// reference_area f64 @56; 64 bytes.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("clogsim::TopologyHeader")]
pub struct TopologyHeader {
    /// Header, kind [`MessageKind::Topology`], step 0.
    pub header: Header,
    /// Nodes of one capsule.
    pub nodes_per_capsule: u32,
    /// Triangles of one capsule.
    pub triangles: u32,
    /// Capsules at the start.
    pub capsules: u32,
    /// Always 0.
    pub reserved: u32,
    /// V₀: volume of one capsule's reference mesh (lattice units³).
    pub reference_volume: f64,
    /// A₀: area of one capsule's reference mesh (lattice units²).
    pub reference_area: f64,
}

/// User header of the capsule roster, whose payload `[u32]` lists the original index
/// (0 … N₀ − 1, the order of the initial placement) of each capsule present, in the order their
/// nodes have in every node array from step `header.step` on. Capsules that left through the
/// outlet are missing; the others keep their relative order. Layout: header @0 (32 B),
/// capsules u32 @32 (entries in the payload), initial_capsules u32 @36 (N₀), removed_total
/// u32 @40 (N₀ − capsules), reserved u32 @44; 48 bytes.
#[repr(C)]
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[type_name("clogsim::RosterHeader")]
pub struct RosterHeader {
    /// Header, kind [`MessageKind::Roster`]; `step` = first step at which this roster holds.
    pub header: Header,
    /// Capsules present (= payload length).
    pub capsules: u32,
    /// N₀: capsules at the start.
    pub initial_capsules: u32,
    /// Capsules removed so far (N₀ − capsules).
    pub removed_total: u32,
    /// Always 0.
    pub reserved: u32,
}

/// Whether `ids` is a valid roster of a run that started with `initial` capsules: original
/// indices, strictly increasing (removal keeps the order), each < `initial`.
pub fn valid_capsule_ids(ids: &[u32], initial: usize) -> bool {
    ids.windows(2).all(|w| w[0] < w[1]) && ids.iter().all(|&k| (k as usize) < initial)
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
        assert_eq!(offset_of!(FluidStatus, ibm_seconds), 88);
        assert_eq!(offset_of!(FluidStatus, message), 104);
        assert_eq!(size_of::<FluidStatus>(), 360);
        assert_eq!(size_of::<FieldHeader>(), 48);
        assert_eq!(offset_of!(MembraneStatus, capsules), 48);
        assert_eq!(offset_of!(MembraneStatus, max_volume_drift), 56);
        assert_eq!(offset_of!(MembraneStatus, wait_seconds), 96);
        assert_eq!(offset_of!(MembraneStatus, message), 104);
        assert_eq!(size_of::<MembraneStatus>(), 360);
        assert_eq!(size_of::<Vec3>(), 24);
        assert_eq!(size_of::<NodeHeader>(), 48);
        assert_eq!(offset_of!(NodeHeader, arrays), 44);
        assert_eq!(size_of::<TopologyHeader>(), 64);
        assert_eq!(offset_of!(TopologyHeader, reference_area), 56);
        assert_eq!(size_of::<RosterHeader>(), 48);
        assert_eq!(offset_of!(RosterHeader, capsules), 32);
        assert_eq!(offset_of!(RosterHeader, removed_total), 40);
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
    fn node_header_check_names_every_mismatch() {
        let kind = MessageKind::MembraneNodes;
        let h = NodeHeader::new(kind, 7, 12, 38, 642);
        assert_eq!(h.nodes, 24_396);
        let n = 2 * 24_396;
        assert!(h.check(kind, 7, 12, Some(38), 38, 642, n).is_ok());
        // Fewer capsules accepted when the receiver allows any count up to its maximum.
        let fewer = NodeHeader::new(kind, 7, 12, 30, 642);
        assert!(
            fewer
                .check(kind, 7, 12, None, 38, 642, 2 * 30 * 642)
                .is_ok()
        );
        assert!(
            fewer
                .check(kind, 7, 12, Some(38), 38, 642, 2 * 30 * 642)
                .is_err()
        );
        let more = NodeHeader::new(kind, 7, 12, 39, 642);
        assert!(
            more.check(kind, 7, 12, None, 38, 642, 2 * 39 * 642)
                .is_err()
        );
        // Foreign run, wrong version, wrong step, wrong payload length, wrong mesh.
        assert!(matches!(
            h.check(kind, 8, 12, Some(38), 38, 642, n),
            Err(NodeError::Header(HeaderError::Run { .. }))
        ));
        let mut old = h;
        old.header.version = 1;
        let e = old.check(kind, 7, 12, Some(38), 38, 642, n).unwrap_err();
        assert!(e.to_string().contains("protocol version 1"), "{e}");
        assert_eq!(
            h.check(kind, 7, 13, Some(38), 38, 642, n),
            Err(NodeError::Step {
                found: 12,
                expected: 13
            })
        );
        let e = h.check(kind, 7, 12, Some(38), 38, 642, n - 3).unwrap_err();
        assert!(e.to_string().contains("48789 elements"), "{e}");
        assert!(h.check(kind, 7, 12, Some(38), 38, 162, n).is_err());
        let mut lying = h;
        lying.nodes += 1;
        assert!(lying.check(kind, 7, 12, Some(38), 38, 642, n + 2).is_err());
        // A velocity array has one array per node.
        let u = NodeHeader::new(MessageKind::FluidVelocities, 7, 12, 38, 642);
        assert_eq!(u.arrays, 1);
        assert!(
            u.check(
                MessageKind::FluidVelocities,
                7,
                12,
                Some(38),
                38,
                642,
                24_396
            )
            .is_ok()
        );
    }

    #[test]
    fn vec3_views_as_triples() {
        let mut v = vec![
            Vec3 {
                x: 1.0,
                y: 2.0,
                z: 3.0,
            },
            Vec3::default(),
        ];
        assert_eq!(as_triples(&v), &[[1.0, 2.0, 3.0], [0.0, 0.0, 0.0]]);
        as_triples_mut(&mut v)[1] = [4.0, 5.0, 6.0];
        assert_eq!(
            v[1],
            Vec3 {
                x: 4.0,
                y: 5.0,
                z: 6.0
            }
        );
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
