//! Scene parsing: every error names the file, the field, the value and what is allowed;
//! overrides work like file edits; the derived numbers match SPEC.md §1. The files in `cases/`
//! are valid, named after their files, listed in cases/README.md, and the `paper-d*` ones are
//! the paper's scene with the knobs their names state.

use protocol::scene::{
    CollisionModel, Derived, SceneError, load_scene, paper_scene, parse_scene, scene_to_toml,
};

const BASE: &str = r#"
[geometry]
length = 300
width = 50
height = 15
[geometry.constriction]
start = 100
length = 50
width_ratio = 1.25
[fluid]
tau = 1.0
body_force = [0.0, 0.0, 2.22e-6]
[capsules]
count = 38
radius = 4.0
capillary_number = 0.01
[capsules.placement]
region_z = [5.0, 95.0]
seed = 1
[run]
steps = 1000
"#;

fn parse(text: &str, overrides: &[&str]) -> Result<protocol::scene::Scene, SceneError> {
    let o: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    parse_scene(text, "test.toml", "test", &o)
}

fn message(text: &str, overrides: &[&str]) -> String {
    parse(text, overrides)
        .expect_err("must be rejected")
        .to_string()
}

#[test]
fn the_paper_scene_parses_and_derives_spec_numbers() {
    let scene = parse(BASE, &[]).unwrap();
    let d = Derived::of(&scene);
    assert!(
        (d.nominal_speed - 4.1625e-3).abs() < 1e-7,
        "u_max {}",
        d.nominal_speed
    );
    assert!((d.reynolds.unwrap() - 0.0999).abs() < 1e-4);
    assert!((d.shear_rate - 3.33e-4).abs() < 1e-7);
    assert!(
        (d.shear_modulus.unwrap() - 0.0222).abs() < 1e-6,
        "κ_s {}",
        d.shear_modulus.unwrap()
    );
    assert_eq!(d.opening, Some(10));
    assert_eq!(d.membrane_nodes, Some((642, 642 * 38)));
    assert!((d.duct_centre_speed - 3.7e-4).abs() < 0.05e-4);
    // SPEC §1: about 5e-5 mean speed upstream of a D = 10 opening; the series-resistance
    // estimate ignores entrance losses and so is an upper bound of the same order.
    let u = d.constricted_mean_speed.unwrap();
    assert!(u > 4e-5 && u < 1.5e-4, "constricted mean speed {u}");
    for (ca, ks) in [(0.001, 0.222), (0.005, 0.0444), (0.1, 0.00222)] {
        let s = parse(BASE, &[&format!("capsules.capillary_number={ca}")]).unwrap();
        let got = Derived::of(&s).shear_modulus.unwrap();
        assert!((got - ks).abs() < 1e-3 * ks, "Ca {ca}: κ_s {got}");
    }
    // κ_s given instead gives Ca back.
    let s = parse(
        &BASE.replace("capillary_number = 0.01", "shear_modulus = 0.0222"),
        &[],
    )
    .unwrap();
    assert!((Derived::of(&s).capillary_number.unwrap() - 0.01).abs() < 1e-5);
}

#[test]
fn unknown_fields_are_named_with_their_path() {
    let m = message(&BASE.replace("tau = 1.0", "tua = 1.0"), &[]);
    assert!(m.contains("test.toml") && m.contains("tua"), "{m}");
    let m = message(&BASE.replace("seed = 1", "seed = 1\nsed = 2"), &[]);
    assert!(m.contains("capsules.placement") && m.contains("sed"), "{m}");
}

#[test]
fn out_of_range_values_name_field_value_and_rule() {
    let m = message(BASE, &["fluid.tau=0.5"]);
    assert!(
        m.contains("fluid.tau") && m.contains("0.5") && m.contains("> 0.5"),
        "{m}"
    );
    assert!(
        m.contains("--set fluid.tau=0.5"),
        "the override must be named: {m}"
    );
    let m = message(&BASE.replace("tau = 1.0", "tau = 0.3"), &[]);
    assert!(m.starts_with("test.toml: field `fluid.tau` = 0.3"), "{m}");
    let m = message(BASE, &["geometry.constriction.width_ratio=1.3"]);
    assert!(m.contains("whole number"), "{m}");
    let m = message(BASE, &["capsules.radius=8"]);
    assert!(
        m.contains("capsules.radius") && m.contains("smaller"),
        "{m}"
    );
    let m = message(BASE, &["geometry.periodic=[\"x\"]"]);
    assert!(
        m.contains("geometry.periodic") && m.contains("\"z\""),
        "{m}"
    );
    let m = message(BASE, &["run.steps=0"]);
    assert!(m.contains("run.steps"), "{m}");
    let m = message(BASE, &["geometry.constriction.start=280"]);
    assert!(
        m.contains("geometry.constriction") && m.contains("inside the channel"),
        "{m}"
    );
    let m = message(BASE, &["capsules.shear_modulus=0.02"]);
    assert!(m.contains("not both"), "{m}");
}

