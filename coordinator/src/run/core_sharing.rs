//! Advice when runs would share the machine's cores: with `--threads 0` every participant of a
//! run takes all the cores, so two runs side by side put twice as many compute threads on the
//! cores as there are cores, and a half-step that one thread finishes waits for the other half,
//! which another run may be holding up. Results do not depend on the thread count, so the
//! advice changes only the speed.

use std::time::Duration;

/// How long to wait for the latest sample of each run already on the machine.
const SIGHTING_WAIT: Duration = Duration::from_millis(300);

/// The warning for a run whose participants take `threads` compute threads each (0 = all
/// `cores`) while `others` other runs are going on the machine; `None` when they do not
/// oversubscribe the cores (threads chosen by hand, one core, or no other run).
pub fn shared_cores_advice(threads: usize, cores: usize, others: usize) -> Option<String> {
    if threads != 0 || cores < 2 || others == 0 {
        return None;
    }
    let share = (cores / (others + 1)).max(1);
    Some(format!(
        "{others} other clogsim run(s) are going on this machine, and each participant of this one \
         takes all {cores} cores (--threads 0): the runs will contend for the cores. Two paper \
         cases side by side on 2 cores gave 0.95–1.43× (geometric mean 1.15×) the steps/s with \
         one thread per participant (reports/paper-runs/README.md). Consider --threads {share} \
         (the results are the same bit for bit)"
    ))
}

/// Runs on this machine whose coordinator is alive, from their observables (0 when they cannot
/// be listed: the advice is only advice).
fn other_live_runs() -> usize {
    match crate::live::find_runs(SIGHTING_WAIT) {
        Ok(runs) => runs
            .iter()
            .filter(|r| r.latest.is_some() && r.alive())
            .count(),
        Err(_) => 0,
    }
}

/// Logs [`shared_cores_advice`] for a run about to start with `threads` per participant. Call
/// it before the run opens its own observables service, so that it does not count itself.
pub fn warn_if_cores_shared(threads: usize) {
    if threads != 0 {
        return;
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cores < 2 {
        return;
    }
    if let Some(advice) = shared_cores_advice(threads, cores, other_live_runs()) {
        tracing::warn!("{advice}");
    }
}

#[cfg(test)]
mod tests {
    use super::shared_cores_advice;

    #[test]
    fn no_advice_without_oversubscription() {
        assert_eq!(shared_cores_advice(0, 2, 0), None, "alone on the machine");
        assert_eq!(shared_cores_advice(1, 2, 1), None, "threads chosen by hand");
        assert_eq!(
            shared_cores_advice(0, 1, 3),
            None,
            "one core: nothing to share out"
        );
    }

    #[test]
    fn advice_shares_the_cores_out_among_the_runs() {
        let two = shared_cores_advice(0, 2, 1).expect("two runs on 2 cores");
        assert!(two.contains("1 other clogsim run(s)"), "{two}");
        assert!(two.contains("--threads 1 "), "{two}");
        let four = shared_cores_advice(0, 16, 3).expect("four runs on 16 cores");
        assert!(four.contains("--threads 4 "), "{four}");
        let many = shared_cores_advice(0, 2, 5).expect("six runs on 2 cores");
        assert!(
            many.contains("--threads 1 "),
            "never fewer than one: {many}"
        );
    }
}
