//! The Python membrane participant (examples/python/membrane_participant.py), written from
//! docs/PROTOCOL.md alone, in a real run: `clogsim run cases/python-capsule.toml` with the
//! script named by the scene (`[participants] membrane = [...]`) or by CLOGSIM_MEMBRANE_PROC. The capsule must be carried downstream with a
//! small volume drift, and a run interrupted by a checkpoint and resumed must match a run that
//! was never stopped, bit for bit.
//!
//! Needs python3 with iceoryx2 and numpy (`scripts/python-env.sh` makes `.venv` with them;
//! `make test` runs it). Without any python3 the tests say so and pass; with a python3 that lacks
//! the packages they fail, telling what to run.

use clogsim_tests::{executable, python_with, workspace};
use coordinator::output::read_capsule_series;
use hdf5::File;
use std::path::{Path, PathBuf};
use std::process::Output;

/// The python3 to use, after checking that it has the participant's packages; `None`: skip.
fn python_with_packages() -> Option<PathBuf> {
    python_with("iceoryx2, numpy", "the Python membrane participant")
}

/// Runs `clogsim ARGS` with the Python participant as the membrane and checks that it
/// succeeded (see [`clogsim_output`]).
fn clogsim(python: &Path, args: &[&str]) -> Output {
    let out = clogsim_output(python, args);
    assert!(
        out.status.success(),
        "clogsim {args:?} failed ({}):\n{}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// Runs `clogsim ARGS` with the Python participant as the membrane; the script's
/// `#!/usr/bin/env python3` finds `python` because its folder comes first on PATH.
fn clogsim_output(python: &Path, args: &[&str]) -> Output {
    let ws = workspace();
    let bin = python.parent().expect("python3 has a folder");
    let mut path = vec![bin.to_path_buf()];
    if let Some(p) = std::env::var_os("PATH") {
        path.extend(std::env::split_paths(&p));
    }
    let exe = executable("clogsim");
    assert!(
        Path::new(&exe).is_file(),
        "{} is missing: build the workspace's binaries first (`cargo build --workspace --bins`)",
        Path::new(&exe).display()
    );
    // HDF5 opens files without close-on-exec: keep other tests' files out of the child.
    let mut command = coordinator::run::peer::command_without_inherited_descriptors(&exe);
    command
        .args(args)
        .current_dir(&ws)
        .env("PATH", std::env::join_paths(path).unwrap())
        .env("CLOGSIM_FLUID_PROC", executable("fluid-proc"));
    // Unless the scene names the membrane program ([participants]), the environment does.
    if !args.iter().any(|a| a.starts_with("participants.membrane=")) {
        command.env(
            "CLOGSIM_MEMBRANE_PROC",
            ws.join("examples/python/membrane_participant.py"),
        );
    } else {
        command.env_remove("CLOGSIM_MEMBRANE_PROC");
    }
    command
        .output()
        .unwrap_or_else(|e| panic!("cannot run clogsim: {e}"))
}

fn attr(file: &File, name: &str) -> String {
    file.attr(name)
        .and_then(|a| a.read_scalar::<hdf5::types::VarLenUnicode>())
        .map(|v| v.as_str().to_owned())
        .unwrap_or_else(|e| panic!("attribute {name}: {e}"))
}

fn read_f64(file: &File, name: &str) -> Vec<f64> {
    file.dataset(name)
        .and_then(|d| d.read_raw::<f64>())
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

const SCENE: &str = "cases/python-capsule.toml";

#[test]
fn the_python_participant_carries_a_capsule_downstream() {
    let Some(python) = python_with_packages() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().to_str().unwrap();
    clogsim(
        &python,
        &[
            "run",
            SCENE,
            "--out",
            out,
            "--quiet",
            "--threads",
            "1",
            "--set",
            "run.steps=400",
            // The scene names the program (relative to the directory clogsim runs in).
            "--set",
            r#"participants.membrane=["examples/python/membrane_participant.py"]"#,
        ],
    );
    let results = dir.path().join("results.h5");
    let file = coordinator::output::open_for_reading(&results)
        .unwrap_or_else(|e| panic!("{}: {e}", results.display()));
    let state = attr(&file, "run_state");
    assert!(state.starts_with("completed"), "run_state {state:?}");
    let participants = attr(&file, "participants");
    assert!(
        participants.contains("membrane_participant.py 0.1.0"),
        "the membrane was not the Python participant: participants {participants:?}"
    );
    assert_eq!(
        file.group("capsules")
            .unwrap()
            .attr("nodes_per_capsule")
            .unwrap()
            .read_scalar::<u64>()
            .unwrap(),
        642,
        "a level-3 icosphere"
    );

    let series = read_capsule_series(&results).unwrap();
    assert_eq!(series.step.first(), Some(&0));
    assert_eq!(series.step.last(), Some(&400));
    let (c0, c1) = (series.centroid[0][0], series.centroid.last().unwrap()[0]);
    assert!((c0[2] - 10.0).abs() < 1e-9, "placed at z = 10: {c0:?}");
    // Both membranes (Rust and Python) move this capsule 3.3 nodes in 400 steps; a participant that drops
    // the velocities, misorders the arrays or advects wrongly does not.
    let dz = c1[2] - c0[2];
    assert!(
        (2.0..4.0).contains(&dz),
        "centroid moved {dz} along z: {c0:?} → {c1:?}"
    );
    assert!(
        (c1[0] - c0[0]).abs() < 0.05 && (c1[1] - c0[1]).abs() < 0.05,
        "a capsule on the duct's axis stays on it: {c0:?} → {c1:?}"
    );
    // The z steps are monotone: the capsule is carried, not shaken.
    assert!(
        series.centroid.windows(2).all(|w| w[1][0][2] > w[0][0][2]),
        "centroid z must increase at every record"
    );
    let drift = read_f64(&file, "capsules/series/volume_drift");
    let worst = drift.iter().fold(0.0_f64, |m, d| m.max(d.abs()));
    assert!(
        drift.iter().all(|d| d.is_finite()) && worst < 1e-3,
        "|ΔV|/V₀ up to {worst}"
    );
}

#[test]
fn the_python_participant_refuses_contact_friction_it_does_not_have() {
    let Some(python) = python_with_packages() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let out = clogsim_output(
        &python,
        &[
            "run",
            SCENE,
            "--out",
            dir.path().to_str().unwrap(),
            "--quiet",
            "--threads",
            "1",
            "--set",
            "capsules.friction.coefficient=0.5",
        ],
    );
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!out.status.success(), "{text}");
    assert!(
        text.contains("capsules.friction: contact friction is not implemented"),
        "{text}"
    );
}

#[test]
fn a_resumed_python_run_matches_one_never_stopped() {
    let Some(python) = python_with_packages() else {
        return;
    };
    let straight = tempfile::tempdir().unwrap();
    let split = tempfile::tempdir().unwrap();
    let (a, b) = (
        straight.path().to_str().unwrap(),
        split.path().to_str().unwrap(),
    );
    let common = [
        "--quiet",
        "--threads",
        "1",
        "--set",
        "run.mesh_interval=100",
    ];
    let mut args = vec!["run", SCENE, "--out", a, "--set", "run.steps=300"];
    args.extend(common);
    clogsim(&python, &args);
    // The first 200 steps with a checkpoint at 200, then the rest from the checkpoint.
    let mut args = vec![
        "run",
        SCENE,
        "--out",
        b,
        "--set",
        "run.steps=200",
        "--set",
        "run.checkpoint_interval=200",
    ];
    args.extend(common);
    clogsim(&python, &args);
    let ckpt = split.path().join("checkpoint/membrane.ckpt");
    let bytes = std::fs::read(&ckpt).unwrap_or_else(|e| panic!("{}: {e}", ckpt.display()));
    assert_eq!(&bytes[..8], b"CLOGCKPT");
    assert_eq!(&bytes[16..24], b"membrane");
    clogsim(
        &python,
        &["resume", b, "--steps", "300", "--quiet", "--threads", "1"],
    );

    let (fa, fb) = (
        coordinator::output::open_for_reading(straight.path().join("results.h5")).unwrap(),
        coordinator::output::open_for_reading(split.path().join("results.h5")).unwrap(),
    );
    assert!(attr(&fb, "run_state").starts_with("completed"));
    for step in ["0000000200", "0000000300"] {
        let name = format!("capsules/mesh/{step}");
        let (ma, mb) = (read_f64(&fa, &name), read_f64(&fb, &name));
        assert_eq!(ma.len(), 642 * 3, "{name}");
        assert!(
            ma.iter().zip(&mb).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{name}: the resumed run differs from the straight one"
        );
    }
}