#[test]
fn wrong_types_and_bad_syntax_are_clear() {
    let m = message(&BASE.replace("steps = 1000", "steps = \"many\""), &[]);
    assert!(m.contains("run.steps"), "{m}");
    let m = message("[geometry\nlength = 3", &[]);
    assert!(m.contains("not valid TOML"), "{m}");
    let m = message(BASE, &["fluid.collision=lbgk"]);
    assert!(
        m.contains("fluid.collision") && m.contains("bgk") && m.contains("trt"),
        "{m}"
    );
    let m = message(BASE, &["run.clog.watch=all"]);
    assert!(
        m.contains("run.clog.watch") && m.contains("entrance") && m.contains("upstream"),
        "{m}"
    );
    let m = message(BASE, &["run.clog.entrance_depth=0"]);
    assert!(
        m.contains("run.clog.entrance_depth") && m.contains("> 0"),
        "{m}"
    );
    let s = parse(BASE, &["run.clog.watch=upstream"]).unwrap();
    assert_eq!(s.run.clog.watch, protocol::scene::ClogWatched::Upstream);
}

#[test]
fn overrides_apply_and_are_validated() {
    let s = parse(
        BASE,
        &[
            "fluid.collision=trt",
            "run.steps=77",
            "fluid.body_force=[0, 0, 1e-6]",
        ],
    )
    .unwrap();
    assert_eq!(s.fluid.collision, CollisionModel::Trt);
    assert_eq!(s.run.steps, 77);
    assert_eq!(s.fluid.body_force, [0.0, 0.0, 1e-6]);
    let m = message(BASE, &["fluid"]);
    assert!(
        m.contains("--set fluid") && m.contains("path.to.field=value"),
        "{m}"
    );
    let m = message(BASE, &["run.steps.x=1"]);
    assert!(m.contains("`run.steps` is a value"), "{m}");
    // The effective scene round-trips through its TOML rendering.
    let again = parse(&scene_to_toml(&s), &[]).unwrap();
    assert_eq!(again, s);
}

/// The repository's `cases/` directory.
fn cases_dir() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../cases")
}

/// The scene files in `cases/`, sorted.
fn case_files() -> Vec<std::path::PathBuf> {
    let dir = cases_dir();
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("cannot list {}: {e}", dir.display()))
        .map(|entry| entry.unwrap().path())
        .filter(|path| path.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    assert!(
        files.len() >= 5,
        "expected the case files in {}",
        dir.display()
    );
    files
}

