//! `state-diagram.png`: the clog state of every run over (D/d, Ca), the paper's state diagram
//! (SPEC.md §6), with the paper's approximate border of the clogging region for reference.

use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::point::{RunPoint, RunState};
use super::scaling::same;
use crate::plot::{FONT, PlotError, draw_err};

/// File name of the figure.
pub const FILE_NAME: &str = "state-diagram.png";
/// Size of the figure in pixels.
pub const SIZE: (u32, u32) = (1200, 800);
/// Height of the title strip, in pixels.
const HEADER: u32 = 110;
/// The paper's rigid-limit clogging threshold in D/d (SPEC.md §6: "approaches D/d = 3").
const PAPER_RIGID_THRESHOLD: f64 = 3.0;
/// The paper's Ca above which no run clogs at any D/d ≥ 1 (SPEC.md §6: "above Ca ≈ 0.005").
const PAPER_SOFT_LIMIT: f64 = 0.005;
/// Vertical spacing, in pixels, of the markers of runs at the same point.
const SPREAD: i32 = 24;

/// Colour of a state's markers.
pub fn state_colour(state: RunState) -> RGBColor {
    match state {
        RunState::Evacuated => RGBColor(40, 150, 60),
        RunState::Clogged => RGBColor(200, 40, 40),
        RunState::Undecided => RGBColor(120, 120, 120),
    }
}

/// The axis range [lo, hi] of a log axis holding `values`, widened to whole decades around
/// them, at least [10⁻³·⁵, 10⁻⁰·⁵].
pub fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((10f64.powf(-3.5), 10f64.powf(-0.5)), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    (
        10f64.powf((lo.log10() - 0.3).floor()),
        10f64.powf((hi.log10() + 0.3).ceil()),
    )
}

/// Pixel offsets (downwards) of the markers of the runs at each point: runs with the same D/d
/// and Ca are stacked in a column, in input order, centred on the point.
pub fn spread(runs: &[RunPoint]) -> Vec<i32> {
    let same = |a: &RunPoint, b: &RunPoint| {
        same(a.width_ratio, b.width_ratio) && same(a.capillary_number, b.capillary_number)
    };
    runs.iter()
        .enumerate()
        .map(|(i, r)| {
            let at_point = runs.iter().filter(|o| same(o, r)).count() as i32;
            let rank = runs[..i].iter().filter(|o| same(o, r)).count() as i32;
            (2 * rank - (at_point - 1)) * SPREAD / 2
        })
        .collect()
}

/// The shape of a run's marker: a triangle for a run with contact friction (beyond the paper),
/// else a square when it clogged and a circle otherwise.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shape {
    Triangle,
    Square,
    Circle,
}

impl Shape {
    fn of(run: &RunPoint) -> Shape {
        if run.friction > 0.0 {
            Shape::Triangle
        } else if run.state == RunState::Clogged {
            Shape::Square
        } else {
            Shape::Circle
        }
    }
}

