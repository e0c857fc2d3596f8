//! Capsule output in results.h5 and capsules.xmf: two capsules, three steps, written with
//! `CapsuleOutput` and read back with the hdf5 crate (shapes, types, values), with
//! `read_capsule_series`, with h5py where available (plus the XDMF references checked against
//! the datasets with Python's xml module), after a crash, and with bad input refused.

mod common;

use std::path::Path;
use std::process::Stdio;

use common::{one_test_at_a_time, python_check};
use coordinator::output::*;
use coordinator::run::peer::command_without_inherited_descriptors;
use membrane_proc::icosphere::icosphere;
use membrane_proc::observables::{CapsuleObservables, capsule_observables};

/// Capsules, steps and times of the test (time ≠ step, so a mix-up shows).
const COUNT: usize = 2;
const STEPS: [u64; 3] = [0, 50, 100];
const TIMES: [f64; 3] = [0.0, 25.0, 50.0];
const RADIUS: f64 = 3.0;

/// The level-1 icosphere (42 nodes, 80 triangles).
fn mesh() -> membrane_proc::Mesh {
    icosphere(1, RADIUS).unwrap()
}

/// Node positions of both capsules at row `row`: capsule k stretched along x by 1 + 0.1·row·(k+1)
/// (volume-preserving) and centred at (10 + 20k + row, 5, 7 − k).
fn positions(row: usize) -> Vec<[f64; 3]> {
    let m = mesh();
    let mut out = Vec::new();
    for k in 0..COUNT {
        let s = 1.0 + 0.1 * row as f64 * (k + 1) as f64;
        let c = [10.0 + 20.0 * k as f64 + row as f64, 5.0, 7.0 - k as f64];
        for p in &m.nodes {
            out.push([c[0] + s * p.x, c[1] + p.y / s.sqrt(), c[2] + p.z / s.sqrt()]);
        }
    }
    out
}

/// Observables of both capsules at row `row` (flow x, gradient y); capsule 1 absent in the last
/// row.
fn observables(row: usize) -> Vec<CapsuleObservables> {
    let m = mesh();
    let n = m.nodes.len();
    let x = positions(row);
    (0..COUNT)
        .map(|k| {
            if row == 2 && k == 1 {
                return CapsuleObservables::absent();
            }
            let u = vec![[0.01 * (k + 1) as f64, -0.002 * row as f64, 0.0]; n];
            capsule_observables(
                &x[k * n..(k + 1) * n],
                &u,
                &m.triangles,
                m.volume(),
                m.area(),
                0,
                1,
            )
            .unwrap()
        })
        .collect()
}

fn layout(m: &membrane_proc::Mesh) -> CapsuleLayout<'_> {
    CapsuleLayout {
        count: COUNT,
        nodes_per_capsule: m.nodes.len(),
        triangles: &m.triangles,
        reference_volume: m.volume(),
        reference_area: m.area(),
    }
}

/// Writes the test output into `dir`: three observable rows, meshes of the first and last step;
/// the `ResultsFile` is dropped after the second row (the capsule writer keeps the file open on
/// its own handle).
fn write_test_output(dir: &Path) {
    let m = mesh();
    let results = ResultsFile::create(dir, "[capsules]\n", &[]).expect("create results.h5");
    let mut out = results.capsule_output(&layout(&m)).expect("capsule output");
    let mut results = Some(results);
    for row in 0..3 {
        out.append_observables(STEPS[row], TIMES[row], &observables(row))
            .expect("append");
        if row != 1 {
            out.write_mesh(STEPS[row], TIMES[row], &positions(row))
                .expect("mesh");
        } else {
            drop(results.take());
        }
    }
    assert!(results.is_none());
    assert_eq!(out.records(), 3);
    assert_eq!(out.meshes(), &[(0, 0.0), (100, 50.0)]);
    assert_eq!(out.xmf_path(), dir.join("capsules.xmf"));
}

/// Reads one per-capsule vector out of a capsule's observables.
type VectorOf = fn(&CapsuleObservables) -> [f64; 3];
/// Reads one per-capsule scalar out of a capsule's observables.
type ScalarOf = fn(&CapsuleObservables) -> f64;

