//! A *clogged* decision that later progress contradicted (with `--run-on`): the blockage that
//! decided it ended after all. The decision itself is never revised (docs/CLOGGING.md,
//! "Progress, blockages, clogs"); this says so next to it.

use super::ClogSummary;

/// The blockage that decided a run *clogged* and later ended: a transient blockage longer
/// than the clog window.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct LateClearing {
    /// Step of the record at which progress came back (the blockage's end).
    pub end_step: u64,
    /// Length of the blockage, in flow-through times of the opening (t_c, on the run's clock).
    pub flow_throughs: f64,
}

/// The blockage that decided a clog at step `clogged_at`, if it later ended: the one of
/// `blockages` (start step, end step, length in t_c) that was running at that step.
pub fn deciding_blockage_end(
    clogged_at: u64,
    blockages: impl IntoIterator<Item = (u64, Option<u64>, f64)>,
) -> Option<LateClearing> {
    blockages
        .into_iter()
        .find(|(start, end, _)| *start <= clogged_at && end.is_none_or(|e| e >= clogged_at))
        .and_then(|(_, end, flow_throughs)| {
            end.map(|end_step| LateClearing {
                end_step,
                flow_throughs,
            })
        })
}

impl ClogSummary {
    /// The blockage that decided this run *clogged*, if it later ended; `None` for any other
    /// state, or while the deciding blockage lasts.
    pub fn late_clearing(&self) -> Option<LateClearing> {
        if self.state != "clogged" {
            return None;
        }
        deciding_blockage_end(self.decided_step?, self.blockages.iter().copied())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn clog(
        state: &str,
        decided: Option<u64>,
        blockages: Vec<(u64, Option<u64>, f64)>,
    ) -> ClogSummary {
        ClogSummary {
            state: state.to_owned(),
            reason: String::new(),
            decided_step: decided,
            evacuation_step: None,
            escapees: 0,
            capsules: 2,
            escape_steps: vec![None, None],
            blockages,
            flow_throughs: 20.0,
            clock: "free-flow",
            peak_flow: None,
        }
    }

    /// The measured case: decided at 26 600 in a blockage from 1 800 that ended at 28 800.
    #[test]
    fn deciding_blockage_that_ended() {
        let c = clog(
            "clogged",
            Some(26_600),
            vec![(200, Some(900), 1.2), (1_800, Some(28_800), 5.46)],
        );
        assert_eq!(
            c.late_clearing(),
            Some(LateClearing {
                end_step: 28_800,
                flow_throughs: 5.46
            })
        );
    }

    /// Still blocked at the end, an earlier transient blockage, or not clogged: nothing.
    #[test]
    fn nothing_to_say() {
        let still = clog(
            "clogged",
            Some(26_600),
            vec![(200, Some(900), 1.2), (1_800, None, 20.0)],
        );
        assert_eq!(still.late_clearing(), None);
        let evacuated = clog("evacuated", Some(50_000), vec![(1_800, Some(28_800), 5.46)]);
        assert_eq!(evacuated.late_clearing(), None);
        let undecided = clog("undecided", None, vec![(1_800, Some(28_800), 5.46)]);
        assert_eq!(undecided.late_clearing(), None);
    }
}
