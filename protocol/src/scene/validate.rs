//! Semantic checks of a parsed scene: ranges, consistency between sections, and what the code
//! supports. Each problem names the field, its value and what is allowed.

use super::load::FieldProblem;
use super::model::{Axis, Capsules, MembraneModel, Scene, WallRepulsion};

fn problem(field: &str, value: impl std::fmt::Display, allowed: &str) -> FieldProblem {
    FieldProblem {
        field: field.to_owned(),
        value: value.to_string(),
        allowed: allowed.to_owned(),
    }
}

fn positive(field: &str, v: f64) -> Result<(), FieldProblem> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(problem(field, v, "must be a finite number > 0"))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), FieldProblem> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(problem(field, v, "must be a finite number ≥ 0"))
    }
}

/// Checks a scene; returns the first problem found.
pub fn validate(scene: &Scene) -> Result<(), FieldProblem> {
    let g = &scene.geometry;
    for (field, n) in [
        ("geometry.length", g.length),
        ("geometry.width", g.width),
        ("geometry.height", g.height),
    ] {
        if n == 0 {
            return Err(problem(field, n, "must be at least 1 lattice node"));
        }
    }
    if !g.periodic.contains(&Axis::Z) {
        return Err(problem(
            "geometry.periodic",
            format!("{:?}", g.periodic),
            "must contain \"z\": inlet/outlet boundaries are not implemented, the flow is periodic along z",
        ));
    }
    for (i, a) in g.periodic.iter().enumerate() {
        if g.periodic[..i].contains(a) {
            return Err(problem(
                "geometry.periodic",
                format!("{:?}", g.periodic),
                "each axis may appear once",
            ));
        }
    }
    let cells = g.length as u128 * g.width as u128 * g.height as u128;
    if cells > u32::MAX as u128 {
        return Err(problem(
            "geometry",
            format!("{} × {} × {} = {cells} nodes", g.width, g.height, g.length),
            "at most 2³² − 1 lattice nodes are supported",
        ));
    }

    let f = &scene.fluid;
    if !(f.tau.is_finite() && f.tau > 0.5) {
        return Err(problem(
            "fluid.tau",
            f.tau,
            "must be > 0.5 (ν = (τ − ½)/3 must be positive); τ ≈ 0.6–1.5 is the accurate range",
        ));
    }
    if f.body_force.iter().any(|c| !c.is_finite()) {
        return Err(problem(
            "fluid.body_force",
            format!("{:?}", f.body_force),
            "must be three finite numbers [f_x, f_y, f_z]",
        ));
    }
    positive("fluid.density", f.density)?;
    positive("fluid.trt_magic", f.trt_magic)?;

    if let Some(c) = &scene.capsules {
        validate_capsules(scene, c)?;
    }
    if let Some(c) = &g.constriction {
        if c.length == 0 || c.start + c.length > g.length {
            return Err(problem(
                "geometry.constriction",
                format!("start = {}, length = {}", c.start, c.length),
                &format!(
                    "the blocks must lie inside the channel: length ≥ 1 and start + length ≤ geometry.length = {}",
                    g.length
                ),
            ));
        }
        opening_width(scene)?;
    }

    if let Some(m) = &g.moving_walls {
        if g.periodic.contains(&Axis::Y) {
            return Err(problem(
                "geometry.moving_walls",
                "given with a periodic y axis",
                "moving walls bound the y axis: remove \"y\" from geometry.periodic",
            ));
        }
        for (field, u) in [
            ("geometry.moving_walls.y_min", m.y_min),
            ("geometry.moving_walls.y_max", m.y_max),
        ] {
            if u.iter().any(|c| !c.is_finite()) || u[1] != 0.0 {
                return Err(problem(
                    field,
                    format!("{u:?}"),
                    "must be [u_x, 0, u_z] with finite numbers: a wall moves along itself only",
                ));
            }
            let speed = (u[0] * u[0] + u[2] * u[2]).sqrt();
            if speed > 0.1 {
                return Err(problem(
                    field,
                    format!("{u:?} (|u| = {speed})"),
                    "|u_w| must stay ≤ 0.1 (Mach number ≪ 1 in lattice units; 0.01–0.05 is accurate)",
                ));
            }
        }
    }

    let r = &scene.run;
    if r.steps == 0 {
        return Err(problem("run.steps", r.steps, "must be at least 1"));
    }
    if r.status_interval == 0 {
        return Err(problem(
            "run.status_interval",
            r.status_interval,
            "must be at least 1 step",
        ));
    }
    if let Some(t) = r.steady_tolerance {
        positive("run.steady_tolerance", t)?;
    }
    positive("run.stall_timeout_s", r.stall_timeout_s)?;
    if let Some(k) = r.observables_interval
        && k % r.status_interval != 0
    {
        return Err(problem(
            "run.observables_interval",
            k,
            &format!(
                "must be 0 (none) or a multiple of run.status_interval = {} (observables are sampled at status records)",
                r.status_interval
            ),
        ));
    }
    for (field, program) in [
        ("participants.fluid", &scene.participants.fluid),
        ("participants.membrane", &scene.participants.membrane),
    ] {
        if let Some(p) = program
            && p.first().is_none_or(|exe| exe.trim().is_empty())
        {
            return Err(problem(
                field,
                format!("{p:?}"),
                "must be [\"program\", \"argument\", …] with a program name or path first",
            ));
        }
    }
    if scene.participants.membrane.is_some() && scene.capsules.is_none() {
        return Err(problem(
            "participants.membrane",
            format!("{:?}", scene.participants.membrane),
            "needs a [capsules] section: a scene without capsules runs no membrane participant",
        ));
    }
    let clog = &r.clog;
    positive("run.clog.window", clog.window)?;
    positive("run.clog.blockage", clog.blockage)?;
    positive("run.clog.progress", clog.progress)?;
    positive("run.clog.entrance_depth", clog.entrance_depth)?;
    if clog.blockage > clog.window {
        return Err(problem(
            "run.clog.blockage",
            clog.blockage,
            &format!(
                "must not exceed run.clog.window = {} (a blockage is recorded before it can become a clog)",
                clog.window
            ),
        ));
    }
    Ok(())
}

