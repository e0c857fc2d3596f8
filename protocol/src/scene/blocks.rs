//! The constriction's solid nodes (SPEC.md §1), defined once for every participant: the fluid
//! lattice marks them solid, the membrane's repulsion keeps capsules off their faces, the clog
//! watch looks at the opening between them, and the sidecars and plots draw them. Each used to
//! compute the opening's first node itself.

use std::ops::Range;

use super::load::FieldProblem;
use super::model::Scene;
use super::validate::opening_width;

/// The two solid blocks of the constriction as lattice node ranges: z ∈ [L_in, L_in + L_obst),
/// the full height, and x outside the opening of D nodes centred in the channel's W nodes —
/// x ∈ [0, x₀) and x ∈ [x₀ + D, W) with x₀ = ⌊(W − D)/2⌋ (a validated scene has W − D even, so
/// the opening is exactly centred). Node i sits at coordinate i (lattice spacings Δx); a block's
/// faces lie half-way between its solid nodes and the fluid nodes beside them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ConstrictionBlocks {
    /// W: nodes along x of the channel.
    pub channel_width: usize,
    /// L_in: first solid node index along z.
    pub start: usize,
    /// L_obst: solid nodes along z.
    pub length: usize,
    /// D: opening width in nodes, at most W.
    pub opening: usize,
}

impl ConstrictionBlocks {
    /// The blocks of a channel W = `channel_width` nodes wide with solid nodes z ∈ [`start`,
    /// `start` + `length`) and an opening of D = `opening` nodes (clamped to W: no block then).
    pub fn new(channel_width: usize, start: usize, length: usize, opening: usize) -> Self {
        ConstrictionBlocks {
            channel_width,
            start,
            length,
            opening: opening.min(channel_width),
        }
    }

    /// The blocks of `scene`'s constriction; `None` without one. Errors with the scene field
    /// and what to change when the opening width D cannot be derived (see [`opening_width`]).
    pub fn of_scene(scene: &Scene) -> Result<Option<Self>, FieldProblem> {
        let g = &scene.geometry;
        Ok(match (&g.constriction, opening_width(scene)?) {
            (Some(c), Some(d)) => Some(Self::new(g.width, c.start, c.length, d)),
            _ => None,
        })
    }

    /// x₀: the first fluid node of the opening, ⌊(W − D)/2⌋.
    pub fn opening_first_node(&self) -> usize {
        (self.channel_width - self.opening) / 2
    }

    /// Node ranges along x of the low-x block and the high-x block; a range is empty when its
    /// block has no node (D = W).
    pub fn x_ranges(&self) -> [Range<usize>; 2] {
        let x0 = self.opening_first_node();
        [0..x0, x0 + self.opening..self.channel_width]
    }

    /// Node range along z of both blocks, [L_in, L_in + L_obst).
    pub fn z_range(&self) -> Range<usize> {
        self.start..self.start + self.length
    }

    /// Whether node column (x, z) is solid (at every y).
    pub fn is_solid(&self, x: usize, z: usize) -> bool {
        self.z_range().contains(&z) && self.x_ranges().iter().any(|r| r.contains(&x))
    }

    /// [x_lo, x_hi]: the opening's faces in lattice spacings, x₀ − ½ and x₀ + D − ½.
    pub fn opening_faces(&self) -> [f64; 2] {
        let x0 = self.opening_first_node() as f64;
        [x0 - 0.5, x0 + self.opening as f64 - 0.5]
    }

    /// [z_lo, z_hi]: the blocks' upstream and downstream faces, L_in − ½ and L_in + L_obst − ½.
    pub fn z_faces(&self) -> [f64; 2] {
        [
            self.start as f64 - 0.5,
            (self.start + self.length) as f64 - 0.5,
        ]
    }

    /// The blocks' x extents in lattice spacings as [lo, hi] face pairs, low-x block first;
    /// a block without a node is left out.
    pub fn x_faces(&self) -> Vec<[f64; 2]> {
        self.x_ranges()
            .into_iter()
            .filter(|r| !r.is_empty() && self.length > 0)
            .map(|r| [r.start as f64 - 0.5, r.end as f64 - 0.5])
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::paper_scene;

    #[test]
    fn paper_blocks_leave_a_centred_opening() {
        // D/d = 1.25 with r = 4: D = 10 in W = 50, so 20 solid nodes on each side.
        let scene = paper_scene(38, 1.25, 0.1, 1, 10).unwrap();
        let b = ConstrictionBlocks::of_scene(&scene).unwrap().unwrap();
        assert_eq!(b.opening, 10);
        assert_eq!(b.x_ranges(), [0..20, 30..50]);
        assert_eq!(b.z_range(), 100..150);
        assert_eq!(b.opening_faces(), [19.5, 29.5]);
        assert_eq!(b.z_faces(), [99.5, 149.5]);
        assert_eq!(b.x_faces(), vec![[-0.5, 19.5], [29.5, 49.5]]);
        // The opening is symmetric about the channel's mid-plane x = (W − 1)/2.
        let [lo, hi] = b.opening_faces();
        assert_eq!(lo + hi, 49.0);
    }

    #[test]
    fn solid_nodes_are_the_blocks_and_nothing_else() {
        let b = ConstrictionBlocks::new(14, 5, 3, 4);
        let solid: Vec<(usize, usize)> = (0..12)
            .flat_map(|z| (0..14).map(move |x| (x, z)))
            .filter(|&(x, z)| b.is_solid(x, z))
            .collect();
        assert_eq!(solid.len(), (14 - 4) * 3);
        assert!(
            solid
                .iter()
                .all(|&(x, z)| (5..8).contains(&z) && !(5..9).contains(&x))
        );
    }

    #[test]
    fn a_full_width_opening_has_no_block() {
        let b = ConstrictionBlocks::new(10, 5, 3, 12);
        assert_eq!(b.opening, 10);
        assert!(b.x_faces().is_empty());
        assert!(!(0..10).any(|x| b.is_solid(x, 6)));
        assert_eq!(b.opening_faces(), [-0.5, 9.5]);
    }

    #[test]
    fn a_scene_without_a_constriction_has_no_blocks() {
        let mut scene = paper_scene(38, 1.25, 0.1, 1, 10).unwrap();
        scene.geometry.constriction = None;
        assert_eq!(ConstrictionBlocks::of_scene(&scene).unwrap(), None);
    }
}