/// Bitwise comparison that treats NaN as equal to NaN.
fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
}

#[test]
fn two_capsules_three_steps_read_back() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    write_test_output(dir.path());
    let m = mesh();
    let (n, t) = (m.nodes.len(), m.triangles.len());
    let path = dir.path().join("results.h5");
    let file = hdf5::File::open(&path).expect("open");

    // Group attributes.
    let g = file.group("capsules").expect("/capsules");
    let attr_u64 = |name: &str| -> u64 { g.attr(name).unwrap().read_scalar().unwrap() };
    let attr_f64 = |name: &str| -> f64 { g.attr(name).unwrap().read_scalar().unwrap() };
    assert_eq!(attr_u64("count"), COUNT as u64);
    assert_eq!(attr_u64("nodes_per_capsule"), n as u64);
    assert_eq!(attr_u64("triangles_per_capsule"), t as u64);
    assert_eq!(attr_f64("reference_volume"), m.volume());
    assert_eq!(attr_f64("reference_area"), m.area());

    // Triangles: capsule k's offset by k·n; capsule ids.
    let tri = g.dataset("triangles").unwrap();
    assert_eq!(tri.shape(), vec![COUNT * t, 3]);
    assert_eq!(
        tri.dtype().unwrap().to_descriptor().unwrap(),
        hdf5::types::TypeDescriptor::Unsigned(hdf5::types::IntSize::U4)
    );
    let tri = tri.read_raw::<u32>().unwrap();
    for k in 0..COUNT {
        for (j, local) in m.triangles.iter().enumerate() {
            let stored = &tri[3 * (k * t + j)..3 * (k * t + j) + 3];
            let expected: Vec<u32> = local.iter().map(|&v| v + (k * n) as u32).collect();
            assert_eq!(stored, expected.as_slice(), "capsule {k} triangle {j}");
        }
    }
    let ids = g.dataset("capsule_id").unwrap().read_raw::<u32>().unwrap();
    assert_eq!(ids.len(), COUNT * n);
    assert!(ids.iter().enumerate().all(|(i, &id)| id as usize == i / n));

    // Meshes of steps 0 and 100 (not 50).
    assert_eq!(
        g.group("mesh").unwrap().member_names().unwrap(),
        vec!["0000000000", "0000000100"]
    );
    for (row, step) in [(0, 0u64), (2, 100)] {
        let ds = g.dataset(&format!("mesh/{step:010}")).unwrap();
        assert_eq!(ds.shape(), vec![COUNT * n, 3]);
        let s: u64 = ds.attr("step").unwrap().read_scalar().unwrap();
        let time: f64 = ds.attr("time").unwrap().read_scalar().unwrap();
        assert_eq!((s, time), (step, TIMES[row]));
        let stored = ds.read_raw::<f64>().unwrap();
        assert_eq!(stored, positions(row).as_flattened());
    }

    // Series: shapes, resizable, values.
    let series = g.group("series").unwrap();
    let step = series.dataset("step").unwrap();
    assert!(step.is_chunked() && step.is_resizable());
    assert_eq!(step.read_raw::<u64>().unwrap(), STEPS.to_vec());
    assert_eq!(
        series.dataset("time").unwrap().read_raw::<f64>().unwrap(),
        TIMES.to_vec()
    );
    let expected: Vec<Vec<CapsuleObservables>> = (0..3).map(observables).collect();
    let vectors: [(&str, VectorOf); 3] = [
        ("centroid", |o| o.centroid),
        ("velocity", |o| o.velocity),
        ("semi_axes", |o| o.semi_axes),
    ];
    for (name, get) in vectors {
        let ds = series.dataset(name).unwrap();
        assert_eq!(ds.shape(), vec![3, COUNT, 3], "{name}");
        assert!(ds.is_resizable(), "{name}");
        let v = ds.read_raw::<f64>().unwrap();
        for row in 0..3 {
            for k in 0..COUNT {
                for c in 0..3 {
                    let got = v[(row * COUNT + k) * 3 + c];
                    let want = get(&expected[row][k])[c];
                    assert!(same(got, want), "{name}[{row}][{k}][{c}] {got} vs {want}");
                }
            }
        }
    }
    let scalars: [(&str, ScalarOf); 4] = [
        ("taylor_deformation", |o| o.taylor_deformation),
        ("inclination", |o| o.inclination),
        ("volume_drift", |o| o.volume_drift),
        ("area_drift", |o| o.area_drift),
    ];
    for (name, get) in scalars {
        let ds = series.dataset(name).unwrap();
        assert_eq!(ds.shape(), vec![3, COUNT], "{name}");
        let v = ds.read_raw::<f64>().unwrap();
        for row in 0..3 {
            for k in 0..COUNT {
                let (got, want) = (v[row * COUNT + k], get(&expected[row][k]));
                assert!(same(got, want), "{name}[{row}][{k}] {got} vs {want}");
            }
        }
    }
    // Plausible physics in the numbers: capsule 1 at row 1 is stretched 1.2× along x, D > 0,
    // centroid where it was put, mean velocity as given, capsule 1 absent (NaN) in row 2.
    let e = &expected[1][1];
    assert!(
        e.taylor_deformation > 0.05 && e.inclination.abs() < 1e-9,
        "{e:?}"
    );
    assert!((e.centroid[0] - 31.0).abs() < 1e-12 && (e.centroid[2] - 6.0).abs() < 1e-12);
    assert_eq!(e.velocity, [0.02, -0.002, 0.0]);
    assert!(expected[2][1].taylor_deformation.is_nan());

    // The reader gives the same rows.
    let read = read_capsule_series(&path).expect("read_capsule_series");
    assert_eq!(read.count, COUNT);
    assert_eq!(read.step, STEPS.to_vec());
    assert_eq!(read.time, TIMES.to_vec());
    for (row, capsules) in expected.iter().enumerate() {
        for (k, o) in capsules.iter().enumerate() {
            assert!(same(read.taylor_deformation[row][k], o.taylor_deformation));
            assert!(same(read.inclination[row][k], o.inclination));
            assert!(same(read.volume_drift[row][k], o.volume_drift));
            assert!(same(read.area_drift[row][k], o.area_drift));
            for c in 0..3 {
                assert!(same(read.centroid[row][k][c], o.centroid[c]));
                assert!(same(read.velocity[row][k][c], o.velocity[c]));
                assert!(same(read.semi_axes[row][k][c], o.semi_axes[c]));
            }
        }
    }

    // The sidecar.
    let xmf = std::fs::read_to_string(dir.path().join("capsules.xmf")).expect("capsules.xmf");
    assert!(xmf.contains(r#"GridType="Collection" CollectionType="Temporal""#));
    assert_eq!(xmf.matches("<Grid Name=\"capsules_").count(), 2, "{xmf}");
    assert!(xmf.contains(r#"<Time Value="0"/>"#) && xmf.contains(r#"<Time Value="50"/>"#));
    assert!(xmf.contains(&format!(
        r#"TopologyType="Triangle" NumberOfElements="{}""#,
        COUNT * t
    )));
    assert!(xmf.contains("results.h5:/capsules/triangles"));
    assert!(xmf.contains("results.h5:/capsules/mesh/0000000100"));
    assert!(!xmf.contains("results.h5:/capsules/mesh/0000000050"));
    assert!(xmf.contains(&format!(r#"Dimensions="{} 3""#, COUNT * n)));
    let leftovers: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}

#[test]
fn bad_capsule_input_is_an_error_not_a_panic() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    let m = mesh();
    let results = ResultsFile::create(dir.path(), "", &[]).expect("create");

    let mut bad = m.triangles.clone();
    bad[3][2] = m.nodes.len() as u32;
    let bad_layouts = [
        CapsuleLayout {
            count: 0,
            ..layout(&m)
        },
        CapsuleLayout {
            triangles: &bad,
            ..layout(&m)
        },
        CapsuleLayout {
            reference_volume: f64::NAN,
            ..layout(&m)
        },
        CapsuleLayout {
            reference_area: 0.0,
            ..layout(&m)
        },
        CapsuleLayout {
            count: 1 << 30,
            nodes_per_capsule: 8,
            ..layout(&m)
        },
    ];
    for l in &bad_layouts {
        let e = results.capsule_output(l).unwrap_err();
        assert!(matches!(e, OutputError::Invalid { .. }), "{e}");
        assert!(e.to_string().contains("results.h5"), "{e}");
    }

    let mut out = results.capsule_output(&layout(&m)).expect("good layout");
    assert!(matches!(
        results.capsule_output(&layout(&m)),
        Err(OutputError::Invalid { .. })
    ));
    let x = positions(0);
    assert!(out.write_mesh(1, 1.0, &x[1..]).is_err());
    assert!(out.write_mesh(1, f64::NAN, &x).is_err());
    assert!(
        !dir.path().join("capsules.xmf").exists(),
        "no sidecar for failed meshes"
    );
    out.write_mesh(1, 1.0, &x).expect("good mesh");
    assert!(out.write_mesh(1, 2.0, &x).is_err(), "same step twice");
    let obs = observables(0);
    assert!(out.append_observables(1, 1.0, &obs[..1]).is_err());
    assert_eq!(out.records(), 0);
    out.append_observables(1, 1.0, &obs).expect("good row");
    assert_eq!(out.records(), 1);
}

/// Child half: writes two rows and a mesh, then aborts without closing the file.
#[test]
fn killed_writer_leaves_readable_capsule_output() {
    let _guard = one_test_at_a_time();
    if let Some(dir) = std::env::var_os("CLOGSIM_CAPSULE_OUTPUT_CHILD_DIR") {
        let m = mesh();
        let results = ResultsFile::create(Path::new(&dir), "", &[]).expect("create");
        let mut out = results.capsule_output(&layout(&m)).expect("capsules");
        for row in 0..2 {
            out.append_observables(STEPS[row], TIMES[row], &observables(row))
                .expect("append");
        }
        out.write_mesh(STEPS[1], TIMES[1], &positions(1))
            .expect("mesh");
        std::process::abort();
    }
    let dir = tempfile::tempdir().expect("tempdir");
    let status = command_without_inherited_descriptors(std::env::current_exe().unwrap())
        .args([
            "killed_writer_leaves_readable_capsule_output",
            "--exact",
            "--test-threads=1",
        ])
        .env("CLOGSIM_CAPSULE_OUTPUT_CHILD_DIR", dir.path())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .expect("spawn child");
    assert!(!status.success(), "child should have aborted");
    let read = read_capsule_series(&dir.path().join("results.h5")).expect("readable after kill");
    assert_eq!(read.step, STEPS[..2].to_vec());
    assert_eq!(read.centroid[1][0], observables(1)[0].centroid);
    let file = hdf5::File::open(dir.path().join("results.h5")).unwrap();
    let mesh = file
        .dataset("capsules/mesh/0000000050")
        .unwrap()
        .read_raw::<f64>()
        .unwrap();
    assert_eq!(mesh, positions(1).as_flattened());
    assert!(dir.path().join("capsules.xmf").exists());
}

/// Reads the output with h5py (a different HDF5 reader) and checks every HDF reference of
/// capsules.xmf against the dataset it names: it exists, its shape is the stated Dimensions and
/// its type the stated NumberType/Precision; the triangle count matches NumberOfElements.
const H5PY_CHECK: &str = r#"
import sys, os
import xml.etree.ElementTree as ET
import h5py, numpy as np
d, n, t = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
N = 2
with h5py.File(os.path.join(d, "results.h5"), "r") as f:
    g = f["capsules"]
    assert g.attrs["count"] == N and g.attrs["nodes_per_capsule"] == n
    assert g.attrs["triangles_per_capsule"] == t
    tri = g["triangles"][...]
    assert tri.shape == (N * t, 3) and tri.dtype == np.uint32
    assert np.array_equal(tri[t:], tri[:t] + n)
    assert tri.max() == N * n - 1
    assert np.array_equal(g["capsule_id"][...], np.repeat(np.arange(N, dtype=np.uint32), n))
    s = g["series"]
    assert list(s["step"][:]) == [0, 50, 100] and s["step"].dtype == np.uint64
    assert list(s["time"][:]) == [0.0, 25.0, 50.0]
    for name in ("centroid", "velocity", "semi_axes"):
        assert s[name].shape == (3, N, 3) and s[name].maxshape == (None, N, 3), name
    for name in ("taylor_deformation", "inclination", "volume_drift", "area_drift"):
        assert s[name].shape == (3, N) and s[name].maxshape == (None, N), name
    assert np.isnan(s["taylor_deformation"][2, 1]) and not np.isnan(s["taylor_deformation"][2, 0])
    assert np.allclose(s["velocity"][1, 1], [0.02, -0.002, 0.0], rtol=0, atol=0)
    assert abs(s["centroid"][1, 1, 0] - 31.0) < 1e-12
    m = g["mesh/0000000100"]
    assert m.attrs["step"] == 100 and m.attrs["time"] == 50.0
    root = ET.parse(os.path.join(d, "capsules.xmf")).getroot()
    coll = root.find("Domain/Grid")
    assert coll.get("GridType") == "Collection" and coll.get("CollectionType") == "Temporal"
    grids = coll.findall("Grid")
    assert [g.find("Time").get("Value") for g in grids] == ["0", "50"]
    types = {("UInt", "4"): np.uint32, ("Float", "8"): np.float64}
    for grid in grids:
        topo = grid.find("Topology")
        assert topo.get("TopologyType") == "Triangle"
        assert int(topo.get("NumberOfElements")) == N * t
        assert grid.find("Geometry").get("GeometryType") == "XYZ"
        items = grid.findall("Topology/DataItem") + grid.findall("Geometry/DataItem") + grid.findall("Attribute/DataItem")
        assert len(items) == 3
        for item in items:
            name, ds = item.text.strip().split(":")
            assert name == "results.h5"
            assert ds in f, ds
            assert " ".join(map(str, f[ds].shape)) == item.get("Dimensions"), ds
            assert f[ds].dtype == types[(item.get("NumberType"), item.get("Precision"))], ds
print("h5py capsule check ok")
"#;

#[test]
fn h5py_reads_the_capsule_output() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    write_test_output(dir.path());
    let m = mesh();
    let (n, t) = (m.nodes.len().to_string(), m.triangles.len().to_string());
    python_check(
        "h5py_reads_the_capsule_output",
        "h5py, numpy",
        H5PY_CHECK,
        &[dir.path().as_os_str(), n.as_ref(), t.as_ref()],
    );
}

/// Reads capsules.xmf with VTK's XDMF reader (`vtkXdmfReader`, behind ParaView's "Xdmf Reader")
/// on a run where capsule 0 left between the two meshes: at time 0 both capsules (2n points, 2t
/// triangles), at time 25 capsule 1 alone, its triangles taken through the sidecar's hyperslab.
/// Each time's points are the positions written (read with h5py), every triangle joins nodes of
/// one capsule, the `capsule` point attribute names the capsule of each node, and the volume
/// each capsule's triangles enclose, computed from VTK's points and cells, is the volume of the
/// mesh written (the stretch keeps it): a winding, offset or hyperslab error would change it.
const VTK_CAPSULE_CHECK: &str = r#"
import sys, os
import h5py, numpy as np
from vtkmodules.vtkIOXdmf2 import vtkXdmfReader
from vtkmodules.vtkCommonExecutionModel import vtkStreamingDemandDrivenPipeline as SDDP
from vtkmodules.util.numpy_support import vtk_to_numpy
d, n, t, volume = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
r = vtkXdmfReader()
r.SetFileName(os.path.join(d, "capsules.xmf"))
r.UpdateInformation()
times = r.GetOutputInformation(0).Get(SDDP.TIME_STEPS())
assert times is not None and list(times) == [0.0, 25.0], times
with h5py.File(os.path.join(d, "results.h5"), "r") as f:
    for time, step, ids in ((0.0, 0, [0, 1]), (25.0, 50, [1])):
        r.UpdateTimeStep(time)
        o = r.GetOutputDataObject(0)
        assert o.IsA("vtkUnstructuredGrid"), o.GetClassName()
        m = len(ids)
        assert o.GetNumberOfPoints() == m * n and o.GetNumberOfCells() == m * t, (time, o.GetNumberOfPoints(), o.GetNumberOfCells())
        points = vtk_to_numpy(o.GetPoints().GetData())
        assert np.array_equal(points, f["capsules/mesh/%010d" % step][...]), time
        assert {o.GetCellType(i) for i in range(m * t)} == {5}, "not all triangles (VTK_TRIANGLE = 5)"
        tri = vtk_to_numpy(o.GetCells().GetConnectivityArray()).reshape(-1, 3)
        capsule = vtk_to_numpy(o.GetPointData().GetArray("capsule"))
        assert list(capsule) == [i for i in ids for _ in range(n)], (time, capsule)
        for k in range(m):
            own = tri[k * t:(k + 1) * t]
            assert own.min() >= k * n and own.max() < (k + 1) * n, (time, k)
            a, b, c = points[own[:, 0]], points[own[:, 1]], points[own[:, 2]]
            enclosed = np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0
            assert abs(enclosed - volume) < 1e-9 * volume, (time, k, enclosed, volume)
print("vtk capsule check ok")
"#;

#[test]
fn vtk_xdmf_reader_reads_the_capsule_meshes() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    let m = mesh();
    let n = m.nodes.len();
    let results = ResultsFile::create(dir.path(), "", &[]).expect("create results.h5");
    let mut out = results.capsule_output(&layout(&m)).expect("capsule output");
    out.write_mesh(0, 0.0, &positions(0))
        .expect("both capsules");
    out.write_mesh_of(50, 25.0, &positions(1)[n..], &[1])
        .expect("capsule 1 alone");
    drop(out);
    drop(results);
    let (n, t) = (n.to_string(), m.triangles.len().to_string());
    let volume = format!("{:e}", m.volume());
    python_check(
        "vtk_xdmf_reader_reads_the_capsule_meshes",
        "h5py, numpy, vtkmodules.vtkIOXdmf2",
        VTK_CAPSULE_CHECK,
        &[
            dir.path().as_os_str(),
            n.as_ref(),
            t.as_ref(),
            volume.as_ref(),
        ],
    );
}

/// After a capsule left (ids [1] of 2), the mesh holds only its nodes, names it in
/// `capsule_ids`, gets a per-node id dataset, and the sidecar takes the first M·T triangles
/// through a hyperslab; a subset that is not increasing is refused.
#[test]
fn meshes_after_a_removal_hold_the_remaining_capsules_only() {
    let _guard = one_test_at_a_time();
    let dir = tempfile::tempdir().expect("tempdir");
    let m = mesh();
    let n = m.nodes.len();
    let t = m.triangles.len();
    let results = ResultsFile::create(dir.path(), "", &[]).expect("create");
    let mut out = results.capsule_output(&layout(&m)).expect("capsules");
    let all = positions(0);
    out.write_mesh(0, 0.0, &all).expect("full mesh");
    out.write_mesh_of(50, 25.0, &all[n..], &[1])
        .expect("subset");
    assert!(out.write_mesh_of(60, 30.0, &all, &[1, 0]).is_err());
    assert!(out.write_mesh_of(60, 30.0, &all[n..], &[2]).is_err());
    drop(out);
    drop(results);
    let f = hdf5::File::open(dir.path().join("results.h5")).expect("open");
    let ds = f.dataset("capsules/mesh/0000000050").expect("mesh");
    assert_eq!(ds.shape(), vec![n, 3]);
    let ids: Vec<u32> = ds.attr("capsule_ids").unwrap().read_raw().unwrap();
    assert_eq!(ids, [1]);
    let node_ids: Vec<u32> = f
        .dataset("capsules/mesh_capsule_id/0000000050")
        .unwrap()
        .read_raw()
        .unwrap();
    assert_eq!(node_ids, vec![1; n]);
    let xmf = std::fs::read_to_string(dir.path().join("capsules.xmf")).expect("sidecar");
    assert!(
        xmf.contains(&format!(
            "<DataItem Dimensions=\"3 2\" Format=\"XML\">0 0 1 1 {t} 3</DataItem>"
        )),
        "{xmf}"
    );
    assert!(xmf.contains("capsules/mesh_capsule_id/0000000050"));
    assert!(
        xmf.contains(&format!("NumberOfElements=\"{}\"", 2 * t)),
        "full mesh grid"
    );
}
