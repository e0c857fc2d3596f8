//! Figure of the shear report: D against Ca_E with the reference band (left), and the error
//! against wall time over resolution (right).

use std::path::Path;

use plotters::prelude::*;

use super::ReportError;
use super::plot::register_embedded_font;
use super::shear::{REFERENCE_BAND, ShearResult};

const FONT: &str = "sans-serif";
const SIZE: (u32, u32) = (1500, 600);
const PALETTE: [RGBColor; 5] = [
    RGBColor(200, 40, 40),
    RGBColor(30, 90, 200),
    RGBColor(20, 150, 60),
    RGBColor(150, 60, 170),
    RGBColor(230, 130, 0),
];

/// The (radius, level) resolutions present, in order of first appearance.
fn resolutions(results: &[ShearResult]) -> Vec<(f64, u32)> {
    let mut v: Vec<(f64, u32)> = Vec::new();
    for r in results {
        let k = (r.case.radius, r.case.mesh_level);
        if !v.contains(&k) {
            v.push(k);
        }
    }
    v
}

/// Writes the two-panel PNG.
pub fn plot_shear(path: &Path, results: &[ShearResult]) -> Result<(), ReportError> {
    register_embedded_font()?;
    if results.is_empty() {
        return Err(ReportError::NoData {
            path: path.to_path_buf(),
        });
    }
    let err = |e: &dyn std::fmt::Display| ReportError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    };
    let root = BitMapBackend::new(path, SIZE).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (left, right) = root.split_horizontally(SIZE.0 / 2);
    let res = resolutions(results);

    // Left: D vs Ca_E.
    let mut chart = ChartBuilder::on(&left)
        .caption("Capsule in shear: steady Taylor deformation", (FONT, 22))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..0.22f64, 0.0..0.6f64)
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("Ca_E = μγ̇r/E_s  (E_s = 3κ_s)")
        .y_desc("D = (L − B)/(L + B)")
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .draw_series(REFERENCE_BAND.iter().map(|&(c, lo, hi)| {
            Rectangle::new([(c - 0.004, lo), (c + 0.004, hi)], BLACK.mix(0.25).filled())
        }))
        .map_err(|e| err(&e))?
        .label("Ramanujan & Pozrikidis / Doddi & Bagchi")
        .legend(|(x, y)| Rectangle::new([(x, y - 5), (x + 15, y + 5)], BLACK.mix(0.25).filled()));
    chart
        .draw_series(LineSeries::new(
            (0..=20).map(|i| {
                let c = 0.004 * i as f64;
                (c, 6.25 * c)
            }),
            BLACK.stroke_width(1),
        ))
        .map_err(|e| err(&e))?
        .label("small deformation D = 25/4 Ca_E")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLACK));
    for (k, &(r, l)) in res.iter().enumerate() {
        let c = PALETTE[k % PALETTE.len()];
        let pts: Vec<(f64, f64)> = results
            .iter()
            .filter(|x| x.case.radius == r && x.case.mesh_level == l)
            .map(|x| (x.case.ca_e, x.taylor_deformation))
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
            .map_err(|e| err(&e))?
            .label(format!("r = {r}, mesh level {l}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], c.stroke_width(2)));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
            .map_err(|e| err(&e))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;

    // Right: |D/D_mid − 1| vs wall time, one line per Ca_E over resolutions.
    let pts: Vec<(f64, f64, f64, usize)> = results
        .iter()
        .filter_map(|x| {
            let e = x.mid_error()?.abs().max(1e-4);
            let k = res
                .iter()
                .position(|&q| q == (x.case.radius, x.case.mesh_level))?;
            Some((x.wall_seconds.max(1e-3), e, x.case.ca_e, k))
        })
        .collect();
    if pts.is_empty() {
        root.present().map_err(|e| err(&e))?;
        return Ok(());
    }
    let (t0, t1) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.0), b.max(p.0))
    });
    let (e0, e1) = pts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), p| {
        (a.min(p.1), b.max(p.1))
    });
    let mut chart = ChartBuilder::on(&right)
        .caption("Error against run time", (FONT, 22))
        .margin(15)
        .x_label_area_size(50)
        .y_label_area_size(70)
        .build_cartesian_2d(
            (t0 / 2.0..t1 * 2.0).log_scale(),
            (e0 / 2.0..(e1 * 2.0).max(0.1)).log_scale(),
        )
        .map_err(|e| err(&e))?;
    chart
        .configure_mesh()
        .x_desc("wall time of the run [s] (2 cores)")
        .y_desc("|D / D_ref,mid − 1|")
        .x_label_formatter(&|v| format!("{v}"))
        .y_label_formatter(&|v| format!("{v:.0e}"))
        .label_style((FONT, 15))
        .axis_desc_style((FONT, 17))
        .draw()
        .map_err(|e| err(&e))?;
    chart
        .draw_series(LineSeries::new(
            [(t0 / 2.0, 0.05), (t1 * 2.0, 0.05)],
            BLACK.mix(0.4),
        ))
        .map_err(|e| err(&e))?
        .label("5 %")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], BLACK.mix(0.4)));
    for (j, &(ca, _, _)) in REFERENCE_BAND.iter().enumerate() {
        let c = PALETTE[j % PALETTE.len()];
        let mut line: Vec<(f64, f64, usize)> = pts
            .iter()
            .filter(|p| (p.2 - ca).abs() < 1e-12)
            .map(|p| (p.0, p.1, p.3))
            .collect();
        if line.is_empty() {
            continue;
        }
        line.sort_by_key(|p| p.2);
        chart
            .draw_series(LineSeries::new(
                line.iter().map(|p| (p.0, p.1)),
                c.stroke_width(2),
            ))
            .map_err(|e| err(&e))?
            .label(format!("Ca_E = {ca}"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 15, y)], c.stroke_width(2)));
        chart
            .draw_series(line.iter().map(|p| Circle::new((p.0, p.1), 4, c.filled())))
            .map_err(|e| err(&e))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FONT, 14))
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .draw()
        .map_err(|e| err(&e))?;
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
