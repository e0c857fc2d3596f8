//! `clogsim diagram`: synthetic results files of paper-channel runs (written with `ResultsFile`
//! plus raw HDF5 for `/clogging`) whose T_evac follow the paper's power laws exactly; the
//! diagram must recover the exponents 0.827 and −0.108, write its CSV row per run and its PNGs at
//! their sizes, skip the T_evac figure with a note when nothing evacuated, and name the file of
//! every input it cannot use. Python's csv module reads diagram.csv back.

mod common;

use std::path::{Path, PathBuf};

use common::{one_test_at_a_time, python_check};
use coordinator::diagram::point::RunState;
use coordinator::diagram::table::CSV_HEADER;
use coordinator::diagram::{DiagramError, draw_diagram, escapees_plot, evac_plot, state_plot};
use coordinator::output::ResultsFile;

/// The paper's scene (38 capsules in 300 × 50 × 15) at `d_over_d` and `ca`.
fn scene(name: &str, d_over_d: f64, ca: f64) -> String {
    format!(
        r#"
name = "{name}"

[geometry]
length = 300
width = 50
height = 15

[geometry.constriction]
start = 100
length = 50
width_ratio = {d_over_d}

[fluid]
tau = 1.0
body_force = [0.0, 0.0, 2.22e-6]

[capsules]
count = 38
radius = 4.0
mesh_level = 3
capillary_number = {ca}
repulsion_strength = 1e-4

[capsules.placement]
region_z = [0.0, 100.0]
seed = 1

[run]
steps = 5000000
status_interval = 1000
"#
    )
}

/// A synthetic run: its knobs and how it ended.
struct Synthetic {
    name: &'static str,
    d_over_d: f64,
    ca: f64,
    state: &'static str,
    /// The step the state was decided (T_evac for an evacuated run).
    decided: f64,
    /// Escapees at the end.
    escaped: u64,
}

/// Writes `root/<name>/results.h5` for `run`: N(t) rises by one per `decided/escaped` steps to
/// `escaped`, recorded every 1000 steps up to `decided`.
fn write_run(root: &Path, run: &Synthetic) -> PathBuf {
    let dir = root.join(run.name);
    std::fs::create_dir_all(&dir).expect("run dir");
    let mut results = ResultsFile::create(
        &dir,
        &scene(run.name, run.d_over_d, run.ca),
        &[("run_state", "completed".into())],
    )
    .expect("create results.h5");
    let t_evac = if run.state == "evacuated" {
        format!("{}", run.decided)
    } else {
        "nan".to_owned()
    };
    for (name, value) in [
        ("clog_state", run.state.to_owned()),
        ("clog_reason", format!("synthetic: {}", run.state)),
        ("clog_decided_step", format!("{}", run.decided)),
        ("t_evac", t_evac),
    ] {
        results.set_attribute(name, &value).expect("attribute");
    }
    let path = results.path().to_path_buf();
    drop(results);
    let file = hdf5::File::open_rw(&path).expect("reopen");
    let g = file.create_group("clogging").expect("/clogging");
    let last = run.decided as u64;
    let steps: Vec<u64> = (0..=last / 1000).map(|i| 1000 * i).collect();
    let per = run.decided / run.escaped.max(1) as f64;
    let escapees: Vec<u64> = steps
        .iter()
        .map(|&s| ((s as f64 / per).floor() as u64).min(run.escaped))
        .collect();
    let present: Vec<u64> = escapees.iter().map(|&n| 38 - n).collect();
    let time: Vec<f64> = steps.iter().map(|&s| s as f64).collect();
    for (name, data) in [
        ("step", &steps),
        ("escapees", &escapees),
        ("present", &present),
    ] {
        g.new_dataset_builder()
            .with_data(data)
            .create(name)
            .expect(name);
    }
    g.new_dataset_builder()
        .with_data(&time)
        .create("time")
        .expect("time");
    path
}

/// (width, height) of the PNG at `path`, from its IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{}", path.display());
    let be = |i: usize| u32::from_be_bytes([bytes[i], bytes[i + 1], bytes[i + 2], bytes[i + 3]]);
    (be(16), be(20))
}

/// T_evac of the paper's law through (D/d = 3.25, Ca = 0.1, 10⁶ steps).
fn paper_t_evac(d_over_d: f64, ca: f64) -> f64 {
    (1e6 * (3.25 / d_over_d).powf(0.827) * (ca / 0.1).powf(-0.108)).round()
}

