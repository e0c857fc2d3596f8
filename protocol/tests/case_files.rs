//! The scene files in `cases/` (cases/README.md), beyond their validity (scene_files.rs): every
//! one is named after its file (the default name, so `--out` and the README agree), has its row
//! in cases/README.md, and every `paper-d*` file is the paper's scene (SPEC.md §1) with only the
//! knobs of the state diagram changed — D/d, Ca, the arrangement seed and ε̄ — as its name says.

use std::path::PathBuf;

use protocol::scene::{Scene, load_scene};

/// The repository root (the protocol crate sits in it).
fn workspace() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/.."))
}

/// The paper's body force f_z (SPEC.md §1).
const PAPER_FORCE: f64 = 2.22e-6;

fn case_files() -> Vec<PathBuf> {
    let dir = workspace().join("cases");
    let entries = match std::fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) => panic!("cannot list {}: {e}", dir.display()),
    };
    let mut files: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
}

fn stem(path: &std::path::Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn load(path: &std::path::Path) -> Scene {
    match load_scene(path, &[]) {
        Ok(s) => s,
        Err(e) => panic!("{}: {e}", path.display()),
    }
}

#[test]
fn every_case_is_named_after_its_file() {
    let files = case_files();
    assert!(
        files.len() >= 5,
        "cases/ has only {} scene files",
        files.len()
    );
    for file in &files {
        let scene = load(file);
        assert_eq!(scene.name, stem(file), "{}: `name`", file.display());
    }
}

#[test]
fn every_case_has_its_row_in_the_cases_readme_and_every_row_its_file() {
    let readme_path = workspace().join("cases/README.md");
    let readme = match std::fs::read_to_string(&readme_path) {
        Ok(t) => t,
        Err(e) => panic!("{}: {e}", readme_path.display()),
    };
    let files = case_files();
    for file in &files {
        let row = format!("| `{}.toml` |", stem(file));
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

#[test]
fn every_paper_case_is_the_papers_scene() {
    let paper: Vec<PathBuf> = case_files()
        .into_iter()
        .filter(|f| stem(f).starts_with("paper-d"))
        .collect();
    assert!(paper.len() >= 3, "only {} paper-d* cases", paper.len());
    for file in &paper {
        let s = load(file);
        let at = file.display();
        let g = &s.geometry;
        assert_eq!(
            (g.width, g.height, g.length),
            (50, 15, 300),
            "{at}: channel"
        );
        let c = match &g.constriction {
            Some(c) => c,
            None => panic!("{at}: no constriction"),
        };
        assert_eq!((c.start, c.length), (100, 50), "{at}: constriction");
        assert_eq!(s.fluid.tau, 1.0, "{at}: τ");
        assert_eq!(s.fluid.body_force, [0.0, 0.0, PAPER_FORCE], "{at}: f");
        let caps = match &s.capsules {
            Some(c) => c,
            None => panic!("{at}: no capsules"),
        };
        assert_eq!(caps.count, 38, "{at}: N");
        assert_eq!(caps.radius, 4.0, "{at}: r");
        assert_eq!(caps.mesh_level, 3, "{at}: 642 nodes per capsule");
        // The file name states D/d, Ca and the seed: they must be what the scene holds.
        let name = stem(file);
        let field = |prefix: &str| -> String {
            name.split('-')
                .find_map(|p| p.strip_prefix(prefix))
                .unwrap_or_else(|| panic!("{at}: no `{prefix}…` in the name"))
                .to_owned()
        };
        let ratio: f64 = field("d").parse().unwrap_or(f64::NAN);
        assert_eq!(c.width_ratio, Some(ratio), "{at}: D/d of the name");
        let ca: f64 = field("ca").parse().unwrap_or(f64::NAN);
        assert_eq!(caps.capillary_number, Some(ca), "{at}: Ca of the name");
        let seed: u64 = field("seed").parse().unwrap_or(u64::MAX);
        assert_eq!(caps.placement.seed, Some(seed), "{at}: seed of the name");
        if let Some((_, eps)) = name.split_once("-eps") {
            let eps: f64 = eps.parse().unwrap_or(f64::NAN);
            assert_eq!(caps.repulsion_strength, eps, "{at}: ε̄ of the name");
        }
    }
}
