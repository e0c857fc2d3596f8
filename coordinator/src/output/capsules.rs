//! Capsule output in `DIR/results.h5` and its XDMF sidecar `DIR/capsules.xmf`.
//!
//! The layout is described on [`CapsuleOutput`].

use std::path::{Path, PathBuf};

use hdf5::{Dataset, File, Group};
use membrane_proc::observables::CapsuleObservables;

use super::append::append_element;
use super::results_file::{H5_NAME, SERIES_CHUNK, all_datasets, write_str_attr};
use super::xdmf::{DOCUMENT_END, document_start, escape, write_sidecar};
use super::{OutputError, ResultsFile};

/// File name of the capsule XDMF sidecar, next to `results.h5`.
pub const CAPSULES_XMF_NAME: &str = "capsules.xmf";

/// Reads one per-capsule vector (3 components) out of a capsule's observables.
type VectorOf = fn(&CapsuleObservables) -> [f64; 3];
/// Reads one per-capsule scalar out of a capsule's observables.
type ScalarOf = fn(&CapsuleObservables) -> f64;

/// Target size (bytes) of one chunk of the per-capsule series datasets.
const CHUNK_BYTES: usize = 64 * 1024;

/// The fixed shape of the capsule output: N identical capsules sharing one mesh.
#[derive(Debug, Clone, Copy)]
pub struct CapsuleLayout<'a> {
    /// N: number of capsules (fixed for the run).
    pub count: usize,
    /// n: nodes per capsule.
    pub nodes_per_capsule: usize,
    /// One capsule's triangles: node indices 0 … n − 1, counter-clockwise seen from outside.
    pub triangles: &'a [[u32; 3]],
    /// V₀: reference (stress-free) volume of one capsule (Δx³).
    pub reference_volume: f64,
    /// A₀: reference membrane area of one capsule (Δx²).
    pub reference_area: f64,
}

/// The per-capsule vector series of `/capsules/series` (S × N × 3) and the observable each
/// records: `centroid` c, the volume centroid (Δx); `velocity` ū, the mean node velocity (Δx per
/// step); `semi_axes`, the equivalent ellipsoid's, descending (Δx).
const VECTOR_SERIES: [(&str, VectorOf); 3] = [
    ("centroid", |o| o.centroid),
    ("velocity", |o| o.velocity),
    ("semi_axes", |o| o.semi_axes),
];

/// The per-capsule scalar series of `/capsules/series` (S × N): `taylor_deformation`
/// D = (L − B)/(L + B); `inclination` θ (rad); `volume_drift` (V − V₀)/V₀; `area_drift`
/// (A − A₀)/A₀.
const SCALAR_SERIES: [(&str, ScalarOf); 4] = [
    ("taylor_deformation", |o| o.taylor_deformation),
    ("inclination", |o| o.inclination),
    ("volume_drift", |o| o.volume_drift),
    ("area_drift", |o| o.area_drift),
];

/// The resizable datasets of `/capsules/series`.
#[derive(Debug)]
struct SeriesSets {
    /// `step` (S, u64): lattice time step of each row.
    step: Dataset,
    /// `time` (S, f64): time of each row (lattice time steps).
    time: Dataset,
    /// The datasets of [`VECTOR_SERIES`], in its order.
    vectors: [Dataset; 3],
    /// The datasets of [`SCALAR_SERIES`], in its order.
    scalars: [Dataset; 4],
}

