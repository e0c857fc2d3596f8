//! Reading what the figures need from `results.h5`: the scene, the clogging series and
//! attributes, and the capsule meshes. The file is opened read-only with HDF5 file locking off, so
//! a running simulation that holds the file open does not stop the plot (and is not disturbed).
//!
//! Lattice units throughout: lengths in lattice spacings, time in time steps.

use std::path::{Path, PathBuf};

use hdf5::types::{VarLenAscii, VarLenUnicode};
use hdf5::{File, Location};
use protocol::scene::{ClogClock, Scene, parse_scene};

use super::PlotError;

/// An open results file and the scene it was written for.
pub struct Results {
    /// Path of `results.h5`.
    pub path: PathBuf,
    /// The file, open read-only.
    file: File,
    /// The effective scene (root attribute `scene`).
    pub scene: Scene,
}

/// The clogging time series of `/clogging`, trimmed to the rows every dataset holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Clogging {
    /// Lattice step of each row.
    pub step: Vec<u64>,
    /// Time of each row (time steps).
    pub time: Vec<f64>,
    /// N(t): capsules whose centroid has passed the constriction exit.
    pub escapees: Vec<u64>,
    /// Capsules still simulated.
    pub present: Vec<u64>,
}

/// The outcome of the clog detection (root attributes; each may be absent).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ClogOutcome {
    /// `clog_state`: "evacuated", "clogged", "undecided", "running", "interrupted" or "failed".
    pub state: Option<String>,
    /// `clog_reason`: why the state was decided.
    pub reason: Option<String>,
    /// `clog_decided_step`: the step at which the state was decided.
    pub decided_step: Option<f64>,
    /// `t_evac`: time (time steps) at which every capsule had escaped.
    pub t_evac: Option<f64>,
}

/// One capsule mesh `/capsules/mesh/SSSSSSSSSS`.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Lattice step (attribute `step`).
    pub step: u64,
    /// Time in time steps (attribute `time`).
    pub time: f64,
    /// Original index of each capsule the mesh holds (attribute `capsule_ids`, else 0 … N − 1).
    pub ids: Vec<u32>,
    /// Node positions (lattice spacings), capsule after capsule, `nodes_per_capsule` each.
    pub nodes: Vec<[f64; 3]>,
    /// n: nodes per capsule.
    pub nodes_per_capsule: usize,
}

impl Mesh {
    /// The capsules of the mesh: (original id, its n node positions).
    pub fn capsules(&self) -> impl Iterator<Item = (u32, &[[f64; 3]])> {
        self.ids
            .iter()
            .copied()
            .zip(self.nodes.chunks_exact(self.nodes_per_capsule))
    }
}

/// A dataset read whole: its values in row-major order and its shape.
pub type Dataset<T> = (Vec<T>, Vec<usize>);

/// The length all series can be read to: the shortest of `lengths` (0 for none). A run killed
/// between the appends of one row leaves some datasets a row longer than others.
pub fn common_len(lengths: &[usize]) -> usize {
    lengths.iter().copied().min().unwrap_or(0)
}

/// `text` as a finite number; `None` for "nan", "", or anything else that is not one.
pub fn parse_number(text: &str) -> Option<f64> {
    text.trim().parse::<f64>().ok().filter(|v| v.is_finite())
}

