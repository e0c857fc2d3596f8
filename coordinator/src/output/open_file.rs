//! Opening an existing results file, waiting out a lock held for a moment.
//!
//! HDF5 locks a file (`flock`) while it is open. A process that forks holds a copy of every
//! descriptor until its child execs (our children then close them: see
//! `run::peer::command_without_inherited_descriptors`), so a file this process has just closed
//! can stay locked for a moment while another thread starts a participant. A lock that lasts
//! longer — another program writing the file — is reported as the error it is.

use std::path::Path;
use std::time::{Duration, Instant};

use hdf5::File;

/// How long a lock may hold before the open fails.
const LOCK_PATIENCE: Duration = Duration::from_secs(2);

fn is_lock_error(e: &hdf5::Error) -> bool {
    e.to_string().contains("unable to lock file")
}

/// Opens `path` with `open` (read-only or read–write), retrying for up to two seconds while
/// the file is locked.
fn open_waiting(path: &Path, open: impl Fn(&Path) -> hdf5::Result<File>) -> hdf5::Result<File> {
    let started = Instant::now();
    loop {
        match open(path) {
            Err(e) if is_lock_error(&e) && started.elapsed() < LOCK_PATIENCE => {
                std::thread::sleep(Duration::from_millis(20));
            }
            other => return other,
        }
    }
}

/// Opens an existing HDF5 file for reading (see the module documentation).
pub fn open_for_reading(path: impl AsRef<Path>) -> hdf5::Result<File> {
    open_waiting(path.as_ref(), |p| File::open(p))
}

/// Opens an existing HDF5 file for reading and writing (see the module documentation).
pub fn open_for_writing(path: impl AsRef<Path>) -> hdf5::Result<File> {
    open_waiting(path.as_ref(), |p| File::open_rw(p))
}
