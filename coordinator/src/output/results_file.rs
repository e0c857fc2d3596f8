//! The results file `DIR/results.h5`: run metadata as root attributes, the fluid's status time
//! series under `/timeseries`, and velocity/density snapshots under `/fields`.
//!
//! Every quantity is in lattice units (lattice spacing, time step and reference density are 1).
//! The file is flushed after every write, so a run killed later leaves a readable file.

use std::io;
use std::path::{Path, PathBuf};

use hdf5::types::VarLenUnicode;
use hdf5::{Dataset, File, Group, Location};

use super::append::append_element;
use super::open_file::{open_for_reading, open_for_writing};
use super::xdmf::write_xdmf;

/// File name of the HDF5 results file inside the output directory.
pub(crate) const H5_NAME: &str = "results.h5";
/// File name of the XDMF sidecar inside the output directory.
const XMF_NAME: &str = "results.xmf";
/// Chunk length (records) of the resizable time-series datasets.
pub(crate) const SERIES_CHUNK: usize = 1024;

/// Errors writing output; each names the file and what failed.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// An HDF5 library call failed on `path` while doing `what`.
    #[error("{}: {what}: {source}", path.display())]
    Hdf5 {
        /// The HDF5 file concerned.
        path: PathBuf,
        /// What was being done.
        what: String,
        /// The HDF5 error.
        source: hdf5::Error,
    },
    /// A filesystem operation failed on `path` while doing `what`.
    #[error("{}: {what}: {source}", path.display())]
    Io {
        /// The file or directory concerned.
        path: PathBuf,
        /// What was being done.
        what: String,
        /// The I/O error.
        source: io::Error,
    },
    /// The caller passed data that cannot be written to `path` (wrong length, clashing dims, ...).
    #[error("{}: {what}", path.display())]
    Invalid {
        /// The file that was to be written.
        path: PathBuf,
        /// What is wrong with the input.
        what: String,
    },
}

impl OutputError {
    /// Maps an HDF5 error to [`OutputError::Hdf5`] naming `path` and `what`.
    pub(crate) fn hdf5<'a>(path: &'a Path, what: &'a str) -> impl FnOnce(hdf5::Error) -> Self + 'a {
        move |source| Self::Hdf5 {
            path: path.to_path_buf(),
            what: what.to_owned(),
            source,
        }
    }

    /// Maps an I/O error to [`OutputError::Io`] naming `path` and `what`.
    pub(crate) fn io<'a>(path: &'a Path, what: &'a str) -> impl FnOnce(io::Error) -> Self + 'a {
        move |source| Self::Io {
            path: path.to_path_buf(),
            what: what.to_owned(),
            source,
        }
    }

    /// Builds an [`OutputError::Invalid`] naming `path`.
    pub(crate) fn invalid(path: &Path, what: impl Into<String>) -> Self {
        Self::Invalid {
            path: path.to_path_buf(),
            what: what.into(),
        }
    }
}

/// One status record of the fluid (lattice units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StatusRecord {
    /// Fluid time step the record describes (number of lattice time steps since the start).
    pub step: u64,
    /// Total fluid mass: sum of the density over all fluid nodes (lattice mass units).
    pub mass: f64,
    /// Largest fluid speed |u| over all nodes (lattice units: lattice spacings per time step).
    pub max_speed: f64,
    /// Volumetric flow rate through the duct cross-section (lattice volumes per time step).
    pub flow_rate: f64,
    /// Wall-clock time since the start of the run (seconds, not lattice units).
    pub wall_seconds: f64,
}

/// The five resizable 1-D datasets of `/timeseries`, one element per status record.
#[derive(Debug)]
struct Series {
    /// `/timeseries/step` (u64).
    step: Dataset,
    /// `/timeseries/mass` (f64).
    mass: Dataset,
    /// `/timeseries/max_speed` (f64).
    max_speed: Dataset,
    /// `/timeseries/flow_rate` (f64).
    flow_rate: Dataset,
    /// `/timeseries/wall_seconds` (f64).
    wall_seconds: Dataset,
}

