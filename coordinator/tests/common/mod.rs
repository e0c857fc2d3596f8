//! Shared by the results-file test binaries.

use std::sync::{Mutex, MutexGuard};

/// One test at a time in a binary whose tests both write HDF5 files in-process and start
/// child processes. Between `fork` and `exec` a child holds a copy of every open descriptor,
/// and with it HDF5's `flock` on a results file the parent has open; a test that closes its
/// file and reopens it in that window gets "unable to lock file, errno = 11". The children
/// mark every inherited descriptor close-on-exec, so the lock goes with the `exec`, but the
/// window is real on a loaded machine. Hold the guard for the whole test.
pub fn one_test_at_a_time() -> MutexGuard<'static, ()> {
    static FORK_AND_HDF5: Mutex<()> = Mutex::new(());
    FORK_AND_HDF5
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

/// The workspace's `.venv/bin/python3` (which `make test` fills with scripts/python-env.sh) when
/// it exists, else `python3` on PATH: the same choice as the tests crate's `find_python`, so
/// that a plain `cargo test` in a checkout with `.venv` runs the checks too.
fn python3() -> std::path::PathBuf {
    let venv = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python3");
    if venv.is_file() {
        venv
    } else {
        "python3".into()
    }
}

/// Runs `python3 -c script args…` — a check of our output by a reader we did not write (h5py,
/// VTK's XDMF reader) — and fails the test with the script's output when it fails. When
/// `python3 -c "import {imports}"` fails (no python3, or the modules are missing: `make test`
/// installs them into `.venv` with scripts/python-env.sh), it prints that `test` is skipped and
/// returns false; true when the check ran and passed. python3 is [`python3`]'s.
pub fn python_check(test: &str, imports: &str, script: &str, args: &[&std::ffi::OsStr]) -> bool {
    use coordinator::run::peer::command_without_inherited_descriptors;
    use std::process::Stdio;
    let python = python3();
    let importable = command_without_inherited_descriptors(&python)
        .args(["-c", &format!("import {imports}")])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !importable {
        println!("skipping {test}: python3 with {imports} is not available");
        return false;
    }
    let out = command_without_inherited_descriptors(&python)
        .args(["-c", script])
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("{test}: cannot run {}: {e}", python.display()));
    assert!(
        out.status.success(),
        "{test}: the python check failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    true
}