/// Writer of the capsule output of one run: meshes and per-capsule observables in
/// `results.h5`, and the sidecar `capsules.xmf`.
///
/// Layout, all in lattice units (lengths in lattice spacings Δx, time in lattice time steps,
/// velocities in Δx per time step, angles in radians):
///
/// - group `/capsules`, attributes `count` N (u64), `nodes_per_capsule` n (u64),
///   `triangles_per_capsule` T (u64), `reference_volume` V₀ (f64, Δx³), `reference_area` A₀
///   (f64, Δx²), `units` (string);
/// - `/capsules/triangles` (N·T × 3, u32): the triangles of all capsules as indices into the
///   concatenated node array (capsule k's nodes are k·n … (k+1)·n − 1, so its triangles are the
///   one-capsule triangles offset by k·n), counter-clockwise seen from outside;
/// - `/capsules/capsule_id` (N·n, u32): the capsule each node belongs to (for colouring);
/// - `/capsules/mesh/SSSSSSSSSS` (N·n × 3, f64): node positions X_i of every capsule at lattice
///   step SSSSSSSSSS (10 digits), attributes `step` (u64) and `time` (f64);
/// - `/capsules/series/`: resizable datasets, one row per [`CapsuleOutput::append_observables`]
///   call (S rows): `step` (S, u64), `time` (S, f64), `centroid` (S × N × 3, Δx), `velocity`
///   (S × N × 3, Δx/step), `semi_axes` (S × N × 3, Δx, equivalent ellipsoid, descending),
///   `taylor_deformation` D (S × N), `inclination` θ (S × N, rad), `volume_drift` (V − V₀)/V₀
///   (S × N), `area_drift` (A − A₀)/A₀ (S × N). See
///   [`membrane_proc::observables`] for the definitions. A capsule marked absent
///   ([`CapsuleObservables::absent`]) has NaN in its row.
///
/// The file is flushed after every write. Within one append the per-capsule datasets are grown
/// first and `time`, then `step` last: if the run dies in between, `step` is the shortest
/// dataset, and readers ([`read_capsule_series`]) keep the rows every dataset holds.
///
/// `capsules.xmf` (rewritten atomically after each mesh) is a temporal collection of uniform
/// grids, one per mesh, with `Triangle` topology (`results.h5:/capsules/triangles`), `XYZ`
/// geometry (`results.h5:/capsules/mesh/SSSSSSSSSS`), `<Time Value>` = the mesh's time and a
/// node-centred scalar attribute `capsule` (`results.h5:/capsules/capsule_id`), so that
/// ParaView (VTK's XDMF reader) shows the capsules, coloured by capsule, over time.
///
/// Holds its own handle to the HDF5 file (the file stays open until both this and the
/// [`ResultsFile`] are dropped). Write from the thread that writes the [`ResultsFile`].
#[derive(Debug)]
pub struct CapsuleOutput {
    /// The HDF5 file, open for writing.
    file: File,
    /// Path of `results.h5`.
    path: PathBuf,
    /// Path of `capsules.xmf`.
    xmf_path: PathBuf,
    /// N.
    count: usize,
    /// n.
    nodes_per_capsule: usize,
    /// N·T: triangles of all capsules.
    total_triangles: usize,
    /// `/capsules/mesh`.
    mesh: Group,
    /// `/capsules/series/*`.
    series: SeriesSets,
    /// Rows appended to the series so far.
    records: usize,
    /// (step, time) of the meshes written so far, in writing order.
    meshes: Vec<(u64, f64)>,
    /// Capsules held by each mesh in `meshes` (M ≤ N).
    mesh_capsules: Vec<usize>,
    /// Per-capsule vectors of one row (N), reused.
    row3: Vec<[f64; 3]>,
    /// Per-capsule scalars of one row (N), reused.
    row1: Vec<f64>,
}

impl ResultsFile {
    /// Creates the capsule output of this results file: see [`CapsuleOutput::create`].
    pub fn capsule_output(&self, layout: &CapsuleLayout<'_>) -> Result<CapsuleOutput, OutputError> {
        CapsuleOutput::create(self, layout)
    }
}

