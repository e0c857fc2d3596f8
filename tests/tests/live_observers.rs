//! The open side of the contract (docs/PROTOCOL.md): observers attach to a running simulation
//! through its observables service and see what the results file later holds; an observer
//! that never reads changes nothing; a participant started by hand is attached; a participant
//! of another protocol or iceoryx2 version is refused with the versions expected.

use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use clogsim_tests::{executable, two_capsule_channel};
use coordinator::live::subscribe_by_scene;
use coordinator::output::read_capsule_series;
use coordinator::run::peer::command_without_inherited_descriptors;
use coordinator::run::{Role, RunError, RunOptions, RunSummary, run_scene};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use protocol::messages::{Header, MembraneStatus, MessageKind, ParticipantState, encode_message};
use protocol::observables::{CAPSULE_COLUMNS, CapsuleColumn, ObservablesHeader, RunPhase};
use protocol::scene::{Scene, parse_scene};
use protocol::services::{MembraneServices, Side, make_node};

type Observer = Subscriber<ipc::Service, [f64], ObservablesHeader>;

/// The two-capsule channel named `name`, `steps` steps, status (and observables) every 50.
fn channel(name: &str, steps: u64) -> Scene {
    let run = format!(
        "steps = {steps}\nstatus_interval = 50\nfinal_fields = false\nstall_timeout_s = 30.0"
    );
    let text = two_capsule_channel(name, &run);
    parse_scene(&text, "live (test)", name, &[]).unwrap_or_else(|e| panic!("scene: {e}"))
}

fn options(dir: &std::path::Path, attach: Vec<Role>) -> RunOptions {
    // SAFETY: set before any run starts; every test sets the same values.
    unsafe {
        std::env::set_var("CLOGSIM_FLUID_PROC", executable("fluid-proc"));
        std::env::set_var("CLOGSIM_MEMBRANE_PROC", executable("membrane-proc"));
    }
    RunOptions {
        out_dir: dir.to_path_buf(),
        threads: 1,
        quiet: true,
        attach,
        attach_timeout: Duration::from_secs(30),
        ..RunOptions::default()
    }
}

fn start(scene: Scene, opts: RunOptions) -> JoinHandle<Result<RunSummary, RunError>> {
    std::thread::spawn(move || run_scene(&scene, &opts))
}

/// Finds the run of scene `name` among this machine's runs and subscribes to its observables.
fn observe(node: &Node<ipc::Service>, name: &str) -> (u64, Observer, ObservablesHeader) {
    subscribe_by_scene(node, name, Duration::from_secs(30))
        .unwrap_or_else(|e| panic!("observing: {e}"))
        .unwrap_or_else(|| panic!("no run of scene {name} appeared within 30 s"))
}

