//! `evacuation-time.png`: T_evac of the evacuated runs against D/d and against Ca on log–log
//! axes (the two panels of the paper's Fig. "evacuation time"), each series with its fitted power
//! law and the paper's exponent drawn through the same points for comparison.

use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::scaling::{Knob, Series};
use crate::plot::{FONT, PALETTE, PlotError, draw_err};

/// File name of the figure.
pub const FILE_NAME: &str = "evacuation-time.png";
/// Size of the figure in pixels.
pub const SIZE: (u32, u32) = (1500, 700);
/// Height of the title strip, in pixels.
const HEADER: u32 = 70;

/// A log axis range around `values`: a factor `pad` below the smallest and above the largest.
fn padded(values: impl Iterator<Item = f64>, pad: f64) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if lo.is_finite() {
        (lo / pad, hi * pad)
    } else {
        (1.0 / pad, pad)
    }
}

/// The paper's law for `series` drawn through the geometric centre of its points: y = c·x^b with
/// b the paper's exponent in fit convention (−α against D/d, β against Ca).
fn paper_line(series: &Series, x_lo: f64, x_hi: f64) -> [(f64, f64); 2] {
    let n = series.points.len() as f64;
    let gx = (series.points.iter().map(|p| p.0.ln()).sum::<f64>() / n).exp();
    let gy = (series.points.iter().map(|p| p.1.ln()).sum::<f64>() / n).exp();
    let b = series.knob.convention_sign() * series.knob.paper_exponent();
    let y = |x: f64| gy * (x / gx).powf(b);
    [(x_lo, y(x_lo)), (x_hi, y(x_hi))]
}

/// Draws one panel: the series of one knob.
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    knob: Knob,
    series: &[Series],
    png: &Path,
) -> Result<(), PlotError> {
    let err = draw_err(png);
    // At least the paper's range of the knob (D/d 1–3.25, Ca 0.001–0.1), for context.
    let (x_desc, title, paper_range) = match knob {
        Knob::WidthRatio => ("D/d", "against D/d (fixed Ca)", (0.9, 3.6)),
        Knob::CapillaryNumber => ("Ca", "against Ca (fixed D/d)", (7e-4, 0.15)),
    };
    let (x_lo, x_hi) = padded(
        series.iter().flat_map(|s| s.points.iter().map(|p| p.0)),
        1.25,
    );
    let (x_lo, x_hi) = (x_lo.min(paper_range.0), x_hi.max(paper_range.1));
    let (y_lo, y_hi) = padded(
        series.iter().flat_map(|s| s.points.iter().map(|p| p.1)),
        2.0,
    );
    let mut chart = ChartBuilder::on(area)
        .margin(20)
        .caption(format!("T_evac {title}"), (FONT, 18))
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d((x_lo..x_hi).log_scale(), (y_lo..y_hi).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc("T_evac [time steps]")
        .x_labels(12)
        .y_labels(12)
        .x_label_formatter(&|v| format!("{v}"))
        .y_label_formatter(&|v| format!("{v:.1e}"))
        .label_style((FONT, 14))
        .axis_desc_style((FONT, 16))
        .draw()
        .map_err(|e| err(&e))?;
    for (i, s) in series.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        chart
            .draw_series(
                s.points
                    .iter()
                    .map(|p| Circle::new((p.0, p.1), 7, colour.filled())),
            )
            .map_err(|e| err(&e))?;
        let (lo, hi) = padded(s.points.iter().map(|p| p.0), 1.05);
        let fit_label = match (&s.fit, s.exponent()) {
            (Some(fit), Some(e)) => {
                chart
                    .draw_series(LineSeries::new(
                        [(lo, fit.at(lo)), (hi, fit.at(hi))],
                        colour.stroke_width(3),
                    ))
                    .map_err(|e| err(&e))?;
                format!("fit {}", knob.law(e))
            }
            _ => "one value: no fit".to_owned(),
        };
        chart
            .draw_series([DashedPathElement::new(
                {
                    let (lo, hi) = padded(s.points.iter().map(|p| p.0), 1.3);
                    paper_line(s, lo, hi)
                },
                8,
                5,
                BLACK.mix(0.5).stroke_width(2),
            )])
            .map_err(|e| err(&e))?
            .label(format!("{} — {fit_label}", s.fixed))
            .legend(move |(x, y)| Circle::new((x + 10, y), 6, colour.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .draw()
        .map_err(|e| err(&e))
}

/// Writes `evacuation-time.png` for the series of both knobs (each holds evacuated runs only;
/// the caller skips the figure when there are none).
pub fn plot_evacuation_time(
    by_width: &[Series],
    by_capillary: &[Series],
    png: &Path,
) -> Result<(), PlotError> {
    let err = draw_err(png);
    let root = BitMapBackend::new(png, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (header, body) = root.split_vertically(HEADER);
    header
        .draw(&Text::new(
            "Evacuation time T_evac of the evacuated runs (log–log)",
            (20, 10),
            (FONT, 24).into_font(),
        ))
        .map_err(|e| err(&e))?;
    header
        .draw(&Text::new(
            format!(
                "solid: least-squares power law per series; dashed grey: the paper's {} and {} \
                 through the same points",
                Knob::WidthRatio.law(Knob::WidthRatio.paper_exponent()),
                Knob::CapillaryNumber.law(Knob::CapillaryNumber.paper_exponent())
            ),
            (20, 42),
            (FONT, 15).into_font().color(&BLACK.mix(0.75)),
        ))
        .map_err(|e| err(&e))?;
    let (left, right) = body.split_horizontally(SIZE.0 / 2);
    panel(&left, Knob::WidthRatio, by_width, png)?;
    panel(&right, Knob::CapillaryNumber, by_capillary, png)?;
    root.present().map_err(|e| err(&e))
}

#[cfg(test)]
mod tests {
    use super::{Knob, Series, paper_line};

    #[test]
    fn the_paper_line_has_the_paper_slope_through_the_points_centre() {
        let s = Series {
            knob: Knob::WidthRatio,
            fixed: "Ca = 0.1".into(),
            points: vec![(2.0, 2.0e6, "a".into()), (3.0, 1.0e6, "b".into())],
            fit: None,
        };
        let [(x0, y0), (x1, y1)] = paper_line(&s, 1.0, 4.0);
        assert_eq!((x0, x1), (1.0, 4.0));
        let slope = (y1 / y0).ln() / (x1 / x0).ln();
        assert!((slope + 0.827).abs() < 1e-12, "{slope}");
        // Through the geometric centre (√6, √2·10⁶).
        let gx = 6f64.sqrt();
        let y_at_gx = y0 * (gx / x0).powf(slope);
        assert!((y_at_gx / (2f64.sqrt() * 1e6) - 1.0).abs() < 1e-12);
    }
}