#[test]
fn recovers_the_paper_exponents_and_writes_every_file() {
    let _serial = one_test_at_a_time();
    let root = tempfile::tempdir().expect("tempdir");
    let runs = [
        Synthetic {
            name: "d3.25-ca0.1",
            d_over_d: 3.25,
            ca: 0.1,
            state: "evacuated",
            decided: paper_t_evac(3.25, 0.1),
            escaped: 38,
        },
        Synthetic {
            name: "d2.25-ca0.1",
            d_over_d: 2.25,
            ca: 0.1,
            state: "evacuated",
            decided: paper_t_evac(2.25, 0.1),
            escaped: 38,
        },
        Synthetic {
            name: "d2.25-ca0.01",
            d_over_d: 2.25,
            ca: 0.01,
            state: "evacuated",
            decided: paper_t_evac(2.25, 0.01),
            escaped: 38,
        },
        Synthetic {
            name: "d1.25-ca0.001",
            d_over_d: 1.25,
            ca: 0.001,
            state: "clogged",
            decided: 2.0e6,
            escaped: 5,
        },
    ];
    // Files and directories both work as inputs.
    let inputs: Vec<PathBuf> = runs
        .iter()
        .enumerate()
        .map(|(i, r)| {
            let file = write_run(root.path(), r);
            if i % 2 == 0 {
                file
            } else {
                file.parent().expect("dir").to_path_buf()
            }
        })
        .collect();
    let out = root.path().join("diagram");
    let diagram = draw_diagram(&inputs, &out).expect("diagram");

    assert_eq!(diagram.runs.len(), 4);
    assert_eq!(diagram.runs[3].state, RunState::Clogged);
    assert_eq!(diagram.runs[3].escaped, 5);
    assert!((diagram.runs[1].width_ratio - 2.25).abs() < 1e-12);
    // κ_s = ρνrγ̇/Ca with γ̇ = 4·u_max/W (SPEC.md §1): 2.22·10⁻³ at Ca = 0.1.
    assert!((diagram.runs[0].shear_modulus / 2.22e-3 - 1.0).abs() < 1e-3);

    // Against D/d at Ca = 0.1: the two Ca = 0.1 runs, α = 0.827 (rounding of T_evac aside).
    let at_ca01: Vec<_> = diagram
        .by_width
        .iter()
        .filter(|s| s.fixed.starts_with("Ca = 0.1,"))
        .collect();
    assert_eq!(at_ca01.len(), 1);
    assert_eq!(at_ca01[0].points.len(), 2);
    let alpha = at_ca01[0].exponent().expect("fit against D/d");
    assert!((alpha - 0.827).abs() < 1e-5, "α = {alpha}");
    // Against Ca at D/d = 2.25: β = −0.108.
    let at_d225: Vec<_> = diagram
        .by_capillary
        .iter()
        .filter(|s| s.fixed.starts_with("D/d = 2.25,"))
        .collect();
    assert_eq!(at_d225.len(), 1);
    let beta = at_d225[0].exponent().expect("fit against Ca");
    assert!((beta + 0.108).abs() < 1e-5, "β = {beta}");
    // The clogged run is in no series.
    assert!(
        diagram
            .by_width
            .iter()
            .chain(&diagram.by_capillary)
            .all(|s| s.points.iter().all(|p| p.2 != "d1.25-ca0.001"))
    );

    let text = diagram.summary();
    assert!(text.contains("T_evac ∝ (d/D)^0.827 over 2 runs"), "{text}");
    assert!(text.contains("T_evac ∝ Ca^-0.108 over 2 runs"), "{text}");
    assert!(text.contains("clogged"), "{text}");

    let names: Vec<String> = diagram
        .written
        .iter()
        .map(|p| p.file_name().expect("name").to_string_lossy().into_owned())
        .collect();
    assert_eq!(
        names,
        [
            "diagram.csv",
            state_plot::FILE_NAME,
            escapees_plot::FILE_NAME,
            evac_plot::FILE_NAME
        ]
    );
    assert_eq!(png_size(&out.join(state_plot::FILE_NAME)), state_plot::SIZE);
    assert_eq!(
        png_size(&out.join(escapees_plot::FILE_NAME)),
        escapees_plot::SIZE
    );
    assert_eq!(png_size(&out.join(evac_plot::FILE_NAME)), evac_plot::SIZE);
    let csv = std::fs::read_to_string(out.join("diagram.csv")).expect("csv");
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines.len(), 5, "{csv}");
    assert_eq!(lines[0], CSV_HEADER);
    assert!(
        lines[4].starts_with("d1.25-ca0.001,1.25,0.001,"),
        "{}",
        lines[4]
    );
    assert!(
        lines[4].contains(",clogged,clogged,2000000,,5,2000000,"),
        "{}",
        lines[4]
    );
    // A reader we did not write: Python's csv module, by column name.
    python_check(
        "diagram.csv with Python's csv module",
        "csv",
        r#"
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1], newline="")))
assert len(rows) == 4, rows
assert [r["scene"] for r in rows] == ["d3.25-ca0.1", "d2.25-ca0.1", "d2.25-ca0.01", "d1.25-ca0.001"], rows
assert [float(r["width_ratio"]) for r in rows] == [3.25, 2.25, 2.25, 1.25]
assert [float(r["capillary_number"]) for r in rows] == [0.1, 0.1, 0.01, 0.001]
assert [r["state"] for r in rows] == ["evacuated"] * 3 + ["clogged"]
assert float(rows[0]["t_evac"]) == 1e6 and rows[3]["t_evac"] == "", rows
assert int(rows[3]["escaped"]) == 5 and int(rows[3]["capsules"]) == 38
assert all(r["results"].endswith("results.h5") for r in rows)
"#,
        &[out.join("diagram.csv").as_os_str()],
    );
    if let Some(keep) = std::env::var_os("CLOGSIM_DIAGRAM_TEST_KEEP") {
        for p in &diagram.written {
            std::fs::copy(p, Path::new(&keep).join(p.file_name().expect("name"))).expect("keep");
        }
    }
}