/// The open results file `DIR/results.h5` of one run, with its XDMF sidecar `DIR/results.xmf`.
///
/// Holds the HDF5 handles; the file is closed when this value is dropped. Write from one thread.
#[derive(Debug)]
pub struct ResultsFile {
    /// The HDF5 file, open for writing.
    pub(crate) file: File,
    /// Path of `results.h5`.
    pub(crate) path: PathBuf,
    /// Path of the XDMF sidecar `results.xmf`.
    xmf_path: PathBuf,
    /// The `/timeseries` datasets.
    series: Series,
    /// The `/fields` group.
    fields: Group,
    /// Status records written so far.
    records: usize,
    /// Steps of the field snapshots written so far, in writing order.
    snapshots: Vec<u64>,
    /// Lattice dims `[nx, ny, nz]` of the snapshots written so far.
    field_dims: Option<[usize; 3]>,
}

impl ResultsFile {
    /// Creates DIR/results.h5 (truncating), with root attributes: "scene" (the effective scene TOML text, variable-length UTF-8 string),
    /// "clogsim_version", "source_commit", "protocol_version", and any extra (name, value) string attributes given; groups "/timeseries" and "/fields".
    ///
    /// The versions are stored as strings too (the crate version, [`crate::SOURCE_COMMIT`], and
    /// [`protocol::messages::PROTOCOL_VERSION`] in decimal). An extra attribute named like an earlier
    /// one replaces it. DIR is created if missing.
    pub fn create(
        dir: &Path,
        scene_toml: &str,
        attributes: &[(&str, String)],
    ) -> Result<ResultsFile, OutputError> {
        std::fs::create_dir_all(dir)
            .map_err(OutputError::io(dir, "creating the output directory"))?;
        let path = dir.join(H5_NAME);
        let file = File::create(&path).map_err(OutputError::hdf5(&path, "creating the file"))?;

        let versions = [
            ("scene", scene_toml.to_owned()),
            ("clogsim_version", env!("CARGO_PKG_VERSION").to_owned()),
            ("source_commit", crate::SOURCE_COMMIT.to_owned()),
            (
                "protocol_version",
                protocol::messages::PROTOCOL_VERSION.to_string(),
            ),
        ];
        for (name, value) in versions.iter().chain(attributes) {
            write_str_attr(&file, &path, name, value)?;
        }

        let timeseries = file
            .create_group("timeseries")
            .map_err(OutputError::hdf5(&path, "creating group /timeseries"))?;
        let series = Series {
            step: new_series::<u64>(&timeseries, &path, "step")?,
            mass: new_series::<f64>(&timeseries, &path, "mass")?,
            max_speed: new_series::<f64>(&timeseries, &path, "max_speed")?,
            flow_rate: new_series::<f64>(&timeseries, &path, "flow_rate")?,
            wall_seconds: new_series::<f64>(&timeseries, &path, "wall_seconds")?,
        };
        let fields = file
            .create_group("fields")
            .map_err(OutputError::hdf5(&path, "creating group /fields"))?;

        let results = ResultsFile {
            file,
            xmf_path: dir.join(XMF_NAME),
            path,
            series,
            fields,
            records: 0,
            snapshots: Vec::new(),
            field_dims: None,
        };
        results.flush()?;
        Ok(results)
    }

