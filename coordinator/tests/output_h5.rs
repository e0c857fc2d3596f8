//! Integration tests of the results-file writer: results.h5 layout and values read back with the
//! hdf5 crate (and h5py where available), the XDMF sidecar, and crash safety.

mod common;

use std::path::Path;
use std::process::Stdio;

use common::{one_test_at_a_time, python_check};
use coordinator::output::*;
use coordinator::run::peer::command_without_inherited_descriptors;
use hdf5::types::VarLenUnicode;

/// Lattice of the tests: nx = 3, ny = 2, nz = 4 (all different, so an axis mix-up shows).
const DIMS: [usize; 3] = [3, 2, 4];
/// Steps of the two field snapshots.
const SNAPSHOTS: [u64; 2] = [100, 2500];
const SCENE: &str = "# effective scene\n[fluid]\ntau = 0.8\nname = \"capsule ✓\"\n";

/// The known value of component `c` (0..3 velocity, 3 density) at node (x, y, z) of snapshot `step`:
/// distinct for every node, component and snapshot.
fn value(step: u64, x: usize, y: usize, z: usize, c: usize) -> f64 {
    step as f64 * 10_000.0 + (z * 1000 + y * 100 + x * 10 + c) as f64 + 0.5
}

/// Interleaved (ux, uy, uz, rho) per node, node index (z*ny + y)*nx + x.
fn interleaved(step: u64) -> Vec<f64> {
    let [nx, ny, nz] = DIMS;
    let mut v = vec![0.0; 4 * nx * ny * nz];
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let node = (z * ny + y) * nx + x;
                for c in 0..4 {
                    v[4 * node + c] = value(step, x, y, z, c);
                }
            }
        }
    }
    v
}

fn record(i: u64) -> StatusRecord {
    StatusRecord {
        step: i * 50,
        mass: 24.0 + i as f64 * 1e-3,
        max_speed: 0.01 * i as f64,
        flow_rate: -0.5 + i as f64,
        wall_seconds: 0.25 * i as f64,
    }
}

/// Writes the test file into `dir`: 5 status records, two snapshots, run_state set twice.
fn write_test_file(dir: &Path) -> std::path::PathBuf {
    let extra = [
        ("run_id", "run-42".to_string()),
        ("host", "testhost".to_string()),
    ];
    let mut results = ResultsFile::create(dir, SCENE, &extra).expect("create");
    assert_eq!(results.path(), dir.join("results.h5"));
    results
        .set_attribute("run_state", "running")
        .expect("set run_state");
    for i in 0..5 {
        results.append_status(&record(i)).expect("append");
        if i == 1 {
            results
                .write_fields(SNAPSHOTS[0], DIMS, &interleaved(SNAPSHOTS[0]))
                .expect("fields 0");
        }
    }
    results
        .write_fields(SNAPSHOTS[1], DIMS, &interleaved(SNAPSHOTS[1]))
        .expect("fields 1");
    assert_eq!(results.records(), 5);
    results
        .set_attribute("run_state", "completed")
        .expect("overwrite run_state");
    results.path().to_path_buf()
}

fn str_attr(loc: &hdf5::Location, name: &str) -> String {
    let v: VarLenUnicode = loc.attr(name).expect(name).read_scalar().expect(name);
    v.as_str().to_owned()
}

