//! Figures of the validation reports, drawn with plotters into PNG files.
//!
//! Text is rendered with DejaVu Sans embedded in the binary (the `dejavu` crate) and registered
//! with plotters' ab_glyph text backend under the family name `sans-serif`: no fontconfig and no
//! system font is needed.

use std::path::Path;
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use plotters::style::FontStyle;
use protocol::scene::CollisionModel;

use super::ReportError;
use super::duct::{DuctResult, collision_name};

/// Font family used by every figure (registered by [`register_embedded_font`]).
const FONT: &str = "sans-serif";
/// Size of the PNG written by [`plot_error_vs_time`], in pixels (two panels side by side).
const SIZE: (u32, u32) = (1500, 600);

/// Registers DejaVu Sans (regular) from the `dejavu` crate as plotters' `sans-serif` font.
/// Runs once per process; later calls return the first outcome.
pub fn register_embedded_font() -> Result<(), ReportError> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular())
                .map_err(|_| "DejaVuSans.ttf is not a valid OpenType font".to_string())
        })
        .clone()
        .map_err(ReportError::Font)
}

/// Line and marker colour of a collision model.
fn colour(collision: CollisionModel) -> RGBColor {
    match collision {
        CollisionModel::Bgk => RGBColor(200, 40, 40),
        CollisionModel::Trt => RGBColor(30, 90, 200),
    }
}

/// A log-axis range that holds all `values` (positive) with a margin factor on both sides.
fn padded(values: impl Iterator<Item = f64>, factor: f64) -> (f64, f64) {
    let (lo, hi) = values.fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
        (lo.min(v), hi.max(v))
    });
    (lo / factor, hi * factor)
}

/// Writes a PNG with two panels (lattice units and wall-clock seconds):
///
/// - left: relative L2 error of u_z (log y) against the wall-clock seconds of stepping (log x), one
///   series per collision model, each point labelled with its refinement k and W×H;
/// - right: relative L2 (solid) and max (dashed) errors against the refinement k = 1/h (log–log),
///   with grey reference lines of slope −2 (second order) through the coarsest point of each model.
///
/// Results with a non-positive or non-finite error or wall time are left out; with none left the
/// figure is refused ([`ReportError::NoData`]). The parent folder is created if missing.
pub fn plot_error_vs_time(path: &Path, results: &[DuctResult]) -> Result<(), ReportError> {
    register_embedded_font()?;
    let usable: Vec<DuctResult> = results
        .iter()
        .filter(|r| r.l2_error.is_finite() && r.l2_error > 0.0)
        .filter(|r| r.linf_error.is_finite() && r.linf_error > 0.0)
        .filter(|r| r.wall_seconds.is_finite() && r.wall_seconds > 0.0)
        .copied()
        .collect();
    if usable.is_empty() {
        return Err(ReportError::NoData {
            path: path.to_path_buf(),
        });
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent).map_err(|source| ReportError::Io {
            path: parent.to_path_buf(),
            source,
        })?;
    }
    let plot_err = |e: &dyn std::fmt::Display| ReportError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| plot_err(&e))?;
    let (left, right) = root.split_horizontally(SIZE.0 / 2);
    draw_time_panel(&left, &usable).map_err(|e| plot_err(&e))?;
    draw_resolution_panel(&right, &usable).map_err(|e| plot_err(&e))?;
    root.present().map_err(|e| plot_err(&e))?;
    Ok(())
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// The collision models present in `results`, BGK first.
fn models(results: &[DuctResult]) -> Vec<CollisionModel> {
    [CollisionModel::Bgk, CollisionModel::Trt]
        .into_iter()
        .filter(|c| results.iter().any(|r| r.case.collision == *c))
        .collect()
}

/// The results of one model, by increasing refinement.
fn series_of(results: &[DuctResult], collision: CollisionModel) -> Vec<DuctResult> {
    let mut s: Vec<DuctResult> = results
        .iter()
        .filter(|r| r.case.collision == collision)
        .copied()
        .collect();
    s.sort_by_key(|r| r.case.refinement);
    s
}

