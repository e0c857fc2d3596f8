//! Growing the resizable 1-D datasets of `results.h5` (its time series) by one element.

use std::path::Path;

use hdf5::Dataset;

use super::OutputError;

/// Grows the 1-D dataset `ds` = `<group>/<name>` of the file `path` from `n` to `n + 1` elements
/// and stores `value` at index `n`. The error names the dataset (`appending to
/// /timeseries/mass`); it is built only when the write fails, so appending allocates nothing.
pub(super) fn append_element<T: hdf5::H5Type>(
    ds: &Dataset,
    path: &Path,
    (group, name): (&str, &str),
    n: usize,
    value: T,
) -> Result<(), OutputError> {
    ds.resize(n + 1)
        .and_then(|()| ds.as_writer().write_slice(&[value][..], n..n + 1))
        .map_err(|source| OutputError::Hdf5 {
            path: path.to_path_buf(),
            what: format!("appending to {group}/{name}"),
            source,
        })
}
