//! Output files: results.h5 and its XDMF sidecars (results.xmf for the fluid, capsules.xmf for
//! the capsules).

mod capsules;
mod clogging;
mod health;
mod results_file;
mod xdmf;

pub use capsules::{
    CAPSULES_XMF_NAME, CapsuleLayout, CapsuleOutput, CapsuleSeries, read_capsule_series,
};
pub use clogging::{ClogLayout, ClogOutput};
pub use health::HealthOutput;
pub use results_file::{OutputError, ResultsFile, StatusRecord, read_timeseries};
pub use xdmf::write_xdmf;
