//! `clogsim check`: a scene's summary and its derived numbers (SPEC.md §1).

use protocol::scene::{Derived, Scene};

/// The text `clogsim check` prints for a validated scene.
pub fn describe_scene(file: &str, scene: &Scene) -> String {
    let g = &scene.geometry;
    let f = &scene.fluid;
    let mut out = format!("{file}: scene `{}` is valid\n", scene.name);
    out.push_str(&format!(
        "  channel               W×H×L = {}×{}×{} (x×y×z), periodic {:?}\n",
        g.width, g.height, g.length, g.periodic
    ));
    if let Some(c) = &g.constriction {
        out.push_str(&format!(
            "  constriction          z ∈ [{}, {}), opening centred in x\n",
            c.start,
            c.start + c.length
        ));
    }
    out.push_str(&format!(
        "  fluid                 τ = {}, {:?}, body force {:?}, ρ₀ = {}\n",
        f.tau, f.collision, f.body_force, f.density
    ));
    match &scene.capsules {
        Some(c) => out.push_str(&format!(
            "  capsules              {} × r = {} ({:?}, mesh level {}), placement {}\n",
            c.count,
            c.radius,
            c.model,
            c.mesh_level,
            match (&c.placement.centres, c.placement.seed) {
                (Some(_), _) => "at the given centres".to_owned(),
                (None, Some(seed)) => format!("random, seed {seed}"),
                (None, None) => "random".to_owned(),
            }
        )),
        None => out.push_str("  capsules              none (pure fluid: no membrane process)\n"),
    }
    let r = &scene.run;
    out.push_str(&format!(
        "  run                   {} steps max{}, status every {}, fields every {}\n",
        r.steps,
        r.steady_tolerance
            .map(|t| format!(", until steady (tolerance {t:e})"))
            .unwrap_or_default(),
        r.status_interval,
        if r.field_interval == 0 {
            "— (final only)".to_owned()
        } else {
            r.field_interval.to_string()
        }
    ));
    out.push_str("derived numbers (lattice units):\n");
    out.push_str(&Derived::of(scene).to_string());
    out.push('\n');
    out
}
