//! [`RunOptions`]: how `clogsim run` and `clogsim resume` run a scene (output, threads,
//! participants started by hand).

use std::path::PathBuf;
use std::time::Duration;

use super::Role;

/// How to run a scene.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// Output directory (created).
    pub out_dir: PathBuf,
    /// Run the participants as threads of this process (iceoryx2 local services).
    pub in_process: bool,
    /// Fluid compute threads (0 = all cores).
    pub threads: usize,
    /// No progress bar.
    pub quiet: bool,
    /// Keep running after the clog state is decided (until the step limit).
    pub run_on: bool,
    /// Participants the user starts by hand (`clogsim run --attach`) instead of clogsim.
    pub attach: Vec<Role>,
    /// How long to wait for the `hello` of a participant started by hand.
    pub attach_timeout: Duration,
}

impl Default for RunOptions {
    /// Output in `out/`, participants as processes on all cores, progress shown, stop when
    /// decided, nothing attached (10 minutes allowed to attach).
    fn default() -> Self {
        RunOptions {
            out_dir: PathBuf::from("out"),
            in_process: false,
            threads: 0,
            quiet: false,
            run_on: false,
            attach: Vec::new(),
            attach_timeout: Duration::from_secs(600),
        }
    }
}