    /// Reopens `DIR/results.h5` of an interrupted run to continue it from step `keep_until`
    /// (`clogsim resume`): every `/timeseries` row of a later step and every field snapshot of a
    /// later step is removed (they were written after the checkpoint the run resumes from), as is
    /// a `first_overlap_step` attribute of a later step, the sidecar is rewritten, and appending
    /// goes on from there.
    pub fn reopen(dir: &Path, keep_until: u64) -> Result<ResultsFile, OutputError> {
        let path = dir.join(H5_NAME);
        let err = OutputError::hdf5;
        let file = open_for_writing(&path).map_err(err(&path, "opening for resuming"))?;
        forget_overlap_after(&file, &path, keep_until)?;
        let ts = file
            .group("timeseries")
            .map_err(err(&path, "opening /timeseries"))?;
        let open = |name: &str| {
            ts.dataset(name)
                .map_err(err(&path, &format!("opening /timeseries/{name}")))
        };
        let series = Series {
            step: open("step")?,
            mass: open("mass")?,
            max_speed: open("max_speed")?,
            flow_rate: open("flow_rate")?,
            wall_seconds: open("wall_seconds")?,
        };
        let steps = series
            .step
            .read_raw::<u64>()
            .map_err(err(&path, "reading /timeseries/step"))?;
        let records = steps.iter().take_while(|&&s| s <= keep_until).count();
        for ds in [
            &series.step,
            &series.mass,
            &series.max_speed,
            &series.flow_rate,
            &series.wall_seconds,
        ] {
            ds.resize(records)
                .map_err(err(&path, "truncating /timeseries after the checkpoint"))?;
        }
        let fields = file
            .group("fields")
            .map_err(err(&path, "opening /fields"))?;
        let mut snapshots = Vec::new();
        let mut field_dims = None;
        for name in fields
            .member_names()
            .map_err(err(&path, "listing /fields"))?
        {
            let Some(step) = name
                .strip_prefix("step_")
                .and_then(|d| d.parse::<u64>().ok())
            else {
                continue;
            };
            if step > keep_until {
                fields
                    .unlink(&name)
                    .map_err(err(&path, &format!("removing /fields/{name}")))?;
                continue;
            }
            if field_dims.is_none() {
                let shape = fields
                    .dataset(&format!("{name}/density"))
                    .map_err(err(&path, &format!("opening /fields/{name}/density")))?
                    .shape();
                if let [nz, ny, nx] = shape[..] {
                    field_dims = Some([nx, ny, nz]);
                }
            }
            snapshots.push(step);
        }
        snapshots.sort_unstable();
        let results = ResultsFile {
            file,
            xmf_path: dir.join(XMF_NAME),
            path,
            series,
            fields,
            records,
            snapshots,
            field_dims,
        };
        if let Some(dims) = results.field_dims {
            write_xdmf(&results.xmf_path, H5_NAME, dims, &results.snapshots)?;
        }
        results.flush()?;
        Ok(results)
    }

    /// Appends one record to the resizable, chunked 1-D datasets /timeseries/step (u64), /timeseries/mass, /timeseries/max_speed,
    /// /timeseries/flow_rate, /timeseries/wall_seconds (f64). Flushes the file afterwards (the file must stay valid/readable if the
    /// process is killed later).
    pub fn append_status(&mut self, r: &StatusRecord) -> Result<(), OutputError> {
        let n = self.records;
        let path = &self.path;
        let s = &self.series;
        append_element(&s.step, path, ("/timeseries", "step"), n, r.step)?;
        append_element(&s.mass, path, ("/timeseries", "mass"), n, r.mass)?;
        append_element(
            &s.max_speed,
            path,
            ("/timeseries", "max_speed"),
            n,
            r.max_speed,
        )?;
        append_element(
            &s.flow_rate,
            path,
            ("/timeseries", "flow_rate"),
            n,
            r.flow_rate,
        )?;
        append_element(
            &s.wall_seconds,
            path,
            ("/timeseries", "wall_seconds"),
            n,
            r.wall_seconds,
        )?;
        self.records = n + 1;
        self.flush()
    }

