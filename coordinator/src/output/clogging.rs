//! Escapee and clog output in `results.h5` (docs/CLOGGING.md):
//!
//! - group `/clogging`, resizable 1-D datasets with one row per status record (S rows):
//!   `step` (u64), `time` (f64, time steps), `escapees` (u64, N(t)), `present` (u64, capsules
//!   still simulated), `flow_throughs` (f64, τ = ∫Q dt / V_c so far), `since_progress` (f64,
//!   flow-through times of the opening since the last progress);
//! - `/clogging/escape_step` (N, i64): the record step at which each capsule (original index)
//!   passed the constriction exit, −1 if it has not; `/clogging/escape_time` (N, f64, NaN if not);
//! - `/clogging/blockages` (K × 3, f64): start step, end step (NaN while still blocked), length
//!   in flow-through times of the opening — every stretch without progress of at least
//!   `run.clog.blockage` t_c; the ended ones are transient blockages;
//! - group attributes `exit_z`, `opening_volume` V_c, `window`, `blockage`, `progress` (f64),
//!   `watch` (string, `entrance`, `upstream` or `opening`: the capsules watched for progress),
//!   `entrance_z` (f64, the upstream end of the entrance zone; used with `watch = entrance`
//!   and `opening`) and `clock` (string, `free-flow` or `flow`: the flow rate of t_c = V_c/Q
//!   that `flow_throughs`, `since_progress` and the blockage lengths are counted in). A file
//!   begun by a clogsim without the last three gets them when a newer one resumes it
//!   (`clock` = `flow` then: such a run keeps the flow clock it began with).
//!
//! The decision itself (state, reason, step, T_evac) is written as root attributes by the run.
//! Rows are appended `step` last, so after a crash `step` is the shortest dataset.

use std::path::{Path, PathBuf};

use hdf5::{Dataset, File, Group};
use protocol::scene::{ClogClock, ClogWatched};

use super::append::append_element;
use super::results_file::{OutputError, ResultsFile, SERIES_CHUNK, all_datasets, write_str_attr};
use crate::clog::{Blockage, ClogRecord};

/// Element type of a `/clogging` series.
#[derive(Debug, Clone, Copy)]
enum Element {
    F64,
    U64,
}

/// The per-record series of `/clogging`, in writing order (`step` last, so that after a
/// crash it is the shortest).
const SERIES: [(&str, Element); 6] = [
    ("time", Element::F64),
    ("escapees", Element::U64),
    ("present", Element::U64),
    ("flow_throughs", Element::F64),
    ("since_progress", Element::F64),
    ("step", Element::U64),
];

/// Position of `step` in [`SERIES`]: the last.
const STEP: usize = SERIES.len() - 1;

/// One record's value of a series of [`SERIES`].
#[derive(Debug, Clone, Copy)]
enum Value {
    F64(f64),
    U64(u64),
}

/// Writer of `/clogging`.
#[derive(Debug)]
pub struct ClogOutput {
    file: File,
    path: PathBuf,
    group: Group,
    /// The datasets of [`SERIES`], in its order.
    series: [Dataset; 6],
    escape_step: Dataset,
    escape_time: Dataset,
    rows: usize,
    blockages_written: Vec<Blockage>,
}

/// The fixed numbers of the criterion, stored as attributes of `/clogging`.
#[derive(Debug, Clone, Copy)]
pub struct ClogLayout {
    /// N: capsules at the start.
    pub capsules: usize,
    /// z_exit.
    pub exit_z: f64,
    /// V_c.
    pub opening_volume: f64,
    /// Window (t_c).
    pub window: f64,
    /// Blockage threshold (t_c).
    pub blockage: f64,
    /// Progress threshold (d).
    pub progress: f64,
    /// The capsules watched for progress (`run.clog.watch`).
    pub watch: ClogWatched,
    /// Upstream end z of the entrance zone (Δx).
    pub entrance_z: f64,
    /// The clock the run's τ is counted on.
    pub clock: ClogClock,
}

impl ClogLayout {
    /// Writes the criterion's attributes on `/clogging` that it does not have yet.
    fn write_missing_attributes(&self, group: &Group, path: &Path) -> Result<(), OutputError> {
        let err = OutputError::hdf5;
        let names = group
            .attr_names()
            .map_err(err(path, "listing the attributes of /clogging"))?;
        let has = |name: &str| names.iter().any(|n| n == name);
        for (name, v) in [
            ("exit_z", self.exit_z),
            ("opening_volume", self.opening_volume),
            ("window", self.window),
            ("blockage", self.blockage),
            ("progress", self.progress),
            ("entrance_z", self.entrance_z),
        ] {
            if has(name) {
                continue;
            }
            group
                .new_attr::<f64>()
                .shape(())
                .create(name)
                .and_then(|a| a.as_writer().write_scalar(&v))
                .map_err(err(path, &format!("writing /clogging attribute {name}")))?;
        }
        if !has("watch") {
            write_str_attr(group, path, "watch", self.watch.name())?;
        }
        if !has("clock") {
            write_str_attr(group, path, "clock", self.clock.name())?;
        }
        Ok(())
    }
}

