//! `clogsim plot`: synthetic results files (the paper's 300 × 50 × 15 channel with a D = 18
//! constriction and three capsules) written with `ResultsFile` / `CapsuleOutput` plus raw HDF5
//! for `/clogging` and the `capsule_ids` attributes; `plot_results` must write the PNGs at the
//! expected pixel sizes, skip N(t) with a clear note on files without `/clogging`, report
//! "nothing to plot" on a pure-fluid file, and read meshes that hold fewer capsules.

use std::path::{Path, PathBuf};

use coordinator::output::{CapsuleLayout, ResultsFile};
use coordinator::plot::read::Results;
use coordinator::plot::{PlotError, escapees, plot_results, top_view};
use membrane_proc::icosphere::icosphere;

const SCENE: &str = r#"
name = "plot-test"

[geometry]
length = 300
width = 50
height = 15

[geometry.constriction]
start = 100
length = 50
width_ratio = 2.25

[fluid]
tau = 1.0
body_force = [0.0, 0.0, 2.22e-6]

[capsules]
count = 3
radius = 4.0
mesh_level = 2
capillary_number = 0.01

[capsules.placement]
region_z = [0.0, 100.0]
seed = 1

[run]
steps = 3000
status_interval = 100
"#;

const PURE_FLUID: &str = r#"
name = "duct"

[geometry]
length = 4
width = 50
height = 15

[fluid]
tau = 1.0
body_force = [0.0, 0.0, 2.22e-6]

[run]
steps = 100
"#;

/// Capsules of the test.
const COUNT: usize = 3;
/// Steps of the four meshes; the last holds capsules 1 and 2 only (capsule 0 left at the outlet).
const MESH_STEPS: [u64; 4] = [0, 1000, 2000, 3000];

/// (centre z, stretch along z) of capsule `k` at mesh `m`: capsule 0 passes the constriction
/// first, capsule 1 follows, capsule 2 is stuck at its entrance.
fn pose(k: usize, m: usize) -> (f64, f64) {
    const Z: [[f64; 4]; 3] = [
        [60.0, 125.0, 185.0, 290.0],
        [40.0, 95.0, 140.0, 170.0],
        [20.0, 60.0, 90.0, 94.0],
    ];
    let z = Z[k][m];
    let stretch = if (95.0..155.0).contains(&z) { 1.6 } else { 1.0 };
    (z, stretch)
}

/// Node positions of capsule `k` at mesh `m` (x squeezed by 1/stretch, z stretched).
fn capsule_nodes(mesh: &membrane_proc::Mesh, k: usize, m: usize) -> Vec<[f64; 3]> {
    let (z, s) = pose(k, m);
    let x = 24.5 + [0.0, 6.0, -8.0][k] / s;
    mesh.nodes
        .iter()
        .map(|p| [x + p.x / s, 7.0 + p.y, z + p.z * s])
        .collect()
}

/// What to put in the synthetic file.
struct Contents {
    /// Write `/clogging` and the clog attributes.
    clogging: bool,
    /// `capsule_ids` of the last mesh (it holds that many capsules).
    last_ids: Vec<u32>,
}

