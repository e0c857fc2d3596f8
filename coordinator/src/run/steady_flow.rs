//! The steady-flow stop of a pure-fluid run (`run.steady_tolerance`): the run ends once the
//! flow rate Q changes by less than the tolerance, relative to Q, per time step between two
//! consecutive status records.

use crate::output::StatusRecord;

/// The relative change of the flow rate Q per time step between two status records,
/// |Q_now − Q_before| / (|Q_now| · (step_now − step_before)) (1/time step), or `None` when
/// `now` is not later than `before` (a repeated record says nothing about the rate).
///
/// A flow at rest (Q_now = 0) divides by 10⁻³⁰⁰ instead: no change is then 0 (steady), any
/// change is huge (not steady).
pub(super) fn relative_change_per_step(before: &StatusRecord, now: &StatusRecord) -> Option<f64> {
    if now.step <= before.step {
        return None;
    }
    let steps = (now.step - before.step) as f64;
    Some((now.flow_rate - before.flow_rate).abs() / (now.flow_rate.abs().max(1e-300) * steps))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(step: u64, flow_rate: f64) -> StatusRecord {
        StatusRecord {
            step,
            mass: 1.0,
            max_speed: 0.0,
            flow_rate,
            wall_seconds: 0.0,
        }
    }

    #[test]
    fn change_is_relative_to_the_later_rate_and_per_step() {
        // Q 1.0 → 1.1 over 100 steps: |0.1| / (1.1 · 100).
        let c = relative_change_per_step(&record(100, 1.0), &record(200, 1.1));
        assert!((c.unwrap_or(f64::NAN) - 0.1 / 110.0).abs() < 1e-15);
        // A falling Q gives the same magnitude, a negative Q (flow the other way) too.
        let c = relative_change_per_step(&record(100, -1.1), &record(200, -1.0));
        assert!((c.unwrap_or(f64::NAN) - 0.1 / 100.0).abs() < 1e-15);
        // Twice the interval halves the figure.
        let c = relative_change_per_step(&record(0, 1.0), &record(200, 1.1));
        assert!((c.unwrap_or(f64::NAN) - 0.1 / 220.0).abs() < 1e-15);
    }

    #[test]
    fn constant_flow_is_steady_and_rest_is_handled() {
        assert_eq!(
            relative_change_per_step(&record(10, 3.5e-3), &record(20, 3.5e-3)),
            Some(0.0)
        );
        assert_eq!(
            relative_change_per_step(&record(10, 0.0), &record(20, 0.0)),
            Some(0.0)
        );
        // Flow stopping: not steady.
        let c = relative_change_per_step(&record(10, 1e-3), &record(20, 0.0));
        assert!(c.unwrap_or(0.0) > 1e290);
    }

    #[test]
    fn a_repeated_or_earlier_record_gives_no_rate() {
        assert_eq!(
            relative_change_per_step(&record(20, 1.0), &record(20, 2.0)),
            None
        );
        assert_eq!(
            relative_change_per_step(&record(30, 1.0), &record(20, 1.0)),
            None
        );
    }
}
