//! `clogsim check`: a scene's summary and its derived numbers (SPEC.md §1).

use protocol::scene::{DEFAULT_REPULSION_STRENGTH, Derived, Scene};

use crate::report::PAPER_FORCE;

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
    if let Some(note) = repulsion_note(scene) {
        out.push_str(&note);
    }
    out
}

/// A note when the scene drives harder than the paper but keeps a repulsion ε̄ below the
/// paper's default scaled with the force: the load pressing membranes together grows with the
/// driving force, and reports/stability.txt measured overlaps (negative gaps) at 10× the
/// paper's force with ε̄ = 1e-4, none with 1e-3.
fn repulsion_note(scene: &Scene) -> Option<String> {
    let c = scene.capsules.as_ref()?;
    let f = scene.fluid.body_force;
    let ratio = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt() / PAPER_FORCE;
    let scaled = DEFAULT_REPULSION_STRENGTH * ratio;
    (ratio > 1.5 && c.repulsion_strength < scaled).then(|| {
        format!(
            "note: the body force is {ratio:.1}× the paper's but capsules.repulsion_strength = {:e} \
             (the paper-force default is {DEFAULT_REPULSION_STRENGTH:e}); at 10× the paper's force 1e-4 let membranes overlap \
             and 1e-3 did not (reports/stability.txt): consider repulsion_strength = {scaled:.1e}, \
             scaled with the force\n",
            c.repulsion_strength
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::scene::parse_scene;

    fn paper_scene(overrides: &[&str]) -> Scene {
        let text = include_str!("../../cases/paper-d2.25-ca0.01-seed1.toml");
        let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        parse_scene(text, "paper.toml", "paper", &o).unwrap()
    }

    #[test]
    fn a_harder_drive_with_the_paper_repulsion_gets_a_note() {
        // The paper's force and ε̄: nothing to say.
        assert_eq!(repulsion_note(&paper_scene(&[])), None);
        // 10× the force with the paper's ε̄: the note, with the scaled suggestion.
        let hard = paper_scene(&["fluid.body_force=[0.0, 0.0, 2.22e-5]"]);
        let note = repulsion_note(&hard).unwrap();
        assert!(note.contains("10.0×") && note.contains("1.0e-3"), "{note}");
        assert!(describe_scene("paper.toml", &hard).contains(&note));
        // … and none once ε̄ is scaled.
        let scaled = paper_scene(&[
            "fluid.body_force=[0.0, 0.0, 2.22e-5]",
            "capsules.repulsion_strength=1e-3",
        ]);
        assert_eq!(repulsion_note(&scaled), None);
        // A pure-fluid scene has no repulsion.
        let text = include_str!("../../cases/duct-flow.toml");
        let fluid = parse_scene(text, "duct.toml", "duct", &[]).unwrap();
        assert_eq!(repulsion_note(&fluid), None);
    }
}