fn stem(path: &std::path::Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn load_case(path: &std::path::Path) -> protocol::scene::Scene {
    load_scene(path, &[]).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn every_case_file_in_the_repository_is_valid() {
    for path in case_files() {
        load_case(&path);
    }
    let m = load_scene(&cases_dir().join("no-such-case.toml"), &[])
        .unwrap_err()
        .to_string();
    assert!(
        m.contains("no-such-case.toml") && m.contains("cannot read"),
        "{m}"
    );
}

/// Named after its file (the default name, so `--out` and cases/README.md agree).
#[test]
fn every_case_file_is_named_after_its_file() {
    for path in case_files() {
        assert_eq!(
            load_case(&path).name,
            stem(&path),
            "{}: `name`",
            path.display()
        );
    }
}

#[test]
fn every_case_file_has_its_row_in_the_cases_readme_and_every_row_its_file() {
    let readme_path = cases_dir().join("README.md");
    let readme = std::fs::read_to_string(&readme_path)
        .unwrap_or_else(|e| panic!("{}: {e}", readme_path.display()));
    let files = case_files();
    for path in &files {
        let row = format!("| `{}.toml` |", stem(path));
        assert!(readme.contains(&row), "cases/README.md has no row `{row}`");
    }
    // The table's first column names files that exist.
    for line in readme.lines().filter(|l| l.starts_with("| `")) {
        let name = line
            .trim_start_matches("| `")
            .split('`')
            .next()
            .unwrap_or_default();
        assert!(
            files
                .iter()
                .any(|f| f.file_name().is_some_and(|n| n == name)),
            "cases/README.md names `{name}`, which is not in cases/"
        );
    }
}

/// Every `paper-d*` file is the paper's scene ([`paper_scene`], SPEC.md §1) with only the knobs
/// of the state diagram changed — D/d, Ca, the arrangement seed and ε̄, and contact friction μ
/// (beyond the paper) — as its name states (`paper-d<D/d>-ca<Ca>-seed<seed>[-eps<ε̄>][-mu<μ>]`),
/// and its own run section and placement gap.
#[test]
fn every_paper_case_file_is_the_papers_scene_with_the_knobs_of_its_name() {
    let paper: Vec<_> = case_files()
        .into_iter()
        .filter(|f| stem(f).starts_with("paper-d"))
        .collect();
    assert!(paper.len() >= 3, "only {} paper-d* cases", paper.len());
    for path in &paper {
        let file = load_case(path);
        let at = path.display();
        let name = stem(path);
        let field = |prefix: &str| -> String {
            name.split('-')
                .find_map(|p| p.strip_prefix(prefix))
                .unwrap_or_else(|| panic!("{at}: no `{prefix}…` in the name"))
                .to_owned()
        };
        let ratio: f64 = field("d").parse().unwrap_or(f64::NAN);
        let ca: f64 = field("ca").parse().unwrap_or(f64::NAN);
        let seed: u64 = field("seed").parse().unwrap_or(u64::MAX);
        let caps = file
            .capsules
            .as_ref()
            .unwrap_or_else(|| panic!("{at}: no capsules"));
        let mut expected = paper_scene(38, ratio, ca, seed, file.run.steps)
            .unwrap_or_else(|e| panic!("{at}: the name's knobs make no paper scene: {e}"));
        let want = expected
            .capsules
            .as_mut()
            .expect("the paper's scene has capsules");
        // A `-mu<μ>` suffix: contact friction (beyond the paper) with the default stiffness.
        let (knobs, mu) = match name.split_once("-mu") {
            Some((knobs, mu)) => (knobs, Some(mu.parse::<f64>().unwrap_or(f64::NAN))),
            None => (name.as_str(), None),
        };
        want.friction = mu.map(protocol::scene::Friction::with_coefficient);
        want.repulsion_strength = match knobs.split_once("-eps") {
            Some((_, eps)) => eps.parse().unwrap_or(f64::NAN),
            None => caps.repulsion_strength,
        };
        want.placement.min_gap = caps.placement.min_gap;
        assert_eq!(file.geometry, expected.geometry, "{at}: geometry");
        assert_eq!(file.fluid, expected.fluid, "{at}: fluid");
        assert_eq!(file.capsules, expected.capsules, "{at}: capsules");
    }
}

#[test]
fn the_shear_case_file_derives_its_numbers_from_the_walls() {
    let scene = load_scene(&cases_dir().join("capsule-shear.toml"), &[]).unwrap();
    let d = Derived::of(&scene);
    // γ̇ = 2U/H = 2·(1/60)/32, Re = γ̇ r²/ν = 0.1, Ca_E = Ca/3 = μγ̇r/(3κ_s) = 0.1.
    let g = 2.0 / 60.0 / 32.0;
    assert!((d.wall_shear_rate.unwrap() - g).abs() < 1e-15);
    assert!((d.shear_rate - g).abs() < 1e-15);
    assert!((d.reynolds.unwrap() - 0.1).abs() < 1e-12);
    assert!((d.capillary_number.unwrap() / 3.0 - 0.1).abs() < 1e-12);
}

#[test]
fn moving_walls_and_explicit_centres_are_checked() {
    let shear = |walls: &str, periodic: &str, centres: &str| {
        format!(
            "[geometry]\nlength = 32\nwidth = 32\nheight = 32\nperiodic = {periodic}\n[geometry.moving_walls]\n{walls}\n[fluid]\ntau = 1.0\nbody_force = [0.0, 0.0, 0.0]\n[capsules]\ncount = 1\nradius = 4.0\ncapillary_number = 0.3\n[capsules.placement]\n{centres}\n[run]\nsteps = 10\n"
        )
    };
    let good_walls = "y_min = [0.0, 0.0, -0.01]\ny_max = [0.0, 0.0, 0.01]";
    let xz = "[\"x\", \"z\"]";
    let one = "centres = [[15.5, 15.5, 15.5]]";
    // Ca with moving walls: κ_s from the wall shear rate, no body force needed.
    let s = parse(&shear(good_walls, xz, one), &[]).unwrap();
    let d = Derived::of(&s);
    assert!((d.shear_rate - 0.02 / 32.0).abs() < 1e-15);
    let m = message(
        &shear("y_min = [0.0, 0.01, 0.0]\ny_max = [0.0, 0.0, 0.0]", xz, one),
        &[],
    );
    assert!(
        m.contains("geometry.moving_walls.y_min") && m.contains("along itself"),
        "{m}"
    );
    let m = message(
        &shear("y_min = [0.0, 0.0, -0.5]\ny_max = [0.0, 0.0, 0.0]", xz, one),
        &[],
    );
    assert!(m.contains("0.1"), "{m}");
    let m = message(&shear(good_walls, "[\"x\", \"y\", \"z\"]", one), &[]);
    assert!(m.contains("periodic"), "{m}");
    let m = message(
        &shear(
            good_walls,
            xz,
            "centres = [[15.5, 15.5, 15.5], [5.0, 5.0, 5.0]]",
        ),
        &[],
    );
    assert!(m.contains("one centre per capsule"), "{m}");
    let m = message(
        &shear(good_walls, xz, "centres = [[15.5, 40.0, 15.5]]"),
        &[],
    );
    assert!(m.contains("centres[0]"), "{m}");
    let m = message(
        &shear(
            good_walls,
            xz,
            "centres = [[15.5, 15.5, 15.5]]\nregion_z = [0.0, 30.0]",
        ),
        &[],
    );
    assert!(m.contains("not both"), "{m}");
    let m = message(&shear(good_walls, xz, "region_z = [0.0, 30.0]"), &[]);
    assert!(m.contains("seed"), "{m}");
}