impl CapsuleOutput {
    /// Creates `/capsules` in `results` with its attributes, `/capsules/triangles`,
    /// `/capsules/capsule_id`, the empty `/capsules/mesh` group and the empty resizable
    /// `/capsules/series/*` datasets, and flushes.
    ///
    /// Errors ([`OutputError::Invalid`]): no capsules, no nodes, no triangles, a triangle naming a
    /// node ≥ n, more than 2³² nodes in all (indices are u32), V₀ or A₀ not finite and > 0, or
    /// `/capsules` already present.
    pub fn create(
        results: &ResultsFile,
        layout: &CapsuleLayout<'_>,
    ) -> Result<CapsuleOutput, OutputError> {
        let path = results.path.clone();
        let file = results.file.clone();
        let invalid = |what: String| OutputError::invalid(&path, what);
        let &CapsuleLayout {
            count,
            nodes_per_capsule: n,
            triangles,
            reference_volume,
            reference_area,
        } = layout;
        if count == 0 || n == 0 || triangles.is_empty() {
            return Err(invalid(format!(
                "capsule output needs capsules, nodes and triangles: {count} capsules, {n} nodes and {} triangles per capsule",
                triangles.len()
            )));
        }
        if let Some((k, t)) = triangles
            .iter()
            .enumerate()
            .find(|(_, t)| t.iter().any(|&v| v as usize >= n))
        {
            return Err(invalid(format!(
                "capsule triangle {k} = {t:?} names a node beyond the {n} nodes per capsule"
            )));
        }
        let total_nodes = count
            .checked_mul(n)
            .filter(|&t| t as u64 <= 1u64 << 32)
            .ok_or_else(|| {
                invalid(format!(
                    "{count} capsules × {n} nodes exceed the 2³² nodes u32 indices can name"
                ))
            })?;
        let total_triangles = count.checked_mul(triangles.len()).ok_or_else(|| {
            invalid(format!(
                "{count} capsules × {} triangles overflow",
                triangles.len()
            ))
        })?;
        let positive = |v: f64| v.is_finite() && v > 0.0;
        if !positive(reference_volume) || !positive(reference_area) {
            return Err(invalid(format!(
                "capsule reference volume {reference_volume} and area {reference_area} must be finite and > 0"
            )));
        }
        if file.link_exists("capsules") {
            return Err(invalid("/capsules already written".to_owned()));
        }

        let err = OutputError::hdf5;
        let group = file
            .create_group("capsules")
            .map_err(err(&path, "creating group /capsules"))?;
        for (name, value) in [
            ("count", count as u64),
            ("nodes_per_capsule", n as u64),
            ("triangles_per_capsule", triangles.len() as u64),
        ] {
            scalar_attr(&group, &path, name, value)?;
        }
        scalar_attr(&group, &path, "reference_volume", reference_volume)?;
        scalar_attr(&group, &path, "reference_area", reference_area)?;
        write_str_attr(
            &group,
            &path,
            "units",
            "lattice units: lengths in lattice spacings, time in lattice time steps, \
             velocities in lattice spacings per time step, angles in radians",
        )?;

        let mut all_triangles = Vec::with_capacity(3 * total_triangles);
        for k in 0..count {
            // Fits: k·n + v < N·n ≤ 2³².
            let offset = (k * n) as u32;
            for t in triangles {
                all_triangles.extend(t.iter().map(|&v| offset + v));
            }
        }
        group
            .new_dataset::<u32>()
            .shape([total_triangles, 3])
            .create("triangles")
            .and_then(|d| d.as_writer().write_raw(all_triangles.as_slice()))
            .map_err(err(&path, "writing /capsules/triangles"))?;
        let ids: Vec<u32> = (0..total_nodes).map(|i| (i / n) as u32).collect();
        group
            .new_dataset::<u32>()
            .shape([total_nodes])
            .create("capsule_id")
            .and_then(|d| d.as_writer().write_raw(ids.as_slice()))
            .map_err(err(&path, "writing /capsules/capsule_id"))?;
        let mesh = group
            .create_group("mesh")
            .map_err(err(&path, "creating group /capsules/mesh"))?;

        let series_group = group
            .create_group("series")
            .map_err(err(&path, "creating group /capsules/series"))?;
        let rows3 = (CHUNK_BYTES / (24 * count)).clamp(1, SERIES_CHUNK);
        let rows1 = (CHUNK_BYTES / (8 * count)).clamp(1, SERIES_CHUNK);
        let new3 = |name: &str| -> Result<Dataset, OutputError> {
            series_group
                .new_dataset::<f64>()
                .shape((0.., count, 3))
                .chunk((rows3, count, 3))
                .create(name)
                .map_err(err(&path, &format!("creating /capsules/series/{name}")))
        };
        let new1 = |name: &str| -> Result<Dataset, OutputError> {
            series_group
                .new_dataset::<f64>()
                .shape((0.., count))
                .chunk((rows1, count))
                .create(name)
                .map_err(err(&path, &format!("creating /capsules/series/{name}")))
        };
        let series = SeriesSets {
            step: series_group
                .new_dataset::<u64>()
                .shape((0..,))
                .chunk(SERIES_CHUNK)
                .create("step")
                .map_err(err(&path, "creating /capsules/series/step"))?,
            time: series_group
                .new_dataset::<f64>()
                .shape((0..,))
                .chunk(SERIES_CHUNK)
                .create("time")
                .map_err(err(&path, "creating /capsules/series/time"))?,
            vectors: all_datasets(VECTOR_SERIES.map(|(name, _)| new3(name)))?,
            scalars: all_datasets(SCALAR_SERIES.map(|(name, _)| new1(name)))?,
        };

        let output = CapsuleOutput {
            file,
            xmf_path: path.with_file_name(CAPSULES_XMF_NAME),
            path,
            count,
            nodes_per_capsule: n,
            total_triangles,
            mesh,
            series,
            records: 0,
            meshes: Vec::new(),
            mesh_capsules: Vec::new(),
            row3: vec![[0.0; 3]; count],
            row1: vec![0.0; count],
        };
        output.flush()?;
        Ok(output)
    }