#[test]
fn without_an_evacuated_run_the_t_evac_figure_is_skipped_with_a_note() {
    let _serial = one_test_at_a_time();
    let root = tempfile::tempdir().expect("tempdir");
    let file = write_run(
        root.path(),
        &Synthetic {
            name: "clog",
            d_over_d: 1.0,
            ca: 0.001,
            state: "clogged",
            decided: 50_000.0,
            escaped: 0,
        },
    );
    let diagram = draw_diagram(&[file], &root.path().join("out")).expect("diagram");
    assert_eq!(diagram.written.len(), 3);
    assert!(diagram.by_width.is_empty() && diagram.by_capillary.is_empty());
    assert_eq!(diagram.notes.len(), 1);
    assert!(
        diagram.notes[0].contains("no run evacuated"),
        "{:?}",
        diagram.notes
    );
    assert!(!root.path().join("out").join(evac_plot::FILE_NAME).exists());
}

#[test]
fn inputs_it_cannot_use_are_named() {
    let _serial = one_test_at_a_time();
    let root = tempfile::tempdir().expect("tempdir");
    let out = root.path().join("out");
    assert!(matches!(
        draw_diagram(&[], &out),
        Err(DiagramError::NoInputs)
    ));

    let missing = root.path().join("nowhere");
    let msg = draw_diagram(&[missing], &out)
        .expect_err("missing")
        .to_string();
    assert!(msg.contains("nowhere: no such results file"), "{msg}");

    // A pure-fluid run has no D/d: not a point of the diagram.
    let duct_dir = root.path().join("duct");
    std::fs::create_dir_all(&duct_dir).expect("dir");
    let duct = ResultsFile::create(
        &duct_dir,
        "name = \"duct\"\n[geometry]\nlength = 4\nwidth = 50\nheight = 15\n[fluid]\ntau = 1.0\n\
         body_force = [0.0, 0.0, 2.22e-6]\n[run]\nsteps = 100\n",
        &[("run_state", "completed".into())],
    )
    .expect("duct results");
    let duct_path = duct.path().to_path_buf();
    drop(duct);
    let good = write_run(
        root.path(),
        &Synthetic {
            name: "good",
            d_over_d: 3.25,
            ca: 0.1,
            state: "evacuated",
            decided: 1e6,
            escaped: 38,
        },
    );
    let err = draw_diagram(&[good, duct_path.clone()], &out).expect_err("pure fluid");
    let msg = err.to_string();
    assert!(matches!(err, DiagramError::NotAPoint { .. }), "{msg}");
    assert!(
        msg.contains(&duct_path.display().to_string()) && msg.contains("[capsules]"),
        "{msg}"
    );
    // Nothing was written for a diagram that could not be read whole.
    assert!(!out.exists());
}
