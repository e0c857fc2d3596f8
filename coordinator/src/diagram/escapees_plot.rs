//! `escapee-curves.png`: N(t) of every run on one axis (the paper's escapee curves, SPEC.md §6),
//! one colour per run, the run's end marked with its state.

use std::path::Path;

use plotters::prelude::*;

use super::point::{RunPoint, RunState};
use crate::plot::escapees::{step_line, time_unit};
use crate::plot::{FONT, PALETTE, PlotError, draw_err};

/// File name of the figure.
pub const FILE_NAME: &str = "escapee-curves.png";
/// Size of the figure in pixels.
pub const SIZE: (u32, u32) = (1700, 800);
/// Width of the legend column right of the chart, in pixels.
const LEGEND_WIDTH: u32 = 640;

/// A run's legend entry: its scene, D/d, Ca, μ and state.
pub fn legend_label(run: &RunPoint) -> String {
    let friction = if run.friction > 0.0 {
        format!(", μ = {}", run.friction)
    } else {
        String::new()
    };
    format!(
        "{} (D/d = {}, Ca = {}{friction}): {} {}/{}",
        run.name,
        run.width_ratio,
        run.capillary_number,
        run.state.name(),
        run.escaped,
        run.capsules
    )
}

/// Writes the N(t) curves of `runs` to `png`; time in time steps. A decided run ends in a filled
/// dot (evacuated or clogged), an undecided one in a hollow dot at its last record.
pub fn plot_escapee_curves(runs: &[RunPoint], png: &Path) -> Result<(), PlotError> {
    let err = draw_err(png);
    let t_max = runs
        .iter()
        .flat_map(|r| r.escapees.last().map(|p| p.0))
        .fold(1.0f64, f64::max)
        * 1.03;
    let n_max = runs.iter().map(|r| r.capsules).max().unwrap_or(1) as f64 * 1.05;
    let (scale, unit) = time_unit(t_max);
    let root = BitMapBackend::new(png, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (plot_area, legend) = root.split_horizontally(SIZE.0 - LEGEND_WIDTH);
    let mut chart = ChartBuilder::on(&plot_area)
        .margin(20)
        .caption("Escapees N(t) of every run", (FONT, 24))
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..t_max, 0.0..n_max)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(format!("time t [{unit}]"))
        .y_desc("N(t): capsules past the constriction exit")
        .x_label_formatter(&|v| format!("{}", (v / scale * 1e6).round() / 1e6))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .map_err(|e| err(&e))?;
    for (i, run) in runs.iter().enumerate() {
        let colour = PALETTE[i % PALETTE.len()];
        let (t, n): (Vec<f64>, Vec<f64>) = run.escapees.iter().copied().unzip();
        chart
            .draw_series(LineSeries::new(step_line(&t, &n), colour.stroke_width(3)))
            .map_err(|e| err(&e))?;
        let y = 70 + 24 * i as i32;
        legend
            .draw(&PathElement::new(
                [(10, y), (40, y)],
                colour.stroke_width(3),
            ))
            .map_err(|e| err(&e))?;
        legend
            .draw(&Text::new(legend_label(run), (48, y - 8), (FONT, 14)))
            .map_err(|e| err(&e))?;
        if let Some(&end) = run.escapees.last() {
            let style = if run.state == RunState::Undecided {
                colour.stroke_width(2)
            } else {
                colour.filled()
            };
            chart
                .draw_series([Circle::new(end, 6, style)])
                .map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))
}
