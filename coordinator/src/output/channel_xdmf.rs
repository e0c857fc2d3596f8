//! The XDMF sidecar `channel.xmf`: the solid boundaries of the channel — its no-slip walls and
//! the constriction blocks — so that ParaView (VTK's XDMF reader) shows the capsules of
//! `capsules.xmf` and the fields of `results.xmf` inside the channel that shapes them. The
//! geometry does not change during a run: one spatial collection, no time, the few corner
//! coordinates inline in the XML (nothing in results.h5).
//!
//! Coordinates are lattice spacings Δx with node i at coordinate i, as in the other sidecars:
//! the half-way bounce-back walls lie half a node outside the outermost fluid nodes, at −½ and
//! n − ½ along each non-periodic axis, and the faces of a block lie half-way between its solid
//! nodes and the fluid nodes beside them (SPEC.md §1, §2).

use std::path::Path;

use protocol::scene::{Axis, ConstrictionBlocks, Scene};

use super::OutputError;
use super::xdmf::{DOCUMENT_END, document_start, write_sidecar};

/// File name of the sidecar in the run's output directory.
pub const CHANNEL_XMF_NAME: &str = "channel.xmf";

/// An axis-aligned solid box: corners `lo` and `hi` as [x, y, z] in lattice spacings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolidBox {
    /// Lower corner [x, y, z].
    pub lo: [f64; 3],
    /// Upper corner [x, y, z].
    pub hi: [f64; 3],
}

impl SolidBox {
    /// The 8 corners in VTK's (and XDMF's) hexahedron order: the face z = lo counter-clockwise
    /// seen from +z, then the face z = hi in the same order.
    pub fn corners(&self) -> [[f64; 3]; 8] {
        let ([x0, y0, z0], [x1, y1, z1]) = (self.lo, self.hi);
        [
            [x0, y0, z0],
            [x1, y0, z0],
            [x1, y1, z0],
            [x0, y1, z0],
            [x0, y0, z1],
            [x1, y0, z1],
            [x1, y1, z1],
            [x0, y1, z1],
        ]
    }

    /// Whether the point `p` = [x, y, z] lies inside the box (faces excluded).
    pub fn contains(&self, p: [f64; 3]) -> bool {
        (0..3).all(|a| self.lo[a] < p[a] && p[a] < self.hi[a])
    }
}

/// The solid boundaries of a scene's channel of W × H × L nodes.
#[derive(Debug, Clone, PartialEq)]
pub struct ChannelGeometry {
    /// [W, H, L]: nodes along x, y, z.
    pub size: [usize; 3],
    /// Periodic axes [x, y, z]: no wall across them.
    pub periodic: [bool; 3],
    /// The constriction's solid blocks: the one at low x, then the one at high x (none without a
    /// constriction; one side is left out when it has no solid node).
    pub blocks: Vec<SolidBox>,
}

impl ChannelGeometry {
    /// The geometry of `scene`: walls on the non-periodic axes, and the two blocks of its
    /// constriction, solid for the same nodes as the fluid lattice makes solid — z ∈ [start,
    /// start + length), the full height, x < (W − D)/2 and x ≥ (W − D)/2 + D.
    ///
    /// Errors with the scene field and what to change when the opening width cannot be derived
    /// (as `clogsim check` reports it).
    pub fn of(scene: &Scene) -> Result<ChannelGeometry, protocol::scene::FieldProblem> {
        let g = &scene.geometry;
        let size = [g.width, g.height, g.length];
        let periodic = [Axis::X, Axis::Y, Axis::Z].map(|a| g.periodic.contains(&a));
        let blocks = ConstrictionBlocks::of_scene(scene)?
            .map(|b| constriction_blocks(&b, g.height))
            .unwrap_or_default();
        Ok(ChannelGeometry {
            size,
            periodic,
            blocks,
        })
    }

    /// The no-slip walls as quadrilaterals (4 corners [x, y, z] each, in order around the
    /// face): the planes −½ and n − ½ of every non-periodic axis, spanning the whole box along
    /// the other two.
    pub fn wall_quads(&self) -> Vec<[[f64; 3]; 4]> {
        let far = self.size.map(|n| n as f64 - 0.5);
        let mut quads = Vec::new();
        for axis in 0..3 {
            if self.periodic[axis] {
                continue;
            }
            let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
            for position in [-0.5, far[axis]] {
                let corner = |a: f64, b: f64| {
                    let mut p = [0.0; 3];
                    p[axis] = position;
                    p[u] = a;
                    p[v] = b;
                    p
                };
                quads.push([
                    corner(-0.5, -0.5),
                    corner(far[u], -0.5),
                    corner(far[u], far[v]),
                    corner(-0.5, far[v]),
                ]);
            }
        }
        quads
    }

    /// The XDMF 3 document: a spatial collection "channel" of a uniform grid "walls"
    /// (quadrilaterals) and, when there is a constriction, a uniform grid "constriction"
    /// (hexahedra); a grid with no cell is left out. Corners inline as XML data.
    pub fn xmf_text(&self) -> String {
        let mut s = document_start("channel", "Spatial");
        let walls: Vec<[f64; 3]> = self.wall_quads().into_iter().flatten().collect();
        push_grid(&mut s, "walls", "Quadrilateral", 4, &walls);
        let blocks: Vec<[f64; 3]> = self.blocks.iter().flat_map(SolidBox::corners).collect();
        push_grid(&mut s, "constriction", "Hexahedron", 8, &blocks);
        s.push_str(DOCUMENT_END);
        s
    }
}

