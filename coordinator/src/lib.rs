//! The clogsim coordinator: scene checking, running participants in lockstep over iceoryx2,
//! output files, validation reports and benchmarks.

pub mod bench;
pub mod bench_coupled;
pub mod bench_membrane;
pub mod bench_observer;
pub mod check;
pub mod clog;
pub mod live;
pub mod output;
pub mod plot;
pub mod report;
pub mod run;
