//! `top-view.png`: the channel seen along y (the x–z plane) at a few moments, one panel per
//! moment: walls, the constriction blocks, and the outline of every capsule present.

use std::path::Path;

use plotters::coord::Shift;
use plotters::prelude::*;
use protocol::scene::ConstrictionBlocks;

use crate::output::constriction_blocks;

use super::hull::convex_hull;
use super::read::{Mesh, Results};
use super::{FONT, PALETTE, PlotError, darker, draw_err, format_time};

/// File name of the figure.
pub const FILE_NAME: &str = "top-view.png";
/// Width of the figure in pixels.
pub const WIDTH: u32 = 1500;
/// How the figure is named in notes.
const FIGURE: &str = "the top view (top-view.png)";
/// Height of the title strip, in pixels.
const HEADER: u32 = 44;
/// Height of the label strip above each panel, in pixels.
const LABEL: u32 = 26;
/// Margin around each panel's chart, in pixels.
const MARGIN: u32 = 10;
/// Width of the x tick labels left of each chart, in pixels.
const Y_LABELS: u32 = 45;
/// Height of the z tick labels below each chart, in pixels.
const X_LABELS: u32 = 28;
/// Tallest plotting area of one panel, in pixels (for channels wider than long).
const MAX_PLOT_HEIGHT: u32 = 600;
/// Darkening of the capsules past the constriction exit.
const ESCAPED_SHADE: f64 = 0.55;

/// The channel as drawn: node i sits at coordinate i, walls half a node outside the outermost
/// fluid nodes, so the channel spans [−½, L − ½] in z and [−½, W − ½] in x (lattice spacings).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Channel {
    /// L: nodes along z.
    length: usize,
    /// The constriction's solid nodes: W, L_in, L_obst and the opening D centred in x.
    blocks: ConstrictionBlocks,
}

impl Channel {
    /// W: nodes along x.
    fn width(&self) -> usize {
        self.blocks.channel_width
    }

    /// The z of the constriction exit: a capsule whose centroid has z ≥ this has escaped.
    fn exit(&self) -> f64 {
        self.blocks.z_range().end as f64
    }

    /// The blocks as (z₀, x₀)–(z₁, x₁) rectangles: [`constriction_blocks`] of the nodes the fluid
    /// lattice makes solid, as channel.xmf draws them.
    fn block_rects(&self) -> Vec<[(f64, f64); 2]> {
        constriction_blocks(&self.blocks, 1)
            .iter()
            .map(|b| [(b.lo[2], b.lo[0]), (b.hi[2], b.hi[0])])
            .collect()
    }
}

/// The indices of `k` moments out of `count` meshes (in step order), spread evenly with the first
/// and the last included; all of them if `count` ≤ `k`; the last one if `k` ≤ 1.
pub fn pick_moments(count: usize, k: usize) -> Vec<usize> {
    if count == 0 {
        return Vec::new();
    }
    let k = k.clamp(1, count);
    if k == 1 {
        return vec![count - 1];
    }
    // Rounded i·(count − 1)/(k − 1): distinct, since the spacing is ≥ 1 when k ≤ count.
    (0..k)
        .map(|i| (2 * i * (count - 1) + (k - 1)) / (2 * (k - 1)))
        .collect()
}

/// Pixel size (width, height) of the plotting area of one panel for a channel `length` (z) by
/// `width` (x) lattice spacings: the figure's width less margins and labels, narrower only when
/// the channel is so wide that the panel would be taller than 600 px; the aspect ratio is true.
pub fn plot_area(length: usize, width: usize) -> (u32, u32) {
    let (l, w) = (length.max(1) as f64, width.max(1) as f64);
    let full = WIDTH - 2 * MARGIN - Y_LABELS;
    let px_w = full.min((MAX_PLOT_HEIGHT as f64 * l / w).round().max(1.0) as u32);
    let px_h = (px_w as f64 * w / l).round().max(1.0) as u32;
    (px_w, px_h)
}

/// Pixel size (width, height) of `top-view.png` with `panels` panels for a channel `length` by
/// `width` lattice spacings.
pub fn figure_size(length: usize, width: usize, panels: usize) -> (u32, u32) {
    let panel = LABEL + 2 * MARGIN + X_LABELS + plot_area(length, width).1;
    (WIDTH, HEADER + panels as u32 * panel)
}

