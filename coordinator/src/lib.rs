//! The clogsim coordinator: scene checking, running participants in lockstep over iceoryx2,
//! output files, validation reports and benchmarks.

pub mod bench;
pub mod bench_coupled;
pub mod bench_membrane;
pub mod bench_observer;
pub mod check;
pub mod clog;
pub mod decide;
pub mod diagram;
pub mod live;
pub mod output;
pub mod plot;
pub mod report;
pub mod run;

/// The git commit (full hash) HEAD named when this coordinator was built, followed by "-dirty"
/// when tracked files of fluid-proc, membrane-proc, protocol, coordinator or the workspace's
/// Cargo.toml/Cargo.lock differed from it, or "unknown" when it was built outside a git work
/// tree. Recorded in
/// `results.h5` (root attribute `source_commit`) and `summary.json` (`versions.source_commit`).
pub const SOURCE_COMMIT: &str = env!("CLOGSIM_SOURCE_COMMIT");
