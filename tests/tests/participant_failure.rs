//! A participant that dies or hangs: `clogsim run` says which, at what step, exits non-zero,
//! stops the other participant (no process outlives the run), and leaves a valid results file
//! with what was written so far — for the fluid alone and for the coupled fluid + membrane.

use std::io::Read;
use std::process::Stdio;

use coordinator::run::peer::command_without_inherited_descriptors;
use std::time::{Duration, Instant};

use clogsim_tests::executable;

/// Pids of the children of `parent` named `name` (from /proc).
fn children_named(parent: u32, name: &str) -> Vec<u32> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = entry.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
            continue;
        };
        // pid (comm) state ppid ...
        let Some(close) = stat.rfind(')') else {
            continue;
        };
        let comm = &stat[stat.find('(').unwrap_or(0) + 1..close];
        let ppid: u32 = stat[close + 2..]
            .split(' ')
            .nth(1)
            .and_then(|s| s.parse().ok())
            .unwrap_or(0);
        if ppid == parent && comm == name {
            out.push(pid);
        }
    }
    out
}

const DUCT: &str = "[geometry]\nlength = 40\nwidth = 30\nheight = 20\n[fluid]\ntau = 0.9\nbody_force = [0.0, 0.0, 1e-6]\n[run]\nsteps = 100000000\nstatus_interval = 20\nfield_interval = 100\n";

/// One capsule in a 16³ duct: both participants run.
const COUPLED: &str = "[geometry]\nlength = 16\nwidth = 16\nheight = 16\n[fluid]\ntau = 1.0\nbody_force = [0.0, 0.0, 1e-6]\n[capsules]\ncount = 1\nradius = 3.0\nmesh_level = 2\nshear_modulus = 0.01\n[capsules.placement]\ncentres = [[7.5, 7.5, 7.5]]\n[run]\nsteps = 100000000\nstatus_interval = 20\nfield_interval = 100\n";

fn write_scene(dir: &std::path::Path, text: &str) -> std::path::PathBuf {
    let path = dir.join("long-run.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn wait_for_child(parent: u32, name: &str) -> u32 {
    let t = Instant::now();
    loop {
        if let Some(pid) = children_named(parent, name).first() {
            return *pid;
        }
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "{name} never started"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Gone or a zombie (exited, not yet reaped).
fn process_gone(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Err(_) => true,
        Ok(stat) => stat.contains(") Z"),
    }
}

/// Starts `clogsim run` on `scene_text`, waits for its children and for some output, then applies
/// `signal` to the child named `victim`; returns clogsim's exit status, stderr and output dir,
/// after checking that no child outlived clogsim.
fn run_and_signal(
    scene_text: &str,
    victim: &str,
    signal: i32,
    extra: &[&str],
) -> (std::process::ExitStatus, String, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path(), scene_text);
    let coupled = scene_text.contains("[capsules]");
    let out = dir.path().join("out");
    let mut clogsim = command_without_inherited_descriptors(executable("clogsim"))
        .arg("run")
        .arg(&scene)
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--threads", "1"])
        .args(extra)
        .env("CLOGSIM_FLUID_PROC", executable("fluid-proc"))
        .env("CLOGSIM_MEMBRANE_PROC", executable("membrane-proc"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    let mut children = vec![wait_for_child(clogsim.id(), "fluid-proc")];
    if coupled {
        children.push(wait_for_child(clogsim.id(), "membrane-proc"));
    }
    let child = if victim == "fluid-proc" {
        children[0]
    } else {
        children[1]
    };
    // Let it write some records and a field snapshot (the sidecar appears with the first).
    while !out.join("results.xmf").is_file() {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "no field snapshot written"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(300));
    unsafe { libc::kill(child as i32, signal) };
    let t = Instant::now();
    let status = loop {
        if let Some(s) = clogsim.try_wait().unwrap() {
            break s;
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "clogsim did not notice"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut stderr = String::new();
    clogsim
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    // No orphans: the victim (killed, or killed by clogsim when it hung) and the other
    // participant (stopped by clogsim) are gone.
    for pid in &children {
        let t = Instant::now();
        while !process_gone(*pid) && t.elapsed() < Duration::from_secs(5) {
            std::thread::sleep(Duration::from_millis(20));
        }
        assert!(
            process_gone(*pid),
            "process {pid} outlived the run\n{stderr}"
        );
    }
    (status, stderr, dir)
}

fn check_file_intact(dir: &std::path::Path) {
    let path = dir.join("out/results.h5");
    let series = coordinator::output::read_timeseries(&path).unwrap();
    assert!(
        !series.is_empty(),
        "records written before the failure must survive"
    );
    let file = coordinator::output::open_for_reading(&path).unwrap();
    let state: hdf5::types::VarLenUnicode = file.attr("run_state").unwrap().read_scalar().unwrap();
    assert!(state.as_str().starts_with("failed"), "{}", state.as_str());
    assert!(
        !file
            .group("fields")
            .unwrap()
            .member_names()
            .unwrap()
            .is_empty()
    );
}

#[test]
fn a_killed_fluid_process_is_reported_and_the_output_survives() {
    let (status, stderr, dir) = run_and_signal(DUCT, "fluid-proc", libc::SIGKILL, &[]);
    assert!(!status.success());
    assert!(
        stderr.contains("fluid-proc") && stderr.contains("died") && stderr.contains("SIGKILL"),
        "{stderr}"
    );
    assert!(
        stderr.contains("results.h5"),
        "the message must say where the output is: {stderr}"
    );
    check_file_intact(dir.path());
}

#[test]
fn a_hung_fluid_process_is_detected_killed_and_reported() {
    let (status, stderr, dir) = run_and_signal(
        DUCT,
        "fluid-proc",
        libc::SIGSTOP,
        &["--set", "run.stall_timeout_s=1.5"],
    );
    assert!(!status.success());
    assert!(stderr.contains("stopped answering"), "{stderr}");
    check_file_intact(dir.path());
}

fn check_capsules_intact(dir: &std::path::Path) {
    let series = coordinator::output::read_capsule_series(&dir.join("out/results.h5")).unwrap();
    assert!(series.step.len() >= 2, "capsule records must survive");
}

#[test]
fn a_killed_membrane_is_reported_the_fluid_stopped_and_the_output_survives() {
    let (status, stderr, dir) = run_and_signal(COUPLED, "membrane-proc", libc::SIGKILL, &[]);
    assert!(!status.success());
    assert!(
        stderr.contains("membrane-proc") && stderr.contains("died") && stderr.contains("SIGKILL"),
        "{stderr}"
    );
    check_file_intact(dir.path());
    check_capsules_intact(dir.path());
}

#[test]
fn a_killed_fluid_in_a_coupled_run_is_reported_the_membrane_stopped() {
    let (status, stderr, dir) = run_and_signal(COUPLED, "fluid-proc", libc::SIGKILL, &[]);
    assert!(!status.success());
    assert!(
        stderr.contains("fluid-proc") && stderr.contains("died"),
        "{stderr}"
    );
    check_file_intact(dir.path());
    check_capsules_intact(dir.path());
}

#[test]
fn a_hung_membrane_is_detected_killed_and_reported() {
    let (status, stderr, dir) = run_and_signal(
        COUPLED,
        "membrane-proc",
        libc::SIGSTOP,
        &["--set", "run.stall_timeout_s=1.5"],
    );
    assert!(!status.success());
    assert!(
        stderr.contains("membrane-proc") && stderr.contains("stopped answering"),
        "{stderr}"
    );
    check_file_intact(dir.path());
}
