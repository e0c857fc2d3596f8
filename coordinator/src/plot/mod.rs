//! `clogsim plot`: the figures of a capsule run, drawn from its `results.h5` into PNG files.
//!
//! - [`escapees`]: `escapees.png`, the number of escapees N(t) against time (SPEC.md §6), with
//!   the total N, the clog state and T_evac or the decision step.
//! - [`top_view`]: `top-view.png`, the x–z plane of the channel at a few moments: walls,
//!   constriction blocks and the outline of every capsule present.
//!
//! [`plot_results`] draws every figure the file supports and skips the others with a note (a
//! pure-fluid run has no capsules; a file from before escapee counting has no `/clogging`).
//! Text is drawn in the DejaVu Sans font embedded in the binary
//! ([`crate::report::plot::register_embedded_font`]).
//!
//! Lattice units throughout: lengths in lattice spacings, time in time steps.

use std::path::{Path, PathBuf};

use plotters::style::RGBColor;

pub mod escapees;
pub mod hull;
pub mod read;
pub mod top_view;

/// File name of the results file inside a run's output directory.
const RESULTS_NAME: &str = "results.h5";
/// Font family of every figure (registered by `register_embedded_font`).
pub(crate) const FONT: &str = "sans-serif";
/// Colours given to capsules by id, cycling (Tableau 10).
pub(crate) const PALETTE: [RGBColor; 10] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Errors of `clogsim plot`; each names the file and what is missing or wrong in it.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The RESULTS argument is neither a file nor a directory holding `results.h5`.
    #[error(
        "{}: no such results file: give the results.h5 of a run or the output directory that holds it",
        path.display()
    )]
    NotFound {
        /// The path as given (or the `results.h5` looked for in it).
        path: PathBuf,
    },
    /// The file cannot be opened as HDF5.
    #[error(
        "{}: cannot open it as an HDF5 file ({source}); is it the results.h5 of a clogsim run?",
        path.display()
    )]
    Open {
        /// The results file.
        path: PathBuf,
        /// The HDF5 error.
        source: hdf5::Error,
    },
    /// The file lacks what one figure needs: that figure is skipped ([`plot_results`]).
    #[error("{}: no {item}: {reason}; nothing to plot for {figure}", path.display())]
    NoData {
        /// The results file.
        path: PathBuf,
        /// The dataset, group or attribute that is absent (or what the scene lacks).
        item: String,
        /// Why that is, and what to do.
        reason: String,
        /// The figure skipped.
        figure: &'static str,
    },
    /// The file lacks something every clogsim results file has.
    #[error("{}: no {item}: {hint}", path.display())]
    Missing {
        /// The results file.
        path: PathBuf,
        /// The dataset, group or attribute that is absent.
        item: String,
        /// What that means, and what to do.
        hint: String,
    },
    /// A dataset or attribute is there but its shape or content is wrong.
    #[error("{}: {item} {problem}", path.display())]
    Invalid {
        /// The results file.
        path: PathBuf,
        /// The dataset or attribute.
        item: String,
        /// What is wrong with it.
        problem: String,
    },
    /// An HDF5 read failed.
    #[error("{}: {what}: {source}", path.display())]
    Hdf5 {
        /// The results file.
        path: PathBuf,
        /// What was being read.
        what: String,
        /// The HDF5 error.
        source: hdf5::Error,
    },
    /// The root attribute `scene` is not a valid scene (the message names the field).
    #[error("{source}")]
    Scene {
        /// The results file.
        path: PathBuf,
        /// The scene error, whose file label names the results file and the attribute.
        source: protocol::scene::SceneError,
    },
    /// The output directory cannot be created.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        /// The directory or file.
        path: PathBuf,
        /// What was being done.
        what: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// plotters failed to draw or write a PNG.
    #[error("{}: drawing the figure failed: {message}", path.display())]
    Draw {
        /// The PNG being written.
        path: PathBuf,
        /// plotters' message.
        message: String,
    },
    /// The embedded font could not be registered.
    #[error("registering the embedded DejaVu Sans font: {0}")]
    Font(String),
    /// No figure could be drawn; `notes` says why for each.
    #[error("{}: nothing to plot: {}", path.display(), notes.join("; "))]
    NothingToPlot {
        /// The results file.
        path: PathBuf,
        /// Why, per figure: the [`PlotError::NoData`] messages without the file name.
        notes: Vec<String>,
    },
}

