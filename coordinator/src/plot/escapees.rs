//! `escapees.png`: the number of escapees N(t) against time (SPEC.md §6), with the total N, the
//! clog state of the run and T_evac (or the step the state was decided).

use std::path::Path;

use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::read::Results;
use super::{FONT, PlotError, draw_err, format_time};

/// File name of the figure.
pub const FILE_NAME: &str = "escapees.png";
/// Size of the figure in pixels.
pub const SIZE: (u32, u32) = (1200, 700);
/// How the figure is named in notes.
const FIGURE: &str = "N(t) (escapees.png)";
/// Height of the title strip above the chart, in pixels.
const HEADER: u32 = 105;

/// The corners of a step line through the points (xᵢ, yᵢ): each value is held until the x at
/// which it changes, then jumps; ends at the last x. Only corners are returned (no zero-length or
/// collinear pieces, which plotters draws badly with wide strokes). `x` and `y` are read to the
/// shorter length.
pub fn step_line(x: &[f64], y: &[f64]) -> Vec<(f64, f64)> {
    let mut out: Vec<(f64, f64)> = Vec::new();
    let points: Vec<(f64, f64)> = x.iter().copied().zip(y.iter().copied()).collect();
    for &(xi, yi) in &points {
        match out.last() {
            None => out.push((xi, yi)),
            Some(&(_, held)) if held != yi => {
                out.push((xi, held));
                out.push((xi, yi));
            }
            Some(_) => {}
        }
    }
    if let (Some(&(x_end, _)), Some(&(x_last, held))) = (points.last(), out.last())
        && x_end != x_last
    {
        out.push((x_end, held));
    }
    out
}

/// The time (time steps) at lattice step `step`, interpolated linearly between the rows
/// (`steps`, `times`) around it; before the first or after the last row, one time step per step
/// from that row; with no rows, `step` itself.
pub fn time_at_step(steps: &[u64], times: &[f64], step: f64) -> f64 {
    let rows: Vec<(f64, f64)> = steps
        .iter()
        .map(|&s| s as f64)
        .zip(times.iter().copied())
        .collect();
    match rows.iter().position(|&(s, _)| s >= step) {
        None => rows.last().map_or(step, |&(s, t)| t + (step - s)),
        Some(0) => rows[0].1 - (rows[0].0 - step),
        Some(i) => {
            let ((s0, t0), (s1, t1)) = (rows[i - 1], rows[i]);
            t0 + (t1 - t0) * (step - s0) / (s1 - s0)
        }
    }
}

