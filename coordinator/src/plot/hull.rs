//! The convex hull of points in the plane (Andrew's monotone chain).

/// The convex hull of `points`, counter-clockwise, starting at the lowest-leftmost point (smallest
/// first coordinate, then smallest second), without repeating it at the end and without collinear
/// points on the edges. Non-finite points are ignored. Fewer than three distinct points give those
/// points (sorted); points all on one line give its two end points.
pub fn convex_hull(points: &[(f64, f64)]) -> Vec<(f64, f64)> {
    let mut p: Vec<(f64, f64)> = points
        .iter()
        .copied()
        .filter(|(a, b)| a.is_finite() && b.is_finite())
        .collect();
    p.sort_by(|u, v| u.0.total_cmp(&v.0).then(u.1.total_cmp(&v.1)));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let mut lower = chain(p.iter().copied());
    let mut upper = chain(p.iter().rev().copied());
    // Each chain ends where the other starts.
    lower.pop();
    upper.pop();
    lower.append(&mut upper);
    lower
}

/// One half of the hull: the points of `sorted` that make only counter-clockwise turns.
fn chain(sorted: impl Iterator<Item = (f64, f64)>) -> Vec<(f64, f64)> {
    // z component of (a − o) × (b − o): > 0 when o → a → b turns counter-clockwise.
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut out: Vec<(f64, f64)> = Vec::new();
    for q in sorted {
        while let [.., o, a] = out[..] {
            if cross(o, a, q) > 0.0 {
                break;
            }
            out.pop();
        }
        out.push(q);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::convex_hull;

    #[test]
    fn square_with_inner_and_edge_points() {
        let pts = [
            (1.0, 1.0),
            (0.0, 0.0),
            (2.0, 0.0),
            (1.0, 0.0), // on an edge: dropped
            (2.0, 2.0),
            (0.5, 1.5),
            (0.0, 2.0),
            (2.0, 2.0), // duplicate
        ];
        assert_eq!(
            convex_hull(&pts),
            vec![(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)]
        );
    }

    #[test]
    fn circle_points_all_on_hull_counter_clockwise() {
        let pts: Vec<(f64, f64)> = (0..12)
            .map(|i| {
                let a = i as f64 * std::f64::consts::TAU / 12.0;
                (3.0 + a.cos(), -1.0 + a.sin())
            })
            .chain([(3.0, -1.0), (3.2, -0.9), (f64::NAN, 0.0)])
            .collect();
        let h = convex_hull(&pts);
        assert_eq!(h.len(), 12);
        let area: f64 = (0..h.len())
            .map(|i| {
                let (a, b) = (h[i], h[(i + 1) % h.len()]);
                a.0 * b.1 - b.0 * a.1
            })
            .sum::<f64>()
            / 2.0;
        // Positive signed area: counter-clockwise; regular 12-gon of radius 1 has area 3.
        assert!((area - 3.0).abs() < 1e-12, "area {area}");
    }

    #[test]
    fn degenerate_inputs() {
        assert!(convex_hull(&[]).is_empty());
        assert_eq!(convex_hull(&[(1.0, 2.0), (1.0, 2.0)]), vec![(1.0, 2.0)]);
        assert_eq!(
            convex_hull(&[(2.0, 2.0), (0.0, 0.0), (1.0, 1.0)]),
            vec![(0.0, 0.0), (2.0, 2.0)]
        );
    }
}
