//! Helpers of the end-to-end tests: small scenes and the location of the built executables.

use std::path::PathBuf;

use protocol::scene::{Scene, parse_scene};

/// A small duct scene (W×H×L nodes) running `steps` steps with status every `status` steps.
pub fn small_duct(width: usize, height: usize, length: usize, steps: u64, status: u64) -> Scene {
    let text = format!(
        r#"
name = "small-duct"
[geometry]
length = {length}
width = {width}
height = {height}
[fluid]
tau = 0.8
body_force = [0.0, 0.0, 1e-5]
[run]
steps = {steps}
status_interval = {status}
final_fields = true
stall_timeout_s = 10.0
"#
    );
    match parse_scene(&text, "small-duct (test)", "small-duct", &[]) {
        Ok(s) => s,
        Err(e) => panic!("test scene invalid: {e}"),
    }
}

/// TOML of a short channel 16 × 12 × 60 with a constriction z ∈ [20, 30) of opening D = 12
/// (D/d = 2) and two soft capsules (r = 3, level 2) upstream of it, in a strong body force;
/// `run` is the body of the `[run]` table.
pub fn two_capsule_channel(name: &str, run: &str) -> String {
    format!(
        r#"
name = "{name}"
[geometry]
length = 60
width = 16
height = 12
[geometry.constriction]
start = 20
length = 10
width = 12
[fluid]
tau = 1.0
body_force = [0.0, 0.0, 4e-4]
[capsules]
count = 2
radius = 3.0
mesh_level = 2
capillary_number = 0.05
[capsules.placement]
centres = [[7.5, 5.5, 6.0], [7.5, 5.5, 13.5]]
[run]
{run}
"#
    )
}

/// The directory holding the workspace's built executables (`target/<profile>`), found from
/// the running test executable (`target/<profile>/deps/…`).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_default();
    exe.parent()
        .and_then(|d| d.parent())
        .map(PathBuf::from)
        .unwrap_or_default()
}

/// Path of a built workspace executable; panics with the command that builds it if missing.
pub fn executable(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.is_file(),
        "{} is missing: run `cargo build --workspace --bins` first (make test does)",
        p.display()
    );
    p
}

/// The workspace root.
pub fn workspace() -> PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the tests crate sits in the workspace")
        .to_path_buf()
}

/// `<workspace>/.venv/bin/python3`, else `python3` on PATH; `None` when there is none.
pub fn find_python() -> Option<PathBuf> {
    let venv = workspace().join(".venv/bin/python3");
    if venv.is_file() {
        return Some(venv);
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join("python3"))
        .find(|p| p.is_file())
}

/// The python3 to use for `what`, after checking that it imports `modules` (e.g.
/// `"iceoryx2, numpy"`); `None` (skip, with a message) only when there is no python3 at all.
/// Panics, saying what to run, when python3 exists but lacks the modules.
pub fn python_with(modules: &str, what: &str) -> Option<PathBuf> {
    let Some(python) = find_python() else {
        println!(
            "skipping {what}: python3 not found (neither .venv/bin/python3 nor python3 on PATH)"
        );
        return None;
    };
    let check = std::process::Command::new(&python)
        .args(["-c", &format!("import {modules}")])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", python.display()));
    assert!(
        check.status.success(),
        "{} cannot import {modules}, which {what} needs: run `scripts/python-env.sh` (or `make test`) \
         to create .venv with them (examples/python/requirements.txt)\n{}",
        python.display(),
        String::from_utf8_lossy(&check.stderr)
    );
    Some(python)
}

/// The f64 dataset `name` of an open results file as bit patterns (for bit-for-bit
/// comparisons); panics naming the dataset if it cannot be read.
pub fn bits_f64(file: &hdf5::File, name: &str) -> Vec<u64> {
    file.dataset(name)
        .and_then(|d| d.read_raw::<f64>())
        .unwrap_or_else(|e| panic!("{name}: {e}"))
        .iter()
        .map(|v| v.to_bits())
        .collect()
}