impl ResultsFile {
    /// Creates `/clogging` with empty series and `escape_step` = −1 for every capsule.
    pub fn clog_output(&self, layout: &ClogLayout) -> Result<ClogOutput, OutputError> {
        let path = self.path.clone();
        let file = self.file.clone();
        let err = OutputError::hdf5;
        if file.link_exists("clogging") {
            return Err(OutputError::invalid(&path, "/clogging already written"));
        }
        let group = file
            .create_group("clogging")
            .map_err(err(&path, "creating group /clogging"))?;
        layout.write_missing_attributes(&group, &path)?;
        let series = all_datasets(SERIES.map(|(name, element)| {
            let b = match element {
                Element::F64 => group.new_dataset::<f64>(),
                Element::U64 => group.new_dataset::<u64>(),
            };
            b.shape((0..,))
                .chunk(SERIES_CHUNK)
                .create(name)
                .map_err(err(&path, &format!("creating /clogging/{name}")))
        }))?;
        let n = layout.capsules;
        let escape_step = group
            .new_dataset::<i64>()
            .shape([n])
            .create("escape_step")
            .map_err(err(&path, "creating /clogging/escape_step"))?;
        let escape_time = group
            .new_dataset::<f64>()
            .shape([n])
            .create("escape_time")
            .map_err(err(&path, "creating /clogging/escape_time"))?;
        let out = ClogOutput {
            series,
            escape_step,
            escape_time,
            group,
            rows: 0,
            blockages_written: Vec::new(),
            file,
            path,
        };
        out.write_escapes(&vec![None; n])?;
        out.write_blockages(&[])?;
        out.flush()?;
        Ok(out)
    }
}

impl ClogOutput {
    /// Reopens `/clogging` of an interrupted run to continue from step `keep_until` (rows of
    /// later steps are removed; escapes and blockages are rewritten at the next record); the
    /// attributes of `layout` that the file lacks (written by an older clogsim) are added.
    pub fn reopen(
        results: &ResultsFile,
        keep_until: u64,
        layout: &ClogLayout,
    ) -> Result<ClogOutput, OutputError> {
        let path = results.path.clone();
        let file = results.file.clone();
        let err = OutputError::hdf5;
        let group = file
            .group("clogging")
            .map_err(err(&path, "opening /clogging"))?;
        layout.write_missing_attributes(&group, &path)?;
        let open = |name: &str| {
            group
                .dataset(name)
                .map_err(err(&path, &format!("opening /clogging/{name}")))
        };
        let series = all_datasets(SERIES.map(|(name, _)| open(name)))?;
        let steps = series[STEP]
            .read_raw::<u64>()
            .map_err(err(&path, "reading /clogging/step"))?;
        let rows = steps.iter().take_while(|&&s| s <= keep_until).count();
        let out = ClogOutput {
            series,
            escape_step: open("escape_step")?,
            escape_time: open("escape_time")?,
            group,
            rows,
            blockages_written: vec![Blockage {
                start_step: u64::MAX,
                end_step: None,
                flow_throughs: f64::NAN,
            }],
            file,
            path,
        };
        for ds in &out.series {
            ds.resize(rows)
                .map_err(err(&out.path, "truncating /clogging after the checkpoint"))?;
        }
        out.flush()?;
        Ok(out)
    }

    /// Appends one record, rewrites the escape steps and (if changed) the blockages, flushes.
    pub fn append(
        &mut self,
        r: &ClogRecord,
        escape_steps: &[Option<u64>],
        blockages: &[Blockage],
    ) -> Result<(), OutputError> {
        let n = self.rows;
        let path = &self.path;
        // In the order of SERIES.
        let values = [
            Value::F64(r.step as f64),
            Value::U64(r.escapees as u64),
            Value::U64(r.present as u64),
            Value::F64(r.flow_throughs),
            Value::F64(r.since_progress),
            Value::U64(r.step),
        ];
        for ((ds, (name, _)), value) in self.series.iter().zip(SERIES).zip(values) {
            match value {
                Value::F64(v) => append_element(ds, path, ("/clogging", name), n, v)?,
                Value::U64(v) => append_element(ds, path, ("/clogging", name), n, v)?,
            }
        }
        self.rows = n + 1;
        self.write_escapes(escape_steps)?;
        if blockages != self.blockages_written.as_slice() {
            self.write_blockages(blockages)?;
            self.blockages_written = blockages.to_vec();
        }
        self.flush()
    }

    /// Rows written.
    pub fn rows(&self) -> usize {
        self.rows
    }

    fn write_escapes(&self, escape_steps: &[Option<u64>]) -> Result<(), OutputError> {
        let steps: Vec<i64> = escape_steps
            .iter()
            .map(|s| s.map_or(-1, |s| s as i64))
            .collect();
        let times: Vec<f64> = escape_steps
            .iter()
            .map(|s| s.map_or(f64::NAN, |s| s as f64))
            .collect();
        self.escape_step
            .as_writer()
            .write_raw(&steps)
            .map_err(OutputError::hdf5(
                &self.path,
                "writing /clogging/escape_step",
            ))?;
        self.escape_time
            .as_writer()
            .write_raw(&times)
            .map_err(OutputError::hdf5(
                &self.path,
                "writing /clogging/escape_time",
            ))
    }

    fn write_blockages(&self, blockages: &[Blockage]) -> Result<(), OutputError> {
        let what = "writing /clogging/blockages";
        if self.group.link_exists("blockages") {
            self.group
                .unlink("blockages")
                .map_err(OutputError::hdf5(&self.path, what))?;
        }
        let rows: Vec<f64> = blockages
            .iter()
            .flat_map(|b| {
                [
                    b.start_step as f64,
                    b.end_step.map_or(f64::NAN, |s| s as f64),
                    b.flow_throughs,
                ]
            })
            .collect();
        self.group
            .new_dataset::<f64>()
            .shape([blockages.len(), 3])
            .create("blockages")
            .and_then(|d| d.as_writer().write_raw(&rows))
            .map_err(OutputError::hdf5(&self.path, what))
    }

    fn flush(&self) -> Result<(), OutputError> {
        self.file
            .flush()
            .map_err(OutputError::hdf5(&self.path, "flushing"))
    }
}