    /// Writes a field snapshot of step `step`: `interleaved` holds per lattice node (ux, uy, uz, rho), node order z-slowest, x-fastest
    /// (index (z*ny + y)*nx + x), dims = [nx, ny, nz]. Creates /fields/step_{step:010}/velocity as f64 with shape (nz, ny, nx, 3) and
    /// /fields/step_{step:010}/density shape (nz, ny, nx), attribute "step" on the group; then (re)writes the XDMF sidecar
    /// DIR/results.xmf listing all snapshots written so far, and flushes. Returns an error (not a panic) if interleaved.len() != 4*nx*ny*nz.
    ///
    /// Velocity is in lattice spacings per time step, density in lattice density units (reference
    /// density 1). Also an error: a zero dimension, dims differing from an earlier snapshot's (the
    /// sidecar describes one lattice), or a step already written. The HDF5 file is flushed before
    /// the sidecar is replaced, so the sidecar never names data that is not on disk.
    pub fn write_fields(
        &mut self,
        step: u64,
        dims: [usize; 3],
        interleaved: &[f64],
    ) -> Result<(), OutputError> {
        let path = &self.path;
        let [nx, ny, nz] = dims;
        let nodes = nx
            .checked_mul(ny)
            .and_then(|n| n.checked_mul(nz))
            .filter(|&n| n > 0 && n.checked_mul(4).is_some())
            .ok_or_else(|| OutputError::invalid(path, format!("invalid lattice dims {dims:?}")))?;
        if interleaved.len() != 4 * nodes {
            return Err(OutputError::invalid(
                path,
                format!(
                    "field snapshot of step {step}: {} values given, dims {dims:?} need 4*{nodes} = {}",
                    interleaved.len(),
                    4 * nodes
                ),
            ));
        }
        if let Some(old) = self.field_dims
            && old != dims
        {
            return Err(OutputError::invalid(
                path,
                format!("field snapshot of step {step} has dims {dims:?}, earlier ones {old:?}"),
            ));
        }
        let name = format!("step_{step:010}");
        if self.fields.link_exists(&name) {
            return Err(OutputError::invalid(
                path,
                format!("/fields/{name} already written"),
            ));
        }

        let mut velocity = Vec::with_capacity(3 * nodes);
        let mut density = Vec::with_capacity(nodes);
        for node in interleaved.chunks_exact(4) {
            velocity.extend_from_slice(&node[..3]);
            density.push(node[3]);
        }

        let what = format!("writing /fields/{name}");
        let err = OutputError::hdf5;
        let group = self.fields.create_group(&name).map_err(err(path, &what))?;
        group
            .new_attr::<u64>()
            .shape(())
            .create("step")
            .and_then(|a| a.as_writer().write_scalar(&step))
            .map_err(err(path, &what))?;
        group
            .new_dataset::<f64>()
            .shape([nz, ny, nx, 3])
            .create("velocity")
            .and_then(|d| d.as_writer().write_raw(velocity.as_slice()))
            .map_err(err(path, &what))?;
        group
            .new_dataset::<f64>()
            .shape([nz, ny, nx])
            .create("density")
            .and_then(|d| d.as_writer().write_raw(density.as_slice()))
            .map_err(err(path, &what))?;
        self.flush()?;

        self.snapshots.push(step);
        self.field_dims = Some(dims);
        write_xdmf(&self.xmf_path, H5_NAME, dims, &self.snapshots)
    }

    /// Sets (or overwrites) a root string attribute, e.g. "run_state" = "completed" / "failed: ...", then flushes.
    pub fn set_attribute(&mut self, name: &str, value: &str) -> Result<(), OutputError> {
        write_str_attr(&self.file, &self.path, name, value)?;
        self.flush()
    }

    /// The root attribute `name` as text (a string attribute), `None` if the file has none.
    pub fn string_attribute(&self, name: &str) -> Result<Option<String>, OutputError> {
        root_string_attribute(&self.file, &self.path, name)
    }

    /// Number of status records written.
    pub fn records(&self) -> usize {
        self.records
    }

    /// Path of results.h5.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Flushes the HDF5 file to the storage medium.
    fn flush(&self) -> Result<(), OutputError> {
        self.file
            .flush()
            .map_err(OutputError::hdf5(&self.path, "flushing"))
    }
}

/// Reads the fluid status time series (lattice units, see [`StatusRecord`]) back from a results
/// file written by [`ResultsFile`].
///
/// If the five datasets differ in length (a run killed between two of their writes), the records
/// all of them hold are returned.
pub fn read_timeseries(path: &Path) -> Result<Vec<StatusRecord>, OutputError> {
    let file = open_for_reading(path).map_err(OutputError::hdf5(path, "opening for reading"))?;
    let read_u64 = |name: &str| {
        file.dataset(name)
            .and_then(|d| d.read_raw::<u64>())
            .map_err(OutputError::hdf5(path, &format!("reading {name}")))
    };
    let read_f64 = |name: &str| {
        file.dataset(name)
            .and_then(|d| d.read_raw::<f64>())
            .map_err(OutputError::hdf5(path, &format!("reading {name}")))
    };
    let step = read_u64("timeseries/step")?;
    let mass = read_f64("timeseries/mass")?;
    let max_speed = read_f64("timeseries/max_speed")?;
    let flow_rate = read_f64("timeseries/flow_rate")?;
    let wall_seconds = read_f64("timeseries/wall_seconds")?;
    let lens = [
        step.len(),
        mass.len(),
        max_speed.len(),
        flow_rate.len(),
        wall_seconds.len(),
    ];
    let n = lens.iter().copied().min().unwrap_or(0);
    if lens.iter().any(|&l| l != n) {
        tracing::warn!(path = %path.display(), ?lens, "time-series datasets differ in length; reading {n} records");
    }
    Ok((0..n)
        .map(|i| StatusRecord {
            step: step[i],
            mass: mass[i],
            max_speed: max_speed[i],
            flow_rate: flow_rate[i],
            wall_seconds: wall_seconds[i],
        })
        .collect())
}

