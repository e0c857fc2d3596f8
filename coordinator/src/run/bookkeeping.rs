//! The coordinator's part of a checkpoint, `<output>/checkpoint/coordinator.json`: the step,
//! the scene text the participants were given (their checkpoints are checked against its hash),
//! the clog watch and the running totals. Written (atomically) after both participants
//! confirmed their checkpoint of the same step, so it always names a complete set.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::TimeSplit;
use crate::clog::ClogWatch;
use crate::output::OutputError;

/// File name of the coordinator's checkpoint inside `<output>/checkpoint/`.
pub const BOOKKEEPING_NAME: &str = "coordinator.json";
/// Version of the layout below.
pub const BOOKKEEPING_VERSION: u32 = 1;

/// Running totals of the capsule recorder.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RecorderTotals {
    /// Membrane compute seconds.
    pub compute_seconds: f64,
    /// Membrane wait seconds.
    pub wait_seconds: f64,
    /// Largest |ΔV|/V₀ reported.
    pub max_volume_drift: f64,
    /// Smallest gap reported (`None`: nothing within range yet).
    pub min_gap: Option<f64>,
}

/// What the coordinator needs to continue a run from a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Bookkeeping {
    /// [`BOOKKEEPING_VERSION`].
    pub version: u32,
    /// Step of the checkpoint.
    pub step: u64,
    /// Run id of the run that wrote it (the resumed run gets a new one).
    pub run_id: String,
    /// The scene text as the participants received it.
    pub scene: String,
    /// Escapees and the clog criterion.
    pub watch: Option<ClogWatch>,
    /// Whether the decision was already reported (attributes written).
    pub decision_reported: bool,
    /// Where the time went so far.
    pub split: TimeSplit,
    /// Fluid compute seconds so far.
    pub compute_seconds: f64,
    /// Wall seconds of the run so far (all segments).
    pub wall_seconds: f64,
    /// Capsule recorder totals.
    pub recorder: Option<RecorderTotals>,
}

/// `<output>/checkpoint/`.
pub fn checkpoint_dir(output: &Path) -> PathBuf {
    output.join("checkpoint")
}

impl Bookkeeping {
    /// Writes `<output>/checkpoint/coordinator.json` atomically.
    pub fn write(&self, output: &Path) -> Result<(), OutputError> {
        let dir = checkpoint_dir(output);
        std::fs::create_dir_all(&dir).map_err(OutputError::io(&dir, "creating"))?;
        let path = dir.join(BOOKKEEPING_NAME);
        let text = serde_json::to_string_pretty(self)
            .map_err(|e| OutputError::invalid(&path, format!("encoding: {e}")))?;
        let tmp = dir.join(format!(".{BOOKKEEPING_NAME}.tmp"));
        std::fs::write(&tmp, text).map_err(OutputError::io(&tmp, "writing"))?;
        std::fs::rename(&tmp, &path).map_err(OutputError::io(&path, "renaming"))
    }

    /// Reads the bookkeeping of the run in `output`.
    pub fn read(output: &Path) -> Result<Bookkeeping, OutputError> {
        let path = checkpoint_dir(output).join(BOOKKEEPING_NAME);
        let text = std::fs::read_to_string(&path).map_err(OutputError::io(
            &path,
            "reading the coordinator's checkpoint (is this the output directory of a run that was checkpointed or interrupted?)",
        ))?;
        let book: Bookkeeping = serde_json::from_str(&text).map_err(|e| {
            OutputError::invalid(&path, format!("not a clogsim coordinator checkpoint: {e}"))
        })?;
        if book.version != BOOKKEEPING_VERSION {
            return Err(OutputError::invalid(
                &path,
                format!(
                    "checkpoint layout version {} (this clogsim reads version {BOOKKEEPING_VERSION}): resume it with the clogsim that wrote it",
                    book.version
                ),
            ));
        }
        Ok(book)
    }
}
