//! Checkpoint and restart end to end: a run checkpointed and resumed is bit-identical to one
//! that never stopped; Ctrl-C (SIGINT) leaves a valid results file and a checkpoint, says how to
//! resume, and `clogsim resume` finishes the run.

use clogsim_tests::{bits_f64, executable, two_capsule_channel};
use coordinator::run::{RunOptions, RunSummary, resume_run, run_scene};
use hdf5::File;
use protocol::scene::{Scene, parse_scene};

/// The two-capsule channel ([`two_capsule_channel`]) for `steps` steps, checkpoints every
/// `checkpoint` steps (0: none).
fn scene_text(steps: u64, checkpoint: u64) -> String {
    let run = format!(
        "steps = {steps}\nstatus_interval = 50\nmesh_interval = 100\ncheckpoint_interval = {checkpoint}\nfield_interval = 200\nfinal_fields = false\nstall_timeout_s = 30.0"
    );
    two_capsule_channel("resume", &run)
}

fn scene(steps: u64, checkpoint: u64) -> Scene {
    parse_scene(
        &scene_text(steps, checkpoint),
        "resume (test)",
        "resume",
        &[],
    )
    .unwrap_or_else(|e| panic!("test scene invalid: {e}"))
}

/// The same channel with contact friction (μ = 0.5) and the two capsules side by side, 0.5
/// apart and 0.5 above the floor, so that the flow slides them along the floor and each other:
/// friction springs are open from the first steps on.
fn rough_scene(steps: u64, checkpoint: u64) -> Scene {
    let text = scene_text(steps, checkpoint).replace(
        "centres = [[7.5, 5.5, 6.0], [7.5, 5.5, 13.5]]",
        "centres = [[4.5, 3.0, 6.0], [11.0, 3.0, 6.3]]\nmin_gap = 0.0\n[capsules.friction]\ncoefficient = 0.5",
    );
    parse_scene(&text, "resume (test)", "resume", &[])
        .unwrap_or_else(|e| panic!("test scene invalid: {e}"))
}

fn opts(dir: &std::path::Path) -> RunOptions {
    // SAFETY: set before any thread of this test reads them; all tests set the same values.
    unsafe {
        std::env::set_var("CLOGSIM_FLUID_PROC", executable("fluid-proc"));
        std::env::set_var("CLOGSIM_MEMBRANE_PROC", executable("membrane-proc"));
    }
    RunOptions {
        out_dir: dir.to_path_buf(),
        in_process: false,
        threads: 2,
        quiet: true,
        run_on: true,
        ..RunOptions::default()
    }
}

