//! `clogsim diagram`: the results of many runs together, as the paper reports them (SPEC.md §6).
//!
//! - [`state_plot`]: `state-diagram.png`, the clog state of every run over (D/d, Ca).
//! - [`evac_plot`]: `evacuation-time.png`, T_evac against D/d and against Ca with fitted power
//!   laws beside the paper's T_evac ∝ (d/D)^0.827 and T_evac ∝ Ca^−0.108 ([`scaling`], [`fit`]).
//! - [`escapees_plot`]: `escapee-curves.png`, N(t) of every run on one axis.
//! - [`table`]: `diagram.csv`, one row per run, and the printed table and fits.
//!
//! Each run is read from its `results.h5` ([`point::RunPoint::read`]): the knobs from the
//! effective scene it records, the outcome from its clog attributes and `/clogging`. Lattice
//! units: time in time steps.

use std::path::{Path, PathBuf};

pub mod escapees_plot;
pub mod evac_plot;
pub mod fit;
pub mod point;
pub mod scaling;
pub mod state_plot;
pub mod table;

use crate::plot::PlotError;
use point::RunPoint;
use scaling::{Knob, Series};

/// Errors of `clogsim diagram`; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum DiagramError {
    /// No results file was given.
    #[error("no results given: name the results.h5 files (or run directories) of the runs to draw")]
    NoInputs,
    /// A results file cannot be read, or a figure cannot be written.
    #[error(transparent)]
    Plot(#[from] PlotError),
    /// A run that is not a point of the state diagram.
    #[error(
        "{}: not a point of the state diagram: its results lack {missing}; leave it out of \
         `clogsim diagram`",
        path.display()
    )]
    NotAPoint {
        /// The results file.
        path: PathBuf,
        /// What it lacks.
        missing: String,
    },
}

/// What `clogsim diagram` read and wrote.
#[derive(Debug)]
pub struct Diagram {
    /// Every run, in input order.
    pub runs: Vec<RunPoint>,
    /// The T_evac series against D/d.
    pub by_width: Vec<Series>,
    /// The T_evac series against Ca.
    pub by_capillary: Vec<Series>,
    /// The files written.
    pub written: Vec<PathBuf>,
    /// Figures skipped, and why.
    pub notes: Vec<String>,
}

impl Diagram {
    /// The printed table of runs and fits ([`table::summary`]): fits against D/d, then Ca.
    pub fn summary(&self) -> String {
        let series: Vec<&Series> = self.by_width.iter().chain(&self.by_capillary).collect();
        table::summary(&self.runs, &series)
    }
}

/// Reads the runs `inputs` (each a `results.h5` or a directory holding one) and writes the
/// figures and `diagram.csv` into `out_dir` (created if missing).
///
/// Every input must read as a point of the diagram; the first that does not is the error (a run
/// left out silently would change the diagram unseen). `evacuation-time.png` is skipped, with a
/// note, when no run evacuated.
pub fn draw_diagram(inputs: &[PathBuf], out_dir: &Path) -> Result<Diagram, DiagramError> {
    if inputs.is_empty() {
        return Err(DiagramError::NoInputs);
    }
    let runs = inputs
        .iter()
        .map(|p| RunPoint::read(&crate::plot::results_path(p)?))
        .collect::<Result<Vec<_>, _>>()?;
    let by_width = scaling::series(Knob::WidthRatio, &runs);
    let by_capillary = scaling::series(Knob::CapillaryNumber, &runs);
    crate::plot::prepare_figures_dir(out_dir)?;
    let mut written = Vec::new();
    let mut notes = Vec::new();

    let csv_path = out_dir.join(table::CSV_NAME);
    std::fs::write(&csv_path, table::csv(&runs)).map_err(|source| PlotError::Io {
        path: csv_path.clone(),
        what: "writing the table".into(),
        source,
    })?;
    written.push(csv_path);

    let state_png = out_dir.join(state_plot::FILE_NAME);
    state_plot::plot_state_diagram(&runs, &state_png)?;
    written.push(state_png);

    let curves_png = out_dir.join(escapees_plot::FILE_NAME);
    escapees_plot::plot_escapee_curves(&runs, &curves_png)?;
    written.push(curves_png);

    if by_width.is_empty() {
        notes.push(format!(
            "{} skipped: no run evacuated, so there is no T_evac to plot",
            evac_plot::FILE_NAME
        ));
    } else {
        let evac_png = out_dir.join(evac_plot::FILE_NAME);
        evac_plot::plot_evacuation_time(&by_width, &by_capillary, &evac_png)?;
        written.push(evac_png);
    }
    Ok(Diagram {
        runs,
        by_width,
        by_capillary,
        written,
        notes,
    })
}
