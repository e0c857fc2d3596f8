//! [`CheckpointError`]: every way writing, reading or restoring a checkpoint can fail, each
//! message naming the file, what is wrong and what to do.

use super::ElementType;
use std::io;
use std::path::PathBuf;

/// What can go wrong writing, reading or restoring a checkpoint. Every message names the file.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Neither the checkpoint nor the one it replaced holds the step asked for.
    #[error(
        "no checkpoint of step {step}: {found}; the coordinator's checkpoint names step {step}: \
         resume from a complete set of checkpoint files (or restart the run)"
    )]
    NoCheckpointOfStep {
        /// The step asked for.
        step: u64,
        /// What each candidate file holds (or why it could not be read).
        found: String,
    },
    /// An I/O operation failed.
    #[error("checkpoint {}: cannot {action}: {source}{hint}", path.display())]
    Io {
        /// The checkpoint file.
        path: PathBuf,
        /// What was being done.
        action: String,
        /// What to check.
        hint: &'static str,
        /// The underlying error.
        source: io::Error,
    },
    /// The file is shorter than its content requires.
    #[error(
        "checkpoint {}: the file is truncated: it has {len} bytes but {what} needs {needed}; it was \
         not completely written or was cut off: restore an older checkpoint or restart the run",
        path.display()
    )]
    Truncated {
        /// The checkpoint file.
        path: PathBuf,
        /// Bytes in the file.
        len: u64,
        /// Bytes needed.
        needed: u64,
        /// What needs them.
        what: &'static str,
    },
    /// The file does not start with [`MAGIC`](super::MAGIC).
    #[error(
        "{} is not a clogsim checkpoint: it starts with {found:?} instead of \"CLOGCKPT\"; pass \
         the path of a checkpoint file",
        path.display()
    )]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// Its first bytes, escaped.
        found: String,
    },
    /// The file is of another format version.
    #[error(
        "checkpoint {}: format version {found}, but this build reads version {supported}: restore \
         it with the clogsim version that wrote it, or restart the run",
        path.display()
    )]
    Version {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
        /// The version this build reads.
        supported: u32,
    },
    /// The stored CRC-32 does not match the content.
    #[error(
        "checkpoint {}: checksum mismatch (stored CRC-32 {stored:08x}, computed {computed:08x}): \
         the file is corrupted; restore an older checkpoint or restart the run",
        path.display()
    )]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The CRC-32 in the trailer.
        stored: u32,
        /// The CRC-32 of the content.
        computed: u32,
    },
    /// The checksum is right but the layout is not (a writer that does not follow the format).
    #[error(
        "checkpoint {}: malformed at byte {offset}: {what}; the program that wrote it does not \
         follow the checkpoint format (protocol/src/checkpoint/mod.rs)",
        path.display()
    )]
    Malformed {
        /// The file.
        path: PathBuf,
        /// Byte offset of the problem.
        offset: u64,
        /// What is wrong.
        what: String,
    },
    /// The file is another participant's checkpoint.
    #[error(
        "checkpoint {}: it holds the state of the `{found}` participant, not of `{expected}`: pass \
         the `{expected}` checkpoint of the run",
        path.display()
    )]
    WrongRole {
        /// The file.
        path: PathBuf,
        /// The role in the file.
        found: String,
        /// The role restoring it.
        expected: String,
    },
    /// The file was written for another scene.
    #[error(
        "checkpoint {}: the checkpoint was written for another scene (scene hash {found:016x}, \
         this run's scene {expected:016x}): resume with the exact scene it was written with \
         (same file and --set overrides), or start the run anew",
        path.display()
    )]
    SceneMismatch {
        /// The file.
        path: PathBuf,
        /// The scene hash in the file.
        found: u64,
        /// The scene hash of the run restoring it.
        expected: u64,
    },
    /// The file was written by another run.
    #[error(
        "checkpoint {}: written by run {found:016x}, not by run {expected:016x}: pass a checkpoint \
         of that run",
        path.display()
    )]
    RunId {
        /// The file.
        path: PathBuf,
        /// The run id in the file.
        found: u64,
        /// The run id expected.
        expected: u64,
    },
    /// A section the participant needs is not in the file.
    #[error(
        "checkpoint {}: no section `{name}` (the file has: {present}); it was not written by this \
         version of the `{role}` participant: restore a matching checkpoint or restart the run",
        path.display()
    )]
    MissingSection {
        /// The file.
        path: PathBuf,
        /// The missing section.
        name: String,
        /// The file's role.
        role: String,
        /// The sections present, comma-separated.
        present: String,
    },
    /// A section holds another element type.
    #[error(
        "checkpoint {}: section `{name}` holds {found} elements, expected {expected}; it was not \
         written by this version of the participant: restore a matching checkpoint or restart",
        path.display()
    )]
    SectionType {
        /// The file.
        path: PathBuf,
        /// The section.
        name: String,
        /// Its element type.
        found: ElementType,
        /// The type expected.
        expected: ElementType,
    },
    /// A section holds another number of elements.
    #[error(
        "checkpoint {}: section `{name}` has {found} elements, expected {expected}: {hint}",
        path.display()
    )]
    SectionLength {
        /// The file.
        path: PathBuf,
        /// The section.
        name: String,
        /// Its element count.
        found: u64,
        /// The count expected.
        expected: u64,
        /// What it means and what to do.
        hint: String,
    },
    /// The file is well-formed but cannot be restored into this participant's set-up.
    #[error("checkpoint {}: cannot restore: {what}", path.display())]
    Incompatible {
        /// The file.
        path: PathBuf,
        /// What does not match, and what to do.
        what: String,
    },
}