#[test]
fn an_observer_joining_mid_run_sees_what_the_results_file_records() {
    let name = format!("live-observed-{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let run = start(channel(&name, 6000), options(dir.path(), vec![]));
    let node = make_node::<ipc::Service>("observer-test").unwrap();
    let (run_id, sub, first) = observe(&node, &name);
    assert_eq!(first.header.run_id, run_id);
    // The unit of τ in the header: the clock of the scene's clog criterion, as an attribute of
    // the observables service.
    assert_eq!(
        protocol::discovery::clog_clock_of_run::<ipc::Service>(run_id)
            .unwrap()
            .as_deref(),
        Some("free-flow")
    );
    assert_eq!(first.initial_capsules, 2);
    assert_eq!(first.columns as usize, CAPSULE_COLUMNS);
    assert_eq!(
        first.pid,
        std::process::id(),
        "the coordinator runs in this test process"
    );
    // (`first` is the header that found the run, without its payload: only the samples
    // received below are compared with the results file — a run already running when the
    // observer joined made `first` a Running header with no rows, which failed this test now
    // and then on a loaded machine.)
    let mut samples: Vec<(ObservablesHeader, Vec<f64>)> = Vec::new();
    let t = Instant::now();
    loop {
        assert!(t.elapsed() < Duration::from_secs(120), "run did not end");
        match sub.receive().unwrap() {
            Some(s) => {
                let h = *s.user_header();
                samples.push((h, s.payload().to_vec()));
                if h.run_phase() == Some(RunPhase::Finished) {
                    break;
                }
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    let summary = run.join().unwrap().unwrap_or_else(|e| panic!("run: {e}"));
    assert_eq!(summary.run_id, run_id);
    let running: Vec<_> = samples
        .iter()
        .filter(|(h, _)| h.run_phase() == Some(RunPhase::Running))
        .collect();
    assert!(
        running.len() >= 10,
        "only {} running samples",
        running.len()
    );
    for w in running.windows(2) {
        assert!(w[1].0.header.step > w[0].0.header.step, "steps increase");
    }
    let series = read_capsule_series(&dir.path().join("results.h5")).unwrap();
    for (h, rows) in &running {
        let step = h.header.step;
        assert_eq!(step % 50, 0, "samples at status records");
        assert_eq!(rows.len(), 2 * CAPSULE_COLUMNS);
        if step > 0 {
            // (The sample of step 0 has the initial shapes but no fluid status yet: NaN.)
            assert!(h.flow_rate > 0.0 && h.mass > 0.0);
            assert!(h.max_volume_drift.is_finite() && h.max_volume_drift < 0.05);
        }
        // Bit for bit what results.h5 holds for that step.
        let row = series
            .step
            .iter()
            .position(|&s| s == step)
            .expect("step in series");
        for k in 0..2 {
            let c = &rows[k * CAPSULE_COLUMNS..(k + 1) * CAPSULE_COLUMNS];
            for (col, v) in [
                (CapsuleColumn::CentroidX, series.centroid[row][k][0]),
                (CapsuleColumn::CentroidZ, series.centroid[row][k][2]),
                (CapsuleColumn::VelocityZ, series.velocity[row][k][2]),
                (
                    CapsuleColumn::TaylorDeformation,
                    series.taylor_deformation[row][k],
                ),
                (CapsuleColumn::VolumeDrift, series.volume_drift[row][k]),
            ] {
                assert_eq!(
                    c[col as usize].to_bits(),
                    v.to_bits(),
                    "step {step} capsule {k} {col:?}"
                );
            }
        }
    }
    // The capsules move downstream between the first and the last sample.
    let (a, b) = (&running[0].1, &running[running.len() - 1].1);
    for k in 0..2 {
        let z = CapsuleColumn::CentroidZ as usize + k * CAPSULE_COLUMNS;
        assert!(b[z] > a[z] + 1.0, "capsule {k}: z {} → {}", a[z], b[z]);
    }
    let last = samples.last().unwrap().0;
    assert_eq!(last.header.step, summary.steps);
}

#[test]
fn an_observer_that_never_reads_changes_no_result() {
    let name = format!("live-stuck-{}", std::process::id());
    let quiet_dir = tempfile::tempdir().unwrap();
    let observed_dir = tempfile::tempdir().unwrap();
    run_scene(&channel(&name, 2000), &options(quiet_dir.path(), vec![]))
        .unwrap_or_else(|e| panic!("unobserved run: {e}"));
    let run = start(channel(&name, 2000), options(observed_dir.path(), vec![]));
    let node = make_node::<ipc::Service>("stuck-observer-test").unwrap();
    // Subscribes, takes one sample, then never reads again while 40 more are published
    // (more than its buffer of 16) and holds a borrowed sample all along.
    let (_, sub, _) = observe(&node, &name);
    let held = loop {
        if let Some(s) = sub.receive().unwrap() {
            break s;
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    run.join()
        .unwrap()
        .unwrap_or_else(|e| panic!("observed run: {e}"));
    drop(held);
    let a = read_capsule_series(&quiet_dir.path().join("results.h5")).unwrap();
    let b = read_capsule_series(&observed_dir.path().join("results.h5")).unwrap();
    assert_eq!(a.step, b.step);
    let bits = |s: &coordinator::output::CapsuleSeries| -> Vec<u64> {
        s.centroid
            .iter()
            .chain(&s.velocity)
            .flatten()
            .flatten()
            .chain(s.volume_drift.iter().flatten())
            .map(|v| v.to_bits())
            .collect()
    };
    assert_eq!(bits(&a), bits(&b), "an observer changed the results");
}

/// Runs the two-capsule scene with the membrane attached, plays that membrane's `hello` with
/// `message` and header version `version`, and returns the run's error.
fn refused_membrane(tag: &str, version: u32, message: &str) -> String {
    let name = format!("live-{tag}-{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let run = start(
        channel(&name, 100),
        options(dir.path(), vec![Role::Membrane]),
    );
    let node = make_node::<ipc::Service>(&format!("impostor-{tag}")).unwrap();
    let (run_id, _sub, _) = observe(&node, &name);
    let services = MembraneServices::new(&node, run_id, Side::Open).unwrap();
    let status = services.status.publisher_builder().create().unwrap();
    let wake = services
        .coordinator_wake
        .notifier_builder()
        .create()
        .unwrap();
    let mut hello = MembraneStatus {
        header: Header::new(MessageKind::MembraneStatus, run_id, 0),
        state: ParticipantState::Hello as u32,
        message: encode_message(message),
        ..MembraneStatus::default()
    };
    hello.header.version = version;
    status.send_copy(hello).unwrap();
    wake.notify().unwrap();
    let err = match run.join().unwrap() {
        Ok(_) => panic!("the impostor was accepted"),
        Err(e) => e.to_string(),
    };
    let results = dir.path().join("results.h5");
    let state = coordinator::output::open_for_reading(&results)
        .and_then(|f| f.attr("run_state"))
        .and_then(|a| a.read_scalar::<hdf5::types::VarLenUnicode>())
        .unwrap();
    assert!(state.as_str().starts_with("failed:"), "{}", state.as_str());
    err
}

#[test]
fn a_participant_with_another_iceoryx2_is_refused_with_the_version_expected() {
    let e = refused_membrane(
        "ice",
        protocol::messages::PROTOCOL_VERSION,
        "impostor 1.0; iceoryx2 0.9.3; pid 1",
    );
    assert!(
        e.contains("iceoryx2 0.9.3") && e.contains("needs iceoryx2 0.10.0 exactly"),
        "{e}"
    );
    let e = refused_membrane(
        "silent",
        protocol::messages::PROTOCOL_VERSION,
        "impostor 1.0",
    );
    assert!(
        e.contains("did not say which iceoryx2") && e.contains("0.10.0"),
        "{e}"
    );
}

#[test]
fn a_participant_of_another_protocol_version_is_refused_with_the_version_expected() {
    let e = refused_membrane("proto", 3, "impostor 1.0; iceoryx2 0.10.0");
    assert!(
        e.contains("protocol version 3 received")
            && e.contains(&format!(
                "version {} expected",
                protocol::messages::PROTOCOL_VERSION
            )),
        "{e}"
    );
}

#[test]
fn a_participant_of_another_protocol_version_cannot_open_the_services_and_is_told_why() {
    // A participant requiring version 3 on services that carry version 4 is refused by
    // iceoryx2 itself (IncompatibleAttributes); ours says which version the run speaks.
    use iceoryx2::service::attribute::{AttributeKey, AttributeValue, AttributeVerifier};
    let name = format!("live-open-{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let mut opts = options(dir.path(), vec![Role::Membrane]);
    opts.attach_timeout = Duration::from_secs(3);
    let run = start(channel(&name, 100), opts);
    let node = make_node::<ipc::Service>("old-participant").unwrap();
    let (run_id, _sub, _) = observe(&node, &name);
    let key = AttributeKey::try_from(protocol::services::PROTOCOL_ATTRIBUTE).unwrap();
    let three = AttributeValue::try_from("3").unwrap();
    let old = AttributeVerifier::new().require(&key, &three).unwrap();
    let service_name = protocol::services::ServiceNames::new(run_id).membrane_status();
    let opened = node
        .service_builder(&service_name.as_str().try_into().unwrap())
        .publish_subscribe::<MembraneStatus>()
        .open_with_attributes(&old);
    assert!(
        opened.is_err(),
        "a version-3 participant opened a version-4 service"
    );
    assert_eq!(
        protocol::discovery::protocol_version_of_run::<ipc::Service>(run_id).unwrap(),
        Some(protocol::messages::PROTOCOL_VERSION.to_string())
    );
    // Nobody else says hello: the run gives up after its (here shortened) attach timeout.
    let e = run.join().unwrap().map(|_| ()).unwrap_err().to_string();
    assert!(
        e.contains("membrane-proc (attached)") && e.contains("nothing heard"),
        "{e}"
    );
}

#[test]
fn a_membrane_started_by_hand_is_attached_and_the_run_completes() {
    let name = format!("live-attached-{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let run = start(
        channel(&name, 300),
        options(dir.path(), vec![Role::Membrane]),
    );
    let node = make_node::<ipc::Service>("attach-test").unwrap();
    let (run_id, _sub, _) = observe(&node, &name);
    // Not a plain Command: the HDF5 library opens files without close-on-exec, and a child
    // inheriting another test's results.h5 would hold its lock.
    let mut membrane = command_without_inherited_descriptors(executable("membrane-proc"))
        .args([
            "--run-id",
            &format!("{run_id:016x}"),
            "--threads",
            "1",
            "--coordinator-pid",
            &std::process::id().to_string(),
        ])
        .spawn()
        .unwrap();
    let summary = run.join().unwrap().unwrap_or_else(|e| panic!("run: {e}"));
    assert_eq!(summary.steps, 300);
    assert!(
        summary
            .participants
            .iter()
            .any(|p| p.starts_with("membrane-proc ")),
        "{:?}",
        summary.participants
    );
    let status = membrane.wait().unwrap();
    assert!(
        status.success(),
        "the attached membrane exits 0 after `stop`: {status}"
    );
}

#[test]
fn clogsim_ps_lists_a_run_and_watch_follows_it_to_the_end() {
    let name = format!("live-cli-{}", std::process::id());
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene.toml");
    let run = "steps = 12000\nstatus_interval = 100\nfinal_fields = false\nstall_timeout_s = 30.0\n[run.clog]\nstop_when_decided = false";
    std::fs::write(&scene, two_capsule_channel(&name, run)).unwrap();
    let mut child = command_without_inherited_descriptors(executable("clogsim"))
        .arg("run")
        .arg(&scene)
        .args(["--quiet", "--threads", "1", "--out"])
        .arg(dir.path().join("out"))
        .env("CLOGSIM_FLUID_PROC", executable("fluid-proc"))
        .env("CLOGSIM_MEMBRANE_PROC", executable("membrane-proc"))
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let clogsim = |args: &[&str]| {
        let out = command_without_inherited_descriptors(executable("clogsim"))
            .args(args)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        if !out.status.success() {
            // The failure's text goes where the assertions show it.
            let stderr = String::from_utf8_lossy(&out.stderr);
            return (false, format!("{stdout}\n(stderr) {stderr}"));
        }
        (true, stdout)
    };
    let t = Instant::now();
    let listed = loop {
        let (ok, text) = clogsim(&["ps"]);
        assert!(ok, "clogsim ps failed: {text}");
        if let Some(line) = text.lines().find(|l| l.contains(&name)) {
            break line.to_owned();
        }
        assert!(
            t.elapsed() < Duration::from_secs(30),
            "ps never listed {name}:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert!(
        listed.contains(&child.id().to_string()),
        "pid in `{listed}`"
    );
    let (ok, once) = clogsim(&["watch", &name, "--once", "--wait", "20"]);
    assert!(ok, "{once}");
    assert!(once.contains(&name) && once.contains("step "), "{once}");
    assert!(
        once.lines().any(|l| l.starts_with("capsule")),
        "capsule table: {once}"
    );
    let (ok, followed) = clogsim(&["watch", &name, "--wait", "20"]);
    assert!(ok, "{followed}");
    let last = followed.lines().last().unwrap_or_default();
    assert!(
        last.contains("step 12000/12000") && last.contains("finished"),
        "{last}"
    );
    assert!(
        last.contains(" t_c free-flow (still "),
        "clock of τ: {last}"
    );
    assert!(child.wait().unwrap().success());
}
