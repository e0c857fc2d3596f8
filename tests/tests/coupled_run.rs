//! The coupled fluid + membrane run end to end (SPEC.md §4): a force-free capsule in a fluid at
//! rest stays put and keeps its shape; a capsule in a uniformly accelerating fluid moves exactly
//! with it; in-process and multi-process runs give bit-identical results, and so do runs on
//! different thread counts.

use clogsim_tests::{bits_f64, executable};
use coordinator::output::{read_capsule_series, read_timeseries};
use coordinator::run::{RunOptions, run_scene};
use protocol::scene::{Scene, parse_scene};

/// One capsule (radius 3, level-2 mesh) centred in a fully periodic 16³ box.
fn capsule_box(body_force: f64, bending_ratio: f64, steps: u64) -> Scene {
    let text = format!(
        r#"
name = "capsule-box"
[geometry]
length = 16
width = 16
height = 16
periodic = ["x", "y", "z"]
[fluid]
tau = 1.0
body_force = [0.0, 0.0, {body_force:e}]
[capsules]
count = 1
radius = 3.0
mesh_level = 2
shear_modulus = 0.01
bending_ratio = {bending_ratio:?}
[capsules.placement]
centres = [[7.5, 7.5, 7.5]]
[run]
steps = {steps}
status_interval = 50
final_fields = false
stall_timeout_s = 20.0
"#
    );
    match parse_scene(&text, "capsule-box (test)", "capsule-box", &[]) {
        Ok(s) => s,
        Err(e) => panic!("test scene invalid: {e}"),
    }
}

fn run(scene: &Scene, in_process: bool, dir: &std::path::Path) -> coordinator::run::RunSummary {
    run_on_threads(scene, in_process, 2, dir)
}

fn run_on_threads(
    scene: &Scene,
    in_process: bool,
    threads: usize,
    dir: &std::path::Path,
) -> coordinator::run::RunSummary {
    // SAFETY: set before any thread of this test reads them; all tests set the same values.
    unsafe {
        std::env::set_var("CLOGSIM_FLUID_PROC", executable("fluid-proc"));
        std::env::set_var("CLOGSIM_MEMBRANE_PROC", executable("membrane-proc"));
    }
    let opts = RunOptions {
        out_dir: dir.to_path_buf(),
        in_process,
        threads,
        quiet: true,
        run_on: false,
        ..RunOptions::default()
    };
    run_scene(scene, &opts).unwrap_or_else(|e| panic!("run failed: {e}"))
}