fn validate_capsules(scene: &Scene, c: &Capsules) -> Result<(), FieldProblem> {
    let g = &scene.geometry;
    if c.count == 0 {
        return Err(problem(
            "capsules.count",
            c.count,
            "must be at least 1; leave out the [capsules] table for a pure-fluid scene",
        ));
    }
    positive("capsules.radius", c.radius)?;
    let smallest = g.width.min(g.height) as f64;
    if 2.0 * c.radius >= smallest {
        return Err(problem(
            "capsules.radius",
            c.radius,
            &format!(
                "the diameter 2r must be smaller than the channel's smallest side ({smallest})"
            ),
        ));
    }
    if c.mesh_level > 6 {
        return Err(problem(
            "capsules.mesh_level",
            c.mesh_level,
            "must be 0–6 (3 = 1280 triangles, the paper's mesh)",
        ));
    }
    match (c.capillary_number, c.shear_modulus) {
        (Some(ca), None) => {
            positive("capsules.capillary_number", ca)?;
            if scene.fluid.body_force[2] <= 0.0 && scene.geometry.moving_walls.is_none() {
                return Err(problem(
                    "capsules.capillary_number",
                    ca,
                    "needs a positive fluid.body_force[2] or geometry.moving_walls (the shear rate γ̇ follows from them); give capsules.shear_modulus instead",
                ));
            }
        }
        (None, Some(ks)) => positive("capsules.shear_modulus", ks)?,
        (Some(ca), Some(ks)) => {
            return Err(problem(
                "capsules.capillary_number",
                format!("{ca} (and shear_modulus = {ks})"),
                "give either capillary_number or shear_modulus, not both",
            ));
        }
        (None, None) => {
            return Err(problem(
                "capsules.capillary_number",
                "missing",
                "give capillary_number (Ca) or shear_modulus (κ_s)",
            ));
        }
    }
    if c.model == MembraneModel::Skalak {
        positive("capsules.skalak_c", c.skalak_c)?;
    }
    non_negative("capsules.bending_ratio", c.bending_ratio)?;
    non_negative("capsules.volume_modulus", c.volume_modulus)?;
    non_negative("capsules.repulsion_strength", c.repulsion_strength)?;
    positive("capsules.repulsion_range", c.repulsion_range)?;
    if let Some(f) = &c.friction {
        non_negative("capsules.friction.coefficient", f.coefficient)?;
        if let Some(k) = f.stiffness {
            positive("capsules.friction.stiffness", k)?;
        }
        if c.wall_repulsion != WallRepulsion::Surface {
            return Err(problem(
                "capsules.friction",
                "with wall_repulsion = \"solid-nodes\"",
                "friction acts at the surface law's contacts only: drop capsules.wall_repulsion (the default \"surface\") or drop [capsules.friction]",
            ));
        }
    }
    let p = &c.placement;
    non_negative("capsules.placement.min_gap", p.min_gap)?;
    match (&p.region_z, &p.centres) {
        (Some([z0, z1]), None) => {
            let (z0, z1) = (*z0, *z1);
            if !(z0.is_finite()
                && z1.is_finite()
                && z0 >= 0.0
                && z1 <= g.length as f64
                && z1 - z0 >= 2.0 * c.radius)
            {
                return Err(problem(
                    "capsules.placement.region_z",
                    format!("[{z0}, {z1}]"),
                    &format!(
                        "must be [z_min, z_max] with 0 ≤ z_min, z_max ≤ geometry.length = {}, and at least one diameter (2r = {}) long",
                        g.length,
                        2.0 * c.radius
                    ),
                ));
            }
            if p.seed.is_none() {
                return Err(problem(
                    "capsules.placement.seed",
                    "missing",
                    "the random placement in region_z needs a seed (any integer, e.g. seed = 1)",
                ));
            }
        }
        (None, Some(centres)) => {
            if centres.len() != c.count {
                return Err(problem(
                    "capsules.placement.centres",
                    format!("{} centres", centres.len()),
                    &format!(
                        "must give one centre per capsule (capsules.count = {})",
                        c.count
                    ),
                ));
            }
            let size = [g.width as f64, g.height as f64, g.length as f64];
            for (k, centre) in centres.iter().enumerate() {
                let inside = (0..3).all(|a| {
                    centre[a].is_finite() && centre[a] >= -0.5 && centre[a] <= size[a] - 0.5
                });
                if !inside {
                    return Err(problem(
                        &format!("capsules.placement.centres[{k}]"),
                        format!("{centre:?}"),
                        &format!(
                            "must lie in the channel: −½ ≤ x ≤ {}, −½ ≤ y ≤ {}, −½ ≤ z ≤ {} (node coordinates)",
                            size[0] - 0.5,
                            size[1] - 0.5,
                            size[2] - 0.5
                        ),
                    ));
                }
            }
        }
        (Some(_), Some(_)) => {
            return Err(problem(
                "capsules.placement.centres",
                "given together with region_z",
                "give either region_z (random placement) or centres (explicit), not both",
            ));
        }
        (None, None) => {
            return Err(problem(
                "capsules.placement.region_z",
                "missing",
                "give region_z = [z_min, z_max] (random, seeded placement) or centres = [[x, y, z], …]",
            ));
        }
    }
    if let Some(z) = c.outlet_z {
        let l = g.length as f64;
        if !(z.is_finite() && z > 0.0 && z <= l) {
            return Err(problem(
                "capsules.outlet_z",
                z,
                &format!(
                    "must lie in (0, L = {l}]: capsules are removed when their centroid reaches it"
                ),
            ));
        }
        if let Some(k) = &g.constriction
            && z <= (k.start + k.length) as f64
        {
            return Err(problem(
                "capsules.outlet_z",
                z,
                &format!(
                    "must lie downstream of the constriction exit z = {} (capsules are counted as escaped there before they are removed)",
                    k.start + k.length
                ),
            ));
        }
    }
    Ok(())
}