    /// Reopens the capsule output of an interrupted run to continue from step `keep_until`:
    /// series rows and meshes of later steps are removed, the sidecar is rewritten.
    pub fn reopen(results: &ResultsFile, keep_until: u64) -> Result<CapsuleOutput, OutputError> {
        let path = results.path.clone();
        let file = results.file.clone();
        let err = OutputError::hdf5;
        let group = file
            .group("capsules")
            .map_err(err(&path, "opening /capsules"))?;
        let attr = |name: &str| -> Result<usize, OutputError> {
            group
                .attr(name)
                .and_then(|a| a.read_scalar::<u64>())
                .map(|v| v as usize)
                .map_err(err(&path, &format!("reading /capsules attribute {name}")))
        };
        let (count, n, t) = (
            attr("count")?,
            attr("nodes_per_capsule")?,
            attr("triangles_per_capsule")?,
        );
        let sg = group
            .group("series")
            .map_err(err(&path, "opening /capsules/series"))?;
        let open = |name: &str| {
            sg.dataset(name)
                .map_err(err(&path, &format!("opening /capsules/series/{name}")))
        };
        let series = SeriesSets {
            step: open("step")?,
            time: open("time")?,
            vectors: all_datasets(VECTOR_SERIES.map(|(name, _)| open(name)))?,
            scalars: all_datasets(SCALAR_SERIES.map(|(name, _)| open(name)))?,
        };
        let steps = series
            .step
            .read_raw::<u64>()
            .map_err(err(&path, "reading /capsules/series/step"))?;
        let rows = steps.iter().take_while(|&&s| s <= keep_until).count();
        let what = "truncating /capsules/series after the checkpoint";
        for ds in [&series.step, &series.time] {
            ds.resize(rows).map_err(err(&path, what))?;
        }
        for ds in &series.vectors {
            ds.resize((rows, count, 3)).map_err(err(&path, what))?;
        }
        for ds in &series.scalars {
            ds.resize((rows, count)).map_err(err(&path, what))?;
        }
        let mesh = group
            .group("mesh")
            .map_err(err(&path, "opening /capsules/mesh"))?;
        let mut kept = Vec::new();
        for name in mesh
            .member_names()
            .map_err(err(&path, "listing /capsules/mesh"))?
        {
            let Ok(step) = name.parse::<u64>() else {
                continue;
            };
            if step > keep_until {
                mesh.unlink(&name)
                    .map_err(err(&path, &format!("removing /capsules/mesh/{name}")))?;
                if let Ok(ids) = group.group("mesh_capsule_id")
                    && ids.link_exists(&name)
                {
                    ids.unlink(&name).map_err(err(
                        &path,
                        &format!("removing /capsules/mesh_capsule_id/{name}"),
                    ))?;
                }
                continue;
            }
            let ds = mesh
                .dataset(&name)
                .map_err(err(&path, &format!("opening /capsules/mesh/{name}")))?;
            let time = ds
                .attr("time")
                .and_then(|a| a.read_scalar::<f64>())
                .map_err(err(&path, &format!("reading /capsules/mesh/{name} time")))?;
            let m = ds.shape().first().copied().unwrap_or(0) / n.max(1);
            kept.push((step, time, m));
        }
        kept.sort_by_key(|k| k.0);
        let output = CapsuleOutput {
            file,
            xmf_path: path.with_file_name(CAPSULES_XMF_NAME),
            path,
            count,
            nodes_per_capsule: n,
            total_triangles: count * t,
            mesh,
            series,
            records: rows,
            meshes: kept.iter().map(|k| (k.0, k.1)).collect(),
            mesh_capsules: kept.iter().map(|k| k.2).collect(),
            row3: vec![[0.0; 3]; count],
            row1: vec![0.0; count],
        };
        output.flush()?;
        if !output.meshes.is_empty() {
            output.rewrite_xmf()?;
        }
        Ok(output)
    }

