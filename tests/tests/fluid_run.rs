//! The coordinator and the fluid participant end to end: handshake, step protocol, output,
//! both in-process (iceoryx2 local services) and as real child processes.

use clogsim_tests::{executable, small_duct};
use coordinator::output::read_timeseries;
use coordinator::run::{RunOptions, run_scene};

/// Quiet, one thread, output into `dir`, the participants in-process or as child processes.
fn options(in_process: bool, dir: &std::path::Path) -> RunOptions {
    RunOptions {
        out_dir: dir.to_path_buf(),
        in_process,
        threads: 1,
        quiet: true,
        run_on: false,
        ..RunOptions::default()
    }
}

fn run(in_process: bool, dir: &std::path::Path) -> coordinator::run::RunSummary {
    // SAFETY: set before any thread of this test reads it; all tests set the same value.
    unsafe { std::env::set_var("CLOGSIM_FLUID_PROC", executable("fluid-proc")) };
    let scene = small_duct(8, 6, 4, 300, 100);
    let opts = options(in_process, dir);
    run_scene(&scene, &opts).unwrap_or_else(|e| panic!("run failed: {e}"))
}

fn check_output(summary: &coordinator::run::RunSummary) {
    assert_eq!(summary.steps, 300);
    let series = read_timeseries(&summary.results).unwrap();
    let steps: Vec<u64> = series.iter().map(|r| r.step).collect();
    assert_eq!(steps, vec![100, 200, 300]);
    for r in &series {
        assert!((r.mass - 8.0 * 6.0 * 4.0).abs() < 1e-10, "mass {}", r.mass);
    }
    assert!(
        series[2].flow_rate > series[0].flow_rate && series[0].flow_rate > 0.0,
        "the flow accelerates from rest"
    );
    let file = coordinator::output::open_for_reading(&summary.results).unwrap();
    let v = file.dataset("fields/step_0000000300/velocity").unwrap();
    assert_eq!(v.shape(), vec![4, 6, 8, 3]);
    let uz: Vec<f64> = v.read_raw().unwrap();
    // u_z near the centre (z=1, y=3, x=4) beats the corner; the cross-flow u_x, u_y is only the
    // lattice's compressibility artefact (≈ 1e-6 of u_z), so a swapped axis would show.
    let at = |z: usize, y: usize, x: usize, c: usize| uz[((z * 6 + y) * 8 + x) * 3 + c];
    let centre = at(1, 3, 4, 2);
    assert!(centre > 2.0 * at(1, 0, 0, 2) && centre > 0.0);
    assert!(at(1, 3, 4, 0).abs() < 1e-4 * centre && at(1, 2, 1, 1).abs() < 1e-4 * centre);
    let state: hdf5::types::VarLenUnicode = file.attr("run_state").unwrap().read_scalar().unwrap();
    assert!(
        state.as_str().starts_with("completed"),
        "{}",
        state.as_str()
    );
    assert!(summary.results.with_file_name("results.xmf").is_file());
    // The duct's walls bound x and y (z periodic), and it has no constriction.
    let channel_xmf =
        std::fs::read_to_string(summary.results.with_file_name("channel.xmf")).unwrap();
    assert!(channel_xmf.contains(r#"TopologyType="Quadrilateral" NumberOfElements="4""#));
    assert!(!channel_xmf.contains("constriction"));
}

#[test]
fn fluid_in_process_handshake_steps_and_output() {
    let dir = tempfile::tempdir().unwrap();
    check_output(&run(true, dir.path()));
}

#[test]
fn fluid_as_child_process_handshake_steps_and_output() {
    let dir = tempfile::tempdir().unwrap();
    check_output(&run(false, dir.path()));
}

/// In-process and inter-process runs give bit-identical results.
#[test]
fn process_and_in_process_runs_agree() {
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let ra = read_timeseries(&run(true, a.path()).results).unwrap();
    let rb = read_timeseries(&run(false, b.path()).results).unwrap();
    for (x, y) in ra.iter().zip(&rb) {
        assert_eq!(
            (x.step, x.mass, x.max_speed, x.flow_rate),
            (y.step, y.mass, y.max_speed, y.flow_rate)
        );
    }
}

/// Two runs at once on one machine never meet: per-run service names.
#[test]
fn concurrent_runs_are_isolated() {
    let handles: Vec<_> = (0..2)
        .map(|_| {
            std::thread::spawn(|| {
                let dir = tempfile::tempdir().unwrap();
                let s = run(false, dir.path());
                (s.run_id, read_timeseries(&s.results).unwrap().len())
            })
        })
        .collect();
    let results: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    assert_ne!(results[0].0, results[1].0);
    assert_eq!(results[0].1, 3);
    assert_eq!(results[1].1, 3);
}

/// `run.steady_tolerance`: a pure-fluid run stops at the first record whose flow rate changed
/// by less than the tolerance per step (relative to Q) since the previous record, long before
/// its step limit, and writes the final fields of that step.
#[test]
fn a_pure_fluid_run_stops_once_the_flow_is_steady() {
    let dir = tempfile::tempdir().unwrap();
    let mut scene = small_duct(8, 6, 4, 20_000, 20);
    let tol = 1e-8;
    scene.run.steady_tolerance = Some(tol);
    let opts = options(true, dir.path());
    let summary = run_scene(&scene, &opts).unwrap_or_else(|e| panic!("run failed: {e}"));
    assert!(summary.reason.starts_with("steady"), "{}", summary.reason);
    // The duct's slowest viscous mode decays with time constant 1/(νπ²(1/W² + 1/H²)) ≈ 23 steps
    // (ν = 0.1, W = 8, H = 6): steady to 1e-8 per step after ≈ 380 steps, far from the limit.
    assert!(summary.steps < 2_000, "stopped at {}", summary.steps);
    let series = read_timeseries(&summary.results).unwrap();
    assert_eq!(series.last().map(|r| r.step), Some(summary.steps));
    let change = |a: &coordinator::output::StatusRecord, b: &coordinator::output::StatusRecord| {
        (b.flow_rate - a.flow_rate).abs() / (b.flow_rate.abs() * (b.step - a.step) as f64)
    };
    let n = series.len();
    assert!(n >= 3, "{n} records");
    assert!(change(&series[n - 2], &series[n - 1]) < tol);
    for w in series[..n - 1].windows(2) {
        assert!(
            change(&w[0], &w[1]) >= tol,
            "already steady at step {} but ran on",
            w[1].step
        );
    }
    let file = coordinator::output::open_for_reading(&summary.results).unwrap();
    let fields = format!("fields/step_{:010}/velocity", summary.steps);
    assert!(file.dataset(&fields).is_ok(), "no {fields}");
}

/// A channel.xmf that cannot be written (here a directory with a file in it stands at its path)
/// stops the run before the first step with an error naming the file, and results.h5 records
/// the failure: nothing is left claiming to be running.
#[test]
fn an_unwritable_channel_xmf_fails_the_run_and_is_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let blocker = dir.path().join("channel.xmf");
    std::fs::create_dir(&blocker).unwrap();
    std::fs::write(blocker.join("keep"), b"").unwrap();
    let scene = small_duct(8, 6, 4, 300, 100);
    let opts = options(true, dir.path());
    let err = run_scene(&scene, &opts).expect_err("the run must fail");
    assert!(err.to_string().contains("channel.xmf"), "{err}");
    let file = coordinator::output::open_for_reading(dir.path().join("results.h5")).unwrap();
    let state: hdf5::types::VarLenUnicode = file.attr("run_state").unwrap().read_scalar().unwrap();
    assert!(state.as_str().starts_with("failed"), "{}", state.as_str());
    assert!(state.as_str().contains("channel.xmf"), "{}", state.as_str());
}
