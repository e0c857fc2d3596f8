//! Output files: results.h5 and its XDMF sidecars (results.xmf for the fluid, capsules.xmf for
//! the capsules, channel.xmf for the walls and the constriction).

mod append;
mod capsules;
mod channel_xdmf;
mod clogging;
mod health;
mod open_file;
mod results_file;
mod xdmf;

pub use capsules::{
    CAPSULES_XMF_NAME, CapsuleLayout, CapsuleOutput, CapsuleSeries, read_capsule_series,
};
pub use channel_xdmf::{
    CHANNEL_XMF_NAME, ChannelGeometry, SolidBox, constriction_blocks, write_channel_xmf,
};
pub use clogging::{ClogLayout, ClogOutput};
pub use health::HealthOutput;
pub use open_file::{open_for_reading, open_for_writing};
pub use results_file::{
    FIRST_OVERLAP_STEP, OutputError, ResultsFile, StatusRecord, read_timeseries,
};
pub use xdmf::write_xdmf;
