//! Shared by the results-file test binaries.

use std::sync::{Mutex, MutexGuard};

/// One test at a time in a binary whose tests both write HDF5 files in-process and start
/// child processes. Between `fork` and `exec` a child holds a copy of every open descriptor,
/// and with it HDF5's `flock` on a results file the parent has open; a test that closes its
/// file and reopens it in that window gets "unable to lock file, errno = 11". The children
/// mark every inherited descriptor close-on-exec, so the lock goes with the `exec`, but the
/// window is real on a loaded machine. Hold the guard for the whole test.
pub fn one_test_at_a_time() -> MutexGuard<'static, ()> {
    static FORK_AND_HDF5: Mutex<()> = Mutex::new(());
    FORK_AND_HDF5
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}
