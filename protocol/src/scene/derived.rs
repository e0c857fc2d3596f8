//! The derived numbers of SPEC.md §1, computed from a scene: viscosity, nominal and estimated
//! real speeds, Reynolds and capillary numbers, lattice size and memory.

use std::fmt;

use super::model::{Outlet, Scene};
use super::validate::opening_width;
use crate::duct::Duct;

/// Bytes per lattice node held by the fluid solver: one f64 population set (19 values, streamed
/// in place by the AA pattern), the macroscopic fields ρ, u (4 f64) and the node-type tables
/// (≈ 8 bytes).
pub const FLUID_BYTES_PER_NODE: usize = 19 * 8 + 4 * 8 + 8;

/// Numbers derived from a scene (lattice units).
#[derive(Debug, Clone, PartialEq)]
pub struct Derived {
    /// ν = (τ − ½)/3: kinematic viscosity.
    pub viscosity: f64,
    /// u_max = f_z W²/(8ρν): the paper's nominal speed (plane Poiseuille across the width).
    pub nominal_speed: f64,
    /// γ̇ = 4 u_max / W: nominal wall shear rate.
    pub shear_rate: f64,
    /// Re = u_max r/ν (capsule radius r), if the scene has capsules.
    pub reynolds: Option<f64>,
    /// κ_s: surface shear modulus (given, or from Ca = ρνrγ̇/κ_s).
    pub shear_modulus: Option<f64>,
    /// Ca = ρνrγ̇/κ_s (given, or from κ_s).
    pub capillary_number: Option<f64>,
    /// Centre-line speed of the empty W × H duct (SPEC.md §5 series).
    pub duct_centre_speed: f64,
    /// Mean speed of the empty W × H duct.
    pub duct_mean_speed: f64,
    /// D: opening width of the constriction, if any.
    pub opening: Option<usize>,
    /// Estimated mean speed upstream of the constriction: the duct sections W × H and D × H in
    /// series (Q = f L / (μ Σ Lᵢ/kᵢ), entrance losses ignored), if there is a constriction.
    pub constricted_mean_speed: Option<f64>,
    /// Q: the flow rate (volume per step through a cross-section) of that estimate.
    pub constricted_flow_rate: Option<f64>,
    /// Lattice nodes W·H·L.
    pub nodes: usize,
    /// Nodes covered by the constriction blocks.
    pub solid_nodes: usize,
    /// Approximate memory of the fluid solver in bytes.
    pub fluid_memory_bytes: usize,
    /// Membrane nodes per capsule (10·4^level + 2) and in all, if capsules.
    pub membrane_nodes: Option<(usize, usize)>,
    /// Steps for the mean flow to travel the channel length once (flow-through time).
    pub flow_through_steps: f64,
    /// With moving walls: γ̇ = |u_w(y_max) − u_w(y_min)| / H of the imposed simple shear (then
    /// `shear_rate` is this one, Re = γ̇ r²/ν and Ca = ρνrγ̇/κ_s use it).
    pub wall_shear_rate: Option<f64>,
    /// z_out: a capsule whose centroid reaches z ≥ z_out is removed (`capsules.outlet_z`,
    /// default L − d); `None` without capsules or with `outlet = "periodic"`.
    pub outlet_z: Option<f64>,
    /// z_exit = L_in + L_obst: the constriction exit; a capsule whose centroid has passed it
    /// is an escapee (SPEC.md §6). `None` without a constriction.
    pub exit_z: Option<f64>,
    /// V_c = D·H·L_obst: fluid volume of the opening (lattice units³); t_c = V_c/Q is the
    /// flow-through time of the opening that the clog criterion counts in.
    pub opening_volume: Option<f64>,
}