fn draw_time_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    results: &[DuctResult],
) -> DrawResult<DB> {
    let (x0, x1) = padded(results.iter().map(|r| r.wall_seconds), 3.0);
    let (y0, y1) = padded(results.iter().map(|r| r.l2_error), 3.0);
    let mut chart = ChartBuilder::on(area)
        .caption("Duct flow: L2 error vs wall time", (FONT, 24))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("wall time of stepping [s]")
        .y_desc("relative L2 error of u_z")
        .x_label_formatter(&|v| format!("{v}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()?;
    for collision in models(results) {
        let c = colour(collision);
        let s = series_of(results, collision);
        chart
            .draw_series(LineSeries::new(
                s.iter().map(|r| (r.wall_seconds, r.l2_error)),
                c.stroke_width(2),
            ))?
            .label(format!(
                "{} (τ = {})",
                collision_name(collision),
                s[0].case.tau
            ))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2)));
        chart.draw_series(s.iter().map(|r| {
            EmptyElement::at((r.wall_seconds, r.l2_error))
                + Circle::new((0, 0), 5, c.filled())
                + Text::new(
                    format!("k={} ({}×{})", r.case.refinement, r.case.nx, r.case.ny),
                    (8, -18),
                    (FONT, 14).into_font().color(&c),
                )
        }))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}

fn draw_resolution_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    results: &[DuctResult],
) -> DrawResult<DB> {
    let (k0, k1) = padded(results.iter().map(|r| r.case.refinement as f64), 1.3);
    let errors = results.iter().flat_map(|r| [r.l2_error, r.linf_error]);
    let (y0, y1) = padded(errors, 3.0);
    let mut chart = ChartBuilder::on(area)
        .caption("Duct flow: error vs resolution", (FONT, 24))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((k0..k1).log_scale(), (y0..y1).log_scale())?;
    chart
        .configure_mesh()
        .x_desc("refinement k = 1/h (W = 50k, H = 15k)")
        .y_desc("relative error of u_z")
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()?;
    let grey = RGBColor(120, 120, 120);
    let mut reference_labelled = false;
    for collision in models(results) {
        let c = colour(collision);
        let s = series_of(results, collision);
        let name = collision_name(collision);
        chart
            .draw_series(LineSeries::new(
                s.iter().map(|r| (r.case.refinement as f64, r.l2_error)),
                c.stroke_width(2),
            ))?
            .label(format!("{name} L2"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], c.stroke_width(2)));
        chart.draw_series(
            s.iter()
                .map(|r| Circle::new((r.case.refinement as f64, r.l2_error), 5, c.filled())),
        )?;
        chart
            .draw_series(DashedLineSeries::new(
                s.iter().map(|r| (r.case.refinement as f64, r.linf_error)),
                8,
                5,
                c.stroke_width(2),
            ))?
            .label(format!("{name} Linf"))
            .legend(move |(x, y)| {
                DashedPathElement::new(vec![(x, y), (x + 24, y)], 7, 4, c.stroke_width(2))
            });
        chart.draw_series(s.iter().map(|r| {
            TriangleMarker::new((r.case.refinement as f64, r.linf_error), 5, c.filled())
        }))?;
        // Slope −2 through the coarsest L2 point of this model.
        let first = s[0];
        let (ka, ea) = (first.case.refinement as f64, first.l2_error);
        let line = [k0, k1].map(|k| (k, ea * (ka / k).powi(2)));
        let drawn = chart.draw_series(LineSeries::new(line, grey.stroke_width(1)))?;
        if !reference_labelled {
            drawn.label("slope −2 (error ∝ h²)").legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], grey.stroke_width(1))
            });
            reference_labelled = true;
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerLeft)
        .label_font((FONT, 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    Ok(())
}