    /// Rewrites `capsules.xmf` for the meshes written so far.
    fn rewrite_xmf(&self) -> Result<(), OutputError> {
        let h5_name = self
            .path
            .file_name()
            .and_then(|n| n.to_str())
            .unwrap_or(H5_NAME);
        let text = xdmf_text(
            h5_name,
            self.count,
            self.nodes_per_capsule,
            self.total_triangles / self.count,
            &self.meshes,
            &self.mesh_capsules,
        );
        write_sidecar(&self.xmf_path, &text)
    }

    /// Writes the node positions of all capsules at lattice step `step` and time `time`
    /// (lattice time steps) as `/capsules/mesh/<step:010>` (N·n × 3, Δx, capsule after capsule)
    /// with attributes `step` and `time`, flushes, then rewrites `capsules.xmf` listing every mesh
    /// written so far (the sidecar never names data that is not on disk).
    ///
    /// Errors ([`OutputError::Invalid`]): `positions.len()` ≠ N·n, a non-finite `time`, or a
    /// mesh of this step already written.
    pub fn write_mesh(
        &mut self,
        step: u64,
        time: f64,
        positions: &[[f64; 3]],
    ) -> Result<(), OutputError> {
        let all: Vec<u32> = (0..self.count as u32).collect();
        self.write_mesh_of(step, time, positions, &all)
    }