impl Derived {
    /// Computes the derived numbers of a validated scene.
    pub fn of(scene: &Scene) -> Derived {
        let g = &scene.geometry;
        let f = &scene.fluid;
        let nu = (f.tau - 0.5) / 3.0;
        let mu = f.density * nu;
        let fz = f.body_force[2];
        let w = g.width as f64;
        let h = g.height as f64;
        let nominal_speed = fz * w * w / (8.0 * mu);
        let wall_shear_rate = g.moving_walls.as_ref().map(|m| {
            let d: f64 = (0..3).map(|a| (m.y_max[a] - m.y_min[a]).powi(2)).sum();
            d.sqrt() / h
        });
        let shear_rate = wall_shear_rate.unwrap_or(4.0 * nominal_speed / w);
        let duct = Duct {
            half_x: w / 2.0,
            half_y: h / 2.0,
            force: fz,
            viscosity: mu,
        };
        let (mut reynolds, mut shear_modulus, mut capillary_number, mut membrane_nodes) =
            (None, None, None, None);
        if let Some(c) = &scene.capsules {
            reynolds = Some(match wall_shear_rate {
                Some(g) => g * c.radius * c.radius / nu,
                None => nominal_speed * c.radius / nu,
            });
            let scale = f.density * nu * c.radius * shear_rate;
            match (c.capillary_number, c.shear_modulus) {
                (Some(ca), _) => {
                    capillary_number = Some(ca);
                    shear_modulus = Some(scale / ca);
                }
                (None, Some(ks)) => {
                    shear_modulus = Some(ks);
                    capillary_number = Some(scale / ks);
                }
                (None, None) => {}
            }
            let per = 10 * 4usize.pow(c.mesh_level) + 2;
            membrane_nodes = Some((per, per * c.count));
        }
        let opening = opening_width(scene).ok().flatten();
        let nodes = g.length * g.width * g.height;
        let mut solid_nodes = 0;
        let mut constricted_mean_speed = None;
        let mut constricted_flow_rate = None;
        let mut mean_for_transit = duct.mean_velocity();
        if let (Some(d), Some(c)) = (opening, &g.constriction) {
            solid_nodes = (g.width - d) * g.height * c.length;
            let k_wide = Duct::conductance(w / 2.0, h / 2.0);
            let k_narrow = Duct::conductance(d as f64 / 2.0, h / 2.0);
            let l_total = g.length as f64;
            let l_narrow = c.length as f64;
            let resistance = (l_total - l_narrow) / k_wide + l_narrow / k_narrow;
            let q = fz * l_total / (mu * resistance);
            let mean = q / (w * h);
            constricted_mean_speed = Some(mean);
            constricted_flow_rate = Some(q);
            mean_for_transit = mean;
        }
        let outlet_z = scene.capsules.as_ref().and_then(|c| match c.outlet {
            Outlet::Remove => Some(c.outlet_z.unwrap_or(g.length as f64 - 2.0 * c.radius)),
            Outlet::Periodic => None,
        });
        let exit_z = g.constriction.as_ref().map(|c| (c.start + c.length) as f64);
        let opening_volume = match (opening, &g.constriction) {
            (Some(d), Some(c)) => Some((d * g.height * c.length) as f64),
            _ => None,
        };
        Derived {
            viscosity: nu,
            nominal_speed,
            shear_rate,
            reynolds,
            shear_modulus,
            capillary_number,
            duct_centre_speed: duct.velocity(0.0, 0.0),
            duct_mean_speed: duct.mean_velocity(),
            opening,
            constricted_mean_speed,
            constricted_flow_rate,
            nodes,
            solid_nodes,
            fluid_memory_bytes: nodes * FLUID_BYTES_PER_NODE,
            membrane_nodes,
            flow_through_steps: g.length as f64 / mean_for_transit,
            wall_shear_rate,
            outlet_z,
            exit_z,
            opening_volume,
        }
    }
}

impl fmt::Display for Derived {
    fn fmt(&self, out: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            out,
            "  kinematic viscosity   ν = (τ−½)/3          {:.6}",
            self.viscosity
        )?;
        writeln!(
            out,
            "  nominal speed         u_max = f_z W²/(8ρν) {:.4e}",
            self.nominal_speed
        )?;
        match self.wall_shear_rate {
            Some(g) => {
                writeln!(
                    out,
                    "  wall shear rate       γ̇ = |Δu_w|/H         {g:.4e}  (moving walls: simple shear)"
                )?;
                if let Some(re) = self.reynolds {
                    writeln!(out, "  Reynolds number       Re = γ̇ r²/ν          {re:.4}")?;
                }
            }
            None => {
                writeln!(
                    out,
                    "  nominal shear rate    γ̇ = 4 u_max/W        {:.4e}",
                    self.shear_rate
                )?;
                if let Some(re) = self.reynolds {
                    writeln!(out, "  Reynolds number       Re = u_max r/ν       {re:.4}")?;
                }
            }
        }
        if let (Some(ks), Some(ca)) = (self.shear_modulus, self.capillary_number) {
            writeln!(
                out,
                "  shear modulus         κ_s (= G_s; E_s = 3κ_s) {ks:.4e}"
            )?;
            writeln!(
                out,
                "  capillary number      Ca = ρνrγ̇/κ_s        {ca:.4e}  (K = 1/Ca = {:.1}; Ca_E = Ca/3 = {:.4e} in the E_s = 3κ_s convention)",
                1.0 / ca,
                ca / 3.0
            )?;
        }
        writeln!(
            out,
            "  empty-duct speeds     centre {:.4e}, mean {:.4e}  (SPEC §5 series)",
            self.duct_centre_speed, self.duct_mean_speed
        )?;
        if let (Some(d), Some(u)) = (self.opening, self.constricted_mean_speed) {
            writeln!(
                out,
                "  constriction          D = {d} nodes; mean speed upstream ≤ {u:.4e} (duct sections in series, an upper bound: entrance losses ignored)"
            )?;
        }
        writeln!(
            out,
            "  flow-through time     L/ū ≈ {:.3e} steps",
            self.flow_through_steps
        )?;
        if let (Some(z), Some(v), Some(q)) =
            (self.exit_z, self.opening_volume, self.constricted_flow_rate)
        {
            writeln!(
                out,
                "  escapees              centroid z ≥ {z}; opening volume V_c = {v}, t_c = V_c/Q ≈ {:.3e} steps at the estimated flow",
                v / q
            )?;
        }
        if let Some(z) = self.outlet_z {
            writeln!(
                out,
                "  outlet                capsules removed when their centroid reaches z = {z}"
            )?;
        }
        writeln!(
            out,
            "  lattice               {} nodes ({} solid, {} fluid)",
            self.nodes,
            self.solid_nodes,
            self.nodes - self.solid_nodes
        )?;
        if let Some((per, all)) = self.membrane_nodes {
            writeln!(
                out,
                "  membrane nodes        {per} per capsule, {all} in all"
            )?;
        }
        write!(
            out,
            "  fluid memory          ≈ {:.1} MB (one f64 population set + fields)",
            self.fluid_memory_bytes as f64 / 1e6
        )
    }
}
