//! [`RunError`]: why a run failed, each message naming the participant, the step and what to do.

use protocol::messages::HeaderError;
use protocol::services::ServiceError;

use crate::output::OutputError;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// iceoryx2 services or ports.
    #[error(transparent)]
    Service(#[from] ServiceError),
    /// Writing output.
    #[error(transparent)]
    Output(#[from] OutputError),
    /// A participant could not be started.
    #[error("cannot start {peer}: {detail}")]
    Launch {
        /// Participant.
        peer: String,
        /// Why.
        detail: String,
    },
    /// A participant died.
    #[error("{peer} (pid {pid}) died near step {step}: {how}")]
    PeerDied {
        /// Participant.
        peer: String,
        /// Its pid.
        pid: u32,
        /// Last step it reported.
        step: u64,
        /// How it ended.
        how: String,
    },
    /// A participant stopped answering.
    #[error(
        "{peer} (pid {pid}) stopped answering: nothing heard for {seconds:.0} s after step {step}; it was killed"
    )]
    PeerSilent {
        /// Participant.
        peer: String,
        /// Its pid.
        pid: u32,
        /// Silence allowed.
        seconds: f64,
        /// Last step it reported.
        step: u64,
    },
    /// A participant reported a failure.
    #[error("{peer} failed at step {step}: {message}")]
    PeerFailed {
        /// Participant.
        peer: String,
        /// Step of the failure.
        step: u64,
        /// Its message.
        message: String,
    },
    /// A participant was refused at its `hello` (another iceoryx2, a malformed hello).
    #[error("{peer} refused: {detail}")]
    Refused {
        /// Participant.
        peer: String,
        /// Why, and what was expected.
        detail: String,
    },
    /// A message failed its header check.
    #[error("bad message from {peer}: {source}")]
    Protocol {
        /// Participant.
        peer: String,
        /// Mismatch.
        source: HeaderError,
    },
    /// An expected message did not come.
    #[error("missing {what}")]
    Missing {
        /// What was missing.
        what: String,
    },
    /// `clogsim resume` was pointed at a run directory that is not where the run was written.
    #[error(
        "{here} holds a run written at {recorded}, which is not this directory: the participants' checkpoints \
         belong to the scene text with that run.output, so the run resumes only from there — move the directory \
         back, or link it there (`ln -s {here} {recorded}`) and run `clogsim resume {recorded}`"
    )]
    Moved {
        /// `run.output` recorded in the checkpoint's scene.
        recorded: String,
        /// The directory given to `clogsim resume`.
        here: String,
    },
}