/// Writes `top-view.png` to `png`: `moments` panels (at most one per mesh; 0 is taken as 1)
/// stacked vertically, at meshes spread evenly over those written, first and last included
/// ([`pick_moments`]). Each panel is the x–z plane (z to the right, the flow direction; x up) with
/// true aspect ratio: channel outline, constriction blocks in grey, and every capsule of the mesh
/// as the convex hull of its nodes projected on x–z, filled with the colour of its id (a fixed
/// palette, cycling), darker when the mean of its nodes has passed the constriction exit
/// (z ≥ start + length). Lengths in lattice spacings, time in time steps.
///
/// [`PlotError::NoData`] when the scene has no capsules or no constriction, or the file holds no
/// capsule mesh.
pub fn plot_top_view(results: &Results, png: &Path, moments: usize) -> Result<(), PlotError> {
    let scene = &results.scene;
    let path = &results.path;
    let no_data = |item: &str, reason: &str| PlotError::NoData {
        path: path.clone(),
        item: item.to_owned(),
        reason: reason.to_owned(),
        figure: FIGURE,
    };
    if scene.capsules.is_none() {
        return Err(no_data(
            "[capsules] in the scene",
            "a pure-fluid scene has no capsules to draw",
        ));
    }
    let g = &scene.geometry;
    let Ok(Some(blocks)) = ConstrictionBlocks::of_scene(scene) else {
        return Err(no_data(
            "geometry.constriction in the scene",
            "the top view shows capsules passing a constriction, and this channel has none",
        ));
    };
    let channel = Channel {
        length: g.length,
        blocks,
    };
    let (count, n) = results.capsule_layout(FIGURE)?;
    let names = results.mesh_names()?;
    if names.is_empty() {
        return Err(no_data(
            "/capsules/mesh/* dataset",
            "the run wrote no capsule mesh (one is written at the first step)",
        ));
    }
    let meshes = pick_moments(names.len(), moments)
        .into_iter()
        .map(|i| results.mesh(&names[i], count, n))
        .collect::<Result<Vec<Mesh>, PlotError>>()?;

    let err = draw_err(png);
    let root =
        BitMapBackend::new(png, figure_size(g.length, g.width, meshes.len())).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (header, body) = root.split_vertically(HEADER);
    header
        .draw(&Text::new(
            format!(
                "{}: top view (x–z plane), flow left → right; constriction z ∈ [{}, {}), opening D = {}; {} capsules; lattice spacings",
                scene.name,
                blocks.start,
                blocks.start + blocks.length,
                blocks.opening,
                count
            ),
            (15, 12),
            (FONT, 20).into_font(),
        ))
        .map_err(|e| err(&e))?;
    for (area, mesh) in body.split_evenly((meshes.len(), 1)).iter().zip(&meshes) {
        draw_panel(area, &channel, mesh, count).map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))
}

