//! `clogsim bench observer`: does an observer of the live observables cost the simulation
//! anything? The paper scene (38 capsules, D/d = 2.25) runs with samples every 10 steps, in
//! three modes alternated run by run in one invocation: no observer, an observer that
//! subscribes and never reads again (holding a borrowed sample: the worst case, its buffer
//! overflows), and one that reads every sample. Reports the median ms per step of each, the
//! ratios to "none", and whether each observed run's capsule series are bit-identical to the
//! unobserved run's.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use iceoryx2::prelude::*;
use protocol::scene::paper_scene;
use protocol::services::make_node;
use serde::Serialize;

use crate::live::subscribe_by_scene;
use crate::output::read_capsule_series;
use crate::run::{RunError, RunOptions, run_scene};

/// How the run is observed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ObserverMode {
    /// Nobody subscribes.
    None,
    /// Subscribes, takes one sample, holds it and never reads again.
    Stuck,
    /// Reads every sample.
    Reading,
}

impl ObserverMode {
    fn name(self) -> &'static str {
        match self {
            ObserverMode::None => "none",
            ObserverMode::Stuck => "stuck",
            ObserverMode::Reading => "reading",
        }
    }
}

/// One mode's figures.
#[derive(Debug, Clone, Serialize)]
pub struct ObserverBenchRow {
    /// The mode.
    pub mode: ObserverMode,
    /// Median wall ms per step.
    pub ms_per_step: f64,
    /// Smallest over repeats.
    pub min_ms: f64,
    /// Largest over repeats.
    pub max_ms: f64,
    /// Median / the median of "none".
    pub ratio: f64,
    /// Samples the observer received (median run; 0 for none, 1 for stuck).
    pub samples_read: u64,
    /// Every run of this mode wrote the same capsule series, bit for bit, as a warm-up run
    /// without an observer.
    pub identical_results: bool,
}

/// The benchmark.
#[derive(Debug, Clone, Serialize)]
pub struct ObserverBench {
    /// Steps per run.
    pub steps: u64,
    /// Steps between observables samples.
    pub interval: u64,
    /// Repeats per mode.
    pub repeats: usize,
    /// One row per mode.
    pub rows: Vec<ObserverBenchRow>,
}

fn missing(what: impl std::fmt::Display) -> RunError {
    RunError::Missing {
        what: what.to_string(),
    }
}