    /// [`CapsuleOutput::write_mesh`] for the M capsules `ids` (original indices, increasing)
    /// still simulated: `positions` holds their M·n nodes in that order. The mesh dataset gets
    /// the u32 array attribute `capsule_ids` (M); when M < N also
    /// `/capsules/mesh_capsule_id/<step:010>` (M·n, u32: the capsule of each node), and the
    /// XDMF grid of this mesh takes the first M·T rows of `/capsules/triangles` (a hyperslab:
    /// capsule k's triangles index nodes k·n … (k+1)·n − 1, which are the compacted nodes of
    /// the k-th capsule present).
    ///
    /// Errors ([`OutputError::Invalid`]) as `write_mesh`, and ids not increasing or ≥ N.
    pub fn write_mesh_of(
        &mut self,
        step: u64,
        time: f64,
        positions: &[[f64; 3]],
        ids: &[u32],
    ) -> Result<(), OutputError> {
        let path = &self.path;
        if !protocol::messages::valid_capsule_ids(ids, self.count) {
            return Err(OutputError::invalid(
                path,
                format!(
                    "capsule mesh of step {step}: capsule ids {ids:?} must be increasing and < {}",
                    self.count
                ),
            ));
        }
        let expected = ids.len() * self.nodes_per_capsule;
        if positions.len() != expected {
            return Err(OutputError::invalid(
                path,
                format!(
                    "capsule mesh of step {step}: {} node positions given, {} capsules × {} nodes need {expected}",
                    positions.len(),
                    ids.len(),
                    self.nodes_per_capsule
                ),
            ));
        }
        if !time.is_finite() {
            return Err(OutputError::invalid(
                path,
                format!("capsule mesh of step {step}: time {time} is not finite"),
            ));
        }
        let name = mesh_name(step);
        if self.mesh.link_exists(&name) {
            return Err(OutputError::invalid(
                path,
                format!("/capsules/mesh/{name} already written"),
            ));
        }
        let what = format!("writing /capsules/mesh/{name}");
        let err = OutputError::hdf5;
        let ds = self
            .mesh
            .new_dataset::<f64>()
            .shape([expected, 3])
            .create(name.as_str())
            .map_err(err(path, &what))?;
        ds.as_writer()
            .write_raw(positions.as_flattened())
            .map_err(err(path, &what))?;
        scalar_attr(&ds, path, "step", step)?;
        scalar_attr(&ds, path, "time", time)?;
        ds.new_attr::<u32>()
            .shape([ids.len()])
            .create("capsule_ids")
            .and_then(|a| a.as_writer().write_raw(ids))
            .map_err(err(path, &format!("{what}: attribute capsule_ids")))?;
        if ids.len() < self.count {
            let group = match self.file.group("capsules/mesh_capsule_id") {
                Ok(g) => g,
                Err(_) => self
                    .file
                    .create_group("capsules/mesh_capsule_id")
                    .map_err(err(path, "creating group /capsules/mesh_capsule_id"))?,
            };
            let node_ids: Vec<u32> = ids
                .iter()
                .flat_map(|&k| std::iter::repeat_n(k, self.nodes_per_capsule))
                .collect();
            group
                .new_dataset::<u32>()
                .shape([node_ids.len()])
                .create(name.as_str())
                .and_then(|d| d.as_writer().write_raw(&node_ids))
                .map_err(err(
                    path,
                    &format!("writing /capsules/mesh_capsule_id/{name}"),
                ))?;
        }
        self.flush()?;
        self.meshes.push((step, time));
        self.mesh_capsules.push(ids.len());
        self.rewrite_xmf()
    }

    /// Appends one row — lattice step `step`, time `time` (lattice time steps) and the
    /// observables of every capsule, in capsule order — to `/capsules/series/*`, then flushes.
    /// Absent capsules are written as given ([`CapsuleObservables::absent`]: NaN).
    ///
    /// Error ([`OutputError::Invalid`]): `observables.len()` ≠ N.
    pub fn append_observables(
        &mut self,
        step: u64,
        time: f64,
        observables: &[CapsuleObservables],
    ) -> Result<(), OutputError> {
        if observables.len() != self.count {
            return Err(OutputError::invalid(
                &self.path,
                format!(
                    "capsule observables of step {step}: {} given for {} capsules",
                    observables.len(),
                    self.count
                ),
            ));
        }
        let s = self.records;
        let path = &self.path;
        let sets = &self.series;
        for (ds, (name, get)) in sets.vectors.iter().zip(VECTOR_SERIES) {
            for (slot, o) in self.row3.iter_mut().zip(observables) {
                *slot = get(o);
            }
            ds.resize((s + 1, self.count, 3))
                .and_then(|()| {
                    ds.as_writer()
                        // T = f64: the rows are an N × 3 view, not N elements of type [f64; 3].
                        .write_slice::<_, f64, _, _>(self.row3.as_slice(), (s, .., ..))
                })
                // The message only on failure: a record allocates nothing.
                .map_err(|e| {
                    OutputError::hdf5(path, &format!("appending to /capsules/series/{name}"))(e)
                })?;
        }
        for (ds, (name, get)) in sets.scalars.iter().zip(SCALAR_SERIES) {
            for (slot, o) in self.row1.iter_mut().zip(observables) {
                *slot = get(o);
            }
            ds.resize((s + 1, self.count))
                .and_then(|()| ds.as_writer().write_slice(self.row1.as_slice(), (s, ..)))
                // The message only on failure: a record allocates nothing.
                .map_err(|e| {
                    OutputError::hdf5(path, &format!("appending to /capsules/series/{name}"))(e)
                })?;
        }
        append_element(&sets.time, path, ("/capsules/series", "time"), s, time)?;
        append_element(&sets.step, path, ("/capsules/series", "step"), s, step)?;
        self.records = s + 1;
        self.flush()
    }

