//! Output files: results.h5 and its XDMF sidecar.

mod results_file;
mod xdmf;

pub use results_file::{OutputError, ResultsFile, StatusRecord, read_timeseries};
pub use xdmf::write_xdmf;