impl Results {
    /// Opens `path` read-only (file locking off) and parses its root attribute `scene`.
    pub fn open(path: &Path) -> Result<Results, PlotError> {
        let file = File::with_options()
            .with_fapl(|p| p.file_locking(false))
            .open(path)
            .map_err(|source| PlotError::Open {
                path: path.to_path_buf(),
                source,
            })?;
        let text = string_attr(&file, "scene")
            .map_err(hdf5_err(path, "reading the root attribute `scene`"))?
            .ok_or_else(|| PlotError::Missing {
                path: path.to_path_buf(),
                item: "root attribute `scene`".into(),
                hint:
                    "every results.h5 written by `clogsim run` has one; is this file from clogsim?"
                        .into(),
            })?;
        let origin = format!("{} (root attribute `scene`)", path.display());
        let scene =
            parse_scene(&text, &origin, "scene", &[]).map_err(|source| PlotError::Scene {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Results {
            path: path.to_path_buf(),
            file,
            scene,
        })
    }

    /// The `/clogging` series, trimmed to their common length.
    ///
    /// [`PlotError::NoData`] (for `figure`) when `/clogging` or one of its datasets is absent, or
    /// when no row is complete.
    pub fn clogging(&self, figure: &'static str) -> Result<Clogging, PlotError> {
        let path = &self.path;
        let no_data = |item: &str, reason: &str| PlotError::NoData {
            path: path.clone(),
            item: item.to_owned(),
            reason: reason.to_owned(),
            figure,
        };
        let old_file = "this results file comes from a run without capsules (or from clogsim < 0.2, \
                        which did not count escapees)";
        if !self.file.link_exists("clogging") {
            return Err(no_data("/clogging", old_file));
        }
        let group = self
            .file
            .group("clogging")
            .map_err(hdf5_err(path, "opening group /clogging"))?;
        let missing = |name: &str| no_data(&format!("/clogging/{name}"), old_file);
        let step = read_series::<u64>(&group, path, "step", missing)?;
        let time = read_series::<f64>(&group, path, "time", missing)?;
        let escapees = read_series::<u64>(&group, path, "escapees", missing)?;
        let present = read_series::<u64>(&group, path, "present", missing)?;
        let rows = common_len(&[step.len(), time.len(), escapees.len(), present.len()]);
        if rows == 0 {
            return Err(no_data(
                "row in /clogging",
                "the run stopped before its first status record",
            ));
        }
        Ok(Clogging {
            step: step[..rows].to_vec(),
            time: time[..rows].to_vec(),
            escapees: escapees[..rows].to_vec(),
            present: present[..rows].to_vec(),
        })
    }

    /// The dataset `name` (a path from the root, e.g. `capsules/series/centroid`) as a flat
    /// vector of `T` in row-major order, with its shape; `None` when the file has no such
    /// dataset.
    pub fn dataset<T: hdf5::H5Type>(&self, name: &str) -> Result<Option<Dataset<T>>, PlotError> {
        let path = &self.path;
        let mut prefix = String::new();
        for part in name.split('/') {
            if !prefix.is_empty() {
                prefix.push('/');
            }
            prefix.push_str(part);
            if !self.file.link_exists(&prefix) {
                return Ok(None);
            }
        }
        let what = format!("reading /{name}");
        let ds = self.file.dataset(name).map_err(hdf5_err(path, &what))?;
        let shape = ds.shape();
        let data = ds.read_raw::<T>().map_err(hdf5_err(path, &what))?;
        Ok(Some((data, shape)))
    }

    /// The clock the run counted its clog criterion on, from the attribute `clock` of
    /// `/clogging`: `None` for a file without `/clogging` (no criterion ran), the flow clock
    /// for one written by a clogsim older than the choice of clock (the only clock it had).
    pub fn clog_clock(&self) -> Result<Option<ClogClock>, PlotError> {
        let path = &self.path;
        if !self.file.link_exists("clogging") {
            return Ok(None);
        }
        let group = self
            .file
            .group("clogging")
            .map_err(hdf5_err(path, "opening group /clogging"))?;
        let name = string_attr(&group, "clock").map_err(hdf5_err(
            path,
            "reading the attribute `clock` of /clogging (a string)",
        ))?;
        match name {
            None => Ok(Some(ClogClock::Flow)),
            Some(n) => ClogClock::from_name(&n)
                .map(Some)
                .ok_or_else(|| PlotError::Invalid {
                    path: path.clone(),
                    item: "the attribute `clock` of /clogging".into(),
                    problem: format!("is {n:?}; expected \"free-flow\" or \"flow\""),
                }),
        }
    }

    /// The clog-detection attributes; absent ones (or "nan") are `None`.
    pub fn clog_outcome(&self) -> Result<ClogOutcome, PlotError> {
        let attr = |name: &str| {
            string_attr(&self.file, name).map_err(hdf5_err(
                &self.path,
                &format!("reading the root attribute `{name}` (a string)"),
            ))
        };
        let number = |name: &str| attr(name).map(|v| v.as_deref().and_then(parse_number));
        Ok(ClogOutcome {
            state: attr("clog_state")?,
            reason: attr("clog_reason")?,
            decided_step: number("clog_decided_step")?,
            t_evac: number("t_evac")?,
        })
    }

    /// (N, n): capsules and nodes per capsule, from the attributes of `/capsules`.
    ///
    /// [`PlotError::NoData`] (for `figure`) when the file has no `/capsules`.
    pub fn capsule_layout(&self, figure: &'static str) -> Result<(usize, usize), PlotError> {
        let path = &self.path;
        if !self.file.link_exists("capsules") {
            return Err(PlotError::NoData {
                path: path.clone(),
                item: "/capsules".into(),
                reason: "the run had no capsules (a pure-fluid scene)".into(),
                figure,
            });
        }
        let group = self
            .file
            .group("capsules")
            .map_err(hdf5_err(path, "opening group /capsules"))?;
        let get = |name: &str| -> Result<usize, PlotError> {
            let what = format!("reading attribute `{name}` of /capsules (an unsigned integer)");
            let v: u64 = group
                .attr(name)
                .and_then(|a| a.read_scalar())
                .map_err(hdf5_err(path, &what))?;
            usize::try_from(v)
                .ok()
                .filter(|&v| v > 0)
                .ok_or_else(|| PlotError::Invalid {
                    path: path.clone(),
                    item: format!("attribute `{name}` of /capsules"),
                    problem: format!("is {v}, expected at least 1"),
                })
        };
        Ok((get("count")?, get("nodes_per_capsule")?))
    }

    /// Names of the datasets in `/capsules/mesh`, in step order (empty if there is no such group).
    pub fn mesh_names(&self) -> Result<Vec<String>, PlotError> {
        if !self.file.link_exists("capsules") || !self.file.link_exists("capsules/mesh") {
            return Ok(Vec::new());
        }
        let mut names = self
            .file
            .group("capsules/mesh")
            .and_then(|g| g.member_names())
            .map_err(hdf5_err(&self.path, "listing /capsules/mesh"))?;
        // Ten-digit step names: by length, then text, is numeric order.
        names.sort_by(|a, b| a.len().cmp(&b.len()).then_with(|| a.cmp(b)));
        Ok(names)
    }

    /// Reads `/capsules/mesh/<name>` of a file with `count` capsules of `n` nodes each.
    pub fn mesh(&self, name: &str, count: usize, n: usize) -> Result<Mesh, PlotError> {
        let path = &self.path;
        let item = format!("/capsules/mesh/{name}");
        let what = format!("reading {item}");
        let invalid = |problem: String| PlotError::Invalid {
            path: path.clone(),
            item: item.clone(),
            problem,
        };
        let ds = self
            .file
            .dataset(&format!("capsules/mesh/{name}"))
            .map_err(hdf5_err(path, &what))?;
        let shape = ds.shape();
        let rows = match shape[..] {
            [rows, 3] if rows % n == 0 => rows,
            _ => {
                return Err(invalid(format!(
                    "has shape {shape:?}, expected (M·{n}, 3): node positions of M capsules of {n} nodes"
                )));
            }
        };
        let flat = ds.read_raw::<f64>().map_err(hdf5_err(path, &what))?;
        let nodes: Vec<[f64; 3]> = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let attr_what = |a: &str| format!("reading attribute `{a}` of {item}");
        let step: u64 = ds
            .attr("step")
            .and_then(|a| a.read_scalar())
            .map_err(hdf5_err(path, &attr_what("step")))?;
        let time: f64 = ds
            .attr("time")
            .and_then(|a| a.read_scalar())
            .map_err(hdf5_err(path, &attr_what("time")))?;
        let has_ids = ds
            .attr_names()
            .map_err(hdf5_err(path, &attr_what("capsule_ids")))?
            .iter()
            .any(|a| a == "capsule_ids");
        let held = rows / n;
        let ids: Vec<u32> = if has_ids {
            let ids = ds
                .attr("capsule_ids")
                .and_then(|a| a.read_raw::<u32>())
                .map_err(hdf5_err(path, &attr_what("capsule_ids")))?;
            if ids.len() != held {
                return Err(invalid(format!(
                    "attribute `capsule_ids` names {} capsules but the dataset holds {held} ({rows} rows of {n} nodes)",
                    ids.len()
                )));
            }
            if let Some(bad) = ids.iter().find(|&&i| i as usize >= count) {
                return Err(invalid(format!(
                    "attribute `capsule_ids` holds {bad}, but the run has only {count} capsules (ids 0 … {})",
                    count - 1
                )));
            }
            ids
        } else if held == count {
            (0..count as u32).collect()
        } else {
            return Err(invalid(format!(
                "holds {held} capsules ({rows} rows of {n} nodes) but has no attribute `capsule_ids` \
                 saying which; without it every one of the {count} capsules must be there"
            )));
        };
        Ok(Mesh {
            step,
            time,
            ids,
            nodes,
            nodes_per_capsule: n,
        })
    }
}

/// The 1-D dataset `/clogging/<name>` of `group` as `T`; `missing(name)` if it is absent.
fn read_series<T: hdf5::H5Type>(
    group: &hdf5::Group,
    path: &Path,
    name: &str,
    missing: impl Fn(&str) -> PlotError,
) -> Result<Vec<T>, PlotError> {
    if !group.link_exists(name) {
        return Err(missing(name));
    }
    let what = format!("reading /clogging/{name} (a 1-D dataset)");
    let ds = group.dataset(name).map_err(hdf5_err(path, &what))?;
    if ds.ndim() != 1 {
        return Err(PlotError::Invalid {
            path: path.to_path_buf(),
            item: format!("/clogging/{name}"),
            problem: format!(
                "has shape {:?}, expected one dimension (one value per row)",
                ds.shape()
            ),
        });
    }
    ds.read_raw::<T>().map_err(hdf5_err(path, &what))
}

/// Maps an HDF5 error to [`PlotError::Hdf5`] naming `path` and `what`.
fn hdf5_err<'a>(path: &'a Path, what: &'a str) -> impl FnOnce(hdf5::Error) -> PlotError + 'a {
    move |source| PlotError::Hdf5 {
        path: path.to_path_buf(),
        what: what.to_owned(),
        source,
    }
}

/// The scalar attribute `name` of `loc` as text: a UTF-8 or ASCII string as is, a number in
/// decimal; `None` if there is no such attribute.
fn string_attr(loc: &Location, name: &str) -> Result<Option<String>, hdf5::Error> {
    if !loc.attr_names()?.iter().any(|n| n == name) {
        return Ok(None);
    }
    let a = loc.attr(name)?;
    if let Ok(s) = a.read_scalar::<VarLenUnicode>() {
        return Ok(Some(s.as_str().to_owned()));
    }
    if let Ok(s) = a.read_scalar::<VarLenAscii>() {
        return Ok(Some(s.as_str().to_owned()));
    }
    if let Ok(v) = a.read_scalar::<u64>() {
        return Ok(Some(v.to_string()));
    }
    a.read_scalar::<f64>().map(|v| Some(v.to_string()))
}

#[cfg(test)]
mod tests {
    use super::{common_len, parse_number};

    #[test]
    fn series_are_trimmed_to_the_shortest() {
        assert_eq!(common_len(&[5, 4, 5, 5]), 4);
        assert_eq!(common_len(&[3, 3]), 3);
        assert_eq!(common_len(&[0, 7]), 0);
        assert_eq!(common_len(&[]), 0);
    }

    #[test]
    fn numbers_as_strings() {
        assert_eq!(parse_number(" 1200 "), Some(1200.0));
        assert_eq!(parse_number("3.5e4"), Some(35000.0));
        assert_eq!(parse_number("nan"), None);
        assert_eq!(parse_number("NaN"), None);
        assert_eq!(parse_number(""), None);
        assert_eq!(parse_number("inf"), None);
    }
}