#[test]
fn timeseries_fields_attributes_and_sidecar_read_back() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    let path = write_test_file(dir.path());

    let expected: Vec<StatusRecord> = (0..5).map(record).collect();
    assert_eq!(read_timeseries(&path).expect("read_timeseries"), expected);

    let file = hdf5::File::open(&path).expect("open");
    // Time series, element by element, with the stored types.
    let steps = file.dataset("timeseries/step").unwrap();
    assert_eq!(
        steps.dtype().unwrap().to_descriptor().unwrap(),
        hdf5::types::TypeDescriptor::Unsigned(hdf5::types::IntSize::U8)
    );
    assert!(steps.is_chunked() && steps.is_resizable());
    assert_eq!(steps.read_raw::<u64>().unwrap(), vec![0, 50, 100, 150, 200]);
    let mass = file
        .dataset("timeseries/mass")
        .unwrap()
        .read_raw::<f64>()
        .unwrap();
    assert_eq!(mass, expected.iter().map(|r| r.mass).collect::<Vec<_>>());
    let flow = file
        .dataset("timeseries/flow_rate")
        .unwrap()
        .read_raw::<f64>()
        .unwrap();
    assert_eq!(flow, vec![-0.5, 0.5, 1.5, 2.5, 3.5]);

    // Root attributes.
    assert_eq!(str_attr(&file, "scene"), SCENE);
    assert_eq!(
        str_attr(&file, "clogsim_version"),
        env!("CARGO_PKG_VERSION")
    );
    assert_eq!(str_attr(&file, "source_commit"), coordinator::SOURCE_COMMIT);
    assert_eq!(
        str_attr(&file, "protocol_version"),
        protocol::messages::PROTOCOL_VERSION.to_string()
    );
    assert_eq!(str_attr(&file, "run_id"), "run-42");
    assert_eq!(str_attr(&file, "host"), "testhost");
    assert_eq!(str_attr(&file, "run_state"), "completed");

    // Field snapshots: shapes, and velocity[z][y][x][c] / density[z][y][x] against the input.
    let [nx, ny, nz] = DIMS;
    for step in SNAPSHOTS {
        let group = file
            .group(&format!("fields/step_{step:010}"))
            .expect("snapshot group");
        let stored_step: u64 = group.attr("step").unwrap().read_scalar().unwrap();
        assert_eq!(stored_step, step);
        let velocity = group.dataset("velocity").unwrap();
        let density = group.dataset("density").unwrap();
        assert_eq!(velocity.shape(), vec![nz, ny, nx, 3]);
        assert_eq!(density.shape(), vec![nz, ny, nx]);
        let velocity = velocity.read_dyn::<f64>().unwrap();
        let density = density.read_dyn::<f64>().unwrap();
        let input = interleaved(step);
        for z in 0..nz {
            for y in 0..ny {
                for x in 0..nx {
                    let node = (z * ny + y) * nx + x;
                    for c in 0..3 {
                        let got = velocity[&[z, y, x, c][..]];
                        assert_eq!(got, input[4 * node + c], "velocity[{z}][{y}][{x}][{c}]");
                        assert_eq!(got, value(step, x, y, z, c));
                    }
                    assert_eq!(
                        density[&[z, y, x][..]],
                        input[4 * node + 3],
                        "density[{z}][{y}][{x}]"
                    );
                }
            }
        }
    }

    // XDMF sidecar.
    let xmf = std::fs::read_to_string(dir.path().join("results.xmf")).expect("results.xmf");
    for step in SNAPSHOTS {
        assert!(
            xmf.contains(&format!("results.h5:/fields/step_{step:010}/velocity")),
            "{xmf}"
        );
        assert!(
            xmf.contains(&format!("results.h5:/fields/step_{step:010}/density")),
            "{xmf}"
        );
        assert!(xmf.contains(&format!("<Time Value=\"{step}\"/>")), "{xmf}");
    }
    assert!(xmf.contains(r#"GridType="Collection" CollectionType="Temporal""#));
    assert!(
        xmf.contains(r#"TopologyType="3DCoRectMesh" Dimensions="4 2 3""#),
        "{xmf}"
    );
    assert!(xmf.contains(r#"Dimensions="4 2 3 3""#), "{xmf}");
    assert_eq!(xmf.matches("<Grid Name=\"step_").count(), 2);
    // No temporary sidecar left behind.
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn bad_field_input_is_an_error_not_a_panic() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    let mut results = ResultsFile::create(dir.path(), SCENE, &[]).expect("create");
    let good = interleaved(1);

    let short = results.write_fields(1, DIMS, &good[..good.len() - 1]);
    assert!(
        matches!(short, Err(OutputError::Invalid { .. })),
        "{short:?}"
    );
    let msg = short.unwrap_err().to_string();
    assert!(
        msg.contains("results.h5"),
        "error should name the file: {msg}"
    );
    assert!(results.write_fields(1, [3, 2, 0], &[]).is_err());
    assert!(results.write_fields(1, [3, 2, 5], &good).is_err());
    assert!(
        !dir.path().join("results.xmf").exists(),
        "no sidecar for failed snapshots"
    );

    results.write_fields(1, DIMS, &good).expect("good snapshot");
    assert!(
        results.write_fields(1, DIMS, &good).is_err(),
        "same step twice"
    );
    let other = [2, 3, 4];
    assert!(
        results.write_fields(2, other, &vec![0.0; 4 * 24]).is_err(),
        "dims changed"
    );
    drop(results);

    let file = hdf5::File::open(dir.path().join("results.h5")).unwrap();
    assert_eq!(
        file.group("fields").unwrap().member_names().unwrap(),
        vec!["step_0000000001"]
    );
}

/// Child half of `killed_writer_leaves_readable_file`: writes, then aborts without closing.
#[test]
fn killed_writer_leaves_readable_file() {
    let _guard = one_test_at_a_time();
    if let Some(dir) = std::env::var_os("CLOGSIM_OUTPUT_H5_CHILD_DIR") {
        let mut results = ResultsFile::create(Path::new(&dir), SCENE, &[]).expect("create");
        for i in 0..3 {
            results.append_status(&record(i)).expect("append");
        }
        results
            .write_fields(7, DIMS, &interleaved(7))
            .expect("fields");
        results.set_attribute("run_state", "running").expect("attr");
        std::process::abort();
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let status = command_without_inherited_descriptors(std::env::current_exe().unwrap())
        .args([
            "killed_writer_leaves_readable_file",
            "--exact",
            "--test-threads=1",
        ])
        .env("CLOGSIM_OUTPUT_H5_CHILD_DIR", dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .expect("spawn child");
    assert!(!status.success(), "child should have aborted");

    let path = dir.path().join("results.h5");
    let expected: Vec<StatusRecord> = (0..3).map(record).collect();
    assert_eq!(
        read_timeseries(&path).expect("readable after kill"),
        expected
    );
    let file = hdf5::File::open(&path).unwrap();
    assert_eq!(str_attr(&file, "run_state"), "running");
    let density = file
        .dataset("fields/step_0000000007/density")
        .unwrap()
        .read_raw::<f64>()
        .unwrap();
    assert_eq!(density[0], value(7, 0, 0, 0, 3));
    assert!(dir.path().join("results.xmf").exists());
}

/// Reads the file with h5py (a different HDF5 build), checks layout and values, and checks that
/// every HDF reference in the XDMF sidecar resolves to a dataset of the stated dimensions.
const H5PY_CHECK: &str = r#"
import sys, os
import xml.etree.ElementTree as ET
import h5py, numpy as np
d = sys.argv[1]
nx, ny, nz = 3, 2, 4
with h5py.File(os.path.join(d, "results.h5"), "r") as f:
    assert f.attrs["scene"] == sys.argv[2], repr(f.attrs["scene"])
    assert f.attrs["run_state"] == "completed"
    assert list(f["timeseries/step"][:]) == [0, 50, 100, 150, 200]
    assert f["timeseries/step"].dtype == np.uint64
    assert f["timeseries/mass"].maxshape == (None,)
    for step in (100, 2500):
        g = f["fields/step_%010d" % step]
        assert g.attrs["step"] == step
        v, rho = g["velocity"][...], g["density"][...]
        assert v.shape == (nz, ny, nx, 3) and v.dtype == np.float64, v.shape
        assert rho.shape == (nz, ny, nx), rho.shape
        z, y, x = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
        base = step * 10000.0 + z * 1000 + y * 100 + x * 10 + 0.5
        for c in range(3):
            assert np.array_equal(v[..., c], base + c), c
        assert np.array_equal(rho, base + 3)
    root = ET.parse(os.path.join(d, "results.xmf")).getroot()
    coll = root.find("Domain/Grid")
    assert coll.get("GridType") == "Collection" and coll.get("CollectionType") == "Temporal"
    grids = coll.findall("Grid")
    assert [g.find("Time").get("Value") for g in grids] == ["100", "2500"]
    for g in grids:
        assert g.find("Topology").get("Dimensions") == "4 2 3"
        for item in g.findall("Attribute/DataItem"):
            name, ds = item.text.strip().split(":")
            assert name == "results.h5"
            assert " ".join(map(str, f[ds].shape)) == item.get("Dimensions"), ds
print("h5py check ok")
"#;

#[test]
fn h5py_reads_the_file() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    write_test_file(dir.path());
    python_check(
        "h5py_reads_the_file",
        "h5py, numpy",
        H5PY_CHECK,
        &[dir.path().as_os_str(), SCENE.as_ref()],
    );
}

/// Reads results.xmf with VTK's XDMF reader (`vtkXdmfReader`, the reader behind ParaView's
/// "Xdmf Reader"): the temporal collection gives the two snapshot steps as times, each snapshot is
/// an image of 3×2×4 nodes at the lattice positions (origin 0, spacing 1 Δx, x fastest), and
/// the velocity and density of the point at (x, y, z) are the values written for that node — an
/// axis mix-up between the HDF5 (z, y, x) layout and VTK's points would fail here.
const VTK_FIELD_CHECK: &str = r#"
import sys, os
from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP
from vtkmodules.util.numpy_support import vtk_to_numpy
d = sys.argv[1]
nx, ny, nz = 3, 2, 4
r = vtkXdmfReader()
r.SetFileName(os.path.join(d, "results.xmf"))
r.UpdateInformation()
times = r.GetOutputInformation(0).Get(SDDP.TIME_STEPS())
assert times is not None and list(times) == [100.0, 2500.0], times
for step in (100, 2500):
    r.UpdateTimeStep(float(step))
    o = r.GetOutputDataObject(0)
    assert o.IsA("vtkImageData"), o.GetClassName()
    assert o.GetDimensions() == (nx, ny, nz), o.GetDimensions()
    assert o.GetOrigin() == (0.0, 0.0, 0.0) and o.GetSpacing() == (1.0, 1.0, 1.0)
    v = vtk_to_numpy(o.GetPointData().GetArray("velocity"))
    rho = vtk_to_numpy(o.GetPointData().GetArray("density"))
    assert v.shape == (nx * ny * nz, 3) and rho.shape == (nx * ny * nz,), (v.shape, rho.shape)
    for pid in range(nx * ny * nz):
        x, y, z = o.GetPoint(pid)
        base = step * 10000.0 + z * 1000 + y * 100 + x * 10 + 0.5
        assert list(v[pid]) == [base, base + 1, base + 2], (step, pid, v[pid], base)
        assert rho[pid] == base + 3, (step, pid, rho[pid], base)
print("vtk field check ok")
"#;

#[test]
fn vtk_xdmf_reader_reads_the_fields() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    write_test_file(dir.path());
    python_check(
        "vtk_xdmf_reader_reads_the_fields",
        "vtkmodules.vtkIOXdmf2, numpy",
        VTK_FIELD_CHECK,
        &[dir.path().as_os_str()],
    );
}

/// `ResultsFile::reopen` (resume from a checkpoint) forgets a `first_overlap_step` of a step after
/// the checkpoint — that part is computed again — and keeps one at or before it.
#[test]
fn reopen_forgets_an_overlap_after_the_checkpoint() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    write_test_file(dir.path());
    let overlap = |dir: &Path| -> Option<String> {
        let file = hdf5::File::open(dir.join("results.h5")).expect("open");
        let names = file.attr_names().expect("attribute names");
        names
            .iter()
            .any(|n| n == "first_overlap_step")
            .then(|| str_attr(&file, "first_overlap_step"))
    };
    for (set, keep_until, kept) in [(150, 200, true), (200, 200, true), (250, 200, false)] {
        let mut results = ResultsFile::reopen(dir.path(), 1_000).expect("reopen");
        results
            .set_attribute("first_overlap_step", &set.to_string())
            .expect("set");
        drop(results);
        let results = ResultsFile::reopen(dir.path(), keep_until).expect("reopen");
        drop(results);
        assert_eq!(
            overlap(dir.path()),
            kept.then(|| set.to_string()),
            "overlap at {set}, resumed from {keep_until}"
        );
    }
}

/// `SOURCE_COMMIT` is the commit of this work tree when it is a git checkout, with "-dirty" when
/// a tracked source file of the binaries differs from it (the test is built after the build
/// script last ran, which reruns whenever HEAD moves or a source file changes), else "unknown".
#[test]
fn source_commit_is_the_checkout_s_head() {
    let _guard = one_test_at_a_time(); // it starts git
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_owned())
    };
    match git(&["rev-parse", "HEAD"]) {
        Some(head) => {
            let changes = git(&[
                "status",
                "--porcelain",
                "--untracked-files=no",
                "--",
                ":/fluid-proc",
                ":/membrane-proc",
                ":/protocol",
                ":/coordinator",
                ":/Cargo.toml",
                ":/Cargo.lock",
            ])
            .expect("git status");
            let expected = if changes.is_empty() {
                head
            } else {
                format!("{head}-dirty")
            };
            assert_eq!(coordinator::SOURCE_COMMIT, expected);
        }
        None => assert_eq!(coordinator::SOURCE_COMMIT, "unknown"),
    }
}

/// A results file locked for a moment by another process (`flock`, as HDF5 locks it) is opened
/// once the lock goes; one locked for longer than the two seconds of patience is an error that
/// says so. Skipped where util-linux's `flock` is missing.
#[test]
fn a_lock_held_for_a_moment_is_waited_out() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    let path = write_test_file(dir.path());
    let hold = |seconds: &str| {
        let child = command_without_inherited_descriptors("flock")
            .arg("--exclusive")
            .arg(&path)
            .args(["sleep", seconds])
            .spawn();
        // Give flock time to take the lock.
        std::thread::sleep(std::time::Duration::from_millis(150));
        child
    };
    let Ok(mut short) = hold("0.5") else {
        println!("skipping: flock not found");
        return;
    };
    let started = std::time::Instant::now();
    let file = open_for_reading(&path).expect("opened once the lock went");
    assert!(
        started.elapsed() > std::time::Duration::from_millis(200),
        "the lock was held"
    );
    drop(file);
    short.wait().expect("flock");

    let mut long = hold("3").expect("flock");
    let err = open_for_reading(&path).expect_err("locked past the patience");
    assert!(err.to_string().contains("unable to lock file"), "{err}");
    long.wait().expect("flock");
}
