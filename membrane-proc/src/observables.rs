//! Per-capsule observables: what a shear-flow or constriction run reports about each capsule,
//! computed from one capsule's node positions X_i and velocities u_i and its triangle mesh.
//!
//! Everything is in lattice units: lengths in lattice spacings Δx, velocities in Δx per time
//! step, volumes in Δx³, areas in Δx², angles in radians. The mesh must be closed, with its
//! triangles counter-clockwise seen from outside (as [`crate::icosphere()`] builds them), and the
//! positions must be one continuous image of the capsule (not wrapped into a periodic box).
//!
//! # Definitions
//!
//! The capsule is treated as the homogeneous solid body Ω enclosed by its membrane. By the
//! divergence theorem every volume integral is a sum over signed tetrahedra (o, x₀, x₁, x₂), one
//! per triangle, against a reference point o near the capsule (the node mean):
//!
//! - volume V = ∫_Ω dV = Σ_t V_t, V_t = (x₀−o)·((x₁−o)×(x₂−o))/6;
//! - centroid c = (1/V) ∫_Ω x dV = o + (1/V) Σ_t V_t (p + q + r)/4, with p, q, r = x₀−o, x₁−o,
//!   x₂−o. This is the centre of the enclosed volume, not the node mean: the two differ whenever
//!   the nodes are not spread evenly over the membrane;
//! - second moment S = ∫_Ω (x−c)(x−c)ᵀ dV, from the exact second moment of each tetrahedron
//!   with one corner at o, ∫ (x−o)(x−o)ᵀ dV = (V_t/20)(ppᵀ + qqᵀ + rrᵀ + ssᵀ), s = p + q + r,
//!   and the parallel-axis shift S = S_o − V (c−o)(c−o)ᵀ. The inertia tensor of unit density is
//!   I = tr(S) 𝟙 − S; both have the same principal axes.
//!
//! **Equivalent ellipsoid** (Ramanujan & Pozrikidis 1998, J. Fluid Mech. 361, 117; Krüger's
//! thesis, 2011, ch. 7): the homogeneous ellipsoid with the same volume-normalised inertia tensor.
//! A solid ellipsoid with semi-axes a, b, c has principal moments I₁ = V(b² + c²)/5,
//! I₂ = V(a² + c²)/5, I₃ = V(a² + b²)/5, i.e. principal second moments S₁ = Va²/5, S₂ = Vb²/5,
//! S₃ = Vc²/5 (S₁ = (I₂ + I₃ − I₁)/2). So the semi-axes are a_k = √(5 λ_k / V), λ_k the
//! eigenvalues of S, reported in descending order with their unit principal axes.
//!
//! **Shear plane.** A simple shear u = γ̇ y x̂ has a flow axis (x̂: the velocity direction), a
//! gradient axis (ŷ: the direction in which the velocity changes) and a vorticity axis (ẑ, the
//! third one). Of the three principal axes of the equivalent ellipsoid, the one most aligned with
//! the vorticity axis (largest |e_k·ẑ|) is excluded; L and B are the larger and the smaller of
//! the two remaining semi-axes.
//!
//! - **Taylor deformation** D = (L − B)/(L + B): 0 for a sphere, → 1 for a long thin body.
//! - **Inclination** θ: the angle between the in-plane major axis (the principal axis of L) and
//!   the flow axis, θ = atan2(e_L·ŷ, e_L·x̂) folded into (−π/2, π/2] (an axis has no sign).
//!   θ > 0 when the major axis tilts from +flow towards +gradient; a tank-treading capsule in
//!   u = γ̇ y x̂ with γ̇ > 0 settles at 0 < θ < π/4. For a nearly spherical capsule (L ≈ B) θ is
//!   ill-defined and only noise.
//!
//! **Drift**: volume_drift = (V − V₀)/V₀ and area_drift = (A − A₀)/A₀ against the reference
//! (stress-free) volume V₀ and area A₀, signed; A = Σ_t |(x₁−x₀)×(x₂−x₀)|/2.
//!
//! **Velocity**: the plain mean of the node velocities, ū = (1/n) Σ_i u_i, computed as
//! u₀ + (1/n) Σ_i (u_i − u₀) so that a uniform velocity (rigid translation) comes out exactly. It
//! is not the rate of change of the volume centroid, though on an evenly meshed capsule the two
//! agree to mesh accuracy.
//!
//! No allocation: all sums are on the stack (3×3 eigenproblem by [`nalgebra::SymmetricEigen`]).

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// The observables of one capsule at one instant (lattice units throughout).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CapsuleObservables {
    /// c: centroid of the enclosed volume (lattice units Δx).
    pub centroid: [f64; 3],
    /// ū: mean node velocity (Δx per time step).
    pub velocity: [f64; 3],
    /// V: enclosed volume (Δx³).
    pub volume: f64,
    /// A: membrane area (Δx²).
    pub area: f64,
    /// (V − V₀)/V₀, signed, dimensionless.
    pub volume_drift: f64,
    /// (A − A₀)/A₀, signed, dimensionless.
    pub area_drift: f64,
    /// Semi-axes of the equivalent ellipsoid, descending (Δx).
    pub semi_axes: [f64; 3],
    /// Unit principal axis of each semi-axis (`principal_axes[k]` belongs to `semi_axes[k]`);
    /// the sign of each axis is arbitrary.
    pub principal_axes: [[f64; 3]; 3],
    /// Taylor deformation D = (L − B)/(L + B) in the shear plane, dimensionless, in [0, 1).
    pub taylor_deformation: f64,
    /// Inclination θ of the in-plane major axis against the flow axis, radians in (−π/2, π/2],
    /// positive towards +gradient.
    pub inclination: f64,
}