/// One capsule as drawn: its id, the convex hull of its nodes on the z–x plane, and whether the
/// mean of its nodes has passed the constriction exit.
struct Outline {
    id: u32,
    hull: Vec<(f64, f64)>,
    escaped: bool,
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

/// One panel: the label strip (step, time, capsules) and the x–z chart of `mesh`.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    channel: &Channel,
    mesh: &Mesh,
    count: usize,
) -> DrawResult<DB> {
    let exit = channel.exit();
    let capsules: Vec<Outline> = mesh
        .capsules()
        .map(|(id, nodes)| {
            let projected: Vec<(f64, f64)> = nodes.iter().map(|p| (p[2], p[0])).collect();
            let z: Vec<f64> = nodes
                .iter()
                .map(|p| p[2])
                .filter(|z| z.is_finite())
                .collect();
            let mean_z = z.iter().sum::<f64>() / z.len().max(1) as f64;
            Outline {
                id,
                hull: convex_hull(&projected),
                escaped: !z.is_empty() && mean_z >= exit,
            }
        })
        .collect();
    let escaped = capsules.iter().filter(|c| c.escaped).count();

    let (label, chart_area) = area.split_vertically(LABEL);
    label.draw(&Text::new(
        format!(
            "step {}, t = {} time steps: {} of {} capsules in the channel, {} of them past the constriction exit (darker)",
            mesh.step,
            format_time(mesh.time),
            capsules.len(),
            count,
            escaped
        ),
        (MARGIN as i32 + Y_LABELS as i32, 6),
        (FONT, 16).into_font(),
    ))?;
    let (plot_w, _) = plot_area(channel.length, channel.width());
    let (l, w) = (channel.length as f64, channel.width() as f64);
    let mut chart = ChartBuilder::on(&chart_area)
        .margin_top(MARGIN)
        .margin_bottom(MARGIN)
        .margin_left(MARGIN)
        .margin_right(WIDTH.saturating_sub(MARGIN + Y_LABELS + plot_w))
        .x_label_area_size(X_LABELS)
        .y_label_area_size(Y_LABELS)
        .build_cartesian_2d(-0.5..l - 0.5, -0.5..w - 0.5)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_labels(13)
        .y_labels(5)
        .x_label_formatter(&|v| format!("{v:.0}"))
        .y_label_formatter(&|v| format!("{v:.0}"))
        .label_style((FONT, 13))
        .draw()?;
    let grey = RGBColor(170, 170, 170);
    chart.draw_series(
        channel
            .block_rects()
            .into_iter()
            .map(|r| Rectangle::new(r, grey.filled())),
    )?;
    for Outline { id, hull, escaped } in &capsules {
        let base = PALETTE[*id as usize % PALETTE.len()];
        let fill = if *escaped {
            darker(base, ESCAPED_SHADE)
        } else {
            base
        };
        let mut outline = hull.clone();
        outline.extend(hull.first().copied());
        chart.draw_series([Polygon::new(hull.clone(), fill.filled())])?;
        chart.draw_series([PathElement::new(outline, darker(fill, 0.6).stroke_width(1))])?;
    }
    chart.draw_series([Rectangle::new(
        [(-0.5, -0.5), (l - 0.5, w - 0.5)],
        BLACK.stroke_width(2),
    )])?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn moments_spread_evenly_with_first_and_last() {
        assert_eq!(pick_moments(10, 4), vec![0, 3, 6, 9]);
        assert_eq!(pick_moments(5, 4), vec![0, 1, 3, 4]);
        assert_eq!(pick_moments(3, 4), vec![0, 1, 2]);
        assert_eq!(pick_moments(4, 4), vec![0, 1, 2, 3]);
        assert_eq!(pick_moments(2, 4), vec![0, 1]);
        assert_eq!(pick_moments(7, 1), vec![6]);
        assert_eq!(pick_moments(7, 0), vec![6]);
        assert_eq!(pick_moments(0, 4), Vec::<usize>::new());
        for count in 1..40 {
            for k in 1..12 {
                let m = pick_moments(count, k);
                assert_eq!(m.len(), k.min(count));
                assert!(m.windows(2).all(|w| w[0] < w[1]), "{count} {k}: {m:?}");
                assert_eq!(*m.last().unwrap(), count - 1);
                if k > 1 {
                    assert_eq!(m[0], 0);
                }
            }
        }
    }

    #[test]
    fn panels_have_the_channel_aspect_ratio() {
        // The paper's channel, 300 × 50.
        let (w, h) = plot_area(300, 50);
        assert_eq!(w, WIDTH - 2 * MARGIN - Y_LABELS);
        assert!((w as f64 / h as f64 - 6.0).abs() < 6.0 / h as f64);
        // Wider than long: capped height, still true.
        let (w, h) = plot_area(50, 300);
        assert_eq!(h, MAX_PLOT_HEIGHT);
        assert_eq!(w, 100);
        let panel = LABEL + 2 * MARGIN + X_LABELS + plot_area(300, 50).1;
        assert_eq!(figure_size(300, 50, 4), (WIDTH, HEADER + 4 * panel));
    }

    #[test]
    fn blocks_match_the_lattice() {
        // W = 50, D = 18: solid x ∈ [0, 16) and [34, 50), faces half-way between nodes.
        let c = Channel {
            length: 300,
            blocks: ConstrictionBlocks::new(50, 100, 50, 18),
        };
        assert_eq!(c.exit(), 150.0);
        assert_eq!(
            c.block_rects(),
            [[(99.5, -0.5), (149.5, 15.5)], [(99.5, 33.5), (149.5, 49.5)]]
        );
    }
}
