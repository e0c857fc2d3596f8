//! Capsules through a constriction end to end (SPEC.md §1, §6): escapees are counted when
//! their centroid passes the constriction exit, the run is decided `evacuated` when all have
//! passed, and capsules reaching the outlet are removed — both processes agree on the smaller
//! node set, the coordinator follows the roster, and an escaped capsule never comes back through
//! the periodic boundary.

use clogsim_tests::{executable, python_with, two_capsule_channel, workspace};
use coordinator::output::read_capsule_series;
use coordinator::run::{RunOptions, RunSummary, run_scene};
use hdf5::File;
use protocol::scene::{Scene, parse_scene};

/// The two-capsule channel ([`two_capsule_channel`]) for `steps` steps.
fn channel(steps: u64) -> Scene {
    let run = format!(
        "steps = {steps}\nstatus_interval = 50\nmesh_interval = 500\nfinal_fields = false\nstall_timeout_s = 30.0"
    );
    let text = two_capsule_channel("two-capsules", &run);
    match parse_scene(&text, "two-capsules (test)", "two-capsules", &[]) {
        Ok(s) => s,
        Err(e) => panic!("test scene invalid: {e}"),
    }
}

fn run(scene: &Scene, run_on: bool, dir: &std::path::Path) -> RunSummary {
    // SAFETY: set before any thread of this test reads them; all tests set the same values.
    unsafe {
        std::env::set_var("CLOGSIM_FLUID_PROC", executable("fluid-proc"));
        std::env::set_var("CLOGSIM_MEMBRANE_PROC", executable("membrane-proc"));
    }
    let opts = RunOptions {
        out_dir: dir.to_path_buf(),
        in_process: false,
        threads: 2,
        quiet: true,
        run_on,
        ..RunOptions::default()
    };
    run_scene(scene, &opts).unwrap_or_else(|e| panic!("run failed: {e}"))
}