/// Starts the observer of `mode` for the run of scene `name` in a thread; it counts samples
/// into the returned counter until `stop` is set.
fn start_observer(
    mode: ObserverMode,
    name: String,
    stop: Arc<AtomicBool>,
) -> (Option<std::thread::JoinHandle<()>>, Arc<AtomicU64>) {
    let count = Arc::new(AtomicU64::new(0));
    if mode == ObserverMode::None {
        return (None, count);
    }
    let counted = count.clone();
    let handle = std::thread::spawn(move || {
        let Ok(node) = make_node::<ipc::Service>(&format!("bench-observer-{}", std::process::id()))
        else {
            return;
        };
        let Ok(Some((_, sub, _))) = subscribe_by_scene(&node, &name, Duration::from_secs(60))
        else {
            return;
        };
        counted.fetch_add(1, Ordering::Relaxed);
        let mut held = None;
        while !stop.load(Ordering::Relaxed) {
            match mode {
                ObserverMode::Stuck => {
                    if held.is_none()
                        && let Ok(Some(s)) = sub.receive()
                    {
                        held = Some(s);
                        counted.fetch_add(1, Ordering::Relaxed);
                    }
                }
                _ => {
                    while let Ok(Some(_)) = sub.receive() {
                        counted.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        drop(held);
    });
    (Some(handle), count)
}

/// Runs `repeats` runs of `steps` steps per mode, alternating, samples every `interval`.
pub fn bench_observer(
    steps: u64,
    repeats: usize,
    interval: u64,
    threads: usize,
) -> Result<ObserverBench, RunError> {
    let interval = interval.max(1);
    let mut scene = paper_scene(38, 2.25, 0.01, 1, steps)
        .map_err(|e| missing(format!("the paper scene: {e}")))?;
    scene.name = format!("bench-observer-{}", std::process::id());
    scene.run.status_interval = interval;
    scene.run.observables_interval = Some(interval);
    scene.run.final_fields = false;
    scene.run.mesh_interval = 0;
    let dir = tempfile::tempdir().map_err(|e| missing(format!("a temporary directory: {e}")))?;
    let run_one = |mode: ObserverMode, tag: String| -> Result<(f64, u64, Vec<u64>), RunError> {
        let out_dir = dir.path().join(tag);
        let stop = Arc::new(AtomicBool::new(false));
        let (observer, count) = start_observer(mode, scene.name.clone(), stop.clone());
        let opts = RunOptions {
            out_dir: out_dir.clone(),
            threads,
            quiet: true,
            ..RunOptions::default()
        };
        let outcome = run_scene(&scene, &opts);
        stop.store(true, Ordering::Relaxed);
        if let Some(h) = observer {
            let _ = h.join();
        }
        let s = outcome?;
        let series = read_capsule_series(&out_dir.join("results.h5"))?;
        let bits = series
            .centroid
            .iter()
            .chain(&series.velocity)
            .flatten()
            .flatten()
            .map(|v| v.to_bits())
            .collect();
        let ms = s.wall_seconds * 1e3 / s.steps.max(1) as f64;
        Ok((ms, count.load(Ordering::Relaxed), bits))
    };
    // A warm-up run (page cache, first shared-memory segments), not timed: the reference.
    let (_, _, reference) = run_one(ObserverMode::None, "warm-up".into())?;
    let modes = [
        ObserverMode::None,
        ObserverMode::Stuck,
        ObserverMode::Reading,
    ];
    let mut runs: Vec<Vec<(f64, u64, bool)>> = vec![Vec::new(); modes.len()];
    for rep in 0..repeats {
        for (m, &mode) in modes.iter().enumerate() {
            let (ms, read, bits) = run_one(mode, format!("{}-{rep}", mode.name()))?;
            runs[m].push((ms, read, bits == reference));
        }
    }
    let median = |v: &[(f64, u64, bool)]| {
        let mut v = v.to_vec();
        v.sort_by(|a, b| a.0.total_cmp(&b.0));
        v[v.len() / 2]
    };
    let base = median(&runs[0]).0;
    let rows = modes
        .iter()
        .zip(&runs)
        .map(|(&mode, r)| {
            let (ms, read, _) = median(r);
            ObserverBenchRow {
                mode,
                ms_per_step: ms,
                min_ms: r.iter().map(|x| x.0).fold(f64::INFINITY, f64::min),
                max_ms: r.iter().map(|x| x.0).fold(0.0, f64::max),
                ratio: ms / base,
                samples_read: read,
                identical_results: r.iter().all(|x| x.2),
            }
        })
        .collect();
    Ok(ObserverBench {
        steps,
        interval,
        repeats,
        rows,
    })
}

/// The benchmark as a table.
pub fn format_observer_bench(b: &ObserverBench) -> String {
    let mut s = format!(
        "paper scene (38 capsules, D/d = 2.25), {} steps × {} repeats per mode, observables every {} steps ({} samples per run)\n",
        b.steps,
        b.repeats,
        b.interval,
        b.steps / b.interval
    );
    s.push_str("observer  ms/step (median)  min–max        ratio to none  samples read  results identical\n");
    for r in &b.rows {
        s.push_str(&format!(
            "{:8}  {:16.2}  {:5.2}–{:5.2}  {:13.3}  {:12}  {}\n",
            r.mode.name(),
            r.ms_per_step,
            r.min_ms,
            r.max_ms,
            r.ratio,
            r.samples_read,
            if r.identical_results { "yes" } else { "NO" }
        ));
    }
    s
}