impl CapsuleObservables {
    /// Observables of a capsule that is absent (left the domain, not yet inserted, or broken):
    /// every number NaN, so that a fixed-size output table can still hold a row for it.
    pub fn absent() -> CapsuleObservables {
        let nan = f64::NAN;
        CapsuleObservables {
            centroid: [nan; 3],
            velocity: [nan; 3],
            volume: nan,
            area: nan,
            volume_drift: nan,
            area_drift: nan,
            semi_axes: [nan; 3],
            principal_axes: [[nan; 3]; 3],
            taylor_deformation: nan,
            inclination: nan,
        }
    }

    /// Whether this is an [`absent`](Self::absent) record (its volume is NaN).
    pub fn is_absent(&self) -> bool {
        self.volume.is_nan()
    }
}

/// Why the observables of a capsule cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ObservablesError {
    /// Flow and gradient axes are not two different axes among 0 (x), 1 (y), 2 (z).
    #[error(
        "flow axis {flow} and gradient axis {gradient} must be two different axes of 0 (x), 1 (y), 2 (z)"
    )]
    Axes {
        /// The flow axis given.
        flow: usize,
        /// The gradient axis given.
        gradient: usize,
    },
    /// No nodes or no triangles.
    #[error("empty capsule mesh: {nodes} nodes, {triangles} triangles")]
    Empty {
        /// Nodes given.
        nodes: usize,
        /// Triangles given.
        triangles: usize,
    },
    /// Positions and velocities differ in length.
    #[error("{positions} node positions but {velocities} node velocities")]
    Lengths {
        /// Positions given.
        positions: usize,
        /// Velocities given.
        velocities: usize,
    },
    /// A triangle names a node beyond the positions.
    #[error("triangle {triangle} = {nodes:?} names a node beyond the {count} nodes")]
    NodeIndex {
        /// Index of the triangle.
        triangle: usize,
        /// Its node indices.
        nodes: [u32; 3],
        /// Number of nodes given.
        count: usize,
    },
    /// The reference volume or area is not finite and positive.
    #[error("reference volume {volume} and area {area} must be finite and > 0")]
    Reference {
        /// V₀ given.
        volume: f64,
        /// A₀ given.
        area: f64,
    },
    /// The enclosed volume is not finite and positive: non-finite positions, an inverted or
    /// open mesh, or a collapsed capsule.
    #[error(
        "enclosed volume {volume} is not finite and > 0 (non-finite positions, an inverted or open mesh, or a collapsed capsule)"
    )]
    Volume {
        /// V measured.
        volume: f64,
    },
    /// The 3×3 eigenproblem of the second-moment tensor did not converge.
    #[error("the eigen-decomposition of the second-moment tensor did not converge")]
    Eigen,
}