/// Creates an empty, resizable, chunked 1-D dataset `name` of element type `T` in `group`.
fn new_series<T: hdf5::H5Type>(
    group: &Group,
    path: &Path,
    name: &str,
) -> Result<Dataset, OutputError> {
    group
        .new_dataset::<T>()
        .shape((0..,))
        .chunk(SERIES_CHUNK)
        .create(name)
        .map_err(OutputError::hdf5(
            path,
            &format!("creating /timeseries/{name}"),
        ))
}

/// Writes the scalar variable-length UTF-8 string attribute `name` = `value` on `loc`, replacing
/// any attribute of that name.
pub(crate) fn write_str_attr(
    loc: &Location,
    path: &Path,
    name: &str,
    value: &str,
) -> Result<(), OutputError> {
    let what = format!("writing attribute {name:?}");
    let value: VarLenUnicode = value
        .parse()
        .map_err(|e| OutputError::invalid(path, format!("{what}: {e}")))?;
    let exists = loc
        .attr_names()
        .map_err(OutputError::hdf5(path, &what))?
        .iter()
        .any(|n| n == name);
    if exists {
        loc.delete_attr(name)
            .map_err(OutputError::hdf5(path, &what))?;
    }
    loc.new_attr::<VarLenUnicode>()
        .shape(())
        .create(name)
        .and_then(|a| a.as_writer().write_scalar(&value))
        .map_err(OutputError::hdf5(path, &what))
}

/// The `K` datasets of `sets` as an array, or the first error.
pub(super) fn all_datasets<const K: usize>(
    sets: [Result<hdf5::Dataset, OutputError>; K],
) -> Result<[hdf5::Dataset; K], OutputError> {
    let mut out = Vec::with_capacity(K);
    for set in sets {
        out.push(set?);
    }
    Ok(out
        .try_into()
        .unwrap_or_else(|_| unreachable!("K results give K datasets")))
}

/// Root attribute of `results.h5`: the first status step at which the minimum gap was negative
/// (a membrane node crossed another capsule's membrane or a wall), as decimal text; absent if
/// that never happened.
pub const FIRST_OVERLAP_STEP: &str = "first_overlap_step";

/// Removes the root attribute `first_overlap_step` when it names a step after `keep_until`: that
/// overlap lies in the part of the run a resume computes again (runs are deterministic, so the
/// resumed run sets it again when it gets there, unless it stops earlier).
/// The root attribute `name` of `file` (at `path`) as text (a string attribute), `None` if the
/// file has none.
fn root_string_attribute(
    file: &File,
    path: &Path,
    name: &str,
) -> Result<Option<String>, OutputError> {
    let what = format!("reading the root attribute {name:?} (a string)");
    let names = file.attr_names().map_err(OutputError::hdf5(path, &what))?;
    if !names.iter().any(|n| n == name) {
        return Ok(None);
    }
    file.attr(name)
        .and_then(|a| a.read_scalar::<VarLenUnicode>())
        .map(|v| Some(v.as_str().to_owned()))
        .map_err(OutputError::hdf5(path, &what))
}

fn forget_overlap_after(file: &File, path: &Path, keep_until: u64) -> Result<(), OutputError> {
    let Some(value) = root_string_attribute(file, path, FIRST_OVERLAP_STEP)? else {
        return Ok(());
    };
    let step = value.as_str().parse::<u64>().ok();
    if step.is_none() {
        tracing::warn!(
            file = %path.display(),
            value = value.as_str(),
            "first_overlap_step is not a step number; removed (the resumed run sets it again at its next overlap)"
        );
    }
    if step.is_none_or(|step| step > keep_until) {
        file.delete_attr(FIRST_OVERLAP_STEP)
            .map_err(OutputError::hdf5(
                path,
                "removing the attribute first_overlap_step",
            ))?;
    }
    Ok(())
}