    /// N: number of capsules.
    pub fn count(&self) -> usize {
        self.count
    }

    /// n: nodes per capsule.
    pub fn nodes_per_capsule(&self) -> usize {
        self.nodes_per_capsule
    }

    /// Rows appended to `/capsules/series` so far.
    pub fn records(&self) -> usize {
        self.records
    }

    /// (step, time) of the meshes written so far, in writing order.
    pub fn meshes(&self) -> &[(u64, f64)] {
        &self.meshes
    }

    /// Path of the sidecar `capsules.xmf`.
    pub fn xmf_path(&self) -> &Path {
        &self.xmf_path
    }

    /// Flushes the HDF5 file to the storage medium.
    fn flush(&self) -> Result<(), OutputError> {
        self.file
            .flush()
            .map_err(OutputError::hdf5(&self.path, "flushing"))
    }
}

/// The per-capsule time series read back from `/capsules/series` (lattice units, see
/// [`CapsuleOutput`]); `centroid[s][k]` is capsule k in row s.
#[derive(Debug, Clone, PartialEq)]
pub struct CapsuleSeries {
    /// N: number of capsules.
    pub count: usize,
    /// Lattice step of each row.
    pub step: Vec<u64>,
    /// Time of each row (lattice time steps).
    pub time: Vec<f64>,
    /// Volume centroid c (Δx).
    pub centroid: Vec<Vec<[f64; 3]>>,
    /// Mean node velocity ū (Δx per step).
    pub velocity: Vec<Vec<[f64; 3]>>,
    /// Equivalent-ellipsoid semi-axes, descending (Δx).
    pub semi_axes: Vec<Vec<[f64; 3]>>,
    /// Taylor deformation D.
    pub taylor_deformation: Vec<Vec<f64>>,
    /// Inclination θ (rad).
    pub inclination: Vec<Vec<f64>>,
    /// (V − V₀)/V₀.
    pub volume_drift: Vec<Vec<f64>>,
    /// (A − A₀)/A₀.
    pub area_drift: Vec<Vec<f64>>,
}

/// Reads the capsule time series back from a results file written with [`CapsuleOutput`].
///
/// If the datasets differ in length (a run killed during an append), the rows all of them hold
/// are returned.
pub fn read_capsule_series(path: &Path) -> Result<CapsuleSeries, OutputError> {
    let file =
        super::open_for_reading(path).map_err(OutputError::hdf5(path, "opening for reading"))?;
    let count: u64 = file
        .group("capsules")
        .and_then(|g| g.attr("count"))
        .and_then(|a| a.read_scalar())
        .map_err(OutputError::hdf5(path, "reading /capsules count"))?;
    let count = usize::try_from(count)
        .ok()
        .filter(|&c| c > 0)
        .ok_or_else(|| OutputError::invalid(path, format!("/capsules count {count}")))?;
    let read = |name: &str| {
        file.dataset(&format!("capsules/series/{name}"))
            .and_then(|d| d.read_raw::<f64>())
            .map_err(OutputError::hdf5(
                path,
                &format!("reading /capsules/series/{name}"),
            ))
    };
    let step = file
        .dataset("capsules/series/step")
        .and_then(|d| d.read_raw::<u64>())
        .map_err(OutputError::hdf5(path, "reading /capsules/series/step"))?;
    let time = read("time")?;
    let vectors = VECTOR_SERIES.map(|(n, _)| (n, read(n)));
    let scalars = SCALAR_SERIES.map(|(n, _)| (n, read(n)));
    let mut rows = step.len().min(time.len());
    for (_, v) in &vectors {
        rows = rows.min(v.as_ref().map_or(0, |v| v.len() / (3 * count)));
    }
    for (_, v) in &scalars {
        rows = rows.min(v.as_ref().map_or(0, |v| v.len() / count));
    }
    let [centroid, velocity, semi_axes] = vectors.map(|(_, v)| {
        v.map(|v| {
            v.chunks_exact(3 * count)
                .take(rows)
                .map(|row| {
                    row.chunks_exact(3)
                        .map(|c| [c[0], c[1], c[2]])
                        .collect::<Vec<_>>()
                })
                .collect::<Vec<_>>()
        })
    });
    let [taylor_deformation, inclination, volume_drift, area_drift] = scalars.map(|(_, v)| {
        v.map(|v| {
            v.chunks_exact(count)
                .take(rows)
                .map(<[f64]>::to_vec)
                .collect::<Vec<_>>()
        })
    });
    Ok(CapsuleSeries {
        count,
        step: step[..rows].to_vec(),
        time: time[..rows].to_vec(),
        centroid: centroid?,
        velocity: velocity?,
        semi_axes: semi_axes?,
        taylor_deformation: taylor_deformation?,
        inclination: inclination?,
        volume_drift: volume_drift?,
        area_drift: area_drift?,
    })
}