/// Computes the [`CapsuleObservables`] of one capsule (definitions in the [module
/// docs](self)).
///
/// - `positions`: node positions X_i (Δx), one continuous image of the capsule;
/// - `velocities`: node velocities u_i (Δx per time step), one per node;
/// - `triangles`: node indices, counter-clockwise seen from outside;
/// - `reference_volume` V₀ (Δx³) and `reference_area` A₀ (Δx²) of the stress-free capsule;
/// - `flow_axis`, `gradient_axis`: 0 (x), 1 (y) or 2 (z), different; the third axis is the
///   vorticity axis.
///
/// Positions and velocities may be `nalgebra::Vector3<f64>` or `[f64; 3]`. Allocates nothing;
/// cost O(nodes + triangles).
pub fn capsule_observables<P, U>(
    positions: &[P],
    velocities: &[U],
    triangles: &[[u32; 3]],
    reference_volume: f64,
    reference_area: f64,
    flow_axis: usize,
    gradient_axis: usize,
) -> Result<CapsuleObservables, ObservablesError>
where
    P: Copy + Into<[f64; 3]>,
    U: Copy + Into<[f64; 3]>,
{
    if flow_axis > 2 || gradient_axis > 2 || flow_axis == gradient_axis {
        return Err(ObservablesError::Axes {
            flow: flow_axis,
            gradient: gradient_axis,
        });
    }
    let vorticity_axis = 3 - flow_axis - gradient_axis;
    if positions.is_empty() || triangles.is_empty() {
        return Err(ObservablesError::Empty {
            nodes: positions.len(),
            triangles: triangles.len(),
        });
    }
    if positions.len() != velocities.len() {
        return Err(ObservablesError::Lengths {
            positions: positions.len(),
            velocities: velocities.len(),
        });
    }
    let finite_positive = |v: f64| v.is_finite() && v > 0.0;
    if !finite_positive(reference_volume) || !finite_positive(reference_area) {
        return Err(ObservablesError::Reference {
            volume: reference_volume,
            area: reference_area,
        });
    }

    let x = |i: usize| Vector3::from(positions[i].into());
    let n = positions.len() as f64;

    // Reference point o: the node mean, as x₀ + mean(x_i − x₀) (no digits lost far from the
    // origin, and o is near the capsule so the tetrahedron sums cancel little).
    let x0 = x(0);
    let o = x0
        + (0..positions.len())
            .map(|i| x(i) - x0)
            .sum::<Vector3<f64>>()
            / n;

    // Mean velocity, exact for a uniform velocity.
    let u0 = Vector3::from(velocities[0].into());
    let velocity = u0
        + velocities
            .iter()
            .map(|&u| Vector3::from(u.into()) - u0)
            .sum::<Vector3<f64>>()
            / n;

    // Volume, first and second moments about o, and area: one pass over the triangles.
    let mut six_volume = 0.0;
    let mut first = Vector3::zeros(); // Σ 6V_t (p + q + r)
    let mut second = Matrix3::zeros(); // Σ 6V_t (ppᵀ + qqᵀ + rrᵀ + ssᵀ)
    let mut twice_area = 0.0;
    for (t, &tri) in triangles.iter().enumerate() {
        let [a, b, c] = tri.map(|v| v as usize);
        if a.max(b).max(c) >= positions.len() {
            return Err(ObservablesError::NodeIndex {
                triangle: t,
                nodes: tri,
                count: positions.len(),
            });
        }
        let (p, q, r) = (x(a) - o, x(b) - o, x(c) - o);
        let v6 = p.dot(&q.cross(&r));
        let s = p + q + r;
        six_volume += v6;
        first += s * v6;
        second +=
            (p * p.transpose() + q * q.transpose() + r * r.transpose() + s * s.transpose()) * v6;
        twice_area += (q - p).cross(&(r - p)).norm();
    }
    let volume = six_volume / 6.0;
    if !finite_positive(volume) || !second.iter().all(|v| v.is_finite()) {
        return Err(ObservablesError::Volume { volume });
    }
    let area = twice_area / 2.0;
    // c − o = (1/V) Σ V_t s/4.
    let d = first / (4.0 * six_volume);
    let centroid = o + d;
    // S = S_o − V d dᵀ, S_o = Σ (V_t/20)(…).
    let moment = second / 120.0 - d * d.transpose() * volume;
    let moment = (moment + moment.transpose()) * 0.5;

    let eigen =
        SymmetricEigen::try_new(moment, f64::EPSILON, 10_000).ok_or(ObservablesError::Eigen)?;
    let mut order = [0usize, 1, 2];
    order.sort_unstable_by(|&i, &j| eigen.eigenvalues[j].total_cmp(&eigen.eigenvalues[i]));
    let semi_axes = order.map(|k| (5.0 * eigen.eigenvalues[k].max(0.0) / volume).sqrt());
    let principal_axes = order.map(|k| {
        let e = eigen.eigenvectors.column(k).normalize();
        [e[0], e[1], e[2]]
    });

    // Exclude the principal axis most aligned with the vorticity axis; of the other two (already
    // in descending order) the first is L, the second B.
    let vorticity_like = (0..3)
        .max_by(|&i, &j| {
            principal_axes[i][vorticity_axis]
                .abs()
                .total_cmp(&principal_axes[j][vorticity_axis].abs())
        })
        .unwrap_or(2);
    let mut in_plane = (0..3).filter(|&k| k != vorticity_like);
    let (major, minor) = match (in_plane.next(), in_plane.next()) {
        (Some(i), Some(j)) => (i, j),
        // Unreachable: two of three indices remain.
        _ => (0, 1),
    };
    let (l, b) = (semi_axes[major], semi_axes[minor]);
    let taylor_deformation = if l + b > 0.0 { (l - b) / (l + b) } else { 0.0 };
    let e = principal_axes[major];
    let inclination = fold_half_turn(e[gradient_axis].atan2(e[flow_axis]));

    Ok(CapsuleObservables {
        centroid: centroid.into(),
        velocity: velocity.into(),
        volume,
        area,
        volume_drift: (volume - reference_volume) / reference_volume,
        area_drift: (area - reference_area) / reference_area,
        semi_axes,
        principal_axes,
        taylor_deformation,
        inclination,
    })
}

/// The angle of an axis (a direction without sign) folded from (−π, π] into (−π/2, π/2].
fn fold_half_turn(theta: f64) -> f64 {
    use std::f64::consts::{FRAC_PI_2, PI};
    if theta > FRAC_PI_2 {
        theta - PI
    } else if theta <= -FRAC_PI_2 {
        theta + PI
    } else {
        theta
    }
}

#[cfg(test)]
mod tests {
    use super::fold_half_turn;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn folding_keeps_the_axis_and_lands_in_the_half_open_interval() {
        for k in -40..=40 {
            let theta = k as f64 * PI / 40.0;
            let f = fold_half_turn(theta);
            assert!(f > -FRAC_PI_2 && f <= FRAC_PI_2, "{theta} → {f}");
            // Same axis: differs by a multiple of π.
            let turns = (theta - f) / PI;
            assert!((turns - turns.round()).abs() < 1e-12, "{theta} → {f}");
        }
        assert_eq!(fold_half_turn(-FRAC_PI_2), FRAC_PI_2);
    }
}