/// The constriction's solid blocks `blocks` in a channel H = `height` nodes high, as boxes:
/// their node ranges ([`ConstrictionBlocks`], the nodes the fluid lattice makes solid) over the
/// full height, with faces half-way between nodes. The low-x block first; a side without a
/// solid node is left out. channel.xmf and the top view (`clogsim plot`) draw these.
pub fn constriction_blocks(blocks: &ConstrictionBlocks, height: usize) -> Vec<SolidBox> {
    let [z0, z1] = blocks.z_faces();
    let (y0, y1) = (-0.5, height as f64 - 0.5);
    blocks
        .x_faces()
        .into_iter()
        .map(|[x0, x1]| SolidBox {
            lo: [x0, y0, z0],
            hi: [x1, y1, z1],
        })
        .collect()
}

/// Appends a uniform grid `name` of cells of `per_cell` corners each, `points` listed cell by
/// cell (cell k joins points k·per_cell …); nothing when there are no points.
fn push_grid(s: &mut String, name: &str, topology: &str, per_cell: usize, points: &[[f64; 3]]) {
    if points.is_empty() {
        return;
    }
    let cells = points.len() / per_cell;
    let connectivity = (0..points.len())
        .map(|i| i.to_string())
        .collect::<Vec<_>>()
        .join(" ");
    let coordinates = points
        .iter()
        .map(|p| format!("{} {} {}", p[0], p[1], p[2]))
        .collect::<Vec<_>>()
        .join("\n            ");
    s.push_str(&format!(
        r#"      <Grid Name="{name}" GridType="Uniform">
        <Topology TopologyType="{topology}" NumberOfElements="{cells}">
          <DataItem Dimensions="{cells} {per_cell}" NumberType="UInt" Precision="4" Format="XML">{connectivity}</DataItem>
        </Topology>
        <Geometry GeometryType="XYZ">
          <DataItem Dimensions="{n} 3" NumberType="Float" Precision="8" Format="XML">
            {coordinates}
          </DataItem>
        </Geometry>
      </Grid>
"#,
        n = points.len()
    ));
}

/// Writes `DIR/channel.xmf` for `scene` (atomically: a crash leaves the old file or the new one).
///
/// Errors: [`OutputError::Invalid`] naming the scene field when the opening width cannot be
/// derived; [`OutputError::Io`] when the file cannot be written.
pub fn write_channel_xmf(dir: &Path, scene: &Scene) -> Result<(), OutputError> {
    let path = dir.join(CHANNEL_XMF_NAME);
    let geometry = ChannelGeometry::of(scene).map_err(|p| {
        OutputError::invalid(
            &path,
            format!(
                "the channel geometry needs {} (now {}): {}",
                p.field, p.value, p.allowed
            ),
        )
    })?;
    write_sidecar(&path, &geometry.xmf_text())
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::scene::paper_scene;

    #[test]
    fn blocks_are_the_lattice_solid_nodes() {
        // The paper's channel at D/d = 1.25 (D = 10 of W = 50): every node inside a block is
        // solid in the fluid lattice, every solid node is inside a block.
        for ratio in [1.0, 1.25, 3.25] {
            let scene = paper_scene(1, ratio, 0.001, 1, 1).expect("paper scene");
            let geometry = ChannelGeometry::of(&scene).expect("paper geometry");
            assert_eq!(geometry.blocks.len(), 2);
            let lattice = fluid_proc::lattice::Lattice::from_scene(&scene);
            let [w, h, l] = geometry.size;
            let mut solid = 0;
            for z in 0..l {
                for y in 0..h {
                    for x in 0..w {
                        let p = [x as f64, y as f64, z as f64];
                        let inside = geometry.blocks.iter().any(|b| b.contains(p));
                        assert_eq!(inside, lattice.solid[lattice.index(x, y, z)], "{p:?}");
                        solid += usize::from(inside);
                    }
                }
            }
            let d = (ratio * 8.0) as usize;
            assert_eq!(solid, (w - d) * h * 50, "D/d = {ratio}");
        }
    }

    #[test]
    fn walls_only_across_non_periodic_axes() {
        let g = ChannelGeometry {
            size: [50, 15, 300],
            periodic: [false, false, true],
            blocks: Vec::new(),
        };
        let quads = g.wall_quads();
        assert_eq!(quads.len(), 4);
        // x walls at −½ and 49.5 spanning y ∈ [−½, 14.5], z ∈ [−½, 299.5].
        assert!(quads[0].iter().all(|p| p[0] == -0.5));
        assert!(quads[1].iter().all(|p| p[0] == 49.5));
        assert!(quads[2].iter().all(|p| p[1] == -0.5));
        assert!(quads[3].iter().all(|p| p[1] == 14.5));
        assert!(
            quads
                .iter()
                .flatten()
                .all(|p| p[2] == -0.5 || p[2] == 299.5)
        );
        let text = g.xmf_text();
        assert!(text.contains(r#"TopologyType="Quadrilateral" NumberOfElements="4""#));
        assert!(!text.contains("constriction"), "no blocks, no grid");
        let open = ChannelGeometry {
            periodic: [true; 3],
            ..g
        };
        assert!(open.wall_quads().is_empty());
    }
}
