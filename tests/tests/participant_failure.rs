//! A participant that dies or hangs: `clogsim run` says which, at what step, exits non-zero,
//! and leaves a valid results file with what was written so far.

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

fn write_scene(dir: &std::path::Path) -> std::path::PathBuf {
    let path = dir.join("long-duct.toml");
    std::fs::write(
        &path,
        "[geometry]\nlength = 40\nwidth = 30\nheight = 20\n[fluid]\ntau = 0.9\nbody_force = [0.0, 0.0, 1e-6]\n[run]\nsteps = 100000000\nstatus_interval = 20\nfield_interval = 100\n",
    )
    .unwrap();
    path
}

/// Starts `clogsim run`, waits for its fluid-proc child and for some output, then applies
/// `signal` to the child; returns clogsim's exit status, stderr and output dir.
fn run_and_signal(
    signal: i32,
    extra: &[&str],
) -> (std::process::ExitStatus, String, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let scene = write_scene(dir.path());
    let out = dir.path().join("out");
    let mut clogsim = command_without_inherited_descriptors(executable("clogsim"))
        .arg("run")
        .arg(&scene)
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--threads", "1"])
        .args(extra)
        .env("CLOGSIM_FLUID_PROC", executable("fluid-proc"))
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = Instant::now();
    let child = loop {
        if let Some(pid) = children_named(clogsim.id(), "fluid-proc").first() {
            break *pid;
        }
        assert!(
            t.elapsed() < Duration::from_secs(20),
            "fluid-proc never started"
        );
        std::thread::sleep(Duration::from_millis(20));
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
    assert!(children_named(clogsim.id(), "fluid-proc").is_empty());
    if signal == libc::SIGSTOP {
        // The hung child was killed by clogsim: no orphan left.
        assert!(
            !std::path::Path::new(&format!("/proc/{child}/stat")).exists()
                || std::fs::read_to_string(format!("/proc/{child}/stat"))
                    .unwrap_or_default()
                    .contains(") Z")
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
    let file = hdf5::File::open(&path).unwrap();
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
    let (status, stderr, dir) = run_and_signal(libc::SIGKILL, &[]);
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
    let (status, stderr, dir) =
        run_and_signal(libc::SIGSTOP, &["--set", "run.stall_timeout_s=1.5"]);
    assert!(!status.success());
    assert!(stderr.contains("stopped answering"), "{stderr}");
    check_file_intact(dir.path());
}