/// D: the constriction's opening width in lattice nodes, from `width` or `width_ratio` × 2r.
pub fn opening_width(scene: &Scene) -> Result<Option<usize>, FieldProblem> {
    let g = &scene.geometry;
    let Some(c) = &g.constriction else {
        return Ok(None);
    };
    let d = match (c.width, c.width_ratio) {
        (Some(d), None) => d,
        (None, Some(ratio)) => {
            positive("geometry.constriction.width_ratio", ratio)?;
            let Some(caps) = &scene.capsules else {
                return Err(problem(
                    "geometry.constriction.width_ratio",
                    ratio,
                    "D/d needs the capsule diameter: add a [capsules] table or give geometry.constriction.width (D in nodes)",
                ));
            };
            let exact = ratio * 2.0 * caps.radius;
            let rounded = exact.round();
            if (exact - rounded).abs() > 1e-9 {
                return Err(problem(
                    "geometry.constriction.width_ratio",
                    ratio,
                    &format!(
                        "D = (D/d)·2r = {exact} must be a whole number of lattice nodes; choose D/d as a multiple of 1/{}",
                        2.0 * caps.radius
                    ),
                ));
            }
            rounded as usize
        }
        (Some(_), Some(_)) => {
            return Err(problem(
                "geometry.constriction.width",
                "given together with width_ratio",
                "give either width (D in nodes) or width_ratio (D/d), not both",
            ));
        }
        (None, None) => {
            return Err(problem(
                "geometry.constriction.width",
                "missing",
                "give width (D in nodes) or width_ratio (D/d)",
            ));
        }
    };
    if d == 0 || d > g.width || (g.width - d) % 2 != 0 {
        return Err(problem(
            "geometry.constriction.width",
            d,
            &format!(
                "the opening D must satisfy 1 ≤ D ≤ W = {} with W − D even, so that it can be centred in x",
                g.width
            ),
        ));
    }
    Ok(Some(d))
}
