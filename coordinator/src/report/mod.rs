//! Validation reports.
//!
//! - [`duct`]: fully developed flow in the empty rectangular channel against the analytic series
//!   (SPEC.md §5), BGK and TRT over grid refinements, with the observed order of convergence.
//! - [`shear`]: one capsule in simple shear, steady Taylor deformation against the references.
//! - [`stability`]: the paper's scene on stiff and extreme settings: health or diagnosis.
//! - [`plot`]: PNG figures of those results, text rendered with an embedded DejaVu Sans font.
//!
//! All quantities are in lattice units (Δx = Δt = 1, ρ₀ = 1) unless a name says otherwise
//! (`wall_seconds`: seconds of wall-clock time; `mlups`: million lattice-node updates per second).

use std::path::PathBuf;

pub mod duct;
pub mod plot;
pub mod shear;
pub mod shear_plot;
pub mod stability;

pub use duct::{
    DuctCase, DuctOptions, DuctResult, PAPER_FORCE, PAPER_HEIGHT, PAPER_TAU, PAPER_WIDTH,
    TRT_MAGIC, duct_report, format_table, observed_order, observed_order_linf, run_duct_case,
    write_csv,
};
pub use plot::{plot_error_vs_time, register_embedded_font};

/// Errors of the validation reports.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A report case is not a valid simulation (size, τ, force).
    #[error("invalid report case {case}: {reason}")]
    InvalidCase {
        /// The case, as `collision nx×ny`.
        case: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The fluid solver could not be set up or went unstable.
    #[error("duct case {case}: {source}")]
    Fluid {
        /// The case, as `collision nx×ny`.
        case: String,
        /// The solver's error.
        source: fluid_proc::FluidError,
    },
    /// A report file could not be written.
    #[error("cannot write {path}: {source}", path = path.display())]
    Io {
        /// The file (or folder) concerned.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A figure could not be drawn or encoded.
    #[error("cannot draw the figure {path}: {message}", path = path.display())]
    Plot {
        /// The image file.
        path: PathBuf,
        /// The drawing backend's message.
        message: String,
    },
    /// A simulation of a report case failed.
    #[error("report case {case}: {message}")]
    Run {
        /// The case.
        case: String,
        /// What failed.
        message: String,
    },
    /// The embedded font could not be registered with the plotting library.
    #[error("cannot register the embedded DejaVu Sans font: {0}")]
    Font(String),
    /// A figure was asked for without any result to show.
    #[error("nothing to plot in {path}: no result with a positive error and wall time", path = path.display())]
    NoData {
        /// The image file.
        path: PathBuf,
    },
}