/// Dataset name of the mesh of `step`: the step in 10 digits.
fn mesh_name(step: u64) -> String {
    format!("{step:010}")
}

/// Writes the scalar attribute `name` = `value` on `loc` (a new attribute).
fn scalar_attr<T: hdf5::H5Type>(
    loc: &hdf5::Location,
    path: &Path,
    name: &str,
    value: T,
) -> Result<(), OutputError> {
    loc.new_attr::<T>()
        .shape(())
        .create(name)
        .and_then(|a| a.as_writer().write_scalar(&value))
        .map_err(OutputError::hdf5(
            path,
            &format!("writing attribute {name:?}"),
        ))
}

/// The XDMF 3 document for the capsule `meshes` ((step, time) pairs, holding
/// `mesh_capsules[i]` of the `count` capsules) stored in `h5_name`: a temporal collection of
/// uniform grids of M·`triangles` triangles over M·`nodes` nodes each.
fn xdmf_text(
    h5_name: &str,
    count: usize,
    nodes: usize,
    triangles: usize,
    meshes: &[(u64, f64)],
    mesh_capsules: &[usize],
) -> String {
    let h5 = escape(h5_name);
    let mut s = document_start("capsules", "Temporal");
    let all_triangles = count * triangles;
    for (&(step, time), &m) in meshes.iter().zip(mesh_capsules) {
        let name = mesh_name(step);
        let (total_nodes, total_triangles) = (m * nodes, m * triangles);
        let (triangle_item, ids) = if m == count {
            (
                format!(
                    r#"<DataItem Dimensions="{total_triangles} 3" NumberType="UInt" Precision="4" Format="HDF">{h5}:/capsules/triangles</DataItem>"#
                ),
                format!("{h5}:/capsules/capsule_id"),
            )
        } else {
            (
                format!(
                    r#"<DataItem ItemType="HyperSlab" Dimensions="{total_triangles} 3" Type="HyperSlab">
            <DataItem Dimensions="3 2" Format="XML">0 0 1 1 {total_triangles} 3</DataItem>
            <DataItem Dimensions="{all_triangles} 3" NumberType="UInt" Precision="4" Format="HDF">{h5}:/capsules/triangles</DataItem>
          </DataItem>"#
                ),
                format!("{h5}:/capsules/mesh_capsule_id/{name}"),
            )
        };
        s.push_str(&format!(
            r#"      <Grid Name="capsules_{name}" GridType="Uniform">
        <Time Value="{time}"/>
        <Topology TopologyType="Triangle" NumberOfElements="{total_triangles}">
          {triangle_item}
        </Topology>
        <Geometry GeometryType="XYZ">
          <DataItem Dimensions="{total_nodes} 3" NumberType="Float" Precision="8" Format="HDF">{h5}:/capsules/mesh/{name}</DataItem>
        </Geometry>
        <Attribute Name="capsule" AttributeType="Scalar" Center="Node">
          <DataItem Dimensions="{total_nodes}" NumberType="UInt" Precision="4" Format="HDF">{ids}</DataItem>
        </Attribute>
      </Grid>
"#
        ));
    }
    s.push_str(DOCUMENT_END);
    s
}
