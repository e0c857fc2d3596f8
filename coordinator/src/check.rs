//! `clogsim check`: a scene's summary and its derived numbers (SPEC.md §1).

use protocol::scene::{DEFAULT_REPULSION_STRENGTH, Derived, FORMER_REPULSION_STRENGTH, Scene};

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
    if let Some((c, f)) = scene
        .capsules
        .as_ref()
        .and_then(|c| c.friction.map(|f| (c, f)))
    {
        out.push_str(&format!(
            "  contact friction      μ = {}, k_t = {:e}{} (beyond the paper: Coulomb cap on a tangential spring per contact)\n",
            f.coefficient,
            f.stiffness_for(c.repulsion_strength, c.repulsion_range),
            match f.contacts {
                protocol::scene::FrictionContacts::All => "",
                protocol::scene::FrictionContacts::Walls => ", at the walls and blocks only",
                protocol::scene::FrictionContacts::Capsules => ", between capsules only",
            }
        ));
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

/// Strongest drive, in units of the paper's body force, at which the default ε̄ was measured to
/// keep every membrane apart (reports/stability.txt: the stiff capsules at D/d = 1.25, 10×).
const MEASURED_FORCE_RATIO: f64 = 10.0;

/// A note when the scene's repulsion ε̄ is weaker than measured to be safe: below the default
/// (1e-4, the former default, let the paper's stiffest capsules overlap at the paper's force and
/// at 10× it), or not scaled with a drive stronger than the 10× at which the default was
/// measured (the load pressing membranes together grows with the driving force).
fn repulsion_note(scene: &Scene) -> Option<String> {
    let c = scene.capsules.as_ref()?;
    let f = scene.fluid.body_force;
    let ratio = (f[0] * f[0] + f[1] * f[1] + f[2] * f[2]).sqrt() / PAPER_FORCE;
    let eps = c.repulsion_strength;
    if eps < DEFAULT_REPULSION_STRENGTH {
        return Some(format!(
            "note: capsules.repulsion_strength = {eps:e} is below the default {DEFAULT_REPULSION_STRENGTH:e}; \
             {FORMER_REPULSION_STRENGTH:e} let membranes overlap at the paper's force (stiff capsules, Ca = 0.001, jammed at the \
             D/d = 2 opening: reports/paper-runs/README.md) and at 10× it (D/d = 1.25: reports/stability.txt); \
             watch the minimum gap (/capsules/health/min_gap) or set repulsion_strength = {DEFAULT_REPULSION_STRENGTH:e}\n"
        ));
    }
    let scaled = DEFAULT_REPULSION_STRENGTH * ratio / MEASURED_FORCE_RATIO;
    (ratio > 1.5 * MEASURED_FORCE_RATIO && eps < scaled).then(|| {
        format!(
            "note: the body force is {ratio:.1}× the paper's, beyond the {MEASURED_FORCE_RATIO}× at which \
             capsules.repulsion_strength = {DEFAULT_REPULSION_STRENGTH:e} was measured to keep membranes apart \
             (reports/stability.txt), and the scene keeps {eps:e}: consider repulsion_strength = {scaled:.1e}, \
             scaled with the force\n"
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
    fn a_repulsion_weaker_than_measured_gets_a_note() {
        // The paper's force with the default ε̄, and 10× the force with it: nothing to say.
        assert_eq!(repulsion_note(&paper_scene(&[])), None);
        let hard = paper_scene(&["fluid.body_force=[0.0, 0.0, 2.22e-5]"]);
        assert_eq!(repulsion_note(&hard), None);
        // The former default at the paper's force: the note names the measured overlaps.
        let weak = paper_scene(&["capsules.repulsion_strength=1e-4"]);
        let note = repulsion_note(&weak).unwrap();
        assert!(note.contains("1e-4") && note.contains("overlap"), "{note}");
        assert!(describe_scene("paper.toml", &weak).contains(&note));
        // 20× the force is beyond what was measured: the suggestion scales with it …
        let harder = paper_scene(&["fluid.body_force=[0.0, 0.0, 4.44e-5]"]);
        let note = repulsion_note(&harder).unwrap();
        assert!(note.contains("20.0×") && note.contains("2.0e-3"), "{note}");
        // … and none once ε̄ is scaled.
        let scaled = paper_scene(&[
            "fluid.body_force=[0.0, 0.0, 4.44e-5]",
            "capsules.repulsion_strength=2e-3",
        ]);
        assert_eq!(repulsion_note(&scaled), None);
        // A pure-fluid scene has no repulsion.
        let text = include_str!("../../cases/duct-flow.toml");
        let fluid = parse_scene(text, "duct.toml", "duct", &[]).unwrap();
        assert_eq!(repulsion_note(&fluid), None);
    }

    #[test]
    fn contact_friction_is_shown_with_its_stiffness() {
        assert!(!describe_scene("paper.toml", &paper_scene(&[])).contains("friction"));
        let rough = paper_scene(&["capsules.friction.coefficient=0.5"]);
        let text = describe_scene("paper.toml", &rough);
        assert!(
            text.contains("contact friction      μ = 0.5, k_t = 1.6e-2 (beyond the paper"),
            "{text}"
        );
        let walls = paper_scene(&[
            "capsules.friction.coefficient=0.5",
            "capsules.friction.contacts=\"walls\"",
        ]);
        assert!(
            describe_scene("paper.toml", &walls)
                .contains("k_t = 1.6e-2, at the walls and blocks only")
        );
    }
}