/// Writes `dir/results.h5` and returns its path.
fn write_results(dir: &Path, contents: &Contents) -> PathBuf {
    let mesh = icosphere(2, 4.0).expect("icosphere");
    let n = mesh.nodes.len();
    let mut results = ResultsFile::create(dir, SCENE, &[("run_state", "completed".into())])
        .expect("create results.h5");
    let mut out = results
        .capsule_output(&CapsuleLayout {
            count: COUNT,
            nodes_per_capsule: n,
            triangles: &mesh.triangles,
            reference_volume: mesh.volume(),
            reference_area: mesh.area(),
        })
        .expect("capsule output");
    for (m, &step) in MESH_STEPS[..3].iter().enumerate() {
        let nodes: Vec<[f64; 3]> = (0..COUNT)
            .flat_map(|k| capsule_nodes(&mesh, k, m))
            .collect();
        out.write_mesh(step, step as f64, &nodes).expect("mesh");
    }
    if contents.clogging {
        for (name, value) in [
            ("clog_state", "clogged"),
            (
                "clog_reason",
                "no escapee and no capsule advanced 0.25 d for 2 flow-through times of the opening",
            ),
            ("clog_decided_step", "2800"),
            ("t_evac", "nan"),
        ] {
            results.set_attribute(name, value).expect("attribute");
        }
    }
    let path = results.path().to_path_buf();
    drop(out);
    drop(results);

    // The parts the writers of this version may not have: raw HDF5.
    let file = hdf5::File::open_rw(&path).expect("reopen");
    let meshes = file.group("capsules/mesh").expect("/capsules/mesh");
    // Whatever this version's writer does: mesh 0 without `capsule_ids` (files of clogsim < 0.2),
    // mesh 2000 with it.
    let has_ids = |name: &str| {
        let names = meshes.dataset(name).unwrap().attr_names().unwrap();
        names.iter().any(|a| a == "capsule_ids")
    };
    if has_ids("0000000000") {
        meshes
            .dataset("0000000000")
            .unwrap()
            .delete_attr("capsule_ids")
            .expect("delete capsule_ids of 0");
    }
    if !has_ids("0000002000") {
        meshes
            .dataset("0000002000")
            .unwrap()
            .new_attr::<u32>()
            .shape([COUNT])
            .create("capsule_ids")
            .and_then(|a| a.write_raw(&[0u32, 1, 2]))
            .expect("capsule_ids of 2000");
    }
    let held = contents.last_ids.len();
    let nodes: Vec<f64> = contents
        .last_ids
        .iter()
        .flat_map(|&k| capsule_nodes(&mesh, (k as usize).min(COUNT - 1), 3))
        .flatten()
        .collect();
    let last = meshes
        .new_dataset::<f64>()
        .shape([held * n, 3])
        .create("0000003000")
        .expect("last mesh");
    last.write_raw(&nodes).expect("last mesh nodes");
    last.new_attr::<u64>()
        .shape(())
        .create("step")
        .and_then(|a| a.write_scalar(&3000u64))
        .expect("step");
    last.new_attr::<f64>()
        .shape(())
        .create("time")
        .and_then(|a| a.write_scalar(&3000.0f64))
        .expect("time");
    last.new_attr::<u32>()
        .shape([held])
        .create("capsule_ids")
        .and_then(|a| a.write_raw(&contents.last_ids))
        .expect("capsule_ids");

    if contents.clogging {
        let g = file.create_group("clogging").expect("/clogging");
        let steps: Vec<u64> = (0..=30).map(|i| 100 * i).collect();
        let escapees: Vec<u64> = steps
            .iter()
            .map(|&s| (s >= 1300) as u64 + (s >= 2200) as u64)
            .collect();
        let present: Vec<u64> = steps
            .iter()
            .map(|&s| 3 - (s >= 2700) as u64)
            .chain([2]) // a killed run left this one a row longer
            .collect();
        let time: Vec<f64> = steps.iter().map(|&s| s as f64).collect();
        g.new_dataset_builder()
            .with_data(&steps)
            .create("step")
            .unwrap();
        g.new_dataset_builder()
            .with_data(&time)
            .create("time")
            .unwrap();
        g.new_dataset_builder()
            .with_data(&escapees)
            .create("escapees")
            .unwrap();
        g.new_dataset_builder()
            .with_data(&present)
            .create("present")
            .unwrap();
    }
    path
}

/// (width, height) of the PNG at `path`, from its signature and IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert!(bytes.len() > 33, "{}: too short for a PNG", path.display());
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{}: not a PNG",
        path.display()
    );
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    (be(16), be(20))
}

#[test]
fn both_figures_at_the_expected_sizes() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_results(
        dir.path(),
        &Contents {
            clogging: true,
            last_ids: vec![1, 2],
        },
    );
    let out = dir.path().join("figures");
    let written = plot_results(&path, &out, 4).expect("plot");
    assert_eq!(
        written,
        vec![out.join("escapees.png"), out.join("top-view.png")]
    );
    assert_eq!(png_size(&written[0]), escapees::SIZE);
    assert_eq!(png_size(&written[1]), top_view::figure_size(300, 50, 4));
    if let Some(keep) = std::env::var_os("CLOGSIM_PLOT_TEST_KEEP") {
        for p in &written {
            std::fs::copy(p, Path::new(&keep).join(p.file_name().unwrap())).unwrap();
        }
    }

    // The directory works as RESULTS too; fewer meshes than moments gives one panel per mesh.
    let written = plot_results(dir.path(), dir.path(), 10).expect("plot the directory");
    assert_eq!(written[1], dir.path().join("top-view.png"));
    assert_eq!(png_size(&written[1]), top_view::figure_size(300, 50, 4));
    let written = plot_results(dir.path(), dir.path(), 2).expect("two moments");
    assert_eq!(png_size(&written[1]), top_view::figure_size(300, 50, 2));
}