impl PlotError {
    /// `true` when the file simply lacks the data of a figure ([`PlotError::NoData`]) or of
    /// every figure ([`PlotError::NothingToPlot`], e.g. a pure-fluid run): not a fault of the file.
    pub fn is_no_data(&self) -> bool {
        matches!(
            self,
            PlotError::NoData { .. } | PlotError::NothingToPlot { .. }
        )
    }
}

/// The results file named by `path`: `path` itself if it is a file, `path/results.h5` if it is
/// a directory ([`PlotError::NotFound`] otherwise).
pub fn results_path(path: &Path) -> Result<PathBuf, PlotError> {
    let candidate = if path.is_dir() {
        path.join(RESULTS_NAME)
    } else {
        path.to_path_buf()
    };
    if candidate.is_file() {
        Ok(candidate)
    } else {
        Err(PlotError::NotFound { path: candidate })
    }
}

/// Where the figures of `results` go by default: the directory of the results file.
pub fn default_out_dir(results: &Path) -> PathBuf {
    match results.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// Draws every figure the results file supports into `out_dir`; returns the paths written.
///
/// `results` is a `results.h5` or the directory holding one; `out_dir` is created if missing;
/// `moments` is the number of panels of the top view (K ≥ 1; 0 is taken as 1), spread evenly
/// over the capsule meshes written, first and last included.
///
/// Figures: `escapees.png` (needs `/clogging`) and `top-view.png` (needs capsules, a constriction
/// and at least one mesh). A figure whose data the file lacks is skipped with a warning (logged
/// through `tracing`); when every figure is skipped the result is
/// [`PlotError::NothingToPlot`] listing why ([`PlotError::is_no_data`] tells such outcomes from
/// real faults). Any other problem (unreadable or inconsistent file, PNG not writable) is an
/// error.
pub fn plot_results(
    results: &Path,
    out_dir: &Path,
    moments: usize,
) -> Result<Vec<PathBuf>, PlotError> {
    let path = results_path(results)?;
    let file = read::Results::open(&path)?;
    prepare_figures_dir(out_dir)?;
    let escapees_png = out_dir.join(escapees::FILE_NAME);
    let top_view_png = out_dir.join(top_view::FILE_NAME);
    let outcomes = [
        (escapees::plot_escapees(&file, &escapees_png), escapees_png),
        (
            top_view::plot_top_view(&file, &top_view_png, moments),
            top_view_png,
        ),
    ];
    let mut written = Vec::new();
    let mut notes = Vec::new();
    for (outcome, png) in outcomes {
        match outcome {
            Ok(()) => written.push(png),
            Err(e @ PlotError::NoData { .. }) => notes.push(e.to_string()),
            Err(e) => return Err(e),
        }
    }
    if written.is_empty() {
        // The error says it all: each note without the file name it repeats.
        let prefix = format!("{}: ", path.display());
        let notes = notes
            .iter()
            .map(|n| n.strip_prefix(&prefix).unwrap_or(n).to_owned())
            .collect();
        return Err(PlotError::NothingToPlot { path, notes });
    }
    for note in &notes {
        tracing::warn!("{note}");
    }
    Ok(written)
}

/// Creates `out_dir` (and its parents) for figures and registers the embedded font they are
/// drawn in.
pub(crate) fn prepare_figures_dir(out_dir: &Path) -> Result<(), PlotError> {
    std::fs::create_dir_all(out_dir).map_err(|source| PlotError::Io {
        path: out_dir.to_path_buf(),
        what: "creating the output directory".into(),
        source,
    })?;
    crate::report::plot::register_embedded_font().map_err(|e| PlotError::Font(e.to_string()))
}

/// Maps a plotters error to [`PlotError::Draw`] for the PNG `path`.
pub(crate) fn draw_err(path: &Path) -> impl Fn(&dyn std::fmt::Display) -> PlotError + '_ {
    move |e| PlotError::Draw {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// `c` darkened: each channel scaled by `factor` ∈ [0, 1].
fn darker(c: RGBColor, factor: f64) -> RGBColor {
    let f = |v: u8| (v as f64 * factor).round() as u8;
    RGBColor(f(c.0), f(c.1), f(c.2))
}

/// A time or step for an axis tick or a label: whole numbers in full up to 10⁶, else
/// scientific with three significant digits.
fn format_time(t: f64) -> String {
    if t.abs() < 1e6 && t.fract() == 0.0 {
        format!("{t:.0}")
    } else if t.abs() < 1e6 {
        format!("{t:.1}")
    } else {
        format!("{t:.2e}")
    }
}