fn u64s(file: &File, name: &str) -> Vec<u64> {
    file.dataset(name)
        .and_then(|d| d.read_raw::<u64>())
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn assert_same_results(a: &RunSummary, b: &RunSummary) {
    let (fa, fb) = (
        coordinator::output::open_for_reading(&a.results).unwrap(),
        coordinator::output::open_for_reading(&b.results).unwrap(),
    );
    for name in [
        "timeseries/step",
        "capsules/series/step",
        "clogging/step",
        "clogging/escapees",
        "capsules/health/step",
    ] {
        assert_eq!(u64s(&fa, name), u64s(&fb, name), "{name}");
    }
    for name in [
        "timeseries/mass",
        "timeseries/max_speed",
        "timeseries/flow_rate",
        "capsules/series/centroid",
        "capsules/series/velocity",
        "capsules/series/taylor_deformation",
        "capsules/series/volume_drift",
        "clogging/flow_throughs",
        "capsules/health/max_volume_drift",
        "capsules/health/min_gap",
    ] {
        assert_eq!(
            bits_f64(&fa, name),
            bits_f64(&fb, name),
            "{name} differs bit for bit"
        );
    }
    let meshes = |f: &File| f.group("capsules/mesh").unwrap().member_names().unwrap();
    assert_eq!(meshes(&fa), meshes(&fb));
    for m in meshes(&fa) {
        let name = format!("capsules/mesh/{m}");
        assert_eq!(bits_f64(&fa, &name), bits_f64(&fb, &name), "{name}");
    }
    let fields = |f: &File| f.group("fields").unwrap().member_names().unwrap();
    assert_eq!(fields(&fa), fields(&fb));
    for g in fields(&fa) {
        let name = format!("fields/{g}/velocity");
        assert_eq!(bits_f64(&fa, &name), bits_f64(&fb, &name), "{name}");
    }
}

#[test]
fn a_resumed_run_is_bit_identical_to_an_uninterrupted_one() {
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let a = run_scene(&scene(400, 0), &opts(da.path())).unwrap();
    // B: the same scene, stopped at step 200 with a checkpoint, resumed to 400. Records
    // written after the checkpoint (none here) would be dropped on resume.
    let b1 = run_scene(&scene(200, 200), &opts(db.path())).unwrap();
    assert_eq!((b1.steps, b1.checkpoint_step), (200, Some(200)));
    let ckpt = db.path().join("checkpoint");
    for f in ["fluid.ckpt", "membrane.ckpt", "coordinator.json"] {
        assert!(ckpt.join(f).is_file(), "{f} written");
    }
    // Moved elsewhere, the run is refused with what to do; a link at the old place to the new
    // one is what that says, and the resume goes through it.
    let moved = db.path().with_extension("moved");
    std::fs::rename(db.path(), &moved).unwrap();
    let e = resume_run(&opts(&moved), Some(400))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("written at") && e.contains(&format!("ln -s {}", moved.display())),
        "{e}"
    );
    std::os::unix::fs::symlink(&moved, db.path()).unwrap();
    let b = resume_run(&opts(db.path()), Some(400)).unwrap();
    assert_eq!(b.steps, 400);
    assert_same_results(&a, &b);
    // The file says which coordinator continued it, and from where.
    {
        let file = coordinator::output::open_for_reading(&b.results).unwrap();
        let resumes: hdf5::types::VarLenUnicode =
            file.attr("resumes").and_then(|a| a.read_scalar()).unwrap();
        assert_eq!(
            resumes.as_str(),
            format!(
                "from step 200: clogsim {} (source_commit {})\n",
                env!("CARGO_PKG_VERSION"),
                coordinator::SOURCE_COMMIT
            )
        );
    }
    // A resume past the end is refused with the step numbers.
    let e = resume_run(&opts(db.path()), Some(100))
        .unwrap_err()
        .to_string();
    assert!(e.contains("step 400") || e.contains("step 200"), "{e}");
    std::fs::remove_file(db.path()).unwrap(); // the link; the TempDir's own removal then finds nothing
    std::fs::remove_dir_all(&moved).unwrap();
}

#[test]
fn a_resumed_run_with_contact_friction_is_bit_identical_to_an_uninterrupted_one() {
    let (da, db) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let a = run_scene(&rough_scene(400, 0), &opts(da.path())).unwrap();
    let b1 = run_scene(&rough_scene(200, 200), &opts(db.path())).unwrap();
    assert_eq!((b1.steps, b1.checkpoint_step), (200, Some(200)));
    // The membrane checkpoint carries the open springs (contacts with the floor and between
    // the capsules), loaded: some hold a tangential displacement.
    let ckpt = protocol::checkpoint::Checkpoint::read(&db.path().join("checkpoint/membrane.ckpt"))
        .unwrap();
    let keys = ckpt.u64("friction_keys").unwrap();
    let springs = ckpt.f64("friction_springs").unwrap();
    assert_eq!(springs.len(), 6 * keys.len());
    assert!(
        keys.iter().any(|k| (*k as u32) < u32::MAX - 64),
        "a pair spring between the capsules"
    );
    assert!(
        springs.chunks(6).any(|s| s[0] != 0.0 || s[2] != 0.0),
        "a loaded spring"
    );
    let b = resume_run(&opts(db.path()), Some(400)).unwrap();
    assert_eq!(b.steps, 400);
    assert_same_results(&a, &b);
    // summary.json says the run had friction, with the stiffness it used (16 ε̄/δ₀³).
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(db.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["friction"]["coefficient"], 0.5);
    assert_eq!(summary["friction"]["contacts"], "all");
    let k_t = summary["friction"]["stiffness"].as_f64().unwrap();
    assert!(
        (k_t - 16.0 * protocol::scene::DEFAULT_REPULSION_STRENGTH).abs() < 1e-15,
        "{k_t}"
    );
    // Without friction the same start is another run: the springs do act.
    let dc = tempfile::tempdir().unwrap();
    let mut smooth = rough_scene(400, 0);
    if let Some(c) = smooth.capsules.as_mut() {
        c.friction = None;
    }
    let c = run_scene(&smooth, &opts(dc.path())).unwrap();
    let plain = std::fs::read_to_string(dc.path().join("summary.json")).unwrap();
    assert!(!plain.contains("friction"), "{plain}");
    let (fa, fc) = (
        coordinator::output::open_for_reading(&a.results).unwrap(),
        coordinator::output::open_for_reading(&c.results).unwrap(),
    );
    assert_ne!(
        bits_f64(&fa, "capsules/series/centroid"),
        bits_f64(&fc, "capsules/series/centroid")
    );
}