#[test]
fn later_meshes_hold_fewer_capsules() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_results(
        dir.path(),
        &Contents {
            clogging: true,
            last_ids: vec![1, 2],
        },
    );
    let results = Results::open(&path).expect("open");
    let (count, n) = results.capsule_layout("test").expect("layout");
    assert_eq!(count, COUNT);
    let names = results.mesh_names().expect("names");
    assert_eq!(
        names,
        ["0000000000", "0000001000", "0000002000", "0000003000"]
    );
    let first = results.mesh(&names[0], count, n).expect("first mesh");
    assert_eq!(first.ids, [0, 1, 2]); // no capsule_ids attribute: all of them
    let last = results.mesh(&names[3], count, n).expect("last mesh");
    assert_eq!((last.step, last.time), (3000, 3000.0));
    assert_eq!(last.ids, [1, 2]);
    assert_eq!(last.nodes.len(), 2 * n);
    let firsts: Vec<(u32, f64)> = last
        .capsules()
        .map(|(id, nodes)| (id, nodes[0][2]))
        .collect();
    assert_eq!(firsts.len(), 2);
    assert_eq!(firsts[0].0, 1);

    // The clogging series is trimmed to the rows every dataset holds (present is a row longer).
    let c = results.clogging("test").expect("clogging");
    assert_eq!(c.present.len(), 31);
    assert_eq!(c.escapees.last(), Some(&2));
    let outcome = results.clog_outcome().expect("outcome");
    assert_eq!(outcome.state.as_deref(), Some("clogged"));
    assert_eq!(outcome.decided_step, Some(2800.0));
    assert_eq!(outcome.t_evac, None);
}

#[test]
fn capsule_ids_that_do_not_match_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_results(
        dir.path(),
        &Contents {
            clogging: true,
            last_ids: vec![1, 7],
        },
    );
    let e = plot_results(&path, dir.path(), 4).expect_err("id 7 of 3 capsules");
    let msg = e.to_string();
    assert!(matches!(e, PlotError::Invalid { .. }), "{msg}");
    assert!(msg.contains("results.h5"), "{msg}");
    assert!(msg.contains("/capsules/mesh/0000003000"), "{msg}");
    assert!(msg.contains("capsule_ids"), "{msg}");
}

#[test]
fn file_without_clogging_skips_n_of_t_with_a_note() {
    let dir = tempfile::tempdir().unwrap();
    let path = write_results(
        dir.path(),
        &Contents {
            clogging: false,
            last_ids: vec![2],
        },
    );
    let written = plot_results(&path, dir.path(), 3).expect("top view only");
    assert_eq!(written, vec![dir.path().join("top-view.png")]);
    assert_eq!(png_size(&written[0]), top_view::figure_size(300, 50, 3));

    let results = Results::open(&path).expect("open");
    let e = escapees::plot_escapees(&results, &dir.path().join("escapees.png"))
        .expect_err("no /clogging");
    assert!(e.is_no_data());
    let msg = e.to_string();
    assert!(msg.contains("results.h5: no /clogging"), "{msg}");
    assert!(msg.contains("nothing to plot for N(t)"), "{msg}");
    assert!(!dir.path().join("escapees.png").exists());
}

#[test]
fn pure_fluid_file_has_nothing_to_plot() {
    let dir = tempfile::tempdir().unwrap();
    let path = ResultsFile::create(dir.path(), PURE_FLUID, &[])
        .expect("create")
        .path()
        .to_path_buf();
    let e = plot_results(&path, dir.path(), 4).expect_err("nothing to plot");
    assert!(e.is_no_data());
    let msg = e.to_string();
    assert!(msg.contains("nothing to plot"), "{msg}");
    assert!(msg.contains("no /clogging"), "{msg}");
    assert!(msg.contains("no [capsules] in the scene"), "{msg}");
}

#[test]
fn missing_and_foreign_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let e = plot_results(dir.path(), dir.path(), 4).expect_err("empty directory");
    assert!(matches!(e, PlotError::NotFound { .. }));
    assert!(e.to_string().contains("results.h5"), "{e}");

    let bogus = dir.path().join("results.h5");
    std::fs::write(&bogus, "not HDF5").unwrap();
    let e = plot_results(&bogus, dir.path(), 4).expect_err("not HDF5");
    assert!(matches!(e, PlotError::Open { .. }), "{e}");
}
