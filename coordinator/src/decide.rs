//! `clogsim decide`: the clog criterion (docs/CLOGGING.md) replayed on the records of a results
//! file, with the criterion the scene asked for or another one.
//!
//! The coordinator decides from one record per status interval: the step, the flow rate Q the
//! fluid reported (`/timeseries/flow_rate`, volume per step) and every capsule's centroid
//! (`/capsules/series/centroid`, lattice spacings, NaN once removed at the outlet). Both are in
//! `results.h5`, so the decision can be taken again after the fact. With the scene's criterion
//! the replay reproduces the run's own `/clogging` series (tested); with another window, another
//! progress threshold or another set of watched capsules it tells how robust a clog call is —
//! "would 2 t_c have decided it, and when?" — without running the case again. The file of a
//! running simulation can be replayed too (it is read without locking).

use std::path::Path;

use protocol::scene::{ClogCriterion, validate};

use crate::clog::{ClogRecord, ClogState, ClogWatch, ProgressBy};
use crate::plot::PlotError;
use crate::plot::read::Results;
use crate::run::deciding_blockage_end;

/// The criterion replayed over every record of a results file.
#[derive(Debug, Clone)]
pub struct Replay {
    /// The criterion used.
    pub criterion: ClogCriterion,
    /// One record per status record of the file, as the run would have made it.
    pub records: Vec<ClogRecord>,
    /// The watch after the last record: state, decision, escape steps, blockages.
    pub watch: ClogWatch,
}

impl Replay {
    /// The longest stretch without progress in the replay, in flow-through times of the
    /// opening, and the step at which it reached that length — where it ends, or the last record
    /// if it is still going on (`None`: no record). Records after the last capsule left the
    /// channel do not count: with nothing left to move, "no progress" means nothing.
    pub fn longest_still(&self) -> Option<(f64, u64)> {
        self.records
            .iter()
            .filter(|r| r.present > 0)
            .map(|r| (r.since_progress, r.step))
            .fold(None, |best, (t, s)| match best {
                Some((b, _)) if b >= t => best,
                _ => Some((t, s)),
            })
    }

    /// Every blockage of the replay that ended — its start step, end step and length in t_c —
    /// with what ended it: the progress of the record at its end step (an escape, or which
    /// watched capsule advanced, from where to where).
    pub fn blockage_endings(&self) -> Vec<(u64, u64, f64, Option<ProgressBy>)> {
        self.watch
            .blockages()
            .iter()
            .filter_map(|b| {
                let end = b.end_step?;
                let by = self
                    .records
                    .iter()
                    .find(|r| r.step == end)
                    .and_then(|r| r.progress);
                Some((b.start_step, end, b.flow_throughs, by))
            })
            .collect()
    }

    /// The last progress record of the replay: its step and what made it (`None`: no record
    /// after the first was one).
    pub fn last_progress(&self) -> Option<(u64, ProgressBy)> {
        self.records
            .iter()
            .rev()
            .find_map(|r| r.progress.map(|p| (r.step, p)))
    }

    /// One line: the state reached, when, and why (or how far the clock got).
    pub fn verdict(&self) -> String {
        let w = &self.watch;
        let total = w.escape_steps().len();
        match (w.decision(), self.records.last()) {
            (Some(d), _) => {
                let late = if d.state == ClogState::Clogged {
                    let blockages = w.blockages().iter();
                    deciding_blockage_end(
                        d.step,
                        blockages.map(|b| (b.start_step, b.end_step, b.flow_throughs)),
                    )
                } else {
                    None
                };
                let cleared = late
                    .map(|l| {
                        format!(
                            "; the blockage that decided it ended at step {} ({:.2} t_c): it was transient",
                            l.end_step, l.flow_throughs
                        )
                    })
                    .unwrap_or_default();
                format!(
                    "{} at step {}: {}{cleared}",
                    d.state.name(),
                    d.step,
                    d.reason
                )
            }
            (None, Some(last)) => format!(
                "undecided at the last record (step {}): N = {} of {total}, {:.2} t_c since the last progress, τ = {:.2} t_c",
                last.step, last.escapees, last.since_progress, last.flow_throughs
            ),
            (None, None) => "no records".into(),
        }
    }

    /// The decided state (undecided if none).
    pub fn state(&self) -> ClogState {
        self.watch.state()
    }
}