fn read_u64(file: &File, name: &str) -> Vec<u64> {
    file.dataset(name)
        .and_then(|d| d.read_raw::<u64>())
        .unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn attr(file: &File, name: &str) -> String {
    file.attr(name)
        .and_then(|a| a.read_scalar::<hdf5::types::VarLenUnicode>())
        .map(|v| v.as_str().to_owned())
        .unwrap_or_else(|e| panic!("attribute {name}: {e}"))
}

#[test]
fn capsules_passing_the_exit_are_counted_and_the_run_stops_when_evacuated() {
    let dir = tempfile::tempdir().unwrap();
    let s = run(&channel(20_000), false, dir.path());
    let clog = s
        .clog
        .as_ref()
        .expect("a constriction scene has a clog watch");
    assert_eq!(clog.state, "evacuated", "{}", clog.reason);
    assert_eq!(clog.escapees, 2);
    let t_evac = clog.evacuation_step.expect("T_evac");
    assert!(
        s.steps == t_evac && s.steps < 20_000,
        "stopped at {}",
        s.steps
    );
    // The capsule in front escapes first.
    let (e0, e1) = (clog.escape_steps[0].unwrap(), clog.escape_steps[1].unwrap());
    assert!(e1 < e0, "escape steps {e0} {e1}");

    let file = coordinator::output::open_for_reading(&s.results).unwrap();
    let escapees = read_u64(&file, "clogging/escapees");
    let steps = read_u64(&file, "clogging/step");
    assert_eq!(escapees.len(), steps.len());
    assert!(
        escapees.windows(2).all(|w| w[0] <= w[1]),
        "N(t) never falls"
    );
    assert_eq!(escapees.last(), Some(&2));
    assert_eq!(attr(&file, "clog_state"), "evacuated");
    // The criterion is stated beside its series: which capsules it watched, and from where.
    let (watch, clock, entrance_z) = {
        let clogging = file.group("clogging").unwrap();
        let text = |name: &str| -> hdf5::types::VarLenUnicode {
            clogging.attr(name).and_then(|a| a.read_scalar()).unwrap()
        };
        let entrance_z: f64 = clogging
            .attr("entrance_z")
            .and_then(|a| a.read_scalar())
            .unwrap();
        (text("watch"), text("clock"), entrance_z)
    };
    assert_eq!(watch.as_str(), "entrance");
    assert_eq!(clock.as_str(), "free-flow");
    let scene = channel(20_000);
    let (k, caps) = (
        scene.geometry.constriction.as_ref().unwrap(),
        scene.capsules.as_ref().unwrap(),
    );
    assert_eq!(entrance_z, k.start as f64 - 1.5 * 2.0 * caps.radius);
    // channel.xmf (read with VTK in coordinator/tests/channel_xmf.rs) holds the blocks.
    let channel_xmf = std::fs::read_to_string(dir.path().join("channel.xmf")).unwrap();
    assert!(channel_xmf.contains(r#"<Grid Name="constriction" GridType="Uniform">"#));
    assert!(channel_xmf.contains(r#"TopologyType="Hexahedron" NumberOfElements="2""#));
    assert_eq!(attr(&file, "t_evac"), t_evac.to_string());
    // N(t) steps when the centroids pass z = 30, as the series shows.
    let series = read_capsule_series(&s.results).unwrap();
    for (k, &e) in [e0, e1].iter().enumerate() {
        let row = series.step.iter().position(|&st| st == e).unwrap();
        assert!(series.centroid[row][k][2] >= 30.0);
        assert!(series.centroid[row - 1][k][2] < 30.0);
    }
    opening_occupancy_agrees(&s.results, &series);
    mouth_episodes_agree(&s.results, &series);
    pair_offset_agrees(&s.results, &series, [e0, e1]);
    compare_runs_agrees(&s.results, &clog.escape_steps);
    render_view_draws(dir.path());

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("summary.json")).unwrap())
            .unwrap();
    assert_eq!(summary["state"], "evacuated");
    assert_eq!(summary["t_evac"], t_evac);
    assert_eq!(summary["n_escaped"], 2);
    assert_eq!(
        summary["versions"]["protocol"],
        protocol::messages::PROTOCOL_VERSION
    );
    // Health: one row per status record, the run's extremes in the summary.
    let health_steps = read_u64(&file, "capsules/health/step");
    assert_eq!(
        health_steps,
        steps[1..],
        "a health row per status record after step 0"
    );
    let read_f64 = |name: &str| {
        file.dataset(name)
            .and_then(|d| d.read_raw::<f64>())
            .unwrap_or_else(|e| panic!("{name}: {e}"))
    };
    let drift = read_f64("capsules/health/max_volume_drift");
    let gap = read_f64("capsules/health/min_gap");
    assert!(
        drift.iter().all(|d| d.is_finite() && *d < 0.05),
        "{drift:?}"
    );
    let worst = drift.iter().copied().fold(0.0, f64::max);
    let h = s.health.expect("capsule health");
    assert_eq!(h.max_volume_drift, worst);
    assert_eq!(summary["max_volume_drift"], worst);
    // D/d = 2: nothing comes within δ₀ of a wall or another capsule (+∞), never through one.
    let closest = gap.iter().copied().fold(f64::INFINITY, f64::min);
    assert!(closest > 0.0, "closest gap {closest}");
    assert_eq!(h.min_gap, closest.is_finite().then_some(closest));
    assert_eq!(
        summary["versions"]["source_commit"],
        coordinator::SOURCE_COMMIT
    );
    let parts = summary["versions"]["participants"].as_array().unwrap();
    assert!(parts[0].as_str().unwrap().starts_with("fluid-proc "));
    assert!(parts[1].as_str().unwrap().starts_with("membrane-proc "));
    let recorded = RecordedClock {
        step: steps,
        escapees,
        since_progress: read_f64("clogging/since_progress"),
        flow_throughs: read_f64("clogging/flow_throughs"),
    };
    // The replay opens the file without locking: HDF5 refuses a second, differently locked
    // handle in one process.
    drop(file);
    criterion_replay_agrees(&s.results, &recorded, t_evac);
}

/// The run's own `/clogging` series.
struct RecordedClock {
    step: Vec<u64>,
    escapees: Vec<u64>,
    since_progress: Vec<f64>,
    flow_throughs: Vec<f64>,
}

#[test]
fn capsules_reaching_the_outlet_are_removed_and_do_not_come_back() {
    let dir = tempfile::tempdir().unwrap();
    let steps = 6_000;
    let s = run(&channel(steps), true, dir.path());
    assert_eq!(s.steps, steps, "--run-on runs to the step limit");
    let file = coordinator::output::open_for_reading(&s.results).unwrap();
    let present = read_u64(&file, "clogging/present");
    assert_eq!(present[0], 2);
    assert_eq!(
        *present.last().unwrap(),
        0,
        "both capsules left at z = L − d = 54"
    );
    assert!(present.windows(2).all(|w| w[0] >= w[1]));
    let series = read_capsule_series(&s.results).unwrap();
    // Before removal no centroid passed z_out by more than one status interval's travel; after
    // it the capsule is absent (NaN) for good.
    for k in 0..2 {
        let gone = series
            .centroid
            .iter()
            .position(|r| r[k][2].is_nan())
            .expect("removed");
        assert!(series.centroid[gone - 1][k][2] < 54.0 + 3.0);
        assert!(series.centroid[gone..].iter().all(|r| r[k][2].is_nan()));
    }
    // Meshes name the capsules they hold.
    let mesh = file.group("capsules/mesh").unwrap();
    let names = mesh.member_names().unwrap();
    let first = mesh.dataset(&names[0]).unwrap();
    let ids: Vec<u32> = first.attr("capsule_ids").unwrap().read_raw().unwrap();
    assert_eq!(ids, [0, 1]);
}

/// The JSON that `scripts/<script>` (an h5py analysis script) prints for `results` with `args`;
/// `None` (the check skipped, and said so) without h5py and numpy. Panics if the script fails.
fn script_json(
    script: &str,
    results: &std::path::Path,
    args: &[&str],
) -> Option<serde_json::Value> {
    let python = python_with("h5py, numpy", &format!("scripts/{script}"))?;
    let out = std::process::Command::new(python)
        .arg(workspace().join("scripts").join(script))
        .arg(results)
        .args(args)
        .output()
        .unwrap_or_else(|e| panic!("run {script}: {e}"));
    assert!(
        out.status.success(),
        "{script}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    Some(serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("{script} JSON: {e}")))
}

/// `scripts/render_view.py` (VTK, off screen) draws the run's first capsule mesh in its channel
/// from capsules.xmf and channel.xmf: a PNG of the size asked for, in which the capsules cover
/// part of the picture; skipped without python3.
fn render_view_draws(dir: &std::path::Path) {
    let Some(python) = python_with(
        "vtkmodules.vtkIOXdmf2, vtkmodules.vtkRenderingOpenGL2, numpy",
        "scripts/render_view.py",
    ) else {
        return;
    };
    let png = dir.join("view-test.png");
    let out = std::process::Command::new(python)
        .arg(workspace().join("scripts").join("render_view.py"))
        .arg(dir)
        .args(["--step", "0", "--size", "640x200", "--json", "--out"])
        .arg(&png)
        .output()
        .unwrap_or_else(|e| panic!("run render_view.py: {e}"));
    assert!(
        out.status.success(),
        "render_view.py: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let drawn: serde_json::Value =
        serde_json::from_slice(&out.stdout).unwrap_or_else(|e| panic!("render_view.py JSON: {e}"));
    assert_eq!(drawn["step"], 0);
    let share = drawn["capsule_pixels"].as_f64().unwrap();
    assert!(
        share > 0.005 && share < 0.5,
        "capsules cover {share} of the picture"
    );
    // The PNG's IHDR: width and height, big-endian, at bytes 16..24.
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    let be = |at: usize| u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap());
    assert_eq!((be(16), be(20)), (640, 200));
}

/// `scripts/opening_occupancy.py` (h5py) on a results file counts the capsules in the opening
/// (z ∈ [20, 30) here) and abreast in its first diameter (z ∈ [20, 26)) as the series read here
/// does; skipped without h5py.
fn opening_occupancy_agrees(
    results: &std::path::Path,
    series: &coordinator::output::CapsuleSeries,
) {
    let Some(figures) = script_json(
        "opening_occupancy.py",
        results,
        &["--start", "20", "--diameter", "6", "--json"],
    ) else {
        return;
    };
    let count = |lo: f64, hi: f64| -> Vec<u64> {
        series
            .centroid
            .iter()
            .map(|row| row.iter().filter(|c| c[2] >= lo && c[2] < hi).count() as u64)
            .collect()
    };
    for (key, counts) in [
        ("in_opening", count(20.0, 30.0)),
        ("abreast", count(20.0, 26.0)),
    ] {
        let whole = &figures[key]["whole"];
        assert_eq!(whole["records"], series.step.len() as u64, "{key}");
        assert_eq!(whole["max"], *counts.iter().max().unwrap(), "{key}");
        let histogram_total: u64 = whole["histogram"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(histogram_total, series.step.len() as u64, "{key}");
        let ones = counts.iter().filter(|&&c| c == 1).count() as u64;
        assert_eq!(whole["histogram"]["1"].as_u64().unwrap_or(0), ones, "{key}");
    }
    assert!(
        figures["in_opening"]["whole"]["max"].as_u64().unwrap() >= 1,
        "a capsule passed the opening"
    );
    assert_eq!(figures["escaped"], 2);
    assert_eq!(figures["waiting"].as_array().map(Vec::len), Some(0));
    // The deformation and speed of the opening are sampled where the occupancy counts.
    let in_opening: u64 = count(20.0, 30.0).iter().sum();
    assert_eq!(figures["regions"]["opening"]["samples"], in_opening);
    let d_max = figures["regions"]["opening"]["taylor_max"]
        .as_f64()
        .unwrap();
    assert!((0.0..1.0).contains(&d_max), "Taylor deformation {d_max}");
    let u = figures["regions"]["opening"]["speed_z_mean"]
        .as_f64()
        .unwrap();
    assert!(u > 0.0, "capsules move downstream in the opening: {u}");
}

/// `scripts/mouth_episodes.py` (h5py) reads the opening from the scene stored in the file —
/// D = 12 centred in W = 16, faces at x = 1.5 and 13.5, block face z = 19.5, r = 3 — and counts
/// the capsules in the mouth (z ∈ [15, 22.5), |x − 7.5| < 9) as the series read here does; the
/// two capsules pass in one file, so no record is jammed, and the episodes tile the records.
/// Skipped without h5py.
/// `scripts/pair_offset.py` shows each capsule's centroid (x, and z from the block faces at
/// z = 19.5) as the series has it, `null` once escaped, and the mean x off the opening's centre
/// line x = 7.5; skipped without h5py.
fn pair_offset_agrees(
    results: &std::path::Path,
    series: &coordinator::output::CapsuleSeries,
    escapes: [u64; 2],
) {
    // A record with both capsules in the channel, and the first escape.
    let before = series
        .step
        .iter()
        .position(|&s| s >= escapes[0] / 2)
        .unwrap();
    let at = [series.step[before], escapes[0]];
    let steps = format!("{},{}", at[0], at[1]);
    let Some(figures) = script_json("pair_offset.py", results, &["--steps", &steps, "--json"])
    else {
        return;
    };
    assert_eq!(figures["opening_x"], serde_json::json!([1.5, 13.5]));
    let rows = figures["rows"].as_array().unwrap();
    for (r, &step) in rows.iter().zip(&at) {
        assert_eq!(r["step"], step);
        let i = series.step.iter().position(|&s| s == step).unwrap();
        let mut xs = Vec::new();
        for (k, c) in r["capsules"].as_array().unwrap().iter().enumerate() {
            if step >= escapes[k] {
                assert!(
                    c.is_null(),
                    "capsule {k} escaped at {} ≤ {step}",
                    escapes[k]
                );
                continue;
            }
            let [x, _, z] = series.centroid[i][k];
            assert_eq!(c["x"].as_f64().unwrap(), x);
            assert!((c["z_from_face"].as_f64().unwrap() - (z - 19.5)).abs() < 1e-12);
            xs.push(x);
        }
        if xs.is_empty() {
            assert!(r["offset"].is_null(), "{r}");
            continue;
        }
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let offset = r["offset"].as_f64();
        assert!(
            offset.is_some_and(|o| (o - (mean - 7.5)).abs() < 1e-12),
            "{r} against the mean x {mean}"
        );
    }
}

/// `scripts/compare_runs.py` of a run against itself gives both columns alike and N(t) as the
/// escape steps say; skipped without h5py.
fn compare_runs_agrees(results: &std::path::Path, escapes: &[Option<u64>]) {
    let path = results.to_str().unwrap();
    let Some(figures) = script_json(
        "compare_runs.py",
        results,
        &[path, "--steps", "0,1000000", "--json"],
    ) else {
        return;
    };
    let last = figures["last_common_step"].as_u64().unwrap();
    for (r, step) in figures["rows"].as_array().unwrap().iter().zip([0, last]) {
        let n = r["n"].as_array().unwrap();
        assert_eq!(n[0], n[1]);
        assert_eq!(r["q"][0], r["q"][1]);
        let escaped = escapes
            .iter()
            .filter(|e| e.is_some_and(|e| e <= step))
            .count();
        assert_eq!(n[0].as_u64(), Some(escaped as u64), "N at step {step}");
    }
}

fn mouth_episodes_agree(results: &std::path::Path, series: &coordinator::output::CapsuleSeries) {
    let Some(figures) = script_json("mouth_episodes.py", results, &["--json"]) else {
        return;
    };
    assert_eq!(figures["opening_x"], serde_json::json!([1.5, 13.5]));
    assert_eq!(figures["face_z"], 19.5);
    assert_eq!(figures["radius"], 3.0);
    let in_mouth: Vec<usize> = series
        .centroid
        .iter()
        .map(|row| {
            row.iter()
                .filter(|c| c[2] >= 15.0 && c[2] < 22.5 && (c[0] - 7.5).abs() < 9.0)
                .count()
        })
        .collect();
    let histogram = figures["records_with"].as_object().expect("records_with");
    for (n, records) in histogram {
        let n: usize = n.parse().unwrap();
        let here = in_mouth.iter().filter(|&&c| c == n).count() as u64;
        assert_eq!(
            records.as_u64(),
            Some(here),
            "records with {n} in the mouth"
        );
    }
    assert!(
        in_mouth.iter().any(|&c| c >= 1),
        "the capsules crossed the mouth"
    );
    assert_eq!(figures["jammed_records"], 0, "one file is not a jam");
    assert_eq!(figures["jams"].as_array().map(Vec::len), Some(0));
    let episodes = figures["episodes"].as_array().expect("episodes");
    assert_eq!(episodes[0]["from_step"], series.step[0]);
    assert_eq!(
        episodes.last().unwrap()["to_step"],
        *series.step.last().unwrap()
    );
    for pair in episodes.windows(2) {
        assert_eq!(pair[0]["ended"]["step"], pair[1]["from_step"]);
    }
}

/// `clogsim decide`'s replay of the scene's criterion on the records of the file gives the
/// run's own `/clogging` series and decision, to the bit.
fn criterion_replay_agrees(results: &std::path::Path, recorded: &RecordedClock, t_evac: u64) {
    use coordinator::clog::ClogState;
    use coordinator::decide::replay;
    use protocol::scene::ClogWatched;
    let scene = coordinator::plot::read::Results::open(results)
        .unwrap_or_else(|e| panic!("{e}"))
        .scene;
    let r = replay(results, &scene.run.clog).unwrap_or_else(|e| panic!("replay: {e}"));
    let steps: Vec<u64> = r.records.iter().map(|r| r.step).collect();
    assert_eq!(steps, recorded.step);
    let escapees: Vec<u64> = r.records.iter().map(|r| r.escapees as u64).collect();
    assert_eq!(escapees, recorded.escapees);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let since: Vec<f64> = r.records.iter().map(|r| r.since_progress).collect();
    assert_eq!(bits(&since), bits(&recorded.since_progress));
    let tau: Vec<f64> = r.records.iter().map(|r| r.flow_throughs).collect();
    assert_eq!(bits(&tau), bits(&recorded.flow_throughs));
    assert_eq!(r.state(), ClogState::Evacuated);
    assert_eq!(r.watch.evacuation_step(), Some(t_evac));
    // Each record at which capsules escaped names the lowest-indexed of them as its progress,
    // and the last progress is the evacuation.
    let mut named = 0;
    for rec in &r.records {
        let first = r
            .watch
            .escape_steps()
            .iter()
            .position(|s| *s == Some(rec.step));
        if let Some(k) = first {
            assert_eq!(
                rec.progress,
                Some(coordinator::clog::ProgressBy::Escape { capsule: k }),
                "step {}",
                rec.step
            );
            named += 1;
        }
    }
    assert!(named > 0, "no escape record");
    assert_eq!(r.last_progress().map(|(s, _)| s), Some(t_evac));
    // Watching every capsule upstream of the exit replays too, to the same evacuation.
    let mut all = scene.run.clog.clone();
    all.watch = ClogWatched::Upstream;
    let upstream = replay(results, &all).unwrap_or_else(|e| panic!("replay: {e}"));
    assert_eq!(upstream.watch.evacuation_step(), Some(t_evac));
    // So does watching only the capsules in line with the opening.
    all.watch = ClogWatched::Opening;
    let opening = replay(results, &all).unwrap_or_else(|e| panic!("replay: {e}"));
    assert_eq!(opening.watch.evacuation_step(), Some(t_evac));
    // On the flow clock the escapes are the same and τ counts the flow that passed: never
    // more than on the free-flow clock, which runs at the highest flow rate so far.
    let mut flow = scene.run.clog.clone();
    flow.clock = protocol::scene::ClogClock::Flow;
    let on_flow = replay(results, &flow).unwrap_or_else(|e| panic!("replay: {e}"));
    assert_eq!(on_flow.watch.evacuation_step(), Some(t_evac));
    assert!(
        on_flow
            .records
            .iter()
            .zip(&r.records)
            .all(|(f, free)| f.flow_throughs <= free.flow_throughs * (1.0 + 1e-12)),
        "the flow clock ran ahead of the free-flow clock"
    );
    assert!(on_flow.records.last().unwrap().flow_throughs > 0.0);
    // A criterion that is not one is named, with the field.
    let mut bad = scene.run.clog.clone();
    bad.window = -1.0;
    let e = replay(results, &bad).expect_err("window −1").to_string();
    assert!(e.contains("run.clog.window = -1"), "{e}");
}