#[test]
fn a_force_free_capsule_in_a_fluid_at_rest_stays_put_and_keeps_its_shape() {
    let dir = tempfile::tempdir().unwrap();
    // Bending on: the discrete sphere has small bending forces (mesh error), which must not
    // move it or change its shape beyond that error.
    let s = run(&capsule_box(0.0, 0.01, 300), true, dir.path());
    let c = read_capsule_series(&s.results).unwrap();
    assert_eq!(c.step, vec![0, 50, 100, 150, 200, 250, 300]);
    let first = c.centroid[0][0];
    for (k, row) in c.centroid.iter().enumerate() {
        let d: f64 = (0..3)
            .map(|a| (row[0][a] - first[a]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(d < 1e-6, "record {k}: centroid moved by {d}");
        assert!(
            c.taylor_deformation[k][0] < 1e-4,
            "D = {}",
            c.taylor_deformation[k][0]
        );
        assert!(
            c.volume_drift[k][0].abs() < 1e-5,
            "{}",
            c.volume_drift[k][0]
        );
    }
    for r in read_timeseries(&s.results).unwrap() {
        assert!((r.mass - 4096.0).abs() < 1e-9, "mass {}", r.mass);
        assert!(r.max_speed < 1e-6, "max |u| {}", r.max_speed);
    }
}

#[test]
fn a_capsule_in_a_uniformly_accelerating_fluid_moves_exactly_with_it() {
    // Periodic box, body force f along z: the fluid velocity is uniform, u = f (s + ½) at membrane
    // step s (Guo's half-force velocity), the kernel interpolates it exactly (partition of
    // unity), a rigidly translating capsule feels no membrane force, so after N steps its velocity
    // is f (N − ½) and it has moved by Σ f (s + ½) = f N²/2.
    let f = 1e-6;
    let n = 200u64;
    let dir = tempfile::tempdir().unwrap();
    let s = run(&capsule_box(f, 0.0, n), true, dir.path());
    let c = read_capsule_series(&s.results).unwrap();
    let last = c.step.len() - 1;
    assert_eq!(c.step[last], n);
    let moved = c.centroid[last][0][2] - c.centroid[0][0][2];
    let expected = f * (n * n) as f64 / 2.0;
    assert!(
        (moved / expected - 1.0).abs() < 1e-9,
        "moved {moved}, expected {expected}"
    );
    let u = c.velocity[last][0];
    let want = f * (n as f64 - 0.5);
    assert!((u[2] / want - 1.0).abs() < 1e-9, "u_z {} vs {want}", u[2]);
    assert!(u[0].abs() < 1e-15 && u[1].abs() < 1e-15, "{u:?}");
    for a in 0..2 {
        assert!((c.centroid[last][0][a] - 7.5).abs() < 1e-12);
    }
    assert!(c.taylor_deformation[last][0] < 1e-9);
}

#[test]
fn in_process_and_multi_process_runs_are_bit_identical() {
    // A capsule in a duct (walls in x and y) driven by a body force: deforms, drifts, is
    // non-trivial. Both modes must write the same numbers.
    let text = r#"
name = "capsule-duct"
[geometry]
length = 24
width = 14
height = 14
[fluid]
tau = 1.0
body_force = [0.0, 0.0, 2e-5]
[capsules]
count = 2
radius = 3.0
mesh_level = 2
shear_modulus = 0.005
[capsules.placement]
centres = [[5.0, 6.0, 5.0], [8.5, 7.0, 16.0]]
[run]
steps = 300
status_interval = 50
mesh_interval = 100
final_fields = true
stall_timeout_s = 20.0
"#;
    let scene = parse_scene(text, "capsule-duct (test)", "capsule-duct", &[]).unwrap();
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let sa = run(&scene, true, a.path());
    let sb = run(&scene, false, b.path());
    let (ca, cb) = (
        read_capsule_series(&sa.results).unwrap(),
        read_capsule_series(&sb.results).unwrap(),
    );
    assert_eq!(ca.step, cb.step);
    assert_eq!(ca.centroid, cb.centroid);
    assert_eq!(ca.velocity, cb.velocity);
    assert_eq!(ca.taylor_deformation, cb.taylor_deformation);
    assert_eq!(ca.volume_drift, cb.volume_drift);
    // Something happened: the capsules moved and deformed.
    let last = ca.step.len() - 1;
    assert!(ca.centroid[last][0][2] - ca.centroid[0][0][2] > 1e-3);
    assert!(ca.taylor_deformation[last][0] > 1e-4);
    let (ta, tb) = (
        read_timeseries(&sa.results).unwrap(),
        read_timeseries(&sb.results).unwrap(),
    );
    assert_eq!(ta.len(), tb.len());
    for (x, y) in ta.iter().zip(&tb) {
        assert_eq!(
            (x.step, x.mass, x.max_speed, x.flow_rate),
            (y.step, y.mass, y.max_speed, y.flow_rate)
        );
    }
    let meshes = |p: &std::path::Path| -> Vec<f64> {
        let f = coordinator::output::open_for_reading(p).unwrap();
        f.dataset("capsules/mesh/0000000300")
            .unwrap()
            .read_raw()
            .unwrap()
    };
    assert_eq!(meshes(&sa.results), meshes(&sb.results));
}

#[test]
fn runs_on_one_and_on_three_threads_are_bit_identical() {
    // Three capsules through a constriction, two of them side by side 0.6 apart (inside the
    // repulsion range), on a lattice long enough for the IBM to cut its markers into several
    // chunks: every parallel sum (spreading, interpolation, membrane forces, repulsion) must
    // come out the same whatever the thread count, or results would depend on the machine.
    let text = r#"
name = "threads"
[geometry]
length = 48
width = 16
height = 12
[geometry.constriction]
start = 26
length = 8
width = 10
[fluid]
tau = 1.0
body_force = [0.0, 0.0, 3e-4]
[capsules]
count = 3
radius = 3.0
mesh_level = 2
capillary_number = 0.05
[capsules.placement]
centres = [[4.7, 5.5, 6.0], [11.3, 5.5, 6.0], [8.0, 5.5, 14.0]]
[run]
steps = 240
status_interval = 40
mesh_interval = 120
final_fields = true
stall_timeout_s = 30.0
"#;
    let scene = parse_scene(text, "threads (test)", "threads", &[]).unwrap();
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let s1 = run_on_threads(&scene, true, 1, a.path());
    let s3 = run_on_threads(&scene, true, 3, b.path());
    let (c1, c3) = (
        read_capsule_series(&s1.results).unwrap(),
        read_capsule_series(&s3.results).unwrap(),
    );
    let bits = |rows: &Vec<Vec<[f64; 3]>>| -> Vec<u64> {
        rows.iter()
            .flatten()
            .flatten()
            .map(|v| v.to_bits())
            .collect()
    };
    assert_eq!(c1.step, c3.step);
    assert_eq!(bits(&c1.centroid), bits(&c3.centroid), "centroids");
    assert_eq!(bits(&c1.velocity), bits(&c3.velocity), "velocities");
    // The pair did interact: its gap is in the health series, and it was inside the range.
    let f = coordinator::output::open_for_reading(&s1.results).unwrap();
    let gaps: Vec<f64> = f
        .dataset("capsules/health/min_gap")
        .unwrap()
        .read_raw()
        .unwrap();
    assert!(
        gaps.iter().any(|&g| g.is_finite() && g < 1.0),
        "no contact seen: {gaps:?}"
    );
    let f3 = coordinator::output::open_for_reading(&s3.results).unwrap();
    let mesh = "capsules/mesh/0000000240";
    assert_eq!(
        bits_f64(&f, mesh),
        bits_f64(&f3, mesh),
        "meshes at step 240"
    );
    let (t1, t3) = (
        read_timeseries(&s1.results).unwrap(),
        read_timeseries(&s3.results).unwrap(),
    );
    for (x, y) in t1.iter().zip(&t3) {
        assert_eq!(
            (x.step, x.mass.to_bits(), x.flow_rate.to_bits()),
            (y.step, y.mass.to_bits(), y.flow_rate.to_bits())
        );
    }
    let last = f.group("fields").unwrap().member_names().unwrap();
    let velocity = format!("fields/{}/velocity", last.iter().max().unwrap());
    assert_eq!(
        bits_f64(&f, &velocity),
        bits_f64(&f3, &velocity),
        "final velocity field"
    );
}