/// Replays `criterion` over the records of the results file `path`.
///
/// Errors name the file and the dataset when the file lacks what the criterion needs (a
/// pure-fluid run, a scene without a constriction) and the field when `criterion` is invalid.
pub fn replay(path: &Path, criterion: &ClogCriterion) -> Result<Replay, PlotError> {
    let results = Results::open(path)?;
    let mut scene = results.scene.clone();
    scene.run.clog = criterion.clone();
    validate(&scene).map_err(|p| PlotError::Invalid {
        path: path.to_path_buf(),
        item: format!("the criterion to replay: {} = {}", p.field, p.value),
        problem: p.allowed,
    })?;
    let mut watch = ClogWatch::for_scene(&scene).ok_or_else(|| PlotError::Missing {
        path: path.to_path_buf(),
        item: "constriction with capsules in its scene".into(),
        hint: "the clog criterion needs [capsules] and [geometry.constriction]".into(),
    })?;
    let missing = |name: &str| PlotError::Missing {
        path: path.to_path_buf(),
        item: format!("/{name}"),
        hint:
            "every capsule run of clogsim writes it; was the run stopped before its first record?"
                .into(),
    };
    let read_u64 = |name: &str| {
        results
            .dataset::<u64>(name)?
            .map(|(v, _)| v)
            .ok_or_else(|| missing(name))
    };
    let read_f64 = |name: &str| results.dataset::<f64>(name)?.ok_or_else(|| missing(name));
    let steps = read_u64("capsules/series/step")?;
    let (centroids, shape) = read_f64("capsules/series/centroid")?;
    let n = match shape[..] {
        [_, n, 3] if n > 0 => n,
        _ => {
            return Err(PlotError::Invalid {
                path: path.to_path_buf(),
                item: "/capsules/series/centroid".into(),
                problem: format!("has shape {shape:?}, expected (records, capsules, 3)"),
            });
        }
    };
    let q_steps = read_u64("timeseries/step")?;
    let (q, _) = read_f64("timeseries/flow_rate")?;
    let rows = steps.len().min(centroids.len() / (3 * n));
    let mut records = Vec::with_capacity(rows);
    let mut at = 0;
    let mut xyz: Vec<Option<[f64; 3]>> = vec![None; n];
    for (row, &step) in steps[..rows].iter().enumerate() {
        // The run takes Q = 0 for the record of step 0 (no flow has been computed yet).
        let flow = if step == 0 {
            0.0
        } else {
            while at < q_steps.len() && q_steps[at] < step {
                at += 1;
            }
            match (q_steps.get(at), q.get(at)) {
                (Some(&s), Some(&v)) if s == step => v,
                _ => {
                    return Err(PlotError::Invalid {
                        path: path.to_path_buf(),
                        item: "/timeseries/step".into(),
                        problem: format!(
                            "has no record of step {step}, which /capsules/series/step holds: the clog criterion needs the flow rate of every capsule record"
                        ),
                    });
                }
            }
        };
        let base = row * n * 3;
        for (k, c) in xyz.iter_mut().enumerate() {
            let p = &centroids[base + 3 * k..base + 3 * k + 3];
            *c = p.iter().all(|v| v.is_finite()).then(|| [p[0], p[1], p[2]]);
        }
        records.push(watch.observe(step, flow, &xyz));
    }
    Ok(Replay {
        criterion: criterion.clone(),
        records,
        watch,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocol::scene::paper_scene;

    fn record(step: u64, escapees: usize, present: usize, since_progress: f64) -> ClogRecord {
        ClogRecord {
            step,
            escapees,
            present,
            flow_throughs: step as f64 / 100.0,
            since_progress,
            progress: None,
        }
    }

    /// After the last capsule has left there is nothing to make progress: the stretch that runs
    /// on to the end of a run kept going past its evacuation is not a stretch without progress.
    #[test]
    fn longest_still_ignores_an_empty_channel() {
        let scene = paper_scene(2, 1.25, 0.001, 1, 1000).expect("the paper scene is valid");
        let replay = Replay {
            criterion: scene.run.clog.clone(),
            records: vec![
                record(100, 0, 2, 0.5),
                record(200, 0, 2, 1.5),
                record(300, 1, 1, 0.0),
                record(400, 2, 0, 0.0),
                record(900, 2, 0, 6.0),
            ],
            watch: ClogWatch::for_scene(&scene).expect("a paper scene has a constriction"),
        };
        assert_eq!(replay.longest_still(), Some((1.5, 200)));
    }
}
