//! One pass of the time loop, a *leg*: the participants advance to the next multiple of the
//! status, field, mesh or checkpoint interval (whichever comes first, and never past the step
//! limit), and this says what they are asked to send there.

use protocol::scene::RunControl;

/// Where the next leg of the time loop ends and what is recorded there.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Leg {
    /// Lattice step to advance to.
    pub target: u64,
    /// The fluid publishes its fields at `target`: a multiple of `run.field_interval`, or the
    /// step limit with `run.final_fields`.
    pub want_fields: bool,
    /// The membrane meshes are written at `target`: a multiple of `run.mesh_interval`, or the
    /// step limit.
    pub want_mesh: bool,
}

/// The leg that starts at lattice step `step` (intervals of 0 never stop a leg).
pub(super) fn next_leg(run: &RunControl, step: u64) -> Leg {
    let total = run.steps;
    let next_multiple = |interval: u64| {
        step.checked_div(interval)
            .map_or(u64::MAX, |k| (k + 1) * interval)
    };
    let next_status = (step / run.status_interval + 1) * run.status_interval;
    let target = next_status
        .min(next_multiple(run.field_interval))
        .min(next_multiple(run.mesh_interval))
        .min(next_multiple(run.checkpoint_interval))
        .min(total);
    let periodic_fields = run.field_interval > 0 && target % run.field_interval == 0;
    Leg {
        target,
        want_fields: periodic_fields || (target == total && run.final_fields),
        want_mesh: (run.mesh_interval > 0 && target % run.mesh_interval == 0) || target == total,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn control(steps: u64, status: u64, field: u64, mesh: u64, checkpoint: u64) -> RunControl {
        let mut run = protocol::scene::paper_scene(38, 2.25, 0.01, 1, 1)
            .expect("the paper scene")
            .run;
        (run.steps, run.status_interval) = (steps, status);
        (run.field_interval, run.mesh_interval) = (field, mesh);
        run.checkpoint_interval = checkpoint;
        run.final_fields = false;
        run
    }

    /// Every leg of a run, from step 0 to the limit.
    fn legs(run: &RunControl) -> Vec<Leg> {
        let (mut step, mut out) = (0, Vec::new());
        while step < run.steps {
            let leg = next_leg(run, step);
            assert!(leg.target > step, "a leg advances: {leg:?} from {step}");
            step = leg.target;
            out.push(leg);
        }
        out
    }

    #[test]
    fn legs_stop_at_every_interval_and_at_the_limit() {
        let run = control(1_200, 100, 0, 250, 1_000);
        let targets: Vec<u64> = legs(&run).iter().map(|l| l.target).collect();
        assert_eq!(
            targets,
            [
                100, 200, 250, 300, 400, 500, 600, 700, 750, 800, 900, 1000, 1100, 1200
            ]
        );
        let meshes: Vec<u64> = legs(&run)
            .iter()
            .filter(|l| l.want_mesh)
            .map(|l| l.target)
            .collect();
        // The mesh interval, and the last step whatever the interval.
        assert_eq!(meshes, [250, 500, 750, 1000, 1200]);
        assert!(legs(&run).iter().all(|l| !l.want_fields));
    }

    #[test]
    fn fields_come_at_their_interval_and_at_the_end_only_when_asked() {
        let mut run = control(1_050, 500, 300, 0, 0);
        let fields = |run: &RunControl| -> Vec<u64> {
            legs(run)
                .iter()
                .filter(|l| l.want_fields)
                .map(|l| l.target)
                .collect()
        };
        assert_eq!(fields(&run), [300, 600, 900]);
        run.final_fields = true;
        assert_eq!(fields(&run), [300, 600, 900, 1050]);
        // Without a mesh interval the meshes still come at the end.
        let meshes: Vec<u64> = legs(&run)
            .iter()
            .filter(|l| l.want_mesh)
            .map(|l| l.target)
            .collect();
        assert_eq!(meshes, [1050]);
    }

    #[test]
    fn a_resumed_run_starts_its_leg_at_the_checkpoint() {
        let run = control(10_000, 1_000, 0, 0, 3_000);
        // From a checkpoint at 3 000 the legs keep their multiples; from a step off the grid
        // (an interrupt at 3 500) the next leg ends at the next multiple, not 1 000 later.
        assert_eq!(next_leg(&run, 3_000).target, 4_000);
        assert_eq!(next_leg(&run, 3_500).target, 4_000);
        assert_eq!(next_leg(&run, 5_999).target, 6_000);
        assert_eq!(next_leg(&run, 9_999).target, 10_000);
    }
}