#[test]
fn a_crash_after_the_participants_checkpoint_resumes_from_the_previous_one() {
    // The window a crash can hit: both participants have renamed their checkpoint of step 200
    // into place, the coordinator has not yet written coordinator.json (still step 100).
    // Made by hand: checkpoint at 100, keep that coordinator.json, go on to 200 (checkpoint),
    // put the old coordinator.json back. The resume must take the participants' files of step
    // 100 (`<role>.previous.ckpt`) and end bit-identical to a run that never stopped.
    let (da, dc) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let a = run_scene(&scene(400, 0), &opts(da.path())).unwrap();
    let c1 = run_scene(&scene(100, 100), &opts(dc.path())).unwrap();
    assert_eq!(c1.checkpoint_step, Some(100));
    let ckpt = dc.path().join("checkpoint");
    let book_100 = std::fs::read(ckpt.join("coordinator.json")).unwrap();
    let c2 = resume_run(&opts(dc.path()), Some(200)).unwrap();
    assert_eq!(c2.checkpoint_step, Some(200));
    let step_of = |name: &str| {
        protocol::checkpoint::Checkpoint::read(&ckpt.join(name))
            .unwrap_or_else(|e| panic!("{name}: {e}"))
            .step()
    };
    for role in ["fluid", "membrane"] {
        assert_eq!(step_of(&format!("{role}.ckpt")), 200, "{role}");
        assert_eq!(
            step_of(&format!("{role}.previous.ckpt")),
            100,
            "{role} kept"
        );
    }
    std::fs::write(ckpt.join("coordinator.json"), book_100).unwrap();
    let c = resume_run(&opts(dc.path()), Some(400)).unwrap();
    assert_eq!(c.steps, 400);
    assert_same_results(&a, &c);
}

#[test]
fn ctrl_c_leaves_a_checkpoint_and_resume_finishes_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let case = dir.path().join("resume.toml");
    std::fs::write(&case, scene_text(200_000, 0)).unwrap();
    let out = dir.path().join("out");
    let clogsim = executable("clogsim");
    let child = coordinator::run::peer::command_without_inherited_descriptors(&clogsim)
        .args(["run", "--quiet", "--run-on", "--out"])
        .arg(&out)
        .arg(&case)
        .env("CLOGSIM_FLUID_PROC", executable("fluid-proc"))
        .env("CLOGSIM_MEMBRANE_PROC", executable("membrane-proc"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // Let it start and run a little, then interrupt it (an interrupt during start-up is fine
    // too: the run checkpoints at the end of its first advance). The file is not read while
    // the run writes it (HDF5 locks it).
    let results = out.join("results.h5");
    std::thread::sleep(std::time::Duration::from_secs(8));
    // SAFETY: plain kill(2) on our child's pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let output = child.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "exit {:?}: {stdout}\n{}",
        output.status,
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains("clogsim resume"),
        "says how to resume: {stdout}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["run_state"], "interrupted");
    let stopped = summary["steps"].as_u64().unwrap();
    let f = coordinator::output::open_for_reading(&results).unwrap();
    assert_eq!(u64s(&f, "timeseries/step").last(), Some(&stopped));
    drop(f);
    // Resume to a little further and finish.
    let status = coordinator::run::peer::command_without_inherited_descriptors(&clogsim)
        .args(["resume", "--quiet", "--run-on", "--steps"])
        .arg((stopped + 300).to_string())
        .arg(&out)
        .env("CLOGSIM_FLUID_PROC", executable("fluid-proc"))
        .env("CLOGSIM_MEMBRANE_PROC", executable("membrane-proc"))
        .status()
        .unwrap();
    assert!(status.success());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["run_state"], "completed");
    assert_eq!(summary["steps"].as_u64(), Some(stopped + 300));
}
