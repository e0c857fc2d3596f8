//! Icosphere meshes: an icosahedron whose triangles are split in four `level` times, with every
//! new node projected onto the sphere of radius r. Level 3 gives the paper's mesh: 1280
//! triangles, 642 nodes. Triangles are oriented counter-clockwise seen from outside.

use std::collections::HashMap;

use nalgebra::Vector3;

/// Largest supported subdivision level (level 6: 81 920 triangles).
pub const MAX_LEVEL: u32 = 6;

/// A closed triangle mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Node positions (lattice units), flat and contiguous.
    pub nodes: Vec<Vector3<f64>>,
    /// Triangles as node indices, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// A mesh that cannot be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    /// Subdivision level too high.
    #[error(
        "mesh level {0} is too high: at most {MAX_LEVEL} (3 = 1280 triangles, the paper's mesh)"
    )]
    Level(u32),
    /// Radius not positive and finite.
    #[error("capsule radius {0} must be a finite number > 0")]
    Radius(f64),
}

/// The icosphere of subdivision `level` and radius `radius`, centred at the origin.
pub fn icosphere(level: u32, radius: f64) -> Result<Mesh, MeshError> {
    if level > MAX_LEVEL {
        return Err(MeshError::Level(level));
    }
    if !(radius.is_finite() && radius > 0.0) {
        return Err(MeshError::Radius(radius));
    }
    let t = (1.0 + 5f64.sqrt()) / 2.0;
    let mut nodes: Vec<Vector3<f64>> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|p| Vector3::new(p[0], p[1], p[2]).normalize())
    .collect();
    let mut triangles: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..level {
        let mut midpoints: HashMap<(u32, u32), u32> = HashMap::new();
        let mut midpoint = |a: u32, b: u32, nodes: &mut Vec<Vector3<f64>>| -> u32 {
            let key = (a.min(b), a.max(b));
            *midpoints.entry(key).or_insert_with(|| {
                nodes.push(((nodes[a as usize] + nodes[b as usize]) * 0.5).normalize());
                (nodes.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(triangles.len() * 4);
        for [a, b, c] in triangles {
            let ab = midpoint(a, b, &mut nodes);
            let bc = midpoint(b, c, &mut nodes);
            let ca = midpoint(c, a, &mut nodes);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        triangles = next;
    }
    for p in &mut nodes {
        *p *= radius;
    }
    Ok(Mesh { nodes, triangles })
}

impl Mesh {
    /// A = Σ triangle areas.
    pub fn area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                self.corner_vectors(t)
                    .0
                    .cross(&self.corner_vectors(t).1)
                    .norm()
                    * 0.5
            })
            .sum()
    }

    /// V = Σ (x₀ · (x₁ × x₂))/6: enclosed volume (positive for outward orientation).
    pub fn volume(&self) -> f64 {
        self.triangles
            .iter()
            .map(|&[a, b, c]| {
                let (p, q, r) = (
                    &self.nodes[a as usize],
                    &self.nodes[b as usize],
                    &self.nodes[c as usize],
                );
                p.dot(&q.cross(r)) / 6.0
            })
            .sum()
    }

    /// Number of distinct edges.
    pub fn edge_count(&self) -> usize {
        let mut edges: Vec<(u32, u32)> = self
            .triangles
            .iter()
            .flat_map(|&[a, b, c]| [(a, b), (b, c), (c, a)])
            .map(|(a, b)| (a.min(b), a.max(b)))
            .collect();
        edges.sort_unstable();
        edges.dedup();
        edges.len()
    }

    fn corner_vectors(&self, t: &[u32; 3]) -> (Vector3<f64>, Vector3<f64>) {
        let p0 = self.nodes[t[0] as usize];
        (
            self.nodes[t[1] as usize] - p0,
            self.nodes[t[2] as usize] - p0,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn level_3_is_the_papers_mesh() {
        let m = icosphere(3, 4.0).unwrap();
        assert_eq!(m.triangles.len(), 1280);
        assert_eq!(m.nodes.len(), 642);
    }

    /// Counts 20·4^L triangles, 10·4^L + 2 nodes; Euler characteristic V − E + F = 2; every node
    /// on the sphere; every node of degree 5 (the 12 originals) or 6.
    #[test]
    fn topology_and_geometry_at_every_level() {
        for level in 0..=4 {
            let m = icosphere(level, 2.5).unwrap();
            let f = 20 * 4usize.pow(level);
            assert_eq!(m.triangles.len(), f);
            assert_eq!(m.nodes.len(), 10 * 4usize.pow(level) + 2);
            assert_eq!(m.nodes.len() as i64 - m.edge_count() as i64 + f as i64, 2);
            for p in &m.nodes {
                assert!((p.norm() - 2.5).abs() < 1e-12);
            }
            let mut degree = vec![0usize; m.nodes.len()];
            for t in &m.triangles {
                for &v in t {
                    degree[v as usize] += 1;
                }
            }
            assert_eq!(degree.iter().filter(|d| **d == 5).count(), 12);
            assert!(degree.iter().all(|d| *d == 5 || *d == 6));
        }
    }

    /// Outward orientation (every triangle's normal points away from the centre), and area and
    /// volume converging to 4πr² and 4πr³/3 from below, the error falling about 4× per level.
    #[test]
    fn orientation_and_convergence_to_the_sphere() {
        let r = 4.0;
        let mut last = (f64::INFINITY, f64::INFINITY);
        for level in 1..=5 {
            let m = icosphere(level, r).unwrap();
            for &[a, b, c] in &m.triangles {
                let (p, q, s) = (
                    m.nodes[a as usize],
                    m.nodes[b as usize],
                    m.nodes[c as usize],
                );
                assert!((q - p).cross(&(s - p)).dot(&(p + q + s)) > 0.0);
            }
            let ea = 1.0 - m.area() / (4.0 * PI * r * r);
            let ev = 1.0 - m.volume() / (4.0 / 3.0 * PI * r.powi(3));
            assert!(ea > 0.0 && ev > 0.0);
            if level > 1 {
                assert!(
                    ea < last.0 / 3.5 && ev < last.1 / 3.5,
                    "level {level}: {ea} {ev} after {last:?}"
                );
            }
            last = (ea, ev);
        }
        assert!(last.0 < 1e-3);
    }

    #[test]
    fn bad_parameters_are_errors() {
        assert_eq!(icosphere(7, 1.0), Err(MeshError::Level(7)));
        assert_eq!(icosphere(2, 0.0), Err(MeshError::Radius(0.0)));
        assert!(icosphere(2, f64::NAN).is_err());
    }
}
