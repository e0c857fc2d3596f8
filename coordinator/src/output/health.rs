//! Membrane health in `results.h5`: group `/capsules/health`, resizable 1-D f64 datasets with
//! one row per status record — what the membrane reported for the steps since the previous
//! record (SPEC.md §3, docs/PROTOCOL.md `MembraneStatus`):
//!
//! - `step` (u64): the record's step;
//! - `max_volume_drift`: max over capsules of |V − V₀|/V₀;
//! - `max_area_drift`: max over capsules of |A − A₀|/A₀;
//! - `min_gap` (Δx): smallest node–node distance between capsules or node–wall distance within
//!   the repulsion range δ₀ (+∞: no contact within δ₀);
//! - `max_displacement` (Δx): largest distance a node moved in one step.
//!
//! Rows are appended `step` last, so after a crash `step` is the shortest dataset. A resumed
//! run truncates the rows after its checkpoint.

use std::path::PathBuf;

use hdf5::{Dataset, File};
use protocol::messages::MembraneStatus;

use super::append::append_element;
use super::results_file::{OutputError, ResultsFile, SERIES_CHUNK};

/// The f64 columns, in file order.
const COLUMNS: [&str; 4] = [
    "max_volume_drift",
    "max_area_drift",
    "min_gap",
    "max_displacement",
];

/// Writer of `/capsules/health`.
#[derive(Debug)]
pub struct HealthOutput {
    file: File,
    path: PathBuf,
    step: Dataset,
    columns: Vec<Dataset>,
    rows: usize,
}

impl ResultsFile {
    /// Creates `/capsules/health` (empty), or with `keep_until` reopens it after a checkpoint
    /// and drops the rows of later steps. An older results file without the group gets a new
    /// one.
    pub fn health_output(&self, keep_until: Option<u64>) -> Result<HealthOutput, OutputError> {
        let path = self.path.clone();
        let file = self.file.clone();
        let err = OutputError::hdf5;
        let name = "capsules/health";
        let exists = file.link_exists("capsules") && file.link_exists(name);
        let group = if exists {
            file.group(name)
                .map_err(err(&path, "opening /capsules/health"))?
        } else {
            if !file.link_exists("capsules") {
                file.create_group("capsules")
                    .map_err(err(&path, "creating /capsules"))?;
            }
            file.create_group(name)
                .map_err(err(&path, "creating /capsules/health"))?
        };
        let dataset = |column: &str, float: bool| -> Result<Dataset, OutputError> {
            let what = format!("/capsules/health/{column}");
            if exists {
                group
                    .dataset(column)
                    .map_err(err(&path, &format!("opening {what}")))
            } else {
                let b = if float {
                    group.new_dataset::<f64>()
                } else {
                    group.new_dataset::<u64>()
                };
                b.shape((0..,))
                    .chunk(SERIES_CHUNK)
                    .create(column)
                    .map_err(err(&path, &format!("creating {what}")))
            }
        };
        let step = dataset("step", false)?;
        let columns = COLUMNS
            .iter()
            .map(|c| dataset(c, true))
            .collect::<Result<Vec<_>, _>>()?;
        let rows = match keep_until {
            Some(k) if exists => step
                .read_raw::<u64>()
                .map_err(err(&path, "reading /capsules/health/step"))?
                .iter()
                .take_while(|&&s| s <= k)
                .count(),
            _ => 0,
        };
        for ds in std::iter::once(&step).chain(&columns) {
            ds.resize(rows)
                .map_err(err(&path, "truncating /capsules/health"))?;
        }
        Ok(HealthOutput {
            file,
            path,
            step,
            columns,
            rows,
        })
    }
}

impl HealthOutput {
    /// Appends the health figures of membrane status `s` (step `s.header.step`).
    pub fn append(&mut self, s: &MembraneStatus) -> Result<(), OutputError> {
        let n = self.rows;
        let values = [
            s.max_volume_drift,
            s.max_area_drift,
            s.min_gap,
            s.max_displacement,
        ];
        for ((ds, name), v) in self.columns.iter().zip(COLUMNS).zip(values) {
            append_element(ds, &self.path, ("/capsules/health", name), n, v)?;
        }
        append_element(
            &self.step,
            &self.path,
            ("/capsules/health", "step"),
            n,
            s.header.step,
        )?;
        self.rows = n + 1;
        self.file
            .flush()
            .map_err(OutputError::hdf5(&self.path, "flushing"))
    }
}
