//! A Python observer written from docs/PROTOCOL.md alone (examples/python/watch.py) attaches
//! to a running simulation: `examples/python/check_watch.py` starts `clogsim run` on the demo
//! scene, follows it with watch.py's functions from the middle of the run to its end, and
//! checks what it saw — steps increasing at the observables interval, N₀ rows, capsules moving
//! downstream, the phases ending in `finished`, the final sample describing the last step, and
//! the values bit-identical to results.h5 (read with h5py).

use clogsim_tests::{executable, python_with, workspace};

#[test]
fn a_python_observer_sees_what_results_h5_records() {
    let Some(python) = python_with("iceoryx2, numpy, h5py", "the Python observer") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = coordinator::run::peer::command_without_inherited_descriptors(&python)
        .current_dir(workspace())
        .arg("examples/python/check_watch.py")
        .arg(executable("clogsim"))
        .arg("cases/demo.toml")
        .args([
            "--set",
            "run.steps=1450",
            "--set",
            "run.status_interval=50",
            "--set",
            "run.observables_interval=200",
            "--strict-final",
            "--out",
        ])
        .arg(dir.path().join("run"))
        .env("CLOGSIM_FLUID_PROC", executable("fluid-proc"))
        .env("CLOGSIM_MEMBRANE_PROC", executable("membrane-proc"))
        .output()
        .expect("run check_watch.py");
    assert!(
        out.status.success(),
        "check_watch.py failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}