/// Draws a marker of `shape` on `area`, its centre `dy` pixels below `at` (the same marker in
/// the chart, at a run's (D/d, Ca), and in the legend, at a pixel).
fn draw_marker<DB: DrawingBackend, CT: CoordTranslate>(
    area: &DrawingArea<DB, CT>,
    at: CT::From,
    dy: i32,
    shape: Shape,
    style: ShapeStyle,
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>>
where
    CT::From: Clone,
{
    let at = EmptyElement::at(at);
    match shape {
        Shape::Triangle => area.draw(&(at + TriangleMarker::new((0, dy), 10, style))),
        Shape::Square => area.draw(&(at + Rectangle::new([(-8, dy - 8), (8, dy + 8)], style))),
        Shape::Circle => area.draw(&(at + Circle::new((0, dy), 9, style))),
    }
}

/// The style of a state's markers: filled when decided, a ring when undecided.
fn marker_style(state: RunState) -> ShapeStyle {
    let colour = state_colour(state);
    if state == RunState::Undecided {
        colour.stroke_width(3)
    } else {
        colour.filled()
    }
}

/// Writes the state diagram of `runs` to `png`: x = D/d, y = Ca on a log axis; beside each
/// marker N(∞)/N (escapees at the last record over capsules). The paper's border (clogs at
/// D/d below ≈ 3 and Ca below ≈ 0.005) is drawn dashed.
pub fn plot_state_diagram(runs: &[RunPoint], png: &Path) -> Result<(), PlotError> {
    let err = draw_err(png);
    let (x_lo, x_hi) = runs.iter().fold((0.75f64, 3.5f64), |(lo, hi), r| {
        (lo.min(r.width_ratio - 0.25), hi.max(r.width_ratio + 0.25))
    });
    let (y_lo, y_hi) = log_range(runs.iter().map(|r| r.capillary_number));
    let offsets = spread(runs);

    let root = BitMapBackend::new(png, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (header, body) = root.split_vertically(HEADER);
    header
        .draw(&Text::new(
            format!(
                "State diagram: clog / no clog over (D/d, Ca) — {} runs",
                runs.len()
            ),
            (20, 10),
            (FONT, 24).into_font(),
        ))
        .map_err(|e| err(&e))?;
    let grey_text = (FONT, 15).into_font().color(&BLACK.mix(0.75));
    header
        .draw(&Text::new(
            "beside each marker: escapees at the last record / capsules. Dashed: the paper's border \
             (SPEC.md §6), approximate — clogs left of D/d ≈ 3 and below Ca ≈ 0.005",
            (20, 40),
            grey_text,
        ))
        .map_err(|e| err(&e))?;
    let legend_font: TextStyle = (FONT, 15).into();
    let mut x = 30;
    let y = 82;
    for (label, shape, style) in [
        (
            "evacuated",
            Shape::Circle,
            marker_style(RunState::Evacuated),
        ),
        ("clogged", Shape::Square, marker_style(RunState::Clogged)),
        (
            "undecided",
            Shape::Circle,
            marker_style(RunState::Undecided),
        ),
        (
            "triangle: with contact friction (beyond the paper)",
            Shape::Triangle,
            BLACK.filled(),
        ),
    ] {
        draw_marker(&header, (x, y), 0, shape, style).map_err(|e| err(&e))?;
        header
            .draw(&Text::new(label, (x + 16, y - 9), legend_font.clone()))
            .map_err(|e| err(&e))?;
        let (w, _) = header
            .estimate_text_size(label, &legend_font)
            .map_err(|e| err(&e))?;
        x += 16 + w as i32 + 40;
    }

    let mut chart = ChartBuilder::on(&body)
        .margin(20)
        .x_label_area_size(50)
        .y_label_area_size(80)
        .build_cartesian_2d(x_lo..x_hi, (y_lo..y_hi).log_scale())
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("D/d: opening width / capsule diameter")
        .y_desc("Ca: capillary number")
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .map_err(|e| err(&e))?;
    let border = BLACK.mix(0.6).stroke_width(2);
    let corner = (PAPER_RIGID_THRESHOLD, PAPER_SOFT_LIMIT);
    chart
        .draw_series([
            DashedPathElement::new([(PAPER_RIGID_THRESHOLD, y_lo), corner], 10, 6, border),
            DashedPathElement::new([(x_lo, PAPER_SOFT_LIMIT), corner], 10, 6, border),
        ])
        .map_err(|e| err(&e))?;
    let label_font = (FONT, 13).into_font();
    for (run, &dy) in runs.iter().zip(&offsets) {
        let point = (run.width_ratio, run.capillary_number);
        draw_marker(
            chart.plotting_area(),
            point,
            dy,
            Shape::of(run),
            marker_style(run.state),
        )
        .map_err(|e| err(&e))?;
        chart
            .draw_series([EmptyElement::at(point)
                + Text::new(
                    format!("{}/{}", run.escaped, run.capsules),
                    (14, dy - 7),
                    label_font.clone(),
                )])
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

#[cfg(test)]
mod tests {
    use super::log_range;

    fn close(a: f64, b: f64) -> bool {
        (a / b - 1.0).abs() < 1e-12
    }

    #[test]
    fn log_axis_covers_the_values_in_whole_decades() {
        let (lo, hi) = log_range([0.001, 0.1].into_iter());
        assert!(close(lo, 1e-4) && close(hi, 1.0), "{lo} {hi}");
        // Nothing (or nothing positive): the default span.
        let (lo, hi) = log_range([0.0, f64::NAN].into_iter());
        assert!(close(lo, 1e-4) && close(hi, 1.0), "{lo} {hi}");
        let (lo, hi) = log_range([2e-5, 3.0].into_iter());
        assert!(close(lo, 1e-5) && close(hi, 10.0), "{lo} {hi}");
    }

    #[test]
    fn runs_at_one_point_sit_side_by_side() {
        use crate::diagram::point::{RunPoint, RunState};
        let at = |d: f64, ca: f64| RunPoint {
            path: "/r/results.h5".into(),
            name: "r".into(),
            width_ratio: d,
            capillary_number: ca,
            shear_modulus: 1.0,
            seed: None,
            friction: 0.0,
            repulsion: 1e-3,
            body_force: 2.22e-6,
            capsules: 38,
            radius: 4.0,
            state: RunState::Undecided,
            state_label: "interrupted".into(),
            decided_step: None,
            t_evac: None,
            escaped: 0,
            last_step: 0,
            escapees: Vec::new(),
        };
        let runs = [
            at(1.25, 0.001),
            at(2.0, 0.001),
            at(1.25, 0.001),
            at(1.25, 0.001),
        ];
        let s = super::SPREAD;
        assert_eq!(super::spread(&runs), [-s, 0, 0, s]);
        // Two at a point: half a spacing either side.
        assert_eq!(super::spread(&runs[..3]), [-s / 2, 0, s / 2]);
    }
}