/// Writes `escapees.png` to `png`: N(t) as a blue step line, the capsules still simulated as an
/// orange one, a dashed line at the total N, a red vertical line at T_evac (or, without it, at the
/// step the clog state was decided), the scene name, clog state and reason in the title and the
/// legend below it. Time in time steps (the axis in 10³ or 10⁶ of them for long runs).
///
/// [`PlotError::NoData`] when the file has no `/clogging` series.
pub fn plot_escapees(results: &Results, png: &Path) -> Result<(), PlotError> {
    let series = results.clogging(FIGURE)?;
    let outcome = results.clog_outcome()?;
    let scene = &results.scene;
    let most = series
        .escapees
        .iter()
        .chain(&series.present)
        .copied()
        .max()
        .unwrap_or(0);
    let total = scene.capsules.as_ref().map_or(most as usize, |c| c.count);
    let exit = scene
        .geometry
        .constriction
        .as_ref()
        .map(|c| c.start + c.length);
    let state = outcome.state.as_deref().unwrap_or("not recorded");
    let marker = match (outcome.t_evac, outcome.decided_step) {
        (Some(t), _) => Some((t, format!("T_evac = {}", format_time(t)))),
        (None, Some(s)) => Some((
            time_at_step(&series.step, &series.time, s),
            format!("{state} at step {}", format_time(s)),
        )),
        (None, None) => None,
    };

    let last_time = series.time.iter().copied().fold(0.0f64, f64::max);
    let x_max = (last_time.max(marker.as_ref().map_or(0.0, |m| m.0)) * 1.03).max(1.0);
    let y_max = (total.max(most as usize) as f64 + 1.0) * 1.05;
    let as_f64 = |v: &[u64]| v.iter().map(|&c| c as f64).collect::<Vec<_>>();

    let blue = RGBColor(30, 90, 200);
    let orange = RGBColor(240, 150, 40);
    let red = RGBColor(200, 40, 40);
    let err = draw_err(png);
    let root = BitMapBackend::new(png, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (header, body) = root.split_vertically(HEADER);
    header
        .draw(&Text::new(
            format!("{}: escapees N(t) — clog state: {state}", scene.name),
            (20, 10),
            (FONT, 24).into_font(),
        ))
        .map_err(|e| err(&e))?;
    let subtitle = match exit {
        Some(z) => format!("N(t): capsules whose centroid passed the constriction exit z ≥ {z}"),
        None => "N(t): capsules counted as escaped".to_owned(),
    };
    let grey_text = (FONT, 15).into_font().color(&BLACK.mix(0.75));
    header
        .draw(&Text::new(subtitle, (20, 38), grey_text.clone()))
        .map_err(|e| err(&e))?;
    // The reason on a line of its own, cut to the width of the figure.
    if let Some(reason) = outcome.reason.as_deref().filter(|r| !r.is_empty()) {
        const REASON_CHARS: usize = 140;
        let mut line: String = reason.chars().take(REASON_CHARS).collect();
        if reason.chars().count() > REASON_CHARS {
            line.push('…');
        }
        header
            .draw(&Text::new(format!("why: {line}"), (20, 58), grey_text))
            .map_err(|e| err(&e))?;
    }
    // The legend, in the header so that it never hides a line.
    let legend_font: TextStyle = (FONT, 15).into();
    let mut x = 80;
    let y = 84;
    for (label, colour, width, dashed) in [
        ("N(t): escapees".to_owned(), blue, 3, false),
        ("capsules still simulated".to_owned(), orange, 2, false),
        (format!("N = {total} capsules"), BLACK, 1, true),
    ] {
        let style = colour.stroke_width(width);
        if dashed {
            header.draw(&DashedPathElement::new([(x, y), (x + 30, y)], 7, 4, style))
        } else {
            header.draw(&PathElement::new([(x, y), (x + 30, y)], style))
        }
        .map_err(|e| err(&e))?;
        header
            .draw(&Text::new(
                label.clone(),
                (x + 38, y - 9),
                legend_font.clone(),
            ))
            .map_err(|e| err(&e))?;
        let (w, _) = header
            .estimate_text_size(&label, &legend_font)
            .map_err(|e| err(&e))?;
        x += 38 + w as i32 + 40;
    }

    let (scale, unit) = time_unit(x_max);
    let mut chart = ChartBuilder::on(&body)
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc(format!("time t [{unit}]"))
        .y_desc("capsules")
        .x_label_formatter(&|v| format!("{}", (v / scale * 1e6).round() / 1e6))
        .y_labels((y_max as usize + 1).min(11))
        .y_label_formatter(&|v| {
            if v.fract() == 0.0 {
                format!("{v:.0}")
            } else {
                format!("{v:.1}")
            }
        })
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .light_line_style(WHITE.mix(0.0))
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .draw_series(DashedLineSeries::new(
            [(0.0, total as f64), (x_max, total as f64)],
            10,
            6,
            BLACK.stroke_width(1),
        ))
        .map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(
            step_line(&series.time, &as_f64(&series.present)),
            orange.stroke_width(2),
        ))
        .map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(
            step_line(&series.time, &as_f64(&series.escapees)),
            blue.stroke_width(3),
        ))
        .map_err(|e| err(&e))?;
    if let Some((t, label)) = marker {
        chart
            .draw_series(LineSeries::new([(t, 0.0), (t, y_max)], red.stroke_width(2)))
            .map_err(|e| err(&e))?;
        let text = (FONT, 16)
            .into_font()
            .color(&red)
            .pos(text_anchor(t, x_max));
        chart
            .draw_series([
                EmptyElement::at((t, y_max)) + Text::new(label, (side(t, x_max), 6), text)
            ])
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

/// The unit of the time axis for times up to `x_max` (time steps): (steps per unit, its name), so
/// that tick labels stay short.
pub fn time_unit(x_max: f64) -> (f64, &'static str) {
    if x_max >= 2e6 {
        (1e6, "10⁶ time steps")
    } else if x_max >= 2e3 {
        (1e3, "10³ time steps")
    } else {
        (1.0, "time steps")
    }
}

/// Pixel offset of a label beside a vertical line at `t`: right of it, or left of it near the
/// right end of an axis ending at `x_max`.
fn side(t: f64, x_max: f64) -> i32 {
    if t > 0.75 * x_max { -6 } else { 6 }
}

/// Where a label beside a vertical line at `t` goes: to its right, or to its left near the right
/// edge of an axis ending at `x_max`.
fn text_anchor(t: f64, x_max: f64) -> plotters::style::text_anchor::Pos {
    use plotters::style::text_anchor::{HPos, Pos, VPos};
    if t > 0.75 * x_max {
        Pos::new(HPos::Right, VPos::Top)
    } else {
        Pos::new(HPos::Left, VPos::Top)
    }
}

#[cfg(test)]
mod tests {
    use super::{step_line, time_at_step, time_unit};

    #[test]
    fn step_line_holds_each_value_until_the_next_time() {
        assert_eq!(
            step_line(&[0.0, 10.0, 20.0], &[0.0, 1.0, 3.0]),
            vec![
                (0.0, 0.0),
                (10.0, 0.0),
                (10.0, 1.0),
                (20.0, 1.0),
                (20.0, 3.0)
            ]
        );
        // Unchanged values make no corner; the line runs on to the last time.
        assert_eq!(
            step_line(&[0.0, 10.0, 20.0, 30.0, 40.0], &[0.0, 0.0, 2.0, 2.0, 2.0]),
            vec![(0.0, 0.0), (20.0, 0.0), (20.0, 2.0), (40.0, 2.0)]
        );
        assert_eq!(step_line(&[5.0], &[1.0]), vec![(5.0, 1.0)]);
        assert!(step_line(&[], &[]).is_empty());
        // Unequal lengths: the shorter one decides.
        assert_eq!(step_line(&[0.0, 5.0], &[2.0]), vec![(0.0, 2.0)]);
    }

    #[test]
    fn time_axis_units() {
        assert_eq!(time_unit(500.0).0, 1.0);
        assert_eq!(time_unit(3090.0).0, 1e3);
        assert_eq!(time_unit(2.06e6).0, 1e6);
    }

    #[test]
    fn time_of_a_step() {
        let steps = [100, 200, 400];
        let times = [50.0, 100.0, 200.0];
        assert_eq!(time_at_step(&steps, &times, 200.0), 100.0);
        assert_eq!(time_at_step(&steps, &times, 300.0), 150.0);
        assert_eq!(time_at_step(&steps, &times, 500.0), 300.0);
        assert_eq!(time_at_step(&steps, &times, 40.0), -10.0);
        assert_eq!(time_at_step(&[], &[], 7.0), 7.0);
    }
}
