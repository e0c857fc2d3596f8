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
